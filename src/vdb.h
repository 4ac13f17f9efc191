/* vdb.h: what the VDB front (vdb.c) shares with the OpenVDB module
 * (vdb.cpp), which vdb.c loads with dlopen on the first VDB file. */
#ifndef NB_VDB_H
#define NB_VDB_H

#include <stdint.h>

#include "footprint.h"
#include "nimbus.h"
#include "nimbus_test.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Zeroed bytes after a grid (internal.h's NB_GRID_PAD: the SIMD fetch
 * reads texel pairs). */
#define NB_VDB_PAD 8

/* An active voxel's index, at most this far from 0 on each axis (2^30):
 * OpenVDB's copyToDense overflows within 4096 of 2^31. */
#define NB_VDB_INDEX_MAX 1073741824

/* What a read asks for (nb_volume_request's, checked by vdb.c). */
typedef struct nb_vdb_request {
    const char *grid;         /* NULL: "density", else the only float grid */
    double density_scale;     /* every value times this                     */
    int downsample;           /* K: the mean of K^3 voxels (1: as it is)    */
    double max_bytes;         /* refuse (NB_ERR_NOMEM, data NULL) past this  */
    unsigned light_paths;     /* nb_volume_request's                        */
    double light_dir[3];      /* nb_volume_request's                        */
    int level_set_fog;        /* a level set as a fog volume (else refused)  */
    int list;                 /* the file's grids into nb_vdb_grid.listing   */
    int bricks;               /* 1: as bricks (nimbus's occupancy bricks, each
                                 with its upper faces: kernel.h); 0: dense, or
                                 bricks where dense passes max_bytes and they
                                 do not (K = 1)                              */
    void *(*alloc)(size_t n); /* the library's allocator (nb_malloc): the
                                 grid's data and boxes come from it        */
    /* NULL, or called once the file is read, before the grid is made dense
     * (texels: its size): the reader's process (vdb_reader.c) tells its
     * parent how much longer it may take */
    void (*densifying)(void *ctx, double texels);
    void *ctx;
} nb_vdb_request;

/* What a grid came with that nimbus convert writes back to a VDB. */
#define NB_VDB_META_MAX 8192
typedef struct nb_vdb_source {
    char grid[128]; /* its name                                          */
    int half;       /* saved as 16-bit floats                            */
    int has_index;  /* lo is texel 0's voxel index (not downsampled)     */
    long long lo[3];
    int nmeta; /* bytes of meta: OpenVDB's MetaMap::writeMeta of its
                  own metadata (not what OpenVDB or nimbus writes
                  itself: nb_vdb's user_meta); 0: none; -1: past
                  NB_VDB_META_MAX, not kept                          */
    unsigned char meta[NB_VDB_META_MAX];
} nb_vdb_source;

/* What a read gives: the active bounding box, densified. */
typedef struct nb_vdb_grid {
    int n[3];                /* texels after downsampling, x fastest        */
    long long full[3];       /* the active box's voxels before              */
    long long lo[3];         /* the index of texel 0's first voxel          */
    double bmin[3], bmax[3]; /* the box, world units (the voxels' cells)  */
    float *data;             /* rq->alloc'd, n[0] n[1] n[2] values + pad; NULL
                                when refused for its size                   */
    float vmin, vmax;        /* after the scale                             */
    long long active;        /* active voxels in the file's grid            */
    int *boxes;              /* rq->alloc'd: nboxes texel boxes (lo[3], hi[3])
                                of the leaves and tiles that hold every
                                non-zero texel, or NULL (a downsampled grid,
                                a non-zero background): the occupancy map
                                comes from these                            */
    long nboxes;
    uint32_t *table;  /* rq->alloc'd, or NULL (dense): read as bricks, each
                         brick's first texel in data (0: brick 0, zeros),
                         for the nb_occ_bricks(n) of each axis          */
    long long stored; /* bricks: the floats in data                   */
    char grid[128];   /* the grid read                               */
    double tree;      /* the bytes of the grid's tree once read         */
    nb_vdb_source source;
    double voxel[3];    /* a texel's size before the downsample, world  */
    double reader_peak; /* nimbus-vdb-reader's peak resident memory (its
                           VmHWM, bytes), or 0                      */
    /* rq->list: the file's grids, a line each: name, type, class, voxel
     * size, active voxels, values, what nimbus would need */
    char listing[4096];
} nb_vdb_grid;

/* The bytes a float grid of n texels of `voxel` sizes needs at its peak
 * (footprint.h), dense or as `stored` floats in `bricks` (0: dense), read
 * from a tree of `tree` bytes (0: what the parent holds), rendered with
 * the light paths `paths` and light_dir (nb_footprint's). */
static inline double nb_vdb_bytes(const int n[3], const double voxel[3], double stored,
                                  double bricks, double tree, unsigned paths,
                                  const double *light_dir)
{
    double ext[3], side[3];
    for (int a = 0; a < 3; a++)
        ext[a] = n[a] * voxel[a], side[a] = n[a];
    const nb_footprint f = { .texels = (double)n[0] * n[1] * n[2],
                             .stored = stored,
                             .bricks = bricks,
                             .u8 = 0,
                             .tree = tree,
                             .deep = nb_deep_of(ext, side, light_dir),
                             .paths = paths };
    return nb_footprint_bytes(&f);
}

/* What nimbus-vdb-reader (vdb_reader.c) sends its parent (vdb.c). */
#define NB_VDB_RECORD_MAGIC 0x5242564e /* "NVBR" */
typedef struct nb_vdb_record {
    uint32_t magic;
    int kind;      /* 'P': about to densify texels; 'R': the result           */
    double texels; /* 'P'                                                     */
    nb_status status;
    nb_vdb_grid grid; /* its pointers: whether data, boxes and table follow  */
    int has_data, has_boxes, has_table;
    nb_err err;
} nb_vdb_record;

typedef nb_status (*nb_vdb_read_fn)(const char *path, const nb_vdb_request *rq, nb_vdb_grid *out,
                                    nb_err *err);
/* Writes a float grid of n texels over the box to tmp (messages name
 * path); zeros are the background, not stored; with what src (or NULL: a
 * grid named density at index 0) says of the grid it was read from. */
typedef nb_status (*nb_vdb_write_fn)(const char *tmp, const char *path, const nb_vdb_source *src,
                                     const int n[3], const float *data, const double bmin[3],
                                     const double bmax[3], nb_err *err);

nb_status nb_vdb_read(const char *path, const nb_vdb_request *rq, nb_vdb_grid *out, nb_err *err);
typedef nb_status (*nb_vdb_odd_fn)(const char *path, int what, nb_err *err);
typedef nb_status (*nb_vdb_box_sample_fn)(const char *path, int n, const double (*p)[3],
                                          double *out, nb_err *err);
nb_status nb_vdb_write(const char *tmp, const char *path, const nb_vdb_source *src, const int n[3],
                       const float *data, const double bmin[3], const double bmax[3], nb_err *err);

#ifdef __cplusplus
}
#endif
#endif
