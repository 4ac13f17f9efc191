/* ktest.h: running every compiled kernel on one ray, lane by lane.
 *
 * kernel_trace puts the ray in lane `lane` of a span whose other lanes
 * hold other rays (garbage for this ray), runs the kernel, checks that no
 * pixel past the span was written, and that the other lanes' pixels are
 * untouched by this ray (the same bits when the lane holds another ray
 * instead), and returns the ray's pixel. */
#ifndef NB_KTEST_H
#define NB_KTEST_H

#include "check.h"
#include "internal.h"

/* The float kernels this CPU runs (not the reference). */
static inline int float_kernels(const nb_kernel **out)
{
    int n = 0;
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++)
        if (*k != &nb_kernel_reference)
            out[n++] = *k;
    return n;
}

/* A float grid in [-1, 1]^3 of n^3 texels, value f(u) at texel centres. */
static inline nb_volume *test_grid(int n, double (*f)(const double u[3]))
{
    float *t = malloc((size_t)n * n * n * sizeof *t);
    for (int k = 0; k < n; k++)
        for (int j = 0; j < n; j++)
            for (int i = 0; i < n; i++) {
                const double u[3] = { (i + 0.5) / n, (j + 0.5) / n, (k + 0.5) / n };
                t[i + n * (j + n * k)] = (float)f(u);
            }
    const double lo[3] = { -1, -1, -1 }, hi[3] = { 1, 1, 1 };
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_create(n, n, n, NB_F32, t, lo, hi, "grid", &v, &err) == NB_OK, "%s", err.msg);
    free(t);
    return v;
}

#ifdef NB_DATA_DIR
#include <unistd.h>
/* Runs fn on each of the practice's data sets (their headers in volumes/,
 * their data in NB_DATA_DIR); skips the case when the data is absent. */
static inline void each_data_set(void (*fn)(const char *name, const nb_volume *v))
{
    char probe[1024];
    snprintf(probe, sizeof probe, "%s/disney_cloud.data", NB_DATA_DIR);
    if (access(probe, R_OK) != 0)
        SKIP("no %s: the practice's data is not beside the project", probe);
    const char *names[] = { "disney_cloud", "bunny", "cloud" };
    for (int i = 0; i < 3; i++) {
        char path[1024];
        snprintf(path, sizeof path, "%s/%s.nhdr", NB_VOLUMES_DIR, names[i]);
        nb_volume *v;
        nb_err err;
        if (nb_nrrd_load(path, &v, &err) != NB_OK) {
            CHECK(0, "%s", err.msg);
            continue;
        }
        fn(names[i], v);
        nb_volume_destroy(v);
    }
}
#endif

/* The largest difference of n floats, and (when mean is not NULL) the mean
 * one. */
static inline double max_diff(const float *a, const float *b, size_t n, double *mean)
{
    double worst = 0, sum = 0;
    for (size_t i = 0; i < n; i++) {
        const double d = fabs((double)a[i] - b[i]);
        worst = d > worst ? d : worst;
        sum += d;
    }
    if (mean)
        *mean = n ? sum / n : 0;
    return worst;
}

/* nimbus's procedural cloud (NULL, and a failed check, on error). */
static inline nb_volume *test_procedural(void)
{
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    return v;
}

/* A stage's default scene over v with N steps. */
static inline nb_scene test_scene(const nb_volume *v, int mode, int steps)
{
    nb_scene s;
    nb_scene_defaults(&s, mode);
    s.volume = v;
    s.steps = steps;
    return s;
}

/* A renderer; NULL (and a failed check) on error. */
static inline nb_renderer *test_renderer(const char *kernel, int threads, int tile)
{
    nb_renderer_desc d = { .threads = threads, .tile = tile, .kernel = kernel };
    nb_renderer *r;
    nb_err err;
    if (nb_renderer_create(&d, &r, &err) != NB_OK) {
        CHECK(0, "%s", err.msg);
        return NULL;
    }
    return r;
}

/* A whole frame of s with the named kernel; NULL (and a failed check) on
 * error.  The caller frees it. */
static inline float *render_image(const nb_scene *s, const char *kernel, int threads, int tile)
{
    nb_renderer *r = test_renderer(kernel, threads, tile);
    if (!r)
        return NULL;
    nb_err err;
    float *px = malloc((size_t)s->width * s->height * 4 * sizeof *px);
    CHECK(nb_render(r, s, px, &err) == NB_OK, "%s", err.msg);
    nb_renderer_destroy(r);
    return px;
}

/* How an image of n floats differs from a reference: the largest and the
 * rms difference, and whether it holds a NaN or an infinity. */
typedef struct image_diff {
    double max, rms;
    int nonfinite;
} image_diff;

static inline image_diff diff_images(const float *img, const float *ref, size_t n)
{
    image_diff d = { 0, 0, 0 };
    for (size_t i = 0; i < n; i++) {
        const double e = fabs((double)img[i] - ref[i]);
        d.nonfinite |= !isfinite(img[i]);
        d.max = e > d.max ? e : d.max;
        d.rms += e * e;
    }
    d.rms = n ? sqrt(d.rms / n) : 0;
    return d;
}

/* Each float kernel's image of s against the reference kernel's (2
 * threads, tiles of 16): fn gets each kernel's name and difference.
 * Returns the reference image (the caller frees it), NULL if it failed. */
static inline float *
each_kernel_vs_reference(const nb_scene *s,
                         void (*fn)(const char *kernel, image_diff d, void *user), void *user)
{
    const size_t n = (size_t)s->width * s->height * 4;
    float *ref = render_image(s, "reference", 2, 16);
    const nb_kernel *k[8];
    const int nk = ref ? float_kernels(k) : 0;
    for (int i = 0; i < nk; i++) {
        float *f = render_image(s, k[i]->name, 2, 16);
        if (f)
            fn(k[i]->name, diff_images(f, ref, n), user);
        free(f);
    }
    return ref;
}

static inline void kernel_trace(const nb_kernel *k, const nb_kscene *ks, const double o[3],
                                const double d[3], double t0, double t1, int hit, int lane,
                                float out[4])
{
    nb_span sp;
    memset(&sp, 0, sizeof sp);
    sp.n = lane + 1 + (lane % 3); /* the ray is not always the last lane */
    if (sp.n > NB_SPAN_MAX)
        sp.n = NB_SPAN_MAX;
    for (int i = 0; i < NB_SPAN_MAX; i++) /* the midpoints; other offsets: kernel_trace_at */
        sp.view[i] = sp.light[i] = 0.5f;
    memcpy(sp.o, o, sizeof sp.o);
    unsigned s = 99u + (unsigned)lane;
    for (int i = 0; i < sp.n; i++) {
        double g[3], n2 = 0;
        for (int a = 0; a < 3; a++) {
            s = s * 1664525u + 1013904223u;
            g[a] = (s >> 8) * (2.0 / 16777216.0) - 1 + (a == 0);
            n2 += g[a] * g[a];
        }
        for (int a = 0; a < 3; a++)
            sp.d[i][a] = g[a] / sqrt(n2);
        sp.hit[i] =
            (uint8_t)nb_slab_ref(sp.o, sp.d[i], ks->bmin, ks->bmax, &sp.tmin[i], &sp.tmax[i]);
    }
    memcpy(sp.d[lane], d, sizeof sp.d[lane]);
    sp.tmin[lane] = t0;
    sp.tmax[lane] = t1;
    sp.hit[lane] = (uint8_t)hit;
    float px[(NB_SPAN_MAX + 2) * 4];
    for (int i = 0; i < (NB_SPAN_MAX + 2) * 4; i++)
        px[i] = -12345.0f;
    nb_kstats st = { 0 };
    k->span(ks, &sp, px, &st);
    for (int i = sp.n * 4; i < (NB_SPAN_MAX + 2) * 4; i++)
        CHECK(px[i] == -12345.0f, "%s wrote past the span (float %d)", k->name, i);
    /* the same span with another ray in the lane: its neighbours must not change */
    nb_span other = sp;
    const double od[3] = { -d[1], d[0] + 0.3, d[2] - 0.2 };
    double n2 = od[0] * od[0] + od[1] * od[1] + od[2] * od[2];
    for (int a = 0; a < 3; a++)
        other.d[lane][a] = n2 > 0 ? od[a] / sqrt(n2) : (a == 0);
    other.hit[lane] = (uint8_t)nb_slab_ref(other.o, other.d[lane], ks->bmin, ks->bmax,
                                           &other.tmin[lane], &other.tmax[lane]);
    float px2[NB_SPAN_MAX * 4];
    k->span(ks, &other, px2, &st);
    for (int i = 0; i < sp.n; i++)
        if (i != lane)
            CHECK(!memcmp(px + 4 * i, px2 + 4 * i, 4 * sizeof *px),
                  "%s: lane %d's pixel "
                  "changed with the ray in lane %d",
                  k->name, i, lane);
    memcpy(out, px + 4 * lane, 4 * sizeof *out);
}

#endif
