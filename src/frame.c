/* frame.c: the renderer: what it keeps between frames, frame set-up, and
 * the tiles its workers render.
 *
 * DESIGN
 * - Set-up (calling thread): check the scene, bring the cache up to date
 *   (below), set up the camera once.
 * - Execution (pool workers): a task is one tile, S x S pixels in scanline
 *   order of tiles (every tile, or the subset nb_render_extras.tiles names:
 *   another process renders the rest); per row of the tile, spans of up to
 *   NB_SPAN_MAX pixels
 *   get their rays and box intervals here (one Embree packet of 16, or the
 *   double slab test for the reference kernel) and go to the kernel chosen
 *   at create time (kernels/dispatch.c).
 * - Each worker writes only its own nb_worker (counters, scratch), which
 *   are summed after the frame: no atomics on the hot path.
 * - Each pixel is a function of the scene and its own coordinates only, and
 *   each is written by exactly one task: the image cannot depend on the
 *   thread count, the tile size or the order tiles are taken in.
 *
 * THE CACHE: what outlives a frame, and what invalidates it
 * Each entry is made from some of the scene's inputs and kept with their
 * key; a frame whose key differs rebuilds the entry, one whose key is the
 * same reuses it.  Nothing else invalidates an entry.
 *
 *   entry    key                                   holds
 *   boxes    the volume (its serial number)        Embree's scene of the box
 *   kscene   the volume, and every scene field     the kernels' scene: mip
 *            but the camera, the size and spp      levels, medium, light
 *   accum    every scene field but spp             the sum of the passes so
 *                                                  far (nb_render_extras
 *                                                  .accumulate), their count
 *   ao       the volume and sigma_t of channel 0   computed ambient occlusion
 *            (--ambient-occlusion compute)         at level 0's texel centres
 *   light    the light path, the volume, the       the light volume (its
 *            light direction, the shadow level     depths at level 0's texel
 *            and, for --light volume, M (not the   centres) or the deep
 *            medium: depths are in units of        shadow map
 *            sigma_t; not the camera)
 *
 * The occupancy map is the volume's own (volume.c), made at load.
 * Keys use the volume's serial number, not its address, so a volume freed
 * and another made at the same address is a miss.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <threads.h>
#include <unistd.h>

#include "internal.h"
#include "nimbus_test.h"
#include "pool.h"
#include "rayq.h"

_Static_assert((int)NB_LOD_MAX <= (int)NB_MAX_LEVELS, "shadow LOD range within the mip levels");

struct nb_renderer {
    nb_pool *pool;
    const nb_kernel *kernel;
    nb_rayq *rayq;          /* NULL for the reference, which uses the slab test */
    int tile;
    nb_worker *workers;     /* one per pool thread (at least one), 64-aligned   */
    int nworkers;
    nb_cached boxes;        /* rayq's box: see THE CACHE                         */
    nb_cached kscene;
    nb_kscene *ks;          /* kscene's value                                    */
    int pack;               /* level 0 through the texel pack (the kernel reads
                               it, and $NIMBUS_NO_PACK is not set)               */
    int skip;               /* skip empty bricks ($NIMBUS_NO_SKIP is not set)    */
    nb_sequence sequence;   /* the progressive sequence ($NIMBUS_SEQUENCE)       */
    double jensen;          /* the passes' light gain: < 0 measured per scene
                               (nb_light_jensen_gain), else $NIMBUS_JENSEN's  */
    nb_cached accum;        /* the accumulated passes: see THE CACHE             */
    nb_cached light;        /* the light volume: see THE CACHE                   */
    nb_cached ao;           /* computed ambient occlusion: see THE CACHE         */
    float *ao_grid;         /* its values, level 0's texel count                 */
    size_t ao_cap;
    float *light_grid;      /* its depths, level 0's texel count                 */
    size_t light_cap;       /* floats light_grid has room for                    */
    double *accum_sum;      /* width * height * 4 sums                           */
    size_t accum_cap;       /* doubles accum_sum has room for                    */
    int accum_passes;       /* passes in accum_sum                               */
    nb_frame_stats last;
    atomic_int cancel;      /* nb_renderer_cancel                                */
};

/* ---- keys -------------------------------------------------------------- */

void nb_key_add(nb_key *k, const double *v, int n)
{
    for (int i = 0; i < n; i++) {
        if (k->n >= NB_KEY_MAX) { /* too long to hold: it will match nothing */
            k->n = NB_KEY_MAX + 1;
            return;
        }
        k->v[k->n++] = v[i];
    }
}

int nb_cached_stale(nb_cached *c, const nb_key *k)
{
    if (c->valid && k->n <= NB_KEY_MAX && c->key.n == k->n &&
        !memcmp(c->key.v, k->v, (size_t)k->n * sizeof *k->v))
        return 0;
    c->key = *k;
    c->valid = 1;
    c->builds++;
    return 1;
}

void nb_cached_drop(nb_cached *c)
{
    c->valid = 0;
}

static void key_volume(nb_key *k, const nb_scene *s)
{
    double serial = (double)nb_volume_serial(s->volume);
    nb_key_add(k, &serial, 1);
}

int nb_scene_passes(const nb_scene *s, const nb_render_extras *ex)
{
    return s->spp > 1 || (ex && ex->accumulate);
}

/* Every field the kernels' scene is made from (nb_kscene_setup), the light
 * path and the occlusion (attached to it each frame), and whether passes
 * are averaged. */
static void key_kscene(nb_key *k, const nb_scene *s, int passes)
{
    key_volume(k, s);
    const double ints[5] = { s->mode, s->steps, s->light_steps, s->composite, passes };
    nb_key_add(k, ints, 5);
    nb_key_add(k, &s->min_transmittance, 1);
    const double paths[3] = { s->light, s->ambient_occlusion,
                              s->ao_volume ? (double)nb_volume_serial(s->ao_volume) : 0 };
    nb_key_add(k, paths, 3);
    nb_key_add(k, s->absorption, 3);
    nb_key_add(k, s->scattering, 3);
    nb_key_add(k, s->light_color, 3);
    nb_key_add(k, s->ambient, 3);
    nb_key_add(k, s->background, 3);
    nb_key_add(k, s->light_dir, 3);
    nb_key_add(k, &s->shadow_lod, 1);
}

/* Every field of the scene but spp: what an accumulated pass depends on. */
static void key_accum(nb_key *k, const nb_scene *s)
{
    key_kscene(k, s, 1);
    const double cam[6] = { s->width, s->height, s->distance, s->pitch, s->yaw, s->fov };
    nb_key_add(k, cam, 6);
}

/* ---- the renderer ---------------------------------------------------------- */

/* "auto", then every kernel of the build (dispatch.c's table), filled once. */
static const char *kernel_names[8];
static once_flag kernel_names_once = ONCE_FLAG_INIT;

static void fill_kernel_names(void)
{
    int n = 0;
    kernel_names[n++] = "auto";
    for (const nb_kernel *const *k = nb_kernels_built(); *k && n < 7; k++)
        kernel_names[n++] = (*k)->name;
}

const char *const *nb_kernel_names(void)
{
    call_once(&kernel_names_once, fill_kernel_names);
    return kernel_names;
}

int nb_kernel_runs_here(const char *name)
{
    return nb_kernel_find(name, NULL) != NULL;
}

const char *nb_kernel_auto(void)
{
    return nb_kernel_find("auto", NULL)->name;
}

/* A debug switch: set, and not "0". */
static int env_set(const char *name)
{
    const char *v = getenv(name);
    return v && *v && strcmp(v, "0");
}

nb_status nb_renderer_create(const nb_renderer_desc *d, nb_renderer **out, nb_err *err)
{
    *out = NULL;
    int threads = d->threads;
    if (threads < 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        threads = n < 1 ? 1 : n > NB_THREADS_MAX ? NB_THREADS_MAX : (int)n;
    }
    if (threads > NB_THREADS_MAX)
        return nb_fail(err, NB_ERR_ARG, "threads must be -1..%d (got %d)", NB_THREADS_MAX,
                       d->threads);
    int tile = d->tile ? d->tile : NB_TILE_DEFAULT;
    if (tile < 1 || tile > NB_TILE_MAX)
        return nb_fail(err, NB_ERR_ARG, "tile must be 1..%d (got %d)", NB_TILE_MAX, d->tile);
    const char *name = d->kernel ? d->kernel : getenv("NIMBUS_KERNEL");
    if (!name || !*name)
        name = "auto";
    const char *why = "unknown";
    const nb_kernel *k = nb_kernel_find(name, &why);
    if (!k)
        return nb_fail(err, NB_ERR_ARG, "kernel '%s'%s: %s", name,
                       d->kernel ? "" : " (from NIMBUS_KERNEL)", why);
    nb_renderer *r = nb_calloc(1, sizeof *r);
    if (!r)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the renderer");
    r->kernel = k;
    r->tile = tile;
    if ((r->sequence = nb_sequence_from_env()) == NB_SEQ_UNKNOWN) {
        nb_free(r);
        return nb_fail(err, NB_ERR_ARG, "NIMBUS_SEQUENCE='%s': use halton, antithetic, golden "
                       "or random", getenv("NIMBUS_SEQUENCE"));
    }
    r->jensen = -1;
    const char *jv = getenv("NIMBUS_JENSEN");
    if (jv && *jv) {
        const int off = !strcmp(jv, "off");
        char *end;
        r->jensen = off ? 0 : strtod(jv, &end);
        if (!off && (*end || !(r->jensen >= 0 && r->jensen <= 1))) {
            nb_free(r);
            return nb_fail(err, NB_ERR_ARG, "NIMBUS_JENSEN='%s': use off or a gain in [0, 1]", jv);
        }
    }
    r->pack = k->reads_pack && !env_set("NIMBUS_NO_PACK");
    r->skip = !d->no_skip && !env_set("NIMBUS_NO_SKIP");
    r->nworkers = threads > 0 ? threads : 1;
    nb_status s = NB_OK;
    if (!(r->workers = nb_calloc64((size_t)r->nworkers, sizeof *r->workers)) ||
        !(r->ks = nb_malloc(sizeof *r->ks)))
        s = nb_fail(err, NB_ERR_NOMEM, "out of memory for the renderer");
    for (int i = 0; s == NB_OK && i < r->nworkers; i++) {
        r->workers[i].index = i;
        r->workers[i].rng = 0x9e3779b97f4a7c15ull * (uint64_t)(i + 1);
    }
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
    nb_free(r->workers);
    nb_free(r->ks);
    nb_free(r->accum_sum);
    nb_free(r->light_grid);
    nb_free(r->ao_grid);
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

void nb_renderer_cache_counts(const nb_renderer *r, nb_cache_counts *c)
{
    c->boxes = r->boxes.builds;
    c->kscene = r->kscene.builds;
    c->light = r->light.builds;
}

const void *nb_renderer_worker_at(const nb_renderer *r, int i, size_t *size)
{
    *size = sizeof *r->workers;
    return i >= 0 && i < r->nworkers ? &r->workers[i] : NULL;
}

nb_status nb_kscene_setup(const nb_scene *s, nb_kscene *ks, int with_pack, nb_err *err)
{
    memset(ks, 0, sizeof *ks);
    nb_volume_info vi;
    nb_volume_get_info(s->volume, &vi);
    ks->mode = s->mode;
    ks->physical = s->composite == NB_COMPOSITE_PHYSICAL;
    ks->steps = s->steps;
    ks->light_steps = s->light_steps;
    double unit_light[3];
    nb_unit(s->light_dir, unit_light); /* nb_scene_validate: not zero */
    for (int c = 0; c < 3; c++) {
        ks->bmin[c] = vi.bbox_min[c];
        ks->bmax[c] = vi.bbox_max[c];
        ks->sigma_a[c] = s->absorption[c];
        ks->sigma_s[c] = s->scattering[c];
        ks->sigma_t[c] = s->absorption[c] + s->scattering[c];
        ks->light_dir[c] = unit_light[c];
        ks->light_color[c] = s->light_color[c];
        ks->ambient[c] = s->ambient[c];
        ks->background[c] = s->background[c];
    }
    ks->chromatic = ks->sigma_t[0] != ks->sigma_t[1] || ks->sigma_t[1] != ks->sigma_t[2] ||
                    ks->sigma_s[0] != ks->sigma_s[1] || ks->sigma_s[1] != ks->sigma_s[2];
    ks->shadow_lod = s->shadow_lod;
    ks->min_transmittance = s->min_transmittance;
    const nb_klevel *lv = nb_volume_levels(s->volume, &ks->nlevels);
    memcpy(ks->level, lv, (size_t)ks->nlevels * sizeof *lv);
    ks->level[0].pack = NULL;
    nb_kscene_prepare(ks);
    return with_pack ? nb_volume_pack(s->volume, &ks->level[0].pack, err) : NB_OK;
}

/* ---- the light volume ------------------------------------------------------ */

/* The light volume's inputs: the path, the volume, the light, the shadow
 * level, and M for `volume` (a deep map does not depend on it). */
static void key_light(nb_key *k, const nb_scene *s)
{
    key_volume(k, s);
    const double path[2] = { s->light, s->light == NB_LIGHT_VOLUME ? s->light_steps : 0 };
    nb_key_add(k, path, 2);
    nb_key_add(k, s->light_dir, 3);
    nb_key_add(k, &s->shadow_lod, 1);
}

enum { BAKE_BATCH = 64 };

/* A batch of level 0's texel centres: their world points, and their
 * indices in the grid. */
typedef struct texel_batch {
    int n;
    float pts[BAKE_BATCH][3];
    size_t at[BAKE_BATCH];
} texel_batch;

/* Calls fn on slice z's texel centres where near is set (all of them when
 * near is NULL), BAKE_BATCH at a time; every texel of the slice is first
 * set to `rest` in grid, the value the others keep. */
/* Texel c's centre on axis a of level l (x = p scale + offset). */
static float texel_centre(const nb_klevel *l, int a, int c)
{
    return (float)((c - l->offset[a]) / l->scale[a]);
}

static void each_near_texel(const nb_klevel *l, const uint8_t *near, int z, float *grid,
                            float rest, void (*fn)(const void *ctx, texel_batch *t),
                            const void *ctx)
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
    const nb_klevel *l0;    /* level 0 of the volume                          */
    const uint8_t *near;    /* nb_volume_near, or NULL (skipping off): all    */
    float *grid;
    const atomic_int *cancel; /* nb_renderer_cancel: M light steps a texel can
                                 be seconds a slice */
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
    l.u8 = NULL, l.pack = NULL, l.occ = NULL;
    l.f = f;
    l.vscale = 1.0, l.fvscale = 1.0f;
    return l;
}

/* ---- ambient occlusion ---------------------------------------------------- */

typedef struct ao_bake {
    const nb_kscene *dirs;  /* one kernels' scene per direction: its light */
    int ndirs;
    const nb_kernel *kernel;
    const nb_klevel *l0;
    const uint8_t *near;
    float sigma;            /* sigma_t of channel 0 */
    float *grid;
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
    each_near_texel(b->l0, b->near, z, b->grid, 1.0f, ao_batch, b);
}

/* Direction k of n, a spherical Fibonacci set: even over the sphere. */
static void ao_direction(int k, int n, double d[3])
{
    const double z = 1 - (2 * k + 1.0) / n, r = sqrt(1 - z * z);
    const double phi = k * 2.39996322972865332; /* the golden angle */
    d[0] = r * cos(phi), d[1] = r * sin(phi), d[2] = z;
}

/* Ambient occlusion for s, attached to the kernels' scene: the grid's own
 * level, or the computed one (rebuilt when its key changed); *ms gets the
 * compute time, 0 when the kept one served. */
static nb_status ao_ready(nb_renderer *r, const nb_scene *s, double *ms, nb_err *err)
{
    *ms = 0;
    nb_kscene *ks = r->ks;
    ks->ao = 0;
    if (s->ambient_occlusion == NB_AO_OFF || s->mode < 6)
        return NB_OK;
    int nl;
    if (s->ambient_occlusion == NB_AO_GRID) {
        ks->ao_level = nb_volume_levels(s->ao_volume, &nl)[0];
        ks->ao_level.pack = NULL;
        ks->ao_level.occ = NULL;
        nb_klevel_prepare(&ks->ao_level);
        ks->ao = 1;
        return NB_OK;
    }
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    nb_key k = { 0 };
    key_volume(&k, s);
    const double sigma = s->absorption[0] + s->scattering[0];
    nb_key_add(&k, &sigma, 1);
    if (nb_cached_stale(&r->ao, &k)) {
        const double t0 = nb_clock_ms();
        const size_t n = (size_t)l0->n[0] * l0->n[1] * l0->n[2];
        ao_bake b = { .ndirs = NB_AO_DIRECTIONS, .kernel = r->kernel, .l0 = l0,
                      .sigma = (float)sigma };
        nb_kscene *dirs = NULL;
        nb_status st = nb_volume_near(s->volume, &b.near, err);
        if (st == NB_OK && n > r->ao_cap) {
            nb_free(r->ao_grid);
            r->ao_cap = 0;
            if ((r->ao_grid = nb_malloc_large(n * sizeof *r->ao_grid)))
                r->ao_cap = n;
        }
        if (st == NB_OK && (!r->ao_grid || !(dirs = nb_malloc(NB_AO_DIRECTIONS * sizeof *dirs))))
            st = nb_fail(err, NB_ERR_NOMEM, "out of memory for ambient occlusion");
        if (st != NB_OK) {
            nb_free(dirs);
            nb_cached_drop(&r->ao);
            return st;
        }
        for (int d = 0; d < NB_AO_DIRECTIONS; d++) {
            dirs[d] = *ks;
            ao_direction(d, NB_AO_DIRECTIONS, dirs[d].light_dir);
            dirs[d].light_steps = NB_AO_STEPS;
            dirs[d].step_integral = 0;
            dirs[d].shadow_lod = 0;
            nb_kscene_prepare(&dirs[d]);
        }
        b.dirs = dirs;
        b.grid = r->ao_grid;
        nb_pool_run(r->pool, ao_slice, &b, l0->n[2]);
        nb_free(dirs);
        *ms = nb_clock_ms() - t0;
    }
    ks->ao_level = level0_grid(ks, r->ao_grid);
    ks->ao = 1;
    return NB_OK;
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
    float *grid;              /* column (i, j) at grid + n[2] (i + n[0] j), its
                                 texel k (k h along L from lo) contiguous: the
                                 level's axis 0 is L, 1 and 2 are e[0], e[1]  */
    uint8_t *hit;             /* per column: it crosses the box               */
    int n[3];
    double h, e[3][3], lo[3]; /* e[0], e[1] across, e[2] = L; lo: the grid's origin */
} deep_bake;

enum { DEEP_BATCH = 256, DEEP_TEXELS_MAX = 1 << 27 };

/* Task j: the columns (i, j), i = 0 .. n[0] - 1.  Samples k h along a
 * column inside the box's interval [t0, t1]; the depth at the top sample
 * is its density times the distance to t1, trapezoids between samples,
 * and below the last one the depth grows by its density to t0 and stays. */
static void bake_deep_row(void *ctx, int j, int worker)
{
    (void)worker;
    const deep_bake *b = ctx;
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
        if (k0 > k1) { /* a chord shorter than a texel: its midpoint */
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
    const double *L = ks->light_dir;
    int least = 0; /* the axis L leans on least: a helper for e1 */
    for (int a = 1; a < 3; a++)
        least = fabs(L[a]) < fabs(L[least]) ? a : least;
    double u[3] = { 0, 0, 0 }, e1[3], n1 = 0;
    u[least] = 1;
    for (int a = 0; a < 3; a++) {
        e1[a] = L[(a + 1) % 3] * u[(a + 2) % 3] - L[(a + 2) % 3] * u[(a + 1) % 3];
        n1 += e1[a] * e1[a];
    }
    for (int a = 0; a < 3; a++) {
        b->e[0][a] = e1[a] / sqrt(n1);
        b->e[2][a] = L[a];
    }
    for (int a = 0; a < 3; a++)
        b->e[1][a] = L[(a + 1) % 3] * b->e[0][(a + 2) % 3] - L[(a + 2) % 3] * b->e[0][(a + 1) % 3];
    b->h = INFINITY;
    for (int a = 0; a < 3; a++)
        b->h = fmin(b->h, (ks->bmax[a] - ks->bmin[a]) / l0->n[a]);
    double lo[3] = { INFINITY, INFINITY, INFINITY }, hi[3] = { -INFINITY, -INFINITY, -INFINITY };
    for (int c = 0; c < 8; c++)
        for (int k = 0; k < 3; k++) {
            double x = 0;
            for (int a = 0; a < 3; a++)
                x += (c >> a & 1 ? ks->bmax[a] : ks->bmin[a]) * b->e[k][a];
            lo[k] = fmin(lo[k], x), hi[k] = fmax(hi[k], x);
        }
    for (;;) { /* coarser when the map would be too large */
        double count = 1;
        for (int k = 0; k < 3; k++) {
            b->n[k] = (int)ceil((hi[k] - lo[k]) / b->h) + 1;
            count *= b->n[k];
        }
        if (count <= DEEP_TEXELS_MAX)
            break;
        b->h *= 1.25;
    }
    memcpy(b->lo, lo, sizeof lo);
}

/* The texels a deep map of b's texel size needs at most, whatever the light
 * direction: at most the box's diagonal across, on each axis. */
static size_t deep_room(const nb_kscene *ks, const deep_bake *b)
{
    double diag = 0;
    for (int a = 0; a < 3; a++)
        diag += (ks->bmax[a] - ks->bmin[a]) * (ks->bmax[a] - ks->bmin[a]);
    const double side = ceil(sqrt(diag) / b->h) + 1, room = side * side * side;
    return room < DEEP_TEXELS_MAX ? (size_t)room : DEEP_TEXELS_MAX;
}

/* The light volume for s (rebuilt when its key changed), attached to the
 * kernels' scene; *ms gets the build time, 0 when the kept one served. */
static nb_status light_ready(nb_renderer *r, const nb_scene *s, double *ms, nb_err *err)
{
    *ms = 0;
    nb_kscene *ks = r->ks;
    ks->light_grid = 0;
    if (s->light == NB_LIGHT_MARCH || s->mode < 5)
        return NB_OK;
    int nl;
    const nb_klevel *l0 = nb_volume_levels(s->volume, &nl);
    const int deep = s->light == NB_LIGHT_DEEP;
    deep_bake db = { .ks = ks, .kernel = r->kernel };
    if (deep)
        deep_layout(ks, l0, &db);
    nb_key k = { 0 };
    key_light(&k, s);
    if (nb_cached_stale(&r->light, &k)) {
        const double t0 = nb_clock_ms();
        const size_t n = deep ? (size_t)db.n[0] * db.n[1] * db.n[2]
                              : (size_t)l0->n[0] * l0->n[1] * l0->n[2];
        if (n > r->light_cap) {
            /* a deep map: room for any light direction's, so that a turning
             * light does not allocate (and fault in) a new grid each time
             * it grows; pages it never uses cost nothing */
            size_t room = deep ? deep_room(ks, &db) : n;
            room = room > n ? room : n;
            nb_free(r->light_grid);
            r->light_cap = 0;
            if (!(r->light_grid = nb_malloc_large(room * sizeof *r->light_grid)))
                r->light_grid = nb_malloc_large((room = n) * sizeof *r->light_grid);
            if (!r->light_grid) {
                nb_cached_drop(&r->light);
                return nb_fail(err, NB_ERR_NOMEM, "out of memory for the light volume (%zu MiB)",
                               (n * sizeof(float)) >> 20);
            }
            r->light_cap = room;
        }
        if (deep) {
            db.grid = r->light_grid;
            if (!(db.hit = nb_malloc((size_t)db.n[0] * db.n[1]))) {
                nb_cached_drop(&r->light);
                return nb_fail(err, NB_ERR_NOMEM, "out of memory for the deep shadow map");
            }
            nb_pool_run(r->pool, bake_deep_row, &db, db.n[1]);
            nb_pool_run(r->pool, dilate_deep_row, &db, db.n[1]);
            nb_free(db.hit);
        } else {
            /* the bake's rays start by density and mostly stay in it: the
             * occupancy checks cost more than the fetches they save (AVX-512:
             * 13.7-14.6 against 11.5-12.9 ms, 640 x 480 stage 5, the same
             * depths), so its scene has none */
            nb_kscene dense = *ks;
            for (int i = 0; i < dense.nlevels; i++)
                dense.level[i].occ = NULL;
            light_bake b = { .ks = &dense, .kernel = r->kernel, .l0 = l0, .grid = r->light_grid,
                             .cancel = &r->cancel };
            nb_status st = r->skip ? nb_volume_near(s->volume, &b.near, err) : NB_OK;
            if (st != NB_OK) {
                nb_cached_drop(&r->light);
                return st;
            }
            nb_pool_run(r->pool, bake_slice, &b, l0->n[2]);
            if (atomic_load(&r->cancel)) { /* half baked: not kept */
                nb_cached_drop(&r->light);
                return nb_fail(err, NB_CANCELLED, "the frame was cancelled");
            }
        }
        *ms = nb_clock_ms() - t0;
    }
    if (deep) {
        nb_klevel *l = &ks->light;
        memset(l, 0, sizeof *l);
        for (int a = 0; a < 3; a++) { /* texel axis 0 along the light, 1 and 2 across */
            const int ax = (a + 2) % 3;
            l->n[a] = db.n[ax];
            l->scale[a] = 1;
            for (int c = 0; c < 3; c++)
                ks->light_xf[a][c] = db.e[ax][c] / db.h;
            ks->light_xf[a][3] = -db.lo[ax] / db.h;
        }
        l->vscale = 1.0;
        l->f = r->light_grid;
        nb_klevel_prepare(l);
        for (int a = 0; a < 3; a++)
            for (int c = 0; c < 4; c++)
                ks->flight_xf[a][c] = (float)ks->light_xf[a][c];
        ks->light_grid = 2;
        return NB_OK;
    }
    ks->light = level0_grid(ks, r->light_grid);
    ks->light_grid = 1;
    return NB_OK;
}

/* Brings every cache entry up to date for scene s (see THE CACHE). */
static nb_status update_cache(nb_renderer *r, const nb_scene *s, int passes, nb_err *err)
{
    nb_key k = { 0 };
    key_kscene(&k, s, passes);
    nb_status st;
    if (nb_cached_stale(&r->kscene, &k)) {
        if ((st = nb_kscene_setup(s, r->ks, r->pack, err)) != NB_OK) {
            nb_cached_drop(&r->kscene);
            return st;
        }
        r->ks->step_integral = passes;
        if (passes && s->mode >= 5 && s->light == NB_LIGHT_MARCH && s->light_steps % 2 == 0)
            nb_kscene_jensen(r->ks, r->jensen >= 0 ? r->jensen : nb_light_jensen_gain(r->ks));
        if (!r->skip)
            for (int i = 0; i < r->ks->nlevels; i++)
                r->ks->level[i].occ = NULL;
    }
    if (!r->rayq)
        return NB_OK;
    k.n = 0;
    key_volume(&k, s);
    if (!nb_cached_stale(&r->boxes, &k))
        return NB_OK;
    st = nb_rayq_set_boxes(r->rayq, 1, (const double(*)[3])r->ks->bmin,
                                     (const double(*)[3])r->ks->bmax, err);
    if (st != NB_OK)
        nb_cached_drop(&r->boxes);
    return st;
}

/* ---- one frame ------------------------------------------------------------- */

typedef struct frame {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    const nb_rayq *rayq;
    nb_sequence sequence;
    int passes;                   /* per pixel in this call: 1, or spp   */
    int first_pass;               /* the sequence's index of the first   */
    double *accum;                /* NULL, or the accumulated sums       */
    int accumulated;              /* passes in accum after this frame    */
    nb_worker *workers;
    nb_camera cam;
    int rect[4];                  /* the box's footprint on screen: pixels
                                     x0 <= x < x1, y0 <= y < y1; the rays of
                                     the others miss it (footprint())    */
    float *rgba;
    int width, height, tile, tiles_x, tiles;
    const nb_render_extras *ex;   /* NULL: no trace, cost map or progress */
    double start_ms;              /* the frame's start, for the trace    */
    _Atomic uint64_t done;        /* tiles (or tile costs) finished      */
    const atomic_int *cancel;     /* the renderer's nb_renderer_cancel   */
    double progress_total;        /* tiles, or the sum of the tile costs */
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
    if (f->passes == 1 && !sum) {
        for (int i = 0; i < sp->n; i++)
            sp->view[i] = sp->light[i] = 0.5f;
        f->kernel->span(f->ks, sp, out, &w->k);
        return;
    }
    if (!sum) {
        sum = w->sum;
        memset(sum, 0, (size_t)n4 * sizeof *sum);
    }
    for (int k = f->first_pass; k < f->first_pass + f->passes; k++) {
        for (int i = 0; i < sp->n; i++)
            nb_pass_offsets(f->sequence, k, x + i, y, &sp->view[i], &sp->light[i]);
        f->kernel->span(f->ks, sp, w->pass, &w->k);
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
    const int x0 = task % f->tiles_x * f->tile, y0 = task / f->tiles_x * f->tile;
    const int x1 = x0 + f->tile < f->width ? x0 + f->tile : f->width;
    const int y1 = y0 + f->tile < f->height ? y0 + f->tile : f->height;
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
            if (w->k.cost)
                memset(w->k.cost, 0, (size_t)sp->n * sizeof *w->k.cost);
            march_span(f, w, x, y, f->rgba + 4 * at, f->accum ? f->accum + 4 * at : NULL);
        }
    if (!ex)
        return;
    if (ex->trace)
        ex->trace[task] = (nb_tile_event){ task, worker, x0, y0, x1 - x0, y1 - y0, t0 * 1e3,
                                           (nb_clock_ms() - f->start_ms) * 1e3 };
    if (ex->progress) {
        /* in whole samples (a tile's cost, at least 1), so an atomic sum */
        const uint64_t c = ex->tile_cost ? (uint64_t)ex->tile_cost[task] + 1 : 1;
        ex->progress(ex->progress_user, (double)(atomic_fetch_add(&f->done, c) + c),
                     f->progress_total);
    }
}

int nb_render_tiles(const nb_renderer *r, const nb_scene *s)
{
    return ((s->width + r->tile - 1) / r->tile) * ((s->height + r->tile - 1) / r->tile);
}

void nb_render_tile_rect(const nb_renderer *r, const nb_scene *s, int t, int rect[4])
{
    const int tx = (s->width + r->tile - 1) / r->tile;
    rect[0] = t % tx * r->tile, rect[1] = t / tx * r->tile;
    rect[2] = rect[0] + r->tile < s->width ? rect[0] + r->tile : s->width;
    rect[3] = rect[1] + r->tile < s->height ? rect[1] + r->tile : s->height;
}

/* The fraction of p's light ray to the box exit, sampled at 8 points,
 * that has density. */
static double light_share(const nb_scene *s, const double bmin[3], const double bmax[3],
                          const double L[3], const double p[3])
{
    double t0, t1;
    if (!nb_slab_ref(p, L, bmin, bmax, &t0, &t1) || !(t1 > 0))
        return 0;
    int dense = 0;
    for (int j = 0; j < 8; j++) {
        double q[3];
        for (int a = 0; a < 3; a++)
            q[a] = p[a] + (j + 0.5) / 8 * t1 * L[a];
        dense += nb_volume_sample(s->volume, 0, q) > 0;
    }
    return dense / 8.0;
}

/* The samples one ray fetches, from 32 probes along it. */
static double ray_cost(const nb_scene *s, const nb_camera *cam, const double bmin[3],
                       const double bmax[3], const double L[3], double x, double y)
{
    double o[3], d[3], t0, t1;
    nb_camera_ray_at(cam, x, y, o, d);
    if (!nb_slab_ref(o, d, bmin, bmax, &t0, &t1) || !(t1 > t0))
        return 0;
    if (s->mode <= 3)
        return 1;
    enum { PROBES = 32 };
    double view = 0, light = 0;
    for (int j = 0; j < PROBES; j++) {
        double p[3];
        for (int a = 0; a < 3; a++)
            p[a] = o[a] + (t0 + (j + 0.5) / PROBES * (t1 - t0)) * d[a];
        if (nb_volume_sample(s->volume, 0, p) > 0) {
            view += 1;
            light += s->mode >= 5 ? light_share(s, bmin, bmax, L, p) : 0;
        }
    }
    const double m = s->light == NB_LIGHT_MARCH ? s->light_steps : 1;
    /* a step with density fetches itself and, for the march, M light
     * samples times the share of the light ray that is not skipped */
    return (double)s->steps * (view + (s->light == NB_LIGHT_MARCH ? m * light : view)) / PROBES;
}

nb_status nb_render_estimate(const nb_renderer *r, const nb_scene *s, float *tile_cost,
                             nb_estimate *e, nb_err *err)
{
    e->samples = e->seconds = 0;
    if (!s->volume)
        return nb_fail(err, NB_ERR_ARG, "the scene has no volume");
    nb_status st = nb_scene_validate(s, err);
    if (st != NB_OK)
        return st;
    nb_volume_info vi;
    nb_volume_get_info(s->volume, &vi);
    nb_camera cam;
    nb_camera_setup(s, &cam);
    double L[3];
    nb_unit(s->light_dir, L);
    const int tx = (s->width + r->tile - 1) / r->tile, tiles = nb_render_tiles(r, s);
    for (int t = 0; t < tiles; t++) {
        const int x0 = t % tx * r->tile, y0 = t / tx * r->tile;
        const int x1 = x0 + r->tile < s->width ? x0 + r->tile : s->width;
        const int y1 = y0 + r->tile < s->height ? y0 + r->tile : s->height;
        /* the centre and the corners' pixels */
        const double px[5][2] = { { 0.5 * (x0 + x1), 0.5 * (y0 + y1) }, { x0 + 0.5, y0 + 0.5 },
                                  { x1 - 0.5, y0 + 0.5 }, { x0 + 0.5, y1 - 0.5 },
                                  { x1 - 0.5, y1 - 0.5 } };
        double c = 0;
        for (int k = 0; k < 5; k++)
            c += ray_cost(s, &cam, vi.bbox_min, vi.bbox_max, L, px[k][0], px[k][1]) / 5;
        c *= (double)(x1 - x0) * (y1 - y0) * s->spp;
        if (tile_cost)
            tile_cost[t] = (float)c;
        e->samples += c;
    }
    /* the light's bake, once: a light ray (M steps) per texel near density */
    if (s->mode >= 5 && s->light != NB_LIGHT_MARCH)
        e->samples += (double)vi.nx * vi.ny * vi.nz * (s->light == NB_LIGHT_VOLUME ? s->light_steps : 1);
    const int threads = r->nworkers > 0 ? r->nworkers : 1;
    /* measured here at high step counts, 2 threads: 0.13 to 0.25 G samples/s
     * a thread (avx512, stages 4-5) */
    const double rate = r->rayq ? 1.5e8 : 1e7; /* the reference has no rayq */
    e->seconds = e->samples / (rate * threads);
    return NB_OK;
}

void nb_renderer_cancel(nb_renderer *r, int on)
{
    atomic_store(&r->cancel, on != 0);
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

/* The accumulation for s: its sums (restarted when s changed), one more pass. */
static nb_status accum_ready(nb_renderer *r, const nb_scene *s, nb_err *err)
{
    nb_key k = { 0 };
    key_accum(&k, s);
    if (!nb_cached_stale(&r->accum, &k))
        return NB_OK;
    size_t n = (size_t)s->width * s->height * 4;
    if (n > r->accum_cap) {
        nb_free(r->accum_sum);
        r->accum_cap = 0;
        if (!(r->accum_sum = nb_malloc(n * sizeof *r->accum_sum))) {
            nb_cached_drop(&r->accum);
            return nb_fail(err, NB_ERR_NOMEM, "out of memory for the accumulated passes");
        }
        r->accum_cap = n;
    }
    memset(r->accum_sum, 0, n * sizeof *r->accum_sum);
    r->accum_passes = 0;
    return NB_OK;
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
    uint8_t *seen = calloc((size_t)n, 1);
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
    free(seen);
    return st;
}

nb_status nb_render_ex(nb_renderer *r, const nb_scene *s, float *rgba, const nb_render_extras *ex,
                       nb_err *err)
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
    if (st == NB_OK)
        st = update_cache(r, s, nb_scene_passes(s, ex), err);
    double light_ms = 0;
    if (st == NB_OK)
        st = light_ready(r, s, &light_ms, err);
    double ao_ms = 0;
    if (st == NB_OK)
        st = ao_ready(r, s, &ao_ms, err);
    if (st == NB_OK && accumulate)
        st = accum_ready(r, s, err);
    if (st != NB_OK)
        return st;
    for (int i = 0; i < r->nworkers; i++) {
        nb_worker *w = &r->workers[i];
        w->rays = w->hits = 0;
        w->k = (nb_kstats){ .cancel = &r->cancel };
    }
    frame f = { .ks = r->ks, .kernel = r->kernel, .rayq = r->rayq, .sequence = r->sequence,
                .passes = accumulate ? 1 : s->spp, .first_pass = accumulate ? r->accum_passes : 0,
                .accum = accumulate ? r->accum_sum : NULL, .accumulated = r->accum_passes + 1,
                .workers = r->workers, .rgba = rgba, .width = s->width, .height = s->height,
                .tile = r->tile, .ex = ex,
                .start_ms = ex && ex->clock_origin_ms ? ex->clock_origin_ms : start,
                .cancel = &r->cancel };
    nb_camera_setup(s, &f.cam);
    f.rect[0] = f.rect[1] = 0, f.rect[2] = s->width, f.rect[3] = s->height;
    if (r->skip)
        footprint(&f.cam, r->ks->bmin, r->ks->bmax, s->width, s->height, f.rect);
    f.tiles_x = (s->width + r->tile - 1) / r->tile;
    f.tiles = nb_render_tiles(r, s);
    atomic_init(&f.done, 0);
    const int jobs = ex && ex->tiles ? ex->ntiles : f.tiles;
    f.progress_total = jobs;
    if (ex && ex->tile_cost) {
        f.progress_total = 0;
        for (int j = 0; j < jobs; j++)
            f.progress_total += (double)(uint64_t)ex->tile_cost[ex->tiles ? ex->tiles[j] : j] + 1;
    }
    nb_pool_run(r->pool, render_tile, &f, jobs);
    if (atomic_load(&r->cancel)) {
        if (accumulate) /* some of its pixels joined the sums: start again */
            nb_cached_drop(&r->accum);
        return nb_fail(err, NB_CANCELLED, "the frame was cancelled");
    }
    nb_frame_stats fs = { .passes = accumulate ? ++r->accum_passes : s->spp,
                          .light_ms = light_ms, .ao_ms = ao_ms };
    sum_workers(r, &fs);
    fs.ms = nb_clock_ms() - start;
    r->last = fs;
    return NB_OK;
}
