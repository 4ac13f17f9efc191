/* run.c: a whole `nimbus render` run: the outputs checked, the volume
 * loaded, the work estimated and bounded (--max-seconds), the frames
 * rendered and written, the summary said; shared among processes through
 * nb_cli_share (nimbus-mpi).  Exit codes: 0 done; 2 a bad command line
 * (nothing is rendered or written); 1 a failure while loading, rendering
 * or writing.  The run's own thread, and a watchdog thread of its own for
 * --max-seconds.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "report.h"

/* Every file the run will write, before anything is loaded: names,
 * directories, permissions (exit 1), and two outputs on one file (exit 2);
 * once more after loading (loaded 1), when the files read are known: what
 * it finds is an output that is one of them (exit 2). */
static int check_outputs(const nb_cli *c, int loaded)
{
    nb_err err;
    char path[4096];
    nb_status st = NB_OK;
    for (int i = 0; i < c->frames && st == NB_OK; i++) {
        nb_cli_output_name(c, i, path, sizeof path);
        st = nb_image_check_path(path, &err);
    }
    if (st == NB_OK && c->trace)
        st = nb_output_check(c->trace, &err);
    if (st == NB_OK && c->cost_map)
        st = nb_image_check_path(c->cost_map, &err);
    if (st != NB_OK) {
        nb_cli_say(&c->voice, "%s\n", err.msg);
        return loaded && st == NB_ERR_ARG ? 2 : 1;
    }
    const char *name[3] = { "-o", "--trace", "--cost-map" };
    const char *file[3] = { c->output, c->trace, c->cost_map };
    for (int i = 0; i < 3; i++)
        for (int j = i + 1; j < 3; j++)
            if (file[i] && file[j] && nb_output_same(file[i], file[j])) {
                nb_cli_say(&c->voice,
                           "%s %s and %s %s are one file: each output needs its "
                           "own\n",
                           name[i], file[i], name[j], file[j]);
                return 2;
            }
    return 0;
}

/* A single frame's files (the image, --trace, --cost-map): each written
 * whole to its temporary, then all put in place, or none if any failed. */
static int write_single(const nb_cli *c, nb_renderer *r, const float *rgba,
                        const nb_render_extras *ex, int ntiles, const nb_cli_share *sh)
{
    nb_err err;
    nb_output *out[3] = { NULL, NULL, NULL };
    const nb_scene *s = &c->scene;
    nb_status st = nb_output_begin(c->output, &out[0], &err);
    if (st == NB_OK)
        st = nb_image_write_to(out[0], s->width, s->height, rgba, &err);
    if (st == NB_OK && c->trace) {
        char title[128];
        snprintf(title, sizeof title, "mode %d %dx%d N=%d M=%d kernel %s", s->mode, s->width,
                 s->height, s->steps, s->light_steps, nb_renderer_kernel_name(r));
        int nw = nb_renderer_threads(r);
        if (sh)
            snprintf(title + strlen(title), sizeof title - strlen(title), ", %d ranks", sh->ranks);
        st = nb_output_begin(c->trace, &out[1], &err);
        if (st == NB_OK && nb_report_trace(out[1], ex->trace, sh ? sh->tile_rank : NULL, ntiles,
                                           nw > 0 ? nw : 1, title, &err) != 0)
            st = NB_ERR_IO;
    }
    uint64_t top = 0;
    if (st == NB_OK && c->cost_map) {
        size_t n = (size_t)s->width * s->height;
        float *v = malloc(n * sizeof *v);
        for (size_t i = 0; v && i < n; i++) {
            v[i] = (float)ex->cost[i];
            top = ex->cost[i] > top ? ex->cost[i] : top;
        }
        st = nb_output_begin(c->cost_map, &out[2], &err);
        if (st == NB_OK && !v)
            st = NB_ERR_NOMEM, snprintf(err.msg, sizeof err.msg, "out of memory for the cost map");
        if (st == NB_OK && nb_report_heatmap(out[2], v, s->width, s->height, (double)top, &err))
            st = NB_ERR_IO;
        free(v);
    }
    if (st == NB_OK)
        st = nb_output_commit_all(out, 3, &err);
    else
        for (int i = 0; i < 3; i++)
            nb_output_discard(out[i]);
    if (st != NB_OK) {
        nb_cli_say(&c->voice, "%s\n", err.msg);
        return 1;
    }
    if (c->cost_map && !c->quiet)
        printf("cost map: 0 .. %llu samples per pixel -> %s\n", (unsigned long long)top,
               c->cost_map);
    return 0;
}

/* ---- bounds on work ----------------------------------------------------- */

/* A duration for people: 12 s, 3.4 min, 5.6 h, 7.8 days. */
static void duration(double s, char *out, size_t cap)
{
    if (s < 90)
        snprintf(out, cap, "%.0f s", s);
    else if (s < 5400)
        snprintf(out, cap, "%.1f min", s / 60);
    else if (s < 172800)
        snprintf(out, cap, "%.1f h", s / 3600);
    else
        snprintf(out, cap, "%.1f days", s / 86400);
}

/* Before rendering: the work estimated (nb_render_estimate) where it may
 * take over a second (shared by `ranks` processes like this one); said
 * when over a minute, refused over --max-seconds.  tile_cost (the first
 * frame's, for the progress bar) is filled when estimated, else left NULL. */
static int check_work(const nb_cli *c, const nb_renderer *r, int ranks, float **tile_cost)
{
    const nb_scene *s = &c->scene;
    *tile_cost = NULL;
    /* an upper bound first: most renders are far below a second */
    double bound = (double)s->width * s->height * s->spp * s->steps * (1.0 + s->light_steps) *
                   c->frames /
                   (1e7 * ranks * (nb_renderer_threads(r) > 0 ? nb_renderer_threads(r) : 1));
    if (bound < 1)
        return 0;
    float *cost = malloc((size_t)nb_render_tiles(r, s) * sizeof *cost);
    nb_estimate e;
    nb_err err;
    if (!cost || nb_render_estimate(r, s, cost, &e, &err) != NB_OK) {
        free(cost);
        return 0; /* no estimate: the render itself will say what is wrong */
    }
    double secs = e.seconds * c->frames / ranks; /* ranks with as many threads as this one */
    char d[32];
    duration(secs, d, sizeof d);
    if (c->max_seconds > 0 && secs > c->max_seconds) {
        nb_cli_say(&c->voice,
                   "this render is estimated at about %s (%.3g G samples), over --max-seconds %g: "
                   "lower --steps, --light-steps, --spp or the size\n",
                   d, e.samples * c->frames / 1e9, c->max_seconds);
        free(cost);
        return 1;
    }
    if (secs > 60 && !c->quiet)
        nb_cli_say(&c->voice, "this render is estimated at about %s (%.3g G samples)%s\n", d,
                   e.samples * c->frames / 1e9,
                   c->max_seconds > 0 ? "" : "; --max-seconds S bounds it");
    *tile_cost = cost;
    return 0;
}

/* --max-seconds during the render: a thread that cancels the frames when
 * the time is up. */
typedef struct watchdog {
    pthread_mutex_t lock;
    pthread_cond_t cond;
    nb_renderer *r;
    double seconds;
    int done, fired, running;
    pthread_t thread;
} watchdog;

static void *watch(void *arg)
{
    watchdog *w = arg;
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += (time_t)w->seconds;
    until.tv_nsec += (long)((w->seconds - floor(w->seconds)) * 1e9);
    if (until.tv_nsec >= 1000000000L)
        until.tv_sec++, until.tv_nsec -= 1000000000L;
    pthread_mutex_lock(&w->lock);
    while (!w->done && pthread_cond_timedwait(&w->cond, &w->lock, &until) == 0) {
    }
    if (!w->done) {
        w->fired = 1;
        nb_renderer_cancel(w->r, 1);
    }
    pthread_mutex_unlock(&w->lock);
    return NULL;
}

static void watch_start(watchdog *w, nb_renderer *r, double seconds)
{
    memset(w, 0, sizeof *w);
    if (seconds <= 0)
        return;
    w->r = r, w->seconds = seconds;
    pthread_mutex_init(&w->lock, NULL);
    pthread_cond_init(&w->cond, NULL);
    w->running = pthread_create(&w->thread, NULL, watch, w) == 0;
}

/* 1 if the time ran out. */
static int watch_stop(watchdog *w)
{
    if (!w->running)
        return 0;
    pthread_mutex_lock(&w->lock);
    w->done = 1;
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    pthread_join(w->thread, NULL);
    pthread_cond_destroy(&w->cond);
    pthread_mutex_destroy(&w->lock);
    return w->fired;
}

/* Where a run's time went, for --timings. */
typedef struct timings {
    double start, volume, renderer, frames, images;
} timings;

static void print_timings(const timings *t, const nb_renderer *r, int frames)
{
    double total = nb_clock_ms() - t->start;
    fprintf(stderr,
            "timings: volume %.1f ms, renderer %.1f ms (Embree device, %d threads), "
            "%d frame%s %.1f ms, image%s %.1f ms, the rest %.1f ms; %.1f ms in all after the "
            "program's start-up\n",
            t->volume, t->renderer, nb_renderer_threads(r), frames, frames > 1 ? "s" : "",
            t->frames, frames > 1 ? "s" : "", t->images,
            total - t->volume - t->renderer - t->frames - t->images, total);
}

static int cmp_ms(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* The run's line on stdout: the frame's settings and time, or the
 * sequence's frame rate and median (ms: this rank's `mine` frames' times,
 * sorted here). */
static void print_summary(const nb_cli *c, const nb_renderer *r, double *ms, int mine,
                          const timings *t, int ranks)
{
    const nb_scene *s = &c->scene;
    if (c->frames == 1) {
        printf("mode %d  %dx%d  N=%d M=%d  kernel %s  threads %d  tile %d  %.1f ms%s  -> %s\n",
               s->mode, s->width, s->height, s->steps, s->light_steps, nb_renderer_kernel_name(r),
               nb_renderer_threads(r), c->tile ? c->tile : NB_TILE_DEFAULT, ms[0],
               ranks > 1 ? " (all ranks)" : "", c->output);
        return;
    }
    double secs = (nb_clock_ms() - t->start - t->volume - t->renderer) / 1e3;
    qsort(ms, (size_t)mine, sizeof *ms, cmp_ms);
    char who[64] = "";
    if (ranks > 1)
        snprintf(who, sizeof who, " x %d ranks", ranks);
    printf("%d frames  kernel %s  threads %d%s  %.2f s: %.1f frames/s (frame median %.1f ms, "
           "images included)  -> %s\n",
           c->frames, nb_renderer_kernel_name(r), nb_renderer_threads(r), who, secs,
           c->frames / secs, mine ? ms[mine / 2] : 0, c->output);
}

/* Every frame of c (of a shared run: this rank's share) rendered and
 * written; the summary line after the others are done too. */
/* Frame i (the still when c->frames is 1): rendered and written; 0 or 1
 * after saying why. */
static int one_frame(nb_cli *c, nb_renderer *r, float *rgba, nb_render_extras *ex, int ntiles,
                     timings *t, nb_cli_share *sh, int i, double *ms, nb_progress *bar)
{
    nb_err err;
    const int rank = sh ? sh->rank : 0;
    nb_scene s;
    nb_cli_scene_at(c, i, &s);
    nb_frame_stats fs;
    double r0 = nb_clock_ms();
    nb_status st = sh && c->frames == 1 ? sh->render_still(sh->user, r, &s, rgba, ex, &err)
                                        : nb_render_ex(r, &s, rgba, ex, &err);
    if (st == NB_CANCELLED) {
        if (bar->shown)
            fputc('\n', stderr), bar->shown = 0;
        if (rank == 0 || c->frames > 1) /* a still's ranks stop together */
            nb_cli_say(&c->voice, "stopped after %g s (--max-seconds): nothing written%s\n",
                       c->max_seconds, c->frames > 1 ? " for this frame and the rest" : "");
        return 1;
    }
    if (st != NB_OK) {
        nb_cli_say(&c->voice, "%s\n", err.msg);
        return 1;
    }
    nb_renderer_stats(r, &fs);
    /* a shared frame's time is the whole of it, not this rank's last part */
    t->frames += *ms = sh && c->frames == 1 ? nb_clock_ms() - r0 : fs.ms;
    char path[4096];
    nb_cli_output_name(c, i, path, sizeof path);
    double w0 = nb_clock_ms();
    int rc = 0;
    if (c->frames == 1) {
        if (rank == 0)
            rc = write_single(c, r, rgba, ex, ntiles, sh);
    } else if (nb_image_write(path, s.width, s.height, rgba, &err) != NB_OK) {
        nb_cli_say(&c->voice, "%s\n", err.msg);
        rc = 1;
    }
    t->images += nb_clock_ms() - w0;
    if (c->frames > 1)
        nb_progress_update(bar, i + 1, c->frames);
    return rc;
}

static int render_frames(nb_cli *c, nb_renderer *r, float *rgba, nb_render_extras *ex, int ntiles,
                         timings *t, nb_cli_share *sh)
{
    const int rank = sh ? sh->rank : 0, ranks = sh ? sh->ranks : 1;
    double *ms = malloc((size_t)c->frames * sizeof *ms);
    if (!ms) {
        nb_cli_say(&c->voice, "out of memory\n");
        return sh ? sh->agree(sh->user, 1) : 1;
    }
    nb_progress bar;
    nb_progress_start(&bar, c->frames > 1 ? "frames" : "rendering", !c->quiet && rank == 0);
    if (c->frames == 1) {
        ex->progress = nb_progress_update;
        ex->progress_user = &bar;
    }
    /* A sequence goes in rounds of a frame a rank (frame i is rank i mod
     * ranks'), each rank checking the round before with the others: a
     * rank that fails takes part in the rounds, rendering nothing, until
     * all have heard of it (a round later), so every rank stops at the
     * same round. */
    const int pulse = c->frames > 1 && sh && sh->round;
    const int rounds = c->frames > 1 ? (c->frames + ranks - 1) / ranks : 1;
    int rc = 0, mine = 0, others = 0;
    for (int round = 0; round < rounds && !others; round++) {
        const int i = c->frames > 1 ? round * ranks + rank : 0;
        if (!rc && i < c->frames)
            rc = one_frame(c, r, rgba, ex, ntiles, t, sh, i, &ms[mine++], &bar);
        if (pulse)
            others = sh->round(sh->user, rc, 0);
        else if (rc)
            break;
    }
    if (pulse && !others)
        others = sh->round(sh->user, rc, 1);
    else if (pulse)
        sh->round(sh->user, rc, 1); /* the round still under way */
    if (others && !rc) {
        if (bar.shown)
            fputc('\n', stderr), bar.shown = 0;
        nb_cli_say(&c->voice, "stopped: another rank failed (its message says why)\n");
        rc = others;
    }
    nb_progress_end(&bar);
    if (sh)
        rc = sh->agree(sh->user, rc); /* and every rank's frames are written */
    if (!rc && !c->quiet && rank == 0)
        print_summary(c, r, ms, mine, t, ranks);
    free(ms);
    return rc;
}

/* Whether every rank of sh renders the same: its options and the bytes of
 * its volumes (a rank given other options, or a stale copy of the data,
 * would put another scene's tiles or frames in the output).  0, or 2
 * after saying which rank differs. */
static int same_everywhere(const nb_cli_share *sh, int argc, char **argv, const nb_volume *vol,
                           const nb_volume *ao, const nb_cli_voice *voice)
{
    uint64_t h = nb_volume_checksum(vol) * 31 + nb_volume_checksum(ao);
    for (int i = 0; i < argc; i++)
        for (const char *c = argv[i];; c++) {
            h = (h ^ (unsigned char)*c) * 0x100000001b3ull;
            if (!*c)
                break;
        }
    /* agree gives the most of every rank's: the most of each 31-bit part
     * and of its complement is every rank's only when all are equal */
    int differs = 0;
    for (int part = 0; part < 2; part++) {
        const int x = (int)(h >> (31 * part) & 0x7fffffff);
        const int most = sh->agree(sh->user, x); /* (both called on every rank) */
        const int least = 0x7fffffff - sh->agree(sh->user, 0x7fffffff - x);
        differs |= most != x || least != x;
    }
    const int any = sh->agree(sh->user, differs);
    if (any && (differs || sh->rank == 0))
        fprintf(stderr,
                "%s: the ranks would render different scenes: %s (other options, another "
                "volume, or another copy of its file); every rank must be given the same\n",
                voice->prog,
                differs ? "this rank's options or volume differ from another's"
                        : "another rank's options or volume differ");
    return any ? 2 : 0;
}

int nb_cli_render(int argc, char **argv) { return nb_cli_render_with(argc, argv, NULL); }

int nb_cli_render_with(int argc, char **argv, nb_cli_share *sh)
{
    timings t = { .start = nb_clock_ms() };
    nb_cli c;
    nb_cli_voice voice = { .prog = sh ? sh->program : "nimbus",
                           .help = "nimbus render --help",
                           .mute = sh && sh->rank > 0 }; /* every rank finds the same faults */
    int rc = nb_cli_parse(argc, argv, &voice, &c);
    if (sh) { /* every rank ends, with the message of the one that failed */
        const int all = sh->agree(sh->user, rc > 0 ? rc : 0);
        const int first = sh->agree(sh->user, sh->rank == 0 && rc > 0 ? rc : 0);
        if (all && !first && rc > 0) { /* rank 0 was content, and said nothing */
            voice.mute = 0;
            nb_cli_parse(argc, argv, &voice, &c);
        }
        if (all && !rc && sh->rank == 0)
            fprintf(stderr,
                    "%s: stopped: another rank's options were refused (its message says "
                    "why)\n",
                    voice.prog);
        if (all)
            return all;
    }
    if (rc)
        return rc < 0 ? 0 : rc;
    /* a sequence's ranks write their frames, a still's rank 0 */
    if (!sh || sh->rank == 0 || c.frames > 1)
        rc = check_outputs(&c, 0);
    c.voice.mute = 0;
    nb_volume *vol = NULL, *ao = NULL;
    nb_renderer *r = NULL;
    float *rgba = NULL;
    nb_render_extras ex = { 0 };
    float *tile_cost = NULL;
    int ntiles = 0;
    nb_err err;
    if (rc)
        goto agree;
    nb_output_handle_signals(); /* Ctrl-C leaves no temporary behind */
    double t0 = nb_clock_ms();
    if (!(rc = nb_cli_load_volume(&c.voice, c.volume, &c.open, &vol)) &&
        !(rc = nb_cli_frame(&c, vol)) && !(rc = nb_cli_load_ao(&c, &ao)) &&
        (!sh || sh->rank == 0 || c.frames > 1))
        rc = check_outputs(&c, 1);
    if (sh) { /* (collective: every rank calls agree as often) */
        const int all = sh->agree(sh->user, rc);
        if (all && !rc)
            nb_cli_say(&c.voice, "stopped: another rank failed (its message says why)\n");
        rc = all ? all : same_everywhere(sh, argc, argv, vol, ao, &c.voice);
        if (rc)
            goto done;
    }
    if (rc)
        goto agree;
    c.scene.volume = vol;
    t.volume = nb_clock_ms() - t0;
    t0 = nb_clock_ms();
    nb_renderer_desc rd = { .threads = c.threads, .tile = c.tile, .kernel = c.kernel };
    nb_status st = nb_renderer_create(&rd, &r, &err);
    if (st != NB_OK) {
        nb_cli_say(&c.voice, "%s\n", err.msg);
        rc = st == NB_ERR_ARG ? 2 : 1; /* e.g. a kernel this CPU cannot run */
        goto agree;
    }
    t.renderer = nb_clock_ms() - t0;
    rc = 1;
    ntiles = nb_render_tiles(r, &c.scene);
    if (!(rgba = malloc(c.max_pixels * 4 * sizeof *rgba)) ||
        (c.trace && !(ex.trace = malloc((size_t)ntiles * sizeof *ex.trace))) ||
        (c.cost_map && !(ex.cost = malloc(c.max_pixels * sizeof *ex.cost)))) {
        nb_cli_say(&c.voice, "out of memory for a %d x %d image\n", c.scene.width, c.scene.height);
        goto agree;
    }
    c.voice.mute = sh && sh->rank > 0; /* every rank finds the same estimate */
    rc = check_work(&c, r, sh ? sh->ranks : 1, &tile_cost);
    c.voice.mute = 0;
agree:
    if (sh) {
        int all = sh->agree(sh->user, rc);
        if (all && !rc)
            nb_cli_say(&c.voice, "stopped: another rank failed (its message says why)\n");
        rc = all;
    }
    if (rc)
        goto done;
    ex.tile_cost = c.frames == 1 ? tile_cost : NULL; /* the first frame's tiles */
    watchdog wd;
    watch_start(&wd, r, c.max_seconds);
    rc = render_frames(&c, r, rgba, &ex, ntiles, &t, sh);
    watch_stop(&wd);
    ex.tile_cost = NULL;
    if (c.timings && (!sh || sh->rank == 0))
        print_timings(&t, r, c.frames);
done:
    free(tile_cost);
    free(ex.trace);
    free(ex.cost);
    free(rgba);
    nb_renderer_destroy(r);
    nb_volume_destroy(vol);
    nb_volume_destroy(ao);
    return rc;
}
