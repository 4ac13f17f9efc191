/* resolve.h: a temporal frame's resolve (resolve.c), the part of
 * nb_render_temporal (temporal.c) that makes every pixel from the part's
 * fresh samples and the history, on the pool. */
#ifndef NB_RESOLVE_H
#define NB_RESOLVE_H

#include <stdatomic.h>
#include <stdint.h>

#include "internal.h"

enum { BLOCK_MAX = 8 /* the largest K */, BAND = 8 /* rows a resolve task */ };

/* Projection into a camera: pixel coordinates (u, v), pixel x's centre at
 * u = x + 1/2, of the point eye + q, by Cramer's rule on q = c (base +
 * u ax + v ay): c = nc.q, u = nu.q / c, v = nv.q / c. */
typedef struct projector {
    float eye[3], nc[3], nu[3], nv[3];
} projector;

typedef struct resolve {
    const float *prev, *pdepth; /* the history: image and depth   */
    const uint16_t *pcount;
    float *out, *odepth; /* the next history                   */
    uint16_t *ocount;
    float *rgba;    /* the caller's, or NULL                  */
    uint8_t *bgra8; /* the caller's, or NULL                  */
    const float *fresh, *fdepth, *lo, *hi;
    float *hf;                   /* the history at each fresh sample (or the sample) */
    float *rows;                 /* scratch: 2 rows a worker       */
    int w, h, k, ox, oy, fw, fh; /* the image, and the part's        */
    int use_history;             /* the history is of this scene      */
    int history_out;             /* 1: out, odepth, ocount are written */
    int cap;                     /* the most a history count weighs   */
    float detail;                /* how much of the history's detail  */
    int rect[4];                 /* the box's footprint: x0, y0, x1, y1 */
    float tol;                   /* depths further apart: dropped     */
    float bg[3];
    float bmin[3], bmax[3], centre[3];
    nb_camera cam;         /* the frame's */
    projector old;         /* the history's camera */
    _Atomic uint64_t kept; /* pixels on the box whose history served */
    _Atomic uint64_t onbox;
} resolve;

/* Pool tasks over R (a resolve *): nb_resolve_boxes for bands of BAND of
 * the part's rows (the 3 x 3 ranges of the fresh samples, and the history
 * at them), then nb_resolve_rows for bands of the image's rows. */
void nb_resolve_boxes(void *R, int job, int worker);
void nb_resolve_rows(void *R, int job, int worker);

/* n pixels of R G B A floats to B G R 255 bytes (each channel clamped to
 * [0, 1], then (int)(v 255 + 0.5), the PNG writer's rounding). */
void nb_to_bgra(const float *o, uint8_t *p, int n);

#endif
