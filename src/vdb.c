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
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "downsample.h"
#include "internal.h"
#include "occupancy.h"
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
static nb_vdb_box_sample_fn vdb_box_sample;
static char load_error[400];

static void load(void)
{
    /* the third and fourth are the tests' (nimbus_test.h) */
    static const char *const names[] = { "nb_vdb_read", "nb_vdb_write", "nb_vdb_write_odd",
                                         "nb_vdb_box_sample" };
    nb_module_fn f[4];
    if (nb_module_load(MODULE_NAME, NB_VDB_MODULE, names, f, 4, 2, load_error, sizeof load_error) ==
        0) {
        vdb_read = (nb_vdb_read_fn)f[0];
        vdb_write = (nb_vdb_write_fn)f[1];
        vdb_odd = (nb_vdb_odd_fn)f[2];
        vdb_box_sample = (nb_vdb_box_sample_fn)f[3];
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

static _Atomic double last_reader_peak;
double nb_vdb_reader_peak(void) { return last_reader_peak; }

double nb_memory_default(void)
{
    long pages = sysconf(_SC_PHYS_PAGES), size = sysconf(_SC_PAGE_SIZE);
    return pages > 0 && size > 0 ? 0.5 * (double)pages * (double)size : 8.0 * (1 << 30);
}

static double gib(double bytes) { return bytes / (1024.0 * 1024.0 * 1024.0); }

#if NB_HAVE_VDB
/* ---- the reader's own process ---------------------------------------------
 *
 * A VDB file is read by nimbus-vdb-reader (vdb_reader.c), not here: a
 * damaged file can make OpenVDB crash or allocate without end, and then
 * that process dies, not nimbus.  It runs with its address space limited
 * to what --max-memory allows (and READER_SLACK for its libraries), and
 * is given READER_BASE_S seconds plus time for the file's bytes (at
 * READ_RATE), then, once it says how large the dense grid will be, time
 * for its texels (DENSE_RATE) and for sending them (SEND_RATE); past that
 * it is killed.  Its messages (OpenVDB prints warnings, in colour, on
 * stdout) come to stderr, plainly.  NIMBUS_VDB_IN_PROCESS=1 reads in this
 * process instead (the fuzzer's way: it looks for OpenVDB's faults). */
#define READER_NAME   "nimbus-vdb-reader"
#define READER_SLACK  (768.0 * (1 << 20))
#define READER_BASE_S 5.0
#define READ_RATE     20e6  /* file bytes a second  */
#define DENSE_RATE    50e6  /* texels a second      */
#define SEND_RATE     200e6 /* grid bytes a second  */

typedef struct child {
    pid_t pid;
    int res, chat;   /* its result and its messages, read ends */
    double deadline; /* nb_clock_ms                            */
    char said[4096]; /* its messages, the first 4 KiB          */
    size_t nsaid;
} child;

/* Reads n bytes of the child's result into p before the deadline, taking
 * its messages meanwhile: 0, or -1 (it ended, or the time is up: *late). */
static int child_read(child *c, void *p, size_t n, int *late)
{
    char *at = p;
    while (n > 0) {
        const double left = c->deadline - nb_clock_ms();
        if (left <= 0) {
            *late = 1;
            return -1;
        }
        struct pollfd fds[2] = { { c->res, POLLIN, 0 }, { c->chat, POLLIN, 0 } };
        int k = poll(fds, c->chat >= 0 ? 2 : 1, left > 1e6 ? 1000000 : (int)left + 1);
        if (k < 0 && errno == EINTR)
            continue;
        if (k < 0)
            return -1;
        if (c->chat >= 0 && fds[1].revents) {
            char buf[1024];
            ssize_t r = read(c->chat, buf, sizeof buf);
            if (r <= 0) {
                close(c->chat);
                c->chat = -1;
            }
            for (ssize_t i = 0; i < r && c->nsaid < sizeof c->said - 1; i++)
                c->said[c->nsaid++] = buf[i];
        }
        if (fds[0].revents) {
            ssize_t r = read(c->res, at, n);
            if (r < 0 && errno == EINTR)
                continue;
            if (r <= 0)
                return -1;
            at += r, n -= (size_t)r;
        }
    }
    return 0;
}

/* The child's messages to stderr: its lines, without terminal escapes. */
static void child_say(const child *c, const char *path)
{
    char line[4096];
    size_t n = 0;
    for (size_t i = 0; i <= c->nsaid; i++) {
        const char ch = i < c->nsaid ? c->said[i] : '\n';
        if (ch == 0x1b) { /* ESC [ ... letter */
            while (i + 1 < c->nsaid && !((c->said[i + 1] >= 'A' && c->said[i + 1] <= 'Z') ||
                                         (c->said[i + 1] >= 'a' && c->said[i + 1] <= 'z')))
                i++;
            i++;
            continue;
        }
        if (ch == '\n') {
            line[n] = '\0';
            if (n)
                fprintf(stderr, "nimbus: %s: OpenVDB: %s\n", path, line);
            n = 0;
        } else if (n < sizeof line - 1 && (unsigned char)ch >= 0x20) {
            line[n++] = ch;
        }
    }
}

/* Where nimbus-vdb-reader is: beside the running executable, else where
 * the build put it. */
static void reader_path(char *out, size_t cap)
{
    ssize_t n = readlink("/proc/self/exe", out, cap - sizeof READER_NAME - 1);
    if (n > 0) {
        out[n] = '\0';
        char *slash = strrchr(out, '/');
        if (slash) {
            strcpy(slash + 1, READER_NAME);
            if (access(out, X_OK) == 0)
                return;
        }
    }
    snprintf(out, cap, "%s", NB_VDB_READER);
}

static nb_status read_in_child(const char *path, const nb_vdb_request *q, nb_vdb_grid *g,
                               nb_err *err)
{
    memset(g, 0, sizeof *g);
    Dl_info info;
    char exe[4096], module[4096], scale[32], down[16], max[32], as[32], cpu[32], fog[4], list[4],
        bricks[4], paths[16], dir[96];
    if (!dladdr((void *)vdb_read, &info) || !info.dli_fname)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: cannot find the OpenVDB module", path);
    snprintf(module, sizeof module, "%s", info.dli_fname);
    reader_path(exe, sizeof exe);
    struct stat st;
    const double bytes = stat(path, &st) == 0 ? (double)st.st_size : 0;
    snprintf(scale, sizeof scale, "%.17g", q->density_scale);
    snprintf(down, sizeof down, "%d", q->downsample);
    snprintf(fog, sizeof fog, "%d", q->level_set_fog ? 1 : 0);
    snprintf(list, sizeof list, "%d", q->list ? 1 : 0);
    snprintf(bricks, sizeof bricks, "%d", q->bricks ? 1 : 0);
    snprintf(paths, sizeof paths, "%u", q->light_paths);
    snprintf(dir, sizeof dir, "%.17g,%.17g,%.17g", q->light_dir[0], q->light_dir[1],
             q->light_dir[2]);
    snprintf(max, sizeof max, "%.17g", q->max_bytes);
    snprintf(as, sizeof as, "%.0f", q->max_bytes + READER_SLACK);
    snprintf(cpu, sizeof cpu, "%.0f", 60 + 2 * (bytes / READ_RATE + q->max_bytes / 4 / DENSE_RATE));
    char *const argv[] = { READER_NAME, module, (char *)path, (char *)(q->grid ? q->grid : ""),
                           scale,       down,   max,          as,
                           cpu,         fog,    list,         bricks,
                           paths,       dir,    NULL };
    int res[2], chat[2];
    if (pipe2(res, O_CLOEXEC) != 0)
        return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(errno));
    if (pipe2(chat, O_CLOEXEC) != 0) {
        close(res[0]), close(res[1]);
        return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(errno));
    }
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, chat[1], 1);
    posix_spawn_file_actions_adddup2(&fa, chat[1], 2);
    posix_spawn_file_actions_adddup2(&fa, res[1], 3);
    child c = { .res = res[0], .chat = chat[0] };
    int e = posix_spawn(&c.pid, exe, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(res[1]), close(chat[1]);
    if (e != 0) {
        close(res[0]), close(chat[0]);
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: cannot run %s, which reads VDB files: %s",
                       path, exe, strerror(e));
    }
    c.deadline = nb_clock_ms() + 1e3 * (READER_BASE_S + bytes / READ_RATE);
    nb_vdb_record r;
    int late = 0, got = 0;
    nb_status s = NB_OK;
    while ((got = child_read(&c, &r, sizeof r, &late) == 0) && r.magic == NB_VDB_RECORD_MAGIC &&
           r.kind == 'P')
        c.deadline = nb_clock_ms() +
                     1e3 * (READER_BASE_S + r.texels / DENSE_RATE + 4 * r.texels / SEND_RATE);
    const int ok = got && r.magic == NB_VDB_RECORD_MAGIC && r.kind == 'R';
    if (ok) {
        s = r.status;
        *g = r.grid;
        last_reader_peak = isfinite(g->reader_peak) ? g->reader_peak : 0;
        g->data = NULL, g->boxes = NULL, g->table = NULL;
        snprintf(err->msg, sizeof err->msg, "%s", r.err.msg);
        const double texels = (double)g->n[0] * g->n[1] * g->n[2];
        /* (a grid refused for its size has sides past nimbus's: its message's) */
        const long e3 =
            ((1 << NB_OCC_SHIFT) + 1) * ((1 << NB_OCC_SHIFT) + 1) * ((1 << NB_OCC_SHIFT) + 1);
        int sane = g->n[0] >= 0 && g->n[1] >= 0 && g->n[2] >= 0 &&
                   (texels <= NB_GRID_TEXELS_MAX || (!r.has_data && !r.has_boxes) || r.has_table) &&
                   g->nboxes >= 0 && g->nboxes <= (long)(texels + 1) &&
                   (!r.has_table ||
                    (r.has_data && !r.has_boxes && g->n[0] > 0 && g->n[1] > 0 && g->n[2] > 0 &&
                     g->n[0] <= NB_GRID_SIDE_MAX && g->n[1] <= NB_GRID_SIDE_MAX &&
                     g->n[2] <= NB_GRID_SIDE_MAX && g->stored >= e3 &&
                     g->stored < 2147483647LL - NB_VDB_PAD && g->stored % e3 == 0 &&
                     nb_vdb_bytes(g->n, g->voxel, (double)g->stored, 1, 0, 1u << NB_LIGHT_MARCH,
                                  NULL) <= q->max_bytes));
        if (sane && r.has_table) { /* bricks: the floats, then the table (checked) */
            const size_t count = (size_t)g->stored;
            const size_t nb =
                (size_t)nb_occ_bricks(g->n[0]) * nb_occ_bricks(g->n[1]) * nb_occ_bricks(g->n[2]);
            sane = (g->data = nb_malloc_large(count * sizeof(float) + NB_VDB_PAD)) != NULL &&
                   (g->table = nb_malloc(nb * sizeof *g->table)) != NULL;
            if (g->data)
                memset((char *)g->data + count * sizeof(float), 0, NB_VDB_PAD);
            sane = sane && child_read(&c, g->data, count * sizeof(float), &late) == 0 &&
                   child_read(&c, g->table, nb * sizeof *g->table, &late) == 0;
            for (size_t b = 0; sane && b < nb; b++)
                sane = g->table[b] % e3 == 0 && g->table[b] <= (uint64_t)g->stored - e3;
        } else if (sane && r.has_data) {
            const size_t count = (size_t)texels;
            sane =
                texels > 0 &&
                nb_vdb_bytes(g->n, g->voxel, 0, 0, 0, 1u << NB_LIGHT_MARCH, NULL) <= q->max_bytes &&
                (g->data = nb_malloc(count * sizeof(float) + NB_VDB_PAD)) != NULL;
            if (g->data)
                memset((char *)g->data + count * sizeof(float), 0, NB_VDB_PAD);
            sane = sane && child_read(&c, g->data, count * sizeof(float), &late) == 0;
        }
        if (sane && r.has_boxes)
            sane = (g->boxes = nb_malloc((size_t)g->nboxes * 6 * sizeof(int))) != NULL &&
                   child_read(&c, g->boxes, (size_t)g->nboxes * 6 * sizeof(int), &late) == 0;
        if (!sane) {
            nb_free(g->data), nb_free(g->boxes), nb_free(g->table);
            g->data = NULL, g->boxes = NULL, g->table = NULL;
            s = nb_fail(err, NB_ERR_FORMAT, "%s: the VDB reader sent a grid nimbus cannot take",
                        path);
        }
    }
    if (!ok || late)
        kill(c.pid, SIGKILL);
    int status = 0;
    while (waitpid(c.pid, &status, 0) < 0 && errno == EINTR)
        ;
    close(c.res);
    if (c.chat >= 0) { /* what is left of its messages */
        int l2 = 0;
        char tail;
        c.deadline = nb_clock_ms() + 100;
        while (child_read(&(child){ .res = c.chat, .chat = -1, .deadline = c.deadline }, &tail, 1,
                          &l2) == 0 &&
               c.nsaid < sizeof c.said - 1)
            c.said[c.nsaid++] = tail;
        close(c.chat);
    }
    child_say(&c, path);
    if (ok && !late)
        return s;
    nb_free(g->data), nb_free(g->boxes), nb_free(g->table);
    memset(g, 0, sizeof *g);
    if (late)
        return nb_fail(err, NB_ERR_FORMAT,
                       "%s: reading it took longer than a file of its size can (a damaged file?); "
                       "stopped",
                       path);
    if (WIFSIGNALED(status))
        return nb_fail(err, NB_ERR_FORMAT,
                       "%s: OpenVDB failed reading it (%s in the reader's process): a damaged "
                       "file%s",
                       path, strsignal(WTERMSIG(status)),
                       WTERMSIG(status) == SIGXCPU ? ", or one that takes too long" : "");
    return nb_fail(err, NB_ERR_FORMAT,
                   "%s: OpenVDB failed reading it (the reader's process exited %d): a damaged "
                   "file, or more memory than --max-memory allows",
                   path, WIFEXITED(status) ? WEXITSTATUS(status) : -1);
}
#endif

/* The bytes nimbus needs for g's voxels averaged k^3, dense (as
 * nb_vdb_bytes, in double: the sides may pass an int). */
static double bytes_at(const nb_vdb_request *q, const nb_vdb_grid *g, int k, double side[3])
{
    double texels = 1, ext[3];
    for (int a = 0; a < 3; a++) {
        texels *= side[a] = ceil((double)g->full[a] / k);
        ext[a] = (double)g->full[a] * g->voxel[a];
    }
    const nb_footprint f = { .texels = texels,
                             .tree = g->tree,
                             .deep = nb_deep_of(ext, side, q->light_dir),
                             .paths = q->light_paths };
    return nb_footprint_bytes(&f);
}

/* A memory size for people: 12.3 GiB, 456.7 MiB, 89.0 KiB. */
static void size_text(double bytes, char *out, size_t cap)
{
    if (bytes >= 0.95 * (1 << 30))
        snprintf(out, cap, "%.1f GiB", gib(bytes));
    else if (bytes >= 0.95 * (1 << 20))
        snprintf(out, cap, "%.1f MiB", bytes / (1 << 20));
    else
        snprintf(out, cap, "%.1f KiB", bytes / 1024);
}

/* A grid refused for its size: the real reason (a side past nimbus's
 * most, the texels past 2^31, or the memory past --max-memory) and the
 * least downsample that fits all three. */
static nb_status too_large(const char *path, const nb_vdb_request *q, const nb_vdb_grid *g,
                           nb_err *err)
{
    double side[3];
    const double need = bytes_at(q, g, q->downsample, side);
    char why[512], have[32], limit[32], fits[32];
    size_text(need, have, sizeof have);
    size_text(q->max_bytes, limit, sizeof limit);
    const double longest = fmax(side[0], fmax(side[1], side[2]));
    if (longest > NB_GRID_SIDE_MAX)
        snprintf(why, sizeof why, "a side of %.0f texels, over nimbus's %d", longest,
                 NB_GRID_SIDE_MAX);
    else if (side[0] * side[1] * side[2] > (double)NB_GRID_TEXELS_MAX)
        snprintf(why, sizeof why, "%.4g texels, over nimbus's 2^31", side[0] * side[1] * side[2]);
    else
        snprintf(why, sizeof why, "%s in nimbus, over the limit of %s (--max-memory)", have, limit);
    int k = q->downsample;
    double n[3];
    for (;; k++) {
        const double b = bytes_at(q, g, k, n);
        if (b <= q->max_bytes && n[0] * n[1] * n[2] <= (double)NB_GRID_TEXELS_MAX &&
            fmax(n[0], fmax(n[1], n[2])) <= NB_GRID_SIDE_MAX) {
            size_text(b, fits, sizeof fits);
            break;
        }
        if (k >= NB_DOWNSAMPLE_MAX) {
            char tree[96] = "";
            if (g->tree > 0.5 * q->max_bytes) {
                size_text(g->tree, fits, sizeof fits);
                snprintf(tree, sizeof tree, ": OpenVDB reads its tree whole (%s) first", fits);
            }
            return nb_fail(err, NB_ERR_NOMEM,
                           "%s: grid '%s' is %lld x %lld x %lld voxels%s: %s; not even "
                           "--downsample %d (the most) makes it fit%s",
                           path, g->grid, g->full[0], g->full[1], g->full[2],
                           q->downsample > 1 ? " before the downsample" : "", why,
                           NB_DOWNSAMPLE_MAX, tree);
        }
    }
    return nb_fail(err, NB_ERR_NOMEM,
                   "%s: grid '%s' is %lld x %lld x %lld voxels%s: %s; --downsample %d averages "
                   "%d^3 voxels (%.0f x %.0f x %.0f texels, %s)",
                   path, g->grid, g->full[0], g->full[1], g->full[2],
                   q->downsample > 1 ? " before the downsample" : "", why, k, k, n[0], n[1], n[2],
                   fits);
}

/* One value, *v, of texel t: NaN and infinities refused, named by their
 * voxel's index in the file (the first voxel of a downsampled texel's
 * block); below 0 (a simulation's fog leaves small ones) read as 0 and
 * counted where `counts` (a texel stored twice counts once), or refused
 * when asked. */
static nb_status check_value(const char *path, const nb_vdb_grid *g, int K, int refuse_negative,
                             float *v, const long long t[3], int counts, long long *negatives,
                             float *lowest, nb_err *err)
{
    if (*v >= 0 && *v <= FLT_MAX)
        return NB_OK;
    long long at[3], last;
    for (int a = 0; a < 3; a++) { /* a downsampled texel's first voxel */
        nb_downsample_cells(t[a], g->full[a], g->n[a], &at[a], &last);
        at[a] += g->lo[a];
    }
    if (!isfinite(*v) || refuse_negative)
        return nb_fail(err, NB_ERR_FORMAT,
                       "%s: grid '%s': the value at index (%lld, %lld, %lld)%s is %g; "
                       "densities must be finite%s",
                       path, g->grid, at[0], at[1], at[2], K > 1 ? " (its block's mean)" : "",
                       (double)*v,
                       isfinite(*v) ? " and >= 0 (--negative refuse; the default reads "
                                      "them as 0)"
                                    : "");
    *lowest = *v < *lowest ? *v : *lowest;
    *negatives += counts;
    *v = 0;
    return NB_OK;
}

/* The grid's values, each checked (check_value): dense, or its bricks
 * (kernel.h's layout) by the table, each texel at its coordinates, counted
 * at its home (the brick nb_klevel_texel reads it from: a texel on a
 * brick's upper faces, or clamped past the grid, is stored more than
 * once); brick 0 is zeros whatever was sent. */
static nb_status check_values(const char *path, nb_vdb_grid *g, int K, int refuse_negative,
                              long long *negatives, float *lowest, nb_err *err)
{
    nb_status s = NB_OK;
    if (!g->table) {
        const long long count = (long long)g->n[0] * g->n[1] * g->n[2];
        for (long long i = 0; i < count && s == NB_OK; i++) {
            const long long t[3] = { i % g->n[0], i / g->n[0] % g->n[1], i / g->n[0] / g->n[1] };
            s = check_value(path, g, K, refuse_negative, &g->data[i], t, 1, negatives, lowest, err);
        }
        return s;
    }
    const long long B = 1 << NB_OCC_SHIFT, e = B + 1;
    const int onb[3] = { nb_occ_bricks(g->n[0]), nb_occ_bricks(g->n[1]), nb_occ_bricks(g->n[2]) };
    memset(g->data, 0, (size_t)(e * e * e) * sizeof *g->data);
    for (long long b = 0; b < (long long)onb[0] * onb[1] * onb[2] && s == NB_OK; b++) {
        if (!g->table[b])
            continue;
        const long long at[3] = { b % onb[0], b / onb[0] % onb[1], b / onb[0] / onb[1] };
        float *v = g->data + g->table[b];
        for (long long z = 0; z < e; z++)
            for (long long y = 0; y < e; y++)
                for (long long x = 0; x < e && s == NB_OK; x++, v++) {
                    const long long l[3] = { x, y, z };
                    long long t[3];
                    int home = 1;
                    for (int a = 0; a < 3; a++) {
                        const long long u = at[a] * B + l[a];
                        t[a] = u < g->n[a] ? u : g->n[a] - 1;
                        home = home && u < g->n[a] && (l[a] < B || u == g->n[a] - 1);
                    }
                    s = check_value(path, g, K, refuse_negative, v, t, home, negatives, lowest,
                                    err);
                }
    }
    return s;
}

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
                         .level_set_fog = rq && rq->level_set_fog,
                         .list = rq && rq->list_grids,
                         .bricks = rq && rq->bricks,
                         .light_paths = rq ? rq->light_paths : 0,
                         .light_dir = { rq ? rq->light_dir[0] : 0, rq ? rq->light_dir[1] : 0,
                                        rq ? rq->light_dir[2] : 0 },
                         .max_bytes =
                             rq && rq->max_bytes > 0 ? rq->max_bytes : nb_memory_default() };
    nb_vdb_grid g;
#if NB_HAVE_VDB
    const char *here = getenv("NIMBUS_VDB_IN_PROCESS");
    s = here && !strcmp(here, "1") ? vdb_read(path, &q, &g, err) : read_in_child(path, &q, &g, err);
#else
    s = vdb_read(path, &q, &g, err);
#endif
    if (s == NB_ERR_NOMEM && !g.data && g.n[0] > 0)
        return too_large(path, &q, &g, err);
    if (s != NB_OK)
        return s;
    long long negatives = 0;
    char name[160];
    snprintf(name, sizeof name, "%s", path);
    float lowest = 0;
    s = check_values(path, &g, q.downsample, rq && rq->refuse_negative, &negatives, &lowest, err);
    if (s != NB_OK) {
        nb_free(g.data);
        nb_free(g.boxes);
        nb_free(g.table);
        return s;
    }
    /* the occupancy map from the grid's own leaves and tiles (bricks: those stored) */
    if (g.table)
        s = nb_volume_wrap_bricked(g.n, g.data, (size_t)g.stored, g.table, g.bmin, g.bmax, name,
                                   out, err);
    else
        s = nb_volume_wrap_boxes(g.n[0], g.n[1], g.n[2], NB_F32, g.data, g.bmin, g.bmax, name,
                                 g.boxes, g.nboxes, out, err);
    /* --storage bricks on a grid the reader sent dense (a downsample) */
    if (s == NB_OK && rq && rq->bricks && !g.table && (s = nb_volume_brick(*out, err)) != NB_OK) {
        nb_volume_destroy(*out);
        *out = NULL;
    }
    if (s == NB_OK && negatives)
        nb_volume_note_negatives(*out, negatives, lowest);
    if (s == NB_OK && (s = nb_volume_keep_source(*out, &g.source, sizeof g.source)) != NB_OK) {
        nb_volume_destroy(*out);
        *out = NULL;
        return nb_fail(err, s, "%s: out of memory", path);
    }
    g.listing[sizeof g.listing - 1] = '\0'; /* (the reader's process sent it) */
    if (s == NB_OK && q.list && g.listing[0]) {
        char text[sizeof g.listing + 256];
        g.grid[sizeof g.grid - 1] = '\0';
        snprintf(text, sizeof text, "the grid read: %s; the file's grids:\n%s", g.grid, g.listing);
        (void)nb_volume_note_grids(*out, text); /* out of memory: info goes without it */
    }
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

nb_status nb_vdb_box_sample(const char *path, int n, const double (*p)[3], double *out, nb_err *err)
{
    nb_status s = module_ready(path, err);
#if NB_HAVE_VDB
    if (s == NB_OK)
        s = vdb_box_sample ? vdb_box_sample(path, n, p, out, err) : NB_ERR_UNSUPPORTED;
#else
    (void)n, (void)p, (void)out;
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
    if (!l->f || l->vscale != 1 || l->brick) { /* 8-bit texels (t / 255), scaled floats, bricks */
        if (!(f = nb_malloc(count * sizeof *f)))
            return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", path);
        size_t i = 0;
        for (int z = 0; z < l->n[2]; z++)
            for (int y = 0; y < l->n[1]; y++)
                for (int x = 0; x < l->n[0]; x++)
                    f[i++] = (float)(nb_klevel_texel(l, x, y, z) * l->vscale);
    }
    nb_output *o;
    s = nb_output_begin(path, &o, err);
    if (s == NB_OK) {
        size_t ns;
        const void *src = nb_volume_kept_source(v, &ns);
        s = vdb_write(nb_output_temp(o), path, ns == sizeof(nb_vdb_source) ? src : NULL, l->n,
                      f ? f : l->f, vi.bbox_min, vi.bbox_max, err);
    }
    s = s == NB_OK ? nb_output_commit(o, err) : (nb_output_discard(o), s);
    nb_free(f);
    return s;
}
