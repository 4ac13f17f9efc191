/* test_sample.c: the texel-centre rule, clamping and the mip pyramid,
 * against the texels themselves and OpenGL's formula for GL_LINEAR with
 * CLAMP_TO_EDGE (written here independently of the kernels). */
#include "ktest.h"

enum { NX = 5, NY = 3, NZ = 4 };

static unsigned rng = 777;
static unsigned next(void)
{
    rng = rng * 1664525u + 1013904223u;
    return rng >> 8;
}

/* A grid with distinct random texels in the box [0, NX] x [0, NY] x [0, NZ]
 * (texel (i, j, k) centred at (i + 0.5, j + 0.5, k + 0.5)). */
static nb_volume *make_grid(uint8_t *t)
{
    for (int i = 0; i < NX * NY * NZ; i++)
        t[i] = (uint8_t)(next() & 255);
    const double lo[3] = { 0, 0, 0 }, hi[3] = { NX, NY, NZ };
    nb_volume *v;
    nb_err err;
    nb_status s = nb_volume_create(NX, NY, NZ, NB_U8, t, lo, hi, "grid", &v, &err);
    CHECK(s == NB_OK, "%s", err.msg);
    return v;
}

/* OpenGL 4.6, 8.14.2: u clamped to [1/2n, 1 - 1/2n] by CLAMP_TO_EDGE, then
 * i0 = floor(u n - 1/2), i1 = i0 + 1, each index clamped to [0, n - 1]. */
static double gl_linear(const double *texels, const int n[3], const double u[3])
{
    int i0[3], i1[3];
    double w[3];
    for (int a = 0; a < 3; a++) {
        double lo = 0.5 / n[a], hi = 1 - 0.5 / n[a], uc = u[a] < lo ? lo : u[a] > hi ? hi : u[a];
        double x = uc * n[a] - 0.5;
        i0[a] = (int)floor(x);
        w[a] = x - i0[a];
        i1[a] = i0[a] + 1;
        i0[a] = i0[a] < 0 ? 0 : i0[a] > n[a] - 1 ? n[a] - 1 : i0[a];
        i1[a] = i1[a] < 0 ? 0 : i1[a] > n[a] - 1 ? n[a] - 1 : i1[a];
    }
    double sum = 0;
    for (int c = 0; c < 8; c++) {
        int x = c & 1 ? i1[0] : i0[0], y = c & 2 ? i1[1] : i0[1], z = c & 4 ? i1[2] : i0[2];
        double wt =
            (c & 1 ? w[0] : 1 - w[0]) * (c & 2 ? w[1] : 1 - w[1]) * (c & 4 ? w[2] : 1 - w[2]);
        sum += wt * texels[x + n[0] * (y + n[1] * z)];
    }
    return sum;
}

/* The float kernels' sampler at p (p in lane 5 of 7 points, the other
 * points elsewhere): the value furthest from the reference's. */
static double sample_f(const nb_volume *v, double lod, const double p[3])
{
    nb_scene s;
    nb_scene_defaults(&s, 5);
    s.volume = v;
    nb_kscene *ks = malloc(sizeof *ks);
    CHECK(nb_kscene_setup(&s, ks, 1, NULL) == NB_OK, "kernels' scene");
    float pts[7][3];
    for (int i = 0; i < 7; i++)
        for (int a = 0; a < 3; a++)
            pts[i][a] = i == 5 ? (float)p[a] : (float)(i * 0.37 - 1.1);
    const nb_kernel *k[8];
    int nk = float_kernels(k);
    double want = nb_volume_sample(v, lod, p), worst = want;
    for (int i = 0; i < nk; i++) {
        float out[7];
        k[i]->sample(ks, (float)lod, 7, (const float(*)[3])pts, out);
        if (fabs(out[5] - want) >= fabs(worst - want))
            worst = out[5];
    }
    free(ks);
    return worst;
}

static void texel_centres_are_texels(void)
{
    uint8_t t[NX * NY * NZ];
    nb_volume *v = make_grid(t);
    for (int k = 0; k < NZ; k++)
        for (int j = 0; j < NY; j++)
            for (int i = 0; i < NX; i++) {
                const double p[3] = { i + 0.5, j + 0.5, k + 0.5 };
                double want = t[i + NX * (j + NY * k)] / 255.0;
                CHECK_NEAR(nb_volume_sample(v, 0, p), want, 1e-15, "texel %d %d %d", i, j, k);
                CHECK_NEAR(sample_f(v, 0, p), want, 3e-7, "float, texel %d %d %d", i, j, k);
            }
    nb_volume_destroy(v);
}

static void midpoints_are_means(void)
{
    uint8_t t[NX * NY * NZ];
    nb_volume *v = make_grid(t);
#define T(i, j, k) (t[(i) + NX * ((j) + NY * (k))] / 255.0)
    for (int k = 0; k + 1 < NZ; k++)
        for (int j = 0; j + 1 < NY; j++)
            for (int i = 0; i + 1 < NX; i++) {
                const double px[3] = { i + 1.0, j + 0.5, k + 0.5 };
                CHECK_NEAR(nb_volume_sample(v, 0, px), (T(i, j, k) + T(i + 1, j, k)) / 2, 1e-15,
                           "x");
                const double py[3] = { i + 0.5, j + 1.0, k + 0.5 };
                CHECK_NEAR(nb_volume_sample(v, 0, py), (T(i, j, k) + T(i, j + 1, k)) / 2, 1e-15,
                           "y");
                const double pz[3] = { i + 0.5, j + 0.5, k + 1.0 };
                CHECK_NEAR(nb_volume_sample(v, 0, pz), (T(i, j, k) + T(i, j, k + 1)) / 2, 1e-15,
                           "z");
                const double pc[3] = { i + 1.0, j + 1.0, k + 1.0 };
                double mean = (T(i, j, k) + T(i + 1, j, k) + T(i, j + 1, k) + T(i + 1, j + 1, k) +
                               T(i, j, k + 1) + T(i + 1, j, k + 1) + T(i, j + 1, k + 1) +
                               T(i + 1, j + 1, k + 1)) /
                              8;
                CHECK_NEAR(nb_volume_sample(v, 0, pc), mean, 1e-15, "corner");
                CHECK_NEAR(sample_f(v, 0, pc), mean, 3e-7, "float corner");
            }
    nb_volume_destroy(v);
}

static void outside_the_centres_clamps(void)
{
    uint8_t t[NX * NY * NZ];
    nb_volume *v = make_grid(t);
    /* Points between the box face and the first centre, and far outside. */
    const double xs[] = { -100, -0.5, 0, 0.2, 0.5 };
    for (unsigned a = 0; a < sizeof xs / sizeof xs[0]; a++) {
        const double lo[3] = { xs[a], xs[a], xs[a] };
        const double hi[3] = { NX - xs[a], NY - xs[a], NZ - xs[a] };
        CHECK_NEAR(nb_volume_sample(v, 0, lo), T(0, 0, 0), 1e-15, "low corner at %g", xs[a]);
        CHECK_NEAR(nb_volume_sample(v, 0, hi), T(NX - 1, NY - 1, NZ - 1), 1e-15, "high corner");
        const double edge[3] = { xs[a], 1.5, 2.5 };
        CHECK_NEAR(nb_volume_sample(v, 0, edge), T(0, 1, 2), 1e-15, "face at %g", xs[a]);
    }
    nb_volume_destroy(v);
#undef T
}

static void matches_opengl_everywhere(void)
{
    uint8_t t[NX * NY * NZ];
    nb_volume *v = make_grid(t);
    double texels[NX * NY * NZ];
    for (int i = 0; i < NX * NY * NZ; i++)
        texels[i] = t[i] / 255.0;
    const int n[3] = { NX, NY, NZ };
    for (int s = 0; s < 20000; s++) {
        double p[3], u[3];
        for (int a = 0; a < 3; a++) {
            u[a] = next() * (1.4 / 16777216.0) - 0.2; /* some outside [0, 1] */
            p[a] = u[a] * n[a];
        }
        double want = gl_linear(texels, n, u);
        CHECK_NEAR(nb_volume_sample(v, 0, p), want, 1e-14, "at u = %g %g %g", u[0], u[1], u[2]);
        CHECK_NEAR(sample_f(v, 0, p), want, 2e-6, "float at u = %g %g %g", u[0], u[1], u[2]);
    }
    nb_volume_destroy(v);
}

/* Mip levels: sizes max(1, floor(n / 2)), texels the mean of the 2x2x2 block
 * 2j, 2j + 1 of the level below, the last index clamped. */
static void check_pyramid(int nx, int ny, int nz, int want_levels)
{
    size_t count = (size_t)nx * ny * nz;
    uint8_t *t = malloc(count);
    for (size_t i = 0; i < count; i++)
        t[i] = (uint8_t)(next() & 255);
    const double lo[3] = { -1, -2, -3 }, hi[3] = { 1, 2, 3 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(nx, ny, nz, NB_U8, t, lo, hi, "pyr", &v, &err) == NB_OK, "%s", err.msg);
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    CHECK(info.levels == want_levels, "%dx%dx%d: %d levels, want %d", nx, ny, nz, info.levels,
          want_levels);
    int below[3] = { nx, ny, nz };
    for (int l = 1; l < info.levels; l++) {
        int sz[3];
        nb_volume_level_size(v, l, sz);
        for (int a = 0; a < 3; a++)
            CHECK(sz[a] == (below[a] / 2 > 1 ? below[a] / 2 : 1), "level %d axis %d: %d", l, a,
                  sz[a]);
        for (int k = 0; k < sz[2]; k++)
            for (int j = 0; j < sz[1]; j++)
                for (int i = 0; i < sz[0]; i++) {
                    double sum = 0;
                    for (int c = 0; c < 8; c++) {
                        int x = 2 * i + (c & 1), y = 2 * j + (c >> 1 & 1), z = 2 * k + (c >> 2);
                        x = x < below[0] ? x : below[0] - 1;
                        y = y < below[1] ? y : below[1] - 1;
                        z = z < below[2] ? z : below[2] - 1;
                        sum += nb_volume_texel(v, l - 1, x, y, z);
                    }
                    CHECK_NEAR(nb_volume_texel(v, l, i, j, k), sum / 8, 1e-6, "level %d (%d %d %d)",
                               l, i, j, k);
                }
        memcpy(below, sz, sizeof below);
    }
    CHECK(below[0] == 1 && below[1] == 1 && below[2] == 1, "the top level is not 1x1x1");
    nb_volume_destroy(v);
    free(t);
}

static void mip_levels_average(void)
{
    check_pyramid(5, 3, 4, 3);      /* odd sizes: 5x3x4 -> 2x1x2 -> 1x1x1 */
    check_pyramid(1, 7, 1, 3);      /* 1 x N x 1 */
    check_pyramid(126, 86, 154, 8); /* the Disney cloud's grid */
    check_pyramid(1, 1, 1, 1);
}

static void one_texel_grid_is_constant(void)
{
    const uint8_t t[1] = { 200 };
    const double lo[3] = { -1, -1, -1 }, hi[3] = { 1, 1, 1 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(1, 1, 1, NB_U8, t, lo, hi, "one", &v, &err) == NB_OK, "%s", err.msg);
    const double ps[][3] = { { 0, 0, 0 }, { -5, 7, 0.3 }, { 1, 1, 1 } };
    for (int i = 0; i < 3; i++) {
        CHECK_NEAR(nb_volume_sample(v, 0, ps[i]), 200 / 255.0, 1e-15, "point %d", i);
        CHECK_NEAR(nb_volume_sample(v, 3.5, ps[i]), 200 / 255.0, 1e-15, "lod 3.5, point %d", i);
        CHECK_NEAR(sample_f(v, 0, ps[i]), 200 / 255.0, 1e-7, "float, point %d", i);
    }
    nb_volume_destroy(v);
}

/* A fractional level blends the two nearest levels linearly; past the top
 * it is the top level; level k alone is level k's own trilinear sample. */
static void fractional_levels_blend(void)
{
    uint8_t t[8 * 8 * 8];
    for (int i = 0; i < 512; i++)
        t[i] = (uint8_t)(next() & 255);
    const double lo[3] = { 0, 0, 0 }, hi[3] = { 8, 8, 8 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(8, 8, 8, NB_U8, t, lo, hi, "blend", &v, &err) == NB_OK, "%s", err.msg);
    for (int s = 0; s < 200; s++) {
        double p[3] = { next() * (8.0 / 16777216.0), next() * (8.0 / 16777216.0),
                        next() * (8.0 / 16777216.0) };
        double l0 = nb_volume_sample(v, 0, p), l1 = nb_volume_sample(v, 1, p),
               l2 = nb_volume_sample(v, 2, p), l3 = nb_volume_sample(v, 3, p);
        CHECK_NEAR(nb_volume_sample(v, 0.25, p), 0.75 * l0 + 0.25 * l1, 1e-14, "lod 0.25");
        CHECK_NEAR(nb_volume_sample(v, 1.5, p), 0.5 * l1 + 0.5 * l2, 1e-14, "lod 1.5");
        CHECK_NEAR(nb_volume_sample(v, 9, p), l3, 1e-15, "past the top");
        CHECK_NEAR(sample_f(v, 1.5, p), 0.5 * l1 + 0.5 * l2, 1e-6, "float lod 1.5");
        /* Level 1 from its own centres: texel size 2, centre of (i,j,k) at 2i + 1. */
        int i = (int)(p[0] / 2), j = (int)(p[1] / 2), k = (int)(p[2] / 2);
        const double c[3] = { 2 * i + 1, 2 * j + 1, 2 * k + 1 };
        CHECK_NEAR(nb_volume_sample(v, 1, c), nb_volume_texel(v, 1, i, j, k), 1e-7,
                   "level 1 centre");
    }
    nb_volume_destroy(v);
}

static const nb_case cases[] = {
    { "texel_centres_are_texels", texel_centres_are_texels },
    { "midpoints_are_means", midpoints_are_means },
    { "outside_the_centres_clamps", outside_the_centres_clamps },
    { "matches_opengl_everywhere", matches_opengl_everywhere },
    { "mip_levels_average", mip_levels_average },
    { "one_texel_grid_is_constant", one_texel_grid_is_constant },
    { "fractional_levels_blend", fractional_levels_blend },
};
NB_TEST_MAIN(cases)
