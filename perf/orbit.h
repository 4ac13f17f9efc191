/* orbit.h: nimbus-frames --orbit (orbit.c). */
#ifndef NB_ORBIT_H
#define NB_ORBIT_H

#include "nimbus.h"

typedef struct nb_orbit {
    double seconds, still; /* the turn, then the camera still               */
    int modes[2], nmodes;  /* 1 temporal frames, 0 the previews before them  */
    int reference_spp;     /* the converged image's passes                   */
    int move_light;        /* the light turns with the clock                 */
    int block;             /* nb_temporal.block (0: by the budget)           */
    double budget_ms;
    double frame_ms;    /* > 0: the clock's step a frame, whatever the
                           frame's own time (the error at a frame rate) */
    double turn;        /* radians a second (0: the viewer's 2)            */
    double parallax_px; /* nb_temporal.parallax_px                        */
    int light_history;  /* nb_temporal.light_history                      */
    int threads;
    const char *kernel;
} nb_orbit;

/* Prints each mode's frames along the turn and their errors; 0 or 1. */
int nb_orbit_run(const nb_orbit *o, const nb_scene *start);

#endif
