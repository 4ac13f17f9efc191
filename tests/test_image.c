/* test_image.c: PNG and EXR as docs/spec.md says, read back through
 * OpenImageIO; failed writes leave nothing behind. */
#define _GNU_SOURCE
#include <dirent.h>
#include <stdlib.h>
#include <unistd.h>

#include "check.h"
#include "nimbus.h"

static const char *path_in(const char *name)
{
    static char p[512];
    snprintf(p, sizeof p, "%s/%s", test_dir(), name);
    return p;
}

static int files_in_dir(void)
{
    DIR *d = opendir(test_dir());
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d));)
        n += e->d_name[0] != '.';
    if (d)
        closedir(d);
    return n;
}

/* Values across and beyond [0, 1], and HDR ones. */
static const float px[2 * 3 * 4] = {
    0.0f, 0.5f, 1.0f, 1.0f,      -1.0f, 2.0f, 0.25f, 0.5f,   1.0f / 510, 3.0f / 510, 0.999f, 0.0f,
    1e4f, 65504.0f, 1e-3f, 1.0f, 0.6f, 0.8f, 1.0f, 0.0f,     NAN, 0.1f, 0.2f, 1.0f,
};

static void png_clamps_and_rounds_to_8_bits(void)
{
    nb_err err;
    const char *p = path_in("a.png");
    CHECK(nb_image_write(p, 3, 2, px, &err) == NB_OK, "%s", err.msg);
    int w, h;
    float *in;
    CHECK(nb_image_read(p, &w, &h, &in, &err) == NB_OK, "%s", err.msg);
    CHECK(w == 3 && h == 2, "%d x %d", w, h);
    for (int i = 0; i < 6; i++)
        for (int c = 0; c < 3; c++) {
            float v = px[4 * i + c];
            v = v > 0 ? (v < 1 ? v : 1) : 0;
            double want = lround(v * 255.0) / 255.0;
            CHECK_NEAR(in[4 * i + c], want, 1e-6, "pixel %d channel %d", i, c);
        }
    /* 0.5 -> 128 (round half away), 1/510 -> 1 (0.5 rounds up), 3/510 -> 2 */
    CHECK_NEAR(in[1] * 255, 128, 1e-3, "0.5");
    CHECK_NEAR(in[8] * 255, 1, 1e-3, "1/510");
    CHECK(in[3] == 1.0f, "PNG has no alpha: reads back as 1");
    free(in);
}

static void exr_keeps_floats_and_alpha(void)
{
    nb_err err;
    const char *p = path_in("a.exr");
    CHECK(nb_image_write(p, 3, 2, px, &err) == NB_OK, "%s", err.msg);
    int w, h;
    float *in;
    CHECK(nb_image_read(p, &w, &h, &in, &err) == NB_OK, "%s", err.msg);
    for (int i = 0; i < 24; i++)
        CHECK(in[i] == px[i] || (isnan(in[i]) && isnan(px[i])), "value %d: %g, want %g", i, in[i], px[i]);
    free(in);
}

static void failed_writes_leave_no_file(void)
{
    nb_err err;
    path_in("x");
    int before = files_in_dir();
    CHECK(nb_image_write(path_in("no/such/dir/a.png"), 3, 2, px, &err) == NB_ERR_IO, "bad dir");
    CHECK(nb_image_write(path_in("a.tiff"), 3, 2, px, &err) == NB_ERR_UNSUPPORTED &&
          strstr(err.msg, ".png or .exr"), "tiff: %s", err.msg);
    CHECK(nb_image_write(path_in("b.png"), 0, 2, px, &err) == NB_ERR_ARG, "empty image");
    CHECK(files_in_dir() == before, "%d files left behind", files_in_dir() - before);
    CHECK(nb_image_format_of("X.PNG") == NB_IMAGE_PNG && nb_image_format_of("a.b/c") == NB_IMAGE_NONE &&
          nb_image_format_of("f.exr") == NB_IMAGE_EXR, "formats by extension");
}

static const nb_case cases[] = {
    { "png_clamps_and_rounds_to_8_bits", png_clamps_and_rounds_to_8_bits },
    { "exr_keeps_floats_and_alpha", exr_keeps_floats_and_alpha },
    { "failed_writes_leave_no_file", failed_writes_leave_no_file },
};
NB_TEST_MAIN(cases)
