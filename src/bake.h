/* bake.h: the grids a renderer derives from a volume and keeps (bake.c):
 * the light volume, the deep shadow map and computed ambient occlusion.
 * Called from the renderer's calling thread at frame set-up; the bakes run
 * on the pool's workers.  They see an explicit context, not the renderer. */
#ifndef NB_BAKE_H
#define NB_BAKE_H

#include <stdatomic.h>

#include "cache.h"
#include "kernel.h"
#include "pool.h"

typedef struct nb_bake {
    nb_pool *pool;
    const nb_kernel *kernel;
    const atomic_int *cancel; /* nb_renderer_cancel: read between a bake's
                                 tasks (slices, rows); set, the bake stops,
                                 is dropped and returns NB_CANCELLED     */
    int skip;                 /* bake the light volume only near density */
} nb_bake;

/* The light's optical depths for s (a light volume or a deep shadow map,
 * rebuilt when its key changed, in `light`'s buffer), attached to ks
 * (ks->light_path, ks->light, light_xf); nothing for the march.  *ms gets
 * the build time, 0 when the kept one served. */
nb_status nb_bake_light(const nb_bake *b, const nb_scene *s, nb_kscene *ks, nb_entry *light,
                        double *ms, nb_err *err);
/* Ambient occlusion for s attached to ks: the scene's occlusion grid, or
 * the computed one (rebuilt when its key changed, in `ao`'s buffer). */
nb_status nb_bake_ao(const nb_bake *b, const nb_scene *s, nb_kscene *ks, nb_entry *ao, double *ms,
                     nb_err *err);

#endif
