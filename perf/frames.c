/* frames.c: nimbus-frames, frame times per image size, stage, kernel,
 * thread count and tile size, as a table: the median, min and max ms, the
 * samples per second (the integral's view and light samples, counted by
 * the kernels), the share of them skipped (not fetched: empty bricks),
 * the speed-up over the scalar kernel and over one thread.
 *
 * Runs are interleaved (every configuration once, then again, ...) so that
 * a noisy machine's drift spreads over all of them; the table gives the
 * median, min and max of the runs and a hash of the image, so a faster
 * path that changed the picture shows.
 */
#define _POSIX_C_SOURCE 200809L
#include <getopt.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "orbit.h"

static const char usage[] =
    "usage: nimbus-frames [options] [nimbus render's scene options]\n"
    "\n"
    "Every scene option of nimbus render applies to every configuration (--volume,\n"
    "--steps, --light-steps, --absorption, --yaw, --composite, --shadow-lod,\n"
    "--min-transmittance, --ambient-occlusion, ...; see nimbus render --help), so each\n"
    "knob is a row; the lists below make the configurations:\n"
    "  --sizes LIST    image sizes, e.g. 640x480,1280x720 (default 640x480)\n"
    "  --modes LIST    stages, e.g. 1,2,5 or 1-7 (default 1-7)\n"
    "  --kernels LIST  e.g. avx2,scalar,reference (default: the SIMD kernels this CPU\n"
    "                  runs, or scalar where it runs none)\n"
    "  --threads LIST  e.g. 1,2 (default 1,2)\n"
    "  --tiles LIST    tile edges, e.g. 8,16,32 (default 32)\n"
    "  --runs R        runs per configuration (default 5)\n"
    "  --spp LIST      passes per pixel, e.g. 1,4,16 (default 1, or render's --spp)\n"
    "  --intervals I   embree (default) or slab: where camera rays' box intervals\n"
    "                  come from (the reference kernel always uses the slab)\n"
    "  --skip LIST     on (default), off, or on,off: skip the fetches of empty\n"
    "                  bricks, or fetch every sample (the same image)\n"
    "  --light LIST    light paths, e.g. march,volume,deep (default march, or render's)\n"
    "  --move-light    turn the light a little every run, as the viewer's animated\n"
    "                  light does: light volumes are rebuilt in every frame\n"
    "\n"
    "The viewer's turn, headless (the first size, kernel and thread count):\n"
    "  --orbit SECONDS the viewer's scripted orbit (yaw + 2 rad/s) on a clock that\n"
    "                  advances by each frame's time, then the camera still: each\n"
    "                  mode's frame times, and the error of 16 frames against\n"
    "                  --spp K of their own camera, beside the practice's single pass\n"
    "  --temporal LIST on (temporal frames, the viewer's default), off (its previews\n"
    "                  at 1/2 or 1/4 of the size), or on,off (default on,off)\n"
    "  --block K       temporal frames' K (default: chosen to hold --budget, within\n"
    "                  the error cap of nb_temporal.block)\n"
    "  --budget MS     the frame time K is chosen to hold (default 16.7)\n"
    "  --still SECONDS the camera still after the turn (default 1.5)\n"
    "  --turn RAD      radians a second (default 2, the viewer's A and D keys)\n"
    "  --parallax PX   temporal frames' parallax_px: the history fades out as the\n"
    "                  box's parallax between frames grows to PX (default 8)\n"
    "  --light-history N  temporal frames' light_history: the most a pixel's history\n"
    "                  weighs while the light moves (default 4)\n"
    "  --frame-ms MS   the clock's step a frame (default: each frame's own time):\n"
    "                  the errors at a frame rate this machine may not reach\n"
    "  --reference-spp K  the converged image's passes (default 64)\n";

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

enum { MAX_LIST = 8, MAX_RUNS = 64 };

typedef struct options {
    nb_cli cli; /* render's options: the scene, --volume */
    const char *volume;
    int sizes[MAX_LIST][2], nsizes;
    int modes[MAX_LIST], nmodes, threads[MAX_LIST], nthreads, tiles[MAX_LIST], ntiles;
    int spps[MAX_LIST], nspp;
    int skips[2], nskip;
    nb_light_path lights[3];
    int nlight;
    const char *kernels[MAX_LIST];
    int nkernels;
    char kbuf[256];
    int steps, lsteps, runs, slab, move_light;
    nb_orbit orbit;
} options;

typedef struct config {
    int mode, threads, tile, width, height, spp, skip;
    nb_light_path light;
    double light_ms[MAX_RUNS]; /* the light volume's build per run   */
    double first_light_ms;     /* ... in the first run (a new renderer) */
    const char *kernel;
    nb_renderer *r;
    double ms[MAX_RUNS];
    uint64_t hash, samples, skipped;
} config;

static uint64_t hash_image(const float *px, size_t n)
{
    uint64_t h = 1469598103934665603ull;
    const unsigned char *b = (const unsigned char *)px;
    for (size_t i = 0; i < n * sizeof *px; i++)
        h = (h ^ b[i]) * 1099511628211ull;
    return h;
}

/* arg is one number in [lo, hi]. */
static int real_in(const char *arg, double lo, double hi, double *x)
{
    return nb_cli_real_list(arg, x, 1) == 1 && *x >= lo && *x <= hi;
}

/* One of the program's own options (c, getopt_long's value) into o: 1 if
 * its value is good. */
static int own_option(void *user, int c, const char *arg)
{
    options *o = user;
    int one[1], ok = 1;
    switch (c) {
    case 's': ok = (o->nsizes = nb_cli_size_list(arg, o->sizes, MAX_LIST)) > 0; break;
    case 'r':
        ok = nb_cli_int_list(arg, one, 1) == 1 && (o->runs = one[0]) >= 1 && o->runs <= MAX_RUNS;
        break;
    case 'i':
        ok = !strcmp(arg, "embree") || !strcmp(arg, "slab");
        o->slab = !strcmp(arg, "slab");
        break;
    case 'm':
        ok =
            (o->nmodes = nb_cli_int_list_in(arg, o->modes, MAX_LIST, NB_MODE_MIN, NB_MODE_MAX)) > 0;
        break;
    case 't':
        ok = (o->nthreads = nb_cli_int_list_in(arg, o->threads, MAX_LIST, 1, NB_THREADS_MAX)) > 0;
        break;
    case 'T':
        ok = (o->ntiles = nb_cli_int_list_in(arg, o->tiles, MAX_LIST, 1, NB_TILE_MAX)) > 0;
        break;
    case 'p': ok = (o->nspp = nb_cli_int_list_in(arg, o->spps, MAX_LIST, 1, NB_SPP_MAX)) > 0; break;
    case 'S':
        o->nskip = 0;
        if (!strcmp(arg, "on") || !strcmp(arg, "off"))
            o->skips[o->nskip++] = !strcmp(arg, "on");
        else if (!strcmp(arg, "on,off") || !strcmp(arg, "off,on"))
            o->skips[0] = arg[1] == 'n', o->skips[1] = !o->skips[0], o->nskip = 2;
        ok = o->nskip > 0;
        break;
    case 'L': ok = (o->nlight = nb_cli_light_list(arg, o->lights, NB_LIGHT_PATHS)) > 0; break;
    case 'k':
        snprintf(o->kbuf, sizeof o->kbuf, "%s", arg);
        o->nkernels = 0;
        for (char *k = strtok(o->kbuf, ","); k && o->nkernels < MAX_LIST; k = strtok(NULL, ","))
            o->kernels[o->nkernels++] = k;
        ok = o->nkernels > 0;
        break;
    case 'g': o->move_light = 1; break;
    case 'O': ok = real_in(arg, 0.01, 3600, &o->orbit.seconds); break;
    case 'W': ok = real_in(arg, 0, 3600, &o->orbit.still); break;
    case 'B': ok = real_in(arg, 0.1, 1e6, &o->orbit.budget_ms); break;
    case 'F': ok = real_in(arg, 0.1, 1e6, &o->orbit.frame_ms); break;
    case 'H':
        ok = nb_cli_int_list(arg, one, 1) == 1 && (o->orbit.light_history = one[0]) >= 1 &&
             one[0] <= 65534;
        break;
    case 'Y': ok = real_in(arg, 0.001, 100, &o->orbit.turn); break;
    case 'P': ok = real_in(arg, 0.001, 1e6, &o->orbit.parallax_px); break;
    case 'K':
        ok = nb_cli_int_list(arg, one, 1) == 1 && (o->orbit.block = one[0]) >= 1 &&
             o->orbit.block <= 8;
        break;
    case 'R':
        ok = nb_cli_int_list(arg, one, 1) == 1 && (o->orbit.reference_spp = one[0]) >= 1 &&
             one[0] <= NB_SPP_MAX;
        break;
    case 'e':
        o->orbit.nmodes = 0;
        for (const char *p = arg; ok && *p; p += *p == ',') {
            const size_t n = strcspn(p, ",");
            if (o->orbit.nmodes < 2 && n == 2 && !strncmp(p, "on", 2))
                o->orbit.modes[o->orbit.nmodes++] = 1;
            else if (o->orbit.nmodes < 2 && n == 3 && !strncmp(p, "off", 3))
                o->orbit.modes[o->orbit.nmodes++] = 0;
            else
                ok = 0;
            p += n;
        }
        ok = ok && o->orbit.nmodes > 0;
        break;
    default: ok = 0;
    }
    return ok;
}

/* 0 to go on, 1 after --help, 2 after a usage message. */
static int parse(int argc, char **argv, options *o)
{
    *o =
        (options){ .sizes = { { 640, 480 } },
                   .nsizes = 1,
                   .modes = { 1, 2, 3, 4, 5, 6, 7 },
                   .nmodes = 7,
                   .threads = { 1, 2 },
                   .nthreads = 2,
                   .tiles = { NB_TILE_DEFAULT },
                   .ntiles = 1,
                   .spps = { 1 },
                   .nspp = 1,
                   .skips = { 1 },
                   .nskip = 1,
                   .nlight = 1,
                   .runs = 5,
                   .orbit = { .still = 1.5, .modes = { 1, 0 }, .nmodes = 2, .reference_spp = 64 } };
    /* clang-format off */
    static const struct option opts[] = {
        { "sizes", 1, 0, 's' }, { "modes", 1, 0, 'm' }, { "kernels", 1, 0, 'k' },
        { "threads", 1, 0, 't' }, { "tiles", 1, 0, 'T' }, { "runs", 1, 0, 'r' },
        { "intervals", 1, 0, 'i' }, { "spp", 1, 0, 'p' }, { "skip", 1, 0, 'S' },
        { "light", 1, 0, 'L' }, { "move-light", 0, 0, 'g' }, { "help", 0, 0, 'h' },
        { "orbit", 1, 0, 'O' }, { "still", 1, 0, 'W' }, { "budget", 1, 0, 'B' },
        { "block", 1, 0, 'K' }, { "frame-ms", 1, 0, 'F' }, { "turn", 1, 0, 'Y' },
        { "parallax", 1, 0, 'P' }, { "light-history", 1, 0, 'H' }, { "reference-spp", 1, 0, 'R' }, { "temporal", 1, 0, 'e' },
        { 0, 0, 0, 0 },
    };
    /* clang-format on */
    char **own;
    int nown;
    const int rc = nb_cli_split(argc, argv, "nimbus-frames", opts, &nown, &own, &o->cli);
    if (rc)
        return rc;
    o->cli.open.light_paths = 0; /* its light paths: any (the memory estimate) */
    memset(o->cli.open.light_dir, 0, sizeof o->cli.open.light_dir);
    o->volume = o->cli.volume;
    o->steps = o->cli.scene.steps, o->lsteps = o->cli.scene.light_steps;
    o->spps[0] = o->cli.scene.spp;
    o->lights[0] = o->cli.scene.light;
    const int own_rc = nb_cli_own_options(nown, own, "nimbus-frames", opts, usage, own_option, o);
    if (own_rc)
        return own_rc;
    if (o->nkernels == 0) /* the fast kernels: every SIMD one this CPU runs, else scalar */
        for (const char *const *k = nb_kernel_names() + 1; *k && o->nkernels < MAX_LIST; k++)
            if (strcmp(*k, "scalar") && strcmp(*k, "reference") && nb_kernel_runs_here(*k))
                o->kernels[o->nkernels++] = *k;
    if (o->nkernels == 0)
        o->kernels[o->nkernels++] = "scalar";
    return 0;
}

/* Every combination of the lists, each with its own renderer. */
static int make_configs(const options *o, config *cfg)
{
    int c = 0;
    nb_err err;
    for (int z = 0; z < o->nsizes; z++)
        for (int p = 0; p < o->nspp; p++)
            for (int m = 0; m < o->nmodes; m++)
                for (int k = 0; k < o->nkernels; k++)
                    for (int t = 0; t < o->nthreads; t++)
                        for (int s = 0; s < o->ntiles; s++)
                            for (int q = 0; q < o->nskip; q++)
                                for (int g = 0; g < o->nlight; g++, c++) {
                                    cfg[c] = (config){ .mode = o->modes[m],
                                                       .kernel = o->kernels[k],
                                                       .threads = o->threads[t],
                                                       .tile = o->tiles[s],
                                                       .width = o->sizes[z][0],
                                                       .height = o->sizes[z][1],
                                                       .spp = o->spps[p],
                                                       .skip = o->skips[q],
                                                       .light = o->lights[g] };
                                    nb_renderer_desc d = { .threads = o->threads[t],
                                                           .tile = o->tiles[s],
                                                           .kernel = o->kernels[k],
                                                           .slab_intervals = o->slab,
                                                           .no_skip = !o->skips[q] };
                                    if (nb_renderer_create(&d, &cfg[c].r, &err) != NB_OK) {
                                        fprintf(stderr, "nimbus-frames: %s\n", err.msg);
                                        return -1;
                                    }
                                }
    return 0;
}

/* Every configuration once per run, interleaved; the frame time is the
 * renderer's (nb_frame_stats.ms). */
static int run_all(const options *o, nb_volume *vol, config *cfg, int ncfg, float *px)
{
    nb_err err;
    for (int run = 0; run < o->runs; run++)
        for (int c = 0; c < ncfg; c++) {
            nb_scene sc;
            nb_cli_scene_mode(&o->cli, cfg[c].mode, &sc);
            sc.volume = vol;
            sc.width = cfg[c].width, sc.height = cfg[c].height;
            sc.spp = cfg[c].spp;
            sc.light = cfg[c].light;
            if (o->move_light)
                nb_light_dir_at(0.05 * run, sc.light_dir);
            if (nb_render(cfg[c].r, &sc, px, &err) != NB_OK) {
                fprintf(stderr, "nimbus-frames: %s\n", err.msg);
                return -1;
            }
            nb_frame_stats fs;
            nb_renderer_stats(cfg[c].r, &fs);
            cfg[c].ms[run] = fs.ms;
            cfg[c].light_ms[run] = fs.light_ms;
            if (run == 0) {
                cfg[c].first_light_ms = fs.light_ms;
                cfg[c].samples = fs.view_samples + fs.light_samples;
                cfg[c].skipped = fs.skipped_samples;
                cfg[c].hash = hash_image(px, (size_t)sc.width * sc.height * 4);
            }
        }
    return 0;
}

static void print_table(config *cfg, int ncfg, int runs)
{
    for (int c = 0; c < ncfg; c++) {
        qsort(cfg[c].ms, (size_t)runs, sizeof cfg[c].ms[0], cmp_double);
        qsort(cfg[c].light_ms, (size_t)runs, sizeof cfg[c].light_ms[0], cmp_double);
    }
    printf("| size | mode | K | kernel | threads | tile | skip | light | median ms | min | max | "
           "G samples/s | skipped | vs scalar | vs 1 thread | image hash |\n");
    printf("|---|---:|---:|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for (int c = 0; c < ncfg; c++) {
        const config *x = &cfg[c];
        double med = x->ms[runs / 2], vs_scalar = 0, vs_one = 0;
        for (int o = 0; o < ncfg; o++) {
            const config *y = &cfg[o];
            if (y->mode != x->mode || y->width != x->width || y->height != x->height ||
                y->tile != x->tile || y->spp != x->spp || y->skip != x->skip ||
                y->light != x->light)
                continue;
            if (!strcmp(y->kernel, "scalar") && y->threads == x->threads)
                vs_scalar = y->ms[runs / 2] / med;
            if (!strcmp(y->kernel, x->kernel) && y->threads == 1)
                vs_one = y->ms[runs / 2] / med;
        }
        char light[32] = "march";
        if (x->light != NB_LIGHT_MARCH) /* its first build, and the median of all */
            snprintf(light, sizeof light, "%s (%.1f ms, median %.1f)", nb_light_path_name(x->light),
                     x->first_light_ms, x->light_ms[runs / 2]);
        printf("| %dx%d | %d | %d | %s | %d | %d | %s | %s | %.1f | %.1f | %.1f | %.3f | %.1f%% | ",
               x->width, x->height, x->mode, x->spp, x->kernel, x->threads, x->tile,
               x->skip ? "on" : "off", light, med, x->ms[0], x->ms[runs - 1],
               x->samples / (med * 1e6), x->samples ? 100.0 * x->skipped / x->samples : 0.0);
        if (vs_scalar > 0)
            printf("%.2f | ", vs_scalar);
        else
            printf("- | ");
        if (vs_one > 0)
            printf("%.2f | ", vs_one);
        else
            printf("- | ");
        printf("%016llx |\n", (unsigned long long)x->hash);
    }
}

int main(int argc, char **argv)
{
    options o;
    int rc = parse(argc, argv, &o);
    if (rc)
        return rc == 1 ? 0 : rc;
    int maxpx = 0;
    for (int i = 0; i < o.nsizes; i++)
        maxpx = o.sizes[i][0] * o.sizes[i][1] > maxpx ? o.sizes[i][0] * o.sizes[i][1] : maxpx;
    int ncfg =
        o.nsizes * o.nspp * o.nmodes * o.nkernels * o.nthreads * o.ntiles * o.nskip * o.nlight;
    nb_volume *vol = NULL, *ao = NULL;
    config *cfg = calloc((size_t)ncfg, sizeof *cfg);
    float *px = malloc((size_t)maxpx * 4 * sizeof *px);
    rc = 1;
    if (!cfg || !px)
        fprintf(stderr, "nimbus-frames: out of memory\n");
    else if (o.orbit.seconds > 0) {
        if (nb_cli_load_volume(&o.cli.voice, o.volume, &o.cli.open, &vol) == 0 &&
            nb_cli_frame(&o.cli, vol) == 0 && nb_cli_load_ao(&o.cli, &ao) == 0) {
            nb_scene sc;
            nb_cli_scene_mode(&o.cli, o.modes[0], &sc);
            sc.volume = vol;
            sc.width = o.sizes[0][0], sc.height = o.sizes[0][1];
            sc.light = o.lights[0];
            o.orbit.move_light = o.move_light;
            o.orbit.threads = o.threads[o.nthreads - 1];
            o.orbit.kernel = o.kernels[0];
            rc = nb_orbit_run(&o.orbit, &sc);
        }
    } else if (nb_cli_load_volume(&o.cli.voice, o.volume, &o.cli.open, &vol) == 0 &&
               nb_cli_frame(&o.cli, vol) == 0 && nb_cli_load_ao(&o.cli, &ao) == 0 &&
               make_configs(&o, cfg) == 0) {
        printf("volume %s, N=%d M=%d, intervals from %s, %d runs each, interleaved\n\n", o.volume,
               o.steps, o.lsteps, o.slab ? "the slab test" : "Embree", o.runs);
        if (run_all(&o, vol, cfg, ncfg, px) == 0) {
            print_table(cfg, ncfg, o.runs);
            rc = 0;
        }
    }
    for (int c = 0; cfg && c < ncfg; c++)
        nb_renderer_destroy(cfg[c].r);
    free(cfg);
    free(px);
    nb_volume_destroy(vol);
    nb_volume_destroy(ao);
    return rc;
}
