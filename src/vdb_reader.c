/* vdb_reader.c: nimbus-vdb-reader, the process that reads a VDB file for
 * vdb.c.  OpenVDB's reader is not hardened against damaged files (a byte
 * changed can make it crash or allocate without end), so nimbus reads
 * them in this process of its own, with limits on its memory and CPU
 * time, and its parent gives up on it past a deadline (vdb.c).
 *
 *   nimbus-vdb-reader MODULE FILE GRID SCALE DOWNSAMPLE MAX-BYTES AS-BYTES CPU-SECONDS
 *                     FOG LIST BRICKS
 *
 * MODULE is the OpenVDB module (libnb_vdb.so) whose nb_vdb_read reads FILE
 * as nb_vdb_request asks (GRID "" for the default; MAX-BYTES the limit of
 * what nimbus will need).  AS-BYTES and CPU-SECONDS limit this process.
 * What it writes on descriptor 3 (vdb.h's nb_vdb_record):
 *   'P' record: the file is read, the grid is about to be made dense;
 *   'R' record: the result, then the grid's values (n floats, or as bricks
 *   its stored floats), its boxes (nboxes x 6 ints) and its brick table
 *   (a uint32 a brick) when it has them.
 * Its stdout and stderr (OpenVDB's warnings) go where the parent says.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <malloc.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <unistd.h>

#include "occupancy.h"
#include "vdb.h"

static int send_all(const void *p, size_t n)
{
    const char *c = p;
    while (n > 0) {
        ssize_t w = write(3, c, n > (1u << 20) ? (1u << 20) : n);
        if (w <= 0)
            return -1;
        c += w, n -= (size_t)w;
    }
    return 0;
}

static void densifying(void *ctx, double texels)
{
    (void)ctx;
    nb_vdb_record r = { .magic = NB_VDB_RECORD_MAGIC, .kind = 'P', .texels = texels };
    send_all(&r, sizeof r);
}

/* This process's peak resident memory since its exec (VmHWM), bytes. */
static double peak_bytes(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    double kb = 0;
    while (f && fgets(line, sizeof line, f))
        if (sscanf(line, "VmHWM: %lf", &kb) == 1)
            break;
    if (f)
        fclose(f);
    return kb * 1024;
}

static void limit(int what, double v)
{
    struct rlimit rl = { .rlim_cur = (rlim_t)v, .rlim_max = (rlim_t)v };
    setrlimit(what, &rl);
}

int main(int argc, char **argv)
{
    if (argc != 14) {
        fprintf(stderr, "nimbus-vdb-reader: nimbus's own helper (vdb.c runs it)\n");
        return 2;
    }
    prctl(PR_SET_PDEATHSIG, SIGKILL); /* never outlives nimbus */
    limit(RLIMIT_CORE, 0);
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
    limit(RLIMIT_AS, atof(argv[7])); /* (a sanitizer's shadow memory needs far more) */
#endif
    limit(RLIMIT_CPU, atof(argv[8]));
    mallopt(M_ARENA_MAX, 2); /* each arena reserves 64 MiB of the address space */
    nb_vdb_record r = { .magic = NB_VDB_RECORD_MAGIC, .kind = 'R' };
    void *h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    nb_vdb_read_fn read = h ? (nb_vdb_read_fn)(void (*)(void))dlsym(h, "nb_vdb_read") : NULL;
    if (!read) {
        r.status = NB_ERR_UNSUPPORTED;
        snprintf(r.err.msg, sizeof r.err.msg, "nimbus-vdb-reader: cannot load %s: %s", argv[1],
                 dlerror());
        return send_all(&r, sizeof r) ? 1 : 0;
    }
    nb_vdb_request q = { .grid = *argv[3] ? argv[3] : NULL,
                         .density_scale = atof(argv[4]),
                         .downsample = atoi(argv[5]),
                         .max_bytes = atof(argv[6]),
                         .level_set_fog = atoi(argv[9]),
                         .list = atoi(argv[10]),
                         .bricks = atoi(argv[11]),
                         .light_paths = (unsigned)strtoul(argv[12], NULL, 10),
                         .alloc = malloc,
                         .densifying = densifying };
    if (sscanf(argv[13], "%lf,%lf,%lf", &q.light_dir[0], &q.light_dir[1], &q.light_dir[2]) != 3)
        q.light_dir[0] = q.light_dir[1] = q.light_dir[2] = 0;
    r.status = read(argv[2], &q, &r.grid, &r.err);
    malloc_trim(0); /* the tree's memory back, before the grid is sent (and the
                       parent holds it too) */
    r.grid.reader_peak = peak_bytes();
    const size_t count = !r.grid.data   ? 0
                         : r.grid.table ? (size_t)r.grid.stored
                                        : (size_t)r.grid.n[0] * r.grid.n[1] * r.grid.n[2];
    const size_t table = r.grid.table ? (size_t)nb_occ_bricks(r.grid.n[0]) *
                                            nb_occ_bricks(r.grid.n[1]) * nb_occ_bricks(r.grid.n[2])
                                      : 0;
    r.has_data = r.grid.data != NULL;
    r.has_boxes = r.grid.boxes != NULL;
    r.has_table = r.grid.table != NULL;
    const int bad =
        send_all(&r, sizeof r) || (count && send_all(r.grid.data, count * sizeof(float))) ||
        (r.has_boxes && send_all(r.grid.boxes, (size_t)r.grid.nboxes * 6 * sizeof(int))) ||
        (table && send_all(r.grid.table, table * sizeof(uint32_t)));
    free(r.grid.data);
    free(r.grid.boxes);
    free(r.grid.table);
    return bad;
}
