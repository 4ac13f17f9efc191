/* kernel.h: what a marching kernel sees, and the table that names kernels.
 *
 * Kernels see plain data only: the grid's mip levels, the medium and light
 * of the stage, and a span of camera rays with their intervals.  They know
 * nothing of files, threads or windows.  The renderer (src/renderer.c)
 * fills an nb_kscene when the scene changes and keeps it between frames
 * (src/cache.c); the frame code (src/frame.c) calls a kernel's `span` from
 * any worker thread; a kernel keeps no state between calls.
 */
#ifndef NB_KERNEL_H
#define NB_KERNEL_H

#include <stdatomic.h>
#include <stdint.h>

/* One mip level.  Texel values are raw: densities are value * vscale.
 * The f-prefixed fields are the same in float, and the index helpers, for
 * the SIMD kernels (filled by nb_kscene_prepare). */
typedef struct nb_klevel {
    int n[3];             /* texels per axis, x fastest                    */
    const uint8_t *u8;    /* exactly one of u8 and f is set; an 8-bit grid */
    const float *f;       /* has 8 readable bytes past its end             */
    const uint64_t *pack; /* or NULL: for each lower corner (i, j, k) its
                             2x2x2 texels in 8 bytes, byte b = corner
                             (b & 1, b >> 1 & 1, b >> 2), steps clamped    */
    double vscale;        /* 1/255 for 8-bit texels, 1 for float ones      */
    double scale[3];      /* texel coordinate x = p * scale + offset; the  */
    double offset[3];     /* texel-centre rule is in reference.c           */
    float fscale[3], foffset[3], fvscale;
    float fnmax[3];     /* n - 1: the last texel centre                   */
    int32_t imax[3];    /* the largest lower corner: max(n - 2, 0)        */
    int32_t sx, sy, sz; /* index steps to the upper corner (0 if n = 1)   */
    /* Occupancy, for skipping empty space: bricks of B^3 lower corners
     * (B = 1 << oshift), brick (bx, by, bz) holding the corners bx B ..
     * bx B + B - 1 and so on; occ[bx + onb[0] (by + onb[1] bz)] is 0 when
     * every texel a fetch with its lower corner there reads is 0, so such a
     * fetch is exactly 0 and need not be made.  NULL: never skip. */
    const uint8_t *occ;
    int32_t oshift, onb[3];
    float fmargin[3]; /* derived: how far inside a brick's faces a jump
                         over empty steps stops, in texels: more than
                         the float error of a sample's coordinate     */
    /* NULL: u8, f and pack hold the n[0] n[1] n[2] texels, x fastest.  Or
     * bricked: they hold the occupancy's bricks (B^3 lower corners each),
     * every brick as its (B + 1)^3 texels, x fastest, those of its upper
     * faces the next brick's (clamped to the grid), so one fetch reads one
     * brick; brick[b] is the index of brick b's first texel, 0 (a brick of
     * zeros) for the empty ones.  Then the steps are 1, B + 1, (B + 1)^2. */
    const uint32_t *brick;
} nb_klevel;

/* The index in u8, f or pack of lower corner (i, j, k) (each within 0 ..
 * imax): the definition every kernel mirrors. */
static inline long nb_klevel_corner(const nb_klevel *l, int i, int j, int k)
{
    if (!l->brick)
        return i + (long)l->n[0] * (j + (long)l->n[1] * k);
    const int sh = l->oshift, m = (1 << sh) - 1, e = (1 << sh) + 1;
    const long b = (i >> sh) + (long)l->onb[0] * ((j >> sh) + (long)l->onb[1] * (k >> sh));
    return (long)l->brick[b] + (i & m) + e * ((j & m) + (long)e * (k & m));
}

/* Texel (x, y, z)'s raw value (each within 0 .. n - 1), either layout. */
static inline double nb_klevel_texel(const nb_klevel *l, int x, int y, int z)
{
    long idx;
    if (!l->brick) {
        idx = x + (long)l->n[0] * (y + (long)l->n[1] * z);
    } else { /* in the brick of the corner below it, or at it */
        const int c[3] = { x < l->n[0] - 1 || x == 0 ? x : x - 1,
                           y < l->n[1] - 1 || y == 0 ? y : y - 1,
                           z < l->n[2] - 1 || z == 0 ? z : z - 1 };
        const long e = (1 << l->oshift) + 1;
        idx =
            nb_klevel_corner(l, c[0], c[1], c[2]) + (x - c[0]) + e * ((y - c[1]) + e * (z - c[2]));
    }
    return l->u8 ? (double)l->u8[idx] : (double)l->f[idx];
}

enum { NB_MAX_LEVELS = 24 };

#define NB_PI 3.14159265358979323846 /* (nimbus.h has the same, for its callers) */

/* Where stages 5-7 find the light's optical depth (in units of sigma_t). */
typedef enum nb_klight {
    NB_KLIGHT_MARCH,  /* M samples toward the light (docs/spec.md)           */
    NB_KLIGHT_VOLUME, /* `light` at the view sample: a light volume on level
                         0's texel centres (the same n and transform)       */
    NB_KLIGHT_DEEP    /* `light` at light_xf p: a deep shadow map, aligned
                         with the light                                     */
} nb_klight;

/* What a stage models (docs/spec.md; nimbus.h's nb_stage_* say the same for
 * the library's callers). */
static inline int nb_kstage_scatters(int mode) { return mode >= 5; } /* 5-7: a light */
static inline int nb_kstage_ambient(int mode) { return mode >= 6; }  /* 6-7          */

/* The scene as the kernels see it: units as in nb_scene (nimbus.h).  The
 * f-prefixed and light_ fields are derived (nb_kscene_prepare). */
typedef struct nb_kscene {
    int mode;                /* 1..7                                */
    int chromatic;           /* coefficients differ per channel     */
    int physical;            /* compositing: 0 course, 1 physical   */
    int steps, light_steps;  /* N, M                                */
    double bmin[3], bmax[3]; /* the volume's box                    */
    double sigma_a[3], sigma_s[3], sigma_t[3];
    double light_dir[3]; /* unit, toward the light              */
    double light_color[3], ambient[3], background[3];
    double shadow_lod;     /* >= 0; 0 reads level 0               */
    int step_integral;     /* stages 5-7: 0 weighs step i by
                              e^-tau_i, tau_i including the step's
                              own depth (docs/spec.md); 1 by the
                              step's integral of e^-tau, (e^-tau_{i-1}
                              - e^-tau_i) / sigma_t (passes: K > 1) */
    double light_jensen;   /* passes: the gain J of the light
                              march's second-order correction
                              (march_simd.h light_depth), 0..1;
                              0 turns it off                      */
    nb_klight light_path;  /* stages 5-7: where the light's optical
                              depth comes from                    */
    nb_klevel light;       /* float texels (f), for the volume and
                              deep paths; deep: scale 1, offset 0 */
    double light_xf[3][4]; /* deep: texel coordinate k of world point
                              p: sum_a xf[k][a] p[a] + xf[k][3]   */
    float flight_xf[3][4];
    int ao;                   /* stages 6-7: the ambient light times
                                 ao_level's value at the view sample */
    nb_klevel ao_level;       /* its own n and transform; u8 or f    */
    double min_transmittance; /* stages 4-7: a view ray stops once its
                                 transmittance is below this on every
                                 channel (0: never)                  */
    int nlevels;
    nb_klevel level[NB_MAX_LEVELS];
    /* derived */
    int lod_mode;        /* 0 level 0; 1 level lod_k0; 2 blend  */
    int lod_k0;          /* ... of lod_k0 and lod_k0 + 1        */
    float lod_w;         /* weight of lod_k0 + 1                */
    float flight[3];     /* light direction                     */
    float light_inv[3];  /* 1 / L per axis, 0 where L is 0      */
    float light_face[3]; /* the box face each lit axis exits by */
    float fsigma_a, fsigma_t[3], fsigma_s4pi[3];
    float flight_jensen; /* light_jensen / 8, or 0 where M is odd */
    int stops;           /* min_transmittance > 0, and then     */
    double stop_tau;     /* -ln(min_transmittance): the optical */
    float fstop_tau;     /* depth where a ray stops             */
    float flight_color[3], fambient[3], fbackground[3];
} nb_kscene;

/* Fills the derived fields; call after the others are set. */
void nb_kscene_prepare(nb_kscene *ks);
/* The same for one level (all but fmargin). */
void nb_klevel_prepare(nb_klevel *l);
/* Sets light_jensen to gain and its derived field. */
void nb_kscene_jensen(nb_kscene *ks, double gain);
/* Sets the shadow level of detail's derived fields for lod. */
void nb_kscene_lod(nb_kscene *ks, double lod);

/* The float kernels' saturation: a step's rho dt and sigma rho dt, and a
 * light ray's depth, are taken at most this.  With densities at most
 * NB_DENSITY_MAX (1e20) and sigma at most 1e9, it is reached only where
 * e^-tau is 0 in float already; the sums of up to 1e6 steps stay below
 * 1e36, finite.  docs/extremes.md has the range where they match the
 * reference. */
#define NB_TAU_STEP_MAX 1e30f

/* Samples, counted per worker: the view and light samples of the integral,
 * and how many of them were not fetched (skipped: their fetches could
 * only read zeros).  When cost is not NULL, the span adds each pixel's
 * fetched samples (those its lane fetched) to cost[i] for pixel i of the
 * span. */
typedef struct nb_kstats {
    uint64_t view, light, skipped;
    uint64_t *cost;
    float *depth;             /* NULL, or the span writes depth[i] for its pixel i: the
                                 distance from the origin along the ray the pixel's
                                 light comes from (stages 5-7: the steps' depths
                                 weighed by what each adds to channel 0's light; -1
                                 where none adds any, or the ray misses the box;
                                 stages 1-4: the middle of the ray's chord) */
    const atomic_int *cancel; /* NULL, or non-zero: stop marching (the frame
                                 is dropped); read once a view step       */
} nb_kstats;

static inline int nb_kstats_cancelled(const nb_kstats *st)
{
    return st->cancel && atomic_load_explicit(st->cancel, memory_order_relaxed);
}

/* A span: up to NB_SPAN_MAX camera rays from one origin, with their box
 * intervals (tmin >= 0; hit[i] == 0 where the ray misses the box), and
 * where in each step ray i samples: view step j at (j + view[i]) dt, light
 * step j at (j + light[i]) ds, offsets in [0, 1]; 0.5 is docs/spec.md's
 * midpoints (one pass), others are a pass of the progressive sequence.
 * Every entry of the arrays holds a value, those past n too (any finite
 * one: they are read as whole vectors and masked off). */
enum { NB_SPAN_MAX = 16 };
_Static_assert(NB_SPAN_MAX % 16 == 0, "a span is whole vectors of every width");
typedef struct nb_span {
    int n; /* rays in this span, 1..NB_SPAN_MAX   */
    double o[3];
    double d[NB_SPAN_MAX][3]; /* unit directions                     */
    double tmin[NB_SPAN_MAX], tmax[NB_SPAN_MAX];
    float view[NB_SPAN_MAX], light[NB_SPAN_MAX]; /* sample offsets in a step */
    uint8_t hit[NB_SPAN_MAX];
} nb_span;

/* A kernel writes n RGBA pixels (4 floats each) for a span and adds the
 * samples it took to st; `sample` gives the density at n points at mip
 * level lod (the tests, and the deep bake's short chords).  `width` is
 * the rays per packet. */
typedef struct nb_kernel {
    const char *name;
    const char *isa; /* the CPU features it needs (dispatch.c's check):
                        "avx2", "avx512", or NULL for any CPU           */
    int width;
    int reads_pack; /* 1: fetches 8-bit level 0 through nb_klevel.pack  */
    int exact_rays; /* 1: its rays' box intervals come from the double
                       slab test (nb_slab_ref), never from float ray
                       queries: the oracle's                          */
    void (*span)(const nb_kscene *ks, const nb_span *sp, float *rgba, nb_kstats *st);
    void (*sample)(const nb_kscene *ks, float lod, int n, const float (*p)[3], float *out);
    /* The light's optical depth (units of sigma_t) at n points, marched as
     * the view samples of stages 5-7 march it: M midpoint samples to the
     * box's exit, at the shadow level of detail; for light volumes. */
    void (*light_bake)(const nb_kscene *ks, int n, const float (*p)[3], float *depth);
    /* Densities at the shadow level of detail at the n points o + k step,
     * k = 0 .. n - 1, of a line; for deep shadow maps. */
    void (*sample_line)(const nb_kscene *ks, int n, const double o[3], const double step[3],
                        float *out);
    /* e^x and e^x - 1 at n points, as the march computes them (for the
     * measurement of their error: tests/test_extremes.c, perf/). */
    void (*exp)(int n, const float *x, float *e, float *em1);
} nb_kernel;

/* |got - want| in ulps of want as a float (2^-149 below 2^-126), 0 where
 * both overflow alike: how nb_kernel.exp's error is measured. */
double nb_float_ulps(float got, double want);

extern const nb_kernel nb_kernel_reference; /* double precision: the oracle  */
extern const nb_kernel nb_kernel_w1;        /* float, one lane: the portable fallback */
extern const nb_kernel nb_kernel_avx2;      /* 8 lanes, AVX2 + FMA (x86-64 builds)   */
extern const nb_kernel nb_kernel_avx512;    /* 16 lanes, AVX-512F (x86-64 builds)    */

/* The kernels this build has, best first, NULL-ended (a constant table). */
const nb_kernel *const *nb_kernels_built(void);
/* The kernels this build has and this CPU runs, best first, NULL-ended. */
const nb_kernel *const *nb_kernels_available(void);
/* A kernel by name ("auto": the best available); NULL if unknown or the CPU
 * cannot run it.  *why, when not NULL, says which. */
const nb_kernel *nb_kernel_find(const char *name, const char **why);

/* The double-precision march of one ray over [tmin, tmax] (hit or not):
 * out = final RGB (composited) and alpha, sampling the midpoints of the
 * steps (nb_ref_trace) or at offsets view and light within them (_at).
 * Tests call them directly. */
void nb_ref_trace(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                  double tmax, int hit, double out[4]);
void nb_ref_trace_at(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                     double tmax, int hit, double view, double light, double out[4]);

/* The slab test and the texel-centre sampler, double instances (the
 * definitions every kernel mirrors; see reference.c). */
int nb_slab_ref(const double o[3], const double d[3], const double bmin[3], const double bmax[3],
                double *tmin, double *tmax);
double nb_sample_level_ref(const nb_klevel *lv, const double p[3]);
double nb_sample_lod_ref(const nb_klevel *lv, int nlevels, double lod, const double p[3]);

#endif
