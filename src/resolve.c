/* resolve.c: a temporal frame's resolve (nb_render_temporal, temporal.c):
 * every pixel of the frame from the part's fresh samples and, where it
 * holds, the history reprojected; see temporal.c's DESIGN for what each
 * pixel takes.  Tasks on the pool, each pixel a function of the scene, the
 * history and its own coordinates. */
#include <math.h>
#include <string.h>

#include "resolve.h"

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
void nb_resolve_boxes(void *ctx, int job, int worker)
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
NB_VECTOR_CLONES void nb_to_bgra(const float *restrict o, uint8_t *restrict p, int n)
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
    nb_to_bgra(bg, bg8, 1);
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
                nb_to_bgra(o + 4 * x0, p + 4 * x0, x1 - x0);
            for (int q = 0; q < 2; q++)
                for (int x = to[q][0]; x < to[q][1]; x++)
                    memcpy(p + 4 * x, bg8, sizeof bg8);
        }
    }
}

void nb_resolve_rows(void *ctx, int job, int worker)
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
            nb_to_bgra(R->out + 4 * (size_t)y * w, R->bgra8 + 4 * (size_t)y * w, w);
    }
    atomic_fetch_add(&R->kept, kept);
    atomic_fetch_add(&R->onbox, onbox);
}
