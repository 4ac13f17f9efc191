/* bake.c: the grids a renderer derives from the volume and keeps between
 * frames: the light volume, the deep shadow map and computed ambient
 * occlusion, each rebuilt when its key changes (cache.c's THE CACHE).
 *
 * DESIGN
 * - Called on the renderer's calling thread at frame set-up, with an
 *   explicit context (nb_bake: the pool, the kernel, the cancel flag), the
 *   cache entry that owns the grid's buffer, and the kernels' scene to
 *   attach the grid to; the bake's tasks (slices of texels, rows of deep
 *   columns) run on the pool's workers.
 * - Each task writes only its own slice or row of the grid; the kernels'
 *   scene is read-only while they run.
 * - Every bake reads the cancel flag once a task: a cancelled bake is
 *   dropped (its entry made stale) and returns NB_CANCELLED, never kept.
 */
#include <math.h>
#include <stdatomic.h>
#include <string.h>

#include "bake.h"
#include "footprint.h"
#include "internal.h"

enum { BAKE_BATCH = 64 };

/* A batch of level 0's texel centres: their world points, and their
 * indices in the grid. */
typedef struct texel_batch {
    int n;
    float pts[BAKE_BATCH][3];
    size_t at[BAKE_BATCH];
} texel_batch;

/* Texel c's centre on axis a of level l (x = p scale + offset). */
static float texel_centre(const nb_klevel *l, int a, int c)
{
    return (float)((c - l->offset[a]) / l->scale[a]);
}

/* Calls fn on slice z's texel centres where near is set (all of them when
 * near is NULL), BAKE_BATCH at a time; every texel of the slice is first
 * set to `rest` in grid, the value the others keep. */

static void each_near_texel(const nb_klevel *l, const uint8_t *near, int z, float *grid, float rest,
                            void (*fn)(const void *ctx, texel_batch *t), const void *ctx)
{
    const int nx = l->n[0], ny = l->n[1];
    /* the centres' x once for every row, y once a row, z once: not three
     * divisions a texel */
    float *xs = nb_malloc((size_t)nx * sizeof *xs); /* NULL: a division a texel */
    for (int x = 0; xs && x < nx; x++)
        xs[x] = texel_centre(l, 0, x);
    const float zc = texel_centre(l, 2, z);
    texel_batch t;
    t.n = 0;
    for (int y = 0; y < ny; y++) {
        const size_t row = (size_t)nx * (y + (size_t)ny * z);
        const float yc = texel_centre(l, 1, y);
        for (int x = 0; x < nx; x++) {
            grid[row + x] = rest;
            if (near && !near[row + x])
                continue;
            t.pts[t.n][0] = xs ? xs[x] : texel_centre(l, 0, x);
            t.pts[t.n][1] = yc, t.pts[t.n][2] = zc;
            t.at[t.n++] = row + x;
            if (t.n == BAKE_BATCH) {
                fn(ctx, &t);
                t.n = 0;
            }
        }
    }
    if (t.n)
        fn(ctx, &t);
    nb_free(xs);
}

typedef struct light_bake {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    const nb_klevel *l0; /* level 0 of the volume                          */
    const uint8_t *near; /* nb_volume_near, or NULL (skipping off): all    */
    float *grid;
    const atomic_int *cancel; /* M light steps a texel can be seconds a slice */
} light_bake;

static void bake_batch(const void *ctx, texel_batch *t)
{
    const light_bake *b = ctx;
    float depth[BAKE_BATCH];
    b->kernel->light_bake(b->ks, t->n, (const float(*)[3])t->pts, depth);
    for (int i = 0; i < t->n; i++)
        b->grid[t->at[i]] = depth[i];
}

/* Task k: slice z = k of the light volume.  A texel centre needs a depth
 * only where a fetch of non-zero density reads it: within one texel of a
 * non-zero texel (nb_volume_near); the others get 0, which no view sample
 * of non-zero density reads. */
static void bake_slice(void *ctx, int z, int worker)
{
    (void)worker;
    const light_bake *b = ctx;
    if (!atomic_load_explicit(b->cancel, memory_order_relaxed))
        each_near_texel(b->l0, b->near, z, b->grid, 0.0f, bake_batch, b);
}

/* A float grid f on level 0's texel centres, as a level the kernels read. */
static nb_klevel level0_grid(const nb_kscene *ks, const float *f)
{
    nb_klevel l = ks->level[0];
    l.u8 = NULL, l.pack = NULL, l.occ = NULL, l.brick = NULL;
    nb_klevel_prepare(&l); /* (dense: its steps) */
    l.f = f;
    l.vscale = 1.0, l.fvscale = 1.0f;
    return l;
}

/* ---- ambient occlusion ----------------------------------------------------- */

typedef struct ao_bake {
    const nb_kscene *dirs; /* one kernels' scene per direction: its light */
    int ndirs;
    const nb_kernel *kernel;
    const nb_klevel *l0;
    const uint8_t *near;
    float sigma; /* sigma_t of channel 0 */
    float *grid;
    const atomic_int *cancel;
} ao_bake;

static void ao_batch(const void *ctx, texel_batch *t)
{
    const ao_bake *b = ctx;
    float depth[BAKE_BATCH], sum[BAKE_BATCH] = { 0 };
    for (int d = 0; d < b->ndirs; d++) {
        b->kernel->light_bake(&b->dirs[d], t->n, (const float(*)[3])t->pts, depth);
        for (int k = 0; k < t->n; k++)
            sum[k] += expf(-b->sigma * depth[k]);
    }
    for (int k = 0; k < t->n; k++)
        b->grid[t->at[k]] = sum[k] / b->ndirs;
}

/* Task z: the mean transmittance toward every direction at slice z's texel
 * centres that density can read (nb_volume_near; the others get 1). */
static void ao_slice(void *ctx, int z, int worker)
{
    (void)worker;
    const ao_bake *b = ctx;
    if (!atomic_load_explicit(b->cancel, memory_order_relaxed))
        each_near_texel(b->l0, b->near, z, b->grid, 1.0f, ao_batch, b);
}

/* Direction k of n, a spherical Fibonacci set: even over the sphere. */
static void ao_direction(int k, int n, double d[3])
{
    const double z = 1 - (2 * k + 1.0) / n, r = sqrt(1 - z * z);
    const double phi = k * 2.39996322972865332; /* the golden angle */
    d[0] = r * cos(phi), d[1] = r * sin(phi), d[2] = z;
}

/* ---- the deep shadow map ---------------------------------------------------

 * A grid aligned with the light: axes e1, e2 across it and L along it,
 * texels h apart (level 0's finest spacing), over the box's extent in those
 * axes.  Each column (one light ray) is marched once from the light's side,
 * a sample a texel, and each texel keeps the running optical depth from it
 * to the box's exit (trapezoids between samples; 0 outside the box).  The
 * depths come from one ray each, never resampled from slice to slice, so
 * nothing blurs along the light. */
typedef struct deep_bake {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    float *grid;  /* column (i, j) at grid + n[2] (i + n[0] j), its
                     texel k (k h along L from lo) contiguous: the
                     level's axis 0 is L, 1 and 2 are e[0], e[1]  */
    uint8_t *hit; /* per column: it crosses the box               */
    const atomic_int *cancel;
    int n[3];
    double h, e[3][3], lo[3]; /* e[0], e[1] across, e[2] = L; lo: the grid's origin */
} deep_bake;

enum { DEEP_BATCH = 256 };

/* Task j: the columns (i, j), i = 0 .. n[0] - 1.  Samples k h along a
 * column inside the box's interval [t0, t1]; the depth at the top sample
 * is its density times the distance to t1, trapezoids between samples,
 * and below the last one the depth grows by its density to t0 and stays. */
static void bake_deep_row(void *ctx, int j, int worker)
{
    (void)worker;
    const deep_bake *b = ctx;
    if (atomic_load_explicit(b->cancel, memory_order_relaxed))
        return;
    const nb_kscene *ks = b->ks;
    const int nc = b->n[2];
    float mid[1][3], rho[DEEP_BATCH];
    for (int i = 0; i < b->n[0]; i++) {
        float *col = b->grid + (size_t)nc * (i + (size_t)b->n[0] * j); /* texel k at col[k] */
        double o[3], t0, t1;
        for (int a = 0; a < 3; a++)
            o[a] = (b->lo[0] + i * b->h) * b->e[0][a] + (b->lo[1] + j * b->h) * b->e[1][a] +
                   b->lo[2] * b->e[2][a];
        const int inside = nb_slab_ref(o, b->e[2], ks->bmin, ks->bmax, &t0, &t1) && t0 < t1;
        b->hit[i + (size_t)b->n[0] * j] = (uint8_t)inside;
        if (!inside) {
            memset(col, 0, (size_t)nc * sizeof *col);
            continue;
        }
        int k0 = (int)ceil(t0 / b->h), k1 = (int)floor(t1 / b->h);
        k0 = k0 < 0 ? 0 : k0;
        k1 = k1 > nc - 1 ? nc - 1 : k1;
        for (int k = nc - 1; k > k1; k--) /* toward the light from the exit: 0 */
            col[k] = 0.0f;
        double depth = 0, prev = 0, at = t1; /* the last sample's density and place */
        if (k0 > k1) {                       /* a chord shorter than a texel: its midpoint */
            for (int a = 0; a < 3; a++)
                mid[0][a] = (float)(o[a] + 0.5 * (t0 + t1) * b->e[2][a]);
            b->kernel->sample(ks, (float)ks->shadow_lod, 1, (const float(*)[3])mid, rho);
            prev = rho[0];
        }
        for (int top = k1; top >= k0; top -= DEEP_BATCH) {
            int n = top - k0 + 1 < DEEP_BATCH ? top - k0 + 1 : DEEP_BATCH;
            double from[3], step[3];
            for (int a = 0; a < 3; a++) {
                from[a] = o[a] + top * b->h * b->e[2][a];
                step[a] = -b->h * b->e[2][a];
            }
            b->kernel->sample_line(ks, n, from, step, rho);
            for (int q = 0; q < n; q++) {
                const double t = (top - q) * b->h;
                depth += top == k1 && q == 0 ? (t1 - t) * rho[q] /* the top sample */
                                             : 0.5 * (at - t) * (prev + rho[q]);
                prev = rho[q], at = t;
                col[top - q] = (float)depth;
            }
        }
        depth += (at - t0) * prev; /* from the last sample to the entry */
        for (int k = (k0 < k1 + 1 ? k0 : k1 + 1) - 1; k >= 0; k--)
            col[k] = (float)depth;
    }
}

/* Task j: columns (i, j) that miss the box take a neighbour's that hits,
 * so that view samples by a side of the box interpolate between depths,
 * not toward 0. */
static void dilate_deep_row(void *ctx, int j, int worker)
{
    (void)worker;
    const deep_bake *b = ctx;
    if (atomic_load_explicit(b->cancel, memory_order_relaxed))
        return;
    const size_t nc = (size_t)b->n[2];
    for (int i = 0; i < b->n[0]; i++) {
        if (b->hit[i + (size_t)b->n[0] * j])
            continue;
        for (int d = 0; d < 8; d++) {
            const int di = (int[]){ -1, 1, 0, 0, -1, -1, 1, 1 }[d];
            const int dj = (int[]){ 0, 0, -1, 1, -1, 1, -1, 1 }[d];
            const int x = i + di, y = j + dj;
            if (x < 0 || y < 0 || x >= b->n[0] || y >= b->n[1] || !b->hit[x + (size_t)b->n[0] * y])
                continue;
            memcpy(b->grid + nc * (i + (size_t)b->n[0] * j),
                   b->grid + nc * (x + (size_t)b->n[0] * y), nc * sizeof *b->grid);
            break;
        }
    }
}

/* The deep map's axes, extent and size for the box and light of ks. */
static void deep_layout(const nb_kscene *ks, const nb_klevel *l0, deep_bake *b)
{
    nb_deep_frame(ks->light_dir, b->e);
    b->h = INFINITY;
    double diag = 0;
    for (int a = 0; a < 3; a++) {
        b->h = fmin(b->h, (ks->bmax[a] - ks->bmin[a]) / l0->n[a]);
        diag += (ks->bmax[a] - ks->bmin[a]) * (ks->bmax[a] - ks->bmin[a]);
    }
    /* level 0's smallest texel, or up to twice it where the view step is
     * longer (the box's diagonal over N): a finer map than the view ray's
     * step changes its error little and costs its rebuild 4-7 times
     * (docs/measurements.md, "The deep map's texel") */
    b->h = fmax(b->h, fmin(2 * b->h, sqrt(diag) / (ks->steps > 0 ? ks->steps : 1)));
    double lo[3] = { INFINITY, INFINITY, INFINITY }, hi[3] = { -INFINITY, -INFINITY, -INFINITY };
    for (int c = 0; c < 8; c++)
        for (int k = 0; k < 3; k++) {
            double x = 0;
            for (int a = 0; a < 3; a++)
                x += (c >> a & 1 ? ks->bmax[a] : ks->bmin[a]) * b->e[k][a];
            lo[k] = fmin(lo[k], x), hi[k] = fmax(hi[k], x);
        }
    const double span[3] = { hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2] };
    nb_deep_size(span, &b->h, b->n);
    memcpy(b->lo, lo, sizeof lo);
}

/* The texels a deep map of b's texel size needs at most, whatever the light
 * direction (footprint.h). */
static size_t deep_room(const nb_kscene *ks, const deep_bake *b)
{
    double ext[3];
    for (int a = 0; a < 3; a++)
        ext[a] = ks->bmax[a] - ks->bmin[a];
    return (size_t)nb_deep_room(ext, b->h);
}

/* A light volume and computed occlusion are dense over level 0's texels
 * (with the mask of texels near density): for a volume kept as bricks
 * (nb_volume_request.bricks) whose box is mostly empty, refused once that
 * would pass 256 MiB and four times the bricks. */
static nb_status dense_room(const nb_scene *s, const char *what, nb_err *err)
{
    int nl;
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    nb_volume_info vi;
    nb_volume_get_info(s->volume, &vi);
    const double texels = (double)l0->n[0] * l0->n[1] * l0->n[2], bytes = 5.0 * texels;
    if (!l0->brick || nb_dense_light_allowed(texels, vi.stored))
        return NB_OK;
    return nb_fail(err, NB_ERR_NOMEM,
                   "%s: kept as bricks (%.3g of the %.3g texels of its box stored), but %s is "
                   "dense over its box: %.1f GiB; --light march or --light deep render it",
                   vi.name, vi.stored, (double)l0->n[0] * l0->n[1] * l0->n[2], what,
                   bytes / (1 << 30));
}

/* ---- building and attaching ----------------------------------------------- */

static nb_status cancelled(const nb_bake *b, nb_err *err)
{
    return atomic_load(b->cancel) ? nb_fail(err, NB_CANCELLED, "the frame was cancelled") : NB_OK;
}

/* The light volume: a light ray from each of level 0's texel centres near
 * density (all of them without skipping), into grid. */
static nb_status bake_volume(const nb_bake *b, const nb_scene *s, const nb_kscene *ks, float *grid,
                             nb_err *err)
{
    int nl;
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    /* the bake's rays start by density and mostly stay in it: the occupancy
     * checks cost more than the fetches they save (AVX-512: 13.7-14.6
     * against 11.5-12.9 ms, 640 x 480 stage 5, the same depths), so its
     * scene has none */
    nb_kscene dense = *ks;
    for (int i = 0; i < dense.nlevels; i++)
        dense.level[i].occ = NULL;
    light_bake lb = {
        .ks = &dense, .kernel = b->kernel, .l0 = l0, .grid = grid, .cancel = b->cancel
    };
    nb_status st = b->skip ? nb_volume_near(s->volume, &lb.near, err) : NB_OK;
    if (st != NB_OK)
        return st;
    nb_pool_run(b->pool, bake_slice, &lb, l0->n[2]);
    return cancelled(b, err);
}

/* The deep map of layout db into grid: its columns, then the dilation. */
static nb_status bake_deep(const nb_bake *b, deep_bake *db, float *grid, nb_err *err)
{
    db->grid = grid;
    if (!(db->hit = nb_malloc((size_t)db->n[0] * db->n[1])))
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the deep shadow map");
    nb_pool_run(b->pool, bake_deep_row, db, db->n[1]);
    nb_pool_run(b->pool, dilate_deep_row, db, db->n[1]);
    nb_free(db->hit);
    db->hit = NULL;
    return cancelled(b, err);
}

/* The deep map of layout db, its texels in grid, as the kernels' light. */
static void attach_deep(nb_kscene *ks, const deep_bake *db, const float *grid)
{
    nb_klevel *l = &ks->light;
    memset(l, 0, sizeof *l);
    for (int a = 0; a < 3; a++) { /* texel axis 0 along the light, 1 and 2 across */
        const int ax = (a + 2) % 3;
        l->n[a] = db->n[ax];
        l->scale[a] = 1;
        for (int c = 0; c < 3; c++)
            ks->light_xf[a][c] = db->e[ax][c] / db->h;
        ks->light_xf[a][3] = -db->lo[ax] / db->h;
    }
    l->vscale = 1.0;
    l->f = grid;
    nb_klevel_prepare(l);
    for (int a = 0; a < 3; a++)
        for (int c = 0; c < 4; c++)
            ks->flight_xf[a][c] = (float)ks->light_xf[a][c];
    ks->light_path = NB_KLIGHT_DEEP;
}

nb_status nb_bake_light(const nb_bake *b, const nb_scene *s, nb_kscene *ks, nb_entry *e, double *ms,
                        nb_err *err)
{
    *ms = 0;
    ks->light_path = NB_KLIGHT_MARCH;
    if (s->light == NB_LIGHT_MARCH || !nb_stage_scatters(s->mode))
        return NB_OK;
    int nl;
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    const int deep = s->light == NB_LIGHT_DEEP;
    deep_bake db = { .ks = ks, .kernel = b->kernel, .cancel = b->cancel };
    if (deep)
        deep_layout(ks, l0, &db);
    nb_key k = { 0 };
    nb_key_light(&k, s);
    if (nb_cached_stale(&e->c, &k)) {
        nb_status room_st = deep ? NB_OK : dense_room(s, "a light volume", err);
        if (room_st != NB_OK)
            return room_st;
        const double t0 = nb_clock_ms();
        const size_t n =
            deep ? (size_t)db.n[0] * db.n[1] * db.n[2] : (size_t)l0->n[0] * l0->n[1] * l0->n[2];
        /* a deep map: room for any light direction's, so that a turning
         * light does not allocate (and fault in) a new grid each time it
         * grows; pages it never uses cost nothing */
        const size_t any = deep ? deep_room(ks, &db) : 0, room = any > n ? any : n;
        if (!nb_entry_room(e, n * sizeof(float), room * sizeof(float)))
            return nb_fail(err, NB_ERR_NOMEM, "out of memory for the light volume (%zu MiB)",
                           (n * sizeof(float)) >> 20);
        nb_status st = deep ? bake_deep(b, &db, e->buf, err) : bake_volume(b, s, ks, e->buf, err);
        if (st != NB_OK) { /* half baked: not kept */
            nb_cached_drop(&e->c);
            return st;
        }
        *ms = nb_clock_ms() - t0;
    }
    if (deep) {
        attach_deep(ks, &db, e->buf);
    } else {
        ks->light = level0_grid(ks, e->buf);
        ks->light_path = NB_KLIGHT_VOLUME;
    }
    return NB_OK;
}

/* The computed occlusion into e's buffer: NB_AO_DIRECTIONS light bakes. */
static nb_status bake_ao(const nb_bake *b, const nb_scene *s, const nb_kscene *ks, nb_entry *e,
                         nb_err *err)
{
    int nl;
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    const size_t n = (size_t)l0->n[0] * l0->n[1] * l0->n[2];
    ao_bake ab = { .ndirs = NB_AO_DIRECTIONS,
                   .kernel = b->kernel,
                   .l0 = l0,
                   .sigma = (float)(s->absorption[0] + s->scattering[0]),
                   .cancel = b->cancel };
    nb_kscene *dirs = NULL;
    nb_status st = dense_room(s, "computed ambient occlusion", err);
    if (st == NB_OK)
        st = nb_volume_near(s->volume, &ab.near, err);
    if (st != NB_OK)
        return st;
    if (!nb_entry_room(e, n * sizeof(float), n * sizeof(float)) ||
        !(dirs = nb_malloc(NB_AO_DIRECTIONS * sizeof *dirs)))
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for ambient occlusion");
    for (int d = 0; d < NB_AO_DIRECTIONS; d++) {
        dirs[d] = *ks;
        ao_direction(d, NB_AO_DIRECTIONS, dirs[d].light_dir);
        dirs[d].light_steps = NB_AO_STEPS;
        dirs[d].step_integral = 0;
        dirs[d].shadow_lod = 0;
        nb_kscene_prepare(&dirs[d]);
    }
    ab.dirs = dirs;
    ab.grid = e->buf;
    nb_pool_run(b->pool, ao_slice, &ab, l0->n[2]);
    nb_free(dirs);
    return cancelled(b, err);
}

nb_status nb_bake_ao(const nb_bake *b, const nb_scene *s, nb_kscene *ks, nb_entry *e, double *ms,
                     nb_err *err)
{
    *ms = 0;
    ks->ao = 0;
    if (s->ambient_occlusion == NB_AO_OFF || !nb_stage_ambient(s->mode))
        return NB_OK;
    if (s->ambient_occlusion == NB_AO_GRID) {
        int nl;
        ks->ao_level = nb_volume_levels(s->ao_volume, &nl)[0];
        ks->ao_level.pack = NULL;
        ks->ao_level.occ = NULL;
        nb_klevel_prepare(&ks->ao_level);
        ks->ao = 1;
        return NB_OK;
    }
    nb_key k = { 0 };
    nb_key_ao(&k, s);
    if (nb_cached_stale(&e->c, &k)) {
        const double t0 = nb_clock_ms();
        nb_status st = bake_ao(b, s, ks, e, err);
        if (st != NB_OK) {
            nb_cached_drop(&e->c);
            return st;
        }
        *ms = nb_clock_ms() - t0;
    }
    ks->ao_level = level0_grid(ks, e->buf);
    ks->ao = 1;
    return NB_OK;
}
