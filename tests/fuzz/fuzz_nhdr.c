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

#include "nimbus.h"

static char dir[64];
static nb_renderer *renderer;

static void setup(void)
{
    snprintf(dir, sizeof dir, "/tmp/nb_fuzz.XXXXXX");
    if (!mkdtemp(dir))
        abort();
    nb_renderer_desc d = { .threads = 0, .tile = 4 };
    nb_err err;
    if (nb_renderer_create(&d, &renderer, &err) != NB_OK)
        abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!renderer)
        setup();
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
    nb_err err = { "" }; /* a failed load must leave a message */
    if (nb_nrrd_load_mem((const char *)data, hlen, dir, "fuzz.nhdr", &v, &err) != NB_OK) {
        if (v || !err.msg[0] || strlen(err.msg) >= sizeof err.msg)
            abort(); /* a failure must say why and return nothing */
        return 0;
    }
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    const double p[3] = { 0.5 * (info.bbox_min[0] + info.bbox_max[0]), info.bbox_min[1], info.bbox_max[2] };
    double s = nb_volume_sample(v, 0, p) + nb_volume_sample(v, 1.5, p);
    if (!(s >= 0))
        abort(); /* densities are never negative or NaN */
    nb_scene sc;
    nb_scene_defaults(&sc, info.nx % 7 + 1);
    sc.volume = v;
    sc.width = 4, sc.height = 3, sc.steps = 3, sc.light_steps = 2, sc.shadow_lod = info.ny % 3;
    float px[4 * 3 * 4];
    if (nb_render(renderer, &sc, px, &err) != NB_OK)
        abort();
    nb_volume_destroy(v);
    return 0;
}
