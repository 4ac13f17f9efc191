/* sweep.h: nimbus-sweep as a function, for its own main and for nimbus-mpi,
 * which shares the sweep's points among ranks.  Uses only nimbus.h. */
#ifndef NB_SWEEP_H
#define NB_SWEEP_H

#include <stddef.h>

/* A sweep shared among processes: every process calls nb_sweep_main with
 * the same arguments.  Rank 0 finds the reference and sends it (bcast:
 * rank 0's bytes into every rank's buf); point i is measured by rank
 * i mod ranks; gather brings every point of pts (n of size bytes) to rank
 * 0, which writes the CSV and the plots.  agree: as nb_cli_share's.  The
 * callbacks return 0, or non-zero when the run is to stop. */
typedef struct nb_sweep_share {
    int rank, ranks;
    int (*agree)(void *user, int rc);
    int (*bcast)(void *user, void *buf, size_t bytes);
    int (*gather)(void *user, void *pts, size_t size, int n);
    void *user;
} nb_sweep_share;

/* nimbus-sweep's exit status; share NULL: one process. */
int nb_sweep_main(int argc, char **argv, nb_sweep_share *share);

#endif
