/* cli.h: the command line's parts, shared by `nimbus render` and the
 * programs that share its options: nimbus view, nimbus-frames and
 * nimbus-sweep.  Uses only nimbus.h. */
#ifndef NB_CLI_H
#define NB_CLI_H

#include "nimbus.h"

typedef struct nb_cli {
    nb_scene scene;      /* volume not yet loaded               */
    const char *volume;  /* procedural, a .nhdr path, or a name */
    const char *kernel;  /* NULL: the default                   */
    const char *output;
    const char *trace;     /* NULL: no trace */
    const char *cost_map;  /* NULL: no cost map */
    int threads, tile, quiet;
} nb_cli;

/* Parses `render`'s options.  Returns 0 to go on, -1 when --help was
 * printed, 2 after printing a one-line error. */
int nb_cli_parse(int argc, char **argv, nb_cli *c);

/* Loads --volume's value; prints the error and returns 1 on failure. */
int nb_cli_load_volume(const char *spec, nb_volume **out);

int nb_cli_render(int argc, char **argv);

#endif
