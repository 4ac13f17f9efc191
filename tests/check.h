/* check.h: the test suite's few checks and its case runner.
 *
 * A test program defines `static const nb_case cases[]` and ends with
 * NB_TEST_MAIN(cases).  Run with no argument it runs every case; with a
 * case name, that one (ctest registers each case as module.case).  A
 * failed check prints where and what, marks the case failed and goes on.
 * Exit status 0 all passed, 1 a failure, 77 skipped (ctest's SKIP code).
 */
#ifndef NB_CHECK_H
#define NB_CHECK_H

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct nb_case {
    const char *name;
    void (*fn)(void);
} nb_case;

static int check_failures, check_skipped;

#define CHECK(cond, ...)                                                                           \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            check_failures++;                                                                      \
            fprintf(stderr, "%s:%d: CHECK(%s) failed: ", __FILE__, __LINE__, #cond);               \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
        }                                                                                          \
    } while (0)

/* |got - want| <= tol, and neither is NaN. */
#define CHECK_NEAR(got, want, tol, ...)                                                            \
    do {                                                                                           \
        double g_ = (got), w_ = (want), t_ = (tol);                                                \
        if (!(fabs(g_ - w_) <= t_)) {                                                              \
            check_failures++;                                                                      \
            fprintf(stderr, "%s:%d: %s = %.17g, want %.17g (tol %g, off by %g): ", __FILE__,       \
                    __LINE__, #got, g_, w_, t_, fabs(g_ - w_));                                    \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
        }                                                                                          \
    } while (0)

/* Relative tolerance: |got - want| <= rel * |want| (+ a tiny absolute floor). */
#define CHECK_REL(got, want, rel, ...) CHECK_NEAR(got, want, (rel)*fabs(want) + 1e-300, __VA_ARGS__)

#define SKIP(...)                                                                                  \
    do {                                                                                           \
        check_skipped = 1;                                                                         \
        printf("skipped: ");                                                                       \
        printf(__VA_ARGS__);                                                                       \
        putchar('\n');                                                                             \
        return;                                                                                    \
    } while (0)

/* A fresh directory for this program's files, removed at exit. */
static char check_dir[256];

static void check_remove_dir(void)
{
    char cmd[300];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", check_dir);
    if (system(cmd) != 0)
        fprintf(stderr, "could not remove %s\n", check_dir);
}

char *mkdtemp(char *);
static inline const char *test_dir(void)
{
    if (!check_dir[0]) {
        snprintf(check_dir, sizeof check_dir, "/tmp/nb_test.XXXXXX");
        if (!mkdtemp(check_dir)) {
            fprintf(stderr, "cannot make a temporary directory\n");
            exit(1);
        }
        atexit(check_remove_dir);
    }
    return check_dir;
}

/* The entries of a directory, hidden temporaries included (-1: none). */
static inline int check_entries(const char *dir)
{
    DIR *d = opendir(dir);
    int n = d ? 0 : -1;
    for (struct dirent *e; d && (e = readdir(d));)
        n += strcmp(e->d_name, ".") && strcmp(e->d_name, "..");
    if (d)
        closedir(d);
    return n;
}

static inline int nb_run_cases(const nb_case *cases, size_t n, int argc, char **argv)
{
    int ran = 0, failed = 0;
    for (size_t i = 0; i < n; i++) {
        if (argc > 1 && strcmp(argv[1], cases[i].name))
            continue;
        int before = check_failures;
        check_skipped = 0;
        cases[i].fn();
        ran++;
        int bad = check_failures > before;
        failed += bad;
        printf("%s %s\n", bad ? "FAIL" : check_skipped ? "SKIP" : "ok  ", cases[i].name);
    }
    if (!ran) {
        fprintf(stderr, "no case named '%s'\n", argc > 1 ? argv[1] : "");
        return 1;
    }
    if (failed)
        return 1;
    return ran == 1 && check_skipped ? 77 : 0;
}

#define NB_TEST_MAIN(cases)                                                                        \
    int main(int argc, char **argv)                                                                \
    {                                                                                              \
        return nb_run_cases(cases, sizeof cases / sizeof cases[0], argc, argv);                    \
    }

#endif
