/* report.h: traces, heat maps and a progress bar for the command line and
 * perf/ (report.c).  Uses only nimbus.h. */
#ifndef NB_REPORT_H
#define NB_REPORT_H

#include <pthread.h>
#include <stdint.h>

#include "nimbus.h"

/* The tile events of one frame as Chrome trace-event JSON, one track per
 * worker, into o (not committed).  proc (n process numbers, e.g. MPI
 * ranks, or NULL: all one process) puts each event on its process's
 * track: one process track per number, named "rank P", each with
 * `workers` worker tracks.  0, or -1 with err. */
int nb_report_trace(nb_output *o, const nb_tile_event *ev, const int *proc, int n, int workers,
                    const char *title, nb_err *err);

/* v (w * h values, row 0 at the top) as an image into o (not committed): a
 * perceptual colour ramp from 0 to vmax, with the scale and its labels at
 * the right. */
int nb_report_heatmap(nb_output *o, const float *v, int w, int h, double vmax, nb_err *err);

/* Text in a 3x5 font (digits, letters, a little punctuation) scaled by
 * `scale`, white on a darkened band, into an 8-bit RGBA image; (x, y) from
 * the top-left, the image's rows stored bottom row first if bottom_up. */
void nb_report_text8(uint8_t *rgba, int w, int h, int x, int y, const char *s, int scale,
                     int bottom_up);

/* A progress bar on stderr, for work that takes more than a second, when
 * stderr is a terminal.  nb_progress_update is an nb_progress_fn. */
typedef struct nb_progress {
    pthread_mutex_t lock;
    char what[64];
    int enabled, shown;
    double start, last;
} nb_progress;

/* The scattered light's mean relative error of a against ref (npx pixels
 * of scene sc, stages 5-6) over the cloud's pixels, those where ref
 * scatters more than 1e-3; *within2 (or NULL) the share within 2%.  NAN
 * where no pixel scatters. */
double nb_report_scattered_error(const nb_scene *sc, const float *a, const float *ref, int npx,
                                 double *within2);

void nb_progress_start(nb_progress *p, const char *what, int enabled);
void nb_progress_update(void *user, double done, double total);
void nb_progress_end(nb_progress *p);

#endif
