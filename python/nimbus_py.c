/* nimbus_py.c: the C side of the Python module (python/nimbus): scenes
 * made by `nimbus render`'s own option parser (cli/, so the module has the
 * command line's names, defaults and messages, not a second table), a
 * volume framed as render frames it, and the sweep; called through ctypes.
 * Each function says what failed in msg (cap bytes) and returns 0 or
 * non-zero; nothing here keeps state of its own.
 */
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "sweep.h"

#define NBPY __attribute__((visibility("default")))

/* A scene from render's options, with what it loaded (--ambient-occlusion's
 * grid). */
typedef struct nbpy_scene {
    nb_cli c;
    nb_volume *ao;
} nbpy_scene;

static nb_cli_voice voice_into(char *msg, size_t cap)
{
    msg[0] = '\0';
    nb_cli_voice v = {
        .prog = "nimbus", .help = "nimbus render --help", .said = msg, .said_size = cap
    };
    return v;
}

/* render's options argv[1..argc) (argv[0] the program's name), parsed;
 * NULL after saying why in msg. */
static nbpy_scene *parsed(int argc, char **argv, char *msg, size_t cap)
{
    nbpy_scene *p = calloc(1, sizeof *p);
    if (!p) {
        snprintf(msg, cap, "out of memory for a scene");
        return NULL;
    }
    const nb_cli_voice v = voice_into(msg, cap);
    if (nb_cli_parse(argc, argv, &v, &p->c) != 0) {
        if (!msg[0])
            snprintf(msg, cap, "the options were refused");
        free(p);
        return NULL;
    }
    return p;
}

/* render's options as one scene into *out. */
NBPY int nbpy_scene_parse(int argc, char **argv, nbpy_scene **out, char *msg, size_t cap)
{
    nbpy_scene *p = *out = parsed(argc, argv, msg, cap);
    if (p && p->c.frames > 1) {
        snprintf(msg, cap, "the options give %d frames (a range): a render is one scene",
                 p->c.frames);
        free(p);
        *out = NULL;
    }
    return *out == NULL;
}

/* How nimbus render frames the volume raw (nb_volume_framing: its box
 * and, for a float grid, a pass over its densities), into f of
 * nbpy_framing_size() bytes: found once a volume, not once a render. */
NBPY size_t nbpy_framing_size(void) { return sizeof(nb_framing); }
NBPY void nbpy_framing(const nb_volume *raw, nb_framing *f) { nb_volume_framing(raw, f); }

/* The factor nimbus render gives the densities of the volume framed f
 * before it renders: --density-scale's, else the framing's
 * (nb_cli_frame). */
NBPY double nbpy_scene_density(const nbpy_scene *p, const nb_framing *f)
{
    return p->c.open.density_scale > 0 ? p->c.open.density_scale : f->density;
}

/* The scene framed as nb_cli_frame frames it (f: nbpy_framing of the
 * volume before its densities were scaled), on vol (scaled already, by
 * nbpy_scene_density), and --ambient-occlusion's grid loaded; the
 * image's width and height. */
NBPY int nbpy_scene_frame(nbpy_scene *p, const nb_framing *f, nb_volume *vol, int *w, int *h,
                          char *msg, size_t cap)
{
    p->c.voice = voice_into(msg, cap);
    p->c.framing = *f; /* (only its target and distance place the camera) */
    p->c.framed = 1;
    p->c.scene.volume = vol;
    nb_scene s;
    nb_cli_scene_at(&p->c, 0, &s);
    p->c.scene = s;
    int rc = p->ao ? 0 : nb_cli_load_ao(&p->c, &p->ao);
    p->c.scene.ao_volume = p->ao ? p->ao : p->c.scene.ao_volume;
    *w = p->c.scene.width, *h = p->c.scene.height;
    if (rc && !msg[0])
        snprintf(msg, cap, "--ambient-occlusion's volume could not be opened");
    return rc;
}

NBPY void nbpy_scene_free(nbpy_scene *p)
{
    if (!p)
        return;
    nb_volume_destroy(p->ao);
    free(p);
}

/* The renderer's arguments as render's options give them (--threads,
 * --tile, --kernel). */
NBPY int nbpy_renderer(int threads, int tile, const char *kernel, nb_renderer **out, char *msg,
                       size_t cap)
{
    nb_err err;
    const nb_renderer_desc d = { .threads = threads, .tile = tile, .kernel = kernel };
    if (nb_renderer_create(&d, out, &err) != NB_OK) {
        snprintf(msg, cap, "%s", err.msg);
        return 1;
    }
    return 0;
}

/* What the statistics array holds, in order (the module names them). */
enum { NBPY_STATS = 9 };

/* The scene into rgba (width x height x 4 floats); stats as NBPY_STATS
 * doubles: ms, rays, hits, view samples, light samples, skipped samples,
 * light_ms, ao_ms, passes.  The nb_status (NB_CANCELLED after
 * nb_renderer_cancel). */
NBPY int nbpy_render(nb_renderer *r, const nbpy_scene *p, float *rgba, double *stats, char *msg,
                     size_t cap)
{
    nb_err err;
    const nb_status st = nb_render(r, &p->c.scene, rgba, &err);
    if (st != NB_OK) {
        snprintf(msg, cap, "%s", st == NB_CANCELLED ? "cancelled" : err.msg);
        return (int)st;
    }
    nb_frame_stats fs;
    nb_renderer_stats(r, &fs);
    const double v[NBPY_STATS] = { fs.ms,
                                   (double)fs.rays,
                                   (double)fs.hits,
                                   (double)fs.view_samples,
                                   (double)fs.light_samples,
                                   (double)fs.skipped_samples,
                                   fs.light_ms,
                                   fs.ao_ms,
                                   fs.passes };
    memcpy(stats, v, sizeof v);
    return 0;
}

/* A volume file or name as --volume takes it, opened with the options
 * argv gives (--grid, --downsample, --max-memory, --storage ...; not
 * --density-scale: render applies it). */
NBPY int nbpy_volume_open(int argc, char **argv, nb_volume **out, char *msg, size_t cap)
{
    *out = NULL;
    nbpy_scene *p = parsed(argc, argv, msg, cap);
    if (!p)
        return 1;
    nb_cli *c = &p->c;
    c->open.density_scale = 0;
    c->open.light_paths = 0; /* any: the module renders it with any */
    memset(c->open.light_dir, 0, sizeof c->open.light_dir);
    const int rc = nb_cli_load_volume(&c->voice, c->volume, &c->open, out);
    if (rc && !msg[0])
        snprintf(msg, cap, "the volume could not be opened");
    nbpy_scene_free(p);
    return rc != 0;
}

/* A grid of nx x ny x nz texels is one nimbus takes (nb_volume_create's
 * limits), said before the module copies an array that size. */
NBPY int nbpy_grid_check(long long nx, long long ny, long long nz, char *msg, size_t cap)
{
    if (nx < 1 || ny < 1 || nz < 1 || nx > NB_GRID_SIDE_MAX || ny > NB_GRID_SIDE_MAX ||
        nz > NB_GRID_SIDE_MAX || nx * ny * nz > NB_GRID_TEXELS_MAX) {
        snprintf(msg, cap,
                 "sizes %lld x %lld x %lld: each must be 1..%d and the product at most 2^31", nx,
                 ny, nz, NB_GRID_SIDE_MAX);
        return 1;
    }
    return 0;
}

/* nimbus-sweep with argv; its exit status. */
NBPY int nbpy_sweep(int argc, char **argv) { return nb_sweep_main(argc, argv, NULL); }
