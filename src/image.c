/* image.c: nimbus.h's image functions: checks, formats, and the loading of
 * the OpenImageIO module (image.cpp) on first use.
 *
 * The module is looked for beside the running executable, then where the
 * build put it (NB_IMAGE_MODULE).  Loading happens once (pthread_once),
 * so any thread may write images.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#include "image.h"
#include "internal.h"

#define MODULE_NAME "libnb_image_oiio.so"

static pthread_once_t once = PTHREAD_ONCE_INIT;
static nb_oiio_write_fn write_fn;
static nb_oiio_read_fn read_fn;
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
    write_fn = (nb_oiio_write_fn)dlsym(h, "nb_oiio_write");
    read_fn = (nb_oiio_read_fn)dlsym(h, "nb_oiio_read");
    if (!write_fn || !read_fn)
        snprintf(load_error, sizeof load_error, "the image module %s lacks its functions",
                 NB_IMAGE_MODULE);
}

static nb_status ready(const char *path, nb_err *err)
{
    pthread_once(&once, load);
    if (!write_fn || !read_fn)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: %s", path, load_error);
    return NB_OK;
}

nb_image_format nb_image_format_of(const char *path)
{
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    if (!dot || (slash && dot < slash))
        return NB_IMAGE_NONE;
    if (!strcasecmp(dot, ".png"))
        return NB_IMAGE_PNG;
    if (!strcasecmp(dot, ".exr"))
        return NB_IMAGE_EXR;
    return NB_IMAGE_NONE;
}

nb_status nb_image_write(const char *path, int width, int height, const float *rgba, nb_err *err)
{
    nb_image_format fmt = nb_image_format_of(path);
    if (fmt == NB_IMAGE_NONE)
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s: unknown image type (use .png or .exr)", path);
    if (width < 1 || height < 1)
        return nb_fail(err, NB_ERR_ARG, "%s: empty image (%d x %d)", path, width, height);
    nb_status s = ready(path, err);
    return s != NB_OK ? s : write_fn(path, fmt, width, height, rgba, err);
}

nb_status nb_image_read(const char *path, int *width, int *height, float **rgba, nb_err *err)
{
    *rgba = NULL;
    nb_status s = ready(path, err);
    return s != NB_OK ? s : read_fn(path, width, height, rgba, err);
}
