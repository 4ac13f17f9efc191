/* nimbus_test.h: hooks for the test suite; not for applications. */
#ifndef NIMBUS_TEST_H
#define NIMBUS_TEST_H

#include <stddef.h>

#include "nimbus.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Makes the n-th library allocation from now fail (n >= 1); 0: off. */
void nb_alloc_fail_at(long n);

/* Makes the n-th output begun from now fail (n >= 1; 0: off): its writes
 * go to /dev/full (ENOSPC, as on a full disk; the writers get it as
 * /proc/self/fd/N), or, with at_sync, its sync reports EIO after the
 * writes succeeded. */
void nb_output_fail_at(int n, int at_sync);

/* Files OpenVDB writes that nimbus must refuse or pick from, for the
 * tests (the only C++ stays in vdb.cpp): NB_ERR_UNSUPPORTED without
 * OpenVDB. */
enum {
    NB_VDB_ODD_NO_FLOAT,          /* only an int grid                          */
    NB_VDB_ODD_EMPTY,             /* a float grid with no active voxel         */
    NB_VDB_ODD_ROTATED,           /* a rotated transform                       */
    NB_VDB_ODD_NAN,               /* 4^3 voxels of NaN                         */
    NB_VDB_ODD_NEGATIVE,          /* of -0.5                                   */
    NB_VDB_ODD_INF,               /* of +inf                                   */
    NB_VDB_ODD_TWO_FLOATS,        /* smoke and heat, no density                */
    NB_VDB_ODD_NAMED,             /* an int grid and a float grid named smoke  */
    NB_VDB_ODD_HUGE_BOX,          /* voxels 1e306 wide at index 1000: no finite box */
    NB_VDB_ODD_FAR_APART,         /* two active voxels, at 0 and 2^30          */
    NB_VDB_ODD_TWO_DENSITIES,     /* two float grids named density: 0.25, 0.75 */
    NB_VDB_ODD_AT_EDGE,           /* one active voxel at 2147483000            */
    NB_VDB_ODD_PAST_BOX_MAX,      /* 4^3 voxels 1e30 wide: past NB_BOX_MAX     */
    NB_VDB_ODD_LEVEL_SET,         /* a sphere's level set, radius 1, voxels 0.1 */
    NB_VDB_ODD_DOUBLE,            /* a double grid density: 4^3 voxels of 0.5  */
    NB_VDB_ODD_HALF,              /* a float grid saved as half: 4^3 of 0.5    */
    NB_VDB_ODD_BIG_EXTRAS,        /* density, 8^3 of 0.5, then three float grids of
                                     160^3 voxels of noise (io::File: offsets)   */
    NB_VDB_ODD_BIG_EXTRAS_STREAM, /* the same written by io::Stream: no offsets */
    NB_VDB_ODD_BIG_DENSITY,       /* density: 160^3 voxels of noise            */
    NB_VDB_ODD_INSTANCE,          /* smoke, 4^3 of 0.5, and density sharing its
                                     tree (written as an instance of it)       */
    NB_VDB_ODD_OFF_ORIGIN,        /* density: 12^3 voxels of noise at index
                                     (5, -3, 7), voxels 0.25 wide, translated
                                     by (1, 2, -0.5)                           */
    NB_VDB_ODD_PLUME,             /* a Houdini-like smoke: a plume 40 x 90 x 40
                                     voxels 0.48 wide at index (200, 10, -60),
                                     densities to 2 saved as half, small negatives
                                     at its fringe; temperature and vel beside */
    NB_VDB_ODD_PYRO,              /* a small sim in its own units: a ball of 48^3
                                     voxels 0.004 wide at (0.3, 1.2, 0.1),
                                     densities to 80                           */
    NB_VDB_ODD_SPARSE,            /* two noisy balls of radius 12 voxels, at 0
                                     and (130, 90, 140): a box mostly empty    */
    NB_VDB_ODD_SPARSE_HUGE,       /* three such balls, radius 24, at 0, (1500,
                                     40, 700) and (800, 1900, 1200): a box of
                                     3.7 G texels, 39 GB dense in nimbus       */
    NB_VDB_ODD_KEEPSAKE           /* OFF_ORIGIN's grid named smoke, saved as
                                     half, with metadata: creator "Houdini
                                     20.0.547", frame 42, units "meters", wind
                                     (1.5, 0, -2)                              */
};
nb_status nb_vdb_write_odd(const char *path, int what, nb_err *err);
/* The peak resident memory (VmHWM, bytes) of the last VDB reader's process,
 * read or refused; 0 before any. */
double nb_vdb_reader_peak(void);

/* OpenVDB's own trilinear sample (tools::BoxSampler, world space) of the
 * file's first float grid at n world points: the truth for nimbus's edges. */
nb_status nb_vdb_box_sample(const char *path, int n, const double (*p)[3], double *out,
                            nb_err *err);

/* How often a renderer has made each of its cache entries (src/cache.c,
 * THE CACHE). */
typedef struct nb_cache_counts {
    unsigned boxes, kscene, light;
} nb_cache_counts;
void nb_renderer_cache_counts(const nb_renderer *r, nb_cache_counts *c);

/* Worker i of a renderer (NULL past the last) and the size of one. */
const void *nb_renderer_worker_at(const nb_renderer *r, int i, size_t *size);

/* 1: temporal frames write every history when they make it (0, the
 * default: a history made by the fill alone when a frame reads it,
 * src/temporal.c's IMAGE_PENDING).  For all renderers. */
void nb_temporal_history_at_once(int on);

/* nb_image_write through OpenImageIO whatever the format: the same pixels
 * as the direct PNG and EXR writers give. */
nb_status nb_image_write_oiio(const char *path, int width, int height, const float *rgba,
                              nb_err *err);

#ifdef __cplusplus
}
#endif

#endif
