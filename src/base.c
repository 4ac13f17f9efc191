/* base.c: what every module uses: status codes, error messages, the clock. */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "internal.h"

nb_status nb_fail(nb_err *err, nb_status s, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return s;
}

const char *nb_status_string(nb_status s)
{
    switch (s) {
    case NB_OK: return "ok";
    case NB_ERR_ARG: return "bad argument";
    case NB_ERR_IO: return "input/output error";
    case NB_ERR_FORMAT: return "bad file format";
    case NB_ERR_NOT_FOUND: return "not found";
    case NB_ERR_UNSUPPORTED: return "not supported";
    case NB_ERR_NOMEM: return "out of memory";
    case NB_CANCELLED: return "cancelled";
    }
    return "unknown status";
}

const char *nb_version(void) { return NB_VERSION; }

const char *nb_built_with(void) { return NB_BUILT_WITH; }

double nb_clock_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static void *module_open(const char *file, const char *built, char *why, size_t cap)
{
    char path[4096];
    ssize_t n = readlink("/proc/self/exe", path, sizeof path - strlen(file) - 2);
    if (n > 0) {
        path[n] = '\0';
        char *slash = strrchr(path, '/');
        if (slash) {
            strcpy(slash + 1, file);
            void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (h)
                return h;
        }
    }
    void *h = dlopen(built, RTLD_NOW | RTLD_LOCAL);
    if (!h)
        snprintf(why, cap, "cannot load the module %s: %s", built, dlerror());
    return h;
}

int nb_module_load(const char *file, const char *built, const char *const *names, nb_module_fn *fns,
                   int n, int needed, char *why, size_t cap)
{
    void *h = module_open(file, built, why, cap);
    for (int i = 0; i < n; i++)
        fns[i] = h ? (nb_module_fn)dlsym(h, names[i]) : NULL;
    if (!h)
        return -1;
    for (int i = 0; i < needed; i++)
        if (!fns[i]) {
            snprintf(why, cap, "the module %s lacks its function %s", built, names[i]);
            return -1;
        }
    return 0;
}

/* The files read so far (by device and inode): outputs may not be one.  A
 * ring: past INPUTS_MAX files the oldest are forgotten. */
enum { INPUTS_MAX = 256 };
static struct {
    pthread_mutex_t lock;
    int used, next;
    dev_t dev[INPUTS_MAX];
    ino_t ino[INPUTS_MAX];
} inputs = { .lock = PTHREAD_MUTEX_INITIALIZER };

/* Whether st's file is in the ring (inputs.lock held). */
static int known_input(const struct stat *st)
{
    for (int i = 0; i < inputs.used; i++)
        if (inputs.dev[i] == st->st_dev && inputs.ino[i] == st->st_ino)
            return 1;
    return 0;
}

static void note_input(const struct stat *st)
{
    pthread_mutex_lock(&inputs.lock);
    if (!known_input(st)) {
        inputs.dev[inputs.next] = st->st_dev;
        inputs.ino[inputs.next] = st->st_ino;
        inputs.next = (inputs.next + 1) % INPUTS_MAX;
        inputs.used += inputs.used < INPUTS_MAX;
    }
    pthread_mutex_unlock(&inputs.lock);
}

int nb_is_input(const struct stat *st)
{
    pthread_mutex_lock(&inputs.lock);
    const int known = known_input(st);
    pthread_mutex_unlock(&inputs.lock);
    return known;
}

FILE *nb_open_read(const char *path, const char **why)
{
    /* O_NONBLOCK: a FIFO with no writer would block open() forever */
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
    struct stat st;
    if (fd < 0 || fstat(fd, &st) != 0) {
        *why = strerror(errno);
        if (fd >= 0)
            close(fd);
        return NULL;
    }
    if (!S_ISREG(st.st_mode)) {
        *why = S_ISDIR(st.st_mode)    ? "is a directory"
               : S_ISFIFO(st.st_mode) ? "not a regular file (a FIFO)"
                                      : "not a regular file (a device or socket)";
        close(fd);
        errno = S_ISDIR(st.st_mode) ? EISDIR : EINVAL;
        return NULL;
    }
    note_input(&st);
    int flags = fcntl(fd, F_GETFL);
    FILE *f = flags >= 0 && fcntl(fd, F_SETFL, flags & ~O_NONBLOCK) == 0 ? fdopen(fd, "rb") : NULL;
    if (!f) {
        *why = strerror(errno);
        close(fd);
    }
    return f;
}
