/* pool.h: the worker pool that takes a frame's tiles.
 *
 * The caller of nb_pool_run hands out `ntasks` task indices; every worker
 * takes the next one with one atomic add until none is left, and the call
 * returns when all are done.  One nb_pool_run at a time per pool (its
 * renderer renders one frame at a time).  Workers run with flush-to-zero and
 * denormals-are-zero set; with 0 threads the tasks run on the calling
 * thread under the same floating-point mode, so the thread count cannot
 * change a result.
 */
#ifndef NB_POOL_H
#define NB_POOL_H

#include "nimbus.h"

typedef struct nb_pool nb_pool;

/* fn(ctx, task, worker): worker is 0..threads-1 (0 for the caller). */
typedef void (*nb_pool_fn)(void *ctx, int task, int worker);

nb_status nb_pool_create(int threads, nb_pool **out, nb_err *err);
void nb_pool_run(nb_pool *p, nb_pool_fn fn, void *ctx, int ntasks);
void nb_pool_destroy(nb_pool *p); /* accepts NULL; joins the workers */
int nb_pool_threads(const nb_pool *p);

#endif
