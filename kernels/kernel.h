/* kernel.h: what a marching kernel sees, and the table that names kernels.
 *
 * Kernels see plain data only: the grid's mip levels, the medium and light
 * of the stage, and a span of camera rays with their intervals.  They know
 * nothing of files, threads or windows.  The frame code (src/frame.c) fills
 * an nb_kscene once per frame and calls a kernel's `span` from any worker
 * thread; a kernel keeps no state between calls.
 */
#ifndef NB_KERNEL_H
#define NB_KERNEL_H

#include <stdint.h>

/* One mip level.  Texel values are raw: densities are value * vscale. */
typedef struct nb_klevel {
    int n[3];               /* texels per axis, x fastest                    */
    const uint8_t *u8;      /* exactly one of u8 and f is set                */
    const float *f;
    double vscale;          /* 1/255 for 8-bit texels, 1 for float ones      */
    double scale[3];        /* texel coordinate x = p * scale + offset; the  */
    double offset[3];       /* texel-centre rule is in march_impl.h          */
} nb_klevel;

enum { NB_MAX_LEVELS = 24 };

/* The scene as the kernels see it: units as in nb_scene (nimbus.h). */
typedef struct nb_kscene {
    int mode;                         /* 1..7                                */
    int chromatic;                    /* coefficients differ per channel     */
    int physical;                     /* compositing: 0 course, 1 physical   */
    int steps, light_steps;           /* N, M                                */
    double bmin[3], bmax[3];          /* the volume's box                    */
    double sigma_a[3], sigma_s[3], sigma_t[3];
    double light_dir[3];              /* unit, toward the light              */
    double light_color[3], ambient[3], background[3];
    double shadow_lod;                /* >= 0; 0 reads level 0               */
    int nlevels;
    nb_klevel level[NB_MAX_LEVELS];
} nb_kscene;

/* A span: up to NB_SPAN_MAX camera rays from one origin, with their box
 * intervals (tmin >= 0; hit[i] == 0 where the ray misses the box). */
enum { NB_SPAN_MAX = 16 };
typedef struct nb_span {
    int n;                            /* rays in this span, 1..NB_SPAN_MAX   */
    double o[3];
    double d[NB_SPAN_MAX][3];         /* unit directions                     */
    double tmin[NB_SPAN_MAX], tmax[NB_SPAN_MAX];
    uint8_t hit[NB_SPAN_MAX];
} nb_span;

/* A kernel writes n RGBA pixels (4 floats each) for a span. */
typedef struct nb_kernel {
    const char *name;
    void (*span)(const nb_kscene *ks, const nb_span *sp, float *rgba);
} nb_kernel;

extern const nb_kernel nb_kernel_reference; /* double precision: the oracle  */
extern const nb_kernel nb_kernel_scalar;    /* float: the portable baseline   */

/* The double-precision march of one ray over [tmin, tmax] (hit or not):
 * out = final RGB (composited) and alpha.  Tests call it directly. */
void nb_ref_trace(const nb_kscene *ks, const double o[3], const double d[3],
                  double tmin, double tmax, int hit, double out[4]);
/* The same march in float. */
void nb_scalar_trace(const nb_kscene *ks, const float o[3], const float d[3],
                     float tmin, float tmax, int hit, float out[4]);

/* The slab test and the texel-centre sampler, double instances (the
 * definitions every kernel mirrors; see march_impl.h). */
int nb_slab_ref(const double o[3], const double d[3], const double bmin[3],
                const double bmax[3], double *tmin, double *tmax);
double nb_sample_level_ref(const nb_klevel *lv, const double p[3]);
double nb_sample_lod_ref(const nb_klevel *lv, int nlevels, double lod, const double p[3]);
/* Their float instances (scalar.c), for the tests that tie them together. */
int nb_slab_f32(const float o[3], const float d[3], const float bmin[3], const float bmax[3],
                float *tmin, float *tmax);
float nb_sample_lod_f32(const nb_klevel *lv, int nlevels, float lod, const float p[3]);

#endif
