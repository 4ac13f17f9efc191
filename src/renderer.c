/* renderer.c: the renderer: its creation, what it keeps between frames
 * (the kernels' scene, Embree's box, the baked light and occlusion, the
 * accumulated passes: cache.c's THE CACHE), brought up to date for a
 * scene at a frame's set-up; the frame itself is frame.c's.
 *
 * Calling thread only, one frame at a time; nb_renderer_cancel from any.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <threads.h>
#include <unistd.h>

#include "bake.h"
#include "nimbus_test.h"
#include "renderer.h"

_Static_assert((int)NB_LOD_MAX <= (int)NB_MAX_LEVELS, "shadow LOD range within the mip levels");

int nb_scene_passes(const nb_scene *s, const nb_render_extras *ex)
{
    return s->spp > 1 || (ex && ex->accumulate);
}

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

int nb_kernel_runs_here(const char *name) { return nb_kernel_find(name, NULL) != NULL; }

const char *nb_kernel_auto(void) { return nb_kernel_find("auto", NULL)->name; }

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
        return nb_fail(err, NB_ERR_ARG,
                       "NIMBUS_SEQUENCE='%s': use halton, antithetic, golden "
                       "or random",
                       getenv("NIMBUS_SEQUENCE"));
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
    for (int i = 0; s == NB_OK && i < r->nworkers; i++)
        r->workers[i].index = i;
    if (s == NB_OK && !k->exact_rays && !d->slab_intervals)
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
    nb_entry_free(&r->accum);
    nb_entry_free(&r->light);
    nb_entry_free(&r->ao);
    if (r->history)
        r->history_free(r->history);
    nb_free(r);
}

const char *nb_renderer_kernel_name(const nb_renderer *r) { return r->kernel->name; }

int nb_renderer_threads(const nb_renderer *r) { return nb_pool_threads(r->pool); }

void nb_renderer_stats(const nb_renderer *r, nb_frame_stats *st) { *st = r->last; }

void nb_renderer_cache_counts(const nb_renderer *r, nb_cache_counts *c)
{
    c->boxes = r->boxes.builds;
    c->kscene = r->kscene.builds;
    c->light = r->light.c.builds;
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

/* The kernels' scene and Embree's box for s (see cache.c's THE CACHE). */
static nb_status update_kscene(nb_renderer *r, const nb_scene *s, int passes, nb_err *err)
{
    nb_key k = { 0 };
    nb_key_kscene(&k, s, passes);
    nb_status st;
    if (nb_cached_stale(&r->kscene, &k)) {
        if ((st = nb_kscene_setup(s, r->ks, r->pack, err)) != NB_OK) {
            nb_cached_drop(&r->kscene);
            return st;
        }
        r->ks->step_integral = passes;
        if (passes && nb_stage_scatters(s->mode) && s->light == NB_LIGHT_MARCH &&
            s->light_steps % 2 == 0)
            nb_kscene_jensen(r->ks, r->jensen >= 0 ? r->jensen : nb_light_jensen_gain(r->ks));
        if (!r->skip)
            for (int i = 0; i < r->ks->nlevels; i++)
                r->ks->level[i].occ = NULL;
    }
    if (!r->rayq)
        return NB_OK;
    k.n = 0;
    nb_key_volume(&k, s);
    if (!nb_cached_stale(&r->boxes, &k))
        return NB_OK;
    st = nb_rayq_set_boxes(r->rayq, 1, (const double(*)[3])r->ks->bmin,
                           (const double(*)[3])r->ks->bmax, err);
    if (st != NB_OK)
        nb_cached_drop(&r->boxes);
    return st;
}

/* The accumulation for s: its sums (restarted when s changed), one more pass. */
static nb_status update_accum(nb_renderer *r, const nb_scene *s, nb_err *err)
{
    nb_key k = { 0 };
    nb_key_accum(&k, s);
    if (!nb_cached_stale(&r->accum.c, &k))
        return NB_OK;
    const size_t bytes = (size_t)s->width * s->height * 4 * sizeof(double);
    if (!nb_entry_room(&r->accum, bytes, bytes))
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the accumulated passes");
    memset(r->accum.buf, 0, bytes);
    r->accum_passes = 0;
    return NB_OK;
}

nb_status nb_renderer_update(nb_renderer *r, const nb_scene *s, const nb_render_extras *ex,
                             int passes, nb_frame_stats *fs, nb_err *err)
{
    const nb_bake b = {
        .pool = r->pool, .kernel = r->kernel, .cancel = &r->cancel, .skip = r->skip
    };
    nb_status st = update_kscene(r, s, passes, err);
    if (st == NB_OK)
        st = nb_bake_light(&b, s, r->ks, &r->light, &fs->light_ms, err);
    if (st == NB_OK)
        st = nb_bake_ao(&b, s, r->ks, &r->ao, &fs->ao_ms, err);
    if (st == NB_OK && ex && ex->accumulate)
        st = update_accum(r, s, err);
    return st;
}

nb_status nb_render_estimate(const nb_renderer *r, const nb_scene *s, float *tile_cost,
                             nb_estimate *e, nb_err *err)
{
    /* measured here at high step counts, 2 threads: 0.13 to 0.25 G samples/s
     * a thread (avx512, stages 4-5); the reference, which has no rayq, 0.01 */
    const double rate = r->rayq ? 1.5e8 : 1e7;
    return nb_estimate_frame(s, r->tile, r->nworkers, rate, tile_cost, e, err);
}

void nb_renderer_cancel(nb_renderer *r, int on) { atomic_store(&r->cancel, on != 0); }
