/* simd_scalar.h: the SIMD vocabulary at width 1, in portable C.
 * The same names as simd_avx2.h and simd_avx512.h: march_simd.h is
 * written once in them.  No intrinsics: libm's expf. */
#ifndef NB_SIMD_H
#define NB_SIMD_H
#include <math.h>
#include <stdint.h>

#define W               1
#define SIMD_NAME(name) name##_w1

typedef float vf;
typedef int32_t vi;
typedef int vm; /* 0 or 1 */

static inline vf vf_set1(float a) { return a; }
static inline vf vf_load(const float *p) { return *p; }
static inline void vf_store(float *p, vf a) { *p = a; }
static inline vf vf_add(vf a, vf b) { return a + b; }
static inline vf vf_sub(vf a, vf b) { return a - b; }
static inline vf vf_mul(vf a, vf b) { return a * b; }
static inline vf vf_div(vf a, vf b) { return a / b; }
static inline vf vf_fma(vf a, vf b, vf c) { return a * b + c; }
/* min and max return b when a is NaN, like minps/maxps. */
static inline vf vf_min(vf a, vf b) { return a < b ? a : b; }
static inline vf vf_max(vf a, vf b) { return a > b ? a : b; }
static inline vf vf_exp(vf a) { return expf(a); }
static inline vf vf_expm1(vf a) { return expm1f(a); }
static inline vf vf_lanes(void) { return 0.0f; } /* 0, 1, ..., W-1 */

/* n (<= W) pixels, RGBA interleaved, from the channels' vectors c */
static inline void vf_store_rgba(float *p, const vf c[4], int n)
{
    if (n > 0)
        p[0] = c[0], p[1] = c[1], p[2] = c[2], p[3] = c[3];
}

static inline vm vm_lt(vf a, vf b) { return a < b; }
static inline vm vm_gt(vf a, vf b) { return a > b; }
static inline vm vm_and(vm a, vm b) { return a & b; }
static inline vm vm_from_bits(unsigned bits) { return (int)(bits & 1u); }
static inline int vm_any(vm m) { return m != 0; }
static inline unsigned vm_bits(vm m) { return (unsigned)m; }
static inline vf vf_select(vm m, vf a, vf b) { return m ? a : b; }
static inline float vf_hmin(vf a) { return a; } /* the least lane (no NaN) */

static inline vi vi_set1(int32_t a) { return a; }
static inline vi vi_load(const int32_t *p) { return *p; }
static inline void vi_store(int32_t *p, vi a) { *p = a; }
static inline vi vi_add(vi a, vi b) { return a + b; }
static inline vi vi_mul(vi a, vi b) { return a * b; }
static inline vi vi_min(vi a, vi b) { return a < b ? a : b; }
static inline vi vi_and(vi a, vi b) { return a & b; }
static inline vi vi_srl(vi a, int n) { return (int32_t)((uint32_t)a >> n); }
static inline vm vi_eq(vi a, vi b) { return a == b; }
static inline int32_t vi_first(vi a) { return a; }     /* lane 0 */
static inline vi vi_trunc(vf a) { return (int32_t)a; } /* a in int range */
static inline vf vf_from_vi(vi a) { return (float)a; }
static inline vi vi_or(vi a, vi b) { return a | b; }
static inline int vi_all_zero(vi a) { return a == 0; }

#endif
