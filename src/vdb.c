/* vdb.c: OpenVDB files: the C front of the OpenVDB module (vdb.cpp).
 *
 * The module is loaded on the first VDB file (pthread_once), looked for
 * beside the running executable, then where the build put it
 * (NB_VDB_MODULE): a NRRD render loads nothing of OpenVDB's.  A build
 * without OpenVDB (NB_HAVE_VDB 0) refuses VDB files with a message.
 *
 * Reading densifies the grid's active bounding box into a float grid (the
 * mean of K^3 voxels with a downsample of K), after checking what nimbus
 * will need for it against the limit; the values are checked as a float
 * NRRD's are (finite, not negative).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "internal.h"
#include "vdb.h"

#define MODULE_NAME "libnb_vdb.so"

int nb_vdb_sniff(const char *head, size_t n)
{
    /* OpenVDB's magic number, 0x56444220, as a little-endian int32 */
    return n >= 4 && !memcmp(head, " BDV", 4);
}

#if NB_HAVE_VDB
static pthread_once_t once = PTHREAD_ONCE_INIT;
static nb_vdb_read_fn vdb_read;
static nb_vdb_write_fn vdb_write;
static nb_vdb_odd_fn vdb_odd;
static char load_error[400];

static void load(void)
{
    /* the third is the tests' (nb_vdb_write_odd) */
    static const char *const names[] = { "nb_vdb_read", "nb_vdb_write", "nb_vdb_write_odd" };
    nb_module_fn f[3];
    if (nb_module_load(MODULE_NAME, NB_VDB_MODULE, names, f, 3, 2, load_error, sizeof load_error) ==
        0) {
        vdb_read = (nb_vdb_read_fn)f[0];
        vdb_write = (nb_vdb_write_fn)f[1];
        vdb_odd = (nb_vdb_odd_fn)f[2];
    }
}
#endif

static nb_status module_ready(const char *path, nb_err *err)
{
#if NB_HAVE_VDB
    pthread_once(&once, load);
    if (vdb_read && vdb_write)
        return NB_OK;
    return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: %s", path, load_error);
#else
    return nb_fail(err, NB_ERR_UNSUPPORTED,
                   "%s: this build of nimbus has no OpenVDB support "
                   "(libopenvdb-dev was not found when it was built)",
                   path);
#endif
}

double nb_memory_default(void)
{
    long pages = sysconf(_SC_PHYS_PAGES), size = sysconf(_SC_PAGE_SIZE);
    return pages > 0 && size > 0 ? 0.5 * (double)pages * (double)size : 8.0 * (1 << 30);
}

static double gib(double bytes) { return bytes / (1024.0 * 1024.0 * 1024.0); }

nb_status nb_vdb_load(const char *path, const nb_volume_request *rq, nb_volume **out, nb_err *err)
{
    *out = NULL;
    nb_status s = module_ready(path, err);
    if (s != NB_OK)
        return s;
    nb_vdb_request q = { .alloc = nb_malloc,
                         .grid = rq ? rq->grid : NULL,
                         .density_scale = rq && rq->density_scale > 0 ? rq->density_scale : 1,
                         .downsample = rq && rq->downsample > 1 ? rq->downsample : 1,
                         .max_bytes =
                             rq && rq->max_bytes > 0 ? rq->max_bytes : nb_memory_default() };
    nb_vdb_grid g;
    s = vdb_read(path, &q, &g, err);
    if (s == NB_ERR_NOMEM && !g.data && g.n[0] > 0) {
        /* too large: say how large, and the downsample that fits */
        int k = q.downsample;
        int n[3] = { g.n[0], g.n[1], g.n[2] };
        while (k < 64 && (nb_vdb_bytes_needed(n) > q.max_bytes ||
                          (double)n[0] * n[1] * n[2] > (double)NB_GRID_TEXELS_MAX)) {
            k++;
            for (int a = 0; a < 3; a++)
                n[a] = (int)((g.full[a] + k - 1) / k);
        }
        return nb_fail(err, NB_ERR_NOMEM,
                       "%s: grid '%s' is %lld x %lld x %lld voxels%s: %.1f GiB "
                       "in nimbus, over the limit of %.1f GiB (--max-memory); --downsample %d "
                       "averages %d^3 voxels (%d x %d x %d, %.1f GiB)",
                       path, g.grid, g.full[0], g.full[1], g.full[2],
                       q.downsample > 1 ? " before the downsample" : "",
                       gib(nb_vdb_bytes_needed(g.n)), gib(q.max_bytes), k, k, n[0], n[1], n[2],
                       gib(nb_vdb_bytes_needed(n)));
    }
    if (s != NB_OK)
        return s;
    long long count = (long long)g.n[0] * g.n[1] * g.n[2];
    char name[160];
    snprintf(name, sizeof name, "%s", path);
    s = nb_grid_check_densities(g.data, count, g.n, name, err);
    if (s != NB_OK) {
        nb_free(g.data);
        nb_free(g.boxes);
        return s;
    }
    /* the occupancy map from the grid's own leaves and tiles */
    s = nb_volume_wrap_boxes(g.n[0], g.n[1], g.n[2], NB_F32, g.data, g.bmin, g.bmax, name, g.boxes,
                             g.nboxes, out, err);
    nb_free(g.boxes);
    return s;
}

nb_status nb_vdb_write_odd(const char *path, int what, nb_err *err)
{
    nb_status s = module_ready(path, err);
#if NB_HAVE_VDB
    if (s == NB_OK)
        s = vdb_odd ? vdb_odd(path, what, err) : NB_ERR_UNSUPPORTED;
#else
    (void)what;
#endif
    return s;
}

nb_status nb_vdb_save(const nb_volume *v, const char *path, nb_err *err)
{
    nb_status s = module_ready(path, err);
    if (s != NB_OK)
        return s;
    int nl;
    const nb_klevel *l = nb_volume_levels(v, &nl);
    nb_volume_info vi;
    nb_volume_get_info(v, &vi);
    const size_t count = (size_t)l->n[0] * l->n[1] * l->n[2];
    float *f = NULL;
    if (!l->f) { /* 8-bit texels: densities t / 255 */
        if (!(f = nb_malloc(count * sizeof *f)))
            return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", path);
        for (size_t i = 0; i < count; i++)
            f[i] = (float)(l->u8[i] * l->vscale);
    }
    nb_output *o;
    s = nb_output_begin(path, &o, err);
    if (s == NB_OK)
        s = vdb_write(nb_output_temp(o), path, "density", l->n, f ? f : l->f, vi.bbox_min,
                      vi.bbox_max, err);
    s = s == NB_OK ? nb_output_commit(o, err) : (nb_output_discard(o), s);
    nb_free(f);
    return s;
}
