/* fuzz_vdb.c: libFuzzer target for the OpenVDB reader (vdb.c and the
 * module vdb.cpp).  An input is a whole .vdb file; what loads is sampled
 * and rendered, as in fuzz_nhdr.c.  A grid is refused past 64 MiB, so the
 * fuzzer cannot ask for more memory than its limit.  Built by scripts/test
 * with clang (-DNB_FUZZ=ON); seeds in vdb_corpus/, written by
 * `nimbus convert`. */
#define _GNU_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz.h"

static char dir[32] = "/tmp/nb_fuzz_vdb.XXXXXX", path[64];
static nb_renderer *renderer;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!renderer) {
        /* OpenVDB's own faults are what this looks for: read in this
         * process, not in nimbus-vdb-reader's (vdb.c) */
        setenv("NIMBUS_VDB_IN_PROCESS", "1", 1);
        renderer = fuzz_setup(dir);
        snprintf(path, sizeof path, "%s/in.vdb", dir);
    }
    FILE *f = fopen(path, "wb");
    if (!f)
        abort();
    fwrite(data, 1, size, f);
    fclose(f);
    nb_volume *v = NULL;
    nb_err err = { "" };
    nb_volume_request rq = { .max_bytes = 64.0 * (1 << 20) };
    if (nb_volume_open_ex(path, &rq, &v, &err) != NB_OK) {
        fuzz_failed(v, &err);
        return 0;
    }
    fuzz_exercise(renderer, v, 5, 0);
    return 0;
}
