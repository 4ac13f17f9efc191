/* exp_simd.h: e^x and e^x - 1 for W lanes, inline, in the SIMD
 * vocabulary (included by simd_avx2.h and simd_avx512.h after theirs).
 *
 * Why not SLEEF's (Sleef_expf16_u10avx512f and the others, 1 ulp): they
 * are calls, and a call spills every vector register the march keeps live
 * (all are caller-saved).  Inline, stage 6 with the deep map at 1280 x 720
 * on one thread ran 7-15% faster with passes (an exp and an expm1 more a
 * lit step), 0-6% at one pass: docs/measurements.md, "exp".
 * Debian 12's SLEEF (3.5.1) has no inline headers.
 *
 * How: x = n ln 2 + r, n = round(x / ln 2), |r| <= ln 2 / 2, in two parts
 * (Cody and Waite: for |n| <= 150, n ln2_hi and x - n ln2_hi are exact);
 * e^r - 1 = q, the Taylor series to r^7 (the next term is below 8e-9 of
 * e^r on the interval, 0.07 ulp); e^x = (1 + q) 2^n and e^x - 1 = q 2^n + (2^n - 1)
 * (exact 2^n - 1 for |n| <= 24), 2^n as two factors so that results
 * below 2^-126 round once, as gradual underflow does.  Against double
 * libm on every float of [-104, 89] (nimbus-exp-error, perf/exp_error.c):
 * exp within 1.06 ulp, expm1 within 1.65; test_extremes.c's
 * exp_is_within_its_ulps checks every 499th at 1.5 and 2.  NaN stays
 * NaN; e^x is +inf from 88.73, subnormal below -87.34 and 0 below
 * -103.98 (where the workers flush subnormals to zero, src/pool.c, 0
 * below -87.34).  The same operations at both widths: AVX2 and AVX-512
 * give the same bits. */
#ifndef NB_EXP_SIMD_H
#define NB_EXP_SIMD_H

/* e^x - 1 on |r| <= ln 2 / 2 into q, and 2^n as the factors s1 s2;
 * n as a float into nf. */
static inline void vf_exp_parts(vf x, vf *q, vf *s1, vf *s2, vf *nf)
{
    /* (NaN through: min and max return their second operand then) */
    x = vf_max(vf_set1(-104.0f), vf_min(vf_set1(89.0f), x));
    const vf n = vf_round(vf_mul(x, vf_set1(1.44269504088896341f)));
    vf r = vf_fma(n, vf_set1(-0.693359375f), x); /* ln2_hi: 9 bits, exact */
    r = vf_fma(n, vf_set1(2.12194440e-4f), r);   /* ln2_lo = ln 2 - ln2_hi */
    vf p = vf_set1(1.0f / 5040);
    p = vf_fma(p, r, vf_set1(1.0f / 720));
    p = vf_fma(p, r, vf_set1(1.0f / 120));
    p = vf_fma(p, r, vf_set1(1.0f / 24));
    p = vf_fma(p, r, vf_set1(1.0f / 6));
    p = vf_fma(p, r, vf_set1(0.5f));
    *q = vf_fma(p, vf_mul(r, r), r);
    /* n in [-150, 128]: halves in [-75, 64], each a normal float */
    const vi ni = vi_trunc(n), n1 = vi_sra(ni, 1), n2 = vi_sub(ni, n1);
    *s1 = vi_as_vf(vi_sll(vi_add(n1, vi_set1(127)), 23));
    *s2 = vi_as_vf(vi_sll(vi_add(n2, vi_set1(127)), 23));
    *nf = n;
}

static inline vf vf_exp(vf x)
{
    vf q, s1, s2, n;
    vf_exp_parts(x, &q, &s1, &s2, &n);
    return vf_mul(vf_mul(vf_add(q, vf_set1(1.0f)), s1), s2);
}

static inline vf vf_expm1(vf x)
{
    vf q, s1, s2, n;
    vf_exp_parts(x, &q, &s1, &s2, &n);
    const vf s = vf_mul(s1, s2);
    const vf small = vf_fma(q, s, vf_sub(s, vf_set1(1.0f)));
    /* past n = 24 the - 1 is under half an ulp (and 2^n may be +inf) */
    return vf_select(vm_gt(n, vf_set1(24.0f)), vf_mul(vf_mul(vf_add(q, vf_set1(1.0f)), s1), s2),
                     small);
}

#endif
