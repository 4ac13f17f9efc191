/* renderer.h: the renderer's state, shared by renderer.c (its creation and
 * its cache) and frame.c (a frame's tiles), and nobody else.  Read and
 * written on the calling thread between frames; during a frame the
 * workers write only their own nb_worker, and anyone may set `cancel`. */
#ifndef NB_RENDERER_H
#define NB_RENDERER_H

#include <stdatomic.h>

#include "cache.h"
#include "internal.h"
#include "pool.h"
#include "rayq.h"

typedef struct nb_history nb_history;

struct nb_renderer {
    nb_pool *pool;
    const nb_kernel *kernel;
    nb_rayq *rayq; /* NULL for kernels of exact rays (the reference),
                      which use the slab test, or when asked to     */
    int tile;
    nb_worker *workers; /* one per pool thread (at least one), 64-aligned */
    int nworkers;
    nb_cached boxes; /* rayq's box: see cache.c's THE CACHE           */
    nb_cached kscene;
    nb_kscene *ks;                      /* kscene's value                                */
    int pack;                           /* level 0 through the texel pack (the kernel reads
                                           it, and $NIMBUS_NO_PACK is not set)           */
    int skip;                           /* skip empty bricks ($NIMBUS_NO_SKIP is not set) */
    nb_sequence sequence;               /* the progressive sequence ($NIMBUS_SEQUENCE)   */
    double jensen;                      /* the passes' light gain: < 0 measured per scene
                                           (nb_light_jensen_gain), else $NIMBUS_JENSEN's */
    nb_entry accum;                     /* the accumulated passes: width * height * 4
                                           doubles                                       */
    int accum_passes;                   /* passes in accum                               */
    nb_entry light;                     /* the light volume or deep map: floats          */
    nb_entry ao;                        /* computed ambient occlusion: level 0's texel
                                           count of floats                               */
    nb_history *history;                /* temporal frames' (temporal.c), or NULL, and */
    void (*history_free)(nb_history *); /* its destructor (temporal.c
                                           is a floor above: no call back up to it)  */
    nb_frame_stats last;
    atomic_int cancel; /* nb_renderer_cancel                            */
};

/* Brings every cache entry up to date for a frame of s with extras ex
 * (see cache.c's THE CACHE), its samples passes of the progressive
 * sequence (passes = 1) or the midpoints (0); fs gets the bakes' times. */
nb_status nb_renderer_update(nb_renderer *r, const nb_scene *s, const nb_render_extras *ex,
                             int passes, nb_frame_stats *fs, nb_err *err);

/* Part of a frame (src/temporal.c's fresh pixels): the scene's pixels
 * (k i + ox, k j + oy), one of each k x k block, as an image of
 * nb_part_size(width, k, ox) x nb_part_size(height, k, oy) pixels, each
 * pass `pass` of the progressive sequence (-1: the midpoints), and in
 * depth (or NULL) each pixel's depth (kernel.h's nb_kstats.depth).  With
 * k = 1 and pass -1 the image is nb_render's with spp 1. */
typedef struct nb_part {
    int k, ox, oy, pass;
    float *rgba, *depth;
} nb_part;
static inline int nb_part_size(int n, int k, int o) { return (n - o + k - 1) / k; }
nb_status nb_render_part(nb_renderer *r, const nb_scene *s, const nb_part *part, nb_err *err);

#endif
