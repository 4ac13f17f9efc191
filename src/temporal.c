/* temporal.c: frames that reuse earlier ones (nb_render_temporal).
 *
 * DESIGN
 * - The renderer keeps a history: the last image at full size, per pixel
 *   the fresh samples its value holds (a count) and the depth its light
 *   comes from (the kernels' nb_kstats.depth), and the scene that made it.
 * - A frame of a moving camera renders one pixel of each K x K block fresh
 *   (nb_render_part: the block's pixels in turn, K^2 frames a round, each
 *   round the next pass of the progressive sequence), then resolves every
 *   pixel on the pool (resolve_pixel): its point at the depth of the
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

enum { BLOCK_MAX = 8, BAND = 8 /* rows a resolve task */ };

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

/* ---- the resolve ------------------------------------------------------------ */

/* Projection into a camera: pixel coordinates (u, v), pixel x's centre at
 * u = x + 1/2, of the point eye + q, by Cramer's rule on q = c (base +
 * u ax + v ay): c = nc.q, u = nu.q / c, v = nv.q / c. */
typedef struct projector {
    float eye[3], nc[3], nu[3], nv[3];
} projector;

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

typedef struct resolve {
    const nb_history *H;
    const float *prev, *pdepth; /* the history: image and depth   */
    const uint16_t *pcount;
    float *out, *odepth; /* the next history                   */
    uint16_t *ocount;
    float *rgba;    /* the caller's, or NULL                  */
    uint8_t *bgra8; /* the caller's, or NULL                  */
    const float *fresh, *fdepth, *lo, *hi;
    float *hf;                   /* the history at each fresh sample (or the sample) */
    float *rows;                 /* scratch: 2 rows a worker       */
    int w, h, k, ox, oy, fw, fh; /* the image, and the part's        */
    int use_history;             /* the history is of this scene      */
    int history_out;             /* 1: out, odepth, ocount are written */
    int cap;                     /* the most a history count weighs   */
    float detail;                /* how much of the history's detail  */
    int rect[4];                 /* the box's footprint: x0, y0, x1, y1 */
    float tol;                   /* depths further apart: dropped     */
    float bg[3];
    float bmin[3], bmax[3], centre[3];
    nb_camera cam;         /* the frame's */
    projector old;         /* the history's camera */
    _Atomic uint64_t kept; /* pixels on the box whose history served */
    _Atomic uint64_t onbox;
} resolve;

static int clampi(int v, int lo, int hi) { return v < lo ? lo : v > hi ? hi : v; }

/* Four floats, a pixel's R G B A, in one register (GCC's and clang's
 * vector extension: each lane IEEE as the scalar arithmetic). */
typedef float v4 __attribute__((vector_size(16)));
typedef int32_t vm4 __attribute__((vector_size(16)));
/* per lane: m ? a : b (m from a comparison: all ones or none) */
static v4 pick4(vm4 m, v4 a, v4 b) { return (v4)((m & (vm4)a) | (~m & (vm4)b)); }
static v4 load4(const float *p)
{
    v4 v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* The bilinear mean at the image's pixel (x, y) of a value per fresh
 * sample (4 floats each: the samples, or the history at them): where its
 * four samples are (offsets in floats) and their weights, then the mean
 * of a value, a pixel a register. */
typedef struct taps {
    size_t a, b, c, d;
    float ax, ay;
} taps;

static taps taps_at(const resolve *R, int x, int y)
{
    const float fx = (float)(x - R->ox) / R->k, fy = (float)(y - R->oy) / R->k;
    int i0 = (int)floorf(fx), j0 = (int)floorf(fy);
    const float ax = fx - i0, ay = fy - j0;
    const int i1 = clampi(i0 + 1, 0, R->fw - 1), j1 = clampi(j0 + 1, 0, R->fh - 1);
    i0 = clampi(i0, 0, R->fw - 1), j0 = clampi(j0, 0, R->fh - 1);
    return (taps){ 4 * ((size_t)j0 * R->fw + i0),
                   4 * ((size_t)j0 * R->fw + i1),
                   4 * ((size_t)j1 * R->fw + i0),
                   4 * ((size_t)j1 * R->fw + i1),
                   ax,
                   ay };
}

static v4 fill(const taps *t, const float *v)
{
    const v4 a = load4(v + t->a), b = load4(v + t->b), c = load4(v + t->c), d = load4(v + t->d);
    const float ax = t->ax, ay = t->ay;
    return (1 - ay) * ((1 - ax) * a + ax * b) + ay * ((1 - ax) * c + ax * d);
}

/* The Catmull-Rom weights of the 4 pixels around a point t past the
 * second. */
static void catmull_rom(float t, float w[4])
{
    w[0] = t * (-0.5f + t * (1.0f - 0.5f * t));
    w[1] = 1.0f + t * t * (-2.5f + 1.5f * t);
    w[2] = t * (0.5f + t * (2.0f - 1.5f * t));
    w[3] = t * t * (-0.5f + 0.5f * t);
}

/* The history at the point e + z d of pixel (x, y): its colour
 * (Catmull-Rom over 4 x 4 pixels: bilinear blurs more with every frame)
 * and its nearest pixel's count; 0 where there is none to use. */
static int history_at(const resolve *R, const float e[3], const float d[3], float z, int check,
                      float col[4], int *n)
{
    const projector *P = &R->old;
    float q[3];
    for (int a = 0; a < 3; a++)
        q[a] = e[a] + z * d[a] - P->eye[a];
    const float c = P->nc[0] * q[0] + P->nc[1] * q[1] + P->nc[2] * q[2];
    if (!(c > 0))
        return 0;
    const float u = (P->nu[0] * q[0] + P->nu[1] * q[1] + P->nu[2] * q[2]) / c - 0.5f,
                v = (P->nv[0] * q[0] + P->nv[1] * q[1] + P->nv[2] * q[2]) / c - 0.5f;
    if (!(u >= 0 && v >= 0 && u <= R->w - 1 && v <= R->h - 1))
        return 0;
    const int x0 = (int)u, y0 = (int)v;
    const int x1 = x0 + 1 < R->w ? x0 + 1 : x0, y1 = y0 + 1 < R->h ? y0 + 1 : y0;
    const float ax = u - x0, ay = v - y0;
    const size_t near = (size_t)(ay < 0.5f ? y0 : y1) * R->w + (ax < 0.5f ? x0 : x1);
    const int m = R->pcount[near];
    if (m == 0)
        return 0;
    if (check) { /* the history's depth there, against this point's */
        const float zh = R->pdepth[near];
        if (zh >= 0) {
            const float dist = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
            if (fabsf(dist - zh) > R->tol)
                return 0;
        }
    }
    float wx[4], wy[4];
    catmull_rom(ax, wx);
    catmull_rom(ay, wy);
    int xs[4];
    for (int i = 0; i < 4; i++)
        xs[i] = clampi(x0 - 1 + i, 0, R->w - 1);
    v4 sum = { 0, 0, 0, 0 }; /* (a pixel's 4 channels a register: the same floats) */
    for (int j = 0; j < 4; j++) {
        const float *row = R->prev + 4 * (size_t)clampi(y0 - 1 + j, 0, R->h - 1) * R->w;
        for (int i = 0; i < 4; i++) {
            const float wgt = wx[i] * wy[j];
            sum += (v4){ wgt, wgt, wgt, wgt } * load4(row + 4 * xs[i]);
        }
    }
    memcpy(col, &sum, sizeof sum);
    *n = m;
    return 1;
}

/* The rays of pixels (x0 + i, y), i < n, from the eye: unit directions
 * (d0, d1, d2), their intervals in the box [t0, t1] (the float slab
 * test) and whether they meet it (hit); one loop the compiler vectorises,
 * each lane the scalar arithmetic (a resolve with history spent a sixth
 * of its time here, a pixel at a time). */
NB_VECTOR_CLONES static void rays_row(const resolve *R, int x0, int y, int n, float *restrict d0,
                                      float *restrict d1, float *restrict d2, float *restrict t0,
                                      float *restrict t1, int *restrict hit)
{
    const double *base = R->cam.base, *ax = R->cam.ax, *ay = R->cam.ay;
    const float e[3] = { (float)R->cam.eye[0], (float)R->cam.eye[1], (float)R->cam.eye[2] };
    const float bmin[3] = { R->bmin[0], R->bmin[1], R->bmin[2] };
    const float bmax[3] = { R->bmax[0], R->bmax[1], R->bmax[2] };
    const double yc = y + 0.5;
    for (int i = 0; i < n; i++) {
        const double xc = (x0 + i) + 0.5;
        float d[3], n2 = 0;
        for (int a = 0; a < 3; a++) {
            d[a] = (float)(base[a] + xc * ax[a] + yc * ay[a]);
            n2 += d[a] * d[a];
        }
        const float inv = 1.0f / sqrtf(n2);
        float lo = 0, hi = INFINITY;
        for (int a = 0; a < 3; a++) {
            d[a] *= inv;
            const float r = 1.0f / d[a], ta = (bmin[a] - e[a]) * r, tb = (bmax[a] - e[a]) * r;
            const float near = ta > tb ? tb : ta, far = ta > tb ? ta : tb;
            lo = near > lo ? near : lo;
            hi = far < hi ? far : hi;
        }
        d0[i] = d[0], d1[i] = d[1], d2[i] = d[2];
        t0[i] = lo, t1[i] = hi;
        hit[i] = lo <= hi;
    }
}

/* Pixel (x, y)'s ray from the eye e, unit d, and its interval in the box;
 * 0 where it misses the box (rays_row's, for one pixel). */
static int pixel_ray(const resolve *R, int x, int y, float e[3], float d[3], float *t0, float *t1)
{
    int hit;
    rays_row(R, x, y, 1, &d[0], &d[1], &d[2], t0, t1, &hit);
    for (int a = 0; a < 3; a++)
        e[a] = (float)R->cam.eye[a];
    return hit;
}

/* Where along the ray the history is looked for: the fresh depth zf, or
 * where no light came from it, the box's middle. */
static float guess_depth(const resolve *R, const float e[3], const float d[3], float zf, float t0,
                         float t1)
{
    if (zf >= 0)
        return zf;
    float zc = 0;
    for (int a = 0; a < 3; a++)
        zc += (R->centre[a] - e[a]) * d[a];
    return zc < t0 ? t0 : zc > t1 ? t1 : zc;
}

/* o = the least (most: 1) of a, b and c, n floats (restrict: loops the
 * compiler vectorises). */
NB_VECTOR_CLONES static void least3(const float *restrict a, const float *restrict b,
                                    const float *restrict c, float *restrict o, int n)
{
    for (int q = 0; q < n; q++) {
        const float l = b[q] < a[q] ? b[q] : a[q];
        o[q] = c[q] < l ? c[q] : l;
    }
}

NB_VECTOR_CLONES static void most3(const float *restrict a, const float *restrict b,
                                   const float *restrict c, float *restrict o, int n)
{
    for (int q = 0; q < n; q++) {
        const float h = b[q] > a[q] ? b[q] : a[q];
        o[q] = c[q] > h ? c[q] : h;
    }
}

/* Row j's 3 x 3 ranges of the fresh samples (those past the part's edges
 * left out) into lo and hi, 4 fw floats each: the three rows' range,
 * then three columns' of that; v: scratch of 8 fw floats. */
static void row_ranges(const resolve *R, int j, float *v, float *lo, float *hi)
{
    const int fw = R->fw, n4 = 4 * fw;
    const float *up = R->fresh + (size_t)n4 * (j > 0 ? j - 1 : j), *at = R->fresh + (size_t)n4 * j,
                *down = R->fresh + (size_t)n4 * (j + 1 < R->fh ? j + 1 : j);
    float *vlo = v, *vhi = v + n4;
    least3(up, at, down, vlo, n4);
    most3(up, at, down, vhi, n4);
    if (fw == 1) {
        memcpy(lo, vlo, 4 * sizeof *lo), memcpy(hi, vhi, 4 * sizeof *hi);
        return;
    }
    least3(vlo, vlo + 4, vlo + 8, lo + 4, n4 - 8); /* (a column's neighbours are 4 floats off) */
    most3(vhi, vhi + 4, vhi + 8, hi + 4, n4 - 8);
    least3(vlo, vlo, vlo + 4, lo, 4); /* the first and last columns: two */
    most3(vhi, vhi, vhi + 4, hi, 4);
    least3(vlo + n4 - 8, vlo + n4 - 4, vlo + n4 - 4, lo + n4 - 4, 4);
    most3(vhi + n4 - 8, vhi + n4 - 4, vhi + n4 - 4, hi + n4 - 4, 4);
}

/* Before the resolve, per fresh sample of rows [job BAND, ...) of the
 * part: the 3 x 3 fresh samples' range around it, and the history at its
 * pixel (the sample itself where there is none). */
static void boxes(void *ctx, int job, int worker)
{
    resolve *R = ctx;
    const int fw = R->fw, fh = R->fh;
    const int k = R->k, m = 2 * k; /* the resolve reads those within k of the footprint */
    float *v = R->rows + (size_t)worker * 2 * 4 * R->w; /* (row_ranges' 8 fw floats) */
    for (int j = job * BAND; j < (job + 1) * BAND && j < fh; j++) {
        row_ranges(R, j, v, (float *)R->lo + 4 * (size_t)j * fw,
                   (float *)R->hi + 4 * (size_t)j * fw);
        for (int i = 0; R->use_history && i < fw; i++) { /* (hf: the history's only) */
            const int x = k * i + R->ox, y = k * j + R->oy;
            if (x < R->rect[0] - m || x >= R->rect[2] + m || y < R->rect[1] - m ||
                y >= R->rect[3] + m)
                continue;
            const size_t fi = (size_t)j * fw + i;
            float e[3], d[3], t0, t1, *hf = R->hf + 4 * fi;
            int n;
            const float zf = R->fdepth[fi];
            if (!pixel_ray(R, x, y, e, d, &t0, &t1) ||
                !history_at(R, e, d, guess_depth(R, e, d, zf, t0, t1), zf >= 0, hf, &n))
                memcpy(hf, R->fresh + 4 * fi, 4 * sizeof *hf);
        }
    }
}

/* Pixel (x, y) of the frame into o, its count *n and depth *z: off the box
 * the background; a fresh one its sample, blended with its history; any
 * other the fresh samples' bilinear mean plus the history's detail (the
 * history less the same mean of the history at the fresh samples), so
 * that what the fresh samples see now is never late; both clipped to the
 * fresh samples' range around it. */
static void resolve_pixel(const resolve *R, int x, int y, const float e[3], const float d[3],
                          float t0, float t1, int hit, float o[4], int *n, float *z, int *kept)
{
    *n = 0, *z = -1, *kept = 0;
    /* (off the box the fresh samples around are all the background, and
     * so, clipped, is the pixel: the ray is needed for the history only) */
    if (R->use_history && !hit) {
        o[0] = R->bg[0], o[1] = R->bg[1], o[2] = R->bg[2], o[3] = 0;
        return;
    }
    const int k = R->k;
    const int i = clampi((x - R->ox + k / 2) / k, 0, R->fw - 1),
              j = clampi((y - R->oy + k / 2) / k, 0, R->fh - 1);
    const size_t fi = (size_t)j * R->fw + i;
    const int fresh = x == k * i + R->ox && y == k * j + R->oy;
    const float zf = R->fdepth[fi];
    float h[4];
    int nh = 0;
    const int got =
        R->use_history && history_at(R, e, d, guess_depth(R, e, d, zf, t0, t1), zf >= 0, h, &nh);
    nh = nh < R->cap ? nh : R->cap;
    *kept = got;
    *z = zf;
    *n = fresh ? nh + 1 : nh > 1 ? nh : 1;
    const taps tp = taps_at(R, x, y);
    v4 v = fill(&tp, R->fresh); /* what the fresh samples say now */
    if (got) {
        /* now's low frequencies, from the fresh samples (weighing beta
         * against the history's at them), and the history's detail
         * (weighing detail): all of the fresh samples where the history
         * cannot be trusted, 1 / (n + 1) of them where it can */
        const v4 mean = fill(&tp, R->hf), hv = load4(h);
        const float a = R->detail, beta = 1 - a + a / (float)(nh + 1);
        v = mean + a * (hv - mean) + beta * (v - mean);
    }
    const v4 lo = load4(R->lo + 4 * fi), hi = load4(R->hi + 4 * fi);
    v = pick4(v < lo, lo, pick4(v > hi, hi, v)); /* (NaN stays) */
    memcpy(o, &v, sizeof v);
}

/* floor(a / b) for b > 0 */
static int floor_div(int a, int b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

/* n pixels of R G B A floats to B G R 255 bytes (each channel clamped to
 * [0, 1], then (int)(v 255 + 0.5), the PNG writer's rounding): a word a pixel
 * (one loop the compiler vectorises: 5-6 times faster here than bytes
 * first and a swap after, the same bytes). */
NB_VECTOR_CLONES static void to_bgra(const float *restrict o, uint8_t *restrict p, int n)
{
    for (int x = 0; x < n; x++) {
        uint32_t c[3];
        for (int q = 0; q < 3; q++) {
            const float v = o[4 * x + q], f = v > 0 ? (v < 1 ? v : 1) : 0;
            c[q] = (uint32_t)(int)(f * 255.0f + 0.5f);
        }
        const uint32_t word = c[2] | c[1] << 8 | c[0] << 16 | 0xff000000u;
        memcpy(p + 4 * x, &word, 4);
    }
}

/* o = u a + t b, n floats (restrict: a loop the compiler vectorises) */
NB_VECTOR_CLONES static void blend(const float *restrict a, const float *restrict b, float u,
                                   float t, float *restrict o, int n)
{
    for (int q = 0; q < n; q++)
        o[q] = u * a[q] + t * b[q];
}

/* Pixels [x0, x1) of image row y, the row's blend t between part rows
 * j0 and j1 (jn nearest), into o: each the bilinear mean of the fresh
 * samples around it, clipped to the nearest one's range.  The two rows
 * are blended first, at the samples (into vrow, 4 fw floats), then each
 * pixel from the two samples beside it, a pixel a register (with the rows
 * blended at every pixel the resolve took 1.1-1.2 times as long:
 * docs/measurements.md, "Temporal frames"). */
static void fill_row(const resolve *R, int x0, int x1, float t, int j0, int j1, int jn, float *o,
                     float *vrow)
{
    const int k = R->k, fw = R->fw;
    const float inv = 1.0f / (float)k;
    v4 ax[BLOCK_MAX], bx[BLOCK_MAX];
    for (int r = 0; r < k; r++) {
        const float wa = (float)r * inv;
        ax[r] = (v4){ wa, wa, wa, wa }, bx[r] = 1 - ax[r];
    }
    const float *lo = R->lo + 4 * (size_t)jn * fw, *hi = R->hi + 4 * (size_t)jn * fw;
    int i = floor_div(x0 - R->ox, k), rx = x0 - R->ox - i * k;
    const int i0 = clampi(i, 0, fw - 1), i1 = clampi(floor_div(x1 - 1 - R->ox, k) + 1, 0, fw - 1);
    blend(R->fresh + 4 * ((size_t)j0 * fw + i0), R->fresh + 4 * ((size_t)j1 * fw + i0), 1 - t, t,
          vrow + 4 * i0, 4 * (i1 - i0 + 1));
    for (int x = x0; x < x1; i++, rx = 0) {
        const int ia = clampi(i, 0, fw - 1), ib = clampi(i + 1, 0, fw - 1);
        const v4 a = load4(vrow + 4 * ia), b = load4(vrow + 4 * ib), la = load4(lo + 4 * ia),
                 lb = load4(lo + 4 * ib), ha = load4(hi + 4 * ia), hb = load4(hi + 4 * ib);
        const int end = k < rx + x1 - x ? k : rx + x1 - x;
        for (int r = rx; r < end; r++, x++) {
            const int far = r + k / 2 >= k;
            const v4 l = far ? lb : la, h = far ? hb : ha; /* (a branch on a scalar) */
            v4 v = bx[r] * a + ax[r] * b;
            v = pick4(l > v, l, v); /* (maxps, minps) */
            v = pick4(h < v, h, v);
            memcpy(o + 4 * x, &v, sizeof v);
        }
    }
}

/* Where no history is read (the box moved too far on screen), rows of
 * resolve_pixel's fill alone (fill_row), the background off the box: into
 * the next history (history_out), or only into the caller's images (a
 * row of scratch a worker; the history stays IMAGE_PENDING). */
static void fill_rows(resolve *R, int job, int worker)
{
    const int w = R->w, k = R->k, fh = R->fh;
    const float inv = 1.0f / (float)k, bg[4] = { R->bg[0], R->bg[1], R->bg[2], 0 };
    uint8_t bg8[4];
    to_bgra(bg, bg8, 1);
    for (int y = job * BAND; y < (job + 1) * BAND && y < R->h; y++) {
        const size_t at = (size_t)y * w;
        float *scratch = R->rows + (size_t)worker * 2 * 4 * w, *vrow = scratch + 4 * w;
        float *o = R->history_out ? R->out + 4 * at : scratch;
        const int qy = y - R->oy, j = floor_div(qy, k), ry = qy - j * k;
        const int in_rows = y >= R->rect[1] && y < R->rect[3];
        const int x0 = in_rows ? R->rect[0] : w, x1 = in_rows ? R->rect[2] : w;
        if (x0 < x1)
            fill_row(R, x0, x1, (float)ry * inv, clampi(j, 0, fh - 1), clampi(j + 1, 0, fh - 1),
                     clampi(ry + k / 2 >= k ? j + 1 : j, 0, fh - 1), o, vrow);
        /* off the box's footprint, [0, x0) and [x1, w): the background, in
         * the floats where they go out (the history, the caller's), and as
         * its word in the 8 bits */
        const int to[2][2] = { { 0, x0 }, { x1, w } };
        for (int q = 0; q < 2 && (R->history_out || R->rgba); q++)
            for (int x = to[q][0]; x < to[q][1]; x++)
                memcpy(o + 4 * x, bg, sizeof bg);
        for (int x = 0; R->history_out && x < w; x++) {
            R->odepth[at + x] = -1;
            R->ocount[at + x] = 1;
        }
        if (R->rgba)
            memcpy(R->rgba + 4 * at, o, (size_t)4 * w * sizeof *o);
        if (R->bgra8) {
            uint8_t *p = R->bgra8 + 4 * at;
            if (x0 < x1)
                to_bgra(o + 4 * x0, p + 4 * x0, x1 - x0);
            for (int q = 0; q < 2; q++)
                for (int x = to[q][0]; x < to[q][1]; x++)
                    memcpy(p + 4 * x, bg8, sizeof bg8);
        }
    }
}

static void resolve_rows(void *ctx, int job, int worker)
{
    if (!((resolve *)ctx)->use_history) {
        fill_rows(ctx, job, worker);
        return;
    }
    resolve *R = ctx;
    const int w = R->w;
    uint64_t kept = 0, onbox = 0;
    const float bg[4] = { R->bg[0], R->bg[1], R->bg[2], 0 };
    const float e[3] = { (float)R->cam.eye[0], (float)R->cam.eye[1], (float)R->cam.eye[2] };
    /* the footprint's rays of a row (rays_row), in the worker's scratch */
    float *d0 = R->rows + (size_t)worker * 2 * 4 * w, *d1 = d0 + w, *d2 = d1 + w, *t0 = d2 + w,
          *t1 = t0 + w;
    int *hit = (int *)(t1 + w); /* (int and float: the same size, nb_malloc's alignment) */
    const int x0 = R->rect[0], nx = R->rect[2] - R->rect[0];
    for (int y = job * BAND; y < (job + 1) * BAND && y < R->h; y++) {
        const int in_rows = y >= R->rect[1] && y < R->rect[3];
        if (in_rows && nx > 0)
            rays_row(R, x0, y, nx, d0, d1, d2, t0, t1, hit);
        for (int x = 0; x < w; x++) {
            const size_t at = (size_t)y * w + x;
            float o[4], z = -1;
            int n = 0, got = 0;
            if (!in_rows || x < R->rect[0] || x >= R->rect[2]) {
                memcpy(o, bg, sizeof o); /* off the box's footprint */
            } else {
                const int i = x - x0;
                const float d[3] = { d0[i], d1[i], d2[i] };
                resolve_pixel(R, x, y, e, d, t0[i], t1[i], hit[i], o, &n, &z, &got);
            }
            kept += (uint64_t)got;
            onbox += o[3] > 0 || n > 0;
            memcpy(R->out + 4 * at, o, sizeof o);
            R->odepth[at] = z;
            R->ocount[at] = (uint16_t)n;
            if (R->rgba)
                memcpy(R->rgba + 4 * at, o, sizeof o);
        }
        if (R->bgra8) /* (to_bgra: to8's bytes, the row at once) */
            to_bgra(R->out + 4 * (size_t)y * w, R->bgra8 + 4 * (size_t)y * w, w);
    }
    atomic_fetch_add(&R->kept, kept);
    atomic_fetch_add(&R->onbox, onbox);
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
        to_bgra(S->img + 4 * a, S->bgra8 + 4 * a, (int)(b - a));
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
    resolve R = { .H = H,
                  .out = H->rgba[H->cur],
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
    nb_pool_run(r->pool, resolve_rows, &R, bands(H->h));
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
    resolve R = { .H = H,
                  .prev = H->rgba[H->cur],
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
    nb_pool_run(r->pool, boxes, &R, bands(fh));
    nb_pool_run(r->pool, resolve_rows, &R, bands(s.height));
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
