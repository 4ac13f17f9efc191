/* test_paths.c: the paths that trade exactness for speed, against what
 * they promise: early termination within its bound of the full march, the
 * light volume against the exact light rays (and kept across frames that
 * do not change it), and the screen footprint, which drops only pixels
 * whose rays miss the box. */
#include "ktest.h"
#include "nimbus_test.h"

#define PI NB_PI

static double constant(const double u[3])
{
    (void)u;
    return 1;
}

/* Dense lumps: optical depths well past the stopping depths below. */
static double lumps(const double u[3])
{
    double v = 0;
    for (int k = 0; k < 3; k++) {
        const double c[3] = { 0.3 + 0.2 * k, 0.5 - 0.15 * k, 0.4 + 0.1 * k };
        double r2 = 0;
        for (int a = 0; a < 3; a++)
            r2 += (u[a] - c[a]) * (u[a] - c[a]);
        v += 6 * exp(-r2 / 0.02);
    }
    return v;
}

static float *frame(nb_renderer *r, const nb_scene *s, nb_frame_stats *fs)
{
    float *px = malloc((size_t)s->width * s->height * 4 * sizeof *px);
    nb_err err;
    CHECK(nb_render(r, s, px, &err) == NB_OK, "%s", err.msg);
    if (fs)
        nb_renderer_stats(r, fs);
    return px;
}

/* The most stopping at transmittance T can change a channel (README,
 * docs/conventions.md): the rest of the ray adds at most T times the
 * largest radiance S = sigma_s / sigma_t (Lc + La) / 4pi, the background's
 * share is below T B, and the course rule's opacity moves by T at most. */
static double stop_bound(const nb_scene *s, double T, int c)
{
    if (s->mode == 4)
        return T * fmax(1, s->background[c]);
    const double st = s->absorption[c] + s->scattering[c];
    const double S = s->scattering[c] / st *
                     (s->light_color[c] + (nb_stage_ambient(s->mode) ? s->ambient[c] : 0)) /
                     (4 * PI);
    return T * (2 * S + s->background[c]);
}

static void early_termination_stays_within_its_bound(void)
{
    nb_volume *v = test_grid(48, lumps);
    const nb_kernel *ks[8];
    int nk = float_kernels(ks);
    ks[nk++] = &nb_kernel_reference;
    const double Ts[] = { 1e-30, 1e-3, 0.05, 0.3, 0.999 };
    for (int k = 0; k < nk; k++)
        for (int mode = 4; mode <= 7; mode++)
            for (int comp = 0; comp < 2; comp++) {
                nb_scene s = test_scene(v, mode, 96);
                s.width = 28, s.height = 21, s.distance = 2.2, s.composite = comp;
                if (mode == 7)
                    s.scattering[0] = 1, s.scattering[2] = 9;
                nb_renderer *r = test_renderer(ks[k]->name, 2, 8);
                float *full = frame(r, &s, NULL);
                double worst = 0;
                for (int t = 0; t < 5; t++) {
                    s.min_transmittance = Ts[t];
                    float *img = frame(r, &s, NULL);
                    int changed = 0;
                    for (int i = 0; i < s.width * s.height; i++)
                        for (int c = 0; c < 4; c++) {
                            double d = fabs(img[4 * i + c] - full[4 * i + c]);
                            double b = c < 3 ? stop_bound(&s, Ts[t], c) : Ts[t];
                            CHECK(d <= b + 2e-6,
                                  "%s stage %d T %g: pixel %d channel %d off by %g "
                                  "(bound %g)",
                                  ks[k]->name, mode, Ts[t], i, c, d, b);
                            worst = fmax(worst, d / (b + 2e-6));
                            changed |= d > 0;
                        }
                    /* a packet marches on while any of its rays does, so the
                     * sample counts need not fall; the image must change */
                    if (Ts[t] >= 0.05)
                        CHECK(changed, "%s stage %d T %g: no ray stopped", ks[k]->name, mode,
                              Ts[t]);
                    free(img);
                }
                s.min_transmittance = 0;
                if (mode == 5 && comp == 0)
                    printf("%s: the worst error is %.2f of the bound\n", ks[k]->name, worst);
                free(full);
                nb_renderer_destroy(r);
            }
    nb_volume_destroy(v);
}

/* The light volume on a constant box, light along +y: the depth is linear
 * in y, which the trilinear fetch reproduces, except above the last texel
 * centre (the clamp): there the depth is off by at most half a texel's. */
static void light_volume_matches_the_light_rays(void)
{
    const int n = 32;
    nb_volume *v = test_grid(n, constant);
    const nb_kernel *ks[8];
    int nk = float_kernels(ks);
    ks[nk++] = &nb_kernel_reference;
    const double lights[][3] = { { 0, 1, 0 }, { 0, 0, -1 }, { 0.3, 0.9, -0.2 }, { 1, 1e-3, 0 } };
    const double h = 2.0 / n; /* a texel */
    for (int k = 0; k < nk; k++)
        for (int l = 0; l < 4; l++)
            for (int mode = 5; mode <= 7; mode++) {
                nb_scene s = test_scene(v, mode, 40);
                s.light_steps = 12;
                s.width = 24, s.height = 18;
                memcpy(s.light_dir, lights[l], sizeof s.light_dir);
                nb_renderer *r = test_renderer(ks[k]->name, 2, 16);
                float *exact = frame(r, &s, NULL);
                s.light = NB_LIGHT_VOLUME;
                float *vol = frame(r, &s, NULL);
                /* e^-x moves by at most dx: the depth error, times sigma_t, times
                 * the largest radiance a ray can gather (stop_bound's S) */
                double worst = 0;
                for (int i = 0; i < s.width * s.height; i++)
                    for (int c = 0; c < 3; c++) {
                        const double st = s.absorption[c] + s.scattering[c];
                        const double S = s.scattering[c] / st * s.light_color[c] / (4 * PI);
                        const double d = fabs(vol[4 * i + c] - exact[4 * i + c]);
                        /* along an axis only the clamped half texel errs; else
                         * interpolation across the kinks of the exit distance */
                        const double tol = st * S * (l < 2 ? h / 2 : 2 * h) + 1e-5;
                        CHECK(d <= tol,
                              "%s light %d stage %d: pixel %d channel %d off by %g "
                              "(tolerance %g)",
                              ks[k]->name, l, mode, i, c, d, tol);
                        worst = fmax(worst, d);
                    }
                if (mode == 5)
                    printf("%s light (%g, %g, %g): max difference %.2e\n", ks[k]->name,
                           lights[l][0], lights[l][1], lights[l][2], worst);
                free(exact);
                free(vol);
                nb_renderer_destroy(r);
            }
    nb_volume_destroy(v);
}

/* The deep shadow map against the exact light: on a constant box, where
 * the depth is rho times the distance to the box's exit, within a texel's
 * depth of the exact light rays at any direction (exact along an axis); on
 * lumps, converging at second order in the texel size. */
static void deep_shadow_map_converges(void)
{
    nb_volume *box = test_grid(32, constant);
    const double lights[][3] = { { 0, 1, 0 }, { 0.3, 0.9, -0.2 }, { -1, -1, 1 }, { 1, 1e-3, 0 } };
    for (int l = 0; l < 4; l++) {
        nb_scene s = test_scene(box, 5, 64); /* (N = 64: the map's texel is the grid's) */
        s.light_steps = 8;                   /* exact on a constant density */
        s.width = 24, s.height = 18;
        memcpy(s.light_dir, lights[l], sizeof s.light_dir);
        nb_renderer *r = test_renderer(NULL, 2, 16);
        float *exact = frame(r, &s, NULL);
        s.light = NB_LIGHT_DEEP;
        float *deep = frame(r, &s, NULL);
        /* along an axis the depth is linear on the map's columns: exact; else
         * within sigma_t S times a texel's depth (S: stop_bound's radiance) */
        const double S = s.light_color[0] / (4 * PI), tol = l == 0 ? 1e-5 : 4 * S * (2.0 / 32);
        const double worst = max_diff(deep, exact, (size_t)s.width * s.height * 4, NULL);
        printf("constant box, light (%g, %g, %g): deep map off by %.2e (tolerance %.2e)\n",
               lights[l][0], lights[l][1], lights[l][2], worst, tol);
        CHECK(worst <= tol, "light %d: the deep map is %g off the exact light on a constant box", l,
              worst);
        free(exact);
        free(deep);
        nb_renderer_destroy(r);
    }
    /* on lumps: the map's error (against M = 512 on the same grid) falls
     * as the grid's texels shrink, at second order (interpolation across
     * the light's columns and trapezoids along them); N = 160 keeps the
     * map's texel level 0's on every grid (the view step, the diagonal
     * over N, is under a texel: bake.c's deep_layout) */
    for (int l = 0; l < 3; l++) {
        double prev = 0;
        for (int g = 0; g < 3; g++) {
            nb_volume *v = test_grid(20 << g, lumps);
            nb_scene s = test_scene(v, 5, 160);
            s.width = 32, s.height = 24, s.distance = 2.2, s.composite = NB_COMPOSITE_PHYSICAL;
            memcpy(s.light_dir, lights[l], sizeof s.light_dir);
            nb_renderer *r = test_renderer(NULL, 2, 16);
            s.light_steps = 512;
            float *conv = frame(r, &s, NULL);
            s.light = NB_LIGHT_DEEP;
            float *deep = frame(r, &s, NULL);
            double e;
            max_diff(deep, conv, (size_t)s.width * s.height * 4, &e);
            printf("lumps on %d^3, light (%g, %g, %g): the deep map's mean error %.2e\n", 20 << g,
                   lights[l][0], lights[l][1], lights[l][2], e);
            if (g > 0)
                CHECK(e < prev / 2.5, "light %d, %d^3: the deep map's error %g fell only from %g",
                      l, 20 << g, e, prev);
            prev = e;
            free(conv);
            free(deep);
            nb_renderer_destroy(r);
            nb_volume_destroy(v);
        }
    }
    nb_volume_destroy(box);
}

static void check_path(const char *kernel, image_diff d, void *user)
{
    const int path = *(const int *)user;
    CHECK(d.max <= 1.0 / 4096, "%s: %g from the reference's %s", kernel, d.max,
          path == NB_LIGHT_DEEP ? "deep map" : "light volume");
}

/* The float kernels read the light volume and the deep map as the
 * reference does. */
static void light_volume_kernels_match_the_reference(void)
{
    nb_volume *v = test_grid(40, lumps);
    nb_scene s = test_scene(v, 6, 64);
    s.light = NB_LIGHT_VOLUME;
    s.width = 32, s.height = 24, s.distance = 2.2;
    for (int path = NB_LIGHT_VOLUME; path <= NB_LIGHT_DEEP; path++) {
        s.light = path;
        free(each_kernel_vs_reference(&s, check_path, &path));
    }
    nb_volume_destroy(v);
}

/* Built once per light: the camera, the medium and the stage (of 5-7) do
 * not rebuild it; the light's direction, M and the shadow level do, and
 * for a deep map N (its texel follows the view step: bake.c). */
static void light_volume_is_kept_across_frames(void)
{
    nb_volume *v = test_grid(24, lumps);
    nb_scene s = test_scene(v, 5, 32);
    s.light = NB_LIGHT_VOLUME;
    s.width = 16, s.height = 12;
    nb_renderer *r = test_renderer(NULL, 2, 8);
    struct {
        const char *what;
        unsigned builds;
    } steps[] = { { "first", 1 },      { "yaw", 1 },         { "scattering", 1 },
                  { "stage 6", 1 },    { "light", 2 },       { "light steps", 3 },
                  { "shadow lod", 4 }, { "march", 4 },       { "volume again", 4 },
                  { "deep", 5 },       { "deep, pitch", 5 }, { "deep, N", 6 } };
    for (int i = 0; i < 12; i++) {
        switch (i) {
        case 1: s.yaw += 0.3; break;
        case 2: s.scattering[0] = s.scattering[1] = s.scattering[2] = 7; break;
        case 3: s.mode = 6; break;
        case 4: s.light_dir[0] += 0.2; break;
        case 5: s.light_steps = 9; break;
        case 6: s.shadow_lod = 1; break;
        case 7: s.light = NB_LIGHT_MARCH; break;
        case 8: s.light = NB_LIGHT_VOLUME; break;
        case 9: s.light = NB_LIGHT_DEEP; break;
        case 10: s.pitch += 0.2; break;
        case 11: s.steps = 8; break; /* the map's texel twice the grid's */
        }
        nb_frame_stats fs;
        free(frame(r, &s, &fs));
        nb_cache_counts c;
        nb_renderer_cache_counts(r, &c);
        CHECK(c.light == steps[i].builds, "%s: built the light volume %u times, want %u",
              steps[i].what, c.light, steps[i].builds);
        float *fresh = render_image(&s, NULL, 1, 32);
        float *again = frame(r, &s, NULL);
        CHECK(!memcmp(fresh, again, (size_t)s.width * s.height * 4 * sizeof *fresh),
              "%s: the kept light volume's frame differs from a fresh renderer's", steps[i].what);
        free(fresh);
        free(again);
    }
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* Skipping the pixels off the box's footprint changes none, from any
 * camera: near, far, inside the box, looking away, wide and narrow. */
static void footprint_drops_only_pixels_that_miss(void)
{
    nb_volume *v = test_grid(16, lumps);
    const double views[][4] = { /* distance, pitch, yaw (degrees), fov */
                                { 2.5, 15, 90, 90 }, { 12, 0, 0, 20 },     { 40, -30, 200, 10 },
                                { 0.4, 10, 30, 90 }, { 1.6, 80, 45, 150 }, { 1.05, 0, 0, 170 },
                                { 3, 89.9, 0, 60 },  { 6, 0, 45, 4 }
    };
    for (int i = 0; i < 8; i++)
        for (int mode = 1; mode <= 5; mode += 4) {
            nb_scene s = test_scene(v, mode, 16);
            s.width = 61, s.height = 47;
            s.distance = views[i][0], s.pitch = views[i][1] * PI / 180;
            s.yaw = views[i][2] * PI / 180, s.fov = views[i][3] * PI / 180;
            float *img[2];
            nb_frame_stats fs[2];
            for (int on = 0; on < 2; on++) {
                nb_renderer_desc d = { .threads = 2, .tile = 8, .no_skip = !on };
                nb_renderer *r;
                nb_err err;
                CHECK(nb_renderer_create(&d, &r, &err) == NB_OK, "%s", err.msg);
                img[on] = frame(r, &s, &fs[on]);
                nb_renderer_destroy(r);
            }
            CHECK(!memcmp(img[0], img[1], (size_t)s.width * s.height * 4 * sizeof(float)),
                  "view %d stage %d: the footprint changed the image", i, mode);
            CHECK(fs[0].rays == (uint64_t)s.width * s.height && fs[1].hits == fs[0].hits,
                  "view %d: %llu rays traced without the footprint, hits %llu and %llu", i,
                  (unsigned long long)fs[0].rays, (unsigned long long)fs[0].hits,
                  (unsigned long long)fs[1].hits);
            if (i == 1 || i == 2)
                CHECK(fs[1].rays < fs[0].rays / 2,
                      "view %d: the far box's footprint traced %llu "
                      "of %llu rays",
                      i, (unsigned long long)fs[1].rays, (unsigned long long)fs[0].rays);
            free(img[0]);
            free(img[1]);
        }
    nb_volume_destroy(v);
}

/* Ambient occlusion: a grid of ones is no occlusion, a grid of zeros no
 * ambient light (bit for bit); a grid over its own box is read there; the
 * computed one lies in (0, 1], darkest inside, and the float kernels read
 * both as the reference does. */
static nb_volume *filled(int n, uint8_t value, double half)
{
    uint8_t *t = malloc((size_t)n * n * n);
    memset(t, value, (size_t)n * n * n);
    const double lo[3] = { -half, -half, -half }, hi[3] = { half, half, half };
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_create(n, n, n, NB_U8, t, lo, hi, "ao", &v, &err) == NB_OK, "%s", err.msg);
    free(t);
    return v;
}

static int same_image(const float *a, const float *b, const nb_scene *s)
{
    return !memcmp(a, b, (size_t)s->width * s->height * 4 * sizeof *a);
}

static void ambient_occlusion_scales_the_ambient_light(void)
{
    nb_volume *v = test_grid(24, lumps), *ones = filled(4, 255, 1), *zeros = filled(3, 0, 1);
    nb_volume *big = filled(2, 255, 50); /* 1 wherever the cloud is */
    const nb_kernel *ks[8];
    int nk = float_kernels(ks);
    ks[nk++] = &nb_kernel_reference;
    for (int k = 0; k < nk; k++)
        for (int mode = 6; mode <= 7; mode++) {
            nb_scene s = test_scene(v, mode, 40);
            s.width = 20, s.height = 15, s.distance = 2.2;
            nb_renderer *r = test_renderer(ks[k]->name, 2, 8);
            float *plain = frame(r, &s, NULL);
            s.ambient_occlusion = NB_AO_GRID, s.ao_volume = ones;
            float *one = frame(r, &s, NULL);
            CHECK(same_image(plain, one, &s), "%s stage %d: occlusion 1 changed the image",
                  ks[k]->name, mode);
            s.ao_volume = zeros;
            float *zero = frame(r, &s, NULL);
            s.ambient_occlusion = NB_AO_OFF;
            s.ambient[0] = s.ambient[1] = s.ambient[2] = 0;
            float *dark = frame(r, &s, NULL);
            CHECK(same_image(zero, dark, &s), "%s stage %d: occlusion 0 is not ambient 0",
                  ks[k]->name, mode);
            CHECK(!same_image(plain, dark, &s), "%s stage %d: the ambient light did nothing",
                  ks[k]->name, mode);
            s = test_scene(v, mode, 40); /* occlusion 1 from a grid over its own, larger box */
            s.width = 20, s.height = 15, s.distance = 2.2;
            s.ambient_occlusion = NB_AO_GRID, s.ao_volume = big;
            float *wide = frame(r, &s, NULL);
            CHECK(same_image(plain, wide, &s),
                  "%s stage %d: a larger box of ones changed the "
                  "image",
                  ks[k]->name, mode);
            free(plain), free(one), free(zero), free(dark), free(wide);
            nb_renderer_destroy(r);
        }
    /* computed: within (0, 1], below 1 inside the lumps; kernels as the reference */
    nb_scene s = test_scene(v, 6, 48);
    s.width = 24, s.height = 18, s.distance = 2.2, s.ambient_occlusion = NB_AO_COMPUTE;
    float *ref = render_image(&s, "reference", 2, 16);
    for (int k = 0; k < nk - 1; k++) {
        nb_renderer *r = test_renderer(ks[k]->name, 2, 16);
        nb_frame_stats fs;
        float *img = frame(r, &s, &fs);
        const double worst = max_diff(img, ref, (size_t)s.width * s.height * 4, NULL);
        CHECK(worst <= 1.0 / 4096, "%s: computed occlusion %g from the reference's", ks[k]->name,
              worst);
        CHECK(fs.ao_ms > 0, "%s: no time computing occlusion", ks[k]->name);
        float *again = frame(r, &s, &fs);
        CHECK(fs.ao_ms == 0 && same_image(img, again, &s),
              "%s: the kept occlusion was "
              "computed again or differs",
              ks[k]->name);
        free(img), free(again);
        nb_renderer_destroy(r);
    }
    /* the ambient light alone: occlusion in (0, 1] darkens, never brightens */
    s.light_color[0] = s.light_color[1] = s.light_color[2] = 0;
    s.composite = NB_COMPOSITE_PHYSICAL;
    float *occluded = render_image(&s, NULL, 2, 16);
    s.ambient_occlusion = NB_AO_OFF;
    float *open = render_image(&s, NULL, 2, 16);
    int darker = 0;
    for (int i = 0; i < s.width * s.height; i++)
        for (int c = 0; c < 3; c++) {
            const float o = occluded[4 * i + c], p = open[4 * i + c];
            CHECK(o <= p + 1e-6f, "pixel %d: occlusion brightened %g to %g", i, p, o);
            darker += o < p - 1e-3f; /* visibly darker */
        }
    CHECK(darker > 0, "computed occlusion darkened no pixel");
    free(occluded), free(open);
    free(ref);
    nb_volume_destroy(v), nb_volume_destroy(ones), nb_volume_destroy(zeros), nb_volume_destroy(big);
}

/* The viewer's accumulation restarts when the light path, the occlusion
 * or the stopping changes: one pass after a change is that scene's first. */
static void accumulation_restarts_when_a_path_changes(void)
{
    nb_volume *v = test_grid(20, lumps), *ones = filled(2, 200, 1);
    nb_scene s = test_scene(v, 6, 24);
    s.width = 16, s.height = 12;
    nb_renderer *r = test_renderer(NULL, 2, 8);
    nb_render_extras ex = { .accumulate = 1 };
    float *px = malloc((size_t)s.width * s.height * 4 * sizeof *px);
    nb_err err;
    for (int step = 0; step < 4; step++) {
        for (int k = 0; k < 3; k++) /* passes of the scene before the change */
            CHECK(nb_render_ex(r, &s, px, &ex, &err) == NB_OK, "%s", err.msg);
        if (step == 0)
            s.light = NB_LIGHT_VOLUME;
        if (step == 1)
            s.ambient_occlusion = NB_AO_GRID, s.ao_volume = ones;
        if (step == 2)
            s.min_transmittance = 0.2;
        if (step == 3)
            s.light = NB_LIGHT_DEEP;
        CHECK(nb_render_ex(r, &s, px, &ex, &err) == NB_OK, "%s", err.msg);
        nb_frame_stats fs;
        nb_renderer_stats(r, &fs);
        CHECK(fs.passes == 1, "change %d: the accumulation went on (%d passes)", step, fs.passes);
        nb_renderer *fresh = test_renderer(NULL, 1, 32);
        float *one = malloc((size_t)s.width * s.height * 4 * sizeof *one);
        CHECK(nb_render_ex(fresh, &s, one, &ex, &err) == NB_OK, "%s", err.msg);
        CHECK(same_image(px, one, &s), "change %d: the first pass differs from a fresh one", step);
        free(one);
        nb_renderer_destroy(fresh);
    }
    free(px);
    nb_renderer_destroy(r);
    nb_volume_destroy(v), nb_volume_destroy(ones);
}

static const nb_case cases[] = {
    { "early_termination_stays_within_its_bound", early_termination_stays_within_its_bound },
    { "light_volume_matches_the_light_rays", light_volume_matches_the_light_rays },
    { "light_volume_kernels_match_the_reference", light_volume_kernels_match_the_reference },
    { "deep_shadow_map_converges", deep_shadow_map_converges },
    { "ambient_occlusion_scales_the_ambient_light", ambient_occlusion_scales_the_ambient_light },
    { "light_volume_is_kept_across_frames", light_volume_is_kept_across_frames },
    { "accumulation_restarts_when_a_path_changes", accumulation_restarts_when_a_path_changes },
    { "footprint_drops_only_pixels_that_miss", footprint_drops_only_pixels_that_miss },
};
NB_TEST_MAIN(cases)
