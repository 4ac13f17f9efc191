/* frame.c: the renderer: frame set-up, tiles, and the kernel table.
 *
 * DESIGN
 * - Set-up (calling thread): check the scene, fill the kernels' nb_kscene
 *   and the camera once per frame.
 * - Execution (pool workers): a task is one tile, S x S pixels in scanline
 *   order of tiles; per row of the tile, spans of up to NB_SPAN_MAX pixels
 *   get their rays and box intervals here (one Embree packet of 16, or
 *   the double slab test for the reference kernel) and go to the kernel.
 * - Counters live in each worker's own worker_stats and are summed after
 *   the frame; no atomics on the hot path.
 * - Each pixel is a function of the scene and its own coordinates only, and
 *   each is written by exactly one task: the image cannot depend on the
 *   thread count, the tile size or the order tiles are taken in.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "internal.h"
#include "pool.h"
#include "rayq.h"

_Static_assert((int)NB_LOD_MAX <= (int)NB_MAX_LEVELS, "shadow LOD range within the mip levels");

/* A worker's counters, on a cache line of its own; summed after a frame. */
typedef struct worker_stats {
    nb_kstats k;
    uint64_t rays, hits;
    char pad[64 - 2 * sizeof(uint64_t)];
} worker_stats;

struct nb_renderer {
    nb_pool *pool;
    const nb_kernel *kernel;
    nb_rayq *rayq;          /* NULL for the reference, which uses the slab test */
    int tile;
    worker_stats *ws;       /* one per worker (at least one) */
    int nws;
    nb_frame_stats last;
};

const char *const *nb_kernel_names(void)
{
    static const char *names[8];
    if (!names[0]) {
        static const char *const all[] = { "auto", "scalar", "avx2", "avx512", "reference" };
        int n = 0;
        for (unsigned i = 0; i < sizeof all / sizeof all[0]; i++) {
            const char *why = NULL;
            if (nb_kernel_find(all[i], &why) || (why && strcmp(why, "no such kernel in this build")))
                names[n++] = all[i];
        }
    }
    return names;
}

nb_status nb_renderer_create(const nb_renderer_desc *d, nb_renderer **out, nb_err *err)
{
    *out = NULL;
    int threads = d->threads;
    if (threads < 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        threads = n < 1 ? 1 : n > NB_THREADS_MAX ? NB_THREADS_MAX : (int)n;
    }
    int tile = d->tile ? d->tile : NB_TILE_DEFAULT;
    if (tile < 1 || tile > NB_TILE_MAX)
        return nb_fail(err, NB_ERR_ARG, "tile must be 1..%d (got %d)", NB_TILE_MAX, d->tile);
    const char *name = d->kernel ? d->kernel : getenv("NIMBUS_KERNEL");
    if (!name || !*name)
        name = "auto";
    const char *why = "unknown";
    const nb_kernel *k = nb_kernel_find(name, &why);
    if (!k)
        return nb_fail(err, NB_ERR_ARG, "kernel '%s': %s", name, why);
    nb_renderer *r = nb_calloc(1, sizeof *r);
    if (!r)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the renderer");
    r->kernel = k;
    r->tile = tile;
    r->nws = threads > 0 ? threads : 1;
    nb_status s = NB_OK;
    if (!(r->ws = nb_calloc((size_t)r->nws, sizeof *r->ws)))
        s = nb_fail(err, NB_ERR_NOMEM, "out of memory for the renderer");
    if (s == NB_OK && k != &nb_kernel_reference && !d->slab_intervals)
        s = nb_rayq_create(&r->rayq, err);
    if (s == NB_OK)
        s = nb_pool_create(threads, &r->pool, err);
    if (s != NB_OK) {
        nb_renderer_destroy(r);
        return s;
    }
    *out = r;
    return NB_OK;
}

void nb_renderer_destroy(nb_renderer *r)
{
    if (!r)
        return;
    nb_pool_destroy(r->pool);
    nb_rayq_destroy(r->rayq);
    nb_free(r->ws);
    nb_free(r);
}

const char *nb_renderer_kernel_name(const nb_renderer *r)
{
    return r->kernel->name;
}

int nb_renderer_threads(const nb_renderer *r)
{
    return nb_pool_threads(r->pool);
}

void nb_renderer_stats(const nb_renderer *r, nb_frame_stats *st)
{
    *st = r->last;
}

void nb_kscene_setup(const nb_scene *s, nb_kscene *ks)
{
    memset(ks, 0, sizeof *ks);
    nb_volume_info vi;
    nb_volume_get_info(s->volume, &vi);
    ks->mode = s->mode;
    ks->physical = s->composite == NB_COMPOSITE_PHYSICAL;
    ks->steps = s->steps;
    ks->light_steps = s->light_steps;
    double ln = sqrt(s->light_dir[0] * s->light_dir[0] + s->light_dir[1] * s->light_dir[1] +
                     s->light_dir[2] * s->light_dir[2]);
    for (int c = 0; c < 3; c++) {
        ks->bmin[c] = vi.bbox_min[c];
        ks->bmax[c] = vi.bbox_max[c];
        ks->sigma_a[c] = s->absorption[c];
        ks->sigma_s[c] = s->scattering[c];
        ks->sigma_t[c] = s->absorption[c] + s->scattering[c];
        ks->light_dir[c] = s->light_dir[c] / ln;
        ks->light_color[c] = s->light_color[c];
        ks->ambient[c] = s->ambient[c];
        ks->background[c] = s->background[c];
    }
    ks->chromatic = ks->sigma_t[0] != ks->sigma_t[1] || ks->sigma_t[1] != ks->sigma_t[2] ||
                    ks->sigma_s[0] != ks->sigma_s[1] || ks->sigma_s[1] != ks->sigma_s[2];
    ks->shadow_lod = s->shadow_lod;
    const nb_klevel *lv = nb_volume_levels(s->volume, &ks->nlevels);
    memcpy(ks->level, lv, (size_t)ks->nlevels * sizeof *lv);
    nb_kscene_prepare(ks);
}

typedef struct frame {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    const nb_rayq *rayq;
    worker_stats *ws;
    nb_camera cam;
    float *rgba;
    int width, height, tile, tiles_x, tiles;
    const nb_render_extras *ex;   /* NULL: no trace, cost map or progress */
    struct timespec start;
    atomic_int done;              /* tiles finished, for progress */
} frame;

static double us_since(const struct timespec *t0)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - t0->tv_sec) * 1e6 + (t.tv_nsec - t0->tv_nsec) / 1e3;
}

/* A span's rays and intervals: one Embree packet for the float kernels, the
 * double slab test for the reference (or when asked for, to measure). */
static void span_rays(const frame *f, int x, int y, nb_span *sp)
{
    for (int i = 0; i < sp->n; i++)
        nb_camera_ray_at(&f->cam, x + i, y, sp->o, sp->d[i]);
    if (f->rayq) {
        nb_rayq_intervals16(f->rayq, sp->o, sp->n, sp->d, sp->tmin, sp->tmax, sp->hit);
        /* Embree's interval is float: far from the box (tmin beyond 256
         * chords) its ends err by more than 1e-5 of the chord, so there the
         * one definition recomputes it in double. */
        for (int i = 0; i < sp->n; i++)
            if (sp->hit[i] && sp->tmin[i] > 256 * (sp->tmax[i] - sp->tmin[i]))
                sp->hit[i] = (uint8_t)nb_slab_ref(sp->o, sp->d[i], f->ks->bmin, f->ks->bmax,
                                                  &sp->tmin[i], &sp->tmax[i]);
    } else {
        for (int i = 0; i < sp->n; i++)
            sp->hit[i] = (uint8_t)nb_slab_ref(sp->o, sp->d[i], f->ks->bmin, f->ks->bmax,
                                              &sp->tmin[i], &sp->tmax[i]);
    }
}

static void render_tile(void *ctx, int task, int worker)
{
    frame *f = ctx;
    const nb_render_extras *ex = f->ex;
    worker_stats *ws = &f->ws[worker];
    const int x0 = task % f->tiles_x * f->tile, y0 = task / f->tiles_x * f->tile;
    const int x1 = x0 + f->tile < f->width ? x0 + f->tile : f->width;
    const int y1 = y0 + f->tile < f->height ? y0 + f->tile : f->height;
    double t0 = ex && ex->trace ? us_since(&f->start) : 0;
    nb_span sp;
    for (int y = y0; y < y1; y++)
        for (int x = x0; x < x1; x += NB_SPAN_MAX) {
            sp.n = x1 - x < NB_SPAN_MAX ? x1 - x : NB_SPAN_MAX;
            span_rays(f, x, y, &sp);
            for (int i = 0; i < sp.n; i++)
                ws->hits += sp.hit[i];
            ws->rays += (uint64_t)sp.n;
            size_t at = (size_t)y * f->width + x;
            ws->k.cost = ex && ex->cost ? ex->cost + at : NULL;
            f->kernel->span(f->ks, &sp, f->rgba + 4 * at, &ws->k);
        }
    if (!ex)
        return;
    if (ex->trace)
        ex->trace[task] = (nb_tile_event){ task, worker, x0, y0, x1 - x0, y1 - y0, t0,
                                           us_since(&f->start) };
    if (ex->progress)
        ex->progress(ex->progress_user, atomic_fetch_add(&f->done, 1) + 1, f->tiles);
}

int nb_render_tiles(const nb_renderer *r, const nb_scene *s)
{
    return ((s->width + r->tile - 1) / r->tile) * ((s->height + r->tile - 1) / r->tile);
}

nb_status nb_render(nb_renderer *r, const nb_scene *s, float *rgba, nb_err *err)
{
    return nb_render_ex(r, s, rgba, NULL, err);
}

nb_status nb_render_ex(nb_renderer *r, const nb_scene *s, float *rgba, const nb_render_extras *ex,
                       nb_err *err)
{
    if (!s->volume)
        return nb_fail(err, NB_ERR_ARG, "the scene has no volume");
    nb_status st = nb_scene_validate(s, err);
    if (st != NB_OK)
        return st;
    nb_kscene *ks = nb_malloc(sizeof *ks);
    if (!ks)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the frame");
    nb_kscene_setup(s, ks);
    if (r->rayq && (st = nb_rayq_set_boxes(r->rayq, 1, (const double(*)[3])ks->bmin,
                                           (const double(*)[3])ks->bmax, err)) != NB_OK) {
        nb_free(ks);
        return st;
    }
    memset(r->ws, 0, (size_t)r->nws * sizeof *r->ws);
    frame f = { .ks = ks, .kernel = r->kernel, .rayq = r->rayq, .ws = r->ws, .rgba = rgba,
                .width = s->width, .height = s->height, .tile = r->tile, .ex = ex };
    nb_camera_setup(s, &f.cam);
    f.tiles_x = (s->width + r->tile - 1) / r->tile;
    f.tiles = nb_render_tiles(r, s);
    atomic_init(&f.done, 0);
    if (ex && ex->cost)
        memset(ex->cost, 0, (size_t)s->width * s->height * sizeof *ex->cost);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    f.start = t0;
    nb_pool_run(r->pool, render_tile, &f, f.tiles);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    nb_frame_stats fs = { .ms = (t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) / 1e6 };
    for (int i = 0; i < r->nws; i++) {
        fs.view_samples += r->ws[i].k.view;
        fs.light_samples += r->ws[i].k.light;
        fs.rays += r->ws[i].rays;
        fs.hits += r->ws[i].hits;
    }
    r->last = fs;
    nb_free(ks);
    return NB_OK;
}
