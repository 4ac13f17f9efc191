/* test_skip.c: empty-space skipping is lossless.
 *
 * The occupancy map against a brute-force count of what every fetch reads,
 * and whole frames with skipping on against off, bit for bit: every stage,
 * every kernel, the procedural cloud, a sparse grid where the jumps are
 * long, and the practice's data sets; step counts across the two-level
 * sums' block ends, shadow levels of detail, lights along the axes and at
 * grazing angles, a camera inside the box, passes, threads and tiles, and
 * the light volume baked only where density can read it. */
#include "internal.h"
#include "ktest.h"

/* A renderer with skipping on or off. */
static nb_renderer *renderer(const char *kernel, int threads, int tile, int skip)
{
    nb_renderer_desc d = { .threads = threads, .tile = tile, .kernel = kernel, .no_skip = !skip };
    nb_renderer *r = NULL;
    nb_err err;
    CHECK(nb_renderer_create(&d, &r, &err) == NB_OK, "%s", err.msg);
    return r;
}

/* Renders s with skipping on and off and checks every bit is the same;
 * returns the share of samples skipped (on). */
static double compare(const char *what, const nb_scene *s, const char *kernel, int threads,
                      int tile)
{
    const size_t n = (size_t)s->width * s->height * 4;
    float *img[2] = { malloc(n * sizeof(float)), malloc(n * sizeof(float)) };
    nb_frame_stats fs[2];
    for (int on = 0; on < 2; on++) {
        nb_renderer *r = renderer(kernel, threads, tile, on);
        nb_err err;
        if (!r || nb_render(r, s, img[on], &err) != NB_OK) {
            CHECK(0, "%s: %s", what, r ? err.msg : "no renderer");
            nb_renderer_destroy(r);
            free(img[0]), free(img[1]);
            return 0;
        }
        nb_renderer_stats(r, &fs[on]);
        nb_renderer_destroy(r);
    }
    size_t first = n;
    for (size_t i = 0; i < n && first == n; i++)
        if (memcmp(&img[0][i], &img[1][i], sizeof(float)))
            first = i;
    CHECK(first == n,
          "%s, %s, stage %d, N %d, M %d: skipping changed pixel %zu channel %zu "
          "(%.9g off, %.9g on)",
          what, kernel, s->mode, s->steps, s->light_steps, first / 4 % (n / 4), first % 4,
          first < n ? img[0][first] : 0.0, first < n ? img[1][first] : 0.0);
    CHECK(fs[0].skipped_samples == 0, "%s: skipping off skipped %llu samples", what,
          (unsigned long long)fs[0].skipped_samples);
    CHECK(fs[0].view_samples == fs[1].view_samples && fs[0].light_samples == fs[1].light_samples,
          "%s: the integral's sample counts differ with skipping", what);
    free(img[0]), free(img[1]);
    const double all = (double)(fs[1].view_samples + fs[1].light_samples);
    return all > 0 ? fs[1].skipped_samples / all : 0;
}

/* Every float kernel this CPU runs, and the reference. */
static int kernels(const char **names)
{
    int n = 0;
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++)
        names[n++] = (*k)->name;
    return n;
}

/* Scenes over v that reach the corners of the march: every stage at a few
 * step counts (1, and past the two-level sums' block of 256), shadow
 * levels, lights along axes and grazing, a camera inside the box, passes.
 * *least_skipped: the least share a float kernel skipped in stage 5 at
 * N = 64, M = 16. */
static void frames_over(const char *what, const nb_volume *v, int w, int h, double *least_skipped)
{
    const char *names[8];
    const int nk = kernels(names);
    *least_skipped = 1;
    for (int k = 0; k < nk; k++)
        for (int mode = 1; mode <= 7; mode++) {
            const int oracle = !strcmp(names[k], "reference");
            const int steps[][2] = { { 64, 16 }, { 1, 1 }, { 300, 7 }, { 9, 520 } };
            for (int i = 0; i < 4; i++) {
                if (!nb_stage_scatters(mode) && i == 3)
                    continue;
                nb_scene s = test_scene(v, mode, steps[i][0]);
                s.light_steps = steps[i][1];
                s.width = w, s.height = h;
                if (mode == 7) /* chromatic */
                    s.scattering[1] *= 0.5, s.absorption[2] *= 2;
                double f = compare(what, &s, names[k], 2, 16);
                if (mode == 5 && i == 0 && !oracle && f < *least_skipped)
                    *least_skipped = f;
            }
            if (!nb_stage_scatters(mode))
                continue;
            nb_scene s = test_scene(v, mode, 48);
            s.light_steps = 24;
            s.width = w, s.height = h;
            const double lights[][3] = {
                { 0, 1, 0 }, { 0, 0, -1 }, { 1, 0, 0 }, { 1, 1e-4, 0 }, { -0.3, 0.01, 0.95 }
            };
            for (int l = 0; l < 5; l++) {
                memcpy(s.light_dir, lights[l], sizeof s.light_dir);
                compare(what, &s, names[k], 1, 7);
            }
            const double lods[] = { 1, 1.5, 3 };
            for (int l = 0; l < 3; l++) {
                s.shadow_lod = lods[l];
                compare(what, &s, names[k], 2, 32);
            }
            s.shadow_lod = 0;
            s.light = NB_LIGHT_VOLUME; /* only the texels near density baked */
            compare(what, &s, names[k], 2, 16);
            s.light = NB_LIGHT_DEEP;
            compare(what, &s, names[k], 2, 16);
            s.light = NB_LIGHT_MARCH;
            s.distance = 0.3; /* inside the box */
            compare(what, &s, names[k], 2, 16);
            s.distance = 2.5, s.spp = 3;
            compare(what, &s, names[k], 3, 5);
        }
}

static nb_volume *procedural(void)
{
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    return v;
}

static void frames_are_the_same_on_the_procedural_cloud(void)
{
    nb_volume *v = procedural();
    double least;
    frames_over("procedural", v, 37, 29, &least);
    printf("share skipped, stage 5 at 64/16: %.3f\n", least);
    /* the view rays' skips: light rays at 16 steps are longer than half a
     * texel a step and check no occupancy (march_simd.h light_depth), so
     * their samples all count as fetched (0.021 of all samples measured;
     * 0 if skipping were off) */
    CHECK(least > 0.01, "skipping skipped only %.3f of stage 5's samples", least);
    nb_volume_destroy(v);
}

/* A ball of radius 0.15 at (0.3, -0.2, 0.1) in [-1, 1]^3: nearly all empty. */
static double ball(const double u[3])
{
    const double c[3] = { 0.65, 0.4, 0.55 };
    double r2 = 0;
    for (int a = 0; a < 3; a++)
        r2 += (u[a] - c[a]) * (u[a] - c[a]);
    return r2 < 0.075 * 0.075 ? 4 * (1 - r2 / (0.075 * 0.075)) : 0;
}

static void long_jumps_over_a_sparse_grid(void)
{
    nb_volume *v = test_grid(96, ball);
    const char *names[8];
    const int nk = kernels(names);
    for (int k = 0; k < nk; k++)
        for (int mode = 4; mode <= 7; mode++) {
            nb_scene s = test_scene(v, mode, 2000);
            s.light_steps = 600;
            s.width = 24, s.height = 18;
            s.distance = 1.6;
            double f = compare("ball", &s, names[k], 2, 8);
            /* the reference (the oracle) fetches every sample; the light
             * rays start in the ball, so less of them is empty */
            const double want = strcmp(names[k], "reference") ? mode == 4 ? 0.95 : 0.75 : 0;
            CHECK(f >= want, "%s stage %d: only %.3f skipped on a nearly empty grid", names[k],
                  mode, f);
            s.pitch = 30, s.yaw = 45, s.distance = 0.5; /* inside the box */
            compare("ball inside", &s, names[k], 2, 8);
        }
    nb_volume_destroy(v);
}

/* The map against every fetch: a brick is marked exactly when a fetch with
 * its lower corner there reads a non-zero texel. */
static void occupancy_marks_exactly_what_fetches_read(void)
{
    const int sizes[][3] = { { 40, 17, 33 }, { 1, 20, 3 }, { 2, 2, 2 }, { 16, 17, 1 } };
    for (int z = 0; z < 4; z++) {
        const int *n = sizes[z];
        const size_t count = (size_t)n[0] * n[1] * n[2];
        uint8_t *t = calloc(count + NB_GRID_PAD, 1);
        unsigned seed = 7u + (unsigned)z;
        for (int i = 0; i < 5; i++) { /* a few lone texels, the corners among them */
            seed = seed * 1664525u + 1013904223u;
            t[i == 0 ? 0 : i == 1 ? count - 1 : (seed >> 8) % count] = (uint8_t)(1 + i);
        }
        const double lo[3] = { 0, 0, 0 }, hi[3] = { 1, 2, 3 };
        nb_volume *v = NULL;
        nb_err err;
        CHECK(nb_volume_create(n[0], n[1], n[2], NB_U8, t, lo, hi, "lone", &v, &err) == NB_OK, "%s",
              err.msg);
        if (!v) {
            free(t);
            continue;
        }
        int nl;
        const nb_klevel *l = nb_volume_levels(v, &nl);
        const int B = 1 << l->oshift;
        uint8_t *want = calloc((size_t)l->onb[0] * l->onb[1] * l->onb[2], 1);
        int c[3], imax[3];
        for (int a = 0; a < 3; a++)
            imax[a] = n[a] > 1 ? n[a] - 2 : 0;
        for (c[2] = 0; c[2] <= imax[2]; c[2]++)
            for (c[1] = 0; c[1] <= imax[1]; c[1]++)
                for (c[0] = 0; c[0] <= imax[0]; c[0]++) {
                    int any = 0;
                    for (int q = 0; q < 8; q++) {
                        int x[3];
                        for (int a = 0; a < 3; a++)
                            x[a] = c[a] + ((q >> a & 1) && n[a] > 1);
                        any |= t[x[0] + (size_t)n[0] * (x[1] + (size_t)n[1] * x[2])] != 0;
                    }
                    want[c[0] / B +
                         (size_t)l->onb[0] * (c[1] / B + (size_t)l->onb[1] * (c[2] / B))] |=
                        (uint8_t)any;
                }
        long long full = 0;
        for (size_t b = 0; b < (size_t)l->onb[0] * l->onb[1] * l->onb[2]; b++) {
            CHECK(!l->occ[b] == !want[b], "%dx%dx%d: brick %zu is %d, want %d", n[0], n[1], n[2], b,
                  l->occ[b], want[b]);
            full += want[b] != 0;
        }
        nb_volume_info info;
        nb_volume_get_info(v, &info);
        CHECK(info.bricks == (long long)l->onb[0] * l->onb[1] * l->onb[2] &&
                  info.empty_bricks == info.bricks - full && info.brick == B,
              "%dx%dx%d: info says %lld of %lld bricks empty", n[0], n[1], n[2], info.empty_bricks,
              info.bricks);
        for (int k = 1; k < nl; k++)
            CHECK(l[k].occ != NULL, "level %d has no occupancy map", k);
        free(want);
        free(t);
        nb_volume_destroy(v);
    }
}

static void frames_on_a_data_set(const char *name, const nb_volume *v)
{
    double least;
    frames_over(name, v, 40, 30, &least);
    printf("%s: share skipped, stage 5 at 64/16: %.3f\n", name, least);
}

static void frames_are_the_same_on_the_data_sets(void) { each_data_set(frames_on_a_data_set); }

/* Renders s over volume a and over b (the same texels, another layout)
 * and checks every bit is the same. */
static void same_over(const char *what, nb_scene s, const nb_volume *a, const nb_volume *b,
                      const char *kernel)
{
    const size_t n = (size_t)s.width * s.height * 4;
    float *img[2] = { malloc(n * sizeof(float)), malloc(n * sizeof(float)) };
    for (int k = 0; k < 2; k++) {
        nb_renderer *r = renderer(kernel, 2, 16, 1);
        nb_err err;
        s.volume = k ? b : a;
        CHECK(r && nb_render(r, &s, img[k], &err) == NB_OK, "%s: %s", what,
              r ? err.msg : "no renderer");
        nb_renderer_destroy(r);
    }
    size_t first = n;
    for (size_t i = 0; i < n && first == n; i++)
        if (memcmp(&img[0][i], &img[1][i], sizeof(float)))
            first = i;
    CHECK(first == n, "%s, %s, stage %d, light path %d: pixel %zu channel %zu differs (%.9g, %.9g)",
          what, kernel, s.mode, (int)s.light, first / 4, first % 4, first < n ? img[0][first] : 0.0,
          first < n ? img[1][first] : 0.0);
    free(img[0]), free(img[1]);
}

/* Level 0 as bricks (nb_volume_brick) samples the texels the dense grid
 * does: every kernel, every stage, each light path, shadow levels, passes
 * and a camera inside the box give the same frames, bit for bit, on the
 * procedural cloud (8-bit: the AVX-512 kernel's pack, bricked too) and on
 * a float grid of odd sides (one of them a single texel). */
static void bricks_give_the_same_frames(void)
{
    nb_err err;
    nb_volume *dense[2] = { procedural(), NULL }, *bricked[2] = { procedural(), NULL };
    enum { NX = 37, NY = 1, NZ = 23 };
    static float t[NX * NY * NZ];
    unsigned h = 99;
    for (int i = 0; i < NX * NY * NZ; i++) {
        h = h * 1664525u + 1013904223u;
        t[i] = i % NX < 20 ? 0 : (float)(h >> 8) / (1 << 24); /* the low x empty */
    }
    const double lo[3] = { -1, -0.2, -0.8 }, hi[3] = { 1, 0.2, 0.8 };
    for (int k = 0; k < 2; k++)
        CHECK(nb_volume_create(NX, NY, NZ, NB_F32, t, lo, hi, "odd", k ? &bricked[1] : &dense[1],
                               &err) == NB_OK,
              "%s", err.msg);
    for (int v = 0; v < 2; v++)
        CHECK(bricked[v] && nb_volume_brick(bricked[v], &err) == NB_OK, "%s", err.msg);
    const char *names[8];
    const int nk = kernels(names);
    for (int v = 0; v < 2 && dense[v] && bricked[v]; v++) {
        for (int k = 0; k < nk; k++)
            for (int mode = 1; mode <= 7; mode++) {
                nb_scene s = test_scene(dense[v], mode, 40);
                s.light_steps = 12;
                s.width = 29, s.height = 23;
                if (mode == 7)
                    s.scattering[1] *= 0.5, s.absorption[2] *= 2;
                same_over(v ? "odd floats" : "procedural", s, dense[v], bricked[v], names[k]);
                if (!nb_stage_scatters(mode))
                    continue;
                const nb_light_path paths[] = { NB_LIGHT_VOLUME, NB_LIGHT_DEEP };
                for (int p = 0; p < 2; p++) {
                    s.light = paths[p];
                    same_over("a light grid", s, dense[v], bricked[v], names[k]);
                }
                s.light = NB_LIGHT_MARCH, s.shadow_lod = 1.5;
                same_over("shadow level 1.5", s, dense[v], bricked[v], names[k]);
                s.shadow_lod = 0, s.spp = 3, s.distance = 0.3;
                same_over("passes, inside", s, dense[v], bricked[v], names[k]);
            }
        nb_volume_destroy(dense[v]);
        nb_volume_destroy(bricked[v]);
    }
}

static const nb_case cases[] = {
    { "bricks_give_the_same_frames", bricks_give_the_same_frames },
    { "occupancy_marks_exactly_what_fetches_read", occupancy_marks_exactly_what_fetches_read },
    { "frames_are_the_same_on_the_procedural_cloud", frames_are_the_same_on_the_procedural_cloud },
    { "long_jumps_over_a_sparse_grid", long_jumps_over_a_sparse_grid },
    { "frames_are_the_same_on_the_data_sets", frames_are_the_same_on_the_data_sets },
};
NB_TEST_MAIN(cases)
