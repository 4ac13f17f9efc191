/* internal.h: what the library's modules share and nobody else sees. */
#ifndef NB_INTERNAL_H
#define NB_INTERNAL_H

#include <stddef.h>

#include "kernel.h"
#include "nimbus.h"

/* Formats a message into err (when not NULL) and returns s. */
nb_status nb_fail(nb_err *err, nb_status s, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Every allocation of the library goes through these (alloc.c), so that a
 * test can make the Nth one fail. */
void *nb_malloc(size_t n);
void *nb_calloc(size_t count, size_t n);
void nb_free(void *p);

/* The volume's mip levels in the kernels' form (volume.c). */
const nb_klevel *nb_volume_levels(const nb_volume *v, int *nlevels);

/* The kernels' view of a checked scene (frame.c). */
void nb_kscene_setup(const nb_scene *s, nb_kscene *ks);

/* The camera of a frame, set up once (scene.c): nb_camera_ray is
 * nb_camera_setup followed by nb_camera_ray_at. */
typedef struct nb_camera {
    double eye[3];    /* camera position, world units                      */
    double base[3];   /* world direction through the image's corner (0, 0) */
    double ax[3];     /* its change per pixel to the right                 */
    double ay[3];     /* and per pixel down                                */
} nb_camera;
void nb_camera_setup(const nb_scene *s, nb_camera *cam);
void nb_camera_ray_at(const nb_camera *cam, double px, double py, double o[3], double d[3]);

#endif
