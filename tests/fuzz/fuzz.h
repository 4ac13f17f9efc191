/* fuzz.h: what the two fuzz targets share: a temporary directory and a
 * renderer made once, the rule for a failed load, and what is done with a
 * volume that loads (sampled, and a tiny frame rendered, so the kernels
 * meet whatever grids the fuzzer finds). */
#ifndef NB_FUZZ_H
#define NB_FUZZ_H

#include <stdlib.h>
#include <string.h>

#include "nimbus.h"

/* A new directory from `tmpl` (".../XXXXXX", rewritten in place) and a
 * renderer on the calling thread; aborts when either cannot be made. */
static nb_renderer *fuzz_setup(char *tmpl)
{
    if (!mkdtemp(tmpl))
        abort();
    nb_renderer_desc d = { .threads = 0, .tile = 4 };
    nb_renderer *r;
    nb_err err;
    if (nb_renderer_create(&d, &r, &err) != NB_OK)
        abort();
    return r;
}

/* A failed load must say why and return nothing. */
static void fuzz_failed(const nb_volume *v, const nb_err *err)
{
    if (v || !err->msg[0] || strlen(err->msg) >= sizeof err->msg)
        abort();
}

/* v sampled (densities are never negative or NaN) and a 4 x 3 frame of
 * stage `mode` at shadow level `lod` rendered (it must succeed, with no
 * NaN); then v is destroyed. */
static void fuzz_exercise(nb_renderer *r, nb_volume *v, int mode, double lod)
{
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    const double p[3] = { 0.5 * (info.bbox_min[0] + info.bbox_max[0]), info.bbox_min[1],
                          info.bbox_max[2] };
    const double s = nb_volume_sample(v, 0, p) + nb_volume_sample(v, 1.5, p);
    if (!(s >= 0))
        abort();
    nb_scene sc;
    nb_scene_defaults(&sc, mode);
    sc.volume = v;
    sc.width = 4, sc.height = 3, sc.steps = 3, sc.light_steps = 2, sc.shadow_lod = lod;
    float px[4 * 3 * 4];
    nb_err err;
    if (nb_render(r, &sc, px, &err) != NB_OK)
        abort();
    for (int i = 0; i < 4 * 3 * 4; i++)
        if (px[i] != px[i])
            abort();
    nb_volume_destroy(v);
}

#endif
