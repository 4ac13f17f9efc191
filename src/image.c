/* image.c: nimbus.h's image functions: formats, checks, and writing a file
 * whole or not at all.
 *
 * PNG goes through libpng (png.c) and OpenEXR through its C API (exr.c):
 * a render that writes either loads nothing else.  Every other format,
 * and every read, goes through the OpenImageIO module (image.cpp), loaded
 * on first use: it pulls in some 260 shared libraries and costs about
 * 0.4 s and 120 MB (docs/measurements.md).  The module is looked for
 * beside the running executable, then where the build put it
 * (NB_IMAGE_MODULE); loading happens once (pthread_once), so any thread
 * may write images.
 *
 * Files are written whole or not at all through output.c: the writers
 * fill a temporary, which is put in place only when every write
 * succeeded.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include "image.h"
#include "internal.h"
#include "nimbus_test.h"

#define MODULE_NAME "libnb_image_oiio.so"

/* ---- formats ------------------------------------------------------------ */

/* What each extension stores: 8-bit RGB the PNG way, or float. */
static const struct format {
    const char *ext;
    nb_image_format fmt;
    int channels, float32;
} formats[] = {
    { ".png", NB_IMAGE_PNG, 3, 0 },    { ".exr", NB_IMAGE_EXR, 4, 1 },
    { ".tif", NB_IMAGE_OTHER, 4, 1 },  { ".tiff", NB_IMAGE_OTHER, 4, 1 },
    { ".hdr", NB_IMAGE_OTHER, 3, 1 },  { ".jpg", NB_IMAGE_OTHER, 3, 0 },
    { ".jpeg", NB_IMAGE_OTHER, 3, 0 }, { ".bmp", NB_IMAGE_OTHER, 3, 0 },
    { ".tga", NB_IMAGE_OTHER, 3, 0 },  { ".ppm", NB_IMAGE_OTHER, 3, 0 },
    { ".webp", NB_IMAGE_OTHER, 3, 0 },
};
#define FORMAT_LIST ".png, .exr, .tif, .tiff, .hdr, .jpg, .jpeg, .bmp, .tga, .ppm, .webp"

static const struct format *format_of(const char *path)
{
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    if (!dot || (slash && dot < slash))
        return NULL;
    for (size_t i = 0; i < sizeof formats / sizeof formats[0]; i++)
        if (!strcasecmp(dot, formats[i].ext))
            return &formats[i];
    return NULL;
}

nb_image_format nb_image_format_of(const char *path)
{
    const struct format *f = format_of(path);
    return f ? f->fmt : NB_IMAGE_NONE;
}

uint8_t *nb_image_rgb8(int width, int height, const float *rgba)
{
    size_t n = (size_t)width * height;
    uint8_t *px = nb_malloc(n * 3);
    for (size_t i = 0; px && i < n; i++)
        for (int c = 0; c < 3; c++) {
            float v = rgba[4 * i + c];
            v = v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f; /* NaN becomes 0 */
            float t = v * 255.0f;
            int k = (int)t;
            px[3 * i + c] = (uint8_t)(k + (t - (float)k >= 0.5f)); /* lroundf(t): t - k is exact */
        }
    return px;
}

/* ---- the OpenImageIO module --------------------------------------------- */

static pthread_once_t once = PTHREAD_ONCE_INIT;
static nb_oiio_write_fn oiio_write;
static nb_oiio_read_fn oiio_read;
static char load_error[400];

static void load(void)
{
    static const char *const names[] = { "nb_oiio_write", "nb_oiio_read" };
    nb_module_fn f[2];
    if (nb_module_load(MODULE_NAME, NB_IMAGE_MODULE, names, f, 2, 2, load_error,
                       sizeof load_error) == 0) {
        oiio_write = (nb_oiio_write_fn)f[0];
        oiio_read = (nb_oiio_read_fn)f[1];
    }
}

static nb_status module_ready(const char *path, nb_err *err)
{
    pthread_once(&once, load);
    if (!oiio_write || !oiio_read)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: %s", path, load_error);
    return NB_OK;
}

/* ---- writing ------------------------------------------------------------ */

typedef enum writer { VIA_OWN, VIA_OIIO } writer;

/* The file's bytes into o's temporary (output.c owns it and the rename). */
static nb_status write_into(nb_output *o, const struct format *f, writer via, int width, int height,
                            const float *rgba, nb_err *err)
{
    const char *path = nb_output_path(o), *tmp = nb_output_temp(o);
    uint8_t *rgb = NULL;
    if (!f->float32 && !(rgb = nb_image_rgb8(width, height, rgba)))
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the pixels", path);
    nb_status s;
    if (via == VIA_OWN && f->fmt == NB_IMAGE_PNG) {
        FILE *out = nb_output_stream(o, err);
        s = out ? nb_png_write(out, path, width, height, rgb, err) : NB_ERR_IO;
    } else if (via == VIA_OWN && f->fmt == NB_IMAGE_EXR) {
        s = nb_exr_write(tmp, path, width, height, rgba, err);
    } else {
        float *rgb32 = NULL;
        const void *px = rgb;
        if (f->float32 && f->channels == 3) {
            rgb32 = nb_malloc((size_t)width * height * 3 * sizeof *rgb32);
            for (size_t i = 0; rgb32 && i < (size_t)width * height; i++)
                memcpy(rgb32 + 3 * i, rgba + 4 * i, 3 * sizeof *rgb32);
            px = rgb32;
        } else if (f->float32) {
            px = rgba;
        }
        s = !px ? nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the pixels", path)
                : module_ready(path, err);
        if (s == NB_OK)
            s = oiio_write(path, tmp, width, height, f->channels, f->float32, px, err);
        nb_free(rgb32);
    }
    nb_free(rgb);
    return s;
}

/* What can be refused before any work: the name, and the size. */
static nb_status check_image(const char *path, int width, int height, const struct format **f,
                             nb_err *err)
{
    if (!(*f = format_of(path)))
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: unknown image type (use %s)", path,
                       FORMAT_LIST);
    const char *base = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
    if (strlen(base) == strlen((*f)->ext))
        return nb_fail(err, NB_ERR_ARG, "%s: a name is needed before the extension", path);
    if (width < 1 || height < 1)
        return nb_fail(err, NB_ERR_ARG, "%s: empty image (%d x %d)", path, width, height);
    return NB_OK;
}

nb_status nb_image_check_path(const char *path, nb_err *err)
{
    const struct format *f;
    nb_status s = check_image(path, 1, 1, &f, err);
    return s != NB_OK ? s : nb_output_check(path, err);
}

/* A writer's message may name the temporary it wrote (OpenImageIO's do):
 * the user knows the file by its own name. */
static void name_the_file(nb_err *err, const char *tmp, const char *path)
{
    char *at;
    size_t lt = strlen(tmp), lp = strlen(path);
    if (!err || !lt)
        return;
    for (int n = 0; n < 4 && (at = strstr(err->msg, tmp)); n++) {
        size_t tail = strlen(at + lt);
        if ((size_t)(at - err->msg) + lp + tail >= sizeof err->msg)
            return;
        memmove(at + lp, at + lt, tail + 1);
        memcpy(at, path, lp);
    }
}

static nb_status write_image(nb_output *o, writer via, int width, int height, const float *rgba,
                             nb_err *err)
{
    const struct format *f;
    nb_status s = check_image(nb_output_path(o), width, height, &f, err);
    if (s == NB_OK && (s = write_into(o, f, via, width, height, rgba, err)) != NB_OK)
        name_the_file(err, nb_output_temp(o), nb_output_path(o));
    return s;
}

nb_status nb_image_write_to(nb_output *o, int width, int height, const float *rgba, nb_err *err)
{
    return write_image(o, VIA_OWN, width, height, rgba, err);
}

static nb_status write_whole(const char *path, writer via, int width, int height, const float *rgba,
                             nb_err *err)
{
    const struct format *f;
    nb_status s = check_image(path, width, height, &f, err);
    nb_output *o = NULL;
    if (s == NB_OK)
        s = nb_output_begin(path, &o, err);
    if (s == NB_OK)
        s = write_image(o, via, width, height, rgba, err);
    if (s == NB_OK)
        return nb_output_commit(o, err);
    nb_output_discard(o);
    return s;
}

nb_status nb_image_write(const char *path, int width, int height, const float *rgba, nb_err *err)
{
    return write_whole(path, VIA_OWN, width, height, rgba, err);
}

nb_status nb_image_write_oiio(const char *path, int width, int height, const float *rgba,
                              nb_err *err)
{
    return write_whole(path, VIA_OIIO, width, height, rgba, err);
}

nb_status nb_image_read(const char *path, int *width, int *height, float **rgba, nb_err *err)
{
    *rgba = NULL;
    nb_status s = module_ready(path, err);
    return s != NB_OK ? s : oiio_read(path, width, height, rgba, nb_malloc, err);
}
