/* cli.h: the command line's parts, shared by the programs that take
 * `nimbus render`'s options: nimbus (app/), nimbus view (viewer/),
 * nimbus-frames and nimbus-sweep (perf/), nimbus-mpi (mpi/): the options
 * (options.c) and a whole render run (run.c).  Uses only nimbus.h; keeps
 * no state of its own (no globals): who speaks is the caller's voice. */
#ifndef NB_CLI_H
#define NB_CLI_H

#include <getopt.h>

#include "nimbus.h"

/* The scene values given on the command line, applied over the chosen
 * mode's defaults (pitch, yaw and fov in degrees). */
typedef struct nb_cli_given {
    unsigned set; /* bit (option - the first scene option) */
    nb_scene v;
    double light_time;
} nb_cli_given;

/* A scene option that runs START + i (STOP - START) / frames, i < frames
 * (a real: STOP is the next turn's start), or, for a whole-number option,
 * START + i (STOP - START) / (frames - 1) rounded: STOP is the last frame's. */
typedef struct nb_cli_range {
    int opt;
    double start, stop;
    int whole;
} nb_cli_range;

enum { NB_CLI_RANGES_MAX = 16, NB_CLI_FRAMES_MAX = 100000 };

/* Who speaks in messages ("nimbus: ..."), the hint a bad option names
 * ("see nimbus render --help"), and whether to say anything at all (a
 * shared run's other ranks are mute: rank 0 says what all find). */
typedef struct nb_cli_voice {
    const char *prog;
    char help[128];
    int mute;
    char *said;       /* non-NULL: messages go here instead (the last one,    */
    size_t said_size; /* without "PROG: " or the newline): the Python module's */
} nb_cli_voice;

/* A message on stderr, "PROG: " first, unless v is mute (or into v->said). */
void nb_cli_say(const nb_cli_voice *v, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

typedef struct nb_cli {
    nb_cli_voice voice; /* nb_cli_parse's                      */
    nb_scene scene;     /* frame 0; volume not yet loaded      */
    nb_cli_given given;
    nb_cli_range ranges[NB_CLI_RANGES_MAX];
    int nranges, frames; /* frames >= 1; > 1 with ranges         */
    size_t max_pixels;   /* the largest frame's width * height  */
    const char *volume;  /* procedural, a .nhdr path, or a name */
    const char *ao;      /* --ambient-occlusion: NULL, "compute", or a volume as
                            for --volume (loaded into scene.ao_volume)     */
    const char *kernel;  /* NULL: the default                   */
    const char *output;  /* a pattern with %d when frames > 1; a range of one
                            frame: its name, in one_name                 */
    char one_name[4200];
    const char *trace;    /* NULL: no trace */
    const char *cost_map; /* NULL: no cost map */
    int threads, tile, quiet, timings;
    double max_seconds;     /* --max-seconds: 0 no limit */
    nb_volume_request open; /* --grid, --density-scale, --downsample, --max-memory */
    int framed;             /* nb_cli_frame: framing holds the volume's      */
    nb_framing framing;
} nb_cli;

/* Parses `render`'s options; voice says who speaks (NULL: nimbus render).
 * Returns 0 to go on, -1 when --help was printed, 2 after printing a
 * one-line error. */
int nb_cli_parse(int argc, char **argv, const nb_cli_voice *voice, nb_cli *c);

/* Frame i's scene (0 <= i < c->frames), with c->scene's volume. */
void nb_cli_scene_at(const nb_cli *c, int frame, nb_scene *s);
/* The scene of the options given, in stage `mode` (its coefficients where
 * none were given), with c->scene's volume. */
void nb_cli_scene_mode(const nb_cli *c, int mode, nb_scene *s);

/* perf/'s programs: the arguments that name one of their own options (the
 * getopt_long table own: "--name", "--name=value", with its value when it
 * takes one) go to *own_argv (argv[0] first, NULL last; the caller frees
 * it) for their own parser; every other argument is render's and goes to
 * nb_cli_parse into c.  0, or 2 after a one-line error (ranges are
 * refused: the programs take lists), *own_argv then NULL. */
int nb_cli_split(int argc, char **argv, const char *program, const struct option *own,
                 int *own_argc, char ***own_argv, nb_cli *c);

/* perf/'s programs: their own options (nb_cli_split's own_argv, freed
 * here) parsed with getopt_long's table own, each given to fn (its value,
 * user) that says whether the value is good.  0 to go on, 1 after --help
 * (usage on stdout), 2 after a one-line message on stderr. */
int nb_cli_own_options(int argc, char **argv, const char *program, const struct option *own,
                       const char *usage_text, int (*fn)(void *user, int c, const char *arg),
                       void *user);

/* Frame i's output file name: -o itself, or its %d filled in. */
void nb_cli_output_name(const nb_cli *c, int frame, char *out, size_t cap);

/* Loads --volume's value; says the error and returns 1 on failure. */
int nb_cli_load_volume(const nb_cli_voice *v, const char *spec, const nb_volume_request *rq,
                       nb_volume **out);

/* The options of opening a volume, for a getopt_long table: the seven
 * entries, their values first .. first + 6 in this order. */
enum {
    NB_CLI_GRID,
    NB_CLI_DENSITY_SCALE,
    NB_CLI_DOWNSAMPLE,
    NB_CLI_MAX_MEMORY,
    NB_CLI_NEGATIVE,
    NB_CLI_LEVEL_SET,
    NB_CLI_STORAGE
};
#define NB_CLI_VOLUME_OPTIONS(first)                                                               \
    { "grid", required_argument, 0, (first) + NB_CLI_GRID },                                       \
        { "density-scale", required_argument, 0, (first) + NB_CLI_DENSITY_SCALE },                 \
        { "downsample", required_argument, 0, (first) + NB_CLI_DOWNSAMPLE },                       \
        { "max-memory", required_argument, 0, (first) + NB_CLI_MAX_MEMORY },                       \
        { "negative", required_argument, 0, (first) + NB_CLI_NEGATIVE },                           \
        { "level-set", required_argument, 0, (first) + NB_CLI_LEVEL_SET },                         \
    {                                                                                              \
        "storage", required_argument, 0, (first) + NB_CLI_STORAGE                                  \
    }
/* Option `which` (NB_CLI_GRID ...) of those into rq: render's and convert's
 * and info's one parser of them.  0, or 2 after a one-line message. */
int nb_cli_volume_option(const nb_cli_voice *v, int which, const char *arg, nb_volume_request *rq);
/* Frames the loaded volume (nb_volume_framing): every scene's camera then
 * orbits its box's centre at the framing's distance (--look-at and
 * --distance override them), and unless --density-scale was given its
 * densities are scaled by 1 / the framing's scale.  Says so unless the
 * framing is the practice's (centre 0, scale 1) or c is quiet.  0, or 1
 * after a message. */
int nb_cli_frame(nb_cli *c, nb_volume *vol);

/* Loads --ambient-occlusion's volume, if it names one, into *out and
 * c->scene.ao_volume; prints the error and returns 1 on failure. */
int nb_cli_load_ao(nb_cli *c, nb_volume **out);

int nb_cli_render(int argc, char **argv);

/* A run of `nimbus render` shared among processes (nimbus-mpi): every
 * process calls nb_cli_render_with with the same arguments.  A single
 * frame's tiles are shared by render_still, which every process calls
 * together and which leaves the whole image in rank 0's rgba (and its
 * extras: trace events, cost map); rank 0 writes it.  A sequence's frames
 * go round the ranks (frame i to rank i mod ranks), each writing its own.
 * agree is called by every process at the same points (after loading,
 * after rendering) with its own exit status and returns the worst of all:
 * a process that failed stops the others cleanly. */
typedef struct nb_cli_share {
    int rank, ranks;
    const char *program; /* who speaks in messages, e.g. "nimbus-mpi rank 1" */
    nb_status (*render_still)(void *user, nb_renderer *r, const nb_scene *s, float *rgba,
                              nb_render_extras *ex, nb_err *err);
    int (*agree)(void *user, int rc);
    /* A sequence's rounds (frames R K .. R K + K - 1, one a rank): called
     * by every rank after each round, last set after the final one.  The
     * largest rc of the round before (0 the first time), every rank's: a
     * rank that failed stops the others a round later, and one that died
     * stops them there (the job is ended while they wait), not frames
     * later.  NULL: no such check. */
    int (*round)(void *user, int rc, int last);
    const int *tile_rank; /* set by render_still on rank 0: each tile's rank
                             (--trace's process tracks), or NULL           */
    void *user;
} nb_cli_share;

int nb_cli_render_with(int argc, char **argv, nb_cli_share *share);

/* The one number reader of every option: a plain decimal at the start of
 * s, with a sign, and for a real (whole 0) a fraction and an exponent: no
 * spaces, no hexadecimal, no inf or nan; finite (an underflow to a
 * denormal or 0 is a number).  The end of the number, or s when there is
 * none; *out its value. */
const char *nb_cli_number(const char *s, int whole, double *out);

/* The lists perf/'s options take, e.g. "1,2,5-7", "0,0.5,1", "640x480,1280x720":
 * whole numbers >= 0 (with a-b ranges), reals >= 0, image sizes within the
 * limits.  The count, or -1 when s is empty, malformed or longer than max. */
int nb_cli_int_list(const char *s, int *out, int max);
int nb_cli_real_list(const char *s, double *out, int max);
/* nb_cli_int_list with every value in [lo, hi], or -1. */
int nb_cli_int_list_in(const char *s, int *out, int max, int lo, int hi);
int nb_cli_size_list(const char *s, int (*out)[2], int max);

/* A list of light paths, e.g. "march,deep"; the count, or -1. */
int nb_cli_light_list(const char *s, nb_light_path *out, int max);
/* Whether --light was given (else the scene has its mode's default). */
int nb_cli_light_given(const nb_cli *c);

/* perf/'s answer to a bad option: the usage on stderr; returns 2. */
int nb_cli_usage_error(const char *program, const char *usage_text);

#endif
