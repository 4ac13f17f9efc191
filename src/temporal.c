/* temporal.c: frames that reuse earlier ones (nb_render_temporal).
 *
 * DESIGN
 * - The renderer keeps a history: the last image at full size, per pixel
 *   the fresh samples its value holds (a count) and the depth its light
 *   comes from (the kernels' nb_kstats.depth), and the scene that made it.
 * - A frame of a moving camera renders one pixel of each K x K block fresh
 *   (nb_render_part: the block's pixels in turn, K^2 frames a round, each
 *   round the next pass of the progressive sequence), then resolves every
 *   pixel on the pool (resolve.c's resolve_pixel): its point at the depth of the
 *   nearest fresh sample is projected into the history's camera and the
 *   history read there (Catmull-Rom); it is dropped where that point is off
 *   the history's image, where its depth disagrees with the history's, and
 *   off the box.  The pixel takes the fresh samples' low frequencies (their
 *   bilinear mean) and the history's detail; both are clipped to the range
 *   of the 3 x 3 fresh samples around it, so a silhouette that moved
 *   leaves no ghost.
 * - The history weighs less as the box's parallax between the two cameras
 *   grows (parallax: one depth a pixel reprojects a thick cloud only that
 *   well), nothing from parallax_px on; then the resolve is the fill alone
 *   (fill_rows).  Where it holds, the fresh samples weigh 1 / (n + 1), n
 *   the history's count, at most `history` (`light_history` while the
 *   light moves).
 * - A frame that reads no history writes none either: its fill goes to
 *   the caller's images only, and the next history (IMAGE_PENDING) is
 *   written from the same fresh samples by the first frame that reads it
 *   (write_pending), before its own part is rendered over them.
 * - K is the smallest whose measured cost (the last frames' full-frame
 *   cost / K^2, the resolve and a light rebuild) holds the budget, at most
 *   what keeps the error under the practice's single pass at this parallax
 *   and this many pixels a texel
 *   (choose_block; docs/measurements.md, "Temporal frames").
 * - A frame with nothing to reuse (the first, or another scene) is whole.
 * - A still camera (the same scene twice) converges as the accumulation
 *   does: the midpoint frame, then 2, 3, ... passes: after K still calls
 *   the image is nb_render's with spp = K, bit for bit.
 * - Each pixel is a function of the scene, the history and its own
 *   coordinates: no thread count or tile size changes a byte.
 */
#include <math.h>
#include <string.h>

#include "nimbus_test.h"
#include "renderer.h"
#include "resolve.h"

/* A fill's part (resolve's fields of the same names), kept so that a
 * history made by fill_rows alone is written only when a frame reads it:
 * during a fast turn none does, and its 22 bytes a pixel are not written. */
typedef struct fill_of {
    int k, ox, oy, fw, fh, rect[4];
    float bg[3];
} fill_of;

enum {
    IMAGE_OK,      /* the image, its depths and counts                       */
    IMAGE_PENDING, /* not written: the fill of the fresh samples (H->pending)
                      still in fresh, lo and hi                              */
    IMAGE_NONE     /* neither: a frame that reads no history comes next      */
};

struct nb_history {
    int w, h;           /* the image's size (0: nothing yet)              */
    float *rgba[2];     /* the image, and the next one                    */
    float *depth[2];    /* a depth per pixel, -1: none (kernel.h)         */
    uint16_t *count[2]; /* fresh samples the pixel's value holds          */
    int cur;            /* which of the two is the history                */
    nb_scene scene;     /* what made it (spp 1)                           */
    nb_camera cam;
    int valid;
    unsigned frame;                       /* temporal frames since the history started        */
    int still;                            /* calls of this very scene since it stopped        */
    float *fresh, *fdepth, *lo, *hi, *hf; /* the part's: resolve's fields */
    size_t fresh_px;                      /* room in them, pixels         */
    float *rows;                          /* scratch: 2 rows a worker        */
    int image;                            /* what rgba[cur] holds: IMAGE_*   */
    fill_of pending;                      /* IMAGE_PENDING: its fill         */
    double full_ms;                       /* measured: a whole frame's render, and the resolve */
    double resolve_ms;
    double light_ms; /* the last light rebuild                            */
};

static void history_free(nb_history *h)
{
    for (int i = 0; i < 2; i++) {
        nb_free(h->rgba[i]);
        nb_free(h->depth[i]);
        nb_free(h->count[i]);
    }
    nb_free(h->fresh);
    nb_free(h->fdepth);
    nb_free(h->lo);
    nb_free(h->hi);
    nb_free(h->hf);
    nb_free(h->rows);
    nb_free(h);
}

/* Room for a w x h history (what it held is dropped when the size changes). */
static nb_status history_room(nb_renderer *r, int w, int h, nb_err *err)
{
    if (r->history && r->history->w == w && r->history->h == h)
        return NB_OK;
    if (!r->history && !(r->history = nb_calloc(1, sizeof *r->history)))
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the frames' history");
    r->history_free = history_free;
    nb_history *H = r->history;
    const size_t n = (size_t)w * h;
    for (int i = 0; i < 2; i++) {
        nb_free(H->rgba[i]);
        nb_free(H->depth[i]);
        nb_free(H->count[i]);
        H->rgba[i] = nb_malloc(n * 4 * sizeof(float));
        H->depth[i] = nb_malloc(n * sizeof(float));
        H->count[i] = nb_malloc(n * sizeof(uint16_t));
    }
    H->valid = 0;
    H->w = H->h = 0;
    nb_free(H->rows);
    H->rows = nb_malloc((size_t)r->nworkers * 2 * 4 * w * sizeof(float));
    for (int i = 0; i < 2; i++)
        if (!H->rgba[i] || !H->depth[i] || !H->count[i] || !H->rows)
            return nb_fail(err, NB_ERR_NOMEM, "out of memory for the frames' history (%dx%d)", w,
                           h);
    H->w = w, H->h = h;
    return NB_OK;
}

static nb_status fresh_room(nb_history *H, size_t px, nb_err *err)
{
    if (px <= H->fresh_px)
        return NB_OK;
    float **b[5] = { &H->fresh, &H->fdepth, &H->lo, &H->hi, &H->hf };
    const size_t per[5] = { 4, 1, 4, 4, 4 };
    H->fresh_px = 0;
    for (int i = 0; i < 5; i++) {
        nb_free(*b[i]);
        *b[i] = nb_malloc(px * per[i] * sizeof(float));
    }
    for (int i = 0; i < 5; i++)
        if (!*b[i])
            return nb_fail(err, NB_ERR_NOMEM, "out of memory for a frame's fresh pixels");
    H->fresh_px = px;
    return NB_OK;
}

/* The scenes differ in the camera or the light only. */
static int same_but_view(const nb_scene *a, const nb_scene *b)
{
    nb_scene c = *b;
    c.yaw = a->yaw, c.pitch = a->pitch, c.distance = a->distance;
    memcpy(c.light_dir, a->light_dir, sizeof c.light_dir);
    return nb_scene_equal(a, &c);
}

/* Frame f of a round of K^2 visits block pixel (ox, oy): a step through
 * the K^2 positions coprime to their count, near K^2 / golden ratio, so
 * that consecutive frames' pixels lie apart. */
static void block_pixel(int k, unsigned f, int *ox, int *oy)
{
    const unsigned n = (unsigned)(k * k);
    unsigned step = (unsigned)(n * 0.618 + 0.5);
    for (;; step++) {
        unsigned a = step, b = n;
        while (b)
            a %= b, a ^= b, b ^= a, a ^= b; /* gcd(step, n) in a */
        if (a == 1 || n == 1)
            break;
    }
    const unsigned p = (f % n) * step % n;
    *ox = (int)(p % (unsigned)k), *oy = (int)(p / (unsigned)k);
}

/* ---- the resolve's set-up (resolve.c does the rest) ----------------------------- */

static void cross(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void projector_of(const nb_camera *cam, projector *p)
{
    double c[3], u[3], v[3];
    cross(cam->ax, cam->ay, c);
    cross(cam->ay, cam->base, u);
    cross(cam->base, cam->ax, v);
    const double D = c[0] * cam->base[0] + c[1] * cam->base[1] + c[2] * cam->base[2];
    for (int a = 0; a < 3; a++) {
        p->eye[a] = (float)cam->eye[a];
        p->nc[a] = (float)(c[a] / D), p->nu[a] = (float)(u[a] / D), p->nv[a] = (float)(v[a] / D);
    }
}

/* The still image's copies out, and its counts (rows of BAND). */
typedef struct still_out {
    const float *img;
    uint16_t *count;
    int w, h, passes;
    float *rgba;
    uint8_t *bgra8;
} still_out;

static void copy_rows(void *ctx, int job, int worker)
{
    still_out *S = ctx;
    const size_t a = (size_t)job * BAND * S->w;
    size_t b = (size_t)(job + 1) * BAND * S->w;
    b = b < (size_t)S->w * S->h ? b : (size_t)S->w * S->h;
    for (size_t i = a; i < b; i++)
        S->count[i] = (uint16_t)(S->passes < 65535 ? S->passes : 65535);
    if (S->rgba)
        memcpy(S->rgba + 4 * a, S->img + 4 * a, 4 * (b - a) * sizeof *S->rgba);
    if (S->bgra8)
        nb_to_bgra(S->img + 4 * a, S->bgra8 + 4 * a, (int)(b - a));
}

static int bands(int h) { return (h + BAND - 1) / BAND; }

/* Where the camera c puts world point p: pixel coordinates uv; 0 behind it. */
static int project(const nb_camera *c, const double p[3], double uv[2])
{
    double q[3], nc[3], nu[3], nv[3];
    for (int a = 0; a < 3; a++)
        q[a] = p[a] - c->eye[a];
    cross(c->ax, c->ay, nc);
    cross(c->ay, c->base, nu);
    cross(c->base, c->ax, nv);
    const double D = nc[0] * c->base[0] + nc[1] * c->base[1] + nc[2] * c->base[2];
    const double w = (nc[0] * q[0] + nc[1] * q[1] + nc[2] * q[2]) / D;
    if (!(w > 0))
        return 0;
    uv[0] = (nu[0] * q[0] + nu[1] * q[1] + nu[2] * q[2]) / D / w;
    uv[1] = (nv[0] * q[0] + nv[1] * q[1] + nv[2] * q[2]) / D / w;
    return 1;
}

/* The parallax between two cameras over the box, in pixels: how far its
 * corners move on screen against its centre (INFINITY when one is
 * behind a camera).  A history reprojected by one depth a pixel is out by
 * about this much where the light comes from another depth. */
static double parallax(const nb_camera *a, const nb_camera *b, const double bmin[3],
                       const double bmax[3])
{
    const double mid[3] = { (bmin[0] + bmax[0]) / 2, (bmin[1] + bmax[1]) / 2,
                            (bmin[2] + bmax[2]) / 2 };
    double ma[2], mb[2], worst = 0;
    if (!project(a, mid, ma) || !project(b, mid, mb))
        return INFINITY;
    for (int k = 0; k < 8; k++) {
        const double p[3] = { k & 1 ? bmax[0] : bmin[0], k & 2 ? bmax[1] : bmin[1],
                              k & 4 ? bmax[2] : bmin[2] };
        double pa[2], pb[2];
        if (!project(a, p, pa) || !project(b, p, pb))
            return INFINITY;
        const double dx = (pa[0] - ma[0]) - (pb[0] - mb[0]), dy = (pa[1] - ma[1]) - (pb[1] - mb[1]);
        worst = fmax(worst, sqrt(dx * dx + dy * dy));
    }
    return worst;
}

/* The pixels whose rays can meet the box: its corners' projections' box,
 * 2 pixels wider each way; all of them when a corner is behind the eye. */
static void footprint(const nb_camera *c, const double bmin[3], const double bmax[3], int w, int h,
                      int rect[4])
{
    double lo[2] = { INFINITY, INFINITY }, hi[2] = { -INFINITY, -INFINITY };
    rect[0] = rect[1] = 0, rect[2] = w, rect[3] = h;
    for (int k = 0; k < 8; k++) {
        const double p[3] = { k & 1 ? bmax[0] : bmin[0], k & 2 ? bmax[1] : bmin[1],
                              k & 4 ? bmax[2] : bmin[2] };
        double uv[2];
        if (!project(c, p, uv))
            return;
        for (int i = 0; i < 2; i++)
            lo[i] = fmin(lo[i], uv[i]), hi[i] = fmax(hi[i], uv[i]);
    }
    const int size[2] = { w, h };
    for (int i = 0; i < 2; i++) {
        const double a = floor(lo[i]) - 2, b = ceil(hi[i]) + 2;
        rect[i] = a < 0 ? 0 : a > size[i] ? size[i] : (int)a;
        rect[i + 2] = b < 0 ? 0 : b > size[i] ? size[i] : (int)b;
    }
}

/* ---- a frame ------------------------------------------------------------------- */

/* The camera stopped: the midpoints, then 2, 3, ... passes accumulated
 * (the history's image is the accumulation's mean). */
static nb_status still_frame(nb_renderer *r, const nb_scene *s, float *rgba, const nb_temporal *t,
                             int max_passes, nb_err *err)
{
    nb_history *H = r->history;
    const double start = nb_clock_ms();
    nb_status st = NB_OK;
    int passes = r->last.passes;
    if (H->still == 0) { /* into the other image: a cancel keeps the history */
        const nb_part whole = { 1, 0, 0, -1, H->rgba[!H->cur], H->depth[!H->cur] };
        nb_cached_drop(&r->accum.c); /* the passes start from the first */
        if ((st = nb_render_part(r, s, &whole, err)) != NB_OK)
            return st;
        H->cur = !H->cur;
        H->image = IMAGE_OK;
        passes = 1;
    } else if (r->accum_passes < max_passes) {
        const nb_render_extras ex = { .accumulate = 1 };
        for (int i = 0; i < (H->still == 1 ? 2 : 1) && st == NB_OK; i++)
            st = nb_render_ex(r, s, H->rgba[H->cur], &ex, err);
        if (st != NB_OK) { /* a mean of the passes so far, or of one more: */
            H->still = 0;  /* start the passes again                       */
            return st;
        }
        passes = r->accum_passes;
    }
    nb_frame_stats fs = r->last;
    H->still++;
    still_out S = {
        H->rgba[H->cur], H->count[H->cur], s->width, s->height, passes, rgba, t->bgra8
    };
    nb_pool_run(r->pool, copy_rows, &S, bands(s->height));
    fs.passes = passes;
    fs.block = 1;
    fs.reused = 0;
    fs.ms = nb_clock_ms() - start;
    r->last = fs;
    return NB_OK;
}

static int history_at_once; /* nimbus_test.h */
void nb_temporal_history_at_once(int on) { history_at_once = on != 0; }

/* The fill a pending history stands for, into it (fill_rows, the same
 * floats as if it had been written in its own frame). */
static void write_pending(nb_renderer *r, nb_history *H)
{
    const fill_of *p = &H->pending;
    resolve R = { .out = H->rgba[H->cur],
                  .odepth = H->depth[H->cur],
                  .ocount = H->count[H->cur],
                  .fresh = H->fresh,
                  .fdepth = H->fdepth,
                  .lo = H->lo,
                  .hi = H->hi,
                  .rows = H->rows,
                  .w = H->w,
                  .h = H->h,
                  .k = p->k,
                  .ox = p->ox,
                  .oy = p->oy,
                  .fw = p->fw,
                  .fh = p->fh,
                  .history_out = 1 };
    memcpy(R.rect, p->rect, sizeof R.rect);
    memcpy(R.bg, p->bg, sizeof R.bg);
    nb_pool_run(r->pool, nb_resolve_rows, &R, bands(H->h));
    H->image = IMAGE_OK;
}

/* K for this frame: the smallest whose estimated time holds the budget,
 * and at most what keeps the error under the practice's single pass, as
 * measured on the Disney cloud (docs/measurements.md, "Temporal frames"):
 * without history (px, the parallax, over 1.5 pixels) one fresh pixel per
 * 2 pixels a texel (ppt) on screen along each axis, K at most 3; with it,
 * one per 1.5, K at most 4. */
static int choose_block(const nb_history *H, const nb_temporal *t, int light_moves, double px,
                        double ppt, int w, int h)
{
    int most = w < h ? w : h;
    most = most < BLOCK_MAX ? most : BLOCK_MAX;
    if (t->block > 0)
        return t->block < most ? t->block : most;
    const int kept = px <= 1.5;
    const double a = floor(ppt / (kept ? 1.5 : 2.0));
    const int accurate = a < 1 ? 1 : a > 3 + kept ? 3 + kept : (int)a;
    most = most < accurate ? most : accurate;
    const double budget = t->budget_ms > 0 ? t->budget_ms : 1000.0 / 60;
    if (!(H->full_ms > 0))
        return most < 4 ? most : 4; /* nothing measured yet */
    for (int k = 1; k < most; k++)
        if (H->full_ms / (k * k) + H->resolve_ms + (light_moves ? H->light_ms : 0) <= budget)
            return k;
    return most;
}

nb_status nb_render_temporal(nb_renderer *r, const nb_scene *scene, float *rgba,
                             const nb_temporal *t, nb_err *err)
{
    nb_status st0;
    const nb_temporal none = { 0 };
    t = t ? t : &none;
    if (t->block < 0 || t->block > BLOCK_MAX || !(t->budget_ms >= 0 && t->budget_ms <= 1e6) ||
        t->history < 0 || t->history > 65534 || t->light_history < 0 || t->light_history > 65534 ||
        t->passes < 0 || t->passes > NB_SPP_MAX || !(t->parallax_px >= 0 && t->parallax_px <= 1e6))
        return nb_fail(err, NB_ERR_ARG,
                       "temporal frames: block %d (0..%d), budget %g ms (0..1e6), history %d "
                       "and %d (0..65534), passes %d (0..%d)",
                       t->block, BLOCK_MAX, t->budget_ms, t->history, t->light_history, t->passes,
                       NB_SPP_MAX);
    if (!scene->volume)
        return nb_fail(err, NB_ERR_ARG, "the scene has no volume");
    if ((st0 = nb_scene_validate(scene, err)) != NB_OK)
        return st0;
    nb_scene s = *scene;
    s.spp = 1;
    nb_status st = history_room(r, s.width, s.height, err);
    if (st != NB_OK)
        return st;
    nb_history *H = r->history;
    const int cap = t->history > 0 ? t->history : 16;
    const int light_cap = t->light_history > 0 ? t->light_history : 4;
    const int max_passes = t->passes > 0 ? t->passes : 64;
    if (H->valid && nb_scene_equal(&s, &H->scene))
        return still_frame(r, &s, rgba, t, max_passes, err);
    const double start = nb_clock_ms();
    const int use = H->valid && same_but_view(&s, &H->scene);
    if (!use) { /* nothing to reuse: the whole frame, a still camera's first */
        H->valid = 0;
        H->still = 0;
        H->frame = 0;
        if ((st = still_frame(r, &s, rgba, t, max_passes, err)) != NB_OK)
            return st;
        H->scene = s;
        nb_camera_setup(&s, &H->cam);
        H->valid = 1;
        return NB_OK;
    }
    const int light_moves = memcmp(s.light_dir, H->scene.light_dir, sizeof s.light_dir) != 0;
    nb_camera cam;
    nb_camera_setup(&s, &cam);
    nb_volume_info vi;
    nb_volume_get_info(s.volume, &vi);
    /* the history's weight: all of it while the box's parallax is under
     * a pixel, none from parallax_px on (measured: docs/measurements.md) */
    const double limit = t->parallax_px > 0 ? t->parallax_px : 8;
    const double px = parallax(&H->cam, &cam, vi.bbox_min, vi.bbox_max);
    const double keep = H->image == IMAGE_NONE ? 0
                        : px >= limit          ? 0
                        : px <= 1              ? 1
                                               : (limit - px) / (limit - 1);
    /* the box's pixels per texel of level 0, along its diagonal */
    int rc[4];
    footprint(&cam, vi.bbox_min, vi.bbox_max, s.width, s.height, rc);
    const double ppt = hypot(rc[2] - rc[0], rc[3] - rc[1]) /
                       sqrt((double)vi.nx * vi.nx + (double)vi.ny * vi.ny + (double)vi.nz * vi.nz);
    const int k = choose_block(H, t, light_moves, keep > 0 ? px : INFINITY, ppt, s.width, s.height);
    int ox, oy;
    block_pixel(k, H->frame, &ox, &oy);
    const int fw = nb_part_size(s.width, k, ox), fh = nb_part_size(s.height, k, oy);
    /* a pending history: written if this frame reads it, else dropped (the
     * part's samples take the place of those it stands for) */
    double pending_ms = 0;
    if (H->image == IMAGE_PENDING && keep > 0) {
        const double t_pending = nb_clock_ms();
        write_pending(r, H);
        pending_ms = nb_clock_ms() - t_pending;
    } else if (H->image == IMAGE_PENDING) {
        H->image = IMAGE_NONE;
    }
    if ((st = fresh_room(H, (size_t)fw * fh, err)) != NB_OK)
        return st;
    const nb_part part = { k, ox, oy, (int)(H->frame / (unsigned)(k * k)), H->fresh, H->fdepth };
    if ((st = nb_render_part(r, &s, &part, err)) != NB_OK)
        return st;
    nb_frame_stats fs = r->last;
    const double t_resolve = nb_clock_ms();
    resolve R = { .prev = H->rgba[H->cur],
                  .pdepth = H->depth[H->cur],
                  .pcount = H->count[H->cur],
                  .out = H->rgba[!H->cur],
                  .odepth = H->depth[!H->cur],
                  .ocount = H->count[!H->cur],
                  .rgba = rgba,
                  .bgra8 = t->bgra8,
                  .fresh = H->fresh,
                  .fdepth = H->fdepth,
                  .lo = H->lo,
                  .hi = H->hi,
                  .hf = H->hf,
                  .rows = H->rows,
                  .w = s.width,
                  .h = s.height,
                  .k = k,
                  .ox = ox,
                  .oy = oy,
                  .fw = fw,
                  .fh = fh,
                  .use_history = 1,
                  .cap = light_moves ? light_cap : cap };
    const nb_kscene *ks = r->ks;
    double diag = 0;
    for (int a = 0; a < 3; a++) {
        R.bg[a] = ks->fbackground[a];
        R.bmin[a] = (float)ks->bmin[a], R.bmax[a] = (float)ks->bmax[a];
        R.centre[a] = (float)((ks->bmin[a] + ks->bmax[a]) / 2);
        diag += (ks->bmax[a] - ks->bmin[a]) * (ks->bmax[a] - ks->bmin[a]);
    }
    R.tol = (float)(0.1 * sqrt(diag));
    R.cam = cam;
    projector_of(&H->cam, &R.old);
    R.detail = (float)keep;
    footprint(&R.cam, ks->bmin, ks->bmax, s.width, s.height, R.rect);
    R.cap = (int)(R.cap * keep);
    R.use_history = keep > 0;
    R.history_out = R.use_history || history_at_once;
    atomic_init(&R.kept, 0);
    atomic_init(&R.onbox, 0);
    nb_pool_run(r->pool, nb_resolve_boxes, &R, bands(fh));
    nb_pool_run(r->pool, nb_resolve_rows, &R, bands(s.height));
    const double now = nb_clock_ms();
    H->cur = !H->cur;
    H->image = R.history_out ? IMAGE_OK : IMAGE_PENDING;
    if (H->image == IMAGE_PENDING) {
        fill_of *p = &H->pending;
        *p = (fill_of){ k,
                        ox,
                        oy,
                        fw,
                        fh,
                        { R.rect[0], R.rect[1], R.rect[2], R.rect[3] },
                        { R.bg[0], R.bg[1], R.bg[2] } };
    }
    H->scene = s;
    H->cam = R.cam;
    H->valid = 1;
    H->still = 0;
    H->frame++;
    /* the costs, smoothed over a few frames */
    const double full = (t_resolve - start - pending_ms - fs.light_ms - fs.ao_ms) * k * k,
                 res = now - t_resolve + pending_ms;
    H->full_ms = H->full_ms > 0 ? 0.7 * H->full_ms + 0.3 * full : full;
    H->resolve_ms = H->resolve_ms > 0 ? 0.7 * H->resolve_ms + 0.3 * res : res;
    if (fs.light_ms > 0)
        H->light_ms = fs.light_ms;
    fs.ms = now - start;
    fs.block = k;
    fs.passes = 1;
    const uint64_t onbox = atomic_load(&R.onbox);
    fs.reused = onbox ? (double)atomic_load(&R.kept) / (double)onbox : 0;
    fs.resolve_ms = res;
    fs.parallax_px = px;
    r->last = fs;
    return NB_OK;
}
