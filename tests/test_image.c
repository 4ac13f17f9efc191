/* test_image.c: PNG and EXR as docs/spec.md says, read back through
 * OpenImageIO; the direct writers (libpng, OpenEXR's C API) store the same
 * pixels as OpenImageIO's; other formats go through OpenImageIO; failed
 * writes leave nothing behind and the old file as it was. */
#define _GNU_SOURCE
#include <dirent.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include "check.h"
#include "nimbus.h"
#include "nimbus_test.h"

static const char *path_in(const char *name)
{
    static char p[512];
    snprintf(p, sizeof p, "%s/%s", test_dir(), name);
    return p;
}

static int files_in_dir(void) { return check_entries(test_dir()); }

/* Values across and beyond [0, 1], and HDR ones. */
static const float px[2 * 3 * 4] = {
    0.0f, 0.5f,     1.0f,  1.0f, -1.0f, 2.0f, 0.25f, 0.5f, 1.0f / 510, 3.0f / 510, 0.999f, 0.0f,
    1e4f, 65504.0f, 1e-3f, 1.0f, 0.6f,  0.8f, 1.0f,  0.0f, NAN,        0.1f,       0.2f,   1.0f,
};

/* px written to `name` in the test directory and read back (3 x 2). */
static float *round_trip(const char *name)
{
    nb_err err;
    const char *p = path_in(name);
    CHECK(nb_image_write(p, 3, 2, px, &err) == NB_OK, "%s", err.msg);
    int w, h;
    float *in = NULL;
    CHECK(nb_image_read(p, &w, &h, &in, &err) == NB_OK, "%s", err.msg);
    CHECK(w == 3 && h == 2, "%d x %d", w, h);
    return in;
}

static void png_clamps_and_rounds_to_8_bits(void)
{
    float *in = round_trip("a.png");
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
    float *in = round_trip("a.exr");
    for (int i = 0; i < 24; i++)
        CHECK(in[i] == px[i] || (isnan(in[i]) && isnan(px[i])), "value %d: %g, want %g", i, in[i],
              px[i]);
    free(in);
}

/* Reads path back as float RGBA (w x h); NULL and a failed check if not. */
static float *read_back(const char *path, int w, int h)
{
    nb_err err;
    int rw = 0, rh = 0;
    float *in = NULL;
    CHECK(nb_image_read(path, &rw, &rh, &in, &err) == NB_OK, "%s", err.msg);
    CHECK(!in || (rw == w && rh == h), "%s: %d x %d", path, rw, rh);
    return rw == w && rh == h ? in : (free(in), NULL);
}

static int same_pixels(const float *a, const float *b, int n)
{
    for (int i = 0; a && b && i < n; i++)
        if (!(a[i] == b[i] || (isnan(a[i]) && isnan(b[i]))))
            return 0;
    return a && b;
}

/* libpng and OpenEXR's C API store what OpenImageIO's writers store. */
static void direct_writers_match_openimageio(void)
{
    static const char *const names[][2] = { { "own.png", "oiio.png" }, { "own.exr", "oiio.exr" } };
    enum { W = 37, H = 19 };
    static float big[W * H * 4];
    for (int i = 0; i < W * H * 4; i++) /* every 8-bit step, values out of range, HDR */
        big[i] = i % 7 == 0   ? (float)i / 300
                 : i % 5 == 0 ? -0.5f
                              : (float)(i % 256) / 255.0f + 1e-7f * i;
    for (int f = 0; f < 2; f++) {
        nb_err err;
        CHECK(nb_image_write(path_in(names[f][0]), W, H, big, &err) == NB_OK, "%s", err.msg);
        CHECK(nb_image_write_oiio(path_in(names[f][1]), W, H, big, &err) == NB_OK, "%s", err.msg);
        float *a = read_back(path_in(names[f][0]), W, H),
              *b = read_back(path_in(names[f][1]), W, H);
        CHECK(same_pixels(a, b, W * H * 4), "%s and %s hold different pixels", names[f][0],
              names[f][1]);
        free(a);
        free(b);
    }
}

/* The formats OpenImageIO writes for nimbus: float TIFF keeps values and
 * alpha, 8-bit formats store the PNG's bytes. */
static void other_formats_go_through_openimageio(void)
{
    nb_err err;
    CHECK(nb_image_format_of("a.TIF") == NB_IMAGE_OTHER &&
              nb_image_format_of("a.ppm") == NB_IMAGE_OTHER,
          "formats");
    CHECK(nb_image_write(path_in("a.tif"), 3, 2, px, &err) == NB_OK, "%s", err.msg);
    float *t = read_back(path_in("a.tif"), 3, 2);
    CHECK(same_pixels(t, px, 24), "TIFF changed the floats");
    CHECK(nb_image_write(path_in("a.ppm"), 3, 2, px, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_image_write(path_in("b.png"), 3, 2, px, &err) == NB_OK, "%s", err.msg);
    float *p = read_back(path_in("a.ppm"), 3, 2), *q = read_back(path_in("b.png"), 3, 2);
    CHECK(same_pixels(p, q, 24), "PPM and PNG differ");
    free(t);
    free(p);
    free(q);
}

static void failed_writes_leave_no_file(void)
{
    nb_err err;
    path_in("x");
    int before = files_in_dir();
    CHECK(nb_image_write(path_in("no/such/dir/a.png"), 3, 2, px, &err) == NB_ERR_IO, "bad dir");
    CHECK(nb_image_write(path_in("a.xyz"), 3, 2, px, &err) == NB_ERR_UNSUPPORTED &&
              strstr(err.msg, ".png, .exr"),
          "xyz: %s", err.msg);
    CHECK(nb_image_write(path_in("b.png"), 0, 2, px, &err) == NB_ERR_ARG, "empty image");
    CHECK(files_in_dir() == before, "%d files left behind", files_in_dir() - before);
    /* a rename that fails (the target is a directory): the temporary goes too */
    mkdir(path_in("d.exr"), 0700);
    before = files_in_dir();
    CHECK(nb_image_write(path_in("d.exr"), 3, 2, px, &err) == NB_ERR_IO, "onto a directory");
    CHECK(files_in_dir() == before, "%d files left behind", files_in_dir() - before);
    CHECK(nb_image_format_of("X.PNG") == NB_IMAGE_PNG &&
              nb_image_format_of("a.b/c") == NB_IMAGE_NONE &&
              nb_image_format_of("f.exr") == NB_IMAGE_EXR,
          "formats by extension");
}

/* Rewriting a file keeps its mode. */
static void rewrites_keep_the_mode(void)
{
    nb_err err;
    const char *p = path_in("m.png");
    CHECK(nb_image_write(p, 3, 2, px, &err) == NB_OK, "%s", err.msg);
    chmod(p, 0640);
    CHECK(nb_image_write(p, 3, 2, px, &err) == NB_OK, "%s", err.msg);
    struct stat st;
    CHECK(stat(p, &st) == 0 && (st.st_mode & 07777) == 0640, "mode %o", st.st_mode & 07777);
}

static const nb_case cases[] = {
    { "png_clamps_and_rounds_to_8_bits", png_clamps_and_rounds_to_8_bits },
    { "exr_keeps_floats_and_alpha", exr_keeps_floats_and_alpha },
    { "failed_writes_leave_no_file", failed_writes_leave_no_file },
    { "direct_writers_match_openimageio", direct_writers_match_openimageio },
    { "other_formats_go_through_openimageio", other_formats_go_through_openimageio },
    { "rewrites_keep_the_mode", rewrites_keep_the_mode },
};
NB_TEST_MAIN(cases)
