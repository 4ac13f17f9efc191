/* image.h: what the image front (image.c) shares with its writers: libpng
 * (png.c), OpenEXR's C API (exr.c), and the OpenImageIO module (image.cpp)
 * that image.c loads with dlopen only for the other formats and for
 * reading.  Arguments are checked by image.c, which also owns the
 * temporary file and the rename; the writers only write `tmp`.
 */
#ifndef NB_IMAGE_H
#define NB_IMAGE_H

#include <stdint.h>
#include <stdio.h>

#include "nimbus.h"

#ifdef __cplusplus
extern "C" {
#endif

/* docs/spec.md's 8-bit pixels, RGB: clamped to [0, 1], rounded
 * (lround(v * 255)), NaN as 0.  The one conversion for every 8-bit format;
 * nb_malloc'd, or NULL. */
uint8_t *nb_image_rgb8(int width, int height, const float *rgba);

/* PNG, 8-bit RGB, to the open file f (name for messages). */
nb_status nb_png_write(FILE *f, const char *name, int width, int height, const uint8_t *rgb,
                       nb_err *err);

/* OpenEXR, 32-bit float RGBA, ZIP-compressed scanlines, to the file tmp. */
nb_status nb_exr_write(const char *tmp, const char *name, int width, int height, const float *rgba,
                       nb_err *err);

/* The OpenImageIO module: writes px (channels of 8-bit or 32-bit float
 * values, per `float32`) to tmp in the format path's extension names;
 * reads any image it knows as float RGBA. */
typedef nb_status (*nb_oiio_write_fn)(const char *path, const char *tmp, int width, int height,
                                      int channels, int float32, const void *px, nb_err *err);
typedef nb_status (*nb_oiio_read_fn)(const char *path, int *width, int *height, float **rgba,
                                     void *(*alloc)(size_t n), nb_err *err);

nb_status nb_oiio_write(const char *path, const char *tmp, int width, int height, int channels,
                        int float32, const void *px, nb_err *err);
nb_status nb_oiio_read(const char *path, int *width, int *height, float **rgba,
                       void *(*alloc)(size_t n), nb_err *err);

#ifdef __cplusplus
}
#endif
#endif
