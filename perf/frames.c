/* frames.c: nimbus-frames, frame times per image size, stage, kernel,
 * thread count and tile size, as a table: the median, min and max ms, the
 * samples taken per second (view and light samples, counted by the
 * kernels), the speed-up over the scalar kernel and over one thread.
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

static const char usage[] =
    "usage: nimbus-frames [options]\n"
    "  --volume V      procedural (default), disney_cloud, a .nhdr file, ...\n"
    "  --sizes LIST    image sizes, e.g. 640x480,1280x720 (default 640x480)\n"
    "  --modes LIST    stages, e.g. 1,2,5 or 1-7 (default 1-7)\n"
    "  --kernels LIST  e.g. scalar,reference (default scalar,reference)\n"
    "  --threads LIST  e.g. 1,2 (default 1,2)\n"
    "  --tiles LIST    tile edges, e.g. 8,16,32 (default 32)\n"
    "  --steps N, --light-steps M   (default 64, 16)\n"
    "  --runs R        runs per configuration (default 5)\n"
    "  --intervals I   embree (default) or slab: where camera rays' box intervals\n"
    "                  come from (the reference kernel always uses the slab)\n";

static int parse_list(const char *s, int *out, int max)
{
    int n = 0;
    while (*s && n < max) {
        char *end;
        long a = strtol(s, &end, 10), b = a;
        if (end == s)
            return -1;
        if (*end == '-') {
            s = end + 1;
            b = strtol(s, &end, 10);
            if (end == s)
                return -1;
        }
        for (long v = a; v <= b && n < max; v++)
            out[n++] = (int)v;
        s = *end == ',' ? end + 1 : end;
        if (*end && *end != ',')
            return -1;
    }
    return n;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

typedef struct config {
    int mode, threads, tile, width, height;
    const char *kernel;
    nb_renderer *r;
    double ms[64];
    uint64_t hash, samples;
} config;

static uint64_t hash_image(const float *px, size_t n)
{
    uint64_t h = 1469598103934665603ull;
    const unsigned char *b = (const unsigned char *)px;
    for (size_t i = 0; i < n * sizeof *px; i++)
        h = (h ^ b[i]) * 1099511628211ull;
    return h;
}

int main(int argc, char **argv)
{
    const char *volume = "procedural";
    int widths[8] = { 640 }, heights[8] = { 480 }, nsizes = 1, steps = 64, lsteps = 16, runs = 5;
    int modes[8] = { 1, 2, 3, 4, 5, 6, 7 }, nmodes = 7, threads[8] = { 1, 2 }, nthreads = 2;
    int tiles[8] = { 32 }, ntiles = 1, slab = 0;
    const char *kernels[4] = { "scalar", "reference" };
    int nkernels = 2;
    static const struct option opts[] = {
        { "volume", 1, 0, 'v' }, { "sizes", 1, 0, 's' },
        { "modes", 1, 0, 'm' }, { "kernels", 1, 0, 'k' }, { "threads", 1, 0, 't' },
        { "tiles", 1, 0, 'T' }, { "steps", 1, 0, 'n' }, { "light-steps", 1, 0, 'l' },
        { "runs", 1, 0, 'r' }, { "intervals", 1, 0, 'i' }, { "help", 0, 0, 'h' }, { 0, 0, 0, 0 },
    };
    char kbuf[256];
    for (int o; (o = getopt_long(argc, argv, "h", opts, NULL)) != -1;) {
        switch (o) {
        case 'v': volume = optarg; break;
        case 's':
            nsizes = 0;
            for (char *p = optarg; *p && nsizes < 8;) {
                char *end;
                widths[nsizes] = (int)strtol(p, &end, 10);
                if (*end != 'x')
                    return fputs(usage, stderr), 2;
                heights[nsizes++] = (int)strtol(end + 1, &end, 10);
                p = *end == ',' ? end + 1 : end;
            }
            break;
        case 'n': steps = atoi(optarg); break;
        case 'l': lsteps = atoi(optarg); break;
        case 'r': runs = atoi(optarg); break;
        case 'i':
            if (strcmp(optarg, "embree") && strcmp(optarg, "slab"))
                return fputs(usage, stderr), 2;
            slab = !strcmp(optarg, "slab");
            break;
        case 'm': nmodes = parse_list(optarg, modes, 8); break;
        case 't': nthreads = parse_list(optarg, threads, 8); break;
        case 'T': ntiles = parse_list(optarg, tiles, 8); break;
        case 'k':
            snprintf(kbuf, sizeof kbuf, "%s", optarg);
            nkernels = 0;
            for (char *s = strtok(kbuf, ","); s && nkernels < 4; s = strtok(NULL, ","))
                kernels[nkernels++] = s;
            break;
        case 'h': fputs(usage, stdout); return 0;
        default: fputs(usage, stderr); return 2;
        }
    }
    int maxpx = 0;
    for (int i = 0; i < nsizes; i++)
        maxpx = widths[i] * heights[i] > maxpx ? widths[i] * heights[i] : maxpx;
    if (nmodes <= 0 || nthreads <= 0 || ntiles <= 0 || runs < 1 || runs > 64 || maxpx < 1) {
        fputs(usage, stderr);
        return 2;
    }
    nb_volume *vol;
    if (nb_cli_load_volume(volume, &vol))
        return 1;
    int ncfg = nsizes * nmodes * nkernels * nthreads * ntiles;
    config *cfg = calloc((size_t)ncfg, sizeof *cfg);
    float *px = malloc((size_t)maxpx * 4 * sizeof *px);
    nb_err err;
    int c = 0;
    for (int z = 0; z < nsizes; z++)
    for (int m = 0; m < nmodes; m++)
        for (int k = 0; k < nkernels; k++)
            for (int t = 0; t < nthreads; t++)
                for (int s = 0; s < ntiles; s++, c++) {
                    cfg[c] = (config){ .mode = modes[m], .kernel = kernels[k], .threads = threads[t],
                                       .tile = tiles[s], .width = widths[z], .height = heights[z] };
                    nb_renderer_desc d = { .threads = threads[t], .tile = tiles[s], .kernel = kernels[k],
                                           .slab_intervals = slab };
                    if (nb_renderer_create(&d, &cfg[c].r, &err) != NB_OK) {
                        fprintf(stderr, "nimbus-frames: %s\n", err.msg);
                        return 1;
                    }
                }
    printf("volume %s, N=%d M=%d, intervals from %s, %d runs each, interleaved\n\n", volume, steps,
           lsteps, slab ? "the slab test" : "Embree", runs);
    for (int run = 0; run < runs; run++)
        for (c = 0; c < ncfg; c++) {
            nb_scene sc;
            nb_scene_defaults(&sc, cfg[c].mode);
            sc.volume = vol;
            sc.width = cfg[c].width, sc.height = cfg[c].height;
            sc.steps = steps, sc.light_steps = lsteps;
            if (nb_render(cfg[c].r, &sc, px, &err) != NB_OK) {
                fprintf(stderr, "nimbus-frames: %s\n", err.msg);
                return 1;
            }
            nb_frame_stats fs;
            nb_renderer_stats(cfg[c].r, &fs);
            cfg[c].ms[run] = fs.ms;
            if (run == 0) {
                cfg[c].samples = fs.view_samples + fs.light_samples;
                cfg[c].hash = hash_image(px, (size_t)sc.width * sc.height * 4);
            }
        }
    for (c = 0; c < ncfg; c++)
        qsort(cfg[c].ms, (size_t)runs, sizeof cfg[c].ms[0], cmp_double);
    printf("| size | mode | kernel | threads | tile | median ms | min | max | G samples/s | "
           "vs scalar | vs 1 thread | image hash |\n");
    printf("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n");
    for (c = 0; c < ncfg; c++) {
        const config *x = &cfg[c];
        double med = x->ms[runs / 2], vs_scalar = 0, vs_one = 0;
        for (int o = 0; o < ncfg; o++) {
            const config *y = &cfg[o];
            if (y->mode != x->mode || y->width != x->width || y->tile != x->tile)
                continue;
            if (!strcmp(y->kernel, "scalar") && y->threads == x->threads)
                vs_scalar = y->ms[runs / 2] / med;
            if (!strcmp(y->kernel, x->kernel) && y->threads == 1)
                vs_one = y->ms[runs / 2] / med;
        }
        printf("| %dx%d | %d | %s | %d | %d | %.1f | %.1f | %.1f | %.3f | ", x->width, x->height,
               x->mode, x->kernel, x->threads, x->tile, med, x->ms[0], x->ms[runs - 1],
               x->samples / (med * 1e6));
        if (vs_scalar > 0) printf("%.2f | ", vs_scalar); else printf("- | ");
        if (vs_one > 0) printf("%.2f | ", vs_one); else printf("- | ");
        printf("%016llx |\n", (unsigned long long)x->hash);
        nb_renderer_destroy(x->r);
    }
    free(cfg);
    free(px);
    nb_volume_destroy(vol);
    return 0;
}
