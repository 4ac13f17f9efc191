/* internal.h: what the library's modules share and nobody else sees. */
#ifndef NB_INTERNAL_H
#define NB_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "kernel.h"
#include "nimbus.h"

/* Formats a message into err (when not NULL) and returns s. */
nb_status nb_fail(nb_err *err, nb_status s, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* nb_volume_wrap, level 0's occupancy marked from `boxes` (nboxes of
 * lo[3], hi[3] texel boxes that hold every non-zero texel: a VDB's leaves
 * and tiles) instead of from the texels. */
/* What a VDB's reader read as 0 (nb_volume_info.negatives). */
void nb_volume_note_negatives(nb_volume *v, long long n, double lowest);
/* Keeps a copy of a VDB's grid listing (nb_volume_grids). */
nb_status nb_volume_note_grids(nb_volume *v, const char *text);
/* Keeps a copy of what the file said of its grid, n bytes the reader's
 * (vdb.c: nb_vdb_source, which nimbus convert writes back), and gives it
 * (NULL, *n 0: none). */
nb_status nb_volume_keep_source(nb_volume *v, const void *p, size_t n);
const void *nb_volume_kept_source(const nb_volume *v, size_t *n);
/* Level 0 kept as its occupied bricks (kernel.h's bricked layout;
 * nb_volume_request.bricks), before any renderer has used the volume: the
 * same texels, another layout. */
nb_status nb_volume_brick(nb_volume *v, nb_err *err);
/* A volume of n texels from its bricks (kernel.h's bricked layout): data,
 * `texels` floats (brick 0 of zeros first), and the brick table; both
 * nb_malloc'd, owned by the volume (freed on failure too). */
nb_status nb_volume_wrap_bricked(const int n[3], float *data, size_t texels, uint32_t *table,
                                 const double bmin[3], const double bmax[3], const char *name,
                                 nb_volume **out, nb_err *err);

nb_status nb_volume_wrap_boxes(int nx, int ny, int nz, nb_voxel_type type, void *data,
                               const double bmin[3], const double bmax[3], const char *name,
                               const int *boxes, long nboxes, nb_volume **out, nb_err *err);

/* The readers and writers readers.c's table chooses from (nrrd.c, vdb.c);
 * a reader takes a file whose first bytes `head` (n of them) it knows. */
int nb_nrrd_sniff(const char *head, size_t n);
int nb_vdb_sniff(const char *head, size_t n);
nb_status nb_vdb_load(const char *path, const nb_volume_request *rq, nb_volume **out, nb_err *err);
nb_status nb_vdb_save(const nb_volume *v, const char *path, nb_err *err);
nb_status nb_nrrd_save(const nb_volume *v, const char *path, nb_voxel_type type, nb_err *err);
/* Half the machine's memory: the default limit of a VDB grid. */
double nb_memory_default(void);

/* A module of nimbus's, dlopened: `file` beside the running executable,
 * else the path the build put it at (`built`); fns[i] gets the function
 * names[i] (i < n), NULL where it has none.  0, or -1 with the reason in
 * why when the module cannot be loaded or lacks one of the first `needed`
 * names.  (Calling thread; the callers hold a pthread_once.) */
typedef void (*nb_module_fn)(void);
int nb_module_load(const char *file, const char *built, const char *const *names, nb_module_fn *fns,
                   int n, int needed, char *why, size_t cap);

/* Opens a regular file for reading, never blocking: a directory, a FIFO
 * or a device is refused (a FIFO with no writer would hang open()).  NULL
 * with the reason in *why (strerror's, or "is a directory", ...) and in
 * errno (EISDIR or EINVAL for those). */
FILE *nb_open_read(const char *path, const char **why);
/* Whether the file of st (its device and inode) was opened by
 * nb_open_read in this process: an input, which no output may replace. */
struct stat;
int nb_is_input(const struct stat *st);

/* v / |v| into out, computed without overflow or underflow; 0 when v is
 * zero or not finite. */
int nb_unit(const double v[3], double out[3]);

/* Every allocation of the library goes through these (alloc.c), so that a
 * test can make the Nth one fail. */
void *nb_malloc(size_t n);
void *nb_calloc(size_t count, size_t n);
void nb_free(void *p);
/* For grids: from 8 MiB on, 2 MiB-aligned with a hint for huge pages
 * (a 512 MiB texel pack took 0.9 s of page faults in 4 KiB pages). */
void *nb_malloc_large(size_t n);

/* ---- grids (volume.c), for the readers ---- */

/* Zeroed bytes after an 8-bit grid: the SIMD fetch reads texel pairs. */
enum { NB_GRID_PAD = 8 };

/* The texel count of an nx x ny x nz grid within the limits (nimbus.h), or
 * 0 when a size is out of them. */
int nb_grid_count(int nx, int ny, int nz, long long *count);
size_t nb_grid_type_size(nb_voxel_type t);
/* bmin < bmax on every axis, finite, with a finite extent. */
nb_status nb_grid_check_box(const double bmin[3], const double bmax[3], const char *name,
                            nb_err *err);
/* Float texels must be densities: finite and not negative. */
nb_status nb_grid_check_densities(const float *f, long long count, const int n[3], const char *name,
                                  nb_err *err);
/* Makes a volume of level-0 texels `data` (nb_malloc'd, NB_GRID_PAD zero
 * bytes past the end): the pack and the mip pyramid.  Takes ownership of
 * data on success and on failure. */
nb_status nb_volume_wrap(int nx, int ny, int nz, nb_voxel_type type, void *data,
                         const double bmin[3], const double bmax[3], const char *name,
                         nb_volume **out, nb_err *err);

/* The volume's mip levels in the kernels' form (volume.c). */
const nb_klevel *nb_volume_levels(const nb_volume *v, int *nlevels);

/* A volume's serial number: unique among the volumes of this process, so
 * a cache keyed on it cannot mistake a new volume at a freed one's address
 * for the old one (volume.c). */
uint64_t nb_volume_serial(const nb_volume *v);

/* Level 0's 8-byte neighbourhood pack, built on the first call (any
 * thread); *pack is NULL for float grids and grids past the pack's limit. */
nb_status nb_volume_pack(const nb_volume *v, const uint64_t **pack, nb_err *err);

/* Level 0's texels within one texel (each axis) of a non-zero one, a byte
 * each, built on the first call: the texels a trilinear fetch of non-zero
 * density can read (light volumes need depths there only). */
nb_status nb_volume_near(const nb_volume *v, const uint8_t **near, nb_err *err);

/* The kernels' view of a checked scene (renderer.c); with_pack: level 0
 * carries the volume's pack (nb_volume_pack) when it has one. */
nb_status nb_kscene_setup(const nb_scene *s, nb_kscene *ks, int with_pack, nb_err *err);
/* Whether frames of s with these extras average passes (the step integral
 * of nb_kscene follows it). */
int nb_scene_passes(const nb_scene *s, const nb_render_extras *ex);

/* ---- frames (frame.c) and their estimate (estimate.c) ---- */

/* A width x height frame cut into tile x tile squares, numbered in scanline
 * order of tiles: how many, and tile t's pixels rect[0] <= x < rect[2],
 * rect[1] <= y < rect[3]. */
static inline int nb_tile_count(int width, int height, int tile)
{
    return ((width + tile - 1) / tile) * ((height + tile - 1) / tile);
}
static inline void nb_tile_rect(int width, int height, int tile, int t, int rect[4])
{
    const int tx = (width + tile - 1) / tile;
    rect[0] = t % tx * tile, rect[1] = t / tx * tile;
    rect[2] = rect[0] + tile < width ? rect[0] + tile : width;
    rect[3] = rect[1] + tile < height ? rect[1] + tile : height;
}

/* nb_render_estimate for tiles of edge `tile`, `threads` workers of `rate`
 * samples a second each. */
nb_status nb_estimate_frame(const nb_scene *s, int tile, int threads, double rate, float *tile_cost,
                            nb_estimate *e, nb_err *err);

/* A worker's own state, on cache lines of its own (no false sharing):
 * written during a frame only by the thread that runs worker `index`'s
 * tasks, read by the renderer between frames. */
typedef struct nb_worker {
    _Alignas(64) int index;      /* 0..workers-1                                   */
    uint64_t rays, hits;         /* camera rays, and those that hit the box        */
    nb_kstats k;                 /* samples taken; k.cost points into a cost map   */
    nb_span span;                /* scratch: the span being marched                */
    float pass[NB_SPAN_MAX * 4]; /* scratch: one pass of the span            */
    double sum[NB_SPAN_MAX * 4]; /* scratch: the span's passes, added up     */
} nb_worker;
_Static_assert(sizeof(nb_worker) % 64 == 0, "workers start on cache lines of their own");

/* ---- the progressive sequence (passes.c) ---- */

typedef enum nb_sequence {
    NB_SEQ_ANTITHETIC,
    NB_SEQ_HALTON,
    NB_SEQ_GOLDEN,
    NB_SEQ_RANDOM,
    NB_SEQ_UNKNOWN
} nb_sequence;

/* $NIMBUS_SEQUENCE (halton, the default; antithetic, golden, random). */
nb_sequence nb_sequence_from_env(void);

/* Where pass k (k >= 0, of a run of more than one) of pixel (x, y) samples
 * within a view step and a light step, each in [0, 1]. */
void nb_pass_offsets(nb_sequence seq, int k, int x, int y, float *view, float *light);
/* The same for the n pixels (x + i stride, y), the pass's part of the
 * sum found once: the same values. */
void nb_pass_offsets_row(nb_sequence seq, int k, int x, int stride, int y, int n, float *view,
                         float *light);

/* The gain of the passes' second light correction for scene ks (its
 * kernel.h light_jensen), 0..1, measured from the volume along the light
 * (passes.c).  The renderer uses $NIMBUS_JENSEN's instead when it is set. */
double nb_light_jensen_gain(const nb_kscene *ks);

/* 64-byte-aligned allocation (count * n bytes, zeroed), freed with nb_free. */
void *nb_calloc64(size_t count, size_t n);

/* The camera of a frame, set up once (scene.c): nb_camera_ray is
 * nb_camera_setup followed by nb_camera_ray_at. */
typedef struct nb_camera {
    double eye[3];  /* camera position, world units                      */
    double base[3]; /* world direction through the image's corner (0, 0) */
    double ax[3];   /* its change per pixel to the right                 */
    double ay[3];   /* and per pixel down                                */
} nb_camera;
void nb_camera_setup(const nb_scene *s, nb_camera *cam);
void nb_camera_ray_at(const nb_camera *cam, double px, double py, double o[3], double d[3]);
/* Per-pixel loops that vectorise: built for AVX-512, AVX2 and the base
 * x86-64, the best the CPU runs picked at load (GCC's target_clones).  Their
 * arithmetic is IEEE adds, multiplies, divisions, square roots and
 * comparisons (no contraction into FMA in ISO C), so every clone gives the
 * same bits. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) &&                             \
    !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
/* (not under the sanitizers: ThreadSanitizer's runtime is not up yet when
 * the clones' resolvers run, and the process dies at start) */
#define NB_VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define NB_VECTOR_CLONES
#endif

/* The directions of the NB_SPAN_MAX pixels (x + i, y): nb_camera_ray_at's,
 * bit for bit (a span's rays, and finite values past its end). */
void nb_camera_span(const nb_camera *cam, int x, int y, double (*d)[3]);

#endif
