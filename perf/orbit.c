/* orbit.c: nimbus-frames --orbit: the viewer's scripted turn without a
 * window, each frame's time and its error against a converged render of
 * its own camera.
 *
 * The turn is the viewer's (the D key held: yaw + 2 radians a second, the
 * light turning with the clock when asked), on a clock that advances by
 * each frame's own time, as a viewer that shows every frame it renders
 * would.  It starts from the still frame the viewer shows first and ends
 * with the camera still for --still seconds.  The errors are the
 * scattered light's mean relative error over the cloud's pixels (perf's
 * sweep's measure) against `nimbus render --spp K` of the frame's scene,
 * beside that of the practice's single pass (the light marched, spp 1) of
 * the same camera.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "orbit.h"
#include "report.h"

enum { KEPT_MAX = 16 }; /* frames measured per mode */

typedef struct kept {
    nb_scene sc;
    double t, ms, reused;
    int block;
    float *img;
} kept;

/* The viewer's preview before temporal frames: 1/s of the size, s from
 * the still full frame's time, each pixel of the window its nearest. */
static void upscale(const float *src, int iw, int ih, float *dst, int w, int h)
{
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            memcpy(dst + 4 * ((size_t)y * w + x),
                   src + 4 * ((size_t)((long)y * ih / h) * iw + (long)x * iw / w), 4 * sizeof *src);
}

static int fail(const nb_err *e)
{
    fprintf(stderr, "nimbus-frames: %s\n", e->msg);
    return 1;
}

/* One frame of the mode at sc into img; *fs its stats. */
static int frame(const nb_orbit *o, nb_renderer *r, int temporal, int scale, const nb_scene *sc,
                 float *img, float *small, nb_frame_stats *fs)
{
    nb_err err;
    const nb_temporal t = { .block = o->block,
                            .budget_ms = o->budget_ms,
                            .parallax_px = o->parallax_px,
                            .light_history = o->light_history };
    if (temporal) {
        if (nb_render_temporal(r, sc, img, &t, &err) != NB_OK)
            return fail(&err);
    } else {
        nb_scene s = *sc;
        s.width = sc->width / scale > 0 ? sc->width / scale : 1;
        s.height = sc->height / scale > 0 ? sc->height / scale : 1;
        if (nb_render(r, &s, scale > 1 ? small : img, &err) != NB_OK)
            return fail(&err);
        if (scale > 1)
            upscale(small, s.width, s.height, img, sc->width, sc->height);
    }
    nb_renderer_stats(r, fs);
    return 0;
}

/* The errors of img against the reference of its scene, and of the
 * practice's single pass. */
static int errors(const nb_orbit *o, nb_renderer *ref, const nb_scene *sc, const float *img,
                  float *buf, double *err, double *practice)
{
    nb_err e;
    nb_scene rs = *sc;
    rs.spp = o->reference_spp;
    if (nb_render(ref, &rs, buf, &e) != NB_OK)
        return fail(&e);
    const int npx = sc->width * sc->height;
    *err = nb_report_scattered_error(sc, img, buf, npx, NULL);
    nb_scene ps = *sc;
    ps.spp = 1;
    ps.light = NB_LIGHT_MARCH;
    float *single = malloc((size_t)npx * 4 * sizeof *single);
    if (!single || nb_render(ref, &ps, single, &e) != NB_OK) {
        free(single);
        return single ? fail(&e) : 1;
    }
    *practice = nb_report_scattered_error(sc, single, buf, npx, NULL);
    free(single);
    return 0;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* One mode's turn: its frames, then the still camera. */
static int run_mode(const nb_orbit *o, const nb_scene *start, int temporal, nb_renderer *ref,
                    float *img, float *small, float *buf)
{
    nb_err e;
    nb_renderer *r;
    const nb_renderer_desc d = { .threads = o->threads, .kernel = o->kernel };
    if (nb_renderer_create(&d, &r, &e) != NB_OK)
        return fail(&e);
    nb_scene sc = *start;
    nb_frame_stats fs;
    int rc = frame(o, r, temporal, 1, &sc, img, small, &fs); /* the first, still frame */
    const double full = fs.ms;
    const int scale = full > 120 ? 4 : full > 30 ? 2 : 1; /* the viewer's preview rule */
    kept k[KEPT_MAX] = { 0 };
    int nk = 0, frames = 0;
    const size_t npx = (size_t)sc.width * sc.height;
    /* the clock ran while the still frame rendered: the turn starts moved */
    double t = full / 1e3, *ms = malloc(sizeof(double) * 100000), light_t = 0;
    double *res = malloc(sizeof(double) * 100000); /* their resolves (temporal) */
    const double t_start = t;
    double sum_block = 0, sum_reused = 0, sum_parallax = 0;
    while (!rc && ms && res && t - t_start < o->seconds && frames < 100000) {
        sc.yaw = start->yaw + (o->turn > 0 ? o->turn : 2) * (t - t_start);
        if (o->move_light)
            nb_light_dir_at(light_t, sc.light_dir);
        rc = frame(o, r, temporal, scale, &sc, img, small, &fs);
        if (rc)
            break;
        res[frames] = fs.resolve_ms;
        ms[frames++] = fs.ms;
        sum_block += fs.block, sum_reused += fs.reused, sum_parallax += fs.parallax_px;
        if (nk < KEPT_MAX && t - t_start >= o->seconds * nk / KEPT_MAX) {
            k[nk] = (kept){ sc,        t - t_start, fs.ms,
                            fs.reused, fs.block,    malloc(npx * 4 * sizeof(float)) };
            if (!k[nk].img) {
                rc = 1;
                break;
            }
            memcpy(k[nk++].img, img, npx * 4 * sizeof(float));
        }
        const double step = o->frame_ms > 0 ? o->frame_ms : fs.ms;
        t += step / 1e3;
        light_t += step / 1e3;
    }
    /* the camera stops: the error after 1 second and after --still */
    double still_t = 0, err_1s = NAN, err_end = NAN, practice = NAN;
    int still_frames = 0, passes = 0;
    while (!rc && still_t < o->still) {
        rc = frame(o, r, temporal, 1, &sc, img, small, &fs);
        still_t += (o->frame_ms > 0 && !temporal ? o->frame_ms : fs.ms) / 1e3;
        still_frames++;
        passes = fs.passes;
        if (!rc && (still_t >= 1 || still_t >= o->still) && isnan(err_1s))
            rc = errors(o, ref, &sc, img, buf, &err_1s, &practice);
    }
    if (!rc && o->still > 0)
        rc = errors(o, ref, &sc, img, buf, &err_end, &practice);
    const char *name = temporal ? "temporal" : "preview";
    double sum_err = 0, sum_prac = 0;
    int nerr = 0;
    if (!rc) {
        printf("\n%s: | t s | frame ms | K | history kept | error | practice's single pass |\n",
               name);
        printf("|---:|---:|---:|---:|---:|---:|\n");
    }
    for (int i = 0; !rc && i < nk; i++) {
        double err, prac;
        rc = errors(o, ref, &k[i].sc, k[i].img, buf, &err, &prac);
        if (rc)
            break;
        printf("| %.2f | %.1f | %d | %.0f%% | %.2f%% | %.2f%% |\n", k[i].t, k[i].ms,
               temporal ? k[i].block : 0, 100 * k[i].reused, 100 * err, 100 * prac);
        if (!isnan(err) && !isnan(prac))
            sum_err += err, sum_prac += prac, nerr++;
    }
    if (!rc) {
        qsort(ms, (size_t)frames, sizeof *ms, cmp_double);
        qsort(res, (size_t)frames, sizeof *res, cmp_double);
        printf("%s: %d frames in %.2f s: %.1f fps, median %.1f ms (resolve %.1f); mean K %.2f, "
               "parallax %.1f px, history kept %.0f%%; error %.2f%% (practice's single pass "
               "%.2f%%); still %d frames: after %.1f s %.2f%%, after %.1f s (%d passes) %.2f%%\n",
               name, frames, t - t_start, frames / (t - t_start), frames ? ms[frames / 2] : 0,
               frames ? res[frames / 2] : 0, temporal ? sum_block / frames : 0,
               temporal ? sum_parallax / frames : 0, 100 * sum_reused / frames,
               100 * sum_err / (nerr ? nerr : 1), 100 * sum_prac / (nerr ? nerr : 1), still_frames,
               o->still < 1 ? o->still : 1.0, 100 * err_1s, still_t, passes, 100 * err_end);
    }
    for (int i = 0; i < nk; i++)
        free(k[i].img);
    free(ms);
    free(res);
    nb_renderer_destroy(r);
    return rc;
}

int nb_orbit_run(const nb_orbit *o, const nb_scene *start)
{
    nb_err e;
    nb_renderer *ref;
    const nb_renderer_desc d = { .threads = o->threads, .kernel = o->kernel };
    if (nb_renderer_create(&d, &ref, &e) != NB_OK)
        return fail(&e);
    const size_t npx = (size_t)start->width * start->height;
    float *img = malloc(npx * 4 * sizeof *img), *small = malloc(npx * 4 * sizeof *small),
          *buf = malloc(npx * 4 * sizeof *buf);
    int rc = !img || !small || !buf;
    if (rc)
        fprintf(stderr, "nimbus-frames: out of memory\n");
    printf("orbit: %.1f s at %dx%d, stage %d, light %s%s, %d threads, kernel %s; errors "
           "against --spp %d of each frame's scene\n",
           o->seconds, start->width, start->height, start->mode, nb_light_path_name(start->light),
           o->move_light ? " (turning)" : "", nb_renderer_threads(ref),
           nb_renderer_kernel_name(ref), o->reference_spp);
    for (int m = 0; !rc && m < o->nmodes; m++)
        rc = run_mode(o, start, o->modes[m], ref, img, small, buf);
    free(img);
    free(small);
    free(buf);
    nb_renderer_destroy(ref);
    return rc;
}
