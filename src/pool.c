/* pool.c: a pthread worker pool in the shape of llvmpipe's rasterizer.
 *
 * DESIGN
 * - Workers sleep on `wake` until `generation` changes or `quit` is set.
 * - nb_pool_run publishes (fn, ctx, ntasks), zeroes `next`, sets `busy` to
 *   the worker count, bumps `generation` and broadcasts; then it waits on
 *   `done` until `busy` is 0.
 * - A worker takes tasks with atomic_fetch_add(&next) until the index runs
 *   past ntasks, then decrements `busy` under the lock; the last one
 *   signals `done`.  Every worker checks in once per generation, so no
 *   worker can still be reading the job when nb_pool_run returns.
 * - The job fields are written only while every worker is idle (busy == 0)
 *   and read only after a worker has seen the new generation under the
 *   lock: the mutex orders them.
 */
#define _GNU_SOURCE
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <string.h>
#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#endif

#include "internal.h"
#include "pool.h"

struct nb_pool {
    int threads;
    pthread_t *tids;
    pthread_mutex_t lock;
    pthread_cond_t wake, done;
    unsigned long generation;
    int busy, quit;
    nb_pool_fn fn;
    void *ctx;
    int ntasks;
    atomic_int next;
};

typedef struct worker_arg {
    nb_pool *pool;
    int index;
} worker_arg;

/* Flush-to-zero and denormals-are-zero: returns the previous mode. */
static unsigned fp_mode_enter(void)
{
#if defined(__x86_64__) || defined(__i386__)
    unsigned old = _mm_getcsr();
    _mm_setcsr(old | 0x8040);
    return old;
#else
    return 0;
#endif
}

static void fp_mode_leave(unsigned old)
{
#if defined(__x86_64__) || defined(__i386__)
    _mm_setcsr(old);
#else
    (void)old;
#endif
}

static void take_tasks(nb_pool *p, nb_pool_fn fn, void *ctx, int ntasks, int worker)
{
    for (;;) {
        int t = atomic_fetch_add_explicit(&p->next, 1, memory_order_relaxed);
        if (t >= ntasks)
            break;
        fn(ctx, t, worker);
    }
}

static void *worker_main(void *argp)
{
    worker_arg a = *(worker_arg *)argp;
    nb_pool *p = a.pool;
    nb_free(argp);
    char name[16];
    snprintf(name, sizeof name, "nb-worker-%d", a.index);
    pthread_setname_np(pthread_self(), name);
    fp_mode_enter();
    unsigned long seen = 0;
    pthread_mutex_lock(&p->lock);
    for (;;) {
        while (p->generation == seen && !p->quit)
            pthread_cond_wait(&p->wake, &p->lock);
        if (p->quit)
            break;
        seen = p->generation;
        nb_pool_fn fn = p->fn;
        void *ctx = p->ctx;
        int ntasks = p->ntasks;
        pthread_mutex_unlock(&p->lock);
        take_tasks(p, fn, ctx, ntasks, a.index);
        pthread_mutex_lock(&p->lock);
        if (--p->busy == 0)
            pthread_cond_signal(&p->done);
    }
    pthread_mutex_unlock(&p->lock);
    return NULL;
}

nb_status nb_pool_create(int threads, nb_pool **out, nb_err *err)
{
    *out = NULL;
    if (threads < 0 || threads > NB_THREADS_MAX)
        return nb_fail(err, NB_ERR_ARG, "threads must be 0..%d (got %d)", NB_THREADS_MAX, threads);
    nb_pool *p = nb_calloc(1, sizeof *p);
    if (!p)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the worker pool");
    pthread_mutex_init(&p->lock, NULL);
    pthread_cond_init(&p->wake, NULL);
    pthread_cond_init(&p->done, NULL);
    if (threads > 0 && !(p->tids = nb_calloc((size_t)threads, sizeof *p->tids)))
        goto nomem;
    for (; p->threads < threads; p->threads++) {
        worker_arg *a = nb_malloc(sizeof *a);
        if (!a)
            goto nomem;
        a->pool = p;
        a->index = p->threads;
        int e = pthread_create(&p->tids[p->threads], NULL, worker_main, a);
        if (e) {
            nb_free(a);
            nb_pool_destroy(p);
            return nb_fail(err, NB_ERR_NOMEM, "cannot start worker thread %d: %s", p->threads,
                           strerror(e));
        }
    }
    *out = p;
    return NB_OK;
nomem:
    nb_pool_destroy(p);
    return nb_fail(err, NB_ERR_NOMEM, "out of memory for the worker pool");
}

void nb_pool_run(nb_pool *p, nb_pool_fn fn, void *ctx, int ntasks)
{
    atomic_store(&p->next, 0);
    if (p->threads == 0) {
        unsigned old = fp_mode_enter();
        take_tasks(p, fn, ctx, ntasks, 0);
        fp_mode_leave(old);
        return;
    }
    pthread_mutex_lock(&p->lock);
    p->fn = fn;
    p->ctx = ctx;
    p->ntasks = ntasks;
    p->busy = p->threads;
    p->generation++;
    pthread_cond_broadcast(&p->wake);
    while (p->busy > 0)
        pthread_cond_wait(&p->done, &p->lock);
    pthread_mutex_unlock(&p->lock);
}

void nb_pool_destroy(nb_pool *p)
{
    if (!p)
        return;
    pthread_mutex_lock(&p->lock);
    p->quit = 1;
    pthread_cond_broadcast(&p->wake);
    pthread_mutex_unlock(&p->lock);
    for (int i = 0; i < p->threads; i++)
        pthread_join(p->tids[i], NULL);
    pthread_cond_destroy(&p->wake);
    pthread_cond_destroy(&p->done);
    pthread_mutex_destroy(&p->lock);
    nb_free(p->tids);
    nb_free(p);
}

int nb_pool_threads(const nb_pool *p) { return p->threads; }
