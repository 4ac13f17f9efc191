/* test_output.c: every output is written whole or not at all (output.c).
 * A full disk (the write-failure hook: writes into /dev/full; and a real
 * tmpfs of 64 KiB where the test may mount one) or a failed sync leaves
 * the old file as it was and no temporary; symlinks are written through;
 * hard links stay one file; a file keeps its mode; devices stay devices;
 * several outputs go in all together or not at all. */
#define _GNU_SOURCE
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <unistd.h>

#include "check.h"
#include "nimbus.h"
#include "nimbus_test.h"

static char dir[4096];

static const char *in(const char *name)
{
    static char p[8][4200];
    static int k;
    char *s = p[k++ % 8];
    snprintf(s, sizeof p[0], "%s/%s", dir, name);
    return s;
}

static void fresh_dir(const char *name)
{
    snprintf(dir, sizeof dir, "%s/%s", test_dir(), name);
    mkdir(dir, 0755);
}

static int entries(void) { return check_entries(dir); }

static float px[16 * 12 * 4];

static void fill(float v)
{
    for (size_t i = 0; i < sizeof px / sizeof px[0]; i++)
        px[i] = i % 4 == 3 ? 1.0f : v * (float)(i % 7) / 7.0f;
}

/* The whole file, malloc'd; its size in *n (-1: unreadable). */
static char *slurp(const char *path, long *n)
{
    FILE *f = fopen(path, "rb");
    *n = -1;
    if (!f)
        return NULL;
    char *b = malloc(1 << 20);
    *n = b ? (long)fread(b, 1, 1 << 20, f) : -1;
    fclose(f);
    return b;
}

static int same_bytes(const char *a, const char *b)
{
    long na, nb;
    char *x = slurp(a, &na), *y = slurp(b, &nb);
    int same = na >= 0 && na == nb && !memcmp(x, y, (size_t)na);
    free(x);
    free(y);
    return same;
}

static void copy_file(const char *from, const char *to)
{
    long n;
    char *b = slurp(from, &n);
    FILE *f = fopen(to, "wb");
    if (f && n > 0)
        fwrite(b, 1, (size_t)n, f);
    if (f)
        fclose(f);
    free(b);
}

/* For each writer (PNG, EXR, OpenImageIO's TIFF and JPEG) and each fault
 * (the writes, the sync): the old file intact, the reason given, nothing
 * left behind. */
static void a_full_disk_keeps_the_old_file(void)
{
    fresh_dir("full");
    static const char *const names[] = { "a.png", "a.exr", "a.tif", "a.jpg" };
    nb_err err;
    for (int k = 0; k < 4; k++) {
        fill(0.5f);
        CHECK(nb_image_write(in(names[k]), 16, 12, px, &err) == NB_OK, "%s", err.msg);
        copy_file(in(names[k]), in("keep"));
        for (int at_sync = 0; at_sync < 2; at_sync++) {
            int before = entries();
            fill(0.9f);
            nb_output_fail_at(1, at_sync);
            nb_status s = nb_image_write(in(names[k]), 16, 12, px, &err);
            nb_output_fail_at(0, 0);
            CHECK(s == NB_ERR_IO, "%s (sync %d): status %d", names[k], at_sync, s);
            /* the writer's own reason (ENOSPC from /dev/full), or the sync's */
            CHECK(strstr(err.msg, names[k]) && (at_sync ? strstr(err.msg, "sync") != NULL
                                                        : strstr(err.msg, "space") != NULL ||
                                                              strstr(err.msg, "rite") != NULL),
                  "%s: %s", names[k], err.msg);
            CHECK(same_bytes(in(names[k]), in("keep")), "%s (sync %d) changed", names[k], at_sync);
            CHECK(entries() == before, "%s: %d files left", names[k], entries() - before);
        }
    }
}

/* The same on a real filesystem with no space left, where one can be
 * mounted (root): the writers must see their own failed writes. */
static void a_real_full_disk_keeps_the_old_file(void)
{
    fresh_dir("tmpfs");
    if (geteuid() != 0 || mount("tmpfs", dir, "tmpfs", 0, "size=64k") != 0) {
        printf("skipped: cannot mount a tmpfs here (%s)\n", strerror(errno));
        check_skipped = 1;
        return;
    }
    static const char *const names[] = { "b.png", "b.exr", "b.hdr" };
    nb_err err;
    fill(0.5f);
    for (int k = 0; k < 3; k++)
        CHECK(nb_image_write(in(names[k]), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    /* fill what is left */
    int fd = open(in("filler"), O_WRONLY | O_CREAT, 0644);
    static char zeros[4096];
    while (fd >= 0 && write(fd, zeros, sizeof zeros) > 0) {
    }
    if (fd >= 0)
        close(fd);
    char keep[3][256];
    long n[3];
    for (int k = 0; k < 3; k++) {
        char *b = slurp(in(names[k]), &n[k]);
        memcpy(keep[k], b, n[k] < 256 ? (size_t)n[k] : 256);
        free(b);
    }
    static float big[256 * 256 * 4];
    for (size_t i = 0; i < sizeof big / sizeof big[0]; i++)
        big[i] = (float)((i * 2654435761u) % 1000) / 999.0f;
    int before = entries();
    for (int k = 0; k < 3; k++) {
        CHECK(nb_image_write(in(names[k]), 256, 256, big, &err) == NB_ERR_IO, "%s written",
              names[k]);
        long m;
        char *b = slurp(in(names[k]), &m);
        CHECK(m == n[k] && !memcmp(b, keep[k], m < 256 ? (size_t)m : 256), "%s changed", names[k]);
        free(b);
    }
    CHECK(entries() == before, "%d files left", entries() - before);
    umount2(dir, MNT_DETACH);
}

/* A symlink is written through; a dangling one creates its file. */
static void symlinks_are_written_through(void)
{
    fresh_dir("links");
    nb_err err;
    fill(0.3f);
    CHECK(nb_image_write(in("real.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    symlink("real.png", in("link.png"));
    fill(0.7f);
    CHECK(nb_image_write(in("link.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    struct stat st;
    CHECK(lstat(in("link.png"), &st) == 0 && S_ISLNK(st.st_mode), "the link was replaced");
    CHECK(nb_image_write(in("direct.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    CHECK(same_bytes(in("real.png"), in("direct.png")), "not written through the link");
    symlink("new.png", in("dangling.png"));
    CHECK(nb_image_write(in("dangling.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    CHECK(lstat(in("dangling.png"), &st) == 0 && S_ISLNK(st.st_mode) &&
              same_bytes(in("new.png"), in("direct.png")),
          "a dangling link");
    symlink("loop2.png", in("loop1.png"));
    symlink("loop1.png", in("loop2.png"));
    CHECK(nb_image_write(in("loop1.png"), 16, 12, px, &err) == NB_ERR_IO &&
              strstr(err.msg, "symbolic links"),
          "a loop: %s", err.msg);
    CHECK(nb_output_same(in("link.png"), in("real.png")) &&
              nb_output_same(in("dangling.png"), in("new.png")) &&
              nb_output_same(in("nothing.png"), in("./nothing.png")) &&
              !nb_output_same(in("real.png"), in("new.png")),
          "same files");
}

/* Hard links stay one file; the mode stays (0600 stays 0600). */
static void links_and_modes_stay(void)
{
    fresh_dir("modes");
    nb_err err;
    fill(0.2f);
    CHECK(nb_image_write(in("a.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    chmod(in("a.png"), 0600);
    link(in("a.png"), in("b.png"));
    fill(0.8f);
    CHECK(nb_image_write(in("b.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    struct stat sa, sb;
    CHECK(stat(in("a.png"), &sa) == 0 && stat(in("b.png"), &sb) == 0 && sa.st_ino == sb.st_ino &&
              sa.st_nlink == 2,
          "the hard link was broken");
    CHECK((sa.st_mode & 07777) == 0600, "mode %o", sa.st_mode & 07777);
    CHECK(nb_image_write(in("c.png"), 16, 12, px, &err) == NB_OK &&
              same_bytes(in("a.png"), in("c.png")),
          "the linked file was not rewritten");
    CHECK(nb_output_same(in("a.png"), in("b.png")), "hard links are one file");
    mode_t old = umask(077);
    CHECK(nb_image_write(in("d.png"), 16, 12, px, &err) == NB_OK, "%s", err.msg);
    umask(old);
    CHECK(stat(in("d.png"), &sa) == 0 && (sa.st_mode & 07777) == 0600, "umask: mode %o",
          sa.st_mode & 07777);
}

/* A device is written into, never replaced; a directory is refused. */
static void devices_stay_devices(void)
{
    fresh_dir("devices");
    nb_err err;
    nb_output *o;
    CHECK(nb_output_begin("/dev/null", &o, &err) == NB_OK, "%s", err.msg);
    FILE *f = nb_output_stream(o, &err);
    CHECK(f && fputs("{}\n", f) >= 0, "stream");
    CHECK(nb_output_commit(o, &err) == NB_OK, "%s", err.msg);
    struct stat st;
    CHECK(stat("/dev/null", &st) == 0 && S_ISCHR(st.st_mode), "/dev/null is no longer a device");
    CHECK(nb_output_begin("/dev/full", &o, &err) == NB_OK, "%s", err.msg);
    f = nb_output_stream(o, &err);
    CHECK(f && fputs("{}\n", f) >= 0, "stream");
    CHECK(nb_output_commit(o, &err) == NB_ERR_IO && strstr(err.msg, "space"), "/dev/full: %s",
          err.msg);
    mkdir(in("d.png"), 0755);
    CHECK(nb_output_check(in("d.png"), &err) == NB_ERR_IO && strstr(err.msg, "directory"),
          "a directory: %s", err.msg);
    CHECK(nb_output_check(in("no/such/x.png"), &err) == NB_ERR_IO &&
              strstr(err.msg, "No such file"),
          "no directory: %s", err.msg);
    CHECK(nb_image_check_path(in(".png"), &err) == NB_ERR_ARG, "a name that is only .png");
}

/* Several outputs: all in place, or none (a failed one keeps the others
 * out, whichever fails). */
static void outputs_go_in_together(void)
{
    fresh_dir("together");
    nb_err err;
    fill(0.4f);
    for (int failing = 0; failing < 3; failing++) {
        const char *names[3] = { in("x.png"), in("y.exr"), in("z.png") };
        int before = entries();
        nb_output *o[3] = { NULL, NULL, NULL };
        for (int k = 0; k < 3; k++) {
            if (k == failing)
                nb_output_fail_at(1, 1);
            CHECK(nb_output_begin(names[k], &o[k], &err) == NB_OK, "%s", err.msg);
            CHECK(nb_image_write_to(o[k], 16, 12, px, &err) == NB_OK, "%s", err.msg);
        }
        nb_output_fail_at(0, 0);
        CHECK(nb_output_commit_all(o, 3, &err) == NB_ERR_IO, "output %d did not fail", failing);
        CHECK(entries() == before, "output %d failing: %d files left", failing, entries() - before);
    }
    nb_output *o[2] = { NULL, NULL };
    CHECK(nb_output_begin(in("x.png"), &o[0], &err) == NB_OK &&
              nb_image_write_to(o[0], 16, 12, px, &err) == NB_OK &&
              nb_output_begin(in("t.json"), &o[1], &err) == NB_OK,
          "%s", err.msg);
    FILE *f = nb_output_stream(o[1], &err);
    CHECK(f && fputs("{}\n", f) >= 0, "stream");
    CHECK(nb_output_commit_all(o, 2, &err) == NB_OK, "%s", err.msg);
    CHECK(access(in("x.png"), F_OK) == 0 && access(in("t.json"), F_OK) == 0, "both in place");
}

/* The temporaries a signal handler removes (nb_output_remove_temps). */
static void temporaries_can_be_removed_at_once(void)
{
    fresh_dir("temps");
    nb_err err;
    int before = entries();
    nb_output *o[3];
    for (int k = 0; k < 3; k++)
        CHECK(nb_output_begin(in(k == 0   ? "a.png"
                                 : k == 1 ? "b.png"
                                          : "c.json"),
                              &o[k], &err) == NB_OK,
              "%s", err.msg);
    CHECK(entries() == before + 3, "the temporaries are beside their files");
    DIR *d = opendir(dir);
    for (struct dirent *e; d && (e = readdir(d));)
        CHECK(e->d_name[0] == '.', "a temporary not hidden: %s", e->d_name);
    if (d)
        closedir(d);
    nb_output_remove_temps();
    CHECK(entries() == before, "%d temporaries left", entries() - before);
    for (int k = 0; k < 3; k++)
        nb_output_discard(o[k]);
}

static const nb_case cases[] = {
    { "a_full_disk_keeps_the_old_file", a_full_disk_keeps_the_old_file },
    { "a_real_full_disk_keeps_the_old_file", a_real_full_disk_keeps_the_old_file },
    { "symlinks_are_written_through", symlinks_are_written_through },
    { "links_and_modes_stay", links_and_modes_stay },
    { "devices_stay_devices", devices_stay_devices },
    { "outputs_go_in_together", outputs_go_in_together },
    { "temporaries_can_be_removed_at_once", temporaries_can_be_removed_at_once },
};
NB_TEST_MAIN(cases)
