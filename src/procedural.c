/* procedural.c: the built-in cloud, the default volume, made with no data.
 *
 * Deterministic on every machine: integer hashing and +, -, *, / in double
 * only (no libm), so the same bytes come out wherever nimbus is built (the
 * test suite checks a checksum).  A few soft blobs shape a cumulus;
 * value-noise fBm erodes its edges.
 */
#include <stdint.h>

#include "internal.h"

enum { PX = 128, PY = 64, PZ = 128 };

static uint32_t hash3(int x, int y, int z, uint32_t seed)
{
    uint32_t h = seed ^ 0x9e3779b9u;
    h ^= (uint32_t)x * 0x85ebca6bu;
    h = (h << 13 | h >> 19) * 5u + 0xe6546b64u;
    h ^= (uint32_t)y * 0xc2b2ae35u;
    h = (h << 13 | h >> 19) * 5u + 0xe6546b64u;
    h ^= (uint32_t)z * 0x27d4eb2fu;
    h ^= h >> 16;
    h *= 0x85ebca6bu;
    h ^= h >> 13;
    h *= 0xc2b2ae35u;
    h ^= h >> 16;
    return h;
}

static double lattice(int x, int y, int z, uint32_t seed)
{
    return hash3(x, y, z, seed) * (1.0 / 4294967296.0);
}

static double smooth(double t)
{
    return t * t * (3 - 2 * t);
}

static int ifloor(double x)
{
    int i = (int)x;
    return x < i ? i - 1 : i;
}

/* Value noise in [0, 1): smooth interpolation of hashed lattice values. */
static double noise(double x, double y, double z, uint32_t seed)
{
    int ix = ifloor(x), iy = ifloor(y), iz = ifloor(z);
    double fx = smooth(x - ix), fy = smooth(y - iy), fz = smooth(z - iz);
    double c[2][2];
    for (int k = 0; k < 2; k++)
        for (int j = 0; j < 2; j++) {
            double a = lattice(ix, iy + j, iz + k, seed), b = lattice(ix + 1, iy + j, iz + k, seed);
            c[k][j] = a + fx * (b - a);
        }
    double y0 = c[0][0] + fy * (c[0][1] - c[0][0]), y1 = c[1][0] + fy * (c[1][1] - c[1][0]);
    return y0 + fz * (y1 - y0);
}

static double fbm(double x, double y, double z)
{
    double sum = 0, amp = 0.5, total = 0;
    for (int o = 0; o < 5; o++) {
        sum += amp * noise(x, y, z, (uint32_t)o);
        total += amp;
        x *= 2.03, y *= 2.03, z *= 2.03;
        amp *= 0.5;
    }
    return sum / total;
}

/* Soft blobs of a cumulus, in the box's normalised coordinates [-1, 1]:
 * centre, radii. */
static const double blobs[][6] = {
    { 0.00, -0.30, 0.00, 0.75, 0.55, 0.70 },
    { -0.45, -0.40, 0.35, 0.50, 0.45, 0.50 },
    { 0.50, -0.35, -0.30, 0.45, 0.50, 0.50 },
    { 0.15, 0.15, -0.15, 0.50, 0.55, 0.45 },
    { -0.25, 0.25, 0.30, 0.40, 0.45, 0.40 },
    { 0.45, 0.05, 0.40, 0.35, 0.40, 0.35 },
    { -0.55, -0.10, -0.40, 0.35, 0.40, 0.40 },
    { 0.05, 0.55, 0.05, 0.30, 0.35, 0.30 },
};

/* 1 at a blob's centre falling to 0 at its surface; the union of blobs. */
static double shape(double x, double y, double z)
{
    double best = 0;
    for (unsigned b = 0; b < sizeof blobs / sizeof blobs[0]; b++) {
        double dx = (x - blobs[b][0]) / blobs[b][3], dy = (y - blobs[b][1]) / blobs[b][4],
               dz = (z - blobs[b][2]) / blobs[b][5];
        double r2 = dx * dx + dy * dy + dz * dz;
        double v = r2 < 1 ? 1 - r2 : 0;
        best = v > best ? v : best;
    }
    return best;
}

nb_status nb_volume_procedural(nb_volume **out, nb_err *err)
{
    *out = NULL;
    uint8_t *t = nb_malloc((size_t)PX * PY * PZ);
    if (!t)
        return nb_fail(err, NB_ERR_NOMEM, "procedural cloud: out of memory");
    for (int k = 0; k < PZ; k++)
        for (int j = 0; j < PY; j++)
            for (int i = 0; i < PX; i++) {
                double x = (i + 0.5) * 2 / PX - 1, y = (j + 0.5) * 2 / PY - 1, z = (k + 0.5) * 2 / PZ - 1;
                double n = fbm(x * 6 + 11, y * 3 + 7, z * 6 + 3);
                double d = (shape(x, y, z) * 1.6 - 1.3 * n + 0.2) * 2.0;
                d = d < 0 ? 0 : d > 1 ? 1 : d;
                t[i + PX * (j + PY * k)] = (uint8_t)(d * 255 + 0.5);
            }
    const double bmax[3] = { PX / 100.0, PY / 100.0, PZ / 100.0 };
    const double bmin[3] = { -bmax[0], -bmax[1], -bmax[2] };
    nb_status s = nb_volume_create(PX, PY, PZ, NB_U8, t, bmin, bmax, "procedural", out, err);
    nb_free(t);
    return s;
}
