/* procedural.c: the built-in cloud, the default volume, made with no data.
 *
 * Deterministic on every machine: integer hashing and +, -, *, / in double
 * only (no libm), so the same bytes come out wherever nimbus is built (the
 * test suite checks a checksum).  A few soft blobs shape a cumulus;
 * value-noise fBm erodes its edges.
 */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "internal.h"

/* The default grid; nb_volume_procedural_sized makes others of the same
 * shape (x and z = 2 y) over the same box. */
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

static double smooth(double t) { return t * t * (3 - 2 * t); }

static int ifloor(double x)
{
    int i = (int)x;
    return x < i ? i - 1 : i;
}

/* fBm: 5 octaves of value noise in [0, 1) (smooth interpolation of hashed
 * lattice values), each octave's coordinates 2.03 times the last.  One row
 * of the grid (y, z fixed) at a time: along a row only the x lattice cell
 * changes, so each octave's lattice values are hashed once per cell into
 * `cells` rather than eight times per texel; the arithmetic per texel is
 * the same as hashing each time, so are the bytes. */
enum { OCTAVES = 5, MAX_CELLS = 512 };

typedef struct octave_row {
    int iy, iz, x0;                /* the row's lattice cell in y and z; first x cell */
    double fy, fz;                 /* smoothed fractions in y and z */
    double cells[MAX_CELLS][2][2]; /* lattice(x0 + c, iy + j, iz + k) at [c][k][j] */
} octave_row;

static void octave_setup(octave_row *r, double y, double z, double xlo, double xhi, uint32_t seed)
{
    r->iy = ifloor(y), r->iz = ifloor(z), r->x0 = ifloor(xlo);
    r->fy = smooth(y - r->iy), r->fz = smooth(z - r->iz);
    int n = ifloor(xhi) - r->x0 + 2;
    for (int c = 0; c < n && c < MAX_CELLS; c++)
        for (int k = 0; k < 2; k++)
            for (int j = 0; j < 2; j++)
                r->cells[c][k][j] = lattice(r->x0 + c, r->iy + j, r->iz + k, seed);
}

static double octave_noise(const octave_row *r, double x)
{
    int ix = ifloor(x), c0 = ix - r->x0;
    double fx = smooth(x - ix), c[2][2];
    for (int k = 0; k < 2; k++)
        for (int j = 0; j < 2; j++) {
            double a = r->cells[c0][k][j], b = r->cells[c0 + 1][k][j];
            c[k][j] = a + fx * (b - a);
        }
    double y0 = c[0][0] + r->fy * (c[0][1] - c[0][0]), y1 = c[1][0] + r->fy * (c[1][1] - c[1][0]);
    return y0 + r->fz * (y1 - y0);
}

/* The row's octaves, for x from xlo to xhi (scaled as fbm scales them). */
static void fbm_row(octave_row *rows, double xlo, double xhi, double y, double z)
{
    for (int o = 0; o < OCTAVES; o++) {
        octave_setup(&rows[o], y, z, xlo, xhi, (uint32_t)o);
        xlo *= 2.03, xhi *= 2.03, y *= 2.03, z *= 2.03;
    }
}

/* The weights of the octaves, 1/2 + 1/4 + ... + 1/32: exact in binary. */
#define FBM_TOTAL 0.96875

/* The texel at (x, y, z), shape s there: d = (1.6 s - 1.3 n + 0.2) * 2
 * clamped to [0, 1], n the fBm.  Octaves are summed only while they can
 * still move d off a clamp: each adds a non-negative term below its weight,
 * so once the partial sum puts d below 0, or the partial sum plus every
 * weight left keeps d above 1 (with a margin far beyond rounding), the byte
 * is known.  Otherwise the arithmetic is exactly the full sum's. */
static uint8_t texel(const octave_row *rows, double x, double s)
{
    /* the sums of weighted noise at which d is surely <= 0, or surely >= 1 */
    const double zero_at = ((1.6 * s + 0.2) / 1.3 + 1e-9) * FBM_TOTAL;
    const double one_below = ((1.6 * s - 0.3) / 1.3 - 1e-9) * FBM_TOTAL;
    double sum = 0, amp = 0.5, rest = FBM_TOTAL;
    for (int o = 0; o < OCTAVES; o++) {
        sum += amp * octave_noise(&rows[o], x);
        rest -= amp;
        x *= 2.03;
        amp *= 0.5;
        if (sum >= zero_at)
            return 0;
        if (sum + rest <= one_below)
            return 255;
    }
    double n = sum / FBM_TOTAL;
    double d = (s * 1.6 - 1.3 * n + 0.2) * 2.0;
    d = d < 0 ? 0 : d > 1 ? 1 : d;
    return (uint8_t)(d * 255 + 0.5);
}

/* Soft blobs of a cumulus, in the box's normalised coordinates [-1, 1]:
 * centre, radii. */
static const double blobs[][6] = {
    { 0.00, -0.30, 0.00, 0.75, 0.55, 0.70 },   { -0.45, -0.40, 0.35, 0.50, 0.45, 0.50 },
    { 0.50, -0.35, -0.30, 0.45, 0.50, 0.50 },  { 0.15, 0.15, -0.15, 0.50, 0.55, 0.45 },
    { -0.25, 0.25, 0.30, 0.40, 0.45, 0.40 },   { 0.45, 0.05, 0.40, 0.35, 0.40, 0.35 },
    { -0.55, -0.10, -0.40, 0.35, 0.40, 0.40 }, { 0.05, 0.55, 0.05, 0.30, 0.35, 0.30 },
};

enum { NBLOBS = sizeof blobs / sizeof blobs[0] };

/* Each blob's squared, scaled distance along each axis at every texel
 * centre: ((x - cx) / rx)^2 and so on.  The texel's r2 is then the same sum,
 * in the same order, as computing them in place. */
typedef struct blob_axes {
    int n[3];      /* the grid's size                       */
    double *d2[3]; /* d2[a][b * n[a] + i]: blob b, axis a    */
} blob_axes;

static void blob_axes_setup(blob_axes *ax)
{
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < NBLOBS; b++)
            for (int i = 0; i < ax->n[a]; i++) {
                double d = ((i + 0.5) * 2 / ax->n[a] - 1 - blobs[b][a]) / blobs[b][3 + a];
                ax->d2[a][b * ax->n[a] + i] = d * d;
            }
}

/* 1 at a blob's centre falling to 0 at its surface; the union of blobs. */
static double shape(const blob_axes *ax, int i, int j, int k)
{
    double best = 0;
    for (int b = 0; b < NBLOBS; b++) {
        double r2 =
            ax->d2[0][b * ax->n[0] + i] + ax->d2[1][b * ax->n[1] + j] + ax->d2[2][b * ax->n[2] + k];
        double v = r2 < 1 ? 1 - r2 : 0;
        best = v > best ? v : best;
    }
    return best;
}

/* Rows k0 <= k < k1 of the grid t; rows is scratch for OCTAVES octaves. */
typedef struct slab {
    uint8_t *t;
    octave_row *rows;
    const blob_axes *ax;
    int k0, k1;
} slab;

static void *make_slab(void *arg)
{
    const slab *sl = arg;
    const int nx = sl->ax->n[0], ny = sl->ax->n[1], nz = sl->ax->n[2];
    const double xlo = (0 + 0.5) * 2 / nx - 1, xhi = (nx - 1 + 0.5) * 2 / nx - 1;
    for (int k = sl->k0; k < sl->k1; k++)
        for (int j = 0; j < ny; j++) {
            double y = (j + 0.5) * 2 / ny - 1, z = (k + 0.5) * 2 / nz - 1;
            fbm_row(sl->rows, xlo * 6 + 11, xhi * 6 + 11, y * 3 + 7, z * 6 + 3);
            for (int i = 0; i < nx; i++) {
                double x = (i + 0.5) * 2 / nx - 1;
                sl->t[i + (size_t)nx * (j + (size_t)ny * k)] =
                    texel(sl->rows, x * 6 + 11, shape(sl->ax, i, j, k));
            }
        }
    return NULL;
}

/* The texels in z slabs, one per core (up to MAX_SLABS); a slab whose
 * thread cannot start is made on this one.  Each texel is a function of
 * its coordinates only, so the split cannot change a byte. */
enum { MAX_SLABS = 4 };

nb_status nb_volume_procedural(nb_volume **out, nb_err *err)
{
    return nb_volume_procedural_sized(PX, out, err);
}

nb_status nb_volume_procedural_sized(int size, nb_volume **out, nb_err *err)
{
    *out = NULL;
    if (size < 2 || size > 2048 || size % 2)
        return nb_fail(err, NB_ERR_ARG, "procedural cloud: size %d is not even and 2..2048", size);
    const int PXs = size, PYs = size / 2, PZs = size;
    long cores = sysconf(_SC_NPROCESSORS_ONLN);
    int n = cores < 1 ? 1 : cores > MAX_SLABS ? MAX_SLABS : (int)cores;
    const size_t count = (size_t)PXs * PYs * PZs;
    uint8_t *t = nb_malloc_large(count + NB_GRID_PAD); /* the volume takes it */
    octave_row *rows = nb_malloc((size_t)n * OCTAVES * sizeof *rows);
    blob_axes axes = { { PXs, PYs, PZs }, { NULL, NULL, NULL } }, *ax = &axes;
    for (int a = 0; a < 3; a++)
        ax->d2[a] = nb_malloc((size_t)NBLOBS * ax->n[a] * sizeof *ax->d2[a]);
    if (!t || !rows || !ax->d2[0] || !ax->d2[1] || !ax->d2[2]) {
        nb_free(t);
        nb_free(rows);
        for (int a = 0; a < 3; a++)
            nb_free(ax->d2[a]);
        return nb_fail(err, NB_ERR_NOMEM, "procedural cloud: out of memory");
    }
    slab sl[MAX_SLABS];
    pthread_t tid[MAX_SLABS];
    int started[MAX_SLABS] = { 0 };
    blob_axes_setup(ax);
    for (int i = 0; i < n; i++) {
        sl[i] = (slab){ t, rows + (size_t)i * OCTAVES, ax, PZs * i / n, PZs * (i + 1) / n };
        started[i] = i > 0 && pthread_create(&tid[i], NULL, make_slab, &sl[i]) == 0;
    }
    for (int i = 0; i < n; i++)
        if (!started[i])
            make_slab(&sl[i]);
    for (int i = 0; i < n; i++)
        if (started[i])
            pthread_join(tid[i], NULL);
    nb_free(rows);
    for (int a = 0; a < 3; a++)
        nb_free(ax->d2[a]);
    const double bmax[3] = { PX / 100.0, PY / 100.0, PZ / 100.0 }; /* the box of any size */
    const double bmin[3] = { -bmax[0], -bmax[1], -bmax[2] };
    char name[32] = "procedural";
    if (size != PX)
        snprintf(name, sizeof name, "procedural:%d", size);
    memset(t + count, 0, NB_GRID_PAD);
    return nb_volume_wrap(PXs, PYs, PZs, NB_U8, t, bmin, bmax, name, out, err);
}
