/* image.h: the C interface of the OpenImageIO module (image.cpp), which
 * image.c loads with dlopen on first use.  Arguments are checked by
 * image.c; these only do the file work. */
#ifndef NB_IMAGE_H
#define NB_IMAGE_H

#include "nimbus.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef nb_status (*nb_oiio_write_fn)(const char *path, nb_image_format fmt, int width, int height,
                                      const float *rgba, nb_err *err);
typedef nb_status (*nb_oiio_read_fn)(const char *path, int *width, int *height, float **rgba,
                                     nb_err *err);

nb_status nb_oiio_write(const char *path, nb_image_format fmt, int width, int height,
                        const float *rgba, nb_err *err);
nb_status nb_oiio_read(const char *path, int *width, int *height, float **rgba, nb_err *err);

#ifdef __cplusplus
}
#endif
#endif
