/* fuzz_nhdr.c: libFuzzer target for the NRRD header reader and the raw
 * loader.  An input is a header's text, a NUL byte, then the bytes of its
 * data file (written as fuzz.raw beside it; the corpus's headers name it).
 * When a volume loads, it is sampled and a tiny frame is rendered, so the
 * kernels meet whatever grids the fuzzer finds.  Built by scripts/test
 * with clang (-DNB_FUZZ=ON); seeds in corpus/. */
#define _GNU_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz.h"

static char dir[64] = "/tmp/nb_fuzz.XXXXXX";
static nb_renderer *renderer;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!renderer)
        renderer = fuzz_setup(dir);
    const uint8_t *nul = memchr(data, 0, size);
    size_t hlen = nul ? (size_t)(nul - data) : size;
    char path[128];
    snprintf(path, sizeof path, "%s/fuzz.raw", dir);
    FILE *f = fopen(path, "wb");
    if (!f)
        abort();
    if (nul)
        fwrite(nul + 1, 1, size - hlen - 1, f);
    fclose(f);
    nb_volume *v = NULL;
    nb_err err = { "" };
    if (nb_nrrd_load_mem((const char *)data, hlen, dir, "fuzz.nhdr", &v, &err) != NB_OK) {
        fuzz_failed(v, &err);
        return 0;
    }
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    fuzz_exercise(renderer, v, info.nx % 7 + 1, info.ny % 3);
    return 0;
}
