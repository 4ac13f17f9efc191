/* test_accuracy.c: every float kernel against the double reference on
 * whole images: the procedural cloud and the practice's data sets, every
 * stage at the defaults (max |difference| below 1/4096, under one 8-bit
 * step), and N = 1 and N = 4096 for the marching stages.  Prints the max
 * absolute and RMS differences as a table. */

#include "ktest.h"

typedef struct row {
    const char *vname;
    int mode, steps;
    double bound;
} row;

static void check_kernel(const char *kernel, image_diff d, void *user)
{
    const row *r = user;
    printf("| %s | %d | %d | %s | %.2e | %.2e |\n", r->vname, r->mode, r->steps, kernel, d.max,
           d.rms);
    CHECK(!d.nonfinite, "%s mode %d N %d %s: NaN or Inf", r->vname, r->mode, r->steps, kernel);
    CHECK(d.max < r->bound, "%s mode %d N %d %s: max difference %g >= %g", r->vname, r->mode,
          r->steps, kernel, d.max, r->bound);
}

static void compare(const char *vname, const nb_volume *v, int mode, int steps, double bound, int w,
                    int h)
{
    nb_scene s;
    nb_scene_defaults(&s, mode);
    s.volume = v;
    s.width = w, s.height = h, s.steps = steps;
    row r = { vname, mode, steps, bound };
    free(each_kernel_vs_reference(&s, check_kernel, &r));
}

static void run_volume(const char *name, const nb_volume *v)
{
    for (int mode = 1; mode <= 7; mode++)
        compare(name, v, mode, 64, 1.0 / 4096, 64, 48);
    const int modes[] = { 4, 5, 7 };
    for (int i = 0; i < 3; i++) {
        compare(name, v, modes[i], 1, 1.0 / 4096, 64, 48);
        compare(name, v, modes[i], 4096, 1.0 / 4096, 32, 24);
    }
}

static void header(void)
{
    printf("| volume | mode | N | kernel | max abs diff | RMS diff "
           "|\n|---|---:|---:|---|---:|---:|\n");
}

static void procedural_cloud(void)
{
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    header();
    run_volume("procedural", v);
    nb_volume_destroy(v);
}

static void data_sets(void)
{
    header();
    each_data_set(run_volume);
}

static const nb_case cases[] = {
    { "procedural_cloud", procedural_cloud },
    { "data_sets", data_sets },
};
NB_TEST_MAIN(cases)
