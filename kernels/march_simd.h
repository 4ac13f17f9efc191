/* march_simd.h: the march for W rays at once, written once in the SIMD
 * vocabulary (simd_scalar.h, simd_avx2.h, simd_avx512.h) and compiled once
 * per ISA: march_w1.c, march_avx2.c, march_avx512.c.
 *
 * It mirrors the reference (reference.c), docs/spec.md's definitions, in
 * float: the texel-centre rule and clamping (sample_level), mip blending
 * (sample_lod), the light ray's exit (light_depth), the stages and the
 * compositing (march).  tests/test_stages.c, test_sample.c,
 * test_accuracy.c and test_extremes.c tie every width to the reference,
 * lane by lane.
 *
 * A packet is W neighbouring pixels of a span.  Lanes past the span's end
 * or whose ray misses the box are inactive: they march harmless values
 * (every texel index is clamped into the grid) and are never written.
 * Each lane's result depends on its own ray only, so the packing of rays
 * into packets (the tile size) cannot change a pixel.
 *
 * What a stage does not need it does not do: the stage, a chromatic medium
 * and the shadow level of detail are compile-time parameters of march(),
 * so each combination is its own loop, and a packet whose every active
 * lane has zero density at a step skips that step's light march (exact:
 * the step adds nothing).
 */
#include <math.h>
#include <string.h>

#include "kernel.h"

#define INLINE static inline __attribute__((always_inline))

typedef struct packet {
    vf o[3], d[3], t0, t1;
    vf view, light; /* where in a step the lanes sample: nb_span */
    vm active;
} packet;

/* Long sums in float.  A sum of n similar terms loses about n/2 ulps of the
 * sum when added one by one (the rounding errors of equal increments do
 * not cancel): 100 000 steps cost 5e-4 relative.  Sums of samples are kept
 * in two levels, blocks of BLOCK terms added to the total, so the error is
 * about (BLOCK + n / BLOCK) / 2 ulps for one add per block.  The optical
 * depth and the light sums, needed at every step, are compensated sums:
 * each addition's rounding error, exact by Fast2Sum (the terms are never
 * negative, so the larger operand is max(s, x)), is collected in c, and
 * the value is s + c.  Adding 0 leaves both unchanged, so a skipped step
 * and a step of zero density agree bit for bit, whatever the packet. */
enum { BLOCK = 256 };

typedef struct ksum {
    vf s, c; /* the sum, and the rounding errors lost from it */
} ksum;

INLINE void ksum_add(ksum *k, vf x)
{
    vf t = vf_add(k->s, x);
    vf hi = vf_max(k->s, x), lo = vf_min(k->s, x);
    k->c = vf_add(k->c, vf_sub(lo, vf_sub(t, hi)));
    k->s = t;
}

INLINE vf ksum_value(const ksum *k) { return vf_add(k->s, k->c); }

/* ---- samples, and the empty space between them ---------------------------
 *
 * A sample is a trilinear fetch at texel coordinates.  A level's occupancy
 * map (kernel.h) says for each brick of lower corners whether a fetch there
 * can read a non-zero texel; when no lane that needs a sample can, the
 * fetch would give exactly 0 on those lanes, so it is not made, and the
 * march may jump ahead as long as every such lane stays inside its empty
 * brick: a skipped step and a step that fetched zeros add the same +0 to
 * every sum, so skipping changes no bit of any image. */

/* The texel coordinates of W points on a level: raw (x = p scale +
 * offset), clamped to the texel centres, the lower corners i and the
 * fractions f. */
INLINE void coords(const nb_klevel *l, const vf p[3], vf raw[3], vi i[3], vf f[3])
{
    for (int a = 0; a < 3; a++) {
        raw[a] = vf_fma(p[a], vf_set1(l->fscale[a]), vf_set1(l->foffset[a]));
        /* max(x, 0) first: it also turns NaN into 0. */
        vf x = vf_min(vf_max(raw[a], vf_set1(0.0f)), vf_set1(l->fnmax[a]));
        i[a] = vi_min(vi_trunc(x), vi_set1(l->imax[a]));
        f[a] = vf_sub(x, vf_from_vi(i[a]));
    }
}

/* Whether the fetch at lower corners i of any lane in mask (bit k: lane
 * k) can read a non-zero texel. */
INLINE int occupied(const nb_klevel *l, const vi i[3], unsigned mask)
{
    const int sh = l->oshift;
    vi b = vi_add(vi_srl(i[0], sh),
                  vi_mul(vi_add(vi_srl(i[1], sh), vi_mul(vi_srl(i[2], sh), vi_set1(l->onb[1]))),
                         vi_set1(l->onb[0])));
    /* neighbouring rays are mostly in one brick: then one load */
    const int32_t b0 = vi_first(b);
    if (mask && (vm_bits(vi_eq(b, vi_set1(b0))) & mask) == mask)
        return l->occ[b0] & 1;
    uint32_t id[W]; /* (unsigned, as vf_fetch_pack's) */
    vi_store((int32_t *)id, b);
    unsigned any = 0;
    for (int k = 0; k < W; k++)
        any |= (unsigned)l->occ[id[k]] & mask >> k;
    return (any & 1) != 0;
}

/* After an empty fetch: how many steps, beyond the current one, every lane
 * in mask stays inside its empty brick, moving 1 / inv[a] texels a step
 * along axis a (lane by lane; inv 0: not moving along a).  The bricks'
 * faces are taken fmargin inside, so a coordinate's float error cannot
 * carry a skipped sample into the next brick; the first and last brick of
 * an axis extend to infinity (the clamp keeps fetches beyond the grid in
 * them).  0 when unsure (NaN). */
INLINE float empty_steps(const nb_klevel *l, const vf raw[3], const vi i[3], const vf inv[3],
                         unsigned mask)
{
    const vf inf = vf_set1(INFINITY), zero = vf_set1(0.0f);
    const float B = (float)(1 << l->oshift);
    vf e = inf;
    for (int a = 0; a < 3; a++) {
        vf lo = vf_mul(vf_from_vi(vi_srl(i[a], l->oshift)), vf_set1(B));
        vf hi = vf_select(vm_lt(lo, vf_set1(B * (float)(l->onb[a] - 1) - 0.5f)),
                          vf_sub(vf_add(lo, vf_set1(B)), vf_set1(l->fmargin[a])), inf);
        lo = vf_select(vm_gt(lo, vf_set1(0.5f)), vf_add(lo, vf_set1(l->fmargin[a])),
                       vf_set1(-INFINITY));
        const vf r = inv[a];
        vf up = vf_mul(vf_sub(hi, raw[a]), r), down = vf_mul(vf_sub(lo, raw[a]), r);
        e = vf_min(e, vf_select(vm_gt(r, zero), up, vf_select(vm_lt(r, zero), down, inf)));
    }
    if (mask & ~vm_bits(vm_gt(e, vf_set1(-1.0f)))) /* NaN, or far behind */
        return 0.0f;
    float m = vf_hmin(vf_select(vm_from_bits(mask), e, inf));
    return m > 0.0f ? m : 0.0f;
}

/* The trilinear fetch at lower corners i, fractions f: GL_LINEAR.  SPARSE
 * (a march's samples): the fetch is often of 8 zero texels, so its corners
 * are tested and, all 0, give the same +0 without the arithmetic: a view
 * ray in an occupied brick's empty part (68% of the Disney cloud's view
 * fetches at N = 64), a light ray past the density (light rays check
 * occupancy only at steps under half a texel, bakes never). */
INLINE vf fetch_at(const nb_klevel *l, const vi i[3], const vf f[3], const int SPARSE)
{
    vi idx;
    if (!l->brick) {
        idx = vi_add(i[0], vi_mul(vi_add(i[1], vi_mul(i[2], vi_set1(l->n[1]))), vi_set1(l->n[0])));
    } else { /* nb_klevel_corner: the brick's first texel, then within it */
        const int sh = l->oshift;
        const vi m = vi_set1((1 << sh) - 1), e = vi_set1((1 << sh) + 1);
        vi b = vi_add(vi_srl(i[0], sh),
                      vi_mul(vi_add(vi_srl(i[1], sh), vi_mul(vi_srl(i[2], sh), vi_set1(l->onb[1]))),
                             vi_set1(l->onb[0])));
        /* neighbouring rays are mostly in one brick: then one load */
        const int32_t b0 = vi_first(b);
        vi base;
        if (vm_bits(vi_eq(b, vi_set1(b0))) == (1u << W) - 1) {
            base = vi_set1((int32_t)l->brick[b0]);
        } else {
            int32_t id[W];
            vi_store(id, b);
            for (int k = 0; k < W; k++)
                id[k] = (int32_t)l->brick[id[k]];
            base = vi_load(id);
        }
        idx = vi_add(base, vi_add(vi_and(i[0], m),
                                  vi_mul(vi_add(vi_and(i[1], m), vi_mul(vi_and(i[2], m), e)), e)));
    }
    const int32_t sy = l->sy, sz = l->sz;
    vf c[8];
#ifdef SIMD_FETCH_PACK
    if (l->pack) {
        if (!vf_fetch_pack(l->pack, idx, c, SPARSE))
            return vf_set1(0.0f);
    } else
#endif
        if (l->u8) {
        /* x and x+1 are neighbouring bytes: one 16-bit load gives both.
         * Scalar loads packed into vectors: as fast as hardware gathers or
         * faster here (docs/measurements.md).  The 8-byte pack, where it
         * is built, is read instead at widths 8 and 16: one load a lane,
         * and its zero test is one instruction (2-7% faster at width 8,
         * docs/measurements.md). */
        uint32_t id[W];
        int32_t w[4][W];
        vi_store((int32_t *)id, idx);
        for (int k = 0; k < W; k++) {
            const uint8_t *b = l->u8 + id[k];
            uint16_t v0, v1, v2, v3;
            memcpy(&v0, b, 2);
            memcpy(&v1, b + sy, 2);
            memcpy(&v2, b + sz, 2);
            memcpy(&v3, b + sy + sz, 2);
            w[0][k] = v0, w[1][k] = v1, w[2][k] = v2, w[3][k] = v3;
        }
        const vi v4[4] = { vi_load(w[0]), vi_load(w[1]), vi_load(w[2]), vi_load(w[3]) };
        if (SPARSE && vi_all_zero(vi_or(vi_or(v4[0], v4[1]), vi_or(v4[2], v4[3]))))
            return vf_set1(0.0f);
        for (int q = 0; q < 4; q++) {
            c[2 * q] = vf_from_vi(vi_and(v4[q], vi_set1(255)));
            c[2 * q + 1] = l->sx ? vf_from_vi(vi_srl(v4[q], 8)) : c[2 * q];
        }
    } else {
#ifdef SIMD_GATHER_FLOAT
        /* float texels (light grids, coarse mip levels): hardware gathers,
         * at width 16 6-8% faster than scalar loads (stage 5 with the deep
         * map, N = 256, 640 x 480: 45 against 48 ms), at width 8 no faster;
         * but texel pairs, where x and x + 1 are neighbours, as one 8-byte
         * load a lane (vf_gather_pair) */
        const int32_t sx = l->sx;
#ifdef SIMD_GATHER_PAIR
        if (sx == 1) { /* corners x and x + 1 side by side */
            const int32_t off[4] = { 0, sy, sz, sz + sy };
            for (int q = 0; q < 4; q++)
                vf_gather_pair(l->f, vi_add(idx, vi_set1(off[q])), &c[2 * q], &c[2 * q + 1]);
        } else
#endif
        {
            const int32_t off[8] = { 0, sx, sy, sy + sx, sz, sz + sx, sz + sy, sz + sy + sx };
            for (int q = 0; q < 8; q++)
                c[q] = vf_gather(l->f, vi_add(idx, vi_set1(off[q])));
        }
#else
        uint32_t id[W];
        vi_store((int32_t *)id, idx);
        float v[8][W];
        const int32_t sx = l->sx;
        for (int k = 0; k < W; k++) {
            const float *b = l->f + id[k];
            v[0][k] = b[0], v[1][k] = b[sx], v[2][k] = b[sy], v[3][k] = b[sy + sx];
            v[4][k] = b[sz], v[5][k] = b[sz + sx], v[6][k] = b[sz + sy], v[7][k] = b[sz + sy + sx];
        }
        for (int q = 0; q < 8; q++)
            c[q] = vf_load(v[q]);
#endif
    }
    vf x00 = vf_fma(f[0], vf_sub(c[1], c[0]), c[0]), x10 = vf_fma(f[0], vf_sub(c[3], c[2]), c[2]);
    vf x01 = vf_fma(f[0], vf_sub(c[5], c[4]), c[4]), x11 = vf_fma(f[0], vf_sub(c[7], c[6]), c[6]);
    vf y0 = vf_fma(f[1], vf_sub(x10, x00), x00), y1 = vf_fma(f[1], vf_sub(x11, x01), x01);
    return vf_mul(vf_fma(f[2], vf_sub(y1, y0), y0), vf_set1(l->fvscale));
}

INLINE vf fetch(const nb_klevel *l, const vi i[3], const vf f[3]) { return fetch_at(l, i, f, 0); }

/* Trilinear density on one level at W points: GL_LINEAR, CLAMP_TO_EDGE. */
INLINE vf sample_level(const nb_klevel *l, const vf p[3])
{
    vf raw[3], f[3];
    vi i[3];
    coords(l, p, raw, i, f);
    return fetch(l, i, f);
}

/* Shadow samples: LOD 0 level 0; 1 the one level lod_k0; 2 a blend of
 * lod_k0 and lod_k0 + 1 by lod_w (GL_LINEAR_MIPMAP_LINEAR). */
INLINE vf sample_lod(const nb_kscene *ks, const int LOD, const vf p[3])
{
    if (LOD == 0)
        return sample_level(&ks->level[0], p);
    vf a = sample_level(&ks->level[ks->lod_k0], p);
    if (LOD == 1)
        return a;
    vf b = sample_level(&ks->level[ks->lod_k0 + 1], p);
    return vf_fma(vf_set1(ks->lod_w), vf_sub(b, a), a);
}

typedef struct stepping {
    vf inv[3]; /* steps per texel along each axis, lane by lane          */
    int check; /* 0: no occupancy checks (every sample fetched)           */
    int fine;  /* every lane's step is under half a texel on every axis  */
    int jumps; /* 0: steps are too long for a jump within a brick to pay */
    int stays; /* 1: after a check that finds density, find `sure`      */
    int sure;  /* steps ahead that fetch without a check: every lane stays
                  in the bricks of the last check, which had density     */
} stepping;

/* The stepping on level l for directions d[a] (lane by lane) and step
 * lengths dt: whether any lane's step is under half a brick on every axis
 * (else no jump would be longer than a step), and the inverse rates. */
INLINE void stepping_on(const nb_klevel *l, const vf d[3], vf dt, unsigned mask, int stays,
                        stepping *st)
{
    const vf zero = vf_set1(0.0f);
    vf longest = zero;
    for (int a = 0; a < 3; a++) {
        vf r = vf_mul(vf_mul(d[a], vf_set1(l->fscale[a])), dt);
        vf mag = vf_max(r, vf_sub(zero, r));
        longest = vf_max(longest, mag);
        st->inv[a] = vf_select(vm_gt(mag, zero), vf_div(vf_set1(1.0f), r), zero);
    }
    st->jumps =
        l->occ && (vm_bits(vm_lt(longest, vf_set1(0.5f * (float)(1 << l->oshift)))) & mask) != 0;
    st->fine = (vm_bits(vm_lt(longest, vf_set1(0.5f))) & mask) == mask;
    st->stays = st->jumps && stays;
    st->sure = 0;
    st->check = 1;
}

/* A march's sample on level l: the fetch, counted in *fetched, unless no
 * lane in mask needs it; then 0, and *ahead is raised to the steps the
 * march may skip after this one (empty_steps, at most `left`).  i and f
 * get the sample's lower corners and fractions.  A check that finds
 * density also finds how long every lane stays in its brick (the same
 * empty_steps), and the steps until then fetch unchecked (st->sure): the
 * answer could only change by a lane leaving the march, and a fetch where
 * a skip was possible reads exact zeros, the same image. */
INLINE vf march_sample(const nb_klevel *l, const vf p[3], stepping *st, unsigned mask, int left,
                       unsigned *fetched, int *ahead, vi i[3], vf f[3])
{
    vf raw[3];
    coords(l, p, raw, i, f);
    if (st->sure > 0) {
        st->sure--;
    } else if (st->check && l->occ && !occupied(l, i, mask)) {
        float e = st->jumps ? empty_steps(l, raw, i, st->inv, mask) : 0.0f;
        *ahead = e < (float)left ? (int)e : left;
        return vf_set1(0.0f);
    } else if (st->stays) {
        float e = empty_steps(l, raw, i, st->inv, mask);
        st->sure = e < (float)left ? (int)e : left;
    }
    ++*fetched;
    *ahead = 0;
    return fetch_at(l, i, f, 1);
}

/* Optical depth toward the light from p, in units of sigma_t: the exit of
 * the ray p + s L is the nearest face ahead on each lit axis.  Only the
 * lanes in mask need it (the others may get any finite value); fetches
 * are counted in *fetched.  rho: the view sample's density, for the
 * passes' corrections below; NULL for a bake's midpoint rays, which need
 * none.  *jensen (passes only; else 0) is the second correction's term w:
 * channel c's light depth is depth + sigma_t[c] w. */
INLINE vf light_depth(const nb_kscene *ks, const int LOD, const vf p[3], vf offset, unsigned mask,
                      unsigned *fetched, const vf *rho, vf *jensen)
{
    vf sL = vf_set1(INFINITY);
    for (int a = 0; a < 3; a++)
        if (ks->light_inv[a] != 0.0f)
            sL = vf_min(
                sL, vf_mul(vf_sub(vf_set1(ks->light_face[a]), p[a]), vf_set1(ks->light_inv[a])));
    sL = vf_max(sL, vf_set1(0.0f)); /* p just past a face: no light path inside */
    const int M = ks->light_steps;
    const vf ds = vf_div(sL, vf_set1((float)M));
    const vf L[3] = { vf_set1(ks->flight[0]), vf_set1(ks->flight[1]), vf_set1(ks->flight[2]) };
    const nb_klevel *l0 = &ks->level[LOD ? ks->lod_k0 : 0], *l1 = &ks->level[ks->lod_k0 + 1];
    stepping st0, st1;
    stepping_on(l0, L, ds, mask, 0, &st0);
    if (LOD == 2)
        stepping_on(l1, L, ds, mask, 0, &st1);
    /* Occupancy only where every lane's step is under half a texel: there
     * an empty brick is dozens of steps and a jump pays.  At longer steps
     * a check saves one fetch, a zero-tested one (fetch_at) costs about
     * what the check does, and checks cost more than they saved
     * (docs/measurements.md, 'The kept-light march, counted'). */
    st0.check = st0.jumps = st0.jumps && st0.fine;
    if (LOD == 2)
        st1.check = st1.jumps = st1.jumps && st1.fine;
    /* odd: the odd steps' sum, for the passes' second correction only */
    const int odds = jensen && rho && ks->step_integral && ks->flight_jensen > 0.0f;
    vf sum = vf_set1(0.0f), part = sum, odd = sum;
    /* No checks: every step fetched, in a loop without the jumps' control
     * (the same operations, so the same sums, as the loop below) */
    for (int j = 0; LOD != 2 && !st0.check && j < M; j++) {
        vf s = vf_mul(vf_add(vf_set1((float)j), offset), ds), q[3], raw[3], f[3];
        vi i[3];
        for (int a = 0; a < 3; a++)
            q[a] = vf_fma(s, L[a], p[a]);
        coords(l0, q, raw, i, f);
        const vf v = fetch_at(l0, i, f, 1);
        part = vf_add(part, v);
        if (odds & j)
            odd = vf_add(odd, v);
        if ((j + 1) % BLOCK == 0) { /* two-level sum: see BLOCK */
            sum = vf_add(sum, part);
            part = vf_set1(0.0f);
        }
        ++*fetched;
    }
    for (int j = LOD != 2 && !st0.check ? M : 0; j < M;) {
        vf s = vf_mul(vf_add(vf_set1((float)j), offset), ds), q[3];
        for (int a = 0; a < 3; a++)
            q[a] = vf_fma(s, L[a], p[a]);
        int ahead;
        vi i[3];
        vf f[3];
        if (LOD == 2) { /* a blend: fetched when either level is, skipped when both are */
            unsigned fa = 0, fb = 0;
            int ahead1;
            vf a = march_sample(l0, q, &st0, mask, M - 1 - j, &fa, &ahead, i, f);
            vf b = march_sample(l1, q, &st1, mask, M - 1 - j, &fb, &ahead1, i, f);
            ahead = ahead < ahead1 ? ahead : ahead1;
            *fetched += fa | fb;
            if (fa | fb) {
                vf v = vf_fma(vf_set1(ks->lod_w), vf_sub(b, a), a);
                part = vf_add(part, v);
                if (odds & j)
                    odd = vf_add(odd, v);
            }
        } else {
            unsigned got = 0;
            vf v = march_sample(l0, q, &st0, mask, M - 1 - j, &got, &ahead, i, f);
            *fetched += got;
            if (got) {
                part = vf_add(part, v);
                if (odds & j)
                    odd = vf_add(odd, v);
            }
        }
        const int next = j + 1 + ahead;
        if ((j / BLOCK) != (next / BLOCK)) { /* two-level sum: see BLOCK; a jump  */
            sum = vf_add(sum, part);         /* over block ends flushes once, as */
            part = vf_set1(0.0f);            /* the zeros it skipped would have  */
        }
        j = next;
    }
    const vf total = vf_add(sum, part);
    vf depth = vf_min(vf_mul(total, ds), vf_set1(NB_TAU_STEP_MAX));
    if (jensen)
        *jensen = vf_set1(0.0f);
    if (ks->step_integral && rho) {
        /* Passes, two corrections.  1. M samples at offset u in each step
         * err by ds (u - 1/2) (f(sL) - f(0)) to first order (Euler-Maclaurin),
         * a random error of one step's depth; take it off.  u = 1/2 (the
         * midpoints) is unchanged.  f(0) at level 0 is the view sample's
         * density rho.  (The one or two fetches are not counted: the
         * samples of the integral are the M.)
         * 2. What is left of the error, e, is still random, and the mean of
         * e^-sigma (tau + e) over the passes is too bright by about
         * sigma^2 Var(e) / 2 (Jensen).  The even and the odd steps are two
         * rules of step 2 ds (each less its own first-order error); their
         * difference D has E[D^2 / 4] = Var(e at 2 ds) - Var(e), and
         * Var(e) = J D^2 / 4 with the gain J of the scene's roughness
         * (passes.c, nb_light_jensen_gain).  So channel c's depth is
         * depth + sigma_c J D^2 / 8, with D = 2 ds (even - odd) + ds (f(sL)
         * - f(0)). */
        vf qe[3];
        for (int a = 0; a < 3; a++)
            qe[a] = vf_fma(sL, L[a], p[a]);
        const vf f0 = LOD == 0 ? *rho : sample_lod(ks, LOD, p);
        const vf fL = sample_lod(ks, LOD, qe);
        depth = vf_fma(vf_mul(ds, vf_sub(offset, vf_set1(0.5f))), vf_sub(f0, fL), depth);
        depth = vf_max(depth, vf_set1(0.0f));
        if (odds) {
            const vf even = vf_sub(total, odd);
            vf D = vf_mul(ds, vf_fma(vf_set1(2.0f), vf_sub(even, odd), vf_sub(fL, f0)));
            *jensen =
                vf_min(vf_mul(vf_mul(D, D), vf_set1(ks->flight_jensen)), vf_set1(NB_TAU_STEP_MAX));
        }
    }
    return depth;
}

INLINE vf opacity(vf tau) { return vf_sub(vf_set1(0.0f), vf_expm1(vf_sub(vf_set1(0.0f), tau))); }

INLINE void point_at(const packet *pk, vf t, vf p[3])
{
    for (int a = 0; a < 3; a++)
        p[a] = vf_fma(t, pk->d[a], pk->o[a]);
}

/* ---- the march, in phases ----------------------------------------------
 *
 *   setup      the step length and the lanes that march   march_setup
 *   stages 1, 3  no loop: the chord, the midpoint sample   chord, midpoint
 *   absorption stages 2 and 4: optical depth alone         absorb
 *   scattering stages 5..7, one view step at a time        scatter_step
 *   compositing the sums to pixels                         composite
 *
 * The lanes that march are a mask, `live`: a lane leaves it (is frozen)
 * when it has nothing more to add, and every increment of a frozen lane is
 * selected to 0, which leaves its sums exactly as they were (see ksum).
 * Lanes leave by being inactive from the start, and mid-march when their
 * transmittance falls below min_transmittance (stop_lanes); skipping empty
 * space does not take lanes out, it moves them past zeros. */
typedef struct march_state {
    vm live;                     /* lanes still marching                            */
    vf dt;                       /* view step length per lane, world units          */
    stepping step;               /* level 0's texels per view step (march_sample)   */
    unsigned mask;               /* live, as bits                                   */
    int lanes;                   /* active lanes, for the sample counts             */
    int lit;                     /* view steps whose light march ran                */
    int steps_run;               /* view steps marched (fewer when every lane stopped) */
    unsigned fetched_view;       /* fetches made (the others were skipped:   */
    uint64_t fetched_light;      /* empty bricks everywhere); M N can pass 2^32 */
    ksum tau[3], sun[3], sky[3]; /* per channel: optical depth, and the sums
                                    sun = sum e^-tauL e^-tau rho dt and
                                    sky = sum e^-tau rho dt                  */
    vf lq0[3], lqd[3];           /* a deep map: its texel coordinates at the lane's
                                    o + t d are lq0 + t lqd                          */
    int depth;                   /* 1: sum zw = sum w t and ww = sum w, w channel 0's
                                    weight of a step (the depth nb_kstats asks for) */
    vf zw, ww;
} march_state;

INLINE void march_setup(const nb_kscene *ks, const packet *pk, march_state *m)
{
    const vf zero = vf_set1(0.0f);
    m->live = pk->active;
    m->lanes = __builtin_popcount(vm_bits(pk->active));
    m->dt = vf_div(vf_max(vf_sub(pk->t1, pk->t0), zero), vf_set1((float)ks->steps));
    m->mask = vm_bits(m->live);
    stepping_on(&ks->level[0], pk->d, m->dt, m->mask, 1, &m->step);
    m->lit = 0;
    m->steps_run = ks->steps;
    m->fetched_view = m->fetched_light = 0;
    for (int c = 0; c < 3; c++)
        m->tau[c].s = m->tau[c].c = m->sun[c].s = m->sun[c].c = m->sky[c].s = m->sky[c].c = zero;
    m->depth = 0;
    m->zw = m->ww = zero;
    if (ks->light_path == NB_KLIGHT_DEEP)
        for (int k = 0; k < 3; k++) {
            const float *xf = ks->flight_xf[k];
            m->lq0[k] = vf_fma(
                pk->o[0], vf_set1(xf[0]),
                vf_fma(pk->o[1], vf_set1(xf[1]), vf_fma(pk->o[2], vf_set1(xf[2]), vf_set1(xf[3]))));
            m->lqd[k] = vf_fma(pk->d[0], vf_set1(xf[0]),
                               vf_fma(pk->d[1], vf_set1(xf[1]), vf_mul(pk->d[2], vf_set1(xf[2]))));
        }
}

/* Early termination: the lanes whose optical depth is past ks->stop_tau
 * on every channel leave `live` (their later steps add exact zeros). */
INLINE void stop_lanes(const nb_kscene *ks, march_state *m, int nch)
{
    vf least = ksum_value(&m->tau[0]);
    for (int c = 1; c < nch; c++)
        least = vf_min(least, ksum_value(&m->tau[c]));
    m->live = vm_and(m->live, vm_lt(least, vf_set1(ks->fstop_tau)));
    m->mask = vm_bits(m->live);
}

/* Stage 1: the chord over 4. */
INLINE void chord(const packet *pk, vf out[4])
{
    const vf len = vf_max(vf_sub(pk->t1, pk->t0), vf_set1(0.0f));
    out[0] = out[1] = out[2] = vf_mul(len, vf_set1(0.25f));
    out[3] = vf_set1(1.0f);
}

/* Stage 3: the density at the chord's midpoint. */
INLINE void midpoint(const nb_kscene *ks, const packet *pk, vf out[4])
{
    vf p[3];
    point_at(pk, vf_mul(vf_add(pk->t0, pk->t1), vf_set1(0.5f)), p);
    out[0] = out[1] = out[2] = sample_level(&ks->level[0], p);
    out[3] = vf_set1(1.0f);
}

/* Stages 2 and 4: the optical depth in units of sigma_a (the chord, or N
 * midpoint samples in a two-level sum), composited over the background in
 * the practice's colour. */
INLINE void absorb(const nb_kscene *ks, const packet *pk, march_state *m, const int MODE, vf out[4])
{
    const vf zero = vf_set1(0.0f), one = vf_set1(1.0f);
    vf sum;
    if (MODE == 2) {
        sum = vf_max(vf_sub(pk->t1, pk->t0), zero);
    } else {
        vf part = sum = zero;
        const int N = ks->steps;
        int i = 0;
        while (i < N) {
            vf p[3];
            point_at(pk, vf_fma(vf_add(vf_set1((float)i), pk->view), m->dt, pk->t0), p);
            unsigned got = 0;
            int ahead;
            vi ic[3];
            vf fc[3];
            vf rho =
                march_sample(&ks->level[0], p, &m->step, m->mask, N - 1 - i, &got, &ahead, ic, fc);
            m->fetched_view += got;
            if (got)
                part = vf_add(part, vf_select(m->live, rho, zero));
            const int next = i + 1 + ahead;
            if (i / BLOCK != next / BLOCK) { /* two-level sum: see BLOCK and light_depth */
                sum = vf_add(sum, part);
                part = zero;
            }
            i = next;
            if (ks->stops && got) { /* early termination, as stop_lanes */
                vf tau = vf_mul(vf_mul(vf_add(sum, part), m->dt), vf_set1(ks->fsigma_a));
                m->live = vm_and(m->live, vm_lt(tau, vf_set1(ks->fstop_tau)));
                if (!(m->mask = vm_bits(m->live)))
                    break;
            }
        }
        m->steps_run = i < N ? i : N;
        sum = vf_mul(vf_add(sum, part), m->dt);
    }
    vf a = opacity(vf_mul(sum, vf_set1(ks->fsigma_a)));
    const float rgb[3] = { 1.0f, 0.5f, 0.5f };
    for (int c = 0; c < 3; c++)
        out[c] = vf_fma(vf_set1(rgb[c]), a, vf_mul(vf_set1(ks->fbackground[c]), vf_sub(one, a)));
    out[3] = a;
}

/* Stages 5..7, view step i: the density; where no live lane has any, the
 * step adds exactly nothing and its light march is skipped (returns 0);
 * where no live lane's fetch could read any, *ahead says how many more
 * steps are as empty (march_sample).
 * Otherwise the optical depth first, then the light's optical depth at the
 * sample, then the sums, as reference.c: a grey medium marches channel 0
 * only (CHROMA 0), the ambient sum only from stage 6. */
INLINE int scatter_step(const nb_kscene *ks, const packet *pk, march_state *m, int i, int *ahead,
                        const int MODE, const int CHROMA, const int LOD, const int GRID)
{
    const vf zero = vf_set1(0.0f);
    const int nch = CHROMA ? 3 : 1;
    vf p[3];
    const vf t = vf_fma(vf_add(vf_set1((float)i), pk->view), m->dt, pk->t0);
    point_at(pk, t, p);
    vi ic[3];
    vf fc[3];
    vf rho = march_sample(&ks->level[0], p, &m->step, m->mask, ks->steps - 1 - i, &m->fetched_view,
                          ahead, ic, fc);
    const unsigned dense = vm_bits(vm_and(vm_gt(rho, zero), m->live));
    if (!dense)
        return 0;
    /* rho dt and sigma rho dt at most NB_TAU_STEP_MAX (kernel.h): a step
     * that deep is opaque, and the sums stay finite (no inf - inf) */
    const vf big = vf_set1(NB_TAU_STEP_MAX);
    vf rdt = vf_select(m->live, vf_min(vf_mul(rho, m->dt), big), zero), w[3] = { zero, zero, zero };
    if (ks->step_integral) /* e^-tau over the step, from the optical depth before it */
        for (int c = 0; c < nch; c++) {
            vf t0 = vf_exp(vf_sub(zero, ksum_value(&m->tau[c])));
            w[c] =
                ks->fsigma_t[c] > 0.0f
                    ? vf_mul(t0, vf_mul(opacity(vf_min(vf_mul(vf_set1(ks->fsigma_t[c]), rdt), big)),
                                        vf_set1(1.0f / ks->fsigma_t[c])))
                    : vf_mul(t0, rdt);
        }
    for (int c = 0; c < nch; c++)
        ksum_add(&m->tau[c], vf_min(vf_mul(vf_set1(ks->fsigma_t[c]), rdt), big));
    /* ambient occlusion (stages 6-7): its own grid and transform */
    const int occlusion = MODE >= 6 && ks->ao;
    const vf ao = occlusion ? sample_level(&ks->ao_level, p) : zero;
    /* the light only where it is needed: a lane of zero density adds 0;
     * a light volume shares the density's texel centres, so its fetch
     * reuses the sample's corners and fractions */
    vf depth, jensen = zero;
    if (GRID == 1) {
        depth = fetch(&ks->light, ic, fc);
        m->fetched_light++;
    } else if (GRID == 2) { /* the deep shadow map: its own, light-aligned texels */
        vf q[3], raw[3], f[3];
        vi li[3];
        for (int k = 0; k < 3; k++)
            q[k] = vf_fma(t, m->lqd[k], m->lq0[k]);
        coords(&ks->light, q, raw, li, f);
        depth = fetch(&ks->light, li, f);
        m->fetched_light++;
    } else {
        unsigned got = 0;
        depth = light_depth(ks, LOD, p, pk->light, dense, &got, &rho, &jensen);
        m->fetched_light += got;
    }
    for (int c = 0; c < nch; c++) {
        if (!ks->step_integral) /* docs/spec.md: e^-tau with the step's own depth in it */
            w[c] = vf_mul(vf_exp(vf_sub(zero, ksum_value(&m->tau[c]))), rdt);
        const vf sig = vf_set1(ks->fsigma_t[c]);
        vf tl = vf_mul(sig, GRID ? depth : vf_fma(sig, jensen, depth));
        ksum_add(&m->sun[c], vf_mul(vf_exp(vf_sub(zero, tl)), w[c]));
        if (MODE >= 6)
            ksum_add(&m->sky[c], occlusion ? vf_mul(w[c], ao) : w[c]);
    }
    if (m->depth) { /* the depth the view ray's light comes from, weighted */
        m->zw = vf_fma(w[0], t, m->zw);
        m->ww = vf_add(m->ww, w[0]);
    }
    if (ks->stops) /* early termination: lanes past the depth freeze (add zeros) */
        stop_lanes(ks, m, nch);
    return 1;
}

/* Stages 5..7: color = sigma_s / 4pi (Lc sun + La sky) per channel, then
 * docs/spec.md's compositing: physical, course, or stage 7's by hand. */
INLINE void composite(const nb_kscene *ks, const march_state *m, const int MODE, const int CHROMA,
                      vf out[4])
{
    const vf zero = vf_set1(0.0f), one = vf_set1(1.0f);
    vf color[3], tau[3];
    for (int c = 0; c < 3; c++) {
        int k = CHROMA ? c : 0;
        tau[c] = ksum_value(&m->tau[k]);
        vf cc = vf_mul(vf_set1(ks->flight_color[c]), ksum_value(&m->sun[k]));
        if (MODE >= 6)
            cc = vf_fma(vf_set1(ks->fambient[c]), ksum_value(&m->sky[k]), cc);
        color[c] = vf_mul(cc, vf_set1(ks->fsigma_s4pi[c]));
    }
    if (ks->physical) {
        for (int c = 0; c < 3; c++)
            out[c] = vf_fma(vf_set1(ks->fbackground[c]), vf_exp(vf_sub(zero, tau[c])), color[c]);
        out[3] = MODE == 7 ? one : opacity(tau[0]);
    } else if (MODE == 7) {
        for (int c = 0; c < 3; c++) {
            vf op = opacity(tau[c]);
            out[c] = vf_fma(color[c], op, vf_mul(vf_set1(ks->fbackground[c]), vf_sub(one, op)));
        }
        out[3] = one;
    } else {
        vf a = opacity(tau[0]);
        for (int c = 0; c < 3; c++)
            out[c] = vf_fma(color[c], a, vf_mul(vf_set1(ks->fbackground[c]), vf_sub(one, a)));
        out[3] = a;
    }
}

/* The march of one packet: out[c] holds channel c of W pixels; the samples
 * each live lane fetched go to *lane_samples (all lanes fetch the same).
 * z (NULL: not wanted) gets each lane's depth from its entry: stages 5-7
 * weigh the steps' depths by what each adds to channel 0's light (the
 * step's e^-tau rho dt), -1 where no step adds any; stages 1-4 give the
 * chord's middle. */
INLINE void march(const nb_kscene *ks, const packet *pk, const int MODE, const int CHROMA,
                  const int LOD, const int GRID, vf out[4], nb_kstats *st, uint64_t *lane_samples,
                  vf *z)
{
    march_state m;
    march_setup(ks, pk, &m);
    const int N = ks->steps;
    if (z && MODE <= 4)
        *z = vf_mul(vf_sub(pk->t1, pk->t0), vf_set1(0.5f));
    if (MODE == 1) {
        chord(pk, out);
        return;
    }
    if (MODE == 3) {
        midpoint(ks, pk, out);
        st->view += (uint64_t)m.lanes;
        *lane_samples = 1;
        return;
    }
    if (MODE == 2 || MODE == 4) {
        absorb(ks, pk, &m, MODE, out);
        if (MODE == 4) {
            st->view += (uint64_t)m.lanes * m.steps_run;
            st->skipped += (uint64_t)m.lanes * (m.steps_run - m.fetched_view);
            *lane_samples = m.fetched_view;
        }
        return;
    }
    int i = 0;
    m.depth = z != NULL;
    for (int ahead; i < N && m.mask && !nb_kstats_cancelled(st); i += 1 + ahead)
        m.lit += scatter_step(ks, pk, &m, i, &ahead, MODE, CHROMA, LOD, GRID);
    m.steps_run = i < N ? i : N;
    composite(ks, &m, MODE, CHROMA, out);
    if (z)
        *z = vf_select(vm_gt(m.ww, vf_set1(0.0f)), vf_div(m.zw, vf_max(m.ww, vf_set1(1e-30f))),
                       vf_set1(-1.0f));
    /* a light volume: one light sample a lit step, its fetch */
    const uint64_t light = (GRID ? 1u : (uint64_t)ks->light_steps) * (uint64_t)m.lit;
    st->view += (uint64_t)m.lanes * m.steps_run;
    st->light += (uint64_t)m.lanes * light;
    st->skipped += (uint64_t)m.lanes * (m.steps_run - m.fetched_view + light - m.fetched_light);
    *lane_samples = m.fetched_view + m.fetched_light;
}

/* One instance of march() per (stage, chromatic, shadow LOD, light grid)
 * it can meet, and the table that picks it: CHROMA only in stage 7, LOD
 * (0 level 0, 1 one level, 2 a blend: nb_kscene_lod) and GRID (1 a light
 * volume, 2 a deep shadow map, each baked at its own LOD) only in stages
 * 5..7. */
/* clang-format off */
#define VARIANTS(X)                                                                           \
    X(1, 0, 0, 0) X(2, 0, 0, 0) X(3, 0, 0, 0) X(4, 0, 0, 0)                                   \
    X(5, 0, 0, 0) X(5, 0, 1, 0) X(5, 0, 2, 0) X(5, 0, 0, 1) X(5, 0, 0, 2)                     \
    X(6, 0, 0, 0) X(6, 0, 1, 0) X(6, 0, 2, 0) X(6, 0, 0, 1) X(6, 0, 0, 2)                     \
    X(7, 0, 0, 0) X(7, 0, 1, 0) X(7, 0, 2, 0) X(7, 0, 0, 1) X(7, 0, 0, 2)                     \
    X(7, 1, 0, 0) X(7, 1, 1, 0) X(7, 1, 2, 0) X(7, 1, 0, 1) X(7, 1, 0, 2)
/* clang-format on */
#define INSTANCE(M, C, L, G)                                                                       \
    static void SIMD_NAME(march_##M##_##C##_##L##_##G)(                                            \
        const nb_kscene *ks, const packet *pk, vf out[4], nb_kstats *st, uint64_t *ls, vf *z)      \
    {                                                                                              \
        march(ks, pk, M, C, L, G, out, st, ls, z);                                                 \
    }
VARIANTS(INSTANCE)
#undef INSTANCE

typedef void (*march_fn)(const nb_kscene *, const packet *, vf *, nb_kstats *, uint64_t *, vf *);

#define ENTRY(M, C, L, G) [M][C][L][G] = SIMD_NAME(march_##M##_##C##_##L##_##G),
static const march_fn SIMD_NAME(variants)[8][2][3][3] = { VARIANTS(ENTRY) };
#undef ENTRY
#undef VARIANTS

static march_fn SIMD_NAME(choose)(const nb_kscene *ks)
{
    const int mode = ks->mode, scatters = nb_kstage_scatters(mode);
    const int grid = scatters ? (int)ks->light_path : 0;
    return SIMD_NAME(
        variants)[mode][mode == 7 && ks->chromatic][scatters && !grid ? ks->lod_mode : 0][grid];
}

static void SIMD_NAME(span)(const nb_kscene *ks, const nb_span *sp, float *rgba, nb_kstats *st)
{
    const march_fn fn = SIMD_NAME(choose)(ks);
    for (int base = 0; base < sp->n; base += W) {
        /* The lanes that march.  Every array of the span has NB_SPAN_MAX
         * entries, a multiple of W (kernel.h), so whole vectors are read
         * and the lanes past the end are masked off. */
        const int live = sp->n - base < W ? sp->n - base : W;
        float t1[W];
        unsigned bits = 0;
        for (int k = 0; k < W; k++) { /* (loops that vectorise) */
            const int i = base + k;
            const int on = (k < live) & (sp->hit[i] != 0) & (sp->tmin[i] < sp->tmax[i]);
            t1[k] = on ? (float)(sp->tmax[i] - sp->tmin[i]) : 0.0f;
            bits |= (unsigned)on << k;
        }
        if (!bits) {
            const vf bg[4] = { vf_set1(ks->fbackground[0]), vf_set1(ks->fbackground[1]),
                               vf_set1(ks->fbackground[2]), vf_set1(0.0f) };
            vf_store_rgba(rgba + 4 * base, bg, live);
            if (st->depth)
                for (int k = 0; k < live; k++)
                    st->depth[base + k] = -1.0f;
            continue;
        }
        /* Each lane marches from its entry into the box, computed in double:
         * positions o + t d lose precision in float when o and t are large
         * (a camera 1e4 away); entry + s d, s in [0, tmax - tmin], do not.
         * Lanes past the end copy a live one's ray. */
        float e[3][W], d[3][W];
        for (int k = 0; k < live; k++)
            for (int a = 0; a < 3; a++) {
                d[a][k] = (float)sp->d[base + k][a];
                e[a][k] = (float)(sp->o[a] + sp->tmin[base + k] * sp->d[base + k][a]);
            }
        for (int k = live; k < W; k++)
            for (int a = 0; a < 3; a++)
                d[a][k] = d[a][0], e[a][k] = e[a][0];
        packet pk;
        for (int a = 0; a < 3; a++) {
            pk.o[a] = vf_load(e[a]);
            pk.d[a] = vf_load(d[a]);
        }
        pk.active = vm_from_bits(bits);
        pk.t0 = vf_set1(0.0f);
        pk.t1 = vf_load(t1);
        pk.view = vf_select(pk.active, vf_load(sp->view + base), vf_set1(0.5f));
        pk.light = vf_select(pk.active, vf_load(sp->light + base), vf_set1(0.5f));
        vf out[4], z;
        uint64_t lane_samples = 0;
        fn(ks, &pk, out, st, &lane_samples, st->depth ? &z : NULL);
        if (st->cost)
            for (int k = 0; k < live; k++)
                st->cost[base + k] += bits >> k & 1 ? lane_samples : 0;
        if (st->depth) {
            float zs[W];
            vf_store(zs, z);
            for (int k = 0; k < live; k++)
                st->depth[base + k] =
                    bits >> k & 1 && zs[k] >= 0 ? (float)(sp->tmin[base + k] + zs[k]) : -1.0f;
        }
        for (int c = 0; c < 4; c++) /* inactive lanes: the background, alpha 0 */
            out[c] = vf_select(pk.active, out[c], vf_set1(c < 3 ? ks->fbackground[c] : 0.0f));
        vf_store_rgba(rgba + 4 * base, out, live);
    }
}

/* Densities at n points at mip level lod (the tests, the deep bake's
 * chords shorter than a texel). */
static void SIMD_NAME(sample)(const nb_kscene *ks, float lod, int n, const float (*pts)[3],
                              float *out)
{
    for (int base = 0; base < n; base += W) {
        float c[3][W];
        for (int k = 0; k < W; k++)
            for (int a = 0; a < 3; a++)
                c[a][k] = pts[base + k < n ? base + k : base][a];
        const vf p[3] = { vf_load(c[0]), vf_load(c[1]), vf_load(c[2]) };
        vf v;
        if (!(lod > 0)) {
            v = sample_level(&ks->level[0], p);
        } else {
            nb_kscene tmp = *ks;
            nb_kscene_lod(&tmp, lod);
            v = tmp.lod_mode == 1 ? sample_lod(&tmp, 1, p) : sample_lod(&tmp, 2, p);
        }
        float o[W];
        vf_store(o, v);
        for (int k = 0; k < W && base + k < n; k++)
            out[base + k] = o[k];
    }
}

/* Densities at the shadow level of detail at n points o + k step of a
 * line (nb_kernel.sample_line), W at a time; a block that every lane
 * finds empty (the occupancy map) is 0 without fetching. */
static void SIMD_NAME(sample_line)(const nb_kscene *ks, int n, const double o[3],
                                   const double step[3], float *out)
{
    const unsigned all = (1u << (W - 1) << 1) - 1;
    const vf k0 = vf_lanes();
    /* without the texel pack: a deep map's columns cross the grid in every
     * order, and the pack's 8 bytes a texel miss the caches where the grid's
     * one does not (the Disney cloud's map baked in half the time, the
     * same bits) */
    nb_klevel lv = ks->level[ks->lod_mode ? ks->lod_k0 : 0];
    lv.pack = NULL;
    const nb_klevel *l0 = &lv;
    for (int base = 0; base < n; base += W) {
        vf p[3], raw[3], f[3];
        vi i[3];
        const vf k = vf_add(k0, vf_set1((float)base));
        for (int a = 0; a < 3; a++) /* o + k step from the origin: no sum that drifts */
            p[a] = vf_fma(k, vf_set1((float)step[a]), vf_set1((float)o[a]));
        vf v;
        if (ks->lod_mode == 2) {
            v = sample_lod(ks, 2, p);
        } else {
            coords(l0, p, raw, i, f);
            v = l0->occ && !occupied(l0, i, all) ? vf_set1(0.0f) : fetch(l0, i, f);
        }
        float w[W];
        vf_store(w, v);
        for (int q = 0; q < W && base + q < n; q++)
            out[base + q] = w[q];
    }
}

/* Light depths at n points (nb_kernel.light_bake): the march's own light
 * rays, from the midpoints of M steps. */
static void SIMD_NAME(light_bake)(const nb_kscene *ks, int n, const float (*pts)[3], float *depth)
{
    const unsigned all = (1u << (W - 1) << 1) - 1;
    for (int base = 0; base < n; base += W) {
        float c[3][W];
        for (int k = 0; k < W; k++)
            for (int a = 0; a < 3; a++)
                c[a][k] = pts[base + k < n ? base + k : base][a];
        const vf p[3] = { vf_load(c[0]), vf_load(c[1]), vf_load(c[2]) }, mid = vf_set1(0.5f);
        unsigned fetched = 0;
        vf v = ks->lod_mode == 0   ? light_depth(ks, 0, p, mid, all, &fetched, NULL, NULL)
               : ks->lod_mode == 1 ? light_depth(ks, 1, p, mid, all, &fetched, NULL, NULL)
                                   : light_depth(ks, 2, p, mid, all, &fetched, NULL, NULL);
        float o[W];
        vf_store(o, v);
        for (int k = 0; k < W && base + k < n; k++)
            depth[base + k] = o[k];
    }
}

static void SIMD_NAME(exp)(int n, const float *x, float *e, float *em1)
{
    for (int base = 0; base < n; base += W) {
        float c[W], oe[W], om[W];
        for (int k = 0; k < W; k++)
            c[k] = x[base + k < n ? base + k : base];
        vf_store(oe, vf_exp(vf_load(c)));
        vf_store(om, vf_expm1(vf_load(c)));
        for (int k = 0; k < W && base + k < n; k++)
            e[base + k] = oe[k], em1[base + k] = om[k];
    }
}

#ifdef SIMD_FETCH_PACK
#define READS_PACK 1
#else
#define READS_PACK 0
#endif
const nb_kernel SIMD_NAME(nb_kernel) = {
    .name = KERNEL_NAME,
    .isa = KERNEL_ISA,
    .width = W,
    .reads_pack = READS_PACK,
    .span = SIMD_NAME(span),
    .sample = SIMD_NAME(sample),
    .light_bake = SIMD_NAME(light_bake),
    .sample_line = SIMD_NAME(sample_line),
    .exp = SIMD_NAME(exp),
};
