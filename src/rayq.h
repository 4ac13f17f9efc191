/* rayq.h: ray queries against the volumes' boxes, through Embree.
 *
 * Each box is a primitive of one Embree user geometry whose intersect
 * callback returns the entry distance (as tfar) and the exit (in hit.u),
 * so one packet query gives every ray's [tmin, tmax].  The callback's slab
 * test is a float mirror of the one definition (nb_slab_ref in
 * kernels/reference.c); tests/test_interval.c ties the two.  Set the
 * boxes from one thread; query from any number.
 */
#ifndef NB_RAYQ_H
#define NB_RAYQ_H

#include <stdint.h>

#include "nimbus.h"

typedef struct nb_rayq nb_rayq;

nb_status nb_rayq_create(nb_rayq **out, nb_err *err);
void nb_rayq_destroy(nb_rayq *q); /* accepts NULL */

/* Makes the scene the n boxes given (the renderer's cache decides when:
 * src/cache.c). */
nb_status nb_rayq_set_boxes(nb_rayq *q, int n, const double (*bmin)[3], const double (*bmax)[3],
                            nb_err *err);

/* Intervals of up to 16 rays from origin o with unit directions d, as one
 * rtcIntersect16 (measured faster here than two rtcIntersect8): hit[i] is
 * 1 where ray i enters a box (tmin < tmax, tmin >= 0).  All 16 entries of
 * tmin, tmax and hit are written, those past n as misses. */
void nb_rayq_intervals16(const nb_rayq *q, const double o[3], int n, const double (*d)[3],
                         double *tmin, double *tmax, uint8_t *hit);

#endif
