/* simd_avx2.h: the SIMD vocabulary at width 8, AVX2 + FMA, exp inline
 * (exp_simd.h).  Compile with -mavx2 -mfma. */
#ifndef NB_SIMD_H
#define NB_SIMD_H
#include <immintrin.h>
#include <stdint.h>

#define W               8
#define SIMD_NAME(name) name##_avx2

typedef __m256 vf;
typedef __m256i vi;
typedef __m256 vm; /* all ones or all zeros per lane */

static inline vf vf_set1(float a) { return _mm256_set1_ps(a); }
static inline vf vf_load(const float *p) { return _mm256_loadu_ps(p); }
static inline void vf_store(float *p, vf a) { _mm256_storeu_ps(p, a); }
static inline vf vf_add(vf a, vf b) { return _mm256_add_ps(a, b); }
static inline vf vf_sub(vf a, vf b) { return _mm256_sub_ps(a, b); }
static inline vf vf_mul(vf a, vf b) { return _mm256_mul_ps(a, b); }
static inline vf vf_div(vf a, vf b) { return _mm256_div_ps(a, b); }
static inline vf vf_fma(vf a, vf b, vf c) { return _mm256_fmadd_ps(a, b, c); }
static inline vf vf_min(vf a, vf b) { return _mm256_min_ps(a, b); }
static inline vf vf_max(vf a, vf b) { return _mm256_max_ps(a, b); }
/* to the nearest integer, ties to even */
static inline vf vf_round(vf a)
{
    return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
}
static inline vf vf_lanes(void) { return _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7); }

/* n (<= W) pixels, RGBA interleaved, from the channels' vectors c: a
 * transpose of 4 x 8 in registers */
static inline void vf_store_rgba(float *p, const vf c[4], int n)
{
    const __m256 rg0 = _mm256_unpacklo_ps(c[0], c[1]), rg1 = _mm256_unpackhi_ps(c[0], c[1]);
    const __m256 ba0 = _mm256_unpacklo_ps(c[2], c[3]), ba1 = _mm256_unpackhi_ps(c[2], c[3]);
    const __m256 p04 = _mm256_shuffle_ps(rg0, ba0, 0x44), p15 = _mm256_shuffle_ps(rg0, ba0, 0xEE);
    const __m256 p26 = _mm256_shuffle_ps(rg1, ba1, 0x44), p37 = _mm256_shuffle_ps(rg1, ba1, 0xEE);
    const __m256 q[4] = { _mm256_permute2f128_ps(p04, p15, 0x20),
                          _mm256_permute2f128_ps(p26, p37, 0x20),
                          _mm256_permute2f128_ps(p04, p15, 0x31),
                          _mm256_permute2f128_ps(p26, p37, 0x31) };
    if (n == W) {
        for (int k = 0; k < 4; k++)
            _mm256_storeu_ps(p + 8 * k, q[k]);
        return;
    }
    float t[4 * W];
    for (int k = 0; k < 4; k++)
        _mm256_storeu_ps(t + 8 * k, q[k]);
    for (int i = 0; i < 4 * n; i++)
        p[i] = t[i];
}

static inline vm vm_lt(vf a, vf b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
static inline vm vm_gt(vf a, vf b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }
static inline vm vm_and(vm a, vm b) { return _mm256_and_ps(a, b); }
static inline vm vm_from_bits(unsigned bits)
{
    const __m256i bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
    __m256i b = _mm256_and_si256(_mm256_set1_epi32((int)bits), bit);
    return _mm256_castsi256_ps(_mm256_cmpeq_epi32(b, bit));
}
static inline int vm_any(vm m) { return _mm256_movemask_ps(m) != 0; }
static inline unsigned vm_bits(vm m) { return (unsigned)_mm256_movemask_ps(m); }
static inline vf vf_select(vm m, vf a, vf b) { return _mm256_blendv_ps(b, a, m); }
static inline float vf_hmin(vf a) /* the least lane (no NaN) */
{
    __m128 m = _mm_min_ps(_mm256_castps256_ps128(a), _mm256_extractf128_ps(a, 1));
    m = _mm_min_ps(m, _mm_movehl_ps(m, m));
    return _mm_cvtss_f32(_mm_min_ss(m, _mm_shuffle_ps(m, m, 1)));
}

static inline vi vi_set1(int32_t a) { return _mm256_set1_epi32(a); }
static inline vi vi_load(const int32_t *p) { return _mm256_loadu_si256((const __m256i *)p); }
static inline void vi_store(int32_t *p, vi a) { _mm256_storeu_si256((__m256i *)p, a); }
static inline vi vi_add(vi a, vi b) { return _mm256_add_epi32(a, b); }
static inline vi vi_mul(vi a, vi b) { return _mm256_mullo_epi32(a, b); }
static inline vi vi_min(vi a, vi b) { return _mm256_min_epi32(a, b); }
static inline vi vi_and(vi a, vi b) { return _mm256_and_si256(a, b); }
static inline vi vi_srl(vi a, int n) { return _mm256_srli_epi32(a, n); }
static inline vi vi_sra(vi a, int n) { return _mm256_srai_epi32(a, n); }
static inline vi vi_sll(vi a, int n) { return _mm256_slli_epi32(a, n); }
static inline vi vi_sub(vi a, vi b) { return _mm256_sub_epi32(a, b); }
static inline vf vi_as_vf(vi a) { return _mm256_castsi256_ps(a); } /* the bits */
static inline vm vi_eq(vi a, vi b) { return _mm256_castsi256_ps(_mm256_cmpeq_epi32(a, b)); }
static inline int32_t vi_first(vi a) { return _mm256_cvtsi256_si32(a); } /* lane 0 */
static inline vi vi_trunc(vf a) { return _mm256_cvttps_epi32(a); }
static inline vf vf_from_vi(vi a) { return _mm256_cvtepi32_ps(a); }
static inline vi vi_or(vi a, vi b) { return _mm256_or_si256(a, b); }
static inline int vi_all_zero(vi a) { return _mm256_testz_si256(a, a); }

/* The eight corners of W trilinear samples from the 8-byte neighbourhood
 * pack (kernel.h): one 64-bit load per lane, then an 8 x 8 byte transpose
 * (lanes by corners to corners by lanes) in three rounds of unpacks.
 * Returns 0 when sparse and every corner is 0 (c then unset), else 1. */
#define SIMD_FETCH_PACK 1
static inline int vf_fetch_pack(const uint64_t *pack, vi idx, vf c[8], int sparse)
{
    uint32_t id[8]; /* unsigned: loaded zero-extended */
    _mm256_storeu_si256((__m256i *)id, idx);
    __m128i r[8];
    for (int k = 0; k < 8; k++)
        r[k] = _mm_loadl_epi64((const __m128i *)(pack + id[k]));
    /* a_m: lanes 2m and 2m + 1, byte by byte: corner 0 of both, corner 1 ... */
    const __m128i a0 = _mm_unpacklo_epi8(r[0], r[1]), a1 = _mm_unpacklo_epi8(r[2], r[3]);
    const __m128i a2 = _mm_unpacklo_epi8(r[4], r[5]), a3 = _mm_unpacklo_epi8(r[6], r[7]);
    if (sparse) {
        const __m128i any = _mm_or_si128(_mm_or_si128(a0, a1), _mm_or_si128(a2, a3));
        if (_mm_testz_si128(any, any))
            return 0;
    }
    /* b: corners 0-3 (lo) or 4-7 (hi) of lanes 0-3 (b0, b1) and 4-7 (b2, b3) */
    const __m128i b0 = _mm_unpacklo_epi16(a0, a1), b1 = _mm_unpackhi_epi16(a0, a1);
    const __m128i b2 = _mm_unpacklo_epi16(a2, a3), b3 = _mm_unpackhi_epi16(a2, a3);
    /* d_m: corners 2m and 2m + 1, 8 lanes each, in lane order */
    const __m128i d[4] = { _mm_unpacklo_epi32(b0, b2), _mm_unpackhi_epi32(b0, b2),
                           _mm_unpacklo_epi32(b1, b3), _mm_unpackhi_epi32(b1, b3) };
    for (int m = 0; m < 4; m++) {
        c[2 * m] = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(d[m]));
        c[2 * m + 1] = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_srli_si128(d[m], 8)));
    }
    return 1;
}

#include "exp_simd.h"

#endif
