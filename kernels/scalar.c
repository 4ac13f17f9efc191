/* scalar.c: the plain float kernel, one ray at a time: the portable
 * fallback and the baseline the SIMD kernels are measured against.  March
 * code: march_impl.h. */
#include <math.h>

#include "kernel.h"

#define REAL float
#define FN(name) f32_##name
#define R_EXP expf
#define R_EXPM1 expm1f
#include "march_impl.h"

int nb_slab_f32(const float o[3], const float d[3], const float bmin[3], const float bmax[3],
                float *tmin, float *tmax)
{
    return f32_slab(o, d, bmin, bmax, tmin, tmax);
}

float nb_sample_lod_f32(const nb_klevel *lv, int nlevels, float lod, const float p[3])
{
    return f32_sample_lod(lv, nlevels, lod, p);
}

void nb_scalar_trace(const nb_kscene *ks, const float o[3], const float d[3], float tmin,
                     float tmax, int hit, float out[4])
{
    f32_trace(ks, o, d, tmin, tmax, hit, out);
}

static void f32_span(const nb_kscene *ks, const nb_span *sp, float *rgba)
{
    const float o[3] = { (float)sp->o[0], (float)sp->o[1], (float)sp->o[2] };
    for (int i = 0; i < sp->n; i++) {
        const float d[3] = { (float)sp->d[i][0], (float)sp->d[i][1], (float)sp->d[i][2] };
        f32_trace(ks, o, d, (float)sp->tmin[i], (float)sp->tmax[i], sp->hit[i], rgba + 4 * i);
    }
}

const nb_kernel nb_kernel_scalar = { "scalar", f32_span };
