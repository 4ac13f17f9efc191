/* frame.c: one frame: the tiles the renderer's workers render.
 *
 * DESIGN
 * - Set-up (calling thread): check the scene, bring the renderer's cache up
 *   to date (renderer.c), set up the camera and the box's footprint once.
 * - Execution (pool workers): a task is one tile, S x S pixels in scanline
 *   order of tiles (every tile, or the subset nb_render_extras.tiles names:
 *   another process renders the rest); per row of the tile, spans of up to
 *   NB_SPAN_MAX pixels get their rays and box intervals here (one Embree
 *   packet of 16, or the double slab test for kernels of exact rays) and go
 *   to the kernel chosen at create time (kernels/dispatch.c).
 * - Each worker writes only its own nb_worker (counters, scratch), which
 *   are summed after the frame: no atomics on the hot path.
 * - Each pixel is a function of the scene and its own coordinates only, and
 *   each is written by exactly one task: the image cannot depend on the
 *   thread count, the tile size or the order tiles are taken in.
 */
#include <math.h>
#include <stdatomic.h>
#include <string.h>

#include "nimbus_test.h"
#include "renderer.h"

/* ---- one frame ------------------------------------------------------------- */

typedef struct frame {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    const nb_rayq *rayq;
    nb_sequence sequence;
    int sk, sox, soy; /* the image's pixel (x, y) is the scene's
                         (sk x + sox, sk y + soy): nb_render_part */
    float *depth;     /* NULL, or a depth per pixel (nb_kstats)  */
    int passes;       /* per pixel in this call: 1, or spp   */
    int first_pass;   /* the sequence's index of the first   */
    double *accum;    /* NULL, or the accumulated sums       */
    int accumulated;  /* passes in accum after this frame    */
    nb_worker *workers;
    nb_camera cam;
    int rect[4]; /* the box's footprint on screen: pixels
                    x0 <= x < x1, y0 <= y < y1; the rays of
                    the others miss it (footprint())    */
    float *rgba;
    int width, height, tile;
    const nb_render_extras *ex; /* NULL: no trace, cost map or progress */
    double start_ms;            /* the frame's start, for the trace    */
    _Atomic uint64_t done;      /* tiles (or tile costs) finished      */
    const atomic_int *cancel;   /* the renderer's nb_renderer_cancel   */
    double progress_total;      /* tiles, or the sum of the tile costs */
} frame;

/* A span's rays and intervals: one Embree packet for the float kernels, the
 * double slab test for the reference (or when asked for, to measure). */
static void span_rays(const frame *f, int x, int y, nb_span *sp)
{
    for (int a = 0; a < 3; a++)
        sp->o[a] = f->cam.eye[a];
    nb_camera_span(&f->cam, x, y, sp->d);
    if (f->rayq) {
        nb_rayq_intervals16(f->rayq, sp->o, sp->n, sp->d, sp->tmin, sp->tmax, sp->hit);
        /* Embree's interval is float: far from the box (tmin beyond 256
         * chords) its ends err by more than 1e-5 of the chord, so there the
         * one definition recomputes it in double. */
        unsigned far = 0; /* (a mask first, which vectorises) */
        for (int i = 0; i < NB_SPAN_MAX; i++)
            far |= (unsigned)((sp->hit[i] != 0) & (sp->tmin[i] > 256 * (sp->tmax[i] - sp->tmin[i])))
                   << i;
        for (; far; far &= far - 1) {
            const int i = __builtin_ctz(far);
            sp->hit[i] = (uint8_t)nb_slab_ref(sp->o, sp->d[i], f->ks->bmin, f->ks->bmax,
                                              &sp->tmin[i], &sp->tmax[i]);
        }
    } else {
        for (int i = 0; i < sp->n; i++)
            sp->hit[i] = (uint8_t)nb_slab_ref(sp->o, sp->d[i], f->ks->bmin, f->ks->bmax,
                                              &sp->tmin[i], &sp->tmax[i]);
    }
}

/* The span at pixel (x, y): the midpoints (one pass), or the mean of the
 * passes, each a pass of the sequence added up in double in pass order;
 * accumulating, the one new pass joins the sums in sum (then the mean of
 * them all).  Both add the same floats in the same order, so K calls that
 * accumulate give the image of one call with spp = K, bit for bit. */
static void march_span(const frame *f, nb_worker *w, int x, int y, float *out, double *sum)
{
    nb_span *sp = &w->span;
    const int n4 = 4 * sp->n;
    if (f->passes == 1 && !sum && f->first_pass < 0) {
        for (int i = 0; i < sp->n; i++)
            sp->view[i] = sp->light[i] = 0.5f;
        f->kernel->span(f->ks, sp, out, &w->k);
        return;
    }
    if (f->passes == 1 && !sum) { /* one pass of the sequence (a temporal part's) */
        nb_pass_offsets_row(f->sequence, f->first_pass, f->sk * x + f->sox, f->sk,
                            f->sk * y + f->soy, sp->n, sp->view, sp->light);
        f->kernel->span(f->ks, sp, out, &w->k);
        for (int j = 0; j < n4; j++) /* the sums' value: (0 + v) / 1, so -0 is +0 */
            out[j] += 0.0f;
        return;
    }
    if (!sum) {
        sum = w->sum;
        memset(sum, 0, (size_t)n4 * sizeof *sum);
    }
    for (int k = f->first_pass; k < f->first_pass + f->passes; k++) {
        nb_pass_offsets_row(f->sequence, k, f->sk * x + f->sox, f->sk, f->sk * y + f->soy, sp->n,
                            sp->view, sp->light);
        f->kernel->span(f->ks, sp, w->pass, &w->k);
        w->k.depth = NULL; /* (the first pass's) */
        for (int j = 0; j < n4; j++)
            sum[j] += w->pass[j];
    }
    const int total = f->accum ? f->accumulated : f->passes;
    for (int j = 0; j < n4; j++)
        out[j] = (float)(sum[j] / total);
}

/* det(a, b, c) */
static double det3(const double a[3], const double b[3], const double c[3])
{
    return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
           a[2] * (b[0] * c[1] - b[1] * c[0]);
}

/* The pixels whose rays can meet the box: the bounding rectangle of its
 * corners' projections, a pixel wider each way; the whole image when a
 * corner is not in front of the eye (the eye in the box, or beside it).
 * A corner X projects where the ray base + u ax + v ay points at X - eye:
 * X - eye = c (base + u ax + v ay), solved by Cramer's rule. */
static void footprint(const nb_camera *cam, const double bmin[3], const double bmax[3], int w,
                      int h, int rect[4])
{
    rect[0] = rect[1] = 0, rect[2] = w, rect[3] = h;
    const double D = det3(cam->ax, cam->ay, cam->base);
    double lo[2] = { INFINITY, INFINITY }, hi[2] = { -INFINITY, -INFINITY };
    for (int k = 0; k < 8; k++) {
        double v[3], len = 0;
        for (int a = 0; a < 3; a++) {
            v[a] = (k >> a & 1 ? bmax[a] : bmin[a]) - cam->eye[a];
            len += fabs(v[a]);
        }
        const double c = det3(cam->ax, cam->ay, v) / D;
        if (!(c > 1e-6 * len)) /* behind, beside, or at the eye */
            return;
        const double uv[2] = { det3(v, cam->ay, cam->base) / D / c,
                               det3(cam->ax, v, cam->base) / D / c };
        for (int i = 0; i < 2; i++) {
            lo[i] = uv[i] < lo[i] ? uv[i] : lo[i];
            hi[i] = uv[i] > hi[i] ? uv[i] : hi[i];
        }
    }
    /* pixel x's ray is at u = x + 1/2 */
    const int size[2] = { w, h };
    for (int i = 0; i < 2; i++) {
        double a = floor(lo[i] - 0.5) - 1, b = ceil(hi[i] - 0.5) + 2;
        rect[i] = a < 0 ? 0 : a > size[i] ? size[i] : (int)a;
        rect[i + 2] = b < 0 ? 0 : b > size[i] ? size[i] : (int)b;
    }
}

static void render_tile(void *ctx, int job, int worker)
{
    frame *f = ctx;
    if (atomic_load_explicit(f->cancel, memory_order_relaxed))
        return; /* the frame is dropped: its tiles are not worth rendering */
    const nb_render_extras *ex = f->ex;
    const int task = ex && ex->tiles ? ex->tiles[job] : job;
    nb_worker *w = &f->workers[worker];
    nb_span *sp = &w->span;
    int rc[4];
    nb_tile_rect(f->width, f->height, f->tile, task, rc);
    const int x0 = rc[0], y0 = rc[1], x1 = rc[2], y1 = rc[3];
    double t0 = ex && ex->trace ? nb_clock_ms() - f->start_ms : 0;
    for (int y = y0; y < y1; y++)
        for (int x = x0; x < x1; x += NB_SPAN_MAX) {
            sp->n = x1 - x < NB_SPAN_MAX ? x1 - x : NB_SPAN_MAX;
            if (y < f->rect[1] || y >= f->rect[3] || x + sp->n <= f->rect[0] || x >= f->rect[2]) {
                memset(sp->hit, 0, sizeof sp->hit); /* off the box: no rays */
            } else {
                span_rays(f, x, y, sp);
                for (int i = 0; i < sp->n; i++)
                    w->hits += sp->hit[i];
                w->rays += (uint64_t)sp->n;
            }
            size_t at = (size_t)y * f->width + x;
            w->k.cost = ex && ex->cost ? ex->cost + at : NULL;
            w->k.depth = f->depth ? f->depth + at : NULL;
            if (w->k.cost)
                memset(w->k.cost, 0, (size_t)sp->n * sizeof *w->k.cost);
            march_span(f, w, x, y, f->rgba + 4 * at, f->accum ? f->accum + 4 * at : NULL);
        }
    if (!ex)
        return;
    if (ex->trace)
        ex->trace[task] =
            (nb_tile_event){ task,    worker,  x0,       y0,
                             x1 - x0, y1 - y0, t0 * 1e3, (nb_clock_ms() - f->start_ms) * 1e3 };
    if (ex->progress) {
        /* in whole samples (a tile's cost, at least 1), so an atomic sum */
        const uint64_t c = ex->tile_cost ? (uint64_t)ex->tile_cost[task] + 1 : 1;
        ex->progress(ex->progress_user, (double)(atomic_fetch_add(&f->done, c) + c),
                     f->progress_total);
    }
}

int nb_render_tiles(const nb_renderer *r, const nb_scene *s)
{
    return nb_tile_count(s->width, s->height, r->tile);
}

void nb_render_tile_rect(const nb_renderer *r, const nb_scene *s, int t, int rect[4])
{
    nb_tile_rect(s->width, s->height, r->tile, t, rect);
}

nb_status nb_render(nb_renderer *r, const nb_scene *s, float *rgba, nb_err *err)
{
    return nb_render_ex(r, s, rgba, NULL, err);
}

/* The frame's counters: the workers' sums. */
static void sum_workers(const nb_renderer *r, nb_frame_stats *fs)
{
    for (int i = 0; i < r->nworkers; i++) {
        const nb_worker *w = &r->workers[i];
        fs->view_samples += w->k.view;
        fs->light_samples += w->k.light;
        fs->skipped_samples += w->k.skipped;
        fs->rays += w->rays;
        fs->hits += w->hits;
    }
}

/* A subset of the tiles: each in range, none twice, not accumulated. */
static nb_status check_tiles(const nb_renderer *r, const nb_scene *s, const nb_render_extras *ex,
                             nb_err *err)
{
    const int n = nb_render_tiles(r, s);
    if (ex->accumulate)
        return nb_fail(err, NB_ERR_ARG, "a subset of the tiles cannot be accumulated");
    if (ex->ntiles < 0 || ex->ntiles > n)
        return nb_fail(err, NB_ERR_ARG, "%d tiles asked for of a frame of %d", ex->ntiles, n);
    uint8_t *seen = nb_calloc((size_t)n, 1);
    if (!seen)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the tile list");
    nb_status st = NB_OK;
    for (int i = 0; i < ex->ntiles && st == NB_OK; i++) {
        const int t = ex->tiles[i];
        if (t < 0 || t >= n)
            st = nb_fail(err, NB_ERR_ARG, "tile %d is not one of the frame's 0..%d", t, n - 1);
        else if (seen[t]++)
            st = nb_fail(err, NB_ERR_ARG, "tile %d is asked for twice", t);
    }
    nb_free(seen);
    return st;
}

/* The frame of s, or the part of it that part names (NULL: all of it,
 * the midpoints or the scene's passes, or the next pass accumulated). */
static nb_status run_frame(nb_renderer *r, const nb_scene *s, float *rgba,
                           const nb_render_extras *ex, const nb_part *part, nb_err *err)
{
    const double start = nb_clock_ms();
    if (!s->volume)
        return nb_fail(err, NB_ERR_ARG, "the scene has no volume");
    if (s->ambient_occlusion == NB_AO_GRID && !s->ao_volume)
        return nb_fail(err, NB_ERR_ARG, "ambient occlusion from a grid needs its volume");
    nb_status st = nb_scene_validate(s, err);
    const int accumulate = ex && ex->accumulate;
    if (st == NB_OK && ex && ex->tiles)
        st = check_tiles(r, s, ex, err);
    nb_frame_stats fs = { 0 };
    if (st == NB_OK)
        st =
            nb_renderer_update(r, s, ex, part ? part->pass >= 0 : nb_scene_passes(s, ex), &fs, err);
    if (st != NB_OK)
        return st;
    for (int i = 0; i < r->nworkers; i++) {
        nb_worker *w = &r->workers[i];
        w->rays = w->hits = 0;
        w->k = (nb_kstats){ .cancel = &r->cancel };
    }
    const int k = part ? part->k : 1;
    frame f = { .ks = r->ks,
                .kernel = r->kernel,
                .rayq = r->rayq,
                .sequence = r->sequence,
                .sk = k,
                .sox = part ? part->ox : 0,
                .soy = part ? part->oy : 0,
                .depth = part ? part->depth : NULL,
                .passes = accumulate || part ? 1 : s->spp,
                .first_pass = part         ? part->pass
                              : accumulate ? r->accum_passes
                              : s->spp > 1 ? 0
                                           : -1,
                .accum = accumulate ? r->accum.buf : NULL,
                .accumulated = r->accum_passes + 1,
                .workers = r->workers,
                .rgba = rgba,
                .width = part ? nb_part_size(s->width, k, part->ox) : s->width,
                .height = part ? nb_part_size(s->height, k, part->oy) : s->height,
                .tile = r->tile,
                .ex = ex,
                .start_ms = ex && ex->clock_origin_ms ? ex->clock_origin_ms : start,
                .cancel = &r->cancel };
    nb_camera_setup(s, &f.cam);
    if (k > 1) /* pixel (x, y) looks where the scene's (k x + ox, k y + oy) does */
        for (int a = 0; a < 3; a++) {
            f.cam.base[a] +=
                (f.sox + 0.5 - 0.5 * k) * f.cam.ax[a] + (f.soy + 0.5 - 0.5 * k) * f.cam.ay[a];
            f.cam.ax[a] *= k;
            f.cam.ay[a] *= k;
        }
    f.rect[0] = f.rect[1] = 0, f.rect[2] = f.width, f.rect[3] = f.height;
    if (r->skip)
        footprint(&f.cam, r->ks->bmin, r->ks->bmax, f.width, f.height, f.rect);
    atomic_init(&f.done, 0);
    const int jobs = ex && ex->tiles ? ex->ntiles : nb_tile_count(f.width, f.height, r->tile);
    f.progress_total = jobs;
    if (ex && ex->tile_cost) {
        f.progress_total = 0;
        for (int j = 0; j < jobs; j++)
            f.progress_total += (double)(uint64_t)ex->tile_cost[ex->tiles ? ex->tiles[j] : j] + 1;
    }
    nb_pool_run(r->pool, render_tile, &f, jobs);
    if (atomic_load(&r->cancel)) {
        if (accumulate) /* some of its pixels joined the sums: start again */
            nb_cached_drop(&r->accum.c);
        return nb_fail(err, NB_CANCELLED, "the frame was cancelled");
    }
    fs.passes = accumulate ? ++r->accum_passes : part ? 1 : s->spp;
    sum_workers(r, &fs);
    fs.ms = nb_clock_ms() - start;
    r->last = fs;
    return NB_OK;
}

nb_status nb_render_ex(nb_renderer *r, const nb_scene *s, float *rgba, const nb_render_extras *ex,
                       nb_err *err)
{
    return run_frame(r, s, rgba, ex, NULL, err);
}

nb_status nb_render_part(nb_renderer *r, const nb_scene *s, const nb_part *part, nb_err *err)
{
    if (part->k < 1 || part->ox < 0 || part->ox >= part->k || part->oy < 0 || part->oy >= part->k)
        return nb_fail(err, NB_ERR_ARG, "a part %d/%d,%d is not one of the blocks' pixels", part->k,
                       part->ox, part->oy);
    return run_frame(r, s, part->rgba, NULL, part, err);
}
