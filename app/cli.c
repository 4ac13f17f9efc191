/* cli.c: `nimbus render`: options to a scene, a frame, an image file.
 *
 * Exit codes: 0 done; 2 a bad command line (nothing is rendered or
 * written); 1 a failure while loading, rendering or writing.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "report.h"

#define DEG (3.14159265358979323846 / 180.0)

static const char usage[] =
    "usage: nimbus render [options]\n"
    "\n"
    "Renders one frame of a volume and writes it as PNG or OpenEXR.\n"
    "\n"
    "Stage and medium (defaults are docs/spec.md's, by mode):\n"
    "  --mode K             stage 1..7: 1 thickness, 2 constant absorption, 3 mid-point\n"
    "                       sample, 4 absorption march, 5 single scattering, 6 + ambient,\n"
    "                       7 chromatic (default 5)\n"
    "  --steps N            view steps (default 64)\n"
    "  --light-steps M      light steps per view step (default 16)\n"
    "  --absorption A       sigma_a, one value or r,g,b (default 1 in modes 1-4, 0 in 5-7)\n"
    "  --scattering S       sigma_s, one value or r,g,b (default 4; 2,4,8 in mode 7)\n"
    "                       per-channel values need mode 7\n"
    "  --light-color C      light colour, one value or r,g,b (default 16)\n"
    "  --ambient C          ambient light, one value or r,g,b (default 2.4,3.2,4)\n"
    "  --background r,g,b   background colour (default 0.6,0.8,1)\n"
    "  --shadow-lod L       read shadow samples from mip level L, fractional levels\n"
    "                       blend (default 0: full resolution)\n"
    "  --composite RULE     course (the practice's look, default) or physical\n"
    "\n"
    "Camera and light:\n"
    "  --width W, --height H   image size in pixels (default 640 x 480)\n"
    "  --distance D         camera distance from the origin (default 2.5)\n"
    "  --pitch DEG          camera pitch in degrees (default 15)\n"
    "  --yaw DEG            camera yaw in degrees (default 90)\n"
    "  --fov DEG            vertical field of view in degrees (default 90)\n"
    "  --light-time T       light direction normalize(cos T, 1, sin T) (default 0)\n"
    "  --light-dir x,y,z    light direction, pointing toward the light (overrides\n"
    "                       --light-time)\n"
    "\n"
    "Data and execution:\n"
    "  --volume V           procedural (default, built in), a volume file (its format\n"
    "                       read from its first bytes: a detached NRRD header, .nhdr),\n"
    "                       or the name of one in nimbus's volumes/ (disney_cloud,\n"
    "                       disney_cloud_ao, bunny, cloud)\n"
    "  --kernel K           auto (default: the widest this CPU runs), avx512, avx2,\n"
    "                       scalar (portable float) or reference (double precision);\n"
    "                       $NIMBUS_KERNEL sets the default\n"
    "  --threads T          worker threads, 0 = the calling thread (default: one per core)\n"
    "  --tile S             tile edge in pixels (default 32)\n"
    "  -o, --output FILE    image to write, .png or .exr (default nimbus.png)\n"
    "  --trace FILE         write the frame's tile timeline (which worker rendered which\n"
    "                       tile, when) as Chrome trace-event JSON, for Perfetto or\n"
    "                       chrome://tracing\n"
    "  --cost-map FILE      write the samples taken per pixel as a heat map (.png/.exr)\n"
    "  -q, --quiet          print nothing on success\n"
    "  -h, --help           this text\n"
    "\n"
    "Exit status: 0 done, 1 a failure loading, rendering or writing, 2 a bad option.\n";

static int bad(const char *opt, const char *val, const char *want)
{
    fprintf(stderr, "nimbus: %s: '%s' is not %s\n", opt, val, want);
    return 2;
}

/* The kernels this build has, from the library's table. */
static int bad_kernel(const char *arg)
{
    char list[256] = "a kernel:";
    const char *sep = " ";
    for (const char *const *k = nb_kernel_names(); *k; k++, sep = ", ")
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", sep, *k);
    return bad("--kernel", arg, list);
}

static int parse_int(const char *opt, const char *s, long lo, long hi, int *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (!*s || *end || errno == ERANGE) {
        return bad(opt, s, "a whole number");
    }
    if (v < lo || v > hi) {
        fprintf(stderr, "nimbus: %s: %s is out of range (%ld..%ld)\n", opt, s, lo, hi);
        return 2;
    }
    *out = (int)v;
    return 0;
}

static int parse_real(const char *opt, const char *s, double lo, double hi, double *out)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (!*s || *end || !isfinite(v) || errno == ERANGE)
        return bad(opt, s, "a finite number");
    if (v < lo || v > hi) {
        fprintf(stderr, "nimbus: %s: %s is out of range (%g..%g)\n", opt, s, lo, hi);
        return 2;
    }
    *out = v;
    return 0;
}

/* One value (copied to all three) or exactly three separated by commas. */
static int parse_rgb(const char *opt, const char *s, double lo, double hi, double out[3],
                     int allow_one)
{
    char buf[256];
    if (strlen(s) >= sizeof buf)
        return bad(opt, s, "r,g,b");
    strcpy(buf, s);
    char *parts[4];
    int n = 0;
    for (char *p = buf;; p++) {
        if (n == 4)
            return bad(opt, s, allow_one ? "one number or r,g,b" : "x,y,z");
        parts[n++] = p;
        p = strchr(p, ',');
        if (!p)
            break;
        *p = '\0';
    }
    if (n != 3 && !(allow_one && n == 1))
        return bad(opt, s, allow_one ? "one number or r,g,b" : "three numbers x,y,z");
    for (int i = 0; i < n; i++)
        if (parse_real(opt, parts[i], lo, hi, &out[i]))
            return 2;
    if (n == 1)
        out[1] = out[2] = out[0];
    return 0;
}

enum {
    O_MODE = 256, O_STEPS, O_LSTEPS, O_ABS, O_SCAT, O_LCOL, O_AMB, O_BG, O_LOD, O_COMP, O_W, O_H,
    O_DIST, O_PITCH, O_YAW, O_FOV, O_LTIME, O_LDIR, O_VOL, O_KERNEL, O_THREADS, O_TILE,
    O_TRACE, O_COST
};

static const struct option options[] = {
    { "mode", required_argument, 0, O_MODE },
    { "steps", required_argument, 0, O_STEPS },
    { "light-steps", required_argument, 0, O_LSTEPS },
    { "absorption", required_argument, 0, O_ABS },
    { "scattering", required_argument, 0, O_SCAT },
    { "light-color", required_argument, 0, O_LCOL },
    { "ambient", required_argument, 0, O_AMB },
    { "background", required_argument, 0, O_BG },
    { "shadow-lod", required_argument, 0, O_LOD },
    { "composite", required_argument, 0, O_COMP },
    { "width", required_argument, 0, O_W },
    { "height", required_argument, 0, O_H },
    { "distance", required_argument, 0, O_DIST },
    { "pitch", required_argument, 0, O_PITCH },
    { "yaw", required_argument, 0, O_YAW },
    { "fov", required_argument, 0, O_FOV },
    { "light-time", required_argument, 0, O_LTIME },
    { "light-dir", required_argument, 0, O_LDIR },
    { "volume", required_argument, 0, O_VOL },
    { "kernel", required_argument, 0, O_KERNEL },
    { "threads", required_argument, 0, O_THREADS },
    { "tile", required_argument, 0, O_TILE },
    { "trace", required_argument, 0, O_TRACE },
    { "cost-map", required_argument, 0, O_COST },
    { "output", required_argument, 0, 'o' },
    { "quiet", no_argument, 0, 'q' },
    { "help", no_argument, 0, 'h' },
    { 0, 0, 0, 0 },
};

/* Values given on the command line, applied over the mode's defaults. */
typedef struct given {
    unsigned set; /* bit (option - O_MODE) */
    nb_scene v;
    double light_time;
} given;

#define SET(g, o) ((g)->set & (1u << ((o)-O_MODE)))

static int parse_one(int o, const char *arg, given *g, nb_cli *c)
{
    const double big = NB_SIGMA_MAX, huge = NB_VALUE_MAX;
    nb_scene *v = &g->v;
    g->set |= o >= O_MODE ? 1u << (o - O_MODE) : 0;
    switch (o) {
    case O_MODE: return parse_int("--mode", arg, NB_MODE_MIN, NB_MODE_MAX, &v->mode);
    case O_STEPS: return parse_int("--steps", arg, 1, NB_STEPS_MAX, &v->steps);
    case O_LSTEPS: return parse_int("--light-steps", arg, 1, NB_STEPS_MAX, &v->light_steps);
    case O_ABS: return parse_rgb("--absorption", arg, 0, big, v->absorption, 1);
    case O_SCAT: return parse_rgb("--scattering", arg, 0, big, v->scattering, 1);
    case O_LCOL: return parse_rgb("--light-color", arg, 0, huge, v->light_color, 1);
    case O_AMB: return parse_rgb("--ambient", arg, 0, huge, v->ambient, 1);
    case O_BG: return parse_rgb("--background", arg, 0, huge, v->background, 1);
    case O_LOD: return parse_real("--shadow-lod", arg, 0, NB_LOD_MAX, &v->shadow_lod);
    case O_COMP:
        if (!strcmp(arg, "course"))
            v->composite = NB_COMPOSITE_COURSE;
        else if (!strcmp(arg, "physical"))
            v->composite = NB_COMPOSITE_PHYSICAL;
        else
            return bad("--composite", arg, "course or physical");
        return 0;
    case O_W: return parse_int("--width", arg, 1, NB_SIZE_MAX, &v->width);
    case O_H: return parse_int("--height", arg, 1, NB_SIZE_MAX, &v->height);
    case O_DIST: return parse_real("--distance", arg, 0, NB_DISTANCE_MAX, &v->distance);
    case O_PITCH: return parse_real("--pitch", arg, -NB_ANGLE_MAX, NB_ANGLE_MAX, &v->pitch);
    case O_YAW: return parse_real("--yaw", arg, -NB_ANGLE_MAX, NB_ANGLE_MAX, &v->yaw);
    case O_FOV:
        if (parse_real("--fov", arg, 0, 180, &v->fov))
            return 2;
        if (v->fov <= 0 || v->fov >= 180)
            return bad("--fov", arg, "an angle between 0 and 180 degrees");
        return 0;
    case O_LTIME: return parse_real("--light-time", arg, -1e9, 1e9, &g->light_time);
    case O_LDIR:
        if (parse_rgb("--light-dir", arg, -huge, huge, v->light_dir, 0))
            return 2;
        if (v->light_dir[0] == 0 && v->light_dir[1] == 0 && v->light_dir[2] == 0)
            return bad("--light-dir", arg, "a non-zero direction");
        return 0;
    case O_VOL:
        if (!*arg)
            return bad("--volume", arg, "a volume name or file");
        c->volume = arg;
        return 0;
    case O_KERNEL:
        for (const char *const *k = nb_kernel_names(); *k; k++)
            if (!strcmp(arg, *k)) {
                c->kernel = arg;
                return 0;
            }
        return bad_kernel(arg);
    case O_THREADS: return parse_int("--threads", arg, 0, NB_THREADS_MAX, &c->threads);
    case O_TILE: return parse_int("--tile", arg, 1, NB_TILE_MAX, &c->tile);
    case 'o':
        if (nb_image_format_of(arg) == NB_IMAGE_NONE)
            return bad("--output", arg, "a file name ending in .png or .exr");
        c->output = arg;
        return 0;
    case O_TRACE:
        if (!*arg)
            return bad("--trace", arg, "a file name");
        c->trace = arg;
        return 0;
    case O_COST:
        if (nb_image_format_of(arg) == NB_IMAGE_NONE)
            return bad("--cost-map", arg, "a file name ending in .png or .exr");
        c->cost_map = arg;
        return 0;
    case 'q': c->quiet = 1; return 0;
    }
    return 2;
}

int nb_cli_parse(int argc, char **argv, nb_cli *c)
{
    memset(c, 0, sizeof *c);
    c->threads = -1;
    c->volume = "procedural";
    c->output = "nimbus.png";
    given g = { 0 };
    optind = 1;
    opterr = 0;
    int o;
    while ((o = getopt_long(argc, argv, ":o:qh", options, NULL)) != -1) {
        if (o == 'h') {
            fputs(usage, stdout);
            return -1;
        }
        if (o == '?') {
            fprintf(stderr, "nimbus: unknown option '%s' (see nimbus render --help)\n",
                    argv[optind - 1]);
            return 2;
        }
        if (o == ':') {
            fprintf(stderr, "nimbus: option '%s' needs a value\n", argv[optind - 1]);
            return 2;
        }
        int rc = parse_one(o, optarg, &g, c);
        if (rc)
            return rc;
    }
    if (optind < argc) {
        fprintf(stderr, "nimbus: unexpected argument '%s' (see nimbus render --help)\n",
                argv[optind]);
        return 2;
    }
    nb_scene *s = &c->scene;
    nb_scene_defaults(s, SET(&g, O_MODE) ? g.v.mode : 5);
    if (SET(&g, O_STEPS)) s->steps = g.v.steps;
    if (SET(&g, O_LSTEPS)) s->light_steps = g.v.light_steps;
    if (SET(&g, O_ABS)) memcpy(s->absorption, g.v.absorption, sizeof s->absorption);
    if (SET(&g, O_SCAT)) memcpy(s->scattering, g.v.scattering, sizeof s->scattering);
    if (SET(&g, O_LCOL)) memcpy(s->light_color, g.v.light_color, sizeof s->light_color);
    if (SET(&g, O_AMB)) memcpy(s->ambient, g.v.ambient, sizeof s->ambient);
    if (SET(&g, O_BG)) memcpy(s->background, g.v.background, sizeof s->background);
    if (SET(&g, O_LOD)) s->shadow_lod = g.v.shadow_lod;
    if (SET(&g, O_COMP)) s->composite = g.v.composite;
    if (SET(&g, O_W)) s->width = g.v.width;
    if (SET(&g, O_H)) s->height = g.v.height;
    if (SET(&g, O_DIST)) s->distance = g.v.distance;
    if (SET(&g, O_PITCH)) s->pitch = g.v.pitch * DEG;
    if (SET(&g, O_YAW)) s->yaw = g.v.yaw * DEG;
    if (SET(&g, O_FOV)) s->fov = g.v.fov * DEG;
    if (SET(&g, O_LTIME)) nb_light_dir_at(g.light_time, s->light_dir);
    if (SET(&g, O_LDIR)) memcpy(s->light_dir, g.v.light_dir, sizeof s->light_dir);
    /* Per-channel media need mode 7: say so before anything is loaded. */
    nb_err err;
    if (nb_scene_validate(s, &err) != NB_OK) {
        fprintf(stderr, "nimbus: %s\n", err.msg);
        return 2;
    }
    return 0;
}

int nb_cli_usage_error(const char *program, const char *usage_text)
{
    fprintf(stderr, "%s: bad option or value\n%s", program, usage_text);
    return 2;
}

int nb_cli_int_list(const char *s, int *out, int max)
{
    int n = 0;
    while (*s) {
        char *end;
        errno = 0;
        long a = strtol(s, &end, 10), b = a;
        if (end == s || a < 0 || errno)
            return -1;
        if (*end == '-') {
            const char *from = end + 1;
            b = strtol(from, &end, 10);
            if (end == from || b < a || errno)
                return -1;
        }
        if (*end && *end != ',')
            return -1;
        for (long v = a; v <= b; v++) {
            if (n == max || v > INT_MAX)
                return -1;
            out[n++] = (int)v;
        }
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}

int nb_cli_real_list(const char *s, double *out, int max)
{
    int n = 0;
    while (*s) {
        char *end;
        double v = strtod(s, &end);
        if (end == s || !(v >= 0) || !isfinite(v) || (*end && *end != ',') || n == max)
            return -1;
        out[n++] = v;
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}

int nb_cli_size_list(const char *s, int (*out)[2], int max)
{
    int n = 0;
    while (*s) {
        char *end;
        long w = strtol(s, &end, 10), h = 0;
        if (end == s || *end != 'x')
            return -1;
        const char *hs = end + 1;
        h = strtol(hs, &end, 10);
        if (end == hs || (*end && *end != ',') || n == max || w < 1 || h < 1 ||
            w > NB_SIZE_MAX || h > NB_SIZE_MAX)
            return -1;
        out[n][0] = (int)w, out[n][1] = (int)h;
        n++;
        s = *end ? end + 1 : end;
    }
    return n > 0 ? n : -1;
}

/* procedural, a volume file (a path, or a name with an extension), or a
 * header's name in volumes/. */
int nb_cli_load_volume(const char *spec, nb_volume **out)
{
    nb_err err;
    nb_status s;
    if (!strcmp(spec, "procedural")) {
        s = nb_volume_procedural(out, &err);
    } else if (strchr(spec, '/') || strchr(spec, '.')) {
        s = nb_volume_open(spec, out, &err);
    } else {
        char path[4096];
        snprintf(path, sizeof path, "%s/%s.nhdr", NB_VOLUMES_DIR, spec);
        s = nb_volume_open(path, out, &err);
        if (s == NB_ERR_IO)
            snprintf(err.msg, sizeof err.msg, "no volume '%s': not a file, and no %s/%s.nhdr",
                     spec, NB_VOLUMES_DIR, spec);
    }
    if (s != NB_OK) {
        fprintf(stderr, "nimbus: %s\n", err.msg);
        return 1;
    }
    return 0;
}

int nb_cli_render(int argc, char **argv)
{
    nb_cli c;
    int rc = nb_cli_parse(argc, argv, &c);
    if (rc)
        return rc < 0 ? 0 : rc;
    nb_volume *vol = NULL;
    nb_renderer *r = NULL;
    float *rgba = NULL;
    nb_render_extras ex = { 0 };
    nb_err err;
    if ((rc = nb_cli_load_volume(c.volume, &vol)))
        goto done;
    c.scene.volume = vol;
    nb_renderer_desc rd = { .threads = c.threads, .tile = c.tile, .kernel = c.kernel };
    nb_status st = nb_renderer_create(&rd, &r, &err);
    if (st != NB_OK) {
        fprintf(stderr, "nimbus: %s\n", err.msg);
        rc = st == NB_ERR_ARG ? 2 : 1; /* e.g. a kernel this CPU cannot run */
        goto done;
    }
    rc = 1;
    rgba = malloc((size_t)c.scene.width * c.scene.height * 4 * sizeof *rgba);
    if (!rgba) {
        fprintf(stderr, "nimbus: out of memory for a %d x %d image\n", c.scene.width,
                c.scene.height);
        goto done;
    }
    int ntiles = nb_render_tiles(r, &c.scene);
    if (c.trace && !(ex.trace = malloc((size_t)ntiles * sizeof *ex.trace)))
        goto nomem;
    if (c.cost_map &&
        !(ex.cost = malloc((size_t)c.scene.width * c.scene.height * sizeof *ex.cost)))
        goto nomem;
    nb_progress bar;
    nb_progress_start(&bar, "rendering", !c.quiet);
    ex.progress = nb_progress_update;
    ex.progress_user = &bar;
    nb_status rs = nb_render_ex(r, &c.scene, rgba, &ex, &err);
    nb_frame_stats fs;
    nb_renderer_stats(r, &fs);
    nb_progress_end(&bar);
    if (rs != NB_OK) {
        fprintf(stderr, "nimbus: %s\n", err.msg);
        goto done;
    }
    if (nb_image_write(c.output, c.scene.width, c.scene.height, rgba, &err) != NB_OK) {
        fprintf(stderr, "nimbus: %s\n", err.msg);
        goto done;
    }
    if (c.trace) {
        char title[128];
        snprintf(title, sizeof title, "mode %d %dx%d N=%d M=%d kernel %s", c.scene.mode,
                 c.scene.width, c.scene.height, c.scene.steps, c.scene.light_steps,
                 nb_renderer_kernel_name(r));
        int nw = nb_renderer_threads(r);
        if (nb_report_trace(c.trace, ex.trace, ntiles, nw > 0 ? nw : 1, title) != 0) {
            fprintf(stderr, "nimbus: %s: cannot write the trace\n", c.trace);
            goto done;
        }
    }
    if (c.cost_map) {
        size_t n = (size_t)c.scene.width * c.scene.height;
        float *v = malloc(n * sizeof *v);
        uint32_t top = 0;
        for (size_t i = 0; v && i < n; i++) {
            v[i] = (float)ex.cost[i];
            top = ex.cost[i] > top ? ex.cost[i] : top;
        }
        if (!v)
            snprintf(err.msg, sizeof err.msg, "out of memory for the cost map");
        int bad_map = !v || nb_report_heatmap(c.cost_map, v, c.scene.width, c.scene.height, top, &err);
        free(v);
        if (bad_map) {
            fprintf(stderr, "nimbus: %s\n", err.msg);
            goto done;
        }
        if (!c.quiet)
            printf("cost map: 0 .. %u samples per pixel -> %s\n", top, c.cost_map);
    }
    if (!c.quiet)
        printf("mode %d  %dx%d  N=%d M=%d  kernel %s  threads %d  tile %d  %.1f ms  -> %s\n",
               c.scene.mode, c.scene.width, c.scene.height, c.scene.steps, c.scene.light_steps,
               nb_renderer_kernel_name(r), nb_renderer_threads(r), c.tile ? c.tile : NB_TILE_DEFAULT,
               fs.ms, c.output);
    rc = 0;
    goto done;
nomem:
    fprintf(stderr, "nimbus: out of memory\n");
done:
    free(ex.trace);
    free(ex.cost);
    free(rgba);
    nb_renderer_destroy(r);
    nb_volume_destroy(vol);
    return rc;
}
