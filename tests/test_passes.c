/* test_passes.c: passes of the progressive sequence (src/passes.c): their
 * mean converges as the stratification predicts, the float kernels follow
 * the reference at any K, threads and tiles change no pixel, and passes
 * accumulated one call at a time give the image of one call with spp = K;
 * the light march's second correction: its gain follows the density's
 * roughness, and it takes off the passes' bias. */
#define _POSIX_C_SOURCE 200809L /* setenv */
#include <stdint.h>

#include "ktest.h"
#include "nimbus_test.h"

#define grid test_grid

static double c_half(const double u[3])
{
    (void)u;
    return 0.5;
}
static double wavy(const double u[3]) { return 0.5 + 0.5 * sin(12 * u[0]) * cos(9 * u[2]); }

#define scene_of test_scene

static nb_kscene *kscene_of(const nb_scene *s, int step_integral)
{
    nb_kscene *ks = malloc(sizeof *ks);
    nb_err err;
    CHECK(nb_kscene_setup(s, ks, 1, &err) == NB_OK, "%s", err.msg);
    ks->step_integral = step_integral;
    return ks;
}

/* The mean over passes 0..K-1 of pixel (x, y), as the renderer takes it. */
static void mean_of_passes(const nb_kscene *ks, const double o[3], const double d[3], int K, int x,
                           int y, double out[4])
{
    double t0, t1, sum[4] = { 0, 0, 0, 0 };
    int hit = nb_ray_box(o, d, ks->bmin, ks->bmax, &t0, &t1);
    for (int k = 0; k < K; k++) {
        float v, l;
        nb_pass_offsets(NB_SEQ_ANTITHETIC, k, x, y, &v, &l);
        double px[4];
        nb_ref_trace_at(ks, o, d, t0, t1, hit, v, l, px);
        for (int c = 0; c < 4; c++)
            sum[c] += px[c];
    }
    for (int c = 0; c < 4; c++)
        out[c] = sum[c] / K;
}

/* Stage 4 on a wavy grid, N = 16: the mean over K passes of each pass's
 * optical depth against the converged march (N = 65536), averaged over 64
 * pixels' rotations.  (The depth, not the pixel: a pixel is 1 - e^-tau,
 * and the mean of that tends to E[1 - e^-tau_pass], a hair off, 6e-5
 * here.)  K = 1 is the midpoint rule, already second order: 4 passes beat
 * it, and from there each 4x more passes cut the error at least 8x (a
 * symmetric stratified rule on 4x finer strata: about 16x; measured 40x
 * and 86x). */
static void stage4_converges_with_passes(void)
{
    nb_volume *v = grid(16, wavy);
    nb_scene s = scene_of(v, 4, 16);
    nb_kscene *ks = kscene_of(&s, 0);
    s.steps = 65536;
    nb_kscene *ref = kscene_of(&s, 0);
    const double o[3] = { -2.5, 0.3, -1.1 }, d[3] = { 0.8, 0.0, 0.6 };
    double t0, t1, want[4];
    CHECK(nb_ray_box(o, d, ks->bmin, ks->bmax, &t0, &t1), "the ray hits");
    nb_ref_trace(ref, o, d, t0, t1, 1, want);
    const double tau = -log1p(-want[3]);
    const int Ks[] = { 1, 4, 16, 64 };
    double err[4];
    for (int i = 0; i < 4; i++) {
        double e = 0;
        for (int p = 0; p < 64; p++) {
            double out[4];
            double got = 0;
            for (int k = 0; k < Ks[i]; k++) {
                float vo = 0.5f, lo = 0.5f; /* one pass: the midpoints */
                if (Ks[i] > 1)
                    nb_pass_offsets(NB_SEQ_ANTITHETIC, k, p % 8, p / 8, &vo, &lo);
                nb_ref_trace_at(ks, o, d, t0, t1, 1, vo, lo, out);
                got += -log1p(-out[3]) / Ks[i];
            }
            e += fabs(got - tau);
        }
        err[i] = e / 64;
        printf("  K %2d: mean |tau error| %.3e\n", Ks[i], err[i]);
    }
    CHECK(err[1] < err[0], "K 4: error %g, not below the midpoints' %g", err[1], err[0]);
    for (int i = 2; i < 4; i++)
        CHECK(err[i] < err[i - 1] / 8, "K %d: error %g, not 8x below K %d's %g", Ks[i], err[i],
              Ks[i - 1], err[i - 1]);
    free(ks);
    free(ref);
    nb_volume_destroy(v);
}

/* Stage 5 on a constant box, the light along an axis: with the step
 * integral, each pass is exact whatever its offsets, so the mean is the
 * closed form (physical compositing) at every K. */
static void stage5_constant_box_is_exact_at_any_offset(void)
{
    nb_volume *v = grid(4, c_half);
    nb_scene s = scene_of(v, 5, 37);
    s.composite = NB_COMPOSITE_PHYSICAL;
    s.absorption[0] = s.absorption[1] = s.absorption[2] = 0.3;
    s.light_dir[0] = 0, s.light_dir[1] = 1, s.light_dir[2] = 0;
    nb_kscene *ks = kscene_of(&s, 1);
    const double o[3] = { -3, 0.2, -0.3 }, d[3] = { 1, 0, 0 }; /* chord 2, 0.8 below the lit face */
    const double rho = 0.5, st = 4.3, B = 0.6;
    double want = 16 * exp(-st * rho * 0.8) * 4 / (4 * NB_PI * st) * -expm1(-st * rho * 2) +
                  B * exp(-st * rho * 2);
    const int Ks[] = { 2, 3, 16, 64 };
    for (int i = 0; i < 4; i++)
        for (int p = 0; p < 8; p++) {
            double out[4];
            mean_of_passes(ks, o, d, Ks[i], p, 3 * p, out);
            CHECK_REL(out[0], want, 1e-12, "K %d, pixel %d", Ks[i], p);
        }
    free(ks);
    nb_volume_destroy(v);
}

static int same(const float *a, const float *b, size_t n)
{
    return a && b && !memcmp(a, b, n * sizeof *a);
}

static float *render(const nb_scene *s, const char *kernel, int threads, int tile)
{
    return render_image(s, kernel, threads, tile);
}

/* test_scene's stage `mode`, N steps, w x h pixels, M light steps and spp
 * passes. */
static nb_scene small_scene(const nb_volume *v, int mode, int steps, int w, int h, int m, int spp)
{
    nb_scene s = test_scene(v, mode, steps);
    s.width = w, s.height = h, s.light_steps = m, s.spp = spp;
    return s;
}

/* Every float kernel within 1/4096 of the reference at K = 3; threads and
 * tiles change no pixel at K = 3. */
static void passes_follow_the_reference_whatever_the_threads(void)
{
    nb_volume *v = test_procedural();
    const int modes[] = { 4, 5, 7 };
    for (int m = 0; m < 3; m++) {
        nb_scene s = small_scene(v, modes[m], 24, 45, 29, 6, 3);
        float *ref = render(&s, "reference", 2, 16);
        for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
            if (*k == &nb_kernel_reference)
                continue;
            float *base = render(&s, (*k)->name, 0, 16);
            double worst = 0;
            for (int i = 0; ref && base && i < 45 * 29 * 4; i++)
                worst = fmax(worst, fabs((double)base[i] - ref[i]));
            CHECK(base && ref && worst < 1.0 / 4096, "%s stage %d K 3: %g from the reference",
                  (*k)->name, modes[m], worst);
            const int threads[] = { 1, 3 }, tiles[] = { 1, 7, 64 };
            for (int t = 0; t < 2; t++)
                for (int i = 0; i < 3; i++) {
                    float *img = render(&s, (*k)->name, threads[t], tiles[i]);
                    CHECK(same(base, img, 45 * 29 * 4),
                          "%s stage %d K 3: %d threads, tile %d "
                          "differs",
                          (*k)->name, modes[m], threads[t], tiles[i]);
                    free(img);
                }
            free(base);
        }
        free(ref);
    }
    nb_volume_destroy(v);
}

/* K calls that accumulate give one call's spp = K image, bit for bit; a
 * change of camera starts again. */
static void accumulated_passes_equal_spp(void)
{
    nb_volume *v = test_procedural();
    nb_err err;
    nb_scene s = small_scene(v, 6, 16, 37, 21, 4, 1);
    nb_renderer *r = test_renderer(NULL, 2, 8);
    float *acc = malloc(37 * 21 * 4 * sizeof *acc);
    nb_render_extras ex = { .accumulate = 1 };
    for (int k = 1; k <= 5; k++) {
        CHECK(nb_render_ex(r, &s, acc, &ex, &err) == NB_OK, "%s", err.msg);
        nb_frame_stats fs;
        nb_renderer_stats(r, &fs);
        CHECK(fs.passes == k, "after %d calls %d passes", k, fs.passes);
        if (k >= 2) {
            nb_scene one = s;
            one.spp = k;
            float *img = render(&one, NULL, 1, 32);
            CHECK(same(acc, img, 37 * 21 * 4), "%d accumulated passes differ from spp %d", k, k);
            free(img);
        }
    }
    s.yaw += 0.1;
    CHECK(nb_render_ex(r, &s, acc, &ex, &err) == NB_OK, "%s", err.msg);
    nb_frame_stats fs;
    nb_renderer_stats(r, &fs);
    CHECK(fs.passes == 1, "a moved camera kept %d passes", fs.passes);
    free(acc);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* A pixel's offsets depend on its coordinates and the pass only, and lie
 * in [0, 1]; the even prefixes of the default sequence are symmetric; a
 * row of them (nb_pass_offsets_row) is its pixels'. */
static void offsets_are_the_pixels_own(void)
{
    for (int k = 0; k < 64; k++)
        for (int p = 0; p < 50; p++) {
            float v, l, v2, l2;
            nb_pass_offsets(NB_SEQ_ANTITHETIC, k, p * 37, p * 11, &v, &l);
            nb_pass_offsets(NB_SEQ_ANTITHETIC, k, p * 37, p * 11, &v2, &l2);
            CHECK(v == v2 && l == l2 && v >= 0 && v <= 1 && l >= 0 && l <= 1, "pass %d pixel %d", k,
                  p);
            if (k & 1) {
                float a, b;
                nb_pass_offsets(NB_SEQ_ANTITHETIC, k - 1, p * 37, p * 11, &a, &b);
                CHECK(fabsf(a + v - 1) < 1e-6f && fabsf(b + l - 1) < 1e-6f, "pass %d mirrors %d", k,
                      k - 1);
            }
        }
    /* 16 even passes are one in each of 16 strata of the step */
    int seen[16] = { 0 };
    for (int k = 0; k < 32; k += 2) {
        float v, l;
        nb_pass_offsets(NB_SEQ_ANTITHETIC, k, 5, 9, &v, &l);
        seen[(int)(v * 16) & 15]++;
    }
    for (int i = 0; i < 16; i++)
        CHECK(seen[i] == 1, "stratum %d holds %d of the first 16 even passes", i, seen[i]);
    /* a row's offsets are each pixel's, bit for bit, whatever the stride */
    const nb_sequence seqs[] = { NB_SEQ_HALTON, NB_SEQ_ANTITHETIC, NB_SEQ_GOLDEN, NB_SEQ_RANDOM };
    for (int q = 0; q < 4; q++)
        for (int k = 0; k < 70; k += 3)
            for (int stride = 1; stride <= 4; stride++) {
                enum { N = 67 };
                const int x = 13 * k + stride, y = k * 977 + 16383 * q;
                float v[N], l[N];
                nb_pass_offsets_row(seqs[q], k, x, stride, y, N, v, l);
                for (int i = 0; i < N; i++) {
                    float v1, l1;
                    nb_pass_offsets(seqs[q], k, x + i * stride, y, &v1, &l1);
                    CHECK(v[i] == v1 && l[i] == l1, "sequence %d pass %d: row pixel %d", q, k, i);
                }
            }
}

/* Noise: a hash per block of `noise_block` texels of a grid of noise_n. */
static int noise_n = 64, noise_block = 1;
static double noise(const double u[3])
{
    uint32_t h = 0x9e3779b9u;
    for (int a = 0; a < 3; a++) {
        h ^= (uint32_t)((int)(u[a] * noise_n) / noise_block) + 0x7f4a7c15u + (h << 6) + (h >> 2);
        h *= 0x85ebca6bu;
        h ^= h >> 13;
    }
    return (h >> 8) * (1.0 / 16777216.0);
}

static double gain_of(double (*f)(const double u[3]), int M)
{
    nb_volume *v = grid(noise_n, f);
    nb_scene s = scene_of(v, 5, 16);
    s.light_steps = M;
    nb_kscene *ks = kscene_of(&s, 1);
    const double J = nb_light_jensen_gain(ks);
    free(ks);
    nb_volume_destroy(v);
    return J;
}

/* The gain follows the spectrum of the density along the light at the
 * scale of a light step, as passes.c derives: J = 1 / (2^beta - 1) for a
 * spectrum w^-beta.  Texel noise is white (beta 0) over steps of many
 * texels and kinked (beta 4) over steps of a fraction of one; a smooth
 * grid is kinked too where the rays end (the density's slope stops);
 * blocks of 32 texels have jumps (beta 2) over steps of about 4. */
static void light_gain_follows_the_roughness(void)
{
    noise_n = 64;
    const double flat = gain_of(c_half, 16);
    noise_block = 1;
    const double white = gain_of(noise, 4), kinked = gain_of(noise, 1024);
    const double smooth = gain_of(wavy, 64);
    noise_n = 128, noise_block = 32;
    const double jumps = gain_of(noise, 16), jumps8 = gain_of(noise, 8);
    printf("  constant %.3f; texel noise: M 4 %.3f, M 1024 %.3f; wavy M 64 %.3f; 32-texel "
           "blocks M 16 %.3f, M 8 %.3f\n",
           flat, white, kinked, smooth, jumps, jumps8);
    CHECK(flat == 0, "a constant grid's gain %g", flat);
    CHECK(white > 0.6, "texel noise, steps of many texels (white, J 1): %g", white);
    CHECK(kinked > 0.03 && kinked < 0.12,
          "texel noise, steps of a fraction of a texel (kinks, "
          "J 1/15): %g",
          kinked);
    CHECK(smooth > 0.03 && smooth < 0.12, "a smooth grid (kinks at the ends, J 1/15): %g", smooth);
    CHECK(jumps > 0.2 && jumps < 0.45 && jumps8 > 0.2 && jumps8 < 0.45,
          "blocks (jumps, J 1/3): %g at M 16, %g at M 8", jumps, jumps8);
}

/* Stage 5 on blocks of noise (jumps along the light): the mean over 64
 * passes at M = 8, against the converged integral, 8 rays.  Without the
 * second correction it is too bright (Jensen: each pass's light is
 * e^-sigma tau of a random depth); with it the error falls by half or more. */
static void light_correction_takes_off_the_bias(void)
{
    noise_n = 64, noise_block = 8;
    nb_volume *v = grid(noise_n, noise);
    nb_scene s = scene_of(v, 5, 128);
    s.composite = NB_COMPOSITE_PHYSICAL;
    s.light_steps = 8;
    for (int c = 0; c < 3; c++)
        s.absorption[c] = 0.5, s.scattering[c] = 2, s.background[c] = 0;
    s.light_dir[0] = 0.48, s.light_dir[1] = 0.8, s.light_dir[2] = 0.36;
    nb_kscene *ks = kscene_of(&s, 1);
    const double J = nb_light_jensen_gain(ks);
    s.steps = 512, s.light_steps = 512;
    nb_kscene *ref = kscene_of(&s, 0);
    const double o[3] = { -3, 0.1, -0.2 };
    double bias[2] = { 0, 0 }, off[2] = { 0, 0 };
    for (int r = 0; r < 8; r++) {
        double d[3] = { 3, -0.6 + 0.15 * r, 0.2 + 0.05 * r }, t0, t1, want[4];
        const double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        for (int a = 0; a < 3; a++)
            d[a] /= len;
        const int hit = nb_ray_box(o, d, ks->bmin, ks->bmax, &t0, &t1);
        nb_ref_trace(ref, o, d, t0, t1, hit, want);
        for (int w = 0; w < 2; w++) {
            nb_kscene_jensen(ks, w ? J : 0);
            double got = 0;
            for (int k = 0; k < 64; k++) {
                float vo, lo;
                double px[4];
                nb_pass_offsets(NB_SEQ_HALTON, k, r, 0, &vo, &lo);
                nb_ref_trace_at(ks, o, d, t0, t1, hit, vo, lo, px);
                got += px[0] / 64;
            }
            bias[w] += (got - want[0]) / want[0] / 8;
            off[w] += fabs(got - want[0]) / want[0] / 8;
        }
    }
    printf("  gain %.3f; mean relative error (signed, absolute): without %.2e %.2e, with "
           "%.2e %.2e\n",
           J, bias[0], off[0], bias[1], off[1]);
    CHECK(bias[0] > 0.8 * off[0],
          "without the correction the passes are not too bright: %g "
          "(of %g)",
          bias[0], off[0]);
    CHECK(off[1] < off[0] / 2, "the correction left %g of %g", off[1], off[0]);
    free(ks);
    free(ref);
    nb_volume_destroy(v);
}

/* $NIMBUS_JENSEN: "off" and 0 give one image, the measured gain another;
 * a gain outside [0, 1] or a word is refused when the renderer is made. */
static void jensen_override_is_checked(void)
{
    nb_volume *v = test_procedural();
    nb_scene s = small_scene(v, 5, 16, 24, 16, 4, 3);
    float *measured = render(&s, NULL, 1, 8);
    setenv("NIMBUS_JENSEN", "off", 1);
    float *off = render(&s, NULL, 1, 8);
    setenv("NIMBUS_JENSEN", "0", 1);
    float *zero = render(&s, NULL, 1, 8);
    CHECK(same(off, zero, 24 * 16 * 4), "off and 0 differ");
    CHECK(off && measured && !same(off, measured, 24 * 16 * 4),
          "the measured gain changed nothing");
    const char *bad[] = { "2", "-0.1", "half", "0.5x" };
    for (int i = 0; i < 4; i++) {
        setenv("NIMBUS_JENSEN", bad[i], 1);
        nb_renderer_desc d = { .threads = 1 };
        nb_renderer *r = NULL;
        nb_err err;
        CHECK(nb_renderer_create(&d, &r, &err) == NB_ERR_ARG && strstr(err.msg, "NIMBUS_JENSEN"),
              "NIMBUS_JENSEN=%s accepted", bad[i]);
        if (r)
            nb_renderer_destroy(r);
    }
    unsetenv("NIMBUS_JENSEN");
    free(measured);
    free(off);
    free(zero);
    nb_volume_destroy(v);
}

static const nb_case cases[] = {
    { "jensen_override_is_checked", jensen_override_is_checked },
    { "light_correction_takes_off_the_bias", light_correction_takes_off_the_bias },
    { "light_gain_follows_the_roughness", light_gain_follows_the_roughness },
    { "stage4_converges_with_passes", stage4_converges_with_passes },
    { "stage5_constant_box_is_exact_at_any_offset", stage5_constant_box_is_exact_at_any_offset },
    { "passes_follow_the_reference_whatever_the_threads",
      passes_follow_the_reference_whatever_the_threads },
    { "accumulated_passes_equal_spp", accumulated_passes_equal_spp },
    { "offsets_are_the_pixels_own", offsets_are_the_pixels_own },
};
NB_TEST_MAIN(cases)
