/* options.c: `nimbus render`'s options, which nimbus view, nimbus-frames,
 * nimbus-sweep and nimbus-mpi take too: parsed into a scene (or a sequence
 * of them), the volume named and loaded (numbers and lists: numbers.c).
 *
 * No state of its own: who speaks in messages is the caller's nb_cli_voice.
 * A bad option is 2 after a one-line message; nothing is loaded before
 * every option and every frame's scene is checked.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "report.h"

#define DEG         (NB_PI / 180.0)
#define IMAGE_TYPES ".png, .exr, .tif, .hdr, .jpg, ..."

static const char usage[] =
    "usage: nimbus render [options]\n"
    "\n"
    "Renders a frame of a volume, or a sequence of frames, and writes each as an image.\n"
    "\n"
    "Every numeric option of the scene below also takes a range START:STOP:COUNT: COUNT\n"
    "frames with the value START + i (STOP - START) / COUNT in frame i, e.g. --yaw\n"
    "0:360:36 for a turntable (STOP is where a next frame would be); a whole-number\n"
    "option runs from START to STOP, both rendered, each value rounded: --mode 1:7:7\n"
    "renders each stage once, --steps 16:256:4 gives 16, 96, 176, 256.  Ranges of one\n"
    "run share COUNT, and -o then needs one %d for the frame number (-o frame_%04d.png).\n"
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
    "  --spp K              passes per pixel, averaged: 1 (default) samples the midpoints\n"
    "                       of the steps; K > 1 samples elsewhere in every view and light\n"
    "                       step each pass (a stratified sequence), and converges\n"
    "  --light PATH         stages 5-7, how the light's optical depth is found: march\n"
    "                       (default: M samples toward the light at every view sample,\n"
    "                       the practice's) or volume (the same light rays from the\n"
    "                       grid's texel centres, baked once, read trilinearly: two\n"
    "                       fetches a step instead of 1 + M) or deep (a deep shadow\n"
    "                       map: one ray per light-aligned texel column, a sample a\n"
    "                       texel: the converged light, whatever M)\n"
    "  --ambient-occlusion A  stages 6-7: the ambient light times an occlusion grid: a\n"
    "                       volume as for --volume (disney_cloud_ao: values / 255, over\n"
    "                       its own box), or compute (nimbus's: the mean transmittance\n"
    "                       toward 32 directions at the grid's texel centres; default\n"
    "                       none, the practice's stage 6)\n"
    "  --min-transmittance T  stop a view ray once its transmittance is below T (default\n"
    "                       0: never); adds at most T times what the rest of the ray\n"
    "                       could still add (docs/conventions.md)\n"
    "\n"
    "Camera and light:\n"
    "  --width W, --height H   image size in pixels (default 640 x 480)\n"
    "  --distance D         camera distance from the point it orbits (default 2.5 times\n"
    "                       the volume's scale: 2.5 for the practice's volumes; the\n"
    "                       scale is the least power of two K with the box's half\n"
    "                       diagonal at most 2.45 K)\n"
    "  --look-at x,y,z      the point the camera orbits and faces (default: the\n"
    "                       volume's box centre)\n"
    "  --pitch DEG          camera pitch in degrees (default 15)\n"
    "  --yaw DEG            camera yaw in degrees (default 90)\n"
    "  --fov DEG            vertical field of view in degrees (default 90)\n"
    "  --light-time T       light direction normalize(cos T, 1, sin T) (default 0)\n"
    "  --light-dir x,y,z    light direction, pointing toward the light (overrides\n"
    "                       --light-time)\n"
    "\n"
    "Data and execution:\n"
    "  --volume V           procedural (default, built in), a volume file (its format\n"
    "                       read from its first bytes: a detached NRRD header, .nhdr,\n"
    "                       or an OpenVDB file, .vdb), or the name of one in nimbus's\n"
    "                       volumes/ (disney_cloud, disney_cloud_ao, bunny, cloud)\n"
    "  --grid NAME          a VDB's grid (default density, else its only float grid);\n"
    "                       NAME#K the K-th of several grids of one name\n"
    "  --density-scale S    the volume's densities times S (default 1 / its scale, 1\n"
    "                       for the practice's volumes; densities are per world unit,\n"
    "                       as sigma_a and sigma_s multiply them)\n"
    "  --downsample K       the volume as the mean of K^3 voxels, over the same box\n"
    "                       (default 1)\n"
    "  --max-memory GIB     refuse a VDB grid that needs more (with the reader's tree\n"
    "                       and the --light path's grid), naming the downsample\n"
    "                       that fits (default: half the machine's memory)\n"
    "  --negative zero|refuse  a VDB's values below 0: read as 0, counted and said\n"
    "                       (default), or refused\n"
    "  --level-set fog|refuse  a VDB level set: read as a fog volume (1 inside, to 0\n"
    "                       across its narrow band), or refused (default)\n"
    "  --storage dense|bricks  level 0 dense (default: where it fits --max-memory;\n"
    "                       past it a VDB is kept as bricks), or as its occupied\n"
    "                       bricks of 16^3 texels: the same images, memory as the data\n"
    "  --kernel K           auto (default: the widest this CPU runs), avx512, avx2,\n"
    "                       scalar (portable float) or reference (double precision);\n"
    "                       $NIMBUS_KERNEL sets the default\n"
    "  --threads T          worker threads, 0 = the calling thread (default: one per core)\n"
    "  --tile S             tile edge in pixels (default 32)\n"
    "  -o, --output FILE    image to write: .png (8-bit RGB) or .exr (float RGBA); through\n"
    "                       OpenImageIO .tif, .tiff, .hdr (float), .jpg, .jpeg, .bmp, .tga,\n"
    "                       .ppm, .webp (8-bit) (default nimbus.png)\n"
    "  --trace FILE         write the frame's tile timeline (which worker rendered which\n"
    "                       tile, when) as Chrome trace-event JSON, for Perfetto or\n"
    "                       chrome://tracing\n"
    "  --cost-map FILE      write the samples taken per pixel as a heat map (.png/.exr)\n"
    "  --timings            print where the run's time went (volume, renderer, frames,\n"
    "                       images) on stderr\n"
    "  --max-seconds S      refuse a render estimated to take longer than S seconds, and\n"
    "                       stop one that runs longer (exit 1, nothing written; default\n"
    "                       0: no limit); a render estimated at over a minute says so\n"
    "                       before it starts\n"
    "  -q, --quiet          print nothing on success\n"
    "  -h, --help           this text\n"
    "\n"
    "Exit status: 0 done, 1 a failure loading, rendering or writing, 2 a bad option.\n";

static const nb_cli_voice nimbus_voice = { .prog = "nimbus", .help = "nimbus render --help" };

void nb_cli_say(const nb_cli_voice *v, const char *fmt, ...)
{
    if (v->mute)
        return;
    va_list ap;
    va_start(ap, fmt);
    if (v->said && v->said_size) {
        vsnprintf(v->said, v->said_size, fmt, ap);
        va_end(ap);
        const size_t n = strlen(v->said);
        if (n && v->said[n - 1] == '\n')
            v->said[n - 1] = '\0';
        return;
    }
    /* one write for the line: ranks of nimbus-mpi share a stderr, and a
     * prefix written apart from its message was seen between another
     * rank's */
    char line[sizeof(nb_err) + 256];
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    fprintf(stderr, "%s: %s", v->prog, line);
}

static int bad(const nb_cli_voice *v, const char *opt, const char *val, const char *want)
{
    nb_cli_say(v, "%s: '%s' is not %s\n", opt, val, want);
    return 2;
}

/* The kernels this build has, from the library's table. */
static int bad_kernel(const nb_cli_voice *v, const char *arg)
{
    char list[256] = "a kernel:";
    const char *sep = " ";
    for (const char *const *k = nb_kernel_names(); *k; k++, sep = ", ")
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", sep, *k);
    return bad(v, "--kernel", arg, list);
}

/* A number of option opt in [lo, hi]: a whole one or a finite real, as
 * nb_cli_number reads them. */
static int parse_in(const nb_cli_voice *v, const char *opt, const char *s, double lo, double hi,
                    int whole, double *out)
{
    double x = 0;
    const char *end = nb_cli_number(s, whole, &x);
    if (end == s || *end)
        return bad(v, opt, s, whole ? "a whole number" : "a finite number");
    if (x < lo || x > hi) {
        if (whole)
            nb_cli_say(v, "%s: %s is out of range (%ld..%ld)\n", opt, s, (long)lo, (long)hi);
        else
            nb_cli_say(v, "%s: %s is out of range (%g..%g)\n", opt, s, lo, hi);
        return 2;
    }
    *out = x;
    return 0;
}

static int parse_int(const nb_cli_voice *v, const char *opt, const char *s, long lo, long hi,
                     int *out)
{
    double x;
    const int rc = parse_in(v, opt, s, (double)lo, (double)hi, 1, &x);
    if (!rc)
        *out = (int)x;
    return rc;
}

static int parse_real(const nb_cli_voice *v, const char *opt, const char *s, double lo, double hi,
                      double *out)
{
    return parse_in(v, opt, s, lo, hi, 0, out);
}

/* One value (copied to all three) or exactly three separated by commas. */
static int parse_rgb(const nb_cli_voice *v, const char *opt, const char *s, double lo, double hi,
                     double out[3], int allow_one)
{
    char buf[256];
    if (strlen(s) >= sizeof buf)
        return bad(v, opt, s, "r,g,b");
    strcpy(buf, s);
    char *parts[4];
    int n = 0;
    for (char *p = buf;; p++) {
        if (n == 4)
            return bad(v, opt, s, allow_one ? "one number or r,g,b" : "x,y,z");
        parts[n++] = p;
        p = strchr(p, ',');
        if (!p)
            break;
        *p = '\0';
    }
    if (n != 3 && !(allow_one && n == 1))
        return bad(v, opt, s, allow_one ? "one number or r,g,b" : "three numbers x,y,z");
    for (int i = 0; i < n; i++)
        if (parse_real(v, opt, parts[i], lo, hi, &out[i]))
            return 2;
    if (n == 1)
        out[1] = out[2] = out[0];
    return 0;
}

enum {
    /* clang-format off */
    O_MODE = 256, O_STEPS, O_LSTEPS, O_ABS, O_SCAT, O_LCOL, O_AMB, O_BG, O_LOD, O_COMP, O_W, O_H,
    O_DIST, O_PITCH, O_YAW, O_FOV, O_LTIME, O_LDIR, O_LOOK, O_VOL, O_KERNEL, O_THREADS, O_TILE,
    O_TRACE, O_COST, O_TIMINGS, O_SPP, O_LIGHT, O_MINT, O_AO, O_MAXS, O_GRID, O_DSCALE,
    O_DOWN, O_MAXMEM, O_NEG, O_LSET, O_STORAGE
    /* clang-format on */
};
_Static_assert(O_AO - O_MODE < 32, "an option's bit in nb_cli_given.set");
_Static_assert(O_MAXMEM - O_GRID == NB_CLI_MAX_MEMORY && O_NEG - O_GRID == NB_CLI_NEGATIVE &&
                   O_LSET - O_GRID == NB_CLI_LEVEL_SET && O_STORAGE - O_GRID == NB_CLI_STORAGE,
               "the volume options in nb_cli_volume_option's order");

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
    { "look-at", required_argument, 0, O_LOOK },
    { "volume", required_argument, 0, O_VOL },
    { "kernel", required_argument, 0, O_KERNEL },
    { "threads", required_argument, 0, O_THREADS },
    { "tile", required_argument, 0, O_TILE },
    { "trace", required_argument, 0, O_TRACE },
    { "cost-map", required_argument, 0, O_COST },
    { "timings", no_argument, 0, O_TIMINGS },
    { "max-seconds", required_argument, 0, O_MAXS },
    NB_CLI_VOLUME_OPTIONS(O_GRID),
    { "spp", required_argument, 0, O_SPP },
    { "light", required_argument, 0, O_LIGHT },
    { "min-transmittance", required_argument, 0, O_MINT },
    { "ambient-occlusion", required_argument, 0, O_AO },
    { "output", required_argument, 0, 'o' },
    { "quiet", no_argument, 0, 'q' },
    { "help", no_argument, 0, 'h' },
    { 0, 0, 0, 0 },
};

/* The scene's numeric options: each takes one value in [lo, hi] (kind 'i'
 * a whole number, 'r' a real, '3' a real or r,g,b), or a range
 * START:STOP:COUNT for a sequence of frames (the one-value form). */
static const struct numeric {
    int opt;
    const char *name;
    double lo, hi;
    char kind;
} numerics[] = {
    { O_MODE, "--mode", NB_MODE_MIN, NB_MODE_MAX, 'i' },
    { O_STEPS, "--steps", 1, NB_STEPS_MAX, 'i' },
    { O_LSTEPS, "--light-steps", 1, NB_STEPS_MAX, 'i' },
    { O_ABS, "--absorption", 0, NB_SIGMA_MAX, '3' },
    { O_SCAT, "--scattering", 0, NB_SIGMA_MAX, '3' },
    { O_LCOL, "--light-color", 0, NB_VALUE_MAX, '3' },
    { O_AMB, "--ambient", 0, NB_VALUE_MAX, '3' },
    { O_BG, "--background", 0, NB_VALUE_MAX, '3' },
    { O_LOD, "--shadow-lod", 0, NB_LOD_MAX, 'r' },
    { O_W, "--width", 1, NB_SIZE_MAX, 'i' },
    { O_H, "--height", 1, NB_SIZE_MAX, 'i' },
    { O_DIST, "--distance", 0, NB_DISTANCE_MAX, 'r' },
    { O_PITCH, "--pitch", -NB_ANGLE_MAX, NB_ANGLE_MAX, 'r' },
    { O_YAW, "--yaw", -NB_ANGLE_MAX, NB_ANGLE_MAX, 'r' },
    { O_FOV, "--fov", 0, 180, 'r' },
    { O_LTIME, "--light-time", -1e9, 1e9, 'r' },
    { O_SPP, "--spp", 1, NB_SPP_MAX, 'i' },
    { O_MINT, "--min-transmittance", 0, 1, 'r' },
};

static const struct numeric *numeric_of(int o)
{
    for (size_t i = 0; i < sizeof numerics / sizeof numerics[0]; i++)
        if (numerics[i].opt == o)
            return &numerics[i];
    return NULL;
}

#define SET(g, o) ((g)->set & (1u << ((o)-O_MODE)))

/* Option o's value x into the given values (degrees stay degrees here). */
static void set_number(nb_cli_given *g, int o, double x)
{
    nb_scene *v = &g->v;
    int i = (int)lround(x);
    switch (o) {
    case O_MODE: v->mode = i; break;
    case O_STEPS: v->steps = i; break;
    case O_LSTEPS: v->light_steps = i; break;
    case O_ABS: v->absorption[0] = v->absorption[1] = v->absorption[2] = x; break;
    case O_SCAT: v->scattering[0] = v->scattering[1] = v->scattering[2] = x; break;
    case O_LCOL: v->light_color[0] = v->light_color[1] = v->light_color[2] = x; break;
    case O_AMB: v->ambient[0] = v->ambient[1] = v->ambient[2] = x; break;
    case O_BG: v->background[0] = v->background[1] = v->background[2] = x; break;
    case O_LOD: v->shadow_lod = x; break;
    case O_W: v->width = i; break;
    case O_H: v->height = i; break;
    case O_DIST: v->distance = x; break;
    case O_PITCH: v->pitch = x; break;
    case O_YAW: v->yaw = x; break;
    case O_FOV: v->fov = x; break;
    case O_LTIME: g->light_time = x; break;
    case O_SPP: v->spp = i; break;
    case O_MINT: v->min_transmittance = x; break;
    }
}

/* One number of option n: whole where n wants it, within its range. */
static int parse_number(const nb_cli_voice *v, const struct numeric *n, const char *s, double *x)
{
    if (n->kind != 'i')
        return parse_real(v, n->name, s, n->lo, n->hi, x);
    int k = 0;
    int rc = parse_int(v, n->name, s, (long)n->lo, (long)n->hi, &k);
    *x = k;
    return rc;
}

/* START:STOP:COUNT: both ends valid values, COUNT frames of them. */
static int parse_range(const struct numeric *n, const char *arg, nb_cli *c)
{
    char buf[256];
    snprintf(buf, sizeof buf, "%s", arg);
    char *a = buf, *b = strchr(a, ':'), *k = b ? strchr(b + 1, ':') : NULL;
    if (!b || !k || strchr(k + 1, ':'))
        return bad(&c->voice, n->name, arg, "a value or a range START:STOP:COUNT");
    *b++ = '\0', *k++ = '\0';
    double start, stop;
    int count;
    if (parse_number(&c->voice, n, a, &start) || parse_number(&c->voice, n, b, &stop) ||
        parse_int(&c->voice, n->name, k, 1, NB_CLI_FRAMES_MAX, &count))
        return 2;
    for (int i = 0; i < c->nranges; i++) /* a second range of one option replaces the first */
        if (c->ranges[i].opt == n->opt)
            c->ranges[i] = c->ranges[--c->nranges];
    if (c->nranges && count != c->frames) {
        nb_cli_say(&c->voice, "%s: %d frames, but another range has %d\n", n->name, count,
                   c->frames);
        return 2;
    }
    if (c->nranges == NB_CLI_RANGES_MAX)
        return bad(&c->voice, n->name, arg, "one range too many");
    c->ranges[c->nranges++] = (nb_cli_range){ n->opt, start, stop, n->kind == 'i' };
    c->frames = count;
    return 0;
}

static int parse_scene_number(const struct numeric *n, const char *arg, nb_cli *c)
{
    nb_cli_given *g = &c->given;
    if (strchr(arg, ':'))
        return parse_range(n, arg, c);
    for (int i = 0; i < c->nranges; i++) /* the last value given wins, as for any option */
        if (c->ranges[i].opt == n->opt)
            c->ranges[i] = c->ranges[--c->nranges];
    if (!c->nranges)
        c->frames = 0;
    if (n->kind == '3') {
        double rgb[3];
        if (parse_rgb(&c->voice, n->name, arg, n->lo, n->hi, rgb, 1))
            return 2;
        set_number(g, n->opt, rgb[0]);
        double *dst = n->opt == O_ABS    ? g->v.absorption
                      : n->opt == O_SCAT ? g->v.scattering
                      : n->opt == O_LCOL ? g->v.light_color
                      : n->opt == O_AMB  ? g->v.ambient
                                         : g->v.background;
        memcpy(dst, rgb, sizeof rgb);
        return 0;
    }
    double x;
    if (parse_number(&c->voice, n, arg, &x))
        return 2;
    set_number(g, n->opt, x);
    return 0;
}

/* A value that is not empty, into *out. */
static int text(const nb_cli_voice *v, const char *opt, const char *arg, const char *want,
                const char **out)
{
    if (!*arg)
        return bad(v, opt, arg, want);
    *out = arg;
    return 0;
}

/* A file name whose extension names an image type. */
static int image_path(const nb_cli_voice *v, const char *opt, const char *arg, const char **out)
{
    if (nb_image_format_of(arg) == NB_IMAGE_NONE)
        return bad(v, opt, arg, "a file name ending in an image type (" IMAGE_TYPES ")");
    *out = arg;
    return 0;
}

static int parse_one(int o, const char *arg, nb_cli *c)
{
    nb_cli_given *g = &c->given;
    g->set |= o >= O_MODE && o <= O_AO ? 1u << (o - O_MODE) : 0; /* the scene's options */
    const struct numeric *n = numeric_of(o);
    if (n)
        return parse_scene_number(n, arg, c);
    switch (o) {
    case O_COMP:
        if (!strcmp(arg, "course"))
            g->v.composite = NB_COMPOSITE_COURSE;
        else if (!strcmp(arg, "physical"))
            g->v.composite = NB_COMPOSITE_PHYSICAL;
        else
            return bad(&c->voice, "--composite", arg, "course or physical");
        return 0;
    case O_LIGHT:
        if (nb_cli_light_list(arg, &g->v.light, 1) != 1)
            return bad(&c->voice, "--light", arg, "march, volume or deep");
        return 0;
    case O_AO:
        if (text(&c->voice, "--ambient-occlusion", arg, "compute, or a volume name or file",
                 &c->ao))
            return 2;
        g->v.ambient_occlusion = !strcmp(arg, "compute") ? NB_AO_COMPUTE : NB_AO_GRID;
        return 0;
    case O_LDIR:
        if (parse_rgb(&c->voice, "--light-dir", arg, -NB_VALUE_MAX, NB_VALUE_MAX, g->v.light_dir,
                      0))
            return 2;
        if (g->v.light_dir[0] == 0 && g->v.light_dir[1] == 0 && g->v.light_dir[2] == 0)
            return bad(&c->voice, "--light-dir", arg, "a non-zero direction");
        return 0;
    case O_LOOK:
        return parse_rgb(&c->voice, "--look-at", arg, -NB_BOX_MAX, NB_BOX_MAX, g->v.target, 0);
    case O_VOL: return text(&c->voice, "--volume", arg, "a volume name or file", &c->volume);
    case O_KERNEL:
        for (const char *const *k = nb_kernel_names(); *k; k++)
            if (!strcmp(arg, *k)) {
                c->kernel = arg;
                return 0;
            }
        return bad_kernel(&c->voice, arg);
    case O_THREADS: return parse_int(&c->voice, "--threads", arg, 0, NB_THREADS_MAX, &c->threads);
    case O_TILE: return parse_int(&c->voice, "--tile", arg, 1, NB_TILE_MAX, &c->tile);
    case 'o': return image_path(&c->voice, "--output", arg, &c->output);
    case O_TRACE: return text(&c->voice, "--trace", arg, "a file name", &c->trace);
    case O_COST: return image_path(&c->voice, "--cost-map", arg, &c->cost_map);
    case O_TIMINGS: c->timings = 1; return 0;
    case O_MAXS: return parse_real(&c->voice, "--max-seconds", arg, 0, 1e9, &c->max_seconds);
    case O_GRID:
    case O_DSCALE:
    case O_DOWN:
    case O_MAXMEM:
    case O_NEG:
    case O_LSET:
    case O_STORAGE: return nb_cli_volume_option(&c->voice, o - O_GRID, arg, &c->open);
    case 'q': c->quiet = 1; return 0;
    }
    return 2;
}

int nb_cli_volume_option(const nb_cli_voice *v, int which, const char *arg, nb_volume_request *rq)
{
    switch (which) {
    case NB_CLI_GRID: return text(v, "--grid", arg, "a grid's name", &rq->grid);
    case NB_CLI_DENSITY_SCALE:
        return parse_real(v, "--density-scale", arg, 1e-30, 1e30, &rq->density_scale);
    case NB_CLI_DOWNSAMPLE:
        return parse_int(v, "--downsample", arg, 1, NB_DOWNSAMPLE_MAX, &rq->downsample);
    case NB_CLI_NEGATIVE:
        if (strcmp(arg, "zero") && strcmp(arg, "refuse"))
            return bad(v, "--negative", arg, "zero or refuse");
        rq->refuse_negative = !strcmp(arg, "refuse");
        return 0;
    case NB_CLI_LEVEL_SET:
        if (strcmp(arg, "fog") && strcmp(arg, "refuse"))
            return bad(v, "--level-set", arg, "fog or refuse");
        rq->level_set_fog = !strcmp(arg, "fog");
        return 0;
    case NB_CLI_STORAGE:
        if (strcmp(arg, "dense") && strcmp(arg, "bricks"))
            return bad(v, "--storage", arg, "dense or bricks");
        rq->bricks = !strcmp(arg, "bricks");
        return 0;
    }
    double gib = 0;
    int rc = parse_real(v, "--max-memory", arg, 1e-6, 1e6, &gib);
    rq->max_bytes = gib * 1024.0 * 1024.0 * 1024.0;
    return rc;
}

/* The given values g over the defaults of their mode (5 if not given). */
static void apply_given(const nb_cli *c, const nb_cli_given *gp, nb_scene *s)
{
    const nb_cli_given g = *gp;
    nb_scene_defaults(s, SET(&g, O_MODE) ? g.v.mode : 5);
    /* clang-format off */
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
    if (c->framed) memcpy(s->target, c->framing.target, sizeof s->target);
    if (c->framed) s->distance = c->framing.distance;
    if (SET(&g, O_LOOK)) memcpy(s->target, g.v.target, sizeof s->target);
    if (SET(&g, O_DIST)) s->distance = g.v.distance;
    if (SET(&g, O_PITCH)) s->pitch = g.v.pitch * DEG;
    if (SET(&g, O_YAW)) s->yaw = g.v.yaw * DEG;
    if (SET(&g, O_FOV)) s->fov = g.v.fov * DEG;
    if (SET(&g, O_LTIME)) nb_light_dir_at(g.light_time, s->light_dir);
    if (SET(&g, O_LDIR)) memcpy(s->light_dir, g.v.light_dir, sizeof s->light_dir);
    if (SET(&g, O_SPP)) s->spp = g.v.spp;
    if (SET(&g, O_LIGHT)) s->light = g.v.light;
    if (SET(&g, O_MINT)) s->min_transmittance = g.v.min_transmittance;
    if (SET(&g, O_AO)) s->ambient_occlusion = g.v.ambient_occlusion;
    /* clang-format on */
    s->volume = c->scene.volume;
    s->ao_volume = c->scene.ao_volume;
}

void nb_cli_scene_at(const nb_cli *c, int frame, nb_scene *s)
{
    nb_cli_given g = c->given;
    for (int i = 0; i < c->nranges; i++) {
        const nb_cli_range *r = &c->ranges[i];
        const int steps = r->whole ? c->frames - 1 : c->frames;
        set_number(&g, r->opt,
                   steps > 0 ? r->start + frame * (r->stop - r->start) / steps : r->start);
    }
    apply_given(c, &g, s);
}

void nb_cli_scene_mode(const nb_cli *c, int mode, nb_scene *s)
{
    nb_cli_given g = c->given;
    set_number(&g, O_MODE, mode);
    g.set |= 1u << (O_MODE - O_MODE);
    apply_given(c, &g, s);
}

/* The option of own that arg names ("--name" or "--name=value"; -h is
 * help), or NULL. */
static const struct option *own_option(const char *arg, const struct option *own)
{
    for (; own->name; own++) {
        size_t n = strlen(own->name);
        if ((arg[0] == '-' && arg[1] == '-' && !strncmp(arg + 2, own->name, n) &&
             (arg[n + 2] == '\0' || arg[n + 2] == '=')) ||
            (!strcmp(arg, "-h") && !strcmp(own->name, "help")))
            return own;
    }
    return NULL;
}

int nb_cli_split(int argc, char **argv, const char *program, const struct option *own,
                 int *own_argc, char ***own_argv, nb_cli *c)
{
    nb_cli_voice voice = { .prog = program };
    snprintf(voice.help, sizeof voice.help, "%s --help", program);
    char **rest = calloc((size_t)argc + 1, sizeof *rest);
    char **mine = calloc((size_t)argc + 1, sizeof *mine);
    if (!rest || !mine) {
        free(rest);
        free(mine);
        fprintf(stderr, "%s: out of memory\n", program);
        return 2;
    }
    int n = 0, m = 0;
    mine[m++] = argv[0];
    rest[n++] = argv[0];
    for (int i = 1; i < argc; i++) {
        const struct option *o = own_option(argv[i], own);
        if (!o) {
            rest[n++] = argv[i];
            continue;
        }
        mine[m++] = argv[i];
        if (o->has_arg == required_argument && !strchr(argv[i], '=') && i + 1 < argc)
            mine[m++] = argv[++i];
    }
    *own_argc = m;
    *own_argv = mine;
    int rc = nb_cli_parse(n, rest, &voice, c);
    free(rest);
    if (rc == -1) /* render's --help cannot come here: the programs take --help */
        rc = 2;
    if (rc == 0 && c->frames > 1) {
        fprintf(stderr,
                "%s: ranges START:STOP:COUNT are for nimbus render; give lists of "
                "the program's own options instead\n",
                program);
        rc = 2;
    }
    if (rc) {
        free(mine);
        *own_argv = NULL, *own_argc = 0;
    }
    return rc;
}

int nb_cli_own_options(int argc, char **argv, const char *program, const struct option *own,
                       const char *usage_text, int (*fn)(void *user, int c, const char *arg),
                       void *user)
{
    optind = 1;
    opterr = 0;
    int at = 0, rc = 0;
    for (int c; !rc && (c = getopt_long(argc, argv, ":h", own, &at)) != -1;) {
        if (c == ':' || c == '?') {
            fprintf(stderr, "%s: option '%s' needs a value\n", program, argv[optind - 1]);
            rc = 2;
        } else if (c == 'h') {
            fputs(usage_text, stdout);
            rc = 1;
        } else if (!fn(user, c, optarg)) {
            fprintf(stderr, "%s: --%s: '%s' is not a good value (see --help)\n", program,
                    own[at].name, optarg ? optarg : "");
            rc = 2;
        }
    }
    free(argv);
    return rc;
}

/* A sequence writes to a name with one %d (%04d, ...) for the frame. */
static int frame_pattern_ok(const char *p)
{
    const char *pc = strchr(p, '%');
    if (!pc)
        return 0;
    const char *q = pc + 1;
    while (*q >= '0' && *q <= '9')
        q++;
    /* a width of at most 2 digits: frame_%0999999d would be a name of spaces */
    return *q == 'd' && q - pc <= 3 && !strchr(q, '%');
}

void nb_cli_output_name(const nb_cli *c, int frame, char *out, size_t cap)
{
    if (c->frames <= 1) {
        snprintf(out, cap, "%s", c->output);
    } else {
        /* frame_pattern_ok checked: one integer conversion, nothing else */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
        snprintf(out, cap, c->output, frame);
#pragma GCC diagnostic pop
    }
}

/* Every frame's scene is checked before anything is loaded. */
static int check_frames(nb_cli *c)
{
    if (c->frames < 1)
        c->frames = 1;
    if (c->frames == 1 && c->nranges && frame_pattern_ok(c->output)) {
        /* a range of one frame: frame 0's name, not the pattern's text */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
        snprintf(c->one_name, sizeof c->one_name, c->output, 0);
#pragma GCC diagnostic pop
        c->output = c->one_name;
    }
    if (c->frames > 1 && !frame_pattern_ok(c->output)) {
        nb_cli_say(&c->voice,
                   "-o %s: a sequence of %d frames needs a file name with one %%d "
                   "for the frame number, of width 99 at most (e.g. frame_%%04d.png)\n",
                   c->output, c->frames);
        return 2;
    }
    if (c->frames > 1 && (c->trace || c->cost_map)) {
        nb_cli_say(&c->voice, "--trace and --cost-map take a single frame, not a sequence\n");
        return 2;
    }
    nb_err err;
    for (int i = 0; i < c->frames; i++) {
        nb_scene s;
        nb_cli_scene_at(c, i, &s);
        if (i == 0)
            c->scene = s;
        /* e.g. per-channel media need mode 7: say so before anything is loaded */
        if (nb_scene_validate(&s, &err) != NB_OK) {
            if (c->frames > 1)
                nb_cli_say(&c->voice, "frame %d: %s\n", i, err.msg);
            else
                nb_cli_say(&c->voice, "%s\n", err.msg);
            return 2;
        }
        c->max_pixels =
            (size_t)s.width * s.height > c->max_pixels ? (size_t)s.width * s.height : c->max_pixels;
    }
    return 0;
}

int nb_cli_parse(int argc, char **argv, const nb_cli_voice *voice, nb_cli *c)
{
    memset(c, 0, sizeof *c);
    c->voice = voice ? *voice : nimbus_voice;
    c->threads = -1;
    c->volume = "procedural";
    c->output = "nimbus.png";
    optind = 1;
    opterr = 0;
    int o;
    while ((o = getopt_long(argc, argv, ":o:qh", options, NULL)) != -1) {
        if (o == 'h') {
            fputs(usage, stdout);
            return -1;
        }
        if (o == '?') {
            nb_cli_say(&c->voice, "unknown option '%s' (see %s)\n", argv[optind - 1],
                       c->voice.help);
            return 2;
        }
        if (o == ':') {
            nb_cli_say(&c->voice, "option '%s' needs a value\n", argv[optind - 1]);
            return 2;
        }
        int rc = parse_one(o, optarg, c);
        if (rc)
            return rc;
    }
    if (optind < argc) {
        nb_cli_say(&c->voice, "unexpected argument '%s' (see %s)\n", argv[optind], c->voice.help);
        return 2;
    }
    /* the memory --max-memory checks: the light path and direction given
     * (a viewer, a benchmark that changes them says any) */
    nb_scene s;
    apply_given(c, &c->given, &s);
    c->open.light_paths = 1u << s.light;
    memcpy(c->open.light_dir, s.light_dir, sizeof s.light_dir);
    for (int i = 0; i < c->nranges; i++)
        if (c->ranges[i].opt == O_LTIME) /* a sequence's light turns */
            memset(c->open.light_dir, 0, sizeof c->open.light_dir);
    if (s.ambient_occlusion == NB_AO_COMPUTE)
        c->open.light_paths |= 1u << NB_LIGHT_VOLUME;
    return check_frames(c);
}

int nb_cli_light_given(const nb_cli *c) { return SET(&c->given, O_LIGHT) != 0; }

int nb_cli_light_list(const char *s, nb_light_path *out, int max)
{
    char buf[128];
    if (snprintf(buf, sizeof buf, "%s", s) >= (int)sizeof buf)
        return -1;
    int n = 0;
    for (char *save = NULL, *t = strtok_r(buf, ",", &save); t; t = strtok_r(NULL, ",", &save)) {
        nb_light_path k;
        if (nb_light_path_of(t, &k) != NB_OK || n == max)
            return -1;
        out[n++] = k;
    }
    return n > 0 ? n : -1;
}

int nb_cli_usage_error(const char *program, const char *usage_text)
{
    fprintf(stderr, "%s: bad option or value\n%s", program, usage_text);
    return 2;
}

/* An argument error's message into err. */
static nb_status nb_fail_msg(nb_err *err, const char *msg)
{
    snprintf(err->msg, sizeof err->msg, "%s", msg);
    return NB_ERR_ARG;
}

/* procedural, a volume file (a path, or a name with an extension), or a
 * header's name in volumes/. */
int nb_cli_load_volume(const nb_cli_voice *v, const char *spec, const nb_volume_request *rq,
                       nb_volume **out)
{
    nb_err err;
    nb_status s;
    int size = 128;
    char tail;
    if (!strcmp(spec, "procedural") || sscanf(spec, "procedural:%d%c", &size, &tail) == 1) {
        s = rq && rq->grid ? nb_fail_msg(&err, "--grid is for VDB files")
                           : nb_volume_procedural_sized(size, out, &err);
        if (s == NB_OK)
            s = nb_volume_finish_request(out, rq, &err);
    } else if (strchr(spec, '/') || strchr(spec, '.')) {
        s = nb_volume_open_ex(spec, rq, out, &err);
    } else {
        char path[4096];
        snprintf(path, sizeof path, "%s/%s.nhdr", NB_VOLUMES_DIR, spec);
        s = nb_volume_open_ex(path, rq, out, &err);
        if (s == NB_ERR_IO)
            snprintf(err.msg, sizeof err.msg, "no volume '%s': not a file, and no %s/%s.nhdr", spec,
                     NB_VOLUMES_DIR, spec);
    }
    if (s != NB_OK) {
        nb_cli_say(v, "%s\n", err.msg);
        return 1;
    }
    nb_volume_info i;
    nb_volume_get_info(*out, &i);
    if (i.negatives)
        nb_cli_say(v,
                   "%s: %lld value%s below 0 (the lowest %g) read as 0 (--negative refuse "
                   "refuses them)\n",
                   i.name, i.negatives, i.negatives == 1 ? "" : "s", i.lowest);
    return 0;
}

int nb_cli_load_ao(nb_cli *c, nb_volume **out)
{
    *out = NULL;
    if (!c->ao || !strcmp(c->ao, "compute"))
        return 0;
    int rc = nb_cli_load_volume(&c->voice, c->ao, NULL, out);
    c->scene.ao_volume = *out;
    return rc;
}
