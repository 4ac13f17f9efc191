/* output.c: every file nimbus writes, written whole or not at all.
 *
 * nb_output_begin resolves the target (following symlinks, so a link is
 * written through, not replaced) and opens a hidden temporary for it:
 * .NAME.XXXXXX beside the file, or in $TMPDIR when the target is a device,
 * a pipe or a socket.  The writer fills the temporary (by name or through
 * a stream); nb_output_commit checks that every write, the flush, the sync
 * and the close succeeded, and only then puts the bytes in place:
 *
 *   a new file, or a regular file with one link: the temporary takes the
 *     target's mode (and, for root, its owner) and is renamed over it;
 *   a regular file with several hard links: copied into the file in place
 *     (space reserved first), so the links stay one file;
 *   a device, pipe or socket: copied into it, never replaced (/dev/null
 *     stays a device, /dev/stdout prints); a FIFO's reader is waited for
 *     3 s at most.
 *
 * A failure anywhere removes the temporary and leaves the target as it was
 * (except a hard-linked file whose in-place copy fails after its space was
 * reserved, which the message says).  Temporaries not yet committed are
 * listed in a fixed table, so a signal handler can remove them
 * (nb_output_remove_temps, async-signal-safe; nb_output_handle_signals
 * installs one for every signal that ends a process, and ignores SIGPIPE
 * and SIGXFSZ so that such writes fail and are reported); an exit() with
 * some left (libjpeg exits on a full disk) removes them too.  A commit of
 * several files (a NRRD's header and data) installs them with those
 * signals blocked: a signal leaves both or neither.  A SIGKILL, which no
 * handler sees, is answered by a process of its own that removes what is
 * left once this one is gone (nb_output_reap_on_kill).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "internal.h"
#include "nimbus_test.h"

enum { PATH_CAP = 4096 + 64, SLOTS = 64, LINKS_MAX = 40, FIFO_WAIT_MS = 3000 };

typedef enum kind { NEW_FILE, REGULAR, LINKED, STREAM } kind;

struct nb_output {
    char path[PATH_CAP];   /* as the caller named it, for messages */
    char target[PATH_CAP]; /* the file it resolves to               */
    char *tmp;             /* the temporary: this output's slot      */
    const char *written;   /* what writers write: tmp, or /dev/full  */
    kind kind;
    struct stat st; /* the target's, when it exists           */
    int fd, slot, fail_sync;
    int full_fd;        /* the test hook's /dev/full, or -1        */
    char full_name[32]; /* /proc/self/fd/N of it: writers that
                           unlink what they fail to write (OpenEXR)
                           cannot remove the device                */
    FILE *stream;
};

/* ---- the temporaries a signal may have to remove --------------------- */

typedef struct slot {
    atomic_int state; /* 0 free, 1 taken, 2 tmp names a file to remove */
    char tmp[PATH_CAP];
} slot;

static slot own_slots[SLOTS];
/* the table: own_slots, or the same in memory shared with the reaper */
static slot *_Atomic slots_at = own_slots;
static inline slot *slots(void) { return atomic_load(&slots_at); }

static void at_exit(void) { nb_output_remove_temps(); }

static void register_exit(void)
{
    atexit(at_exit); /* a library that calls exit() (libjpeg on a full disk) */
}

static int take_slot(void)
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, register_exit);
    for (int i = 0; i < SLOTS; i++) {
        int free_ = 0;
        if (atomic_compare_exchange_strong(&slots()[i].state, &free_, 1))
            return i;
    }
    return -1;
}

/* ---- the reaper: what a SIGKILL leaves --------------------------------- */

/* A process of its own, forked before any output begins, sharing the table
 * with this one: it waits for the end of a pipe whose other end only this
 * process holds (close-on-exec), so it sees this one end however it ends,
 * SIGKILL included, then removes the temporaries still listed.  It keeps
 * no other descriptor (a pipe a caller reads to its end stays closable)
 * and ignores the signals a terminal or a job launcher sends a group.
 * Its command line is its parent's; its name (ps -o comm) nimbus-reaper. */
static void reap_after_parent(int fd, const slot *table)
{
    prctl(PR_SET_NAME, "nimbus-reaper"); /* what ps and top show */
    for (int sig = 1; sig < NSIG; sig++)
        if (sig != SIGKILL && sig != SIGSTOP && sig != SIGCHLD)
            signal(sig, SIG_IGN);
    if (fd > 0)
        close_range(0, (unsigned)fd - 1, 0);
    close_range((unsigned)fd + 1, ~0u, 0);
    char c;
    while (read(fd, &c, 1) != 0 && errno == EINTR)
        ;
    for (int i = 0; i < SLOTS; i++)
        if (atomic_load(&table[i].state) == 2)
            unlink(table[i].tmp);
    _exit(0);
}

static void start_reaper(void)
{
    slot *shared =
        mmap(NULL, sizeof own_slots, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    if (shared == MAP_FAILED)
        return; /* best effort: the signal handlers still remove them */
    int p[2];
    if (pipe2(p, O_CLOEXEC) != 0) {
        munmap(shared, sizeof own_slots);
        return;
    }
    const pid_t pid = fork();
    if (pid == 0) {
        close(p[1]);
        reap_after_parent(p[0], shared);
    }
    close(p[0]);
    if (pid < 0) {
        close(p[1]);
        munmap(shared, sizeof own_slots);
        return;
    }
    /* p[1] stays open, unnamed, until this process ends */
    for (int i = 0; i < SLOTS; i++) { /* none is taken yet: the order of the calls */
        memcpy(shared[i].tmp, own_slots[i].tmp, PATH_CAP);
        atomic_store(&shared[i].state, atomic_load(&own_slots[i].state));
    }
    atomic_store(&slots_at, shared);
}

void nb_output_reap_on_kill(void)
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, start_reaper);
}

void nb_output_remove_temps(void)
{
    for (int i = 0; i < SLOTS; i++)
        if (atomic_load(&slots()[i].state) == 2)
            unlink(slots()[i].tmp); /* async-signal-safe */
}

/* The signals whose default action ends the process, which would leave
 * temporaries behind: the ones another process sends (a handler is
 * installed unless the signal is ignored, as under nohup), and the faults
 * a crash raises (a handler only where none is: a sanitizer keeps its
 * own).  SIGPIPE and SIGXFSZ are ignored instead, so a write to a closed
 * pipe or past a file-size limit fails, and is reported, rather than
 * killing the process mid-write. */
static const int sent_signals[] = { SIGHUP,  SIGINT,    SIGQUIT, SIGTERM, SIGUSR1, SIGUSR2,
                                    SIGALRM, SIGVTALRM, SIGPROF, SIGXCPU, SIGPOLL, SIGPWR };
static const int fault_signals[] = { SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGTRAP, SIGSYS };
#define COUNT(a) (sizeof(a) / sizeof((a)[0]))

static void on_signal(int sig)
{
    nb_output_remove_temps();
    signal(sig, SIG_DFL);
    raise(sig);
}

static void install(int sig, int only_over_default)
{
    struct sigaction sa, old;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    if (sigaction(sig, NULL, &old) != 0)
        return;
    if (only_over_default ? old.sa_handler == SIG_DFL : old.sa_handler != SIG_IGN)
        sigaction(sig, &sa, NULL);
}

void nb_output_handle_signals(void)
{
    nb_output_reap_on_kill();
    for (size_t i = 0; i < COUNT(sent_signals); i++)
        install(sent_signals[i], 0);
    for (int sig = SIGRTMIN; sig <= SIGRTMAX; sig++)
        install(sig, 1); /* real-time signals end a process too */
    for (size_t i = 0; i < COUNT(fault_signals); i++)
        install(fault_signals[i], 1);
    signal(SIGPIPE, SIG_IGN);
    signal(SIGXFSZ, SIG_IGN);
}

/* Blocks every signal sent to end the process (the old mask into *was):
 * between a temporary's creation and its slot's marking,
 * and while a commit puts several files in place (a NRRD's header and
 * data: both or neither). */
static void block_signals(sigset_t *was)
{
    sigset_t block;
    sigemptyset(&block);
    for (size_t i = 0; i < COUNT(sent_signals); i++)
        sigaddset(&block, sent_signals[i]);
    for (int sig = SIGRTMIN; sig <= SIGRTMAX; sig++)
        sigaddset(&block, sig);
    pthread_sigmask(SIG_BLOCK, &block, was);
}

/* ---- the test hook ------------------------------------------------------ */

static atomic_int hook_countdown, hook_stage;

void nb_output_fail_at(int n, int at_sync)
{
    atomic_store(&hook_stage, at_sync);
    atomic_store(&hook_countdown, n > 0 ? n : 0);
}

/* 0: no failure; 1: this output's writes fail; 2: its sync fails. */
static int hooked(void)
{
    int c = atomic_load(&hook_countdown);
    while (c > 0)
        if (atomic_compare_exchange_weak(&hook_countdown, &c, c - 1))
            return c == 1 ? 1 + atomic_load(&hook_stage) : 0;
    return 0;
}

/* ---- resolving ---------------------------------------------------------- */

static size_t dir_len(const char *p)
{
    const char *slash = strrchr(p, '/');
    return slash ? (size_t)(slash - p + 1) : 0;
}

/* The file path names after its symlinks, into out; *exists and *st for
 * it.  A dangling link resolves to the file it would create. */
static nb_status resolve(const char *path, char *out, int *exists, struct stat *st, nb_err *err)
{
    if (!*path)
        return nb_fail(err, NB_ERR_ARG, "an empty file name");
    if (strlen(path) >= PATH_CAP - 64)
        return nb_fail(err, NB_ERR_ARG, "%s: the file name is too long", path);
    snprintf(out, PATH_CAP, "%s", path);
    if (stat(path, st) == 0) {
        *exists = 1;
        /* a regular file is renamed over where it really is; anything else
         * is opened by the name given (/dev/stdout's link is no path) */
        char *real = S_ISREG(st->st_mode) ? realpath(path, NULL) : NULL;
        if (real && strlen(real) < PATH_CAP - 64)
            snprintf(out, PATH_CAP, "%s", real);
        free(real);
        return NB_OK;
    }
    if (errno != ENOENT)
        return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(errno));
    /* a new file, or a dangling link: the file it would create */
    for (int hop = 0; hop <= LINKS_MAX; hop++) {
        if (lstat(out, st) != 0) {
            if (errno == ENOENT) {
                *exists = 0;
                return NB_OK;
            }
            return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(errno));
        }
        if (!S_ISLNK(st->st_mode)) {
            *exists = 1;
            return NB_OK;
        }
        char link[PATH_CAP];
        ssize_t n = readlink(out, link, sizeof link - 1);
        if (n < 0)
            return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(errno));
        link[n] = '\0';
        size_t d = link[0] == '/' ? 0 : dir_len(out);
        if (d + (size_t)n >= PATH_CAP - 64)
            return nb_fail(err, NB_ERR_ARG, "%s: the file it links to has too long a name", path);
        memmove(out + d, link, (size_t)n + 1);
    }
    return nb_fail(err, NB_ERR_IO, "%s: %s", path, strerror(ELOOP));
}

static kind kind_of(int exists, const struct stat *st)
{
    if (!exists)
        return NEW_FILE;
    if (S_ISREG(st->st_mode))
        return st->st_nlink > 1 ? LINKED : REGULAR;
    return STREAM;
}

/* What can be said before any work: a target that is a directory, a file
 * the user may not write, a directory that is missing or not writable. */
static nb_status check(const char *path, char *target, kind *k, struct stat *st, nb_err *err)
{
    int exists;
    nb_status s = resolve(path, target, &exists, st, err);
    if (s != NB_OK)
        return s;
    *k = kind_of(exists, st);
    if (exists && S_ISREG(st->st_mode) && nb_is_input(st))
        return nb_fail(err, NB_ERR_ARG,
                       "%s: is a file this run reads (a volume, its data file or an occlusion "
                       "grid): writing it would destroy it; choose another name",
                       path);
    if (exists && S_ISDIR(st->st_mode))
        return nb_fail(err, NB_ERR_IO, "%s: is a directory", path);
    if (exists && access(target, W_OK) != 0)
        return nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", path, strerror(errno));
    if (*k == STREAM) { /* its temporary goes in $TMPDIR: there, and writable? */
        const char *t = getenv("TMPDIR");
        const char *tdir = t && *t ? t : "/tmp";
        struct stat ts;
        const char *why = stat(tdir, &ts) != 0        ? "missing"
                          : !S_ISDIR(ts.st_mode)      ? "not a directory"
                          : access(tdir, W_OK | X_OK) ? "not writable"
                                                      : NULL;
        if (why)
            return nb_fail(err, NB_ERR_IO, "%s: its temporary goes in %s (TMPDIR), which is %s",
                           path, tdir, why);
        return NB_OK;
    }
    /* the temporary, .NAME.XXXXXX beside it, must be a legal name too */
    const size_t base = strlen(target + dir_len(target));
    if (base + 8 > NAME_MAX)
        return nb_fail(err, NB_ERR_ARG,
                       "%s: a name of %zu bytes: at most %d, for the temporary it is written "
                       "to first (.NAME.XXXXXX)",
                       path, base, NAME_MAX - 8);
    char dir[PATH_CAP];
    size_t d = dir_len(target);
    snprintf(dir, sizeof dir, "%.*s", d ? (int)d : 1, d ? target : ".");
    struct stat ds;
    if (stat(dir, &ds) != 0)
        return nb_fail(err, NB_ERR_IO, "%s: cannot write in %s: %s", path, dir, strerror(errno));
    if (!S_ISDIR(ds.st_mode))
        return nb_fail(err, NB_ERR_IO, "%s: %s is not a directory", path, dir);
    if (access(dir, W_OK | X_OK) != 0)
        return nb_fail(err, NB_ERR_IO, "%s: cannot write in %s: %s", path, dir, strerror(errno));
    return NB_OK;
}

/* What nb_output_check saw of each name (the last CHECKED_MAX), so that
 * nb_output_begin, minutes of rendering later, writes only to the file
 * that was checked: a file that took another's place at the name
 * meanwhile (a link planted in a shared directory) is refused. */
enum { CHECKED_MAX = 64 };
static struct {
    pthread_mutex_t lock;
    int next;
    struct {
        uint64_t name; /* a hash of the name, 0: free */
        int exists;
        dev_t dev;
        ino_t ino;
    } e[CHECKED_MAX];
} checked = { .lock = PTHREAD_MUTEX_INITIALIZER };

static uint64_t name_hash(const char *p)
{
    uint64_t h = 0xcbf29ce484222325ull;
    for (; *p; p++)
        h = (h ^ (unsigned char)*p) * 0x100000001b3ull;
    return h | 1;
}

nb_status nb_output_check(const char *path, nb_err *err)
{
    char target[PATH_CAP];
    kind k;
    struct stat st;
    nb_status s = check(path, target, &k, &st, err);
    if (s == NB_OK && k != STREAM) {
        pthread_mutex_lock(&checked.lock);
        const uint64_t h = name_hash(path);
        int i = 0;
        while (i < CHECKED_MAX && checked.e[i].name != h)
            i++;
        if (i == CHECKED_MAX)
            i = checked.next, checked.next = (checked.next + 1) % CHECKED_MAX;
        checked.e[i].name = h;
        checked.e[i].exists = k != NEW_FILE;
        checked.e[i].dev = st.st_dev, checked.e[i].ino = st.st_ino;
        pthread_mutex_unlock(&checked.lock);
    }
    return s;
}

/* Whether path, checked before as existing, is now another file. */
static int changed_since_check(const char *path, kind k, const struct stat *st)
{
    pthread_mutex_lock(&checked.lock);
    const uint64_t h = name_hash(path);
    int changed = 0;
    for (int i = 0; i < CHECKED_MAX; i++)
        if (checked.e[i].name == h && checked.e[i].exists)
            changed = k == NEW_FILE || k == STREAM || checked.e[i].dev != st->st_dev ||
                      checked.e[i].ino != st->st_ino;
    pthread_mutex_unlock(&checked.lock);
    return changed;
}

int nb_output_same(const char *a, const char *b)
{
    char ra[PATH_CAP], rb[PATH_CAP];
    struct stat sa, sb;
    int ea, eb;
    if (resolve(a, ra, &ea, &sa, NULL) != NB_OK || resolve(b, rb, &eb, &sb, NULL) != NB_OK)
        return !strcmp(a, b);
    if (ea && eb)
        return sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
    if (ea != eb)
        return 0;
    /* two new files: the same name in the same directory */
    char da[PATH_CAP], db[PATH_CAP];
    size_t la = dir_len(ra), lb = dir_len(rb);
    snprintf(da, sizeof da, "%.*s", la ? (int)la : 1, la ? ra : ".");
    snprintf(db, sizeof db, "%.*s", lb ? (int)lb : 1, lb ? rb : ".");
    struct stat xa, xb;
    if (stat(da, &xa) != 0 || stat(db, &xb) != 0)
        return !strcmp(ra, rb);
    return xa.st_dev == xb.st_dev && xa.st_ino == xb.st_ino && !strcmp(ra + la, rb + lb);
}

/* ---- writing -------------------------------------------------------------- */

static void release(nb_output *o)
{
    if (o->stream)
        fclose(o->stream);
    else if (o->fd >= 0)
        close(o->fd);
    if (o->full_fd >= 0)
        close(o->full_fd);
    if (o->slot >= 0) {
        if (atomic_load(&slots()[o->slot].state) == 2)
            unlink(o->tmp);
        atomic_store(&slots()[o->slot].state, 0);
    }
    nb_free(o);
}

nb_status nb_output_begin(const char *path, nb_output **out, nb_err *err)
{
    *out = NULL;
    nb_output *o = nb_calloc(1, sizeof *o);
    if (!o)
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", path);
    o->fd = o->full_fd = -1;
    o->slot = take_slot();
    if (o->slot < 0) {
        nb_free(o);
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: more than %d files open for writing", path,
                       SLOTS);
    }
    snprintf(o->path, sizeof o->path, "%s", path);
    nb_status s = check(path, o->target, &o->kind, &o->st, err);
    if (s == NB_OK && changed_since_check(path, o->kind, &o->st))
        s = nb_fail(err, NB_ERR_IO,
                    "%s: another file took its name after it was checked: not written", path);
    if (s != NB_OK) {
        release(o);
        return s;
    }
    /* the temporary: .NAME.XXXXXX beside the target, or in $TMPDIR */
    o->tmp = slots()[o->slot].tmp;
    const char *base = o->target + dir_len(o->target);
    const char *t = getenv("TMPDIR");
    int n = o->kind == STREAM
                ? snprintf(o->tmp, PATH_CAP, "%s/.nimbus.XXXXXX", t && *t ? t : "/tmp")
                : snprintf(o->tmp, PATH_CAP, "%.*s.%s.XXXXXX", (int)dir_len(o->target), o->target,
                           base);
    /* no signal between the temporary's creation and its slot's marking,
     * or the handler would not know to remove it */
    sigset_t was;
    block_signals(&was);
    errno = ENAMETOOLONG;
    o->fd = n > 0 && n < PATH_CAP ? mkostemp(o->tmp, O_CLOEXEC) : -1;
    const int e = errno;
    if (o->fd >= 0)
        atomic_store(&slots()[o->slot].state, 2);
    pthread_sigmask(SIG_SETMASK, &was, NULL);
    if (o->fd < 0) {
        atomic_store(&slots()[o->slot].state, 0);
        o->slot = -1;
        release(o);
        return nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", path, strerror(e));
    }
    if (o->kind == REGULAR || o->kind == LINKED) {
        /* the target's mode, and for root its owner (best effort) */
        fchmod(o->fd, o->st.st_mode & 07777);
        if (geteuid() == 0 && (o->st.st_uid != 0 || o->st.st_gid != 0) &&
            fchown(o->fd, o->st.st_uid, o->st.st_gid) == 0)
            fchmod(o->fd, o->st.st_mode & 07777); /* chown clears set-id bits */
    } else {
        /* a new file gets 0666 less the umask, as open(2) would give it */
        mode_t mask = umask(0);
        umask(mask);
        fchmod(o->fd, 0666 & ~mask);
    }
    int h = hooked();
    o->written = o->tmp;
    if (h == 1 && (o->full_fd = open("/dev/full", O_WRONLY | O_CLOEXEC)) >= 0) {
        snprintf(o->full_name, sizeof o->full_name, "/proc/self/fd/%d", o->full_fd);
        o->written = o->full_name;
    }
    o->fail_sync = h == 2;
    *out = o;
    return NB_OK;
}

const char *nb_output_path(const nb_output *o) { return o->path; }

const char *nb_output_temp(const nb_output *o) { return o->written; }

FILE *nb_output_stream(nb_output *o, nb_err *err)
{
    if (o->stream)
        return o->stream;
    int fd = dup(o->full_fd >= 0 ? o->full_fd : o->fd);
    FILE *f = fd >= 0 ? fdopen(fd, "wb") : NULL;
    if (!f) {
        nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", o->path, strerror(errno));
        if (fd >= 0)
            close(fd);
        return NULL;
    }
    return o->stream = f;
}

void nb_output_discard(nb_output *o)
{
    if (o)
        release(o);
}

/* Copies the temporary's bytes into fd (the target, opened), from the
 * start; the count into *size. */
static int copy_into(int from, int to, off_t *size)
{
    char buf[1 << 16];
    off_t total = 0;
    if (lseek(from, 0, SEEK_SET) != 0)
        return -1;
    for (;;) {
        ssize_t n = read(from, buf, sizeof buf);
        if (n < 0 && errno == EINTR)
            continue;
        if (n < 0)
            return -1;
        if (n == 0)
            break;
        for (ssize_t done = 0; done < n;) {
            ssize_t w = write(to, buf + done, (size_t)(n - done));
            if (w < 0 && errno == EINTR)
                continue;
            if (w <= 0)
                return -1;
            done += w;
        }
        total += n;
    }
    *size = total;
    return 0;
}

/* The message for errno, for what failed. */
static nb_status fail_errno(const nb_output *o, const char *what, nb_err *err)
{
    int e = errno;
    return nb_fail(err, e == ENOMEM ? NB_ERR_NOMEM : NB_ERR_IO, "%s: %s: %s", o->path, what,
                   strerror(e));
}

/* Every write of the temporary checked, flushed and synced. */
static nb_status finish(nb_output *o, nb_err *err)
{
    if (o->stream) {
        int bad = fflush(o->stream) != 0 || ferror(o->stream);
        int e = bad ? errno : 0;
        if (fclose(o->stream) != 0 && !bad)
            bad = 1, e = errno;
        o->stream = NULL;
        if (bad) {
            errno = e ? e : EIO;
            return fail_errno(o, "cannot write", err);
        }
    }
    if (o->fail_sync)
        errno = EIO;
    if (o->fail_sync || fsync(o->fd) != 0)
        return fail_errno(o, "cannot write (sync)", err);
    return NB_OK;
}

/* A new or singly linked file: renamed over the target. */
static nb_status install_rename(nb_output *o, nb_err *err)
{
    if (rename(o->tmp, o->target) != 0)
        return fail_errno(o, "cannot put the finished file in place", err);
    atomic_store(&slots()[o->slot].state, 1); /* nothing left to remove */
    char dir[PATH_CAP];
    size_t d = dir_len(o->target);
    snprintf(dir, sizeof dir, "%.*s", d ? (int)d : 1, d ? o->target : ".");
    int dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) {
        fsync(dfd); /* the rename itself, on a crash (best effort) */
        close(dfd);
    }
    return NB_OK;
}

/* A hard-linked file or a stream: the bytes copied in. */
static nb_status install_copy(nb_output *o, nb_err *err)
{
    int to;
    if (o->kind == STREAM && S_ISFIFO(o->st.st_mode)) {
        /* a FIFO: its reader waited for FIFO_WAIT_MS, not forever (open(2)
         * blocks until one comes), then the bytes written as to a pipe */
        for (int waited = 0;; waited += 20) {
            to = open(o->target, O_WRONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
            if (to >= 0 || errno != ENXIO || waited >= FIFO_WAIT_MS)
                break;
            nanosleep(&(struct timespec){ 0, 20 * 1000 * 1000 }, NULL);
        }
        if (to < 0 && errno == ENXIO)
            return nb_fail(err, NB_ERR_IO, "%s: a FIFO that nothing reads (waited %d s)", o->path,
                           FIFO_WAIT_MS / 1000);
        int flags = to >= 0 ? fcntl(to, F_GETFL) : -1;
        if (flags >= 0)
            fcntl(to, F_SETFL, flags & ~O_NONBLOCK);
    } else {
        to =
            open(o->target, O_WRONLY | O_CLOEXEC | O_NOCTTY | (o->kind == LINKED ? O_NOFOLLOW : 0));
    }
    if (to < 0)
        return fail_errno(o, "cannot write", err);
    struct stat now;
    if (o->kind == LINKED && (fstat(to, &now) != 0 || now.st_dev != o->st.st_dev ||
                              now.st_ino != o->st.st_ino)) { /* another file at the name */
        close(to);
        return nb_fail(err, NB_ERR_IO,
                       "%s: another file took its name while it was written: "
                       "not written",
                       o->path);
    }
    off_t size = 0;
    struct stat tst;
    if (o->kind == LINKED && fstat(o->fd, &tst) == 0 && tst.st_size > 0 &&
        fallocate(to, FALLOC_FL_KEEP_SIZE, 0, tst.st_size) != 0 && errno != EOPNOTSUPP) {
        nb_status s = fail_errno(o, "cannot write", err); /* the file is as it was */
        close(to);
        return s;
    }
    int bad = copy_into(o->fd, to, &size) != 0;
    if (!bad && o->kind == LINKED)
        bad = ftruncate(to, size) != 0 || fsync(to) != 0;
    int e = bad ? errno : 0;
    if (close(to) != 0 && !bad)
        bad = 1, e = errno;
    if (!bad)
        return NB_OK;
    errno = e ? e : EIO;
    return fail_errno(
        o, o->kind == LINKED ? "writing in place failed, the file is damaged" : "cannot write",
        err);
}

nb_status nb_output_commit_all(nb_output *const *o, int n, nb_err *err)
{
    /* every file finished before any is put in place; then the copies,
     * which can fail half-way, before the renames, which hardly can */
    nb_status s = NB_OK;
    for (int i = 0; i < n && s == NB_OK; i++)
        if (o[i])
            s = finish(o[i], err);
    /* no signal between the files' installs: all of them, or (a failure)
     * those before it; a signal that came meanwhile acts after */
    sigset_t was;
    if (n > 1)
        block_signals(&was);
    for (int i = 0; i < n && s == NB_OK; i++)
        if (o[i] && (o[i]->kind == LINKED || o[i]->kind == STREAM))
            s = install_copy(o[i], err);
    for (int i = 0; i < n && s == NB_OK; i++)
        if (o[i] && (o[i]->kind == NEW_FILE || o[i]->kind == REGULAR))
            s = install_rename(o[i], err);
    if (n > 1)
        pthread_sigmask(SIG_SETMASK, &was, NULL);
    for (int i = 0; i < n; i++)
        if (o[i])
            release(o[i]);
    return s;
}

nb_status nb_output_commit(nb_output *o, nb_err *err) { return nb_output_commit_all(&o, 1, err); }
