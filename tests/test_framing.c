/* test_framing.c: a volume opens framed (nb_volume_framing) and its
 * densities scale (nb_volume_scale_densities).
 *
 * The practice's boxes keep the practice's camera exactly (scale 1, the
 * origin); the rule's scale is the least power of two over a table of
 * radii; a volume moved far off the origin and made 2^k times larger
 * renders, framed, the image of the original (the reference kernel to
 * 1e-9, the float kernels to 1/4096), and the camera is never inside the
 * box; densities times s are sigma times s; the camera's target moves the
 * image as a translation of the whole scene does. */
#include "ktest.h"

static nb_volume *grid(const double lo[3], const double hi[3])
{
    enum { NX = 12, NY = 9, NZ = 10 };
    static uint8_t t[NX * NY * NZ];
    unsigned s = 777;
    for (int i = 0; i < NX * NY * NZ; i++) {
        s = s * 1664525u + 1013904223u;
        t[i] = (uint8_t)(s >> 24);
    }
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_create(NX, NY, NZ, NB_U8, t, lo, hi, "grid", &v, &err) == NB_OK, "%s", err.msg);
    return v;
}

/* The practice's four boxes (bunny, cloud, Disney cloud, procedural) and
 * the procedural cloud itself: scale 1, target 0, distance 2.5; an 8-bit
 * grid's densities kept. */
static void the_practice_keeps_its_camera(void)
{
    const double half[][3] = {
        { 1, 1, 1 }, { 2, 1, 1 }, { 1.26, 0.86, 1.54 }, { 1.28, 0.64, 1.28 }
    };
    for (int b = 0; b < 4; b++) {
        /* the Disney cloud's box as its header makes it: -1.25 - 0.01 .. */
        const double lo[3] = { -half[b][0], -half[b][1] + 1e-17, -half[b][2] },
                     hi[3] = { half[b][0], half[b][1], half[b][2] * (1 + 1e-16) };
        nb_volume *v = grid(lo, hi);
        nb_framing f;
        nb_volume_framing(v, &f);
        printf("box %d: scale %g, target (%g, %g, %g), distance %g\n", b, f.scale, f.target[0],
               f.target[1], f.target[2], f.distance);
        CHECK(f.scale == 1 && f.distance == 2.5 && f.target[0] == 0 && f.target[1] == 0 &&
                  f.target[2] == 0,
              "box %d: scale %g, distance %g, target (%g, %g, %g)", b, f.scale, f.distance,
              f.target[0], f.target[1], f.target[2]);
        nb_volume_destroy(v);
    }
    nb_volume *p;
    nb_err err;
    CHECK(nb_volume_procedural(&p, &err) == NB_OK, "%s", err.msg);
    nb_framing f;
    nb_volume_framing(p, &f);
    CHECK(f.scale == 1 && f.distance == 2.5 && !f.target[0] && !f.target[1] && !f.target[2] &&
              f.dense == 1 && !f.own_units && f.density == 1, /* 8-bit: its values kept */
          "procedural: scale %g, density factor %g", f.scale, f.density);
    nb_volume_destroy(p);
}

/* The least power of two k with R <= sqrt(6) k, over radii from 1e-6 to
 * 1e29, and the camera outside the bounding sphere (distance / R 1.02 ..
 * 2.04) while the distance is under NB_DISTANCE_MAX. */
static void the_scale_is_the_least_power_of_two(void)
{
    for (double R = 1e-6; R < 1e29; R *= 3.7) {
        const double h = R / sqrt(3.0);
        const double lo[3] = { 5 - h, -h, -h }, hi[3] = { 5 + h, h, h };
        nb_volume *v = grid(lo, hi);
        nb_framing f;
        nb_volume_framing(v, &f);
        const double r = sqrt(3.0) * h, k = f.scale;
        CHECK(r <= sqrt(6.0) * k * (1 + 1e-12) && r > sqrt(6.0) * k / 2 &&
                  frexp(k, &(int){ 0 }) == 0.5,
              "R %g: scale %g", r, k);
        if (2.5 * k <= NB_DISTANCE_MAX)
            CHECK(f.distance == 2.5 * k && f.distance > r, "R %g: distance %g", r, f.distance);
        else
            CHECK(f.distance == NB_DISTANCE_MAX, "R %g: distance %g", r, f.distance);
        CHECK(f.target[0] == 0.5 * lo[0] + 0.5 * hi[0] || fabs(f.target[0] - 5) <= 1e-9 * h,
              "R %g: target x %g", r, f.target[0]);
        nb_volume_destroy(v);
    }
}

/* The scene that frames v as the CLI does: target, distance, densities. */
static void framed_scene(nb_volume *v, int mode, nb_scene *s)
{
    nb_framing f;
    nb_volume_framing(v, &f);
    nb_err err;
    if (f.density != 1)
        CHECK(nb_volume_scale_densities(v, f.density, &err) == NB_OK, "%s", err.msg);
    nb_scene_defaults(s, mode);
    s->volume = v;
    s->width = 32, s->height = 24;
    memcpy(s->target, f.target, sizeof s->target);
    s->distance = f.distance;
}

/* A box 2^5 times the Disney cloud's, moved to (1000, -70, 3000): framed,
 * the same image as the original's (every stage that marches, every
 * kernel). */
static void a_moved_larger_box_renders_the_same(void)
{
    const double lo[3] = { -1.26, -0.86, -1.54 }, hi[3] = { 1.26, 0.86, 1.54 };
    const double off[3] = { 1000, -70, 3000 };
    double lo2[3], hi2[3];
    for (int a = 0; a < 3; a++)
        lo2[a] = 32 * lo[a] + off[a], hi2[a] = 32 * hi[a] + off[a];
    printf("| stage | kernel | max abs diff from the unmoved |\n|---|---|---:|\n");
    const char *kernels[] = { "reference", "scalar", "avx2", "avx512" };
    for (int mode = 4; mode <= 7; mode++) {
        nb_volume *a = grid(lo, hi), *b = grid(lo2, hi2);
        nb_scene sa, sb;
        framed_scene(a, mode, &sa);
        framed_scene(b, mode, &sb);
        CHECK(sb.distance == 80, "distance %g", sb.distance);
        for (int k = 0; k < 4; k++) {
            if (k > 0 && !nb_kernel_find(kernels[k], NULL))
                continue;
            float *ia = render_image(&sa, kernels[k], 2, 8),
                  *ib = render_image(&sb, kernels[k], 2, 8);
            if (ia && ib) {
                image_diff d = diff_images(ib, ia, (size_t)32 * 24 * 4);
                printf("| %d | %s | %.2e |\n", mode, kernels[k], d.max);
                CHECK(!d.nonfinite && d.max <= (k ? 1.0 / 4096 : 1e-9), "stage %d, %s: %g", mode,
                      kernels[k], d.max);
            }
            free(ia);
            free(ib);
        }
        nb_volume_destroy(a);
        nb_volume_destroy(b);
    }
}

/* A float grid in its own units: 99.9% of its non-zero densities under
 * dense, a power of two; past 1/4 .. 4 its default density factor brings
 * them to 1 (a simulation's 0..50, a thin fog's 0..0.01), within it
 * nothing changes (8-bit grids: the_practice_keeps_its_camera).  A texel
 * in 2000 a hundred times denser does not move it. */
static void own_units_are_brought_to_the_practice(void)
{
    enum { N = 4000 };
    static float t[N];
    const double lo[3] = { -1, -1, -1 }, hi[3] = { 1, 1, 1 };
    const struct {
        double top, dense, density;
    } rows[] = { { 50, 64, 1.0 / 64 }, { 0.01, 1.0 / 64, 64 }, { 0.9, 1, 1 }, { 3.5, 4, 1 } };
    for (int r = 0; r < 4; r++) {
        for (int i = 0; i < N; i++) /* 0 .. top, a zero in ten, one in 2000 100 x top */
            t[i] = i % 10 ? (float)(rows[r].top * (i % 97) / 96.0) : 0.0f;
        t[7] = t[1999] = (float)(100 * rows[r].top);
        nb_volume *v = NULL;
        nb_err err;
        CHECK(nb_volume_create(20, 20, 10, NB_F32, t, lo, hi, "own", &v, &err) == NB_OK, "%s",
              err.msg);
        nb_framing f;
        nb_volume_framing(v, &f);
        printf("densities 0 .. %g: dense %g, own units %d, density factor %g\n", rows[r].top,
               f.dense, f.own_units, f.density);
        CHECK(f.dense == rows[r].dense && f.density == rows[r].density, "0 .. %g: dense %g, %g",
              rows[r].top, f.dense, f.density);
        nb_volume_destroy(v);
    }
}

/* Densities times s render as sigma_a and sigma_s times s (stages 4-7's
 * media: sigma rho); a scale that would pass NB_DENSITY_MAX, or is not a
 * positive number, is refused and changes nothing. */
static void densities_scale_as_sigma_does(void)
{
    const double lo[3] = { -1, -1, -1 }, hi[3] = { 1, 1, 1 };
    for (int mode = 4; mode <= 6; mode++) {
        nb_volume *a = grid(lo, hi), *b = grid(lo, hi);
        nb_err err;
        CHECK(nb_volume_scale_densities(b, 0.25, &err) == NB_OK, "%s", err.msg);
        nb_scene sa, sb;
        nb_scene_defaults(&sa, mode);
        sa.volume = a, sa.width = 32, sa.height = 24;
        for (int c = 0; c < 3; c++)
            sa.absorption[c] *= 0.25, sa.scattering[c] *= 0.25;
        sb = sa;
        sb.volume = b;
        for (int c = 0; c < 3; c++)
            sb.absorption[c] *= 4, sb.scattering[c] *= 4;
        float *ia = render_image(&sa, "reference", 2, 8),
              *ib = render_image(&sb, "reference", 2, 8);
        if (ia && ib) {
            image_diff d = diff_images(ib, ia, (size_t)32 * 24 * 4);
            CHECK(d.max <= 1e-12, "stage %d: %g", mode, d.max);
        }
        free(ia);
        free(ib);
        nb_volume_info i0, i1;
        nb_volume_get_info(b, &i0);
        const double bad[] = { 0, -1, NAN, INFINITY, 1e21 };
        for (int k = 0; k < 5; k++)
            CHECK(nb_volume_scale_densities(b, bad[k], &err) != NB_OK && strstr(err.msg, "grid"),
                  "scale %g accepted", bad[k]);
        nb_volume_get_info(b, &i1);
        CHECK(i0.vmax == i1.vmax && i0.vmax <= 0.25, "vmax %g then %g", i0.vmax, i1.vmax);
        nb_volume_destroy(a);
        nb_volume_destroy(b);
    }
}

/* The target moves the camera with it: a box moved by t, seen from target
 * t, is the unmoved box's image (reference kernel), and a target out of
 * range is refused. */
static void the_target_moves_the_camera(void)
{
    const double lo[3] = { -1, -0.7, -0.9 }, hi[3] = { 1, 0.7, 0.9 }, t[3] = { 4, -2, 8 };
    const double lo2[3] = { lo[0] + t[0], lo[1] + t[1], lo[2] + t[2] },
                 hi2[3] = { hi[0] + t[0], hi[1] + t[1], hi[2] + t[2] };
    nb_volume *a = grid(lo, hi), *b = grid(lo2, hi2);
    nb_scene sa, sb;
    nb_scene_defaults(&sa, 5);
    sa.volume = a, sa.width = 32, sa.height = 24;
    sb = sa;
    sb.volume = b;
    memcpy(sb.target, t, sizeof t);
    float *ia = render_image(&sa, "reference", 1, 8), *ib = render_image(&sb, "reference", 1, 8);
    if (ia && ib) {
        image_diff d = diff_images(ib, ia, (size_t)32 * 24 * 4);
        CHECK(d.max <= 1e-9, "moved by the target: %g", d.max);
    }
    free(ia);
    free(ib);
    nb_err err;
    sb.target[1] = 2e30;
    CHECK(nb_scene_validate(&sb, &err) != NB_OK && strstr(err.msg, "--look-at"), "%s", err.msg);
    sb.target[1] = NAN;
    CHECK(nb_scene_validate(&sb, &err) != NB_OK, "a NaN target accepted");
    nb_volume_destroy(a);
    nb_volume_destroy(b);
}

static const nb_case cases[] = {
    { "the_practice_keeps_its_camera", the_practice_keeps_its_camera },
    { "the_scale_is_the_least_power_of_two", the_scale_is_the_least_power_of_two },
    { "a_moved_larger_box_renders_the_same", a_moved_larger_box_renders_the_same },
    { "own_units_are_brought_to_the_practice", own_units_are_brought_to_the_practice },
    { "densities_scale_as_sigma_does", densities_scale_as_sigma_does },
    { "the_target_moves_the_camera", the_target_moves_the_camera },
};
NB_TEST_MAIN(cases)
