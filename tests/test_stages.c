/* test_stages.c: docs/spec.md's stages against their closed forms, through the
 * double reference march and the scalar float one. */
#include "ktest.h"

#define PI NB_PI
static const double B[3] = { 0.6, 0.8, 1.0 };

#define grid test_grid

static double c_half(const double u[3])
{
    (void)u;
    return 0.5;
}
static double c_one(const double u[3])
{
    (void)u;
    return 1.0;
}
static double ramp_x(const double u[3]) { return 0.25 + 0.5 * u[0]; }
static double ramp_xz(const double u[3]) { return u[0] * u[2]; } /* exact in float for n = 16 */
static double wavy(const double u[3]) { return 0.5 + 0.5 * sin(12 * u[0]) * cos(9 * u[2]); }

/* A stage's default scene (ktest.h); a case sets other fields on it, then
 * takes the kernels' view with kscene(). */
#define scene test_scene

static void grey(double v[3], double x) { v[0] = v[1] = v[2] = x; }

static void kscene(const nb_scene *s, nb_kscene *ks)
{
    nb_err err;
    CHECK(nb_scene_validate(s, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_kscene_setup(s, ks, 1, NULL) == NB_OK, "kernels' scene");
}

/* The kernels' view of a stage's default scene. */
static void default_kscene(const nb_volume *v, int mode, int steps, nb_kscene *ks)
{
    nb_scene s = scene(v, mode, steps);
    kscene(&s, ks);
}

static void trace2(const nb_kscene *ks, const double o[3], const double d[3], double ref[4],
                   float f32[4]);

/* trace2 on scene s. */
static void trace_scene(const nb_scene *s, const double o[3], const double d[3], double ref[4],
                        float f32[4])
{
    nb_kscene ks;
    kscene(s, &ks);
    trace2(&ks, o, d, ref, f32);
}

/* An oblique ray through the box, for the varying grids. */
static const double mo[3] = { -2.5, 0.3, -1.1 }, md[3] = { 0.8, 0.0, 0.6 };

/* The reference along one ray (the interval from the slab test), and every
 * float kernel along it, in lanes 0, 3 and 13: f32 gets the one that
 * strays furthest from the reference. */
static void trace2(const nb_kscene *ks, const double o[3], const double d[3], double ref[4],
                   float f32[4])
{
    double t0, t1;
    int hit = nb_ray_box(o, d, ks->bmin, ks->bmax, &t0, &t1);
    nb_ref_trace(ks, o, d, t0, t1, hit, ref);
    const nb_kernel *ks_[8];
    int nk = float_kernels(ks_);
    double worst = -1;
    const int lanes[] = { 0, 3, 13 };
    for (int k = 0; k < nk; k++)
        for (int l = 0; l < 3; l++) {
            float f[4];
            kernel_trace(ks_[k], ks, o, d, t0, t1, hit, lanes[l], f);
            double e = 0;
            for (int c = 0; c < 4; c++)
                e = fmax(e, isnan(f[c]) ? INFINITY : fabs(f[c] - ref[c]) / (1e-30 + fabs(ref[c])));
            if (e > worst) {
                worst = e;
                memcpy(f32, f, 4 * sizeof *f);
            }
        }
}

static const double ox[3] = { -3, 0.2, -0.3 }, dx[3] = { 1, 0, 0 }; /* chord 2 */

static void stage1_is_the_chord_over_4(void)
{
    nb_volume *v = grid(4, c_half);
    nb_kscene ks;
    default_kscene(v, 1, 64, &ks);
    /* rows: a ray, and its chord (0: a miss) */
    static const struct {
        const char *what;
        double o[3], d[3], chord;
    } rows[] = {
        { "across, along x", { -3, 0.2, -0.3 }, { 1, 0, 0 }, 2 },
        { "from inside: exits at y = 1", { 0, 0, 0 }, { 0.6, 0.8, 0 }, 1.25 },
        { "from a face, inward", { -1, 0.5, 0.5 }, { 1, 0, 0 }, 2 },
        { "a miss above the box", { -3, 2, 0 }, { 1, 0, 0 }, 0 },
        { "a miss behind the camera", { 3, 0, 0 }, { 1, 0, 0 }, 0 },
    };
    for (unsigned i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        double r[4];
        float f[4];
        trace2(&ks, rows[i].o, rows[i].d, r, f);
        if (rows[i].chord > 0) {
            for (int c = 0; c < 3; c++) {
                CHECK_NEAR(r[c], rows[i].chord / 4, 1e-15, "%s, channel %d", rows[i].what, c);
                CHECK_NEAR(f[c], rows[i].chord / 4, 1e-6, "float: %s, channel %d", rows[i].what, c);
            }
            CHECK(r[3] == 1 && f[3] == 1, "%s: alpha %g, float %g", rows[i].what, r[3], f[3]);
        } else {
            for (int c = 0; c < 3; c++)
                CHECK(r[c] == B[c] && f[c] == (float)B[c],
                      "%s: channel %d is %g, float %g, not "
                      "the background",
                      rows[i].what, c, r[c], f[c]);
            CHECK(r[3] == 0 && f[3] == 0, "%s: alpha %g, float %g", rows[i].what, r[3], f[3]);
        }
    }
    nb_volume_destroy(v);
}

static void stage2_is_one_minus_exp(void)
{
    nb_volume *v = grid(4, c_half);
    const double sas[] = { 1e-6, 0.1, 1, 7, 300 };
    for (unsigned i = 0; i < sizeof sas / sizeof sas[0]; i++) {
        nb_scene s = scene(v, 2, 64);
        grey(s.absorption, sas[i]);
        double r[4];
        float f[4];
        trace_scene(&s, ox, dx, r, f);
        double a = -expm1(-2 * sas[i]);
        CHECK_REL(r[3], a, 1e-14, "sigma_a %g", sas[i]);
        CHECK_REL(f[3], a, 1e-6, "float, sigma_a %g", sas[i]);
        CHECK_NEAR(r[0], 1 * a + B[0] * (1 - a), 1e-15, "red, sigma_a %g", sas[i]);
        CHECK_NEAR(r[1], 0.5 * a + B[1] * (1 - a), 1e-15, "green, sigma_a %g", sas[i]);
    }
    nb_volume_destroy(v);
}

static void stage4_on_a_constant_grid_is_stage2(void)
{
    nb_volume *v = grid(4, c_one);
    const int steps[] = { 1, 7, 64, 1000 };
    for (unsigned i = 0; i < 4; i++) {
        nb_scene s2 = scene(v, 2, steps[i]), s4 = scene(v, 4, steps[i]);
        grey(s2.absorption, 1.7);
        grey(s4.absorption, 1.7);
        const double o[3] = { -2, -1.5, 0.4 }, d[3] = { 0.8, 0.6, 0 };
        double r2[4], r4[4];
        float f2[4], f4[4];
        trace_scene(&s2, o, d, r2, f2);
        trace_scene(&s4, o, d, r4, f4);
        for (int c = 0; c < 4; c++) {
            CHECK_NEAR(r4[c], r2[c], 1e-13, "N = %d, channel %d", steps[i], c);
            CHECK_NEAR(f4[c], f2[c], 2e-6, "float, N = %d, channel %d", steps[i], c);
        }
    }
    nb_volume_destroy(v);
}

/* Integrals of the ramps along o + t d over [t0, t1], u = (p + 1) / 2. */
static double integral_x(const double o[3], const double d[3], double t0, double t1)
{
    double a = 0.25 + 0.5 * (o[0] + 1) / 2, b = 0.5 * d[0] / 2; /* rho = a + b t */
    return a * (t1 - t0) + b * (t1 * t1 - t0 * t0) / 2;
}

static double integral_xz(const double o[3], const double d[3], double t0, double t1)
{
    double a = (o[0] + 1) / 2, b = d[0] / 2, c = (o[2] + 1) / 2, e = d[2] / 2;
    /* (a + b t)(c + e t) = ac + (ae + bc) t + be t^2 */
    return a * c * (t1 - t0) + (a * e + b * c) * (t1 * t1 - t0 * t0) / 2 +
           b * e * (t1 * t1 * t1 - t0 * t0 * t0) / 3;
}

static double tau_of(const nb_kscene *ks, const double o[3], const double d[3], double t0,
                     double t1)
{
    double r[4];
    nb_ref_trace(ks, o, d, t0, t1, 1, r);
    return -log1p(-r[3]);
}

/* The interval stays inside the texel centres, where trilinear
 * interpolation reproduces the ramps exactly. */
static const double ro[3] = { -0.9, 0.1, -0.7 }, rd[3] = { 0.8, 0, 0.6 };
static const double rt0 = 0.0625, rt1 = 2.25;

static void stage4_is_exact_on_a_linear_ramp(void)
{
    nb_volume *v = grid(16, ramp_x);
    const int steps[] = { 1, 3, 64 };
    for (int i = 0; i < 3; i++) {
        nb_kscene ks;
        default_kscene(v, 4, steps[i], &ks);
        double want = integral_x(ro, rd, rt0, rt1);
        CHECK_REL(tau_of(&ks, ro, rd, rt0, rt1), want, 1e-7, "N = %d", steps[i]);
    }
    nb_volume_destroy(v);
}

static void stage4_converges_at_second_order(void)
{
    nb_volume *v = grid(16, ramp_xz);
    double want = integral_xz(ro, rd, rt0, rt1), prev = 0;
    for (int n = 2; n <= 256; n *= 2) {
        nb_kscene ks;
        default_kscene(v, 4, n, &ks);
        double err = fabs(tau_of(&ks, ro, rd, rt0, rt1) - want);
        if (prev > 0) {
            printf("  N %4d  error %.3e  ratio %.4f\n", n, err, prev / err);
            CHECK(fabs(prev / err - 4) < 0.05, "N %d: error ratio %g, want 4", n, prev / err);
        }
        prev = err;
    }
    nb_volume_destroy(v);
}

/* Stage 5, a box of constant density rho, the light along an axis, the
 * camera ray across it: every step sees the same light depth
 * tauL = sigma_t rho h (h: the distance to the lit face), and
 * color = Lc e^-tauL rho sigma_s / 4pi dt sum_{i=1..N} e^(-sigma_t rho dt i). */
typedef struct box_case {
    double L[3], o[3], d[3], h; /* h: distance from the ray to the lit face */
} box_case;

static const box_case box_cases[] = {
    { { 0, 1, 0 }, { -3, 0.2, -0.3 }, { 1, 0, 0 }, 0.8 },
    { { 0, -1, 0 }, { -3, 0.2, -0.3 }, { 1, 0, 0 }, 1.2 },
    { { 1, 0, 0 }, { 0.4, -0.5, -3 }, { 0, 0, 1 }, 0.6 },
    { { 0, 0, -1 }, { 0.1, -3, 0.5 }, { 0, 1, 0 }, 1.5 },
};

/* The box's medium and light: Lc, sigma_s, sigma_a. */
static const double lc_value = 16, ss_value = 4, sa5_value = 0.3;

static nb_scene box_scene(const nb_volume *v, int mode, int steps, const box_case *bc,
                          nb_composite comp)
{
    nb_scene s = scene(v, mode, steps);
    grey(s.light_color, lc_value);
    grey(s.scattering, ss_value);
    grey(s.absorption, sa5_value);
    memcpy(s.light_dir, bc->L, sizeof s.light_dir);
    s.light_steps = 16;
    s.composite = comp;
    return s;
}

static void stage5_constant_box_closed_form(void)
{
    const double rho = 0.5, chord = 2;
    nb_volume *v = grid(4, c_half);
    for (unsigned b = 0; b < sizeof box_cases / sizeof box_cases[0]; b++)
        for (int mode = 5; mode <= 6; mode++)
            for (int phys = 0; phys < 2; phys++) {
                const box_case *bc = &box_cases[b];
                const int N = 37;
                nb_scene s =
                    box_scene(v, mode, N, bc, phys ? NB_COMPOSITE_PHYSICAL : NB_COMPOSITE_COURSE);
                nb_kscene ks;
                kscene(&s, &ks);
                double st = sa5_value + ss_value, dt = chord / N, tauL = st * rho * bc->h, sum = 0;
                for (int i = 1; i <= N; i++)
                    sum += exp(-st * rho * dt * i);
                double color[3], tau = st * rho * chord, a = -expm1(-tau);
                for (int c = 0; c < 3; c++) {
                    double La = mode == 6 ? 4 * B[c] : 0;
                    color[c] = (lc_value * exp(-tauL) + La) * rho * ss_value / (4 * PI) * dt * sum;
                }
                double r[4];
                float f[4];
                trace2(&ks, bc->o, bc->d, r, f);
                for (int c = 0; c < 3; c++) {
                    double want =
                        phys ? color[c] + B[c] * exp(-tau) : color[c] * a + B[c] * (1 - a);
                    CHECK_REL(r[c], want, 1e-12, "case %u mode %d phys %d channel %d", b, mode,
                              phys, c);
                    CHECK_REL(f[c], want, 2e-5, "float: case %u mode %d phys %d channel %d", b,
                              mode, phys, c);
                }
                CHECK_REL(r[3], a, 1e-13, "alpha, case %u", b);
            }
    nb_volume_destroy(v);
}

/* As N grows the march tends to the integral
 * Lc e^-tauL sigma_s / (4 pi sigma_t) (1 - e^(-sigma_t rho chord)). */
static void stage5_tends_to_the_integral(void)
{
    const double rho = 0.5, chord = 2, st = sa5_value + ss_value;
    nb_volume *v = grid(4, c_half);
    const box_case *bc = &box_cases[0];
    double want =
        lc_value * exp(-st * rho * bc->h) * ss_value / (4 * PI * st) * -expm1(-st * rho * chord);
    double prev = 0;
    for (int n = 64; n <= 65536; n *= 4) {
        nb_scene s = box_scene(v, 5, n, bc, NB_COMPOSITE_PHYSICAL);
        nb_kscene ks;
        kscene(&s, &ks);
        double r[4];
        float f[4];
        trace2(&ks, bc->o, bc->d, r, f);
        double err = fabs(r[0] - B[0] * exp(-st * rho * chord) - want);
        if (prev > 0)
            CHECK(fabs(prev / err - 4) < 0.1, "N %d: error ratio %g, want 4 (first order)", n,
                  prev / err);
        prev = err;
        CHECK_REL(r[0] - B[0] * exp(-st * rho * chord), want, 2.5 / n, "N %d", n);
    }
    nb_volume_destroy(v);
}

/* Mode 7 is mode 6 per channel: channel c of mode 7 with sigma_s = (2, 4, 8)
 * equals mode 6 with the grey sigma_s of that channel. */
static void stage7_is_stage6_per_channel(void)
{
    nb_volume *v = grid(8, ramp_xz);
    nb_kscene k7;
    default_kscene(v, 7, 64, &k7);
    double r7[4];
    float f7[4];
    trace2(&k7, mo, md, r7, f7);
    const double ss[3] = { 2, 4, 8 };
    for (int c = 0; c < 3; c++) {
        nb_scene s6 = scene(v, 6, 64);
        grey(s6.scattering, ss[c]);
        double r6[4];
        float f6[4];
        trace_scene(&s6, mo, md, r6, f6);
        CHECK_NEAR(r7[c], r6[c], 1e-14, "channel %d", c);
        CHECK_NEAR(f7[c], f6[c], 1e-6, "float channel %d", c);
    }
    CHECK(r7[3] == 1, "mode 7 alpha %g", r7[3]);
    nb_volume_destroy(v);
}

static void stage3_samples_the_midpoint(void)
{
    nb_volume *v = grid(8, ramp_xz);
    nb_kscene ks;
    default_kscene(v, 3, 64, &ks);
    const double *o = mo, *d = md;
    double t0, t1, r[4];
    float f[4];
    CHECK(nb_ray_box(o, d, ks.bmin, ks.bmax, &t0, &t1), "hits");
    const double tm = (t0 + t1) / 2,
                 p[3] = { o[0] + tm * d[0], o[1] + tm * d[1], o[2] + tm * d[2] };
    trace2(&ks, o, d, r, f);
    CHECK_NEAR(r[0], nb_volume_sample(v, 0, p), 1e-15, "mid-point");
    CHECK_NEAR(f[0], nb_volume_sample(v, 0, p), 1e-6, "float mid-point");
    nb_volume_destroy(v);
}

/* A constant grid's mips are the same constant: the shadow level of detail
 * changes nothing; on a varying grid it does change the image.  Every float
 * kernel reads the same levels as the reference. */
static void shadow_lod_reads_coarser_levels(void)
{
    nb_volume *grids[2] = { grid(16, c_half), grid(16, wavy) };
    const char *names[2] = { "constant", "wavy" };
    double base[2][4] = { { 0 } };
    const double lods[] = { 0, 1, 1.5, 3, 9 };
    for (int i = 0; i < 5; i++)
        for (int g = 0; g < 2; g++) {
            nb_scene s = scene(grids[g], 5, 32);
            s.shadow_lod = lods[i];
            double r[4];
            float f[4];
            trace_scene(&s, mo, md, r, f);
            for (int ch = 0; ch < 4; ch++)
                CHECK_NEAR(f[ch], r[ch], 2e-6, "float, %s grid, lod %g, channel %d", names[g],
                           lods[i], ch);
            if (i == 0)
                memcpy(base[g], r, sizeof r);
            else if (g == 0)
                CHECK_NEAR(r[0], base[g][0], 1e-6, "constant grid, lod %g", lods[i]);
            else
                CHECK(fabs(r[0] - base[g][0]) > 1e-4, "wavy grid, lod %g: no change (%g)", lods[i],
                      r[0]);
        }
    nb_volume_destroy(grids[0]);
    nb_volume_destroy(grids[1]);
}

static const nb_case cases[] = {
    { "stage1_is_the_chord_over_4", stage1_is_the_chord_over_4 },
    { "stage2_is_one_minus_exp", stage2_is_one_minus_exp },
    { "stage3_samples_the_midpoint", stage3_samples_the_midpoint },
    { "stage4_on_a_constant_grid_is_stage2", stage4_on_a_constant_grid_is_stage2 },
    { "stage4_is_exact_on_a_linear_ramp", stage4_is_exact_on_a_linear_ramp },
    { "stage4_converges_at_second_order", stage4_converges_at_second_order },
    { "stage5_constant_box_closed_form", stage5_constant_box_closed_form },
    { "stage5_tends_to_the_integral", stage5_tends_to_the_integral },
    { "stage7_is_stage6_per_channel", stage7_is_stage6_per_channel },
    { "shadow_lod_reads_coarser_levels", shadow_lod_reads_coarser_levels },
};
NB_TEST_MAIN(cases)
