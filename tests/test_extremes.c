/* test_extremes.c: every kernel at the edges of its inputs.
 *
 * Each row renders a small image with the double reference and with every
 * float kernel, and asserts that no value is NaN or Inf and that the
 * largest difference from the reference stays within the row's bound.
 * Rows with a closed form also check the reference against it.  The
 * program prints the table (docs/extremes.md is its output). */
#include "ktest.h"

#define PI NB_PI

/* The case tables below are aligned by hand (positional rows of xcase). */
/* clang-format off */
typedef struct xcase {
    const char *name;
    int mode, steps, lsteps, w, h;
    double sa, ss, lc, lod;       /* 0: the mode's default (lod: off)        */
    double distance, pitch, yaw, fov; /* NAN: default (radians)             */
    double L[3];                  /* all 0: the default light                */
    const nb_volume *vol;
    double bound;
    nb_light_path light;          /* 0: march                                */
    double T;                     /* min transmittance (0: off)              */
} xcase;

static int finite_image(const float *px, int n)
{
    for (int i = 0; i < n; i++)
        if (!isfinite(px[i]))
            return 0;
    return 1;
}

static void scene_of(const xcase *x, nb_scene *s)
{
    nb_scene_defaults(s, x->mode);
    s->volume = x->vol;
    s->width = x->w ? x->w : 24;
    s->height = x->h ? x->h : 18;
    if (x->steps) s->steps = x->steps;
    if (x->lsteps) s->light_steps = x->lsteps;
    for (int c = 0; c < 3; c++) {
        if (x->sa) s->absorption[c] = x->sa;
        if (x->ss) s->scattering[c] = x->mode == 7 ? x->ss * (c + 1) / 2 : x->ss;
        if (x->lc) s->light_color[c] = x->lc;
    }
    if (x->L[0] || x->L[1] || x->L[2])
        memcpy(s->light_dir, x->L, sizeof s->light_dir);
    s->shadow_lod = x->lod;
    s->light = x->light;
    s->min_transmittance = x->T;
    if (!isnan(x->distance)) s->distance = x->distance;
    if (!isnan(x->pitch)) s->pitch = x->pitch;
    if (!isnan(x->yaw)) s->yaw = x->yaw;
    if (!isnan(x->fov)) s->fov = x->fov;
}

static void check_kernel(const char *kernel, image_diff d, void *user)
{
    const xcase *x = user;
    const int ok = !d.nonfinite;
    printf("| %s | %s | %.2e | %.2g |\n", x->name, kernel, ok ? d.max : INFINITY, x->bound);
    CHECK(ok, "%s: %s: NaN or Inf", x->name, kernel);
    CHECK(d.max <= x->bound, "%s: %s: max difference %g > %g", x->name, kernel, d.max, x->bound);
}

/* Renders the row with every kernel; returns the reference image. */
static float *run(const xcase *x)
{
    nb_scene s;
    scene_of(x, &s);
    int n = s.width * s.height * 4;
    float *ref = each_kernel_vs_reference(&s, check_kernel, (void *)x);
    if (!ref)
        return NULL;
    CHECK(finite_image(ref, n), "%s: reference: NaN or Inf", x->name);
    return ref;
}

static nb_volume *vol_fill(int nx, int ny, int nz, int value, double half)
{
    size_t n = (size_t)nx * ny * nz;
    uint8_t *t = malloc(n);
    unsigned s = 4242;
    for (size_t i = 0; i < n; i++) {
        s = s * 1664525u + 1013904223u;
        t[i] = value >= 0 ? (uint8_t)value : (uint8_t)(s >> 24);
    }
    const double lo[3] = { -half, -half * 0.7, -half * 0.9 }, hi[3] = { half, half * 0.7, half * 0.9 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(nx, ny, nz, NB_U8, t, lo, hi, "grid", &v, &err) == NB_OK, "%s", err.msg);
    free(t);
    return v;
}

static const double B0 = 0.6;
#define DEF NAN, NAN, NAN, NAN

static void header(void)
{
    printf("| case | kernel | max abs diff from reference | bound |\n|---|---|---:|---:|\n");
}

static void coefficients(void)
{
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    header();
    const double sig[] = { 1e-6, 1e-3, 1, 1e3, 1e6 };
    char name[96];
    for (int i = 0; i < 5; i++) {
        const int modes[] = { 4, 5, 7 };
        for (int m = 0; m < 3; m++) {
            snprintf(name, sizeof name, "stage %d, sigma %s %g", modes[m], m ? "s" : "a", sig[i]);
            /* At sigma 1e6 one step's sigma dt is ~1e5: a float density's
             * ~6e-8 absolute error then moves a step's colour x e^-x, x =
             * sigma rho dt, by up to ~1e-3.  Conditioning, not rounding. */
            xcase x = { name, modes[m], 0, 0, 0, 0, m ? 0 : sig[i], m ? sig[i] : 0, 0, 0, DEF,
                        { 0 }, v, sig[i] >= 1e6 ? 2e-3 : 1.0 / 4096, NB_LIGHT_MARCH, 0 };
            free(run(&x));
        }
    }
    nb_volume_destroy(v);
}

static void step_counts(void)
{
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    header();
    const int ns[][2] = { { 1, 1 }, { 1, 16 }, { 64, 1 }, { 100000, 1 }, { 64, 100000 }, { 7, 9999 } };
    char name[96];
    for (int i = 0; i < 6; i++) {
        snprintf(name, sizeof name, "stage 5, N %d, M %d", ns[i][0], ns[i][1]);
        xcase x = { name, 5, ns[i][0], ns[i][1], 8, 6, 0, 0, 0, 0, DEF, { 0 }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
        free(run(&x));
        snprintf(name, sizeof name, "stage 4, N %d", ns[i][0]);
        xcase y = { name, 4, ns[i][0], 0, 8, 6, 0, 0, 0, 0, DEF, { 0 }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
        free(run(&y));
    }
    nb_volume_destroy(v);
}

/* The constant box of test_stages with the light along +y, N from 1 to
 * 100 000: each kernel against the discrete closed form, relative. */
static void long_sums_stay_accurate(void)
{
    const float half[8] = { 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f, 0.5f };
    const double lo[3] = { -1, -1, -1 }, hi[3] = { 1, 1, 1 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(2, 2, 2, NB_F32, half, lo, hi, "half", &v, &err) == NB_OK, "%s", err.msg);
    printf("| N | kernel | relative error, stage 5 on a constant box |\n|---:|---|---:|\n");
    const int Ns[] = { 1, 10, 100, 1000, 10000, 100000 };
    for (int n = 0; n < 6; n++) {
        nb_scene s;
        nb_scene_defaults(&s, 5);
        s.volume = v;
        s.steps = Ns[n];
        s.light_dir[0] = 0, s.light_dir[1] = 1, s.light_dir[2] = 0;
        s.composite = NB_COMPOSITE_PHYSICAL;
        nb_kscene ks;
        CHECK(nb_kscene_setup(&s, &ks, 1, NULL) == NB_OK, "kernels' scene");
        const double o[3] = { -3, 0.2, -0.3 }, d[3] = { 1, 0, 0 };
        double st = 4, rho = 0.5, dt = 2.0 / Ns[n], sum = 0;
        for (int i = 1; i <= Ns[n]; i++)
            sum += exp(-st * rho * dt * i);
        double want = 16 * exp(-st * rho * 0.8) * rho * 4 / (4 * PI) * dt * sum + B0 * exp(-st * rho * 2);
        double r[4];
        nb_ref_trace(&ks, o, d, 2, 4, 1, r);
        printf("| %d | reference | %.1e |\n", Ns[n], fabs(r[0] - want) / want);
        CHECK_REL(r[0], want, 1e-11, "reference, N %d", Ns[n]);
        const nb_kernel *k[8];
        int nk = float_kernels(k);
        for (int i = 0; i < nk; i++) {
            float f[4];
            kernel_trace(k[i], &ks, o, d, 2, 4, 1, 0, f);
            printf("| %d | %s | %.1e |\n", Ns[n], k[i]->name, fabs(f[0] - want) / want);
            CHECK_REL(f[0], want, 1e-6, "%s, N %d", k[i]->name, Ns[n]);
        }
    }
    nb_volume_destroy(v);
}

static void empty_and_full_grids(void)
{
    nb_volume *zero = vol_fill(6, 5, 7, 0, 1), *full = vol_fill(6, 5, 7, 255, 1);
    header();
    for (int mode = 3; mode <= 7; mode++) {
        char name[64];
        snprintf(name, sizeof name, "all-zero grid, stage %d", mode);
        xcase x = { name, mode, 0, 0, 0, 0, 0, 0, 0, 0, DEF, { 0 }, zero, 0, NB_LIGHT_MARCH, 0 };
        float *ref = run(&x);
        /* nothing there: exactly the background (stage 3 shows the density, 0) */
        for (int i = 0; ref && nb_stage_marches(mode) && i < 24 * 18; i++)
            CHECK(ref[4 * i] == 0.6f && ref[4 * i + 1] == 0.8f && ref[4 * i + 2] == 1.0f,
                  "%s: pixel %d is not the background", name, i);
        free(ref);
        snprintf(name, sizeof name, "all-255 grid, stage %d", mode);
        xcase y = { name, mode, 0, 0, 0, 0, 0, 0, 0, 0, DEF, { 0 }, full, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
        free(run(&y));
    }
    nb_volume_destroy(zero);
    nb_volume_destroy(full);
}

/* Each kernel's e^x and e^x - 1 (nb_kernel.exp, the march's) against
 * double libm on every 499th float of [-104, 89] and at the edges: exp
 * within 1.5 ulp, expm1 within 2 (every float measured: 1.06 and 1.65,
 * kernels/exp_simd.h); NaN stays NaN; +inf past the float range, 0 and
 * -1 far below it; tiny x keeps e^x - 1 = x. */
static void exp_is_within_its_ulps(void)
{
    const float edges[] = { 0.0f,       -0.0f,      1e-30f,     -1e-30f,   0x1p-149f, -0x1p-149f,
                            0.34657f,   -0.34657f,  0.34658f,   -0.34658f, 1.0f,      -1.0f,
                            16.6355f,   17.3287f,   -17.3287f,  -87.3365f, -87.3366f, -103.97f,
                            -103.98f,   88.7228f,   88.7229f,   89.5f,     -104.5f,   -1e30f,
                            1e30f,      INFINITY,   -INFINITY };
    enum { EDGES = sizeof edges / sizeof edges[0], EVERY = 499 };
    size_t n = 0, cap = (size_t)1 << 23;
    float *x = malloc(cap * sizeof *x), *e = malloc(cap * sizeof *e), *m = malloc(cap * sizeof *m);
    float *first = malloc(cap * sizeof *first);
    CHECK(x && e && m && first, "out of memory");
    if (!x || !e || !m || !first)
        return;
    for (int i = 0; i < EDGES; i++)
        x[n++] = edges[i];
    /* by their bits: +0 to 89, then -0 to -104 */
    uint32_t top[2], b;
    const float ends[2] = { 89.0f, -104.0f };
    memcpy(top, ends, sizeof top);
    for (int sign = 0; sign < 2; sign++)
        for (b = sign ? 0x80000000u : 0; b <= top[sign] && n < cap; b += EVERY)
            memcpy(&x[n++], &b, sizeof b);
    int widths = 0;
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
        if ((*k)->exact_rays)
            continue;
        (*k)->exp((int)n, x, e, m);
        double we = 0, wm = 0;
        float xe = 0, xm = 0;
        int bad = 0;
        for (size_t i = 0; i < n; i++) {
            const double de = exp((double)x[i]), dm = expm1((double)x[i]);
            if (isnan(x[i]) ? !isnan(e[i]) || !isnan(m[i]) : isnan(e[i]) || isnan(m[i])) {
                bad++;
                continue;
            }
            const double ue = nb_float_ulps(e[i], de), um = nb_float_ulps(m[i], dm);
            if (ue > we)
                we = ue, xe = x[i];
            if (um > wm)
                wm = um, xm = x[i];
        }
        const float nan_in[1] = { NAN };
        float nan_e, nan_m;
        (*k)->exp(1, nan_in, &nan_e, &nan_m);
        printf("  %s: exp %.3f ulp (at %.9g), expm1 %.3f ulp (at %.9g), %zu floats\n", (*k)->name,
               we, xe, wm, xm, n);
        CHECK(bad == 0 && isnan(nan_e) && isnan(nan_m), "%s: %d values NaN or not as x", (*k)->name,
              bad);
        CHECK(we <= 1.5, "%s: exp %.3f ulp off at x = %.9g", (*k)->name, we, xe);
        CHECK(wm <= 2.0, "%s: expm1 %.3f ulp off at x = %.9g", (*k)->name, wm, xm);
        /* the SIMD widths: the same operations, the same bits */
        if ((*k)->width > 1 && widths++ == 0)
            memcpy(first, e, n * sizeof *e);
        else if ((*k)->width > 1)
            CHECK(!memcmp(first, e, n * sizeof *e), "%s: exp differs from the wider kernel's",
                  (*k)->name);
    }
    free(x);
    free(e);
    free(m);
    free(first);
}

/* 1 - exp(-tau): relative accuracy for tiny tau (the expm1 form), exactly
 * 1 for huge tau; the box's chord along the centre ray is known. */
static void opacity_at_tiny_and_huge_tau(void)
{
    nb_volume *v = vol_fill(4, 4, 4, 128, 1);
    const double sas[] = { 1e-9, 1e-6, 1e6 };
    for (int i = 0; i < 3; i++) {
        nb_scene s;
        nb_scene_defaults(&s, 2);
        s.volume = v;
        s.width = s.height = 1; /* the one ray is the centre ray */
        s.pitch = 0, s.yaw = PI / 2;
        for (int c = 0; c < 3; c++)
            s.absorption[c] = sas[i];
        double want = -expm1(-sas[i] * 2.0); /* chord 2: the box is [-1, 1] in x */
        for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
            float *px = render_image(&s, (*k)->name, 0, 16);
            if (!px)
                continue;
            printf("  sigma_a %g %s: alpha %.9g, want %.9g\n", sas[i], (*k)->name, px[3], want);
            CHECK_REL(px[3], want, 1e-5, "%s sigma_a %g", (*k)->name, sas[i]);
            free(px);
        }
    }
    nb_volume_destroy(v);
}

static void cameras_at_the_edges(void)
{
    nb_volume *v = vol_fill(9, 7, 8, -1, 1);
    header();
    const double e = atan(0.7); /* the edge x = -1, y = 0.7 seen from the origin */
    const struct { const char *name; double d, p, y, f; } cams[] = {
        { "camera inside the box", 0.3, 0.2, 0.4, PI / 2 },
        { "camera at the centre", 0, 0.3, 1.1, PI / 2 },
        { "camera on a face (x = -1)", 1, 0, PI / 2, PI / 2 },
        { "camera on an edge", sqrt(1 + 0.49), e, PI / 2, PI / 2 },
        { "camera very close to a face", 1.0001, 0, PI / 2, PI / 2 },
        { "camera very far (1e4), narrow view", 1e4, 0.1, 0.7, 0.0002 },
        { "axis-parallel view, odd image", 3, 0, PI / 2, PI / 2 },
    };
    for (int i = 0; i < 7; i++) {
        for (int mode = 4; mode <= 7; mode += 3) {
            char name[96];
            snprintf(name, sizeof name, "%s, stage %d", cams[i].name, mode);
            xcase x = { name, mode, 0, 0, 25, 19, 0, 0, 0, 0, cams[i].d, cams[i].p, cams[i].y,
                        cams[i].f, { 0 }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
            free(run(&x));
        }
    }
    nb_volume_destroy(v);
}

static void tiny_and_huge_boxes(void)
{
    header();
    const double sizes[] = { 1e-4, 1, 1e4 };
    for (int i = 0; i < 3; i++) {
        nb_volume *v = vol_fill(9, 7, 8, -1, sizes[i] / 2);
        char name[96];
        snprintf(name, sizeof name, "box of size %g, stage 5", sizes[i]);
        /* the same optical depths at every scale: sigma / size */
        xcase x = { name, 5, 0, 0, 0, 0, 0, 4 / sizes[i], 0, 0, 1.25 * sizes[i], NAN, NAN, NAN,
                    { 0 }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
        free(run(&x));
        nb_volume_destroy(v);
    }
}

static void lights_along_every_axis(void)
{
    nb_volume *v = vol_fill(9, 7, 8, -1, 1);
    header();
    const double Ls[][3] = { { 1, 0, 0 }, { -1, 0, 0 }, { 0, 1, 0 }, { 0, -1, 0 }, { 0, 0, 1 },
                             { 0, 0, -1 }, { 1, 1e-7, 0 } };
    for (int i = 0; i < 7; i++) {
        char name[96];
        snprintf(name, sizeof name, "light (%g, %g, %g), axis-parallel view", Ls[i][0], Ls[i][1], Ls[i][2]);
        xcase x = { name, 6, 0, 0, 25, 19, 0, 0, 0, 0, 3, 0, 0, PI / 2,
                    { Ls[i][0], Ls[i][1], Ls[i][2] }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
        free(run(&x));
    }
    nb_volume_destroy(v);
}

static void small_and_odd_grids(void)
{
    header();
    const int sz[][3] = { { 1, 1, 1 }, { 1, 9, 1 }, { 5, 3, 7 }, { 2, 1, 3 } };
    for (int i = 0; i < 4; i++) {
        nb_volume *v = vol_fill(sz[i][0], sz[i][1], sz[i][2], -1, 1);
        const double lods[] = { 0, 1, 1.5, 9 };
        for (int l = 0; l < 4; l++) {
            char name[96];
            snprintf(name, sizeof name, "%dx%dx%d grid, shadow LOD %g", sz[i][0], sz[i][1], sz[i][2], lods[l]);
            xcase x = { name, 5, 0, 0, 0, 0, 0, 0, 0, lods[l], DEF, { 0 }, v, 1.0 / 4096, NB_LIGHT_MARCH, 0 };
            free(run(&x));
        }
        nb_volume_destroy(v);
    }
}

/* HDR light: EXR keeps values far above 1 (no overflow), PNG clamps. */
/* The light volume on the smallest grids and along every axis, and early
 * termination at its extremes, against the reference taking the same path. */
static void light_paths_and_stopping(void)
{
    header();
    const int sz[][3] = { { 1, 1, 1 }, { 2, 1, 3 }, { 5, 3, 7 }, { 33, 20, 9 } };
    const double Ls[][3] = { { 1, 0, 0 }, { -1, 0, 0 }, { 0, 1, 0 }, { 0, -1, 0 }, { 0, 0, 1 },
                             { 0, 0, -1 }, { 1, 1e-6, 0 } };
    for (int i = 0; i < 4; i++) {
        nb_volume *v = vol_fill(sz[i][0], sz[i][1], sz[i][2], -1, 1);
        for (int l = 0; l < 7; l++) {
            char name[128];
            snprintf(name, sizeof name, "light volume, %dx%dx%d grid, light (%g, %g, %g)", sz[i][0],
                     sz[i][1], sz[i][2], Ls[l][0], Ls[l][1], Ls[l][2]);
            xcase x = { name, 6, 0, 0, 0, 0, 0, 0, 0, 0, DEF, { Ls[l][0], Ls[l][1], Ls[l][2] },
                        v, 1.0 / 4096, NB_LIGHT_VOLUME, 0 };
            free(run(&x));
        }
        xcase x = { "light volume, shadow LOD 1.5", 7, 0, 0, 0, 0, 0, 0, 0, 1.5, DEF, { 0 }, v,
                    1.0 / 4096, NB_LIGHT_VOLUME, 0 };
        free(run(&x));
        nb_volume_destroy(v);
    }
    nb_volume *v = vol_fill(24, 17, 21, -1, 1);
    const double Ts[] = { 1e-30, 0.999 };
    for (int t = 0; t < 2; t++)
        for (int mode = 4; mode <= 7; mode++) {
            const double sigmas[] = { 0, 1e-6, 1e5 };
            for (int g = 0; g < 3; g++) {
                char name[96];
                snprintf(name, sizeof name, "min transmittance %g, stage %d, sigma %g", Ts[t], mode,
                         sigmas[g]);
                xcase x = { name, mode, 0, 0, 0, 0, mode == 4 ? sigmas[g] : 0,
                            mode > 4 ? sigmas[g] : 0, 0, 0, DEF, { 0 }, v, 1.0 / 4096,
                            NB_LIGHT_MARCH, Ts[t] };
                free(run(&x));
            }
        }
    nb_volume_destroy(v);
}

static void hdr_light_to_exr_and_png(void)
{
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    nb_scene s;
    nb_scene_defaults(&s, 6);
    s.volume = v;
    s.width = 32, s.height = 24;
    for (int c = 0; c < 3; c++)
        s.light_color[c] = 1e4;
    float *px = render_image(&s, NULL, 2, 16);
    double maxv = 0;
    for (int i = 0; px && i < 32 * 24 * 4; i++)
        maxv = fmax(maxv, px[i]);
    CHECK(px && finite_image(px, 32 * 24 * 4) && maxv > 10, "HDR render: max %g", maxv);
    char path[600];
    for (int f = 0; f < 2 && px; f++) {
        snprintf(path, sizeof path, "%s/hdr.%s", test_dir(), f ? "png" : "exr");
        CHECK(nb_image_write(path, 32, 24, px, &err) == NB_OK, "%s", err.msg);
        int w, h;
        float *in;
        CHECK(nb_image_read(path, &w, &h, &in, &err) == NB_OK, "%s", err.msg);
        double back = 0;
        for (int i = 0; i < w * h * 4; i++)
            back = fmax(back, in[i]);
        printf("  HDR light 1e4: max value %g, read back from %s: %g\n", maxv, f ? "PNG" : "EXR", back);
        CHECK(f ? back == 1.0 : fabs(back - maxv) <= 1e-6 * maxv, "%s: max %g", path, back);
        free(in);
    }
    free(px);
    nb_volume_destroy(v);
}

/* A float grid: every texel v, or one (the centre) v and the rest 0, or
 * a ramp of 0 .. v; box [-half, half]^3. */
static nb_volume *vol_float(int n, float v, int how, double half)
{
    float *t = calloc((size_t)n * n * n, sizeof *t);
    for (int i = 0; i < n * n * n; i++)
        t[i] = how == 0 ? v : how == 2 ? v * ((float)(i * 7919 % 13) / 12.0f) : 0;
    if (how == 1)
        t[(n / 2 * n + n / 2) * n + n / 2] = v;
    const double lo[3] = { -half, -half, -half }, hi[3] = { half, half, half };
    nb_volume *vol;
    nb_err err;
    CHECK(nb_volume_create(n, n, n, NB_F32, t, lo, hi, "float grid", &vol, &err) == NB_OK, "%s",
          err.msg);
    free(t);
    return vol;
}

/* Legal float data at the edge of float: densities near FLT_MAX, huge
 * sigma times density, a box of 1e18: never NaN, and the float kernels
 * saturate to the reference's limit (docs/extremes.md). */
static void float_grids_at_the_extremes(void)
{
    header();
    static const struct {
        const char *name;
        float v;
        int how, mode;
        double ss, half;
        nb_light_path light;
    } rows[] = {
        { "float grid of 3.4e38, stage 5", 3.4e38f, 0, 5, 0, 1, NB_LIGHT_MARCH },
        { "float grid of 5e37, stage 5", 5e37f, 0, 5, 0, 1, NB_LIGHT_MARCH },
        { "float grid of 1e30, sigma_s 1e9, stage 5", 1e30f, 0, 5, 1e9, 1, NB_LIGHT_MARCH },
        { "one texel of 3.4e38, stage 6", 3.4e38f, 1, 6, 0, 1, NB_LIGHT_MARCH },
        { "float densities 0..1000, stage 7", 1000.0f, 2, 7, 0, 1, NB_LIGHT_MARCH },
        { "float grid 0.5, box of 1e18, the camera inside, stage 5", 0.5f, 0, 5, 0, 5e17, NB_LIGHT_MARCH },
        { "float grid of 3.4e38, stage 6, light volume", 3.4e38f, 2, 6, 0, 1, NB_LIGHT_VOLUME },
        { "float grid of 3.4e38, stage 6, deep shadow map", 3.4e38f, 2, 6, 0, 1, NB_LIGHT_DEEP },
    };
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        nb_volume *v = vol_float(8, rows[i].v, rows[i].how, rows[i].half);
        xcase x = { rows[i].name, rows[i].mode, 0, 0, 0, 0, 0, rows[i].ss, 0, 0,
                    rows[i].half > 1 ? NAN : 2.5, NAN, NAN, NAN, { 0 }, v, 1.0 / 4096,
                    rows[i].light, 0 };
        free(run(&x));
        nb_volume_destroy(v);
    }
}

/* A float NRRD's spacings can make a box of 1e18 .. 2e30 (NB_BOX_MAX on
 * each side of 0) with the camera (|eye| <= 1e7) inside it: Embree
 * dropped boxes past 1.8e18 (rayq.c scales them).  Past NB_BOX_MAX a box
 * of 1e34 was 0.94 off: a step's rho dt saturates (NB_TAU_STEP_MAX).  A ramp of densities, sigma_s / size for optical
 * depths of a few, every light path. */
static void huge_boxes_the_camera_inside(void)
{
    header();
    const double sizes[] = { 1e18, 1e19, 1e22, 1e26, 1e30, 2 * NB_BOX_MAX }; /* past it: refused */
    static const struct {
        int mode;
        nb_light_path light;
        const char *what;
    } paths[] = { { 5, NB_LIGHT_MARCH, "stage 5" },
                  { 6, NB_LIGHT_VOLUME, "stage 6, light volume" },
                  { 6, NB_LIGHT_DEEP, "stage 6, deep shadow map" },
                  { 7, NB_LIGHT_MARCH, "stage 7" } };
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
        nb_volume *v = vol_float(8, 1.0f, 2, sizes[i] / 2);
        for (size_t p = 0; p < sizeof paths / sizeof paths[0]; p++) {
            char name[96];
            snprintf(name, sizeof name, "float ramp 0..1, box of %g, the camera inside, %s",
                     sizes[i], paths[p].what);
            xcase x = { name, paths[p].mode, 0, 0, 0, 0, 0, 8 / sizes[i], 0, 0, DEF, { 0 }, v,
                        1.0 / 4096, paths[p].light, 0 };
            float *ref = run(&x);
            if (ref && i == 0 && p == 0) /* not all black or all background */
                CHECK(ref[(9 * 24 + 12) * 4] > 1e-3 && ref[(9 * 24 + 12) * 4 + 3] < 0.999,
                      "%s: centre pixel %g, alpha %g", name, ref[(9 * 24 + 12) * 4],
                      ref[(9 * 24 + 12) * 4 + 3]);
            free(ref);
        }
        nb_volume_destroy(v);
    }
}

/* clang-format on */

static const nb_case cases[] = {
    { "coefficients", coefficients },
    { "step_counts", step_counts },
    { "long_sums_stay_accurate", long_sums_stay_accurate },
    { "empty_and_full_grids", empty_and_full_grids },
    { "opacity_at_tiny_and_huge_tau", opacity_at_tiny_and_huge_tau },
    { "cameras_at_the_edges", cameras_at_the_edges },
    { "tiny_and_huge_boxes", tiny_and_huge_boxes },
    { "lights_along_every_axis", lights_along_every_axis },
    { "small_and_odd_grids", small_and_odd_grids },
    { "light_paths_and_stopping", light_paths_and_stopping },
    { "hdr_light_to_exr_and_png", hdr_light_to_exr_and_png },
    { "float_grids_at_the_extremes", float_grids_at_the_extremes },
    { "huge_boxes_the_camera_inside", huge_boxes_the_camera_inside },
    { "exp_is_within_its_ulps", exp_is_within_its_ulps },
};
NB_TEST_MAIN(cases)
