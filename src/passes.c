/* passes.c: the progressive sequence: where pass k of a pixel samples
 * within each view step and each light step; and the gain of the light
 * march's second correction for passes (at the end).
 *
 * One pass (spp = 1) samples the midpoints, docs/spec.md's image.  With
 * more, pass k samples view step j at (j + v_k) dt and light step j at
 * (j + l_k) ds.  The default sequence, "halton":
 *
 *   (v_k, l_k) = (frac(r + phi2(k)), frac(s + phi3(k))),
 *
 * phi2 and phi3 the base-2 and base-3 radical inverses, r and s a rotation
 * per pixel from a hash of (x, y) (Cranley-Patterson), so that
 * neighbouring pixels' errors do not line up into a pattern, and nothing
 * depends on the image's size, its tiles or the thread count.  The first
 * 2^n passes are one point in each of 2^n strata of a view step (and 3^n
 * of a light step).
 *
 * Why this one: measured (docs/accuracy.md).  "antithetic" (Halton of k / 2,
 * odd passes mirrored: every even prefix symmetric about the step's middle)
 * was the default while the light march's first-order error was left in:
 * the mirror cancelled it.  The light march now takes it off (march_simd.h,
 * light_depth), and then the plain lattice is ahead at every K, in stage 4
 * too: a pair {u, u + 1/2} samples a step better than {u, 1 - u}.
 * NIMBUS_SEQUENCE=antithetic, golden, random are here to measure against.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

static uint32_t hash32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

/* In [0, 1), from 24 bits of a hash of (x, y, salt). */
static double pixel_hash(int x, int y, uint32_t salt)
{
    uint32_t h = hash32((uint32_t)x * 0x9e3779b1u ^ hash32((uint32_t)y + salt * 0x85ebca77u));
    return (h >> 8) * (1.0 / 16777216.0);
}

static double radical_inverse(unsigned m, unsigned base)
{
    double inv = 1.0 / base, f = inv, r = 0;
    for (; m; m /= base, f *= inv)
        r += f * (m % base);
    return r;
}

static double frac(double x) { return x - (double)(int64_t)x; }

nb_sequence nb_sequence_from_env(void)
{
    const char *s = getenv("NIMBUS_SEQUENCE");
    if (!s || !*s || !strcmp(s, "halton"))
        return NB_SEQ_HALTON;
    if (!strcmp(s, "antithetic"))
        return NB_SEQ_ANTITHETIC;
    if (!strcmp(s, "golden"))
        return NB_SEQ_GOLDEN;
    if (!strcmp(s, "random"))
        return NB_SEQ_RANDOM;
    return NB_SEQ_UNKNOWN;
}

void nb_pass_offsets(nb_sequence seq, int k, int x, int y, float *view, float *light)
{
    const double r = pixel_hash(x, y, 1), s = pixel_hash(x, y, 2);
    double b, c;
    switch (seq) {
    case NB_SEQ_ANTITHETIC: /* rotated Halton (2, 3) of k / 2, odd passes mirrored */
        b = frac(r + radical_inverse((unsigned)k / 2, 2));
        c = frac(s + radical_inverse((unsigned)k / 2, 3));
        if (k & 1)
            b = 1 - b, c = 1 - c;
        break;
    case NB_SEQ_GOLDEN: /* rotated Kronecker sequence, the R2 constants */
        b = frac(r + k * 0.7548776662466927);
        c = frac(s + k * 0.5698402909980532);
        break;
    case NB_SEQ_RANDOM: /* independent per pass */
        b = pixel_hash(x, y, 3 + 2 * (uint32_t)k);
        c = pixel_hash(x, y, 4 + 2 * (uint32_t)k);
        break;
    default: /* rotated Halton (2, 3) */
        b = frac(r + radical_inverse((unsigned)k, 2));
        c = frac(s + radical_inverse((unsigned)k, 3));
        break;
    }
    *view = (float)b;
    *light = (float)c;
}

/* The rotations of n pixels (x + i stride, y) for one salt, plus p, wrapped
 * into [0, 1): pixel_hash's and frac's arithmetic (the row's hash of y
 * once, and a sum in [0, 2) wraps by one subtraction), in a loop the
 * compiler vectorises. */
NB_VECTOR_CLONES static void rotated_row(int x, int stride, int y, uint32_t salt, double p, int n,
                                         float *restrict out)
{
    const uint32_t hy = hash32((uint32_t)y + salt * 0x85ebca77u);
    for (int i = 0; i < n; i++) {
        const uint32_t h = hash32((uint32_t)(x + i * stride) * 0x9e3779b1u ^ hy);
        const double v = (double)(int32_t)(h >> 8) * (1.0 / 16777216.0) + p;
        out[i] = (float)(v - (double)(v >= 1.0)); /* (v >= 0: v - 0 is v) */
    }
}

void nb_pass_offsets_row(nb_sequence seq, int k, int x, int stride, int y, int n, float *view,
                         float *light)
{
    if (seq != NB_SEQ_HALTON) {
        for (int i = 0; i < n; i++)
            nb_pass_offsets(seq, k, x + i * stride, y, &view[i], &light[i]);
        return;
    }
    /* the default's pass part, once: nb_pass_offsets' values, bit for bit */
    rotated_row(x, stride, y, 1, radical_inverse((unsigned)k, 2), n, view);
    rotated_row(x, stride, y, 2, radical_inverse((unsigned)k, 3), n, light);
}

/* ---- the light march's second correction: its gain ------------------------
 *
 * A pass's light depth is an offset rule of M steps of ds; after its
 * first-order correction its error e is still random (over the offset u),
 * and the mean of e^-sigma (tau + e) over passes is too bright by about
 * sigma^2 Var(e) / 2.  The kernels take off sigma^2 J D^2 / 8, where D is
 * the difference of the rule's even and odd halves (march_simd.h).  What J
 * is follows from the density's spectrum along light rays: the error of an
 * offset rule of step h is the sum of the density's Fourier coefficients
 * F at the frequencies k / h (k != 0), so
 *
 *   Var(e_h) = sum_k |F(k / h)|^2,
 *   E[D^2 / 4] = sum over odd m of |F(m / 2h)|^2  = Var(e_2h) - Var(e_h),
 *   J = Var(e_h) / E[D^2 / 4].
 *
 * For a spectrum |F(w)|^2 ~ w^-beta at these scales J = 1 / (2^beta - 1):
 * 1 for white noise (beta = 0), 1/3 for a field with jumps (beta = 2),
 * 1/15 with kinks only (beta = 4), 0 for a smooth one.  beta is measured
 * here from quarter rules (step 4h): with B the mean squared spread of the
 * four quarters about their mean, E[B] = Var(e_4h) - Var(e_h), and
 * B / A = 2^beta + 1 for the halves' A = (D / 2)^2, so J = A / (B - 2A).
 * The sums run over light rays from points of the volume where the density
 * is not 0, each weighted by rho e^-sigma tau (what its light is worth),
 * from a fixed set of points: the gain depends on the scene only. */

enum { GAIN_RAYS = 2048, GAIN_TRIES = 64 * GAIN_RAYS };

double nb_light_jensen_gain(const nb_kscene *ks)
{
    const int M = ks->light_steps, M4 = 4 * ((M + 3) / 4);
    const double sigma = (ks->sigma_t[0] + ks->sigma_t[1] + ks->sigma_t[2]) / 3;
    double sa = 0, sb = 0;
    int rays = 0;
    for (int t = 0; t < GAIN_TRIES && rays < GAIN_RAYS; t++) {
        double p[3];
        for (int a = 0; a < 3; a++)
            p[a] = ks->bmin[a] + (ks->bmax[a] - ks->bmin[a]) * pixel_hash(t, a, 5);
        const double rho = nb_sample_level_ref(&ks->level[0], p);
        if (!(rho > 0))
            continue;
        rays++;
        double t0, t1;
        nb_slab_ref(p, ks->light_dir, ks->bmin, ks->bmax, &t0, &t1);
        const double sL = t1 > 0 && t1 < INFINITY ? t1 : 0, h = sL / M4;
        const double u = pixel_hash(t, 3, 6);
        double q[4] = { 0, 0, 0, 0 }, f0, fL;
        for (int j = 0; j < M4; j++) {
            const double s = (j + u) * h;
            double x[3];
            for (int a = 0; a < 3; a++)
                x[a] = p[a] + s * ks->light_dir[a];
            q[j & 3] += nb_sample_lod_ref(ks->level, ks->nlevels, ks->shadow_lod, x);
        }
        {
            double x[3];
            for (int a = 0; a < 3; a++)
                x[a] = p[a] + sL * ks->light_dir[a];
            f0 = nb_sample_lod_ref(ks->level, ks->nlevels, ks->shadow_lod, p);
            fL = nb_sample_lod_ref(ks->level, ks->nlevels, ks->shadow_lod, x);
        }
        /* quarter c: step 4h at offset (c + u) / 4, less its first-order error */
        double mean = 0;
        for (int c = 0; c < 4; c++) {
            q[c] = 4 * h * (q[c] - ((c + u) / 4 - 0.5) * (fL - f0));
            mean += q[c] / 4;
        }
        const double w = rho * exp(-sigma * mean);
        const double half = (q[0] + q[2] - q[1] - q[3]) / 4;
        double spread = 0;
        for (int c = 0; c < 4; c++)
            spread += (q[c] - mean) * (q[c] - mean) / 4;
        sa += w * half * half;
        sb += w * spread;
    }
    if (!(sa > 0))
        return 0;
    return sb > 3 * sa ? sa / (sb - 2 * sa) : 1;
}
