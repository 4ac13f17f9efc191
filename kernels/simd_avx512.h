/* simd_avx512.h: the SIMD vocabulary at width 16, AVX-512F, exp inline
 * (exp_simd.h).  Compile with -mavx512f -mavx512bw -mavx512vbmi -mfma. */
#ifndef NB_SIMD_H
#define NB_SIMD_H
#include <immintrin.h>
#include <stdint.h>
#include <string.h>

#define W               16
#define SIMD_NAME(name) name##_avx512

typedef __m512 vf;
typedef __m512i vi;
typedef __mmask16 vm;

static inline vf vf_set1(float a) { return _mm512_set1_ps(a); }
static inline vf vf_load(const float *p) { return _mm512_loadu_ps(p); }
static inline void vf_store(float *p, vf a) { _mm512_storeu_ps(p, a); }
static inline vf vf_add(vf a, vf b) { return _mm512_add_ps(a, b); }
static inline vf vf_sub(vf a, vf b) { return _mm512_sub_ps(a, b); }
static inline vf vf_mul(vf a, vf b) { return _mm512_mul_ps(a, b); }
static inline vf vf_div(vf a, vf b) { return _mm512_div_ps(a, b); }
static inline vf vf_fma(vf a, vf b, vf c) { return _mm512_fmadd_ps(a, b, c); }
static inline vf vf_min(vf a, vf b) { return _mm512_min_ps(a, b); }
static inline vf vf_max(vf a, vf b) { return _mm512_max_ps(a, b); }
/* to the nearest integer, ties to even */
static inline vf vf_round(vf a)
{
    return _mm512_roundscale_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
}
static inline vf vf_lanes(void)
{
    return _mm512_setr_ps(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
}

/* n (<= W) pixels, RGBA interleaved, from the channels' vectors c: a
 * transpose of 4 x 16 in registers (pixel k at 4 k) */
static inline void vf_store_rgba(float *p, const vf c[4], int n)
{
    const __m512 rg0 = _mm512_unpacklo_ps(c[0], c[1]), rg1 = _mm512_unpackhi_ps(c[0], c[1]);
    const __m512 ba0 = _mm512_unpacklo_ps(c[2], c[3]), ba1 = _mm512_unpackhi_ps(c[2], c[3]);
    /* u_m's 128-bit lane j holds pixel 4 j + m */
    const __m512 u0 = _mm512_shuffle_ps(rg0, ba0, 0x44), u1 = _mm512_shuffle_ps(rg0, ba0, 0xEE);
    const __m512 u2 = _mm512_shuffle_ps(rg1, ba1, 0x44), u3 = _mm512_shuffle_ps(rg1, ba1, 0xEE);
    const __m512 v0 = _mm512_shuffle_f32x4(u0, u1, 0x44), v1 = _mm512_shuffle_f32x4(u2, u3, 0x44);
    const __m512 v2 = _mm512_shuffle_f32x4(u0, u1, 0xEE), v3 = _mm512_shuffle_f32x4(u2, u3, 0xEE);
    const __m512 q[4] = { _mm512_shuffle_f32x4(v0, v1, 0x88), _mm512_shuffle_f32x4(v0, v1, 0xDD),
                          _mm512_shuffle_f32x4(v2, v3, 0x88), _mm512_shuffle_f32x4(v2, v3, 0xDD) };
    for (int k = 0; k < 4; k++) {
        const int m = n - 4 * k; /* pixels of this store */
        if (m > 0)
            _mm512_mask_storeu_ps(p + 16 * k, (__mmask16)(m >= 4 ? 0xFFFF : (1u << 4 * m) - 1),
                                  q[k]);
    }
}

static inline vm vm_lt(vf a, vf b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
static inline vm vm_gt(vf a, vf b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
static inline vm vm_and(vm a, vm b) { return (vm)(a & b); }
static inline vm vm_from_bits(unsigned bits) { return (vm)bits; }
static inline int vm_any(vm m) { return m != 0; }
static inline unsigned vm_bits(vm m) { return m; }
static inline vf vf_select(vm m, vf a, vf b) { return _mm512_mask_blend_ps(m, b, a); }
static inline float vf_hmin(vf a) { return _mm512_reduce_min_ps(a); } /* the least lane (no NaN) */

static inline vi vi_set1(int32_t a) { return _mm512_set1_epi32(a); }
static inline vi vi_load(const int32_t *p) { return _mm512_loadu_si512(p); }
static inline void vi_store(int32_t *p, vi a) { _mm512_storeu_si512(p, a); }
static inline vi vi_add(vi a, vi b) { return _mm512_add_epi32(a, b); }
static inline vi vi_mul(vi a, vi b) { return _mm512_mullo_epi32(a, b); }
static inline vi vi_min(vi a, vi b) { return _mm512_min_epi32(a, b); }
static inline vi vi_and(vi a, vi b) { return _mm512_and_si512(a, b); }
static inline vi vi_srl(vi a, int n) { return _mm512_srli_epi32(a, (unsigned)n); }
static inline vi vi_sra(vi a, int n) { return _mm512_srai_epi32(a, (unsigned)n); }
static inline vi vi_sll(vi a, int n) { return _mm512_slli_epi32(a, (unsigned)n); }
static inline vi vi_sub(vi a, vi b) { return _mm512_sub_epi32(a, b); }
static inline vf vi_as_vf(vi a) { return _mm512_castsi512_ps(a); } /* the bits */
static inline vm vi_eq(vi a, vi b) { return _mm512_cmpeq_epi32_mask(a, b); }
static inline int32_t vi_first(vi a) { return _mm512_cvtsi512_si32(a); } /* lane 0 */
static inline vi vi_trunc(vf a) { return _mm512_cvttps_epi32(a); }
static inline vf vf_from_vi(vi a) { return _mm512_cvtepi32_ps(a); }
static inline vi vi_or(vi a, vi b) { return _mm512_or_si512(a, b); }
static inline int vi_all_zero(vi a) { return _mm512_test_epi32_mask(a, a) == 0; }
#define SIMD_GATHER_FLOAT 1 /* fetch float texels with vf_gather (march_simd.h) */
static inline vf vf_gather(const float *base, vi idx) { return _mm512_i32gather_ps(idx, base, 4); }
/* Texels idx and idx + 1 of every lane into lo and hi: one 8-byte load a
 * lane (scalar loads, 1.01-1.07x the two 64-bit gathers of 8 they replace:
 * docs/measurements.md and perf/loads.c), then the pairs split (vpermt2ps). */
#define SIMD_GATHER_PAIR 1
static inline void vf_gather_pair(const float *base, vi idx, vf *lo, vf *hi)
{
    uint32_t id[16]; /* unsigned: loaded zero-extended */
    _mm512_storeu_si512(id, idx);
    uint64_t q[16];
    for (int k = 0; k < 16; k++)
        memcpy(&q[k], base + id[k], 8);
    const __m512 a = _mm512_castsi512_ps(_mm512_loadu_si512(q));
    const __m512 b = _mm512_castsi512_ps(_mm512_loadu_si512(q + 8));
    const __m512i even =
        _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    *lo = _mm512_permutex2var_ps(a, even, b);
    *hi = _mm512_permutex2var_ps(a, _mm512_add_epi32(even, _mm512_set1_epi32(1)), b);
}

/* The eight corners of W trilinear samples from the 8-byte neighbourhood
 * pack (kernel.h): one 64-bit load per lane, then vpermt2b gathers byte c
 * of every lane (byte 8 l + c of the two loaded vectors) into a row.
 * Returns 0 when sparse and every corner is 0 (c then unset), else 1. */
#define SIMD_FETCH_PACK 1
static inline int vf_fetch_pack(const uint64_t *pack, vi idx, vf c[8], int sparse)
{
    uint32_t id[16]; /* unsigned: loaded zero-extended (signed: a sign extension each) */
    _mm512_storeu_si512(id, idx);
    uint64_t q[16];
    for (int k = 0; k < 16; k++)
        q[k] = pack[id[k]];
    const __m512i z0 = _mm512_loadu_si512(q), z1 = _mm512_loadu_si512(q + 8);
    const __m512i any = _mm512_or_si512(z0, z1);
    if (sparse && !_mm512_test_epi64_mask(any, any))
        return 0;
    static const uint8_t sel[2][64] = {
#define ROW(c)                                                                                     \
    8 * 0 + c, 8 * 1 + c, 8 * 2 + c, 8 * 3 + c, 8 * 4 + c, 8 * 5 + c, 8 * 6 + c, 8 * 7 + c,        \
        8 * 8 + c, 8 * 9 + c, 8 * 10 + c, 8 * 11 + c, 8 * 12 + c, 8 * 13 + c, 8 * 14 + c,          \
        8 * 15 + c
        { ROW(0), ROW(1), ROW(2), ROW(3) },
        { ROW(4), ROW(5), ROW(6), ROW(7) },
#undef ROW
    };
    for (int g = 0; g < 2; g++) {
        __m512i r = _mm512_permutex2var_epi8(z0, _mm512_loadu_si512(sel[g]), z1);
        c[4 * g + 0] = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32(r, 0)));
        c[4 * g + 1] = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32(r, 1)));
        c[4 * g + 2] = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32(r, 2)));
        c[4 * g + 3] = _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm512_extracti32x4_epi32(r, 3)));
    }
    return 1;
}

#include "exp_simd.h"

#endif
