/* volume.c: density grids: level 0 as it came, the texel pack, the mip
 * pyramid, the occupancy bricks and the mask of texels near density; the
 * readers (nrrd.c, vdb.c, procedural.c) hand their texels to nb_volume_wrap,
 * and readers.c picks a reader for a file.
 *
 * A volume is built once (load or create) and read-only afterwards, so any
 * number of render threads may sample it.  Level 0 keeps the texels as they
 * came (uint8 or float); every further level is float in the same raw units,
 * made as docs/spec.md says: each dimension max(1, floor(n / 2)), each texel the
 * mean of the 2x2x2 block 2j, 2j+1 of the level below (the last index
 * clamped).
 */
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "downsample.h"
#include "footprint.h"
#include "internal.h"
#include "occupancy.h"

struct nb_volume {
    nb_volume_info info;
    uint64_t serial; /* nb_volume_serial */
    int nlevels;
    nb_klevel lv[NB_MAX_LEVELS];
    void *data[NB_MAX_LEVELS];   /* owned texel arrays */
    uint8_t *occ[NB_MAX_LEVELS]; /* owned occupancy maps (make_occupancy) */
    pthread_mutex_t pack_lock;   /* guards pack, built on first request */
    uint64_t *pack;              /* owned: level 0's packed neighbourhoods, or NULL */
    uint32_t *brick;             /* owned: level 0's brick table when bricked (kernel.h) */
    size_t texels;               /* level 0's texels as stored (bricked: with aprons) */
    uint8_t *near;               /* owned: nb_volume_near's mask, built on request */
    char *grids;                 /* owned: a VDB's grid listing, or NULL */
    void *source;                /* owned: nb_volume_keep_source's, or NULL */
    size_t nsource;
};

/* 8-bit grids up to this many texels may have the 8-byte neighbourhood
 * pack (8 bytes a texel: 512 MiB at the limit).  It pays only in the
 * AVX-512 kernel (docs/measurements.md: 1.9 against 1.1 G samples/s), so
 * it is built when a renderer with that kernel first renders the volume
 * (nb_volume_pack), not at load. */
#define PACK_MAX_TEXELS (1LL << 26)

/* For every texel, its 2x2x2 neighbourhood (upper neighbours clamped to
 * the grid) in one 64-bit word: one load fetches a trilinear sample's
 * eight corners (the AVX-512 kernel reads it; docs/measurements.md). */
static uint64_t *make_pack_bricked(const nb_klevel *l, size_t texels)
{
    uint64_t *pk = nb_calloc(texels, sizeof *pk);
    const long e = (1 << l->oshift) + 1, B = 1 << l->oshift;
    const long nb = (long)l->onb[0] * l->onb[1] * l->onb[2];
    for (long b = 0; pk && b < nb; b++) {
        if (!l->brick[b])
            continue; /* the brick of zeros: its pack is zeros */
        for (long z = 0; z < B; z++)
            for (long y = 0; y < B; y++)
                for (long x = 0; x < B; x++) {
                    const size_t i = l->brick[b] + x + e * (y + e * z);
                    const uint8_t *t = l->u8 + i;
                    pk[i] = (uint64_t)t[0] | (uint64_t)t[1] << 8 | (uint64_t)t[e] << 16 |
                            (uint64_t)t[e + 1] << 24 | (uint64_t)t[e * e] << 32 |
                            (uint64_t)t[e * e + 1] << 40 | (uint64_t)t[e * e + e] << 48 |
                            (uint64_t)t[e * e + e + 1] << 56;
                }
    }
    return pk;
}

static uint64_t *make_pack(const nb_klevel *l)
{
    const int nx = l->n[0], ny = l->n[1], nz = l->n[2];
    uint64_t *pk = nb_malloc_large((size_t)nx * ny * nz * sizeof *pk);
    if (!pk)
        return NULL;
    for (int k = 0; k < nz; k++)
        for (int j = 0; j < ny; j++) {
            /* the four rows of the neighbourhood: (j, k), (j+1, k), (j, k+1), (j+1, k+1) */
            const int j1 = j + 1 < ny ? j + 1 : ny - 1, k1 = k + 1 < nz ? k + 1 : nz - 1;
            const uint8_t *r0 = l->u8 + (size_t)nx * (j + (size_t)ny * k);
            const uint8_t *r1 = l->u8 + (size_t)nx * (j1 + (size_t)ny * k);
            const uint8_t *r2 = l->u8 + (size_t)nx * (j + (size_t)ny * k1);
            const uint8_t *r3 = l->u8 + (size_t)nx * (j1 + (size_t)ny * k1);
            uint64_t *out = pk + (size_t)nx * (j + (size_t)ny * k);
            for (int i = 0; i < nx; i++) {
                const int i1 = i + 1 < nx ? i + 1 : nx - 1;
                out[i] = (uint64_t)r0[i] | (uint64_t)r0[i1] << 8 | (uint64_t)r1[i] << 16 |
                         (uint64_t)r1[i1] << 24 | (uint64_t)r2[i] << 32 | (uint64_t)r2[i1] << 40 |
                         (uint64_t)r3[i] << 48 | (uint64_t)r3[i1] << 56;
            }
        }
    return pk;
}

/* ---- occupancy ---------------------------------------------------------- */

/* Level l's occupancy; from `boxes` (nboxes of lo[3], hi[3] texel boxes
 * that may hold density: a VDB's leaves and tiles) when given, else from
 * its texels. */
static uint8_t *make_occupancy(nb_klevel *l, const int *boxes, long nboxes)
{
    int nc[3];
    for (int a = 0; a < 3; a++) {
        nc[a] = l->n[a] > 1 ? l->n[a] - 1 : 1; /* lower corners: 0 .. imax */
        l->onb[a] = nb_occ_bricks(l->n[a]);
    }
    l->oshift = NB_OCC_SHIFT;
    uint8_t *occ = nb_calloc((size_t)l->onb[0] * l->onb[1] * l->onb[2], 1);
    if (!occ)
        return NULL;
    if (boxes) {
        for (long i = 0; i < nboxes; i++)
            nb_occ_mark(occ, l->n, l->onb, boxes + 6 * i, boxes + 6 * i + 3);
        return occ;
    }
    const int nx = l->n[0], ny = l->n[1], nz = l->n[2];
    for (int z = 0; z < nz; z++)
        for (int y = 0; y < ny; y++) {
            const size_t row = (size_t)nx * (y + (size_t)ny * z);
            int b[3][2];
            const int yz[2] = { y, z };
            for (int a = 1; a < 3; a++) {
                int t = yz[a - 1];
                b[a][0] = (t > 0 ? t - 1 : 0) >> NB_OCC_SHIFT;
                b[a][1] = (t < nc[a] ? t : nc[a] - 1) >> NB_OCC_SHIFT;
            }
            for (int x = 0; x < nx; x++) {
                if (l->u8 ? l->u8[row + x] == 0 : l->f[row + x] == 0.0f)
                    continue;
                b[0][0] = (x > 0 ? x - 1 : 0) >> NB_OCC_SHIFT;
                b[0][1] = (x < nc[0] ? x : nc[0] - 1) >> NB_OCC_SHIFT;
                for (int k = b[2][0]; k <= b[2][1]; k++)
                    for (int j = b[1][0]; j <= b[1][1]; j++)
                        for (int i = b[0][0]; i <= b[0][1]; i++)
                            occ[i + (size_t)l->onb[0] * (j + (size_t)l->onb[1] * k)] = 1;
            }
        }
    return occ;
}

/* A bricked level's occupancy: its bricks stored (those not brick 0). */
static uint8_t *bricks_occupancy(nb_klevel *l)
{
    for (int a = 0; a < 3; a++)
        l->onb[a] = nb_occ_bricks(l->n[a]);
    l->oshift = NB_OCC_SHIFT;
    const size_t nb = (size_t)l->onb[0] * l->onb[1] * l->onb[2];
    uint8_t *occ = nb_malloc(nb);
    for (size_t b = 0; occ && b < nb; b++)
        occ[b] = l->brick[b] != 0;
    return occ;
}

static nb_status build_occupancy(nb_volume *v, const int *boxes, long nboxes, nb_err *err)
{
    for (int k = 0; k < v->nlevels; k++) {
        if (!(v->occ[k] = v->lv[k].brick
                              ? bricks_occupancy(&v->lv[k])
                              : make_occupancy(&v->lv[k], k == 0 ? boxes : NULL, nboxes)))
            return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the occupancy of level %d",
                           v->info.name, k);
        v->lv[k].occ = v->occ[k];
    }
    const nb_klevel *l = &v->lv[0];
    long long bricks = (long long)l->onb[0] * l->onb[1] * l->onb[2], full = 0;
    for (long long i = 0; i < bricks; i++)
        full += l->occ[i];
    v->info.bricks = bricks;
    v->info.empty_bricks = bricks - full;
    v->info.brick = 1 << l->oshift;
    return NB_OK;
}

/* ---- the mip pyramid ---------------------------------------------------- */

static double raw_texel(const nb_klevel *l, int x, int y, int z)
{
    return nb_klevel_texel(l, x, y, z);
}

/* Level k+1 from level k: the mean of the 2x2x2 block, indices clamped. */
static void downsample(const nb_klevel *src, float *dst, const int n[3])
{
    const int *m = src->n;
    for (int k = 0; k < n[2]; k++)
        for (int j = 0; j < n[1]; j++)
            for (int i = 0; i < n[0]; i++) {
                double sum = 0;
                for (int c = 0; c < 8; c++) {
                    int x = 2 * i + (c & 1), y = 2 * j + ((c >> 1) & 1), z = 2 * k + (c >> 2);
                    x = x < m[0] ? x : m[0] - 1;
                    y = y < m[1] ? y : m[1] - 1;
                    z = z < m[2] ? z : m[2] - 1;
                    sum += raw_texel(src, x, y, z);
                }
                dst[i + (long)n[0] * (j + (long)n[1] * k)] = (float)(sum / 8);
            }
}

/* The texel coordinate of world point p on a level: x = u * n - 0.5 with
 * u = (p - bmin) / (bmax - bmin), folded into one multiply-add. */
static void level_transform(nb_klevel *l, const double bmin[3], const double bmax[3])
{
    for (int a = 0; a < 3; a++) {
        l->scale[a] = l->n[a] / (bmax[a] - bmin[a]);
        l->offset[a] = -bmin[a] * l->scale[a] - 0.5;
    }
}

static nb_status build_levels(nb_volume *v, nb_err *err)
{
    while (v->nlevels < NB_MAX_LEVELS) {
        const nb_klevel *src = &v->lv[v->nlevels - 1];
        if (src->n[0] == 1 && src->n[1] == 1 && src->n[2] == 1)
            break;
        /* a bricked level 0 has mip levels (dense) only where they cost less
         * than it: a sparse grid in a vast box has none (its shadow levels
         * of detail read level 0) */
        if (src->brick && (double)(src->n[0] / 2 + 1) * (src->n[1] / 2 + 1) * (src->n[2] / 2 + 1) >
                              (double)v->texels)
            break;
        nb_klevel *l = &v->lv[v->nlevels];
        for (int a = 0; a < 3; a++)
            l->n[a] = src->n[a] / 2 > 1 ? src->n[a] / 2 : 1;
        size_t count = (size_t)l->n[0] * l->n[1] * l->n[2];
        float *f = nb_malloc(count * sizeof *f);
        if (!f)
            return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for mip level %d", v->info.name,
                           v->nlevels);
        downsample(src, f, l->n);
        l->f = f;
        l->vscale = src->vscale;
        level_transform(l, v->info.bbox_min, v->info.bbox_max);
        v->data[v->nlevels++] = f;
    }
    v->info.levels = v->nlevels;
    return NB_OK;
}

int nb_grid_count(int nx, int ny, int nz, long long *count)
{
    if (nx < 1 || ny < 1 || nz < 1 || nx > NB_GRID_SIDE_MAX || ny > NB_GRID_SIDE_MAX ||
        nz > NB_GRID_SIDE_MAX)
        return 0;
    long long c = (long long)nx * ny;
    if (c > NB_GRID_TEXELS_MAX / nz)
        return 0;
    *count = c * nz;
    return 1;
}

size_t nb_grid_type_size(nb_voxel_type t) { return t == NB_U8 ? 1 : 4; }

/* A serial no volume had: what caches of a volume's derived data key on. */
static uint64_t next_serial(void)
{
    static atomic_uint_fast64_t serials;
    return atomic_fetch_add(&serials, 1) + 1;
}

/* nb_volume_info.bytes: footprint.h's peak for level 0 l over the box,
 * whatever the light path (stored, bricks: as nb_footprint's). */
static double bytes_at_most(const nb_klevel *l, const double bmin[3], const double bmax[3],
                            double stored, double bricks, int u8)
{
    double ext[3];
    for (int a = 0; a < 3; a++)
        ext[a] = bmax[a] - bmin[a];
    const nb_footprint f = { .texels = (double)l->n[0] * l->n[1] * l->n[2],
                             .stored = stored,
                             .bricks = bricks,
                             .u8 = u8,
                             .deep =
                                 nb_deep_of(ext, (double[3]){ l->n[0], l->n[1], l->n[2] }, NULL) };
    return nb_footprint_bytes(&f);
}

nb_status nb_volume_wrap(int nx, int ny, int nz, nb_voxel_type type, void *data,
                         const double bmin[3], const double bmax[3], const char *name,
                         nb_volume **out, nb_err *err)
{
    return nb_volume_wrap_boxes(nx, ny, nz, type, data, bmin, bmax, name, NULL, 0, out, err);
}

nb_status nb_volume_wrap_boxes(int nx, int ny, int nz, nb_voxel_type type, void *data,
                               const double bmin[3], const double bmax[3], const char *name,
                               const int *boxes, long nboxes, nb_volume **out, nb_err *err)
{
    *out = NULL;
    nb_status st = nb_grid_check_box(bmin, bmax, name, err); /* every reader's box */
    if (st != NB_OK) {
        nb_free(data);
        return st;
    }
    nb_volume *v = nb_calloc(1, sizeof *v);
    if (!v) {
        nb_free(data);
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", name);
    }
    v->serial = next_serial();
    snprintf(v->info.name, sizeof v->info.name, "%s", name);
    v->info.nx = nx, v->info.ny = ny, v->info.nz = nz;
    v->info.type = type;
    memcpy(v->info.bbox_min, bmin, sizeof v->info.bbox_min);
    memcpy(v->info.bbox_max, bmax, sizeof v->info.bbox_max);
    nb_klevel *l = &v->lv[0];
    l->n[0] = nx, l->n[1] = ny, l->n[2] = nz;
    const long long count = (long long)nx * ny * nz;
    double lo = INFINITY, hi = -INFINITY;
    if (type == NB_U8) {
        l->u8 = data;
        l->vscale = 1.0 / 255.0;
        int a = 255, b = 0;
        for (long long i = 0; i < count; i++) {
            a = l->u8[i] < a ? l->u8[i] : a;
            b = l->u8[i] > b ? l->u8[i] : b;
        }
        lo = a / 255.0, hi = b / 255.0;
    } else {
        l->f = data;
        l->vscale = 1.0;
        /* legal but past float's reach once multiplied: NB_DENSITY_MAX */
        float *f = data;
        for (long long i = 0; i < count; i++) {
            f[i] = f[i] > (float)NB_DENSITY_MAX ? (float)NB_DENSITY_MAX : f[i];
            lo = f[i] < lo ? f[i] : lo;
            hi = f[i] > hi ? f[i] : hi;
        }
    }
    v->info.vmin = lo, v->info.vmax = hi;
    v->info.bytes = bytes_at_most(l, bmin, bmax, 0, 0, type == NB_U8);
    level_transform(l, bmin, bmax);
    v->data[0] = data;
    v->nlevels = 1;
    pthread_mutex_init(&v->pack_lock, NULL);
    nb_status s = build_levels(v, err);
    if (s == NB_OK)
        s = build_occupancy(v, boxes, nboxes, err);
    if (s != NB_OK) {
        nb_volume_destroy(v);
        return s;
    }
    *out = v;
    return NB_OK;
}

nb_status nb_volume_wrap_bricked(const int n[3], float *data, size_t texels, uint32_t *table,
                                 const double bmin[3], const double bmax[3], const char *name,
                                 nb_volume **out, nb_err *err)
{
    *out = NULL;
    nb_status st = nb_grid_check_box(bmin, bmax, name, err);
    nb_volume *v = st == NB_OK ? nb_calloc(1, sizeof *v) : NULL;
    if (!v) {
        nb_free(data);
        nb_free(table);
        return st != NB_OK ? st : nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", name);
    }
    v->serial = next_serial();
    snprintf(v->info.name, sizeof v->info.name, "%s", name);
    v->info.nx = n[0], v->info.ny = n[1], v->info.nz = n[2];
    v->info.type = NB_F32;
    memcpy(v->info.bbox_min, bmin, sizeof v->info.bbox_min);
    memcpy(v->info.bbox_max, bmax, sizeof v->info.bbox_max);
    nb_klevel *l = &v->lv[0];
    memcpy(l->n, n, sizeof l->n);
    l->f = data;
    l->vscale = 1.0;
    l->brick = table;
    l->oshift = NB_OCC_SHIFT;
    for (int a = 0; a < 3; a++)
        l->onb[a] = nb_occ_bricks(n[a]);
    /* the range of the bricks stored, and 0 if a brick is empty */
    const size_t e = ((size_t)1 << NB_OCC_SHIFT) + 1,
                 nb = (size_t)l->onb[0] * l->onb[1] * l->onb[2];
    double lo = INFINITY, hi = -INFINITY;
    for (size_t b = 0; b < nb; b++)
        if (!table[b])
            lo = hi = 0;
    for (size_t i = e * e * e; i < texels; i++) {
        data[i] = data[i] > (float)NB_DENSITY_MAX ? (float)NB_DENSITY_MAX : data[i];
        lo = data[i] < lo ? data[i] : lo;
        hi = data[i] > hi ? data[i] : hi;
    }
    v->info.vmin = lo, v->info.vmax = hi;
    v->data[0] = data;
    v->brick = table;
    v->texels = texels;
    v->nlevels = 1;
    level_transform(l, bmin, bmax);
    nb_klevel_prepare(l);
    pthread_mutex_init(&v->pack_lock, NULL);
    nb_status s = build_levels(v, err);
    if (s == NB_OK)
        s = build_occupancy(v, NULL, 0, err);
    if (s != NB_OK) {
        nb_volume_destroy(v);
        return s;
    }
    v->info.bytes =
        bytes_at_most(l, bmin, bmax, (double)texels, (double)l->onb[0] * l->onb[1] * l->onb[2], 0);
    v->info.stored = (double)texels;
    *out = v;
    return NB_OK;
}

nb_status nb_grid_check_box(const double bmin[3], const double bmax[3], const char *name,
                            nb_err *err)
{
    for (int a = 0; a < 3; a++)
        if (!isfinite(bmin[a]) || !isfinite(bmax[a]) || !(bmax[a] - bmin[a] > 0) ||
            !isfinite(bmax[a] - bmin[a]))
            return nb_fail(err, NB_ERR_FORMAT,
                           "%s: the box must have bbox_min < bbox_max, finite, on every axis "
                           "(axis %c: %g .. %g)",
                           name, "xyz"[a], bmin[a], bmax[a]);
    for (int a = 0; a < 3; a++)
        if (bmin[a] < -NB_BOX_MAX || bmax[a] > NB_BOX_MAX)
            return nb_fail(err, NB_ERR_UNSUPPORTED,
                           "%s: the box reaches %g on axis %c; nimbus takes boxes within "
                           "+-%g (past it its float kernels' steps saturate)",
                           name, bmin[a] < -NB_BOX_MAX ? bmin[a] : bmax[a], "xyz"[a], NB_BOX_MAX);
    return NB_OK;
}

nb_status nb_grid_check_densities(const float *f, long long count, const int n[3], const char *name,
                                  nb_err *err)
{
    for (long long i = 0; i < count; i++)
        if (!(f[i] >= 0) || !isfinite(f[i]))
            return nb_fail(err, NB_ERR_FORMAT,
                           "%s: texel (%lld, %lld, %lld) is %g; densities "
                           "must be finite and >= 0",
                           name, i % n[0], i / n[0] % n[1], i / n[0] / n[1], (double)f[i]);
    return NB_OK;
}

nb_status nb_volume_create(int nx, int ny, int nz, nb_voxel_type type, const void *data,
                           const double bmin[3], const double bmax[3], const char *name,
                           nb_volume **out, nb_err *err)
{
    *out = NULL;
    if (!name)
        name = "volume";
    long long count;
    if (!nb_grid_count(nx, ny, nz, &count))
        return nb_fail(err, NB_ERR_ARG,
                       "%s: sizes %d x %d x %d: each must be 1..%d and the "
                       "product at most 2^31",
                       name, nx, ny, nz, NB_GRID_SIDE_MAX);
    if (type != NB_U8 && type != NB_F32)
        return nb_fail(err, NB_ERR_ARG, "%s: unknown voxel type %d", name, (int)type);
    nb_status s = nb_grid_check_box(bmin, bmax, name, err);
    if (s != NB_OK)
        return s;
    const int n[3] = { nx, ny, nz };
    if (type == NB_F32 && (s = nb_grid_check_densities(data, count, n, name, err)) != NB_OK)
        return s;
    size_t bytes = (size_t)count * nb_grid_type_size(type);
    void *copy = nb_malloc(bytes + NB_GRID_PAD);
    if (!copy)
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for %zu bytes", name, bytes);
    memcpy(copy, data, bytes);
    memset((char *)copy + bytes, 0, NB_GRID_PAD);
    return nb_volume_wrap(nx, ny, nz, type, copy, bmin, bmax, name, out, err);
}

void nb_volume_destroy(nb_volume *v)
{
    if (!v)
        return;
    for (int i = 0; i < v->nlevels; i++) {
        nb_free(v->data[i]);
        nb_free(v->occ[i]);
    }
    nb_free(v->pack);
    nb_free(v->brick);
    nb_free(v->near);
    nb_free(v->grids);
    nb_free(v->source);
    pthread_mutex_destroy(&v->pack_lock);
    nb_free(v);
}

void nb_volume_get_info(const nb_volume *v, nb_volume_info *info) { *info = v->info; }

void nb_volume_note_negatives(nb_volume *v, long long n, double lowest)
{
    v->info.negatives = n, v->info.lowest = lowest;
}

nb_status nb_volume_note_grids(nb_volume *v, const char *text)
{
    const size_t n = strlen(text) + 1;
    nb_free(v->grids);
    if (!(v->grids = nb_malloc(n)))
        return NB_ERR_NOMEM;
    memcpy(v->grids, text, n);
    return NB_OK;
}

const char *nb_volume_grids(const nb_volume *v) { return v->grids; }

nb_status nb_volume_keep_source(nb_volume *v, const void *p, size_t n)
{
    nb_free(v->source);
    v->nsource = 0;
    if (!(v->source = nb_malloc(n)))
        return NB_ERR_NOMEM;
    memcpy(v->source, p, n);
    v->nsource = n;
    return NB_OK;
}

const void *nb_volume_kept_source(const nb_volume *v, size_t *n)
{
    *n = v->nsource;
    return v->source;
}

/* A density's binary exponent into bins (the framing's histogram), if > 0. */
static void tally(long long bins[300], long long *nonzero, double d)
{
    if (d > 0) {
        int e;
        frexp(d, &e); /* d = m 2^e, 1/2 <= m < 1 */
        bins[e < -149 ? 0 : e > 129 ? 278 : e + 149]++, ++*nonzero;
    }
}

void nb_volume_framing(const nb_volume *v, nb_framing *f)
{
    const nb_volume_info *i = &v->info;
    double r2 = 0;
    for (int a = 0; a < 3; a++) {
        const double h = 0.5 * i->bbox_max[a] - 0.5 * i->bbox_min[a];
        f->target[a] = 0.5 * i->bbox_min[a] + 0.5 * i->bbox_max[a];
        if (fabs(f->target[a]) <= 1e-9 * h) /* a box meant centred (the Disney cloud's */
            f->target[a] = 0;               /* centre is 1.1e-16 off, from its texels) */
        r2 += h * h;
    }
    const double R = sqrt(r2);
    f->scale = 1;
    while (R > sqrt(6.0) * f->scale) /* boxes are within +-NB_BOX_MAX: ~100 steps at most */
        f->scale *= 2;
    while (f->scale > 0x1p-1000 && R <= sqrt(6.0) * f->scale * 0.5)
        f->scale *= 0.5;
    f->distance = fmin(2.5 * f->scale, NB_DISTANCE_MAX);
    /* a float grid's own units: the power of two 2^e that 99.9% of its
     * non-zero texels are under, by a histogram of their exponents */
    f->dense = f->density = 1;
    f->own_units = 0;
    const nb_klevel *l = &v->lv[0];
    f->density = 1 / f->scale;
    if (!l->f)
        return;
    long long bins[300] = { 0 }, nonzero = 0;
    if (!l->brick) {
        const long long count = (long long)l->n[0] * l->n[1] * l->n[2];
        for (long long t = 0; t < count; t++)
            tally(bins, &nonzero, l->f[t] * l->vscale);
    } else { /* the stored bricks' texels, each at its home (the others are 0) */
        const int B = 1 << l->oshift;
        for (int bz = 0; bz < l->onb[2]; bz++)
            for (int by = 0; by < l->onb[1]; by++)
                for (int bx = 0; bx < l->onb[0]; bx++) {
                    if (!l->brick[bx + (long)l->onb[0] * (by + (long)l->onb[1] * bz)])
                        continue;
                    int r[3][2]; /* the texels whose home (nb_klevel_texel) is this brick */
                    const int bb[3] = { bx, by, bz };
                    for (int a = 0; a < 3; a++) {
                        r[a][0] = B * bb[a];
                        r[a][1] = bb[a] == l->onb[a] - 1 ? l->n[a] : B * bb[a] + B;
                    }
                    for (int z = r[2][0]; z < r[2][1]; z++)
                        for (int y = r[1][0]; y < r[1][1]; y++)
                            for (int x = r[0][0]; x < r[0][1]; x++)
                                tally(bins, &nonzero, nb_klevel_texel(l, x, y, z) * l->vscale);
                }
    }
    long long below = 0;
    for (int b = 0; b < 279 && nonzero; b++)
        if ((below += bins[b]) >= 0.999 * (double)nonzero) {
            f->dense = ldexp(1.0, b - 149);
            break;
        }
    f->own_units = f->dense < 0.25 || f->dense > 4;
    if (f->own_units)
        f->density /= f->dense;
}

nb_status nb_volume_scale_densities(nb_volume *v, double s, nb_err *err)
{
    if (!(s > 0) || !isfinite(s) || !(v->info.vmax * s <= NB_DENSITY_MAX))
        return nb_fail(err, NB_ERR_ARG,
                       "%s: densities times %g: the scale must be > 0 and leave the densest "
                       "(%g) at most %g",
                       v->info.name, s, v->info.vmax, NB_DENSITY_MAX);
    for (int l = 0; l < v->nlevels; l++)
        v->lv[l].vscale *= s;
    v->info.vmin *= s, v->info.vmax *= s;
    v->serial = next_serial(); /* what was derived from the old densities is not this */
    return NB_OK;
}

/* h mixed with the n bytes at p, 8 at a time (a multiply-xorshift hash). */
static uint64_t mix(uint64_t h, const void *p, size_t n)
{
    const unsigned char *c = p;
    for (; n >= 8; c += 8, n -= 8) {
        uint64_t w;
        memcpy(&w, c, 8);
        h = (h ^ w) * 0x9e3779b97f4a7c15ull;
        h ^= h >> 29;
    }
    uint64_t w = 0;
    memcpy(&w, c, n);
    h = (h ^ w ^ n) * 0x9e3779b97f4a7c15ull;
    return h ^ h >> 32;
}

uint64_t nb_volume_checksum(const nb_volume *v)
{
    if (!v)
        return 0;
    const nb_klevel *l = &v->lv[0];
    const size_t count = (size_t)l->n[0] * l->n[1] * l->n[2];
    uint64_t h = mix(0x6e696d627573ull, l->n, sizeof l->n);
    h = mix(h, v->info.bbox_min, sizeof v->info.bbox_min);
    h = mix(h, v->info.bbox_max, sizeof v->info.bbox_max);
    if (!l->brick)
        return l->u8 ? mix(h, l->u8, count) : mix(h, l->f, count * sizeof(float));
    /* bricked: its table and its bricks (another checksum than its dense
     * form's) */
    h = mix(h, l->brick, sizeof *l->brick * (size_t)l->onb[0] * l->onb[1] * l->onb[2]);
    return l->u8 ? mix(h, l->u8, v->texels) : mix(h, l->f, v->texels * sizeof(float));
}

/* Level 0 kept as its occupied bricks (kernel.h's bricked layout): the
 * occupancy's bricks, each with its upper faces' texels; the empty ones
 * share brick 0, of zeros.  The texels, and so every fetch, are the same. */
nb_status nb_volume_brick(nb_volume *v, nb_err *err)
{
    nb_klevel *l = &v->lv[0];
    if (l->brick || v->pack)
        return NB_OK;
    const long B = 1 << l->oshift, e = B + 1, e3 = e * e * e;
    const long nb = (long)l->onb[0] * l->onb[1] * l->onb[2];
    long full = 0;
    for (long b = 0; b < nb; b++)
        full += l->occ[b] != 0;
    const double texels = (double)(full + 1) * (double)e3;
    if (texels > 2147483647.0 - NB_GRID_PAD)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: %ld occupied bricks: past 2^31 texels",
                       v->info.name, full);
    const size_t size = l->u8 ? 1 : sizeof(float), count = (size_t)texels;
    char *d = nb_malloc_large(count * size + NB_GRID_PAD);
    uint32_t *table = nb_malloc((size_t)nb * sizeof *table);
    if (!d || !table) {
        nb_free(d);
        nb_free(table);
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the bricks", v->info.name);
    }
    memset(d, 0, (size_t)e3 * size); /* brick 0: zeros */
    memset(d + count * size, 0, NB_GRID_PAD);
    long next = 1;
    for (int bz = 0; bz < l->onb[2]; bz++)
        for (int by = 0; by < l->onb[1]; by++)
            for (int bx = 0; bx < l->onb[0]; bx++) {
                const long b = bx + (long)l->onb[0] * (by + (long)l->onb[1] * bz);
                if (!l->occ[b]) {
                    table[b] = 0;
                    continue;
                }
                const size_t base = (size_t)(next++ * e3);
                table[b] = (uint32_t)base;
                for (long z = 0; z < e; z++)
                    for (long y = 0; y < e; y++)
                        for (long x = 0; x < e; x++) {
                            const int t[3] = { (int)(bx * B + x), (int)(by * B + y),
                                               (int)(bz * B + z) };
                            int c[3];
                            for (int a = 0; a < 3; a++)
                                c[a] = t[a] < l->n[a] ? t[a] : l->n[a] - 1;
                            const size_t i = base + (size_t)(x + e * (y + e * z));
                            const double val = nb_klevel_texel(l, c[0], c[1], c[2]);
                            if (l->u8)
                                ((uint8_t *)d)[i] = (uint8_t)val;
                            else
                                ((float *)d)[i] = (float)val;
                        }
            }
    nb_free(v->data[0]);
    v->data[0] = d;
    v->brick = table;
    v->texels = count;
    if (l->u8)
        l->u8 = (const uint8_t *)d;
    else
        l->f = (const float *)d;
    l->brick = table;
    nb_klevel_prepare(l);
    v->info.stored = (double)count;
    return NB_OK;
}

nb_status nb_volume_pack(const nb_volume *cv, const uint64_t **pack, nb_err *err)
{
    nb_volume *v = (nb_volume *)cv; /* the pack is derived: built once, under the lock */
    const nb_klevel *l = &v->lv[0];
    *pack = NULL;
    if (!l->u8 || (long long)l->n[0] * l->n[1] * l->n[2] > PACK_MAX_TEXELS)
        return NB_OK;
    pthread_mutex_lock(&v->pack_lock);
    if (!v->pack)
        v->pack = l->brick ? make_pack_bricked(l, v->texels) : make_pack(l);
    *pack = v->pack;
    pthread_mutex_unlock(&v->pack_lock);
    return *pack ? NB_OK
                 : nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the texel pack", v->info.name);
}

/* The texels within one texel (on every axis) of a non-zero one: a max
 * filter of width 3 along x, then y, then z. */
static uint8_t *make_near(const nb_klevel *l)
{
    const int nx = l->n[0], ny = l->n[1], nz = l->n[2];
    const size_t n = (size_t)nx * ny * nz;
    uint8_t *a = nb_malloc_large(n), *b = nb_malloc_large(n);
    if (!a || !b) {
        nb_free(a);
        nb_free(b);
        return NULL;
    }
    if (!l->brick) {
        for (size_t i = 0; i < n; i++)
            b[i] = l->u8 ? l->u8[i] != 0 : l->f[i] != 0.0f;
    } else {
        size_t at = 0;
        for (int z = 0; z < nz; z++)
            for (int y = 0; y < ny; y++)
                for (int x = 0; x < nx; x++)
                    b[at++] = nb_klevel_texel(l, x, y, z) != 0;
    }
    const size_t stride[3] = { 1, (size_t)nx, (size_t)nx * ny };
    for (int axis = 0; axis < 3; axis++) {
        const uint8_t *src = axis % 2 ? a : b;
        uint8_t *dst = axis % 2 ? b : a;
        const size_t st = stride[axis];
        for (int z = 0; z < nz; z++)
            for (int y = 0; y < ny; y++)
                for (int x = 0; x < nx; x++) {
                    const int t = axis == 0 ? x : axis == 1 ? y : z, end = l->n[axis] - 1;
                    const size_t i = x + stride[1] * y + stride[2] * z;
                    dst[i] = src[i] | (t > 0 ? src[i - st] : 0) | (t < end ? src[i + st] : 0);
                }
    }
    nb_free(b); /* three passes: b, a, b -> a */
    return a;
}

nb_status nb_volume_near(const nb_volume *cv, const uint8_t **near, nb_err *err)
{
    nb_volume *v = (nb_volume *)cv; /* derived: built once, under the lock */
    pthread_mutex_lock(&v->pack_lock);
    if (!v->near)
        v->near = make_near(&v->lv[0]);
    *near = v->near;
    pthread_mutex_unlock(&v->pack_lock);
    return *near ? NB_OK
                 : nb_fail(err, NB_ERR_NOMEM,
                           "%s: out of memory for the mask of texels near "
                           "density",
                           v->info.name);
}

uint64_t nb_volume_serial(const nb_volume *v) { return v->serial; }

const nb_klevel *nb_volume_levels(const nb_volume *v, int *nlevels)
{
    *nlevels = v->nlevels;
    return v->lv;
}

double nb_volume_sample(const nb_volume *v, double lod, const double p[3])
{
    return nb_sample_lod_ref(v->lv, v->nlevels, lod, p);
}

void nb_volume_level_size(const nb_volume *v, int level, int size[3])
{
    for (int a = 0; a < 3; a++)
        size[a] = level >= 0 && level < v->nlevels ? v->lv[level].n[a] : 0;
}

double nb_volume_texel(const nb_volume *v, int level, int i, int j, int k)
{
    const nb_klevel *l = &v->lv[level];
    return raw_texel(l, i, j, k) * l->vscale;
}

nb_status nb_volume_downsample(const nb_volume *v, int k, nb_volume **out, nb_err *err)
{
    *out = NULL;
    if (k < 1 || k > 64)
        return nb_fail(err, NB_ERR_ARG, "%s: a downsample of %d is not 1..64", v->info.name, k);
    const nb_klevel *l = &v->lv[0];
    int n[3];
    for (int a = 0; a < 3; a++)
        n[a] = (int)nb_downsample_n(l->n[a], k); /* over the same box (downsample.h) */
    const size_t count = (size_t)n[0] * n[1] * n[2];
    float *f = nb_malloc_large(count * sizeof *f + NB_GRID_PAD);
    if (!f)
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the downsampled grid",
                       v->info.name);
    memset((char *)f + count * sizeof *f, 0, NB_GRID_PAD);
    for (int z = 0; z < n[2]; z++)
        for (int y = 0; y < n[1]; y++)
            for (int x = 0; x < n[0]; x++) {
                long long c0[3], c1[3];
                const int t[3] = { x, y, z };
                for (int a = 0; a < 3; a++)
                    nb_downsample_cells(t[a], l->n[a], n[a], &c0[a], &c1[a]);
                double sum = 0;
                for (long long k2 = c0[2]; k2 <= c1[2]; k2++)
                    for (long long j = c0[1]; j <= c1[1]; j++) {
                        const double wzy = nb_downsample_weight(z, k2, l->n[2], n[2]) *
                                           nb_downsample_weight(y, j, l->n[1], n[1]);
                        for (long long i = c0[0]; i <= c1[0]; i++)
                            sum += wzy * nb_downsample_weight(x, i, l->n[0], n[0]) *
                                   raw_texel(l, (int)i, (int)j, (int)k2);
                    }
                f[x + (size_t)n[0] * (y + (size_t)n[1] * z)] = (float)(sum * l->vscale);
            }
    char name[160];
    snprintf(name, sizeof name, "%s", v->info.name);
    return nb_volume_wrap(n[0], n[1], n[2], NB_F32, f, v->info.bbox_min, v->info.bbox_max, name,
                          out, err);
}
