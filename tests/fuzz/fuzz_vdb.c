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

#include "nimbus.h"

static char path[64];
static nb_renderer *renderer;

static void setup(void)
{
    char dir[32] = "/tmp/nb_fuzz_vdb.XXXXXX";
    if (!mkdtemp(dir))
        abort();
    snprintf(path, sizeof path, "%s/in.vdb", dir);
    nb_renderer_desc d = { .threads = 0, .tile = 4 };
    nb_err err;
    if (nb_renderer_create(&d, &renderer, &err) != NB_OK)
        abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!renderer)
        setup();
    FILE *f = fopen(path, "wb");
    if (!f)
        abort();
    fwrite(data, 1, size, f);
    fclose(f);
    nb_volume *v = NULL;
    nb_err err = { "" };
    nb_volume_request rq = { .max_bytes = 64.0 * (1 << 20) };
    if (nb_volume_open_ex(path, &rq, &v, &err) != NB_OK) {
        if (v || !err.msg[0] || strlen(err.msg) >= sizeof err.msg)
            abort(); /* a failure must say why and return nothing */
        return 0;
    }
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    const double p[3] = { 0.5 * (info.bbox_min[0] + info.bbox_max[0]), info.bbox_min[1],
                          info.bbox_max[2] };
    double s = nb_volume_sample(v, 0, p) + nb_volume_sample(v, 1.5, p);
    if (!(s >= 0))
        abort(); /* densities are never negative or NaN */
    nb_scene sc;
    nb_scene_defaults(&sc, 5);
    sc.volume = v;
    sc.width = 4, sc.height = 3, sc.steps = 3, sc.light_steps = 2;
    float px[4 * 3 * 4];
    if (nb_render(renderer, &sc, px, &err) != NB_OK)
        abort();
    for (int i = 0; i < 4 * 3 * 4; i++)
        if (px[i] != px[i])
            abort();
    nb_volume_destroy(v);
    return 0;
}
