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
    nb_kscene *ks;        /* kscene's value                                */
    int pack;             /* level 0 through the texel pack (the kernel reads
                             it, and $NIMBUS_NO_PACK is not set)           */
    int skip;             /* skip empty bricks ($NIMBUS_NO_SKIP is not set) */
    nb_sequence sequence; /* the progressive sequence ($NIMBUS_SEQUENCE)   */
    double jensen;        /* the passes' light gain: < 0 measured per scene
                             (nb_light_jensen_gain), else $NIMBUS_JENSEN's */
    nb_entry accum;       /* the accumulated passes: width * height * 4
                             doubles                                       */
    int accum_passes;     /* passes in accum                               */
    nb_entry light;       /* the light volume or deep map: floats          */
    nb_entry ao;          /* computed ambient occlusion: level 0's texel
                             count of floats                               */
    nb_frame_stats last;
    atomic_int cancel; /* nb_renderer_cancel                            */
};

/* Brings every cache entry up to date for a frame of s with extras ex
 * (see cache.c's THE CACHE); fs gets the bakes' times. */
nb_status nb_renderer_update(nb_renderer *r, const nb_scene *s, const nb_render_extras *ex,
                             nb_frame_stats *fs, nb_err *err);

#endif
