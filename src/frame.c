/* frame.c: the renderer: frame set-up, tiles, and the kernel table.
 *
 * DESIGN
 * - Set-up (calling thread): check the scene, fill the kernels' nb_kscene
 *   and the camera once per frame.
 * - Execution (pool workers): a task is one tile, S x S pixels in scanline
 *   order of tiles; per row of the tile, spans of up to NB_SPAN_MAX pixels
 *   get their rays and box intervals here and go to the kernel.
 * - Each pixel is a function of the scene and its own coordinates only, and
 *   each is written by exactly one task: the image cannot depend on the
 *   thread count, the tile size or the order tiles are taken in.
 */
#include <math.h>
#include <string.h>
#include <unistd.h>

#include "internal.h"
#include "pool.h"

_Static_assert((int)NB_LOD_MAX <= (int)NB_MAX_LEVELS, "shadow LOD range within the mip levels");

struct nb_renderer {
    nb_pool *pool;
    const nb_kernel *kernel;
    int tile;
};

static const nb_kernel *const kernels[] = { &nb_kernel_scalar, &nb_kernel_reference };
static const char *const kernel_names[] = { "scalar", "reference", NULL };

const char *const *nb_kernel_names(void)
{
    return kernel_names;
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
    const nb_kernel *k = kernels[0];
    if (d->kernel) {
        k = NULL;
        for (unsigned i = 0; i < sizeof kernels / sizeof kernels[0]; i++)
            if (!strcmp(d->kernel, kernels[i]->name))
                k = kernels[i];
        if (!k)
            return nb_fail(err, NB_ERR_ARG, "unknown kernel '%s' (reference or scalar)", d->kernel);
    }
    nb_renderer *r = nb_calloc(1, sizeof *r);
    if (!r)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the renderer");
    nb_status s = nb_pool_create(threads, &r->pool, err);
    if (s != NB_OK) {
        nb_free(r);
        return s;
    }
    r->kernel = k;
    r->tile = tile;
    *out = r;
    return NB_OK;
}

void nb_renderer_destroy(nb_renderer *r)
{
    if (!r)
        return;
    nb_pool_destroy(r->pool);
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
}

typedef struct frame {
    const nb_kscene *ks;
    const nb_kernel *kernel;
    nb_camera cam;
    float *rgba;
    int width, height, tile, tiles_x;
} frame;

static void render_tile(void *ctx, int task, int worker)
{
    const frame *f = ctx;
    const int x0 = task % f->tiles_x * f->tile, y0 = task / f->tiles_x * f->tile;
    const int x1 = x0 + f->tile < f->width ? x0 + f->tile : f->width;
    const int y1 = y0 + f->tile < f->height ? y0 + f->tile : f->height;
    nb_span sp;
    for (int y = y0; y < y1; y++)
        for (int x = x0; x < x1; x += NB_SPAN_MAX) {
            sp.n = x1 - x < NB_SPAN_MAX ? x1 - x : NB_SPAN_MAX;
            for (int i = 0; i < sp.n; i++) {
                nb_camera_ray_at(&f->cam, x + i, y, sp.o, sp.d[i]);
                sp.hit[i] = (uint8_t)nb_slab_ref(sp.o, sp.d[i], f->ks->bmin, f->ks->bmax,
                                                 &sp.tmin[i], &sp.tmax[i]);
            }
            f->kernel->span(f->ks, &sp, f->rgba + 4 * ((size_t)y * f->width + x));
        }
}

nb_status nb_render(nb_renderer *r, const nb_scene *s, float *rgba, nb_err *err)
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
    frame f = { .ks = ks, .kernel = r->kernel, .rgba = rgba, .width = s->width,
                .height = s->height, .tile = r->tile };
    nb_camera_setup(s, &f.cam);
    f.tiles_x = (s->width + r->tile - 1) / r->tile;
    int tiles_y = (s->height + r->tile - 1) / r->tile;
    nb_pool_run(r->pool, render_tile, &f, f.tiles_x * tiles_y);
    nb_free(ks);
    return NB_OK;
}
