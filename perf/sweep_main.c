/* sweep_main.c: nimbus-sweep (sweep.c), one process. */
#include <stddef.h>

#include "sweep.h"

int main(int argc, char **argv) { return nb_sweep_main(argc, argv, NULL); }
