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
 * A file is written to a hidden temporary beside it (.NAME.XXXXXX, made
 * with O_EXCL, so the umask applies) and renamed over it only when every
 * write and the close succeeded; a failure removes the temporary and
 * leaves the old file as it was.  An existing file keeps its mode.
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
    uint8_t *px = malloc(n * 3);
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

static void *open_module(void)
{
    char path[4096];
    ssize_t n = readlink("/proc/self/exe", path, sizeof path - sizeof MODULE_NAME - 1);
    if (n > 0) {
        path[n] = '\0';
        char *slash = strrchr(path, '/');
        if (slash) {
            strcpy(slash + 1, MODULE_NAME);
            void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (h)
                return h;
        }
    }
    void *h = dlopen(NB_IMAGE_MODULE, RTLD_NOW | RTLD_LOCAL);
    if (!h)
        snprintf(load_error, sizeof load_error, "cannot load the image module %s: %s",
                 NB_IMAGE_MODULE, dlerror());
    return h;
}

static void load(void)
{
    void *h = open_module();
    if (!h)
        return;
    oiio_write = (nb_oiio_write_fn)dlsym(h, "nb_oiio_write");
    oiio_read = (nb_oiio_read_fn)dlsym(h, "nb_oiio_read");
    if (!oiio_write || !oiio_read)
        snprintf(load_error, sizeof load_error, "the image module %s lacks its functions",
                 NB_IMAGE_MODULE);
}

static nb_status module_ready(const char *path, nb_err *err)
{
    pthread_once(&once, load);
    if (!oiio_write || !oiio_read)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: %s", path, load_error);
    return NB_OK;
}

/* ---- writing whole files ------------------------------------------------- */

/* A new hidden file beside path: .NAME.XXXXXX.  Returns its descriptor. */
static int make_temp(const char *path, char *tmp, size_t cap)
{
    static atomic_uint serial;
    const char *slash = strrchr(path, '/');
    int dirlen = slash ? (int)(slash - path + 1) : 0;
    for (int tries = 0; tries < 100; tries++) {
        unsigned r = (unsigned)getpid() * 2654435761u ^ atomic_fetch_add(&serial, 1) * 40503u;
        snprintf(tmp, cap, "%.*s.%s.%06x", dirlen, path, path + dirlen, r & 0xffffff);
        int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0 || errno != EEXIST)
            return fd;
    }
    return -1;
}

typedef enum writer { VIA_OWN, VIA_OIIO } writer;

/* The file's bytes into tmp (open as fd, which this closes). */
static nb_status write_tmp(const struct format *f, writer via, int fd, const char *tmp,
                           const char *path, int width, int height, const float *rgba,
                           nb_err *err)
{
    uint8_t *rgb = NULL;
    if (!f->float32 && !(rgb = nb_image_rgb8(width, height, rgba))) {
        close(fd);
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for the pixels", path);
    }
    nb_status s;
    if (via == VIA_OWN && f->fmt == NB_IMAGE_PNG) {
        FILE *out = fdopen(fd, "wb");
        s = out ? nb_png_write(out, path, width, height, rgb, err)
                : nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", path, strerror(errno));
        if (!out)
            close(fd);
        else if (fclose(out) != 0 && s == NB_OK)
            s = nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", path, strerror(errno));
    } else if (via == VIA_OWN && f->fmt == NB_IMAGE_EXR) {
        close(fd);
        s = nb_exr_write(tmp, path, width, height, rgba, err);
    } else {
        close(fd);
        float *rgb32 = NULL;
        const void *px = rgb;
        if (f->float32 && f->channels == 3) {
            rgb32 = malloc((size_t)width * height * 3 * sizeof *rgb32);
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
        free(rgb32);
    }
    free(rgb);
    return s;
}

static nb_status write_image(const char *path, writer via, int width, int height,
                             const float *rgba, nb_err *err)
{
    const struct format *f = format_of(path);
    if (!f)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: unknown image type (use %s)", path,
                       FORMAT_LIST);
    if (width < 1 || height < 1)
        return nb_fail(err, NB_ERR_ARG, "%s: empty image (%d x %d)", path, width, height);
    char tmp[4096 + 32];
    if (strlen(path) > 4096)
        return nb_fail(err, NB_ERR_ARG, "%s: path too long", path);
    int fd = make_temp(path, tmp, sizeof tmp);
    if (fd < 0)
        return nb_fail(err, NB_ERR_IO, "%s: cannot write: %s", path, strerror(errno));
    struct stat st;
    if (stat(path, &st) == 0 && S_ISREG(st.st_mode))
        fchmod(fd, st.st_mode & 07777); /* best effort: the old file's mode */
    nb_status s = write_tmp(f, via, fd, tmp, path, width, height, rgba, err);
    if (s == NB_OK && rename(tmp, path) != 0)
        s = nb_fail(err, NB_ERR_IO, "%s: cannot rename the finished image: %s", path,
                    strerror(errno));
    if (s != NB_OK)
        unlink(tmp);
    return s;
}

nb_status nb_image_write(const char *path, int width, int height, const float *rgba, nb_err *err)
{
    return write_image(path, VIA_OWN, width, height, rgba, err);
}

nb_status nb_image_write_oiio(const char *path, int width, int height, const float *rgba,
                              nb_err *err)
{
    return write_image(path, VIA_OIIO, width, height, rgba, err);
}

nb_status nb_image_read(const char *path, int *width, int *height, float **rgba, nb_err *err)
{
    *rgba = NULL;
    nb_status s = module_ready(path, err);
    return s != NB_OK ? s : oiio_read(path, width, height, rgba, err);
}
