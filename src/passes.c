/* passes.c: the progressive sequence: where pass k of a pixel samples
 * within each view step and each light step.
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

static double frac(double x)
{
    return x - (double)(int64_t)x;
}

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
