/* estimate.c: what a frame will cost before it is rendered: the samples
 * each tile will fetch, from a few probe rays per tile, and the seconds that
 * makes at a kernel's rate.  The command line refuses a render over
 * --max-seconds by it, and the MPI client shares tiles by their costs.
 * Pure functions of the scene and the volume; any thread. */
#include <math.h>

#include "internal.h"

/* The fraction of p's light ray to the box exit, sampled at 8 points,
 * that has density. */
static double light_share(const nb_scene *s, const double bmin[3], const double bmax[3],
                          const double L[3], const double p[3])
{
    double t0, t1;
    if (!nb_slab_ref(p, L, bmin, bmax, &t0, &t1) || !(t1 > 0))
        return 0;
    int dense = 0;
    for (int j = 0; j < 8; j++) {
        double q[3];
        for (int a = 0; a < 3; a++)
            q[a] = p[a] + (j + 0.5) / 8 * t1 * L[a];
        dense += nb_volume_sample(s->volume, 0, q) > 0;
    }
    return dense / 8.0;
}

/* The samples one ray fetches, from 32 probes along it. */
static double ray_cost(const nb_scene *s, const nb_camera *cam, const double bmin[3],
                       const double bmax[3], const double L[3], double x, double y)
{
    double o[3], d[3], t0, t1;
    nb_camera_ray_at(cam, x, y, o, d);
    if (!nb_slab_ref(o, d, bmin, bmax, &t0, &t1) || !(t1 > t0))
        return 0;
    if (!nb_stage_marches(s->mode))
        return 1;
    enum { PROBES = 32 };
    double view = 0, light = 0;
    for (int j = 0; j < PROBES; j++) {
        double p[3];
        for (int a = 0; a < 3; a++)
            p[a] = o[a] + (t0 + (j + 0.5) / PROBES * (t1 - t0)) * d[a];
        if (nb_volume_sample(s->volume, 0, p) > 0) {
            view += 1;
            light += nb_stage_scatters(s->mode) ? light_share(s, bmin, bmax, L, p) : 0;
        }
    }
    const double m = s->light == NB_LIGHT_MARCH ? s->light_steps : 1;
    /* a step with density fetches itself and, for the march, M light
     * samples times the share of the light ray that is not skipped */
    return (double)s->steps * (view + (s->light == NB_LIGHT_MARCH ? m * light : view)) / PROBES;
}

nb_status nb_estimate_frame(const nb_scene *s, int tile, int threads, double rate, float *tile_cost,
                            nb_estimate *e, nb_err *err)
{
    e->samples = e->seconds = 0;
    if (!s->volume)
        return nb_fail(err, NB_ERR_ARG, "the scene has no volume");
    nb_status st = nb_scene_validate(s, err);
    if (st != NB_OK)
        return st;
    nb_volume_info vi;
    nb_volume_get_info(s->volume, &vi);
    nb_camera cam;
    nb_camera_setup(s, &cam);
    double L[3];
    nb_unit(s->light_dir, L);
    const int tiles = nb_tile_count(s->width, s->height, tile);
    for (int t = 0; t < tiles; t++) {
        int rc[4];
        nb_tile_rect(s->width, s->height, tile, t, rc);
        const int x0 = rc[0], y0 = rc[1], x1 = rc[2], y1 = rc[3];
        /* the centre and the corners' pixels */
        const double px[5][2] = { { 0.5 * (x0 + x1), 0.5 * (y0 + y1) },
                                  { x0 + 0.5, y0 + 0.5 },
                                  { x1 - 0.5, y0 + 0.5 },
                                  { x0 + 0.5, y1 - 0.5 },
                                  { x1 - 0.5, y1 - 0.5 } };
        double c = 0;
        for (int k = 0; k < 5; k++)
            c += ray_cost(s, &cam, vi.bbox_min, vi.bbox_max, L, px[k][0], px[k][1]) / 5;
        c *= (double)(x1 - x0) * (y1 - y0) * s->spp;
        if (tile_cost)
            tile_cost[t] = (float)c;
        e->samples += c;
    }
    /* the light's bake, once: a light ray (M steps) per texel near density */
    if (nb_stage_scatters(s->mode) && s->light != NB_LIGHT_MARCH)
        e->samples +=
            (double)vi.nx * vi.ny * vi.nz * (s->light == NB_LIGHT_VOLUME ? s->light_steps : 1);
    e->seconds = e->samples / (rate * threads);
    return NB_OK;
}
