/* viewer.c: `nimbus view`, a GLFW window showing the tile renderer's frames.
 *
 * DESIGN
 * - Two threads.  The main thread owns the window: it handles input, moves
 *   the camera and the light, and blits the newest finished frame
 *   (glDrawPixels, the cheapest blit on llvmpipe).  A render thread owns
 *   the renderer and calls nb_render, whose pool runs one worker per core.
 *   The main thread sleeps in glfwWaitEventsTimeout between frames, so the
 *   workers have the cores; input never waits for a frame.
 * - They meet in `shared` under one mutex: the main thread posts the scene
 *   it wants (and whether things are moving); the render thread takes the
 *   newest request, renders, and publishes the image with its size and the
 *   scene it shows.
 * - Refinement: while the camera or the light moves (input or animation in
 *   the last 150 ms), frames render at 1/s of the size, s = 1, 2 or 4
 *   chosen from the last full frame's time so that a preview takes about
 *   30 ms; once still, the full frame is rendered with exactly the scene
 *   `nimbus render` would use, so the image is the same.
 * - Accumulation: once that full frame is on screen, the render thread
 *   adds passes of the progressive sequence (nb_render_extras.accumulate)
 *   while nothing changes, up to --passes, each shown as it lands from the
 *   second on: after K passes the image is `nimbus render --spp K`'s.  A new
 *   request always goes first; the renderer restarts the sums itself when
 *   the scene changes.
 */
#define _POSIX_C_SOURCE 200809L
#include <GLFW/glfw3.h>
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cli.h"
#include "display.h"
#include "report.h"
#include "viewer.h"

/* The ] and . keys double N and M up to this: 4096 x 4096 at 640 x 480 is
 * already minutes a frame (the command line may ask for more; Esc stops
 * any frame within a view step). */
enum { VIEW_STEPS_MAX = 4096 };

typedef struct shared {
    pthread_mutex_t lock;
    pthread_cond_t wake;
    nb_scene want;  /* the newest request                            */
    int want_scale; /* 1: full; 2 or 4: a preview at 1/s of the size;
                       0: a temporal frame (nb_render_temporal)      */
    int temporal;   /* moving frames are temporal ones (T, --temporal) */
    int record;     /* temporal frames in floats too (record=DIR)     */
    unsigned long want_gen, done_gen;
    double want_at; /* when the main thread last posted (now_s), and when */
    double done_at; /* the render thread last finished a frame            */
    int quit;
    float *img;                  /* the newest finished frame, img_w x img_h      */
    size_t img_cap;              /* floats img has room for                       */
    int img_w, img_h, img_scale; /* img_scale 0: a temporal frame of K img_block */
    int img_block;
    uint8_t *img8; /* ... in 8 bits at the window's size (img8_w x img8_h),
                      B G R A, top row first: made on the render thread */
    size_t img8_cap;
    int img8_w, img8_h;
    unsigned long img_gen, shown_gen; /* published; and blitted by the main thread */
    double img_ms, full_ms;
    nb_scene img_scene;
    int img_passes; /* passes in img: its scene's spp, or accumulated  */
    int max_passes; /* accumulate up to this many (1: not at all)      */
    int busy;       /* 0 idle, else the scale of the frame rendering;
                       -1 a pass (the main thread may cancel those)   */
    nb_err error;   /* the last frame's failure, for the script         */
} shared;

typedef struct viewer {
    nb_cli c;
    nb_volume *vol, *ao; /* the volume, and --ambient-occlusion's grid */
    nb_renderer *r;
    GLFWwindow *win;
    shared sh;
    pthread_t thread;
    double yaw, pitch, distance, light_t;
    int paused, overlay, help, mode, steps, lsteps;
    nb_light_path light; /* --light's, else deep; L cycles march, volume, deep */
    double last_input, drag_x, drag_y;
    int dragging, saves;
    int glfw, sync, running; /* what open_viewer got to: for close_viewer */
    nb_display *display;     /* where frames go (display.c)                   */
    uint8_t *px8;            /* the frame shown last: px_w x px_h, B G R A, top
                                row first (the display's; the screenshots')  */
    int px_w, px_h;
    double fps_t, fps;
    const char *script; /* see nb_viewer_main */
    char record[4096];  /* record=DIR: every frame shown into DIR (or "") */
    FILE *cameras;      /* DIR/cameras.txt                                */
    int recorded;
    int script_wait, script_failed;
    double sleep_until;              /* sleep=SECONDS */
    double orbit_until, orbit_start; /* orbit=SECONDS: a measured camera turn */
    int orbit_frames, orbit_scale, orbit_block;
    double orbit_blit_s;           /* main-thread time in blit() during the turn */
    double orbit_ms, orbit_blocks; /* the shown frames' render times and K, summed */
} viewer;

static double now_s(void) { return nb_clock_ms() / 1e3; }

/* ---- the render thread ---------------------------------------------------- */

/* n pixels to 8 bits B G R A, alpha 255, clamped and rounded as the PNG
 * writer does (for v in [0, 1], (int)(v * 255 + 0.5) is lround(v * 255)):
 * loops the compiler vectorises (pixel by pixel, 2/3 of the blit's time
 * was this conversion at 1280 x 720) */
static void to_bgra8(const float *src, uint8_t *dst, int n)
{
    for (int i = 0; i < 4 * n; i++) {
        const float f = src[i] > 0 ? (src[i] < 1 ? src[i] : 1) : 0;
        dst[i] = (uint8_t)(int)(f * 255.0f + 0.5f);
    }
    for (int x = 0; x < n; x++) {
        const uint8_t r = dst[4 * x];
        dst[4 * x] = dst[4 * x + 2], dst[4 * x + 2] = r, dst[4 * x + 3] = 255;
    }
}

/* An iw x ih frame into a w x h window's 8 bits: as it is, or a preview
 * scaled up by nearest neighbour (each row converted once). */
static void to_window(const float *src, int iw, int ih, uint8_t *dst, int w, int h)
{
    if (iw == w && ih == h) {
        to_bgra8(src, dst, w * h);
        return;
    }
    long last = -1;
    for (int y = 0; y < h; y++) {
        const long py = (long)y * ih / h;
        uint8_t *row = dst + (size_t)y * w * 4;
        if (py == last) {
            memcpy(row, row - (size_t)w * 4, (size_t)w * 4);
            continue;
        }
        to_bgra8(src + 4 * (size_t)py * iw, row + (size_t)(w - iw) * 4, iw); /* (iw <= w) */
        const uint8_t *conv = row + (size_t)(w - iw) * 4;
        for (int x = 0; x < w; x++) /* left to right: never over what is still to read */
            memmove(row + 4 * x, conv + 4 * ((long)x * iw / w), 4);
        last = py;
    }
}

/* A pass is due when the newest image is the still full frame of what the
 * main thread asks for, it is on screen, and passes remain (lock held). */
static int refine_due(const shared *sh)
{
    return sh->img && sh->img_scale == 1 && sh->want_scale == 1 && sh->img_scene.spp == 1 &&
           nb_scene_equal(&sh->img_scene, &sh->want) && sh->shown_gen == sh->img_gen &&
           sh->max_passes >= 2 && sh->img_passes < sh->max_passes;
}

static void *render_main(void *arg)
{
    viewer *v = arg;
    shared *sh = &v->sh;
    float *buf = NULL;
    size_t cap = 0, cap8 = 0;
    uint8_t *buf8 = NULL;
    pthread_mutex_lock(&sh->lock);
    for (;;) {
        /* a temporal frame waits for the main thread's first post after
         * the last frame (it wakes at once: the frame posted an event): a
         * request it posted while that frame rendered is up to a loop
         * (8 ms) old, and its camera a part of a frame's turn past the
         * last one, where the history's parallax is small enough to be
         * read, which costs 2-3 times the fill (docs/measurements.md) */
        while (!sh->quit && !refine_due(sh) &&
               (sh->want_gen == sh->done_gen || (sh->want_scale == 0 && sh->want_at < sh->done_at)))
            pthread_cond_wait(&sh->wake, &sh->lock);
        if (sh->quit)
            break;
        const int refine = sh->want_gen == sh->done_gen; /* no request waits: a pass */
        nb_scene s = refine ? sh->img_scene : sh->want;
        int scale = refine ? 1 : sh->want_scale;
        unsigned long gen = sh->want_gen;
        /* moving: a temporal frame (still: the full frame, then the passes,
         * as without them: nb_render's images) */
        const int temporal = sh->temporal && scale == 0, floats = sh->record;
        sh->busy = refine ? -1 : scale ? scale : 8; /* (8: not cancelled, as a preview) */
        nb_renderer_cancel(v->r, 0);                /* under the lock: see cancel_frame */
        pthread_mutex_unlock(&sh->lock);
        const int full_w = s.width, full_h = s.height; /* the window's */
        if (scale > 1) {
            s.width = s.width / scale > 0 ? s.width / scale : 1;
            s.height = s.height / scale > 0 ? s.height / scale : 1;
        }
        size_t need = (size_t)s.width * s.height * 4, need8 = (size_t)full_w * full_h * 4;
        if (need > cap) {
            free(buf);
            buf = malloc(need * sizeof *buf);
            cap = buf ? need : 0;
        }
        if (need8 > cap8) {
            free(buf8);
            buf8 = malloc(need8);
            cap8 = buf8 ? need8 : 0;
        }
        nb_err err = { "out of memory for a frame" };
        nb_render_extras ex = { .accumulate = refine };
        /* a temporal frame in 8 bits from the pool (K chosen to hold 60 fps) */
        const nb_temporal tp = { .bgra8 = buf8 };
        nb_status st = !buf || !buf8 ? NB_ERR_NOMEM
                       : temporal    ? nb_render_temporal(v->r, &s, floats ? buf : NULL, &tp, &err)
                                     : nb_render_ex(v->r, &s, buf, &ex, &err);
        nb_frame_stats fs;
        nb_renderer_stats(v->r, &fs);
        double ms = fs.ms;
        if (st == NB_OK && !temporal && !(refine && fs.passes < 2))
            to_window(buf, s.width, s.height, buf8, full_w, full_h);
        pthread_mutex_lock(&sh->lock);
        sh->busy = 0;
        sh->done_at = now_s();
        if (!refine)
            sh->done_gen = gen;
        if (st == NB_OK && refine && fs.passes < 2) {
            sh->img_passes = fs.passes; /* one pass alone is not shown: the full frame stays */
        } else if (st == NB_OK) {
            float *t = sh->img; /* swap the buffers, with their capacities */
            size_t tc = sh->img_cap;
            sh->img = buf, sh->img_cap = cap;
            buf = t, cap = tc;
            uint8_t *t8 = sh->img8;
            size_t tc8 = sh->img8_cap;
            sh->img8 = buf8, sh->img8_cap = cap8;
            buf8 = t8, cap8 = tc8;
            sh->img8_w = full_w, sh->img8_h = full_h;
            sh->img_w = s.width, sh->img_h = s.height, sh->img_scale = scale;
            sh->img_block = fs.block;
            sh->img_ms = ms;
            sh->img_scene = s;
            sh->img_passes = fs.passes;
            if (scale == 1 && !refine)
                sh->full_ms = ms;
            sh->img_gen++;
            glfwPostEmptyEvent();
        } else if (st != NB_CANCELLED) {
            fprintf(stderr, "nimbus view: %s\n", err.msg);
            sh->error = err;
            glfwPostEmptyEvent();
        }
    }
    pthread_mutex_unlock(&sh->lock);
    free(buf);
    free(buf8);
    return NULL;
}

/* ---- input ------------------------------------------------------------------ */

/* The full frame on hand, through the library's image writer: ext "png" or
 * "exr". */
static void save_frame(viewer *v, const char *ext)
{
    shared *sh = &v->sh;
    pthread_mutex_lock(&sh->lock);
    int ok = sh->img && sh->img_scale == 1;
    char path[64];
    nb_err err = { "" };
    nb_status s = ok ? NB_ERR_IO : NB_ERR_ARG;
    /* the next name no file has: an earlier run's saves are never
     * overwritten (O_EXCL claims it; the image then replaces the claim) */
    for (; ok && v->saves < 100000; v->saves++) {
        snprintf(path, sizeof path, "nimbus-view-%03d.%s", v->saves, ext);
        int fd = open(path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0) {
            close(fd);
            s = nb_image_write(path, sh->img_w, sh->img_h, sh->img, &err);
            if (s != NB_OK)
                unlink(path);
            break;
        }
        if (errno != EEXIST) {
            snprintf(err.msg, sizeof err.msg, "%s: cannot write: %s", path, strerror(errno));
            break;
        }
    }
    if (ok && !err.msg[0] && s != NB_OK)
        snprintf(err.msg, sizeof err.msg, "nimbus-view-*.%s: no free name left", ext);
    pthread_mutex_unlock(&sh->lock);
    if (s == NB_OK) {
        printf("saved %s\n", path);
        v->saves++;
    } else {
        fprintf(stderr, "nimbus view: %s\n", ok ? err.msg : "no full frame yet: wait a moment");
    }
}

static void on_key(GLFWwindow *w, int key, int scancode, int action, int mods)
{
    viewer *v = glfwGetWindowUserPointer(w);
    if (action != GLFW_PRESS)
        return;
    v->last_input = now_s();
    if (key >= GLFW_KEY_1 && key <= GLFW_KEY_7)
        v->mode = key - GLFW_KEY_0;
    switch (key) {
    case GLFW_KEY_ESCAPE: glfwSetWindowShouldClose(w, 1); break;
    case GLFW_KEY_SPACE: v->paused = !v->paused; break;
    case GLFW_KEY_LEFT_BRACKET: v->steps = v->steps > 1 ? v->steps / 2 : 1; break;
    case GLFW_KEY_RIGHT_BRACKET:
        v->steps = v->steps * 2 <= VIEW_STEPS_MAX ? v->steps * 2 : v->steps;
        break;
    case GLFW_KEY_COMMA: v->lsteps = v->lsteps > 1 ? v->lsteps / 2 : 1; break;
    case GLFW_KEY_PERIOD:
        v->lsteps = v->lsteps * 2 <= VIEW_STEPS_MAX ? v->lsteps * 2 : v->lsteps;
        break;
    case GLFW_KEY_P: save_frame(v, "png"); break;
    case GLFW_KEY_E: save_frame(v, "exr"); break;
    case GLFW_KEY_O: v->overlay = !v->overlay; break;
    case GLFW_KEY_H: v->help = !v->help; break;
    case GLFW_KEY_L: v->light = (nb_light_path)((v->light + 1) % NB_LIGHT_PATHS); break;
    case GLFW_KEY_T:
        pthread_mutex_lock(&v->sh.lock);
        v->sh.temporal = !v->sh.temporal;
        pthread_mutex_unlock(&v->sh.lock);
        break;
    }
}

static void on_button(GLFWwindow *w, int button, int action, int mods)
{
    viewer *v = glfwGetWindowUserPointer(w);
    if (button == GLFW_MOUSE_BUTTON_LEFT) {
        v->dragging = action == GLFW_PRESS;
        glfwGetCursorPos(w, &v->drag_x, &v->drag_y);
    }
}

static void on_cursor(GLFWwindow *w, double x, double y)
{
    viewer *v = glfwGetWindowUserPointer(w);
    if (!v->dragging)
        return;
    v->yaw += (x - v->drag_x) * 0.01;
    v->pitch += (y - v->drag_y) * 0.01;
    v->drag_x = x, v->drag_y = y;
    v->last_input = now_s();
}

static void on_scroll(GLFWwindow *w, double dx, double dy)
{
    viewer *v = glfwGetWindowUserPointer(w);
    v->distance = fmax(0.0, v->distance * pow(0.9, dy));
    v->last_input = now_s();
}

/* The practice's held keys: per second, Up/Down distance -/+3, A/D yaw
 * -/+2, W/S pitch -/+2. */
static void held_keys(viewer *v, double dt)
{
    GLFWwindow *w = v->win;
    double d0 = v->distance, y0 = v->yaw, p0 = v->pitch;
    /* clang-format off */
    if (glfwGetKey(w, GLFW_KEY_UP) == GLFW_PRESS) v->distance -= 3 * dt;
    if (glfwGetKey(w, GLFW_KEY_DOWN) == GLFW_PRESS) v->distance += 3 * dt;
    if (glfwGetKey(w, GLFW_KEY_A) == GLFW_PRESS) v->yaw -= 2 * dt;
    if (glfwGetKey(w, GLFW_KEY_D) == GLFW_PRESS) v->yaw += 2 * dt;
    if (glfwGetKey(w, GLFW_KEY_W) == GLFW_PRESS) v->pitch -= 2 * dt;
    if (glfwGetKey(w, GLFW_KEY_S) == GLFW_PRESS) v->pitch += 2 * dt;
    /* clang-format on */
    v->distance = fmax(0.0, v->distance);
    if (v->distance != d0 || v->yaw != y0 || v->pitch != p0)
        v->last_input = now_s();
}

/* ---- the script (tests) ------------------------------------------------------ */

/* A failed command: its message, and the viewer exits 1. */
static int script_fail(viewer *v, const char *fmt, const char *cmd, const char *why)
{
    fprintf(stderr, "nimbus view: script: ");
    fprintf(stderr, fmt, cmd, why);
    fputc('\n', stderr);
    v->script_failed = 1;
    return 1;
}

/* cmd is KEY=X: 1 with X in [lo, hi] (the whole rest a finite number),
 * -1 when it is KEY= with anything else, 0 when it is another command. */
static int script_number(const char *cmd, const char *key, double lo, double hi, double *x)
{
    size_t n = strlen(key);
    if (strncmp(cmd, key, n) || cmd[n] != '=')
        return 0;
    const char *end = nb_cli_number(cmd + n + 1, 0, x);
    return end != cmd + n + 1 && !*end && *x >= lo && *x <= hi ? 1 : -1;
}

/* The scene as nimbus render's options (its own volume options aside:
 * those the viewer was given). */
static void print_scene(FILE *f, const viewer *v, const nb_scene *s)
{
    const double deg = 180 / NB_PI;
    fprintf(f, "--volume %s --mode %d --width %d --height %d --steps %d --light-steps %d",
            v->c.volume ? v->c.volume : "procedural", s->mode, s->width, s->height, s->steps,
            s->light_steps);
    const struct {
        const char *name;
        const double *x;
    } rgb[] = { { "absorption", s->absorption },   { "scattering", s->scattering },
                { "light-color", s->light_color }, { "ambient", s->ambient },
                { "background", s->background },   { "light-dir", s->light_dir } };
    for (size_t i = 0; i < sizeof rgb / sizeof rgb[0]; i++)
        if (rgb[i].x[0] == rgb[i].x[1] && rgb[i].x[1] == rgb[i].x[2] && i != 5)
            fprintf(f, " --%s %.17g", rgb[i].name, rgb[i].x[0]);
        else
            fprintf(f, " --%s %.17g,%.17g,%.17g", rgb[i].name, rgb[i].x[0], rgb[i].x[1],
                    rgb[i].x[2]);
    fprintf(f, " --shadow-lod %.17g --light %s --composite %s --min-transmittance %.17g",
            s->shadow_lod, nb_light_path_name(s->light),
            s->composite == NB_COMPOSITE_PHYSICAL ? "physical" : "course", s->min_transmittance);
    if (v->c.ao)
        fprintf(f, " --ambient-occlusion %s", v->c.ao);
    fprintf(f,
            " --look-at %.17g,%.17g,%.17g --distance %.17g --pitch %.17g --yaw %.17g --fov %.17g\n",
            s->target[0], s->target[1], s->target[2], s->distance, s->pitch * deg, s->yaw * deg,
            s->fov * deg);
}

/* record=DIR: the frame just shown, in floats at the window's size, as
 * DIR/frame-NNNNN.exr, and its scene in DIR/cameras.txt. */
static int record_frame(viewer *v)
{
    shared *sh = &v->sh;
    pthread_mutex_lock(&sh->lock);
    const int iw = sh->img_w, ih = sh->img_h, w = sh->img8_w, h = sh->img8_h;
    nb_scene sc = sh->img_scene;
    float *f = sh->img && w > 0 ? malloc((size_t)w * h * 4 * sizeof *f) : NULL;
    for (int y = 0; f && y < h; y++) /* a preview's nearest pixels, as shown */
        for (int x = 0; x < w; x++)
            memcpy(f + 4 * ((size_t)y * w + x),
                   sh->img + 4 * ((size_t)((long)y * ih / h) * iw + (long)x * iw / w),
                   4 * sizeof *f);
    pthread_mutex_unlock(&sh->lock);
    char path[4200];
    snprintf(path, sizeof path, "%s/frame-%05d.exr", v->record, v->recorded);
    nb_err err = { "out of memory for a recorded frame" };
    nb_status st = f ? nb_image_write(path, w, h, f, &err) : NB_ERR_NOMEM;
    free(f);
    if (st != NB_OK)
        return script_fail(v, "record=%s: %s", v->record, err.msg);
    sc.width = w, sc.height = h;
    fprintf(v->cameras, "frame-%05d.exr ", v->recorded++);
    print_scene(v->cameras, v, &sc);
    if (fflush(v->cameras) != 0)
        return script_fail(v, "record=%s: %s", v->record, "cannot write cameras.txt");
    return 0;
}

/* What the window shows (the frame put on it last) to a file. */
static int screenshot(viewer *v, const char *path)
{
    const int w = v->px_w, h = v->px_h;
    float *f = v->px8 && w > 0 && h > 0 ? malloc((size_t)w * h * 4 * sizeof *f) : NULL;
    nb_err err = { "no frame on the window yet" };
    nb_status st = NB_ERR_NOMEM;
    struct stat fs;
    if (stat(path, &fs) == 0 && S_ISFIFO(fs.st_mode)) { /* the window would wait on its reader */
        snprintf(err.msg, sizeof err.msg, "a FIFO: a screenshot is written to a file");
        free(f);
        f = NULL;
    }
    if (f) {
        for (size_t i = 0; i < (size_t)w * h; i++) /* B G R A to R G B A */
            for (int c = 0; c < 4; c++)
                f[4 * i + c] = v->px8[4 * i + (c < 3 ? 2 - c : 3)] / 255.0f;
        st = nb_image_write(path, w, h, f, &err);
    }
    free(f);
    if (st != NB_OK)
        return script_fail(v, "screenshot=%s: %s", path, err.msg);
    printf("screenshot %s (%dx%d)\n", path, w, h);
    return 0;
}

/* The script's commands: what each does, and what the step does next. */
enum { GO_ON, YIELD, QUIT, FAILED }; /* the next command; wait for frames; quit; exit 1 */

static int cmd_orbit(viewer *v, const char *arg, double x)
{
    v->orbit_start = now_s();
    v->orbit_until = v->orbit_start + x;
    v->orbit_frames = 0;
    v->orbit_blit_s = 0;
    v->orbit_ms = v->orbit_blocks = 0;
    return YIELD;
}

static int cmd_sleep(viewer *v, const char *arg, double x)
{
    v->sleep_until = now_s() + x; /* whatever the frames do */
    return YIELD;
}

static int cmd_wait(viewer *v, const char *arg, double x)
{
    v->script_wait = 1; /* until a full frame of the current state is shown */
    return YIELD;
}

static int cmd_wait_passes(viewer *v, const char *arg, double x)
{
    v->script_wait = 2; /* until it is shown with --passes passes */
    return YIELD;
}

static int cmd_passes(viewer *v, const char *arg, double x)
{
    pthread_mutex_lock(&v->sh.lock);
    v->sh.max_passes = (int)x;
    pthread_cond_signal(&v->sh.wake);
    pthread_mutex_unlock(&v->sh.lock);
    return GO_ON;
}

static int cmd_quit(viewer *v, const char *arg, double x) { return QUIT; }

static int cmd_pause(viewer *v, const char *arg, double x)
{
    v->paused = 1;
    return GO_ON;
}

static int cmd_overlay_off(viewer *v, const char *arg, double x)
{
    v->overlay = 0;
    return GO_ON;
}

static int cmd_key(viewer *v, const char *arg, double x)
{
    on_key(v->win, (int)x, 0, GLFW_PRESS, 0);
    return GO_ON;
}

static int cmd_yaw(viewer *v, const char *arg, double x)
{
    v->yaw = x * NB_PI / 180;
    return GO_ON;
}

static int cmd_pitch(viewer *v, const char *arg, double x)
{
    v->pitch = x * NB_PI / 180;
    return GO_ON;
}

static int cmd_distance(viewer *v, const char *arg, double x)
{
    v->distance = x;
    return GO_ON;
}

static int cmd_resize(viewer *v, const char *arg, double x)
{
    int a, b;
    char tail;
    if (sscanf(arg, "%dx%d%c", &a, &b, &tail) != 2 || a < 1 || b < 1 || a > NB_SIZE_MAX ||
        b > NB_SIZE_MAX) {
        script_fail(v, "'resize=%s': %s", arg, "want resize=WxH, 1..16384 each");
        return FAILED;
    }
    glfwSetWindowSize(v->win, a, b);
    return GO_ON;
}

static int cmd_report(viewer *v, const char *arg, double x)
{
    pthread_mutex_lock(&v->sh.lock);
    const int w = v->sh.img_w, h = v->sh.img_h;
    const double ms = v->sh.full_ms;
    pthread_mutex_unlock(&v->sh.lock);
    if (w <= 0 || h <= 0 || !(ms > 0))
        printf("still: no full frame yet\n");
    else
        printf("still: full frame %dx%d in %.1f ms (%.1f fps)\n", w, h, ms, 1000 / ms);
    return GO_ON;
}

static int cmd_record(viewer *v, const char *arg, double x)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/cameras.txt", arg);
    if (!*arg || strlen(arg) >= sizeof v->record || !(v->cameras = fopen(path, "w"))) {
        script_fail(v, "record=%s: %s", arg, *arg ? strerror(errno) : "want record=DIR");
        return FAILED;
    }
    snprintf(v->record, sizeof v->record, "%s", arg);
    pthread_mutex_lock(&v->sh.lock);
    v->sh.record = 1;
    pthread_mutex_unlock(&v->sh.lock);
    printf("recording every frame shown into %s (cameras.txt: each one's nimbus render "
           "options)\n",
           arg);
    return GO_ON;
}

static int cmd_screenshot(viewer *v, const char *arg, double x)
{
    return screenshot(v, arg) ? FAILED : GO_ON;
}

/* kind: 'w' the word itself; 'n' NAME=X, X a number in [lo, hi]; 'i' the
 * same, a whole number; 's' NAME=TEXT. */
static const struct command {
    const char *name;
    char kind;
    double lo, hi;
    const char *want; /* the message for a bad value */
    int (*run)(viewer *v, const char *arg, double x);
} commands[] = {
    { "orbit", 'n', 0, 3600, "want orbit=SECONDS, 0..3600", cmd_orbit },
    { "sleep", 'n', 0, 3600, "want sleep=SECONDS, 0..3600", cmd_sleep },
    { "wait", 'w', 0, 0, NULL, cmd_wait },
    { "wait-passes", 'w', 0, 0, NULL, cmd_wait_passes },
    { "passes", 'i', 1, NB_SPP_MAX, "want passes=K, a whole number 1..65536", cmd_passes },
    { "quit", 'w', 0, 0, NULL, cmd_quit },
    { "pause", 'w', 0, 0, NULL, cmd_pause },
    { "overlay=off", 'w', 0, 0, NULL, cmd_overlay_off },
    { "key", 'i', 32, GLFW_KEY_LAST, "want key=CODE, a GLFW key code", cmd_key },
    { "yaw", 'n', -NB_ANGLE_MAX, NB_ANGLE_MAX, "want yaw=DEGREES", cmd_yaw },
    { "pitch", 'n', -NB_ANGLE_MAX, NB_ANGLE_MAX, "want pitch=DEGREES", cmd_pitch },
    { "distance", 'n', 0, NB_DISTANCE_MAX, "want distance=D, 0..1e7", cmd_distance },
    { "resize", 's', 0, 0, NULL, cmd_resize },
    { "report", 'w', 0, 0, NULL, cmd_report },
    { "screenshot", 's', 0, 0, NULL, cmd_screenshot },
    { "record", 's', 0, 0, NULL, cmd_record },
};

/* One command, by the table. */
static int run_command(viewer *v, const char *cmd)
{
    for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++) {
        const struct command *c = &commands[i];
        const size_t n = strlen(c->name);
        if (c->kind == 'w' && !strcmp(cmd, c->name))
            return c->run(v, NULL, 0);
        if (c->kind == 's' && !strncmp(cmd, c->name, n) && cmd[n] == '=')
            return c->run(v, cmd + n + 1, 0);
        double x;
        const int r =
            c->kind == 'n' || c->kind == 'i' ? script_number(cmd, c->name, c->lo, c->hi, &x) : 0;
        if (r > 0 && (c->kind == 'n' || x == floor(x)))
            return c->run(v, NULL, x);
        if (r) {
            script_fail(v, "'%s': %s", cmd, c->want);
            return FAILED;
        }
    }
    script_fail(v, "unknown command '%s'%s", cmd, " (see nimbus view --help)");
    return FAILED;
}

/* Runs the script's commands up to the next wait; returns 1 to quit.  A
 * command that cannot be done (unknown, a bad value, a failed screenshot,
 * a frame that fails while the script waits for it) ends the viewer with
 * exit status 1. */
static int script_step(viewer *v, int full_frame_shown)
{
    if (!v->script)
        return 0;
    if (v->script_wait) {
        pthread_mutex_lock(&v->sh.lock);
        nb_err e = v->sh.error;
        pthread_mutex_unlock(&v->sh.lock);
        if (e.msg[0])
            return script_fail(v, "wait: %s%s", "the frame failed: ", e.msg);
    }
    if (v->orbit_until > 0 || (v->script_wait && !full_frame_shown) || now_s() < v->sleep_until)
        return 0;
    v->script_wait = 0;
    while (*v->script) {
        char cmd[256];
        size_t n = strcspn(v->script, ";");
        if (n >= sizeof cmd)
            return script_fail(v, "'%.40s...': %s", v->script, "too long a command");
        snprintf(cmd, sizeof cmd, "%.*s", (int)n, v->script);
        v->script += n + (v->script[n] == ';');
        const int next = run_command(v, cmd);
        if (next != GO_ON)
            return next != YIELD;
    }
    return 0;
}

/* ---- the frame ------------------------------------------------------------------ */

static void scene_now(const viewer *v, int w, int h, nb_scene *s)
{
    *s = v->c.scene;
    nb_scene d;
    nb_scene_defaults(&d, v->mode);
    if (v->mode != v->c.scene.mode) { /* a stage key: that stage's coefficients */
        memcpy(s->absorption, d.absorption, sizeof d.absorption);
        memcpy(s->scattering, d.scattering, sizeof d.scattering);
    }
    s->volume = v->vol;
    s->mode = v->mode;
    s->steps = v->steps, s->light_steps = v->lsteps;
    s->light = v->light;
    s->width = w, s->height = h;
    s->yaw = v->yaw, s->pitch = v->pitch, s->distance = v->distance;
    if (v->light_t != 0)
        nb_light_dir_at(v->light_t, s->light_dir);
}

/* What the overlay says of the frame on screen. */
typedef struct shown {
    double ms;
    int scale, passes, max_passes, block; /* scale 0: temporal, K block */
} shown;

/* The newest frame's 8 bits (the render thread made them) into px8,
 * the window's size (after a resize, the frame's nearest pixels until the
 * next frame).  Under the lock; marks the frame shown. */
static shown copy_frame(viewer *v, int fw, int fh)
{
    shared *sh = &v->sh;
    pthread_mutex_lock(&sh->lock);
    const int iw = sh->img8_w, ih = sh->img8_h;
    if (sh->img8 && iw == fw && ih == fh)
        memcpy(v->px8, sh->img8, (size_t)fw * fh * 4);
    else
        for (int y = 0; sh->img8 && y < fh; y++)
            for (int x = 0; x < fw; x++)
                memcpy(v->px8 + 4 * ((size_t)y * fw + x),
                       sh->img8 + 4 * ((size_t)((long)y * ih / fh) * iw + (long)x * iw / fw), 4);
    const shown f = { sh->img_ms, sh->img_scale, sh->img_passes, sh->max_passes, sh->img_block };
    sh->shown_gen = sh->img_gen;
    pthread_cond_signal(&sh->wake); /* the render thread may wait for this to refine */
    pthread_mutex_unlock(&sh->lock);
    return f;
}

/* The overlay's line (the frame's time, the stage, N, M, the light path,
 * the kernel, threads, preview and passes) and the help's lines. */
static void draw_overlay(viewer *v, int fw, int fh, const shown *f)
{
    char line[200];
    char pass[32] = "";
    if (f->passes > 1 || (f->scale == 1 && f->max_passes > 1))
        snprintf(pass, sizeof pass, "  PASS %d/%d", f->passes,
                 f->max_passes > f->passes ? f->max_passes : f->passes);
    char mode[32] = "";
    if (f->scale == 0)
        snprintf(mode, sizeof mode, "  TEMPORAL K %d", f->block);
    else if (f->scale > 1)
        snprintf(mode, sizeof mode, "  PREVIEW 1/%d", f->scale);
    char path[16];
    snprintf(path, sizeof path, "%s", nb_light_path_name(v->light));
    for (char *c = path; *c; c++) /* the overlay's font is capitals */
        *c = (char)toupper((unsigned char)*c);
    snprintf(line, sizeof line,
             "%.1f MS  %.0f FPS  STAGE %d  N %d  M %d  LIGHT %s  %s  "
             "%d THREADS%s%s",
             f->ms, v->fps, v->mode, v->steps, v->lsteps, path, nb_renderer_kernel_name(v->r),
             nb_renderer_threads(v->r), mode, pass);
    nb_report_text8(v->px8, fw, fh, 6, 6, line, 2, 0);
    if (!v->help)
        return;
    static const char *const lines[] = {
        "UP/DOWN ZOOM   A/D YAW   W/S PITCH   DRAG ORBIT   WHEEL ZOOM",
        "1-7 STAGE   [ ] HALVE/DOUBLE N   , . HALVE/DOUBLE M   L LIGHT PATH",
        "SPACE PAUSE LIGHT   P/E SAVE PNG/EXR   O OVERLAY   H HELP   ESC QUIT",
        "T TEMPORAL FRAMES OR PREVIEWS WHILE MOVING",
    };
    for (int i = 0; i < 4; i++)
        nb_report_text8(v->px8, fw, fh, 6, 24 + 16 * i, lines[i], 2, 0);
}

/* The newest frame, and the overlay, onto the window (display.c). */
static void blit(viewer *v, int fw, int fh)
{
    if (!(v->px8 = nb_display_frame(v->display, fw, fh)))
        return;
    v->px_w = fw, v->px_h = fh;
    const shown f = copy_frame(v, fw, fh);
    if (v->overlay || v->help)
        draw_overlay(v, fw, fh, &f);
    nb_display_present(v->display);
}

/* Stops the frame in progress if it is a full frame or a pass (lock
 * held): a preview is short, and cancelling those while the camera moves
 * would show nothing.  The render thread clears the flag under the lock
 * when it takes its next request, so a cancel is never lost or stale. */
static void cancel_frame(viewer *v, int previews_too)
{
    if (v->sh.busy == 1 || v->sh.busy == -1 || (previews_too && v->sh.busy))
        nb_renderer_cancel(v->r, 1);
}

static void post(viewer *v, const nb_scene *s, int scale)
{
    shared *sh = &v->sh;
    pthread_mutex_lock(&sh->lock);
    sh->want_at = now_s();
    if (!nb_scene_equal(&sh->want, s) || sh->want_scale != scale) {
        sh->want = *s;
        sh->want_scale = scale;
        sh->want_gen++;
        sh->error.msg[0] = '\0';
        cancel_frame(v, 0);
    }
    pthread_cond_signal(&sh->wake); /* (also a request now fresh: render_main) */
    pthread_mutex_unlock(&sh->lock);
}

static const char view_usage[] =
    "usage: nimbus view [render's scene options] [--passes K] [--temporal on|off]\n"
    "                   [--script CMDS]\n"
    "\n"
    "An interactive window on the scene; H in the window lists the keys.  Its\n"
    "light path is the deep map unless --light says (the L key cycles them).\n"
    "  --temporal on|off  while the camera or the light moves, temporal frames\n"
    "                  (on, the default: one pixel of each KxK block, K 1 to 4\n"
    "                  rendered fresh at full size, the rest from the fresh\n"
    "                  pixels and, while the box moves under 8 pixels a frame,\n"
    "                  the earlier frames) or previews at 1/2 or 1/4 of the size\n"
    "                  (off); the T key switches\n"
    "  --passes K      once still, refine the frame with up to K passes of the\n"
    "                  progressive sequence (default 64; 1: no refinement); after\n"
    "                  K passes the frame is nimbus render --spp K's\n"
    "  --script CMDS   commands for tests and measurements, ';'-separated:\n"
    "                  pause, overlay=off, key=GLFW_KEY, yaw=DEG, pitch=DEG,\n"
    "                  distance=D, resize=WxH, wait (for the full frame),\n"
    "                  screenshot=FILE.png, orbit=SECONDS, report, passes=K,\n"
    "                  wait-passes (for the full frame with K passes), sleep=SECONDS,\n"
    "                  record=DIR (every frame shown from then on as DIR/frame-N.exr,\n"
    "                  each one's scene as nimbus render options in DIR/cameras.txt),\n"
    "                  quit; a command that fails ends the viewer with status 1\n"
    "\nThe scene options, as for nimbus render (-o, --trace and --cost-map do\n"
    "nothing here):\n\n";

/* The viewer's own option, then render's scene options: as nb_cli_parse. */
static int parse_args(viewer *v, int argc, char **argv)
{
    char **args = calloc((size_t)argc + 1, sizeof *args);
    if (!args)
        return 1;
    int n = 0;
    for (int i = 0; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h"))
            fputs(view_usage, stdout);
        if ((!strcmp(argv[i], "--script") || !strcmp(argv[i], "--passes") ||
             !strcmp(argv[i], "--temporal")) &&
            i + 1 >= argc) {
            fprintf(stderr, "nimbus view: option '%s' needs a value\n", argv[i]);
            free(args);
            return 2;
        }
        if (!strcmp(argv[i], "--script")) {
            v->script = argv[++i];
            if (!*v->script) {
                fprintf(stderr, "nimbus view: --script: an empty script (leave the option out "
                                "to use the window by hand)\n");
                free(args);
                return 2;
            }
        } else if (!strcmp(argv[i], "--temporal")) {
            const char *a = argv[++i];
            if (strcmp(a, "on") && strcmp(a, "off")) {
                fprintf(stderr, "nimbus view: --temporal: '%s' is not on or off\n", a);
                free(args);
                return 2;
            }
            v->sh.temporal = !strcmp(a, "on");
        } else if (!strcmp(argv[i], "--passes")) {
            double k = 0;
            const char *end = nb_cli_number(argv[++i], 1, &k);
            if (*end || end == argv[i] || k < 1 || k > NB_SPP_MAX) {
                fprintf(stderr, "nimbus view: --passes: '%s' is not 1..%d\n", argv[i], NB_SPP_MAX);
                free(args);
                return 2;
            }
            v->sh.max_passes = (int)k;
        } else {
            args[n++] = argv[i];
        }
    }
    static const nb_cli_voice voice = { .prog = "nimbus view", .help = "nimbus view --help" };
    int rc = nb_cli_parse(n, args, &voice, &v->c);
    free(args);
    v->c.open.light_paths = 0; /* keys change the light path and turn it: any */
    memset(v->c.open.light_dir, 0, sizeof v->c.open.light_dir);
    return rc;
}

/* The volume, the renderer, the window and its callbacks. */
static int open_viewer(viewer *v)
{
    int rc = nb_cli_load_volume(&v->c.voice, v->c.volume, &v->c.open, &v->vol);
    if (!rc) /* the controls orbit the box's centre, as render's camera does */
        rc = nb_cli_frame(&v->c, v->vol);
    if (!rc)
        rc = nb_cli_load_ao(&v->c, &v->ao);
    if (rc)
        return rc;
    nb_err err;
    nb_renderer_desc rd = { .threads = v->c.threads, .tile = v->c.tile, .kernel = v->c.kernel };
    if (nb_renderer_create(&rd, &v->r, &err) != NB_OK) {
        fprintf(stderr, "nimbus view: %s\n", err.msg);
        return 2;
    }
    if (!glfwInit()) {
        const char *msg = NULL;
        glfwGetError(&msg);
        fprintf(stderr,
                "nimbus view: cannot open a window (%s); is DISPLAY set? "
                "Under no display, try xvfb-run\n",
                msg ? msg : "no display");
        return 1;
    }
    v->glfw = 1;
    /* an X11 window takes frames without OpenGL (display.c), unless
     * NIMBUS_VIEW_GL is set (for measuring) */
    const char *gl = getenv("NIMBUS_VIEW_GL");
    const int x11 = !(gl && *gl) && nb_display_x11();
    if (x11)
        glfwWindowHint(GLFW_CLIENT_API, GLFW_NO_API);
    v->win = glfwCreateWindow(v->c.scene.width, v->c.scene.height, "nimbus", NULL, NULL);
    if (!v->win) {
        fprintf(stderr, "nimbus view: cannot create a window%s\n", x11 ? "" : " with OpenGL");
        return 1;
    }
    if (!x11) {
        glfwMakeContextCurrent(v->win);
        glfwSwapInterval(0);
    }
    if (!(v->display = nb_display_open(v->win, x11))) {
        fprintf(stderr, "nimbus view: out of memory\n");
        return 1;
    }
    glfwSetWindowUserPointer(v->win, v);
    glfwSetKeyCallback(v->win, on_key);
    glfwSetMouseButtonCallback(v->win, on_button);
    glfwSetCursorPosCallback(v->win, on_cursor);
    glfwSetScrollCallback(v->win, on_scroll);
    v->yaw = v->c.scene.yaw, v->pitch = v->c.scene.pitch, v->distance = v->c.scene.distance;
    v->mode = v->c.scene.mode, v->steps = v->c.scene.steps, v->lsteps = v->c.scene.light_steps;
    /* the light path: --light's, else the deep map, measured the fastest
     * of the three at the defaults and the nearest the converged image
     * (README, "nimbus view") */
    v->light = nb_cli_light_given(&v->c) ? v->c.scene.light : NB_LIGHT_DEEP;
    v->overlay = 1;
    pthread_mutex_init(&v->sh.lock, NULL);
    pthread_cond_init(&v->sh.wake, NULL);
    v->sync = 1;
    if (pthread_create(&v->thread, NULL, render_main, v) != 0) {
        fprintf(stderr, "nimbus view: cannot start the render thread\n");
        return 1;
    }
    v->running = 1;
    return 0;
}

/* The last full frame's time (the render thread writes it). */
static double full_frame_ms(viewer *v)
{
    pthread_mutex_lock(&v->sh.lock);
    const double ms = v->sh.full_ms;
    pthread_mutex_unlock(&v->sh.lock);
    return ms;
}

/* The script's measured turn (orbit=SECONDS), as if D were held. */
static void orbit(viewer *v, double t, double dt)
{
    if (v->orbit_until <= 0)
        return;
    if (t < v->orbit_until) {
        v->yaw += 2 * dt;
        v->last_input = t;
        return;
    }
    double secs = t - v->orbit_start;
    char mode[32];
    if (v->orbit_scale == 0)
        snprintf(mode, sizeof mode, "temporal K %d", v->orbit_block);
    else
        snprintf(mode, sizeof mode, "preview 1/%d", v->orbit_scale);
    const int n = v->orbit_frames ? v->orbit_frames : 1;
    printf("moving: %d frames in %.2f s = %.1f fps shown, %s (mean K %.2f, %.1f ms a frame's "
           "render), last full frame %.1f ms; main thread blitting (%s) %.1f ms a frame (%.0f%% of "
           "one core)\n",
           v->orbit_frames, secs, v->orbit_frames / secs, mode, v->orbit_blocks / n,
           v->orbit_ms / n, full_frame_ms(v), nb_display_kind(v->display),
           1e3 * v->orbit_blit_s / n, 100 * v->orbit_blit_s / secs);
    v->orbit_until = 0;
    v->script_wait = 1;
}

/* Shows the newest frame if there is one (or the current one again when
 * the script waits for it: a screenshot reads the frame just drawn) and
 * runs the script.  Returns 1 to quit; *fresh says a new frame was shown. */
static int show(viewer *v, const nb_scene *s, int fw, int fh, int *fresh)
{
    pthread_mutex_lock(&v->sh.lock);
    *fresh = v->sh.img_gen != v->sh.shown_gen;
    /* the full frame of exactly the current state is on hand (wait-passes:
     * with every pass asked for) */
    int full_now = v->sh.img && v->sh.img_scale == 1 && nb_scene_equal(&v->sh.img_scene, s) &&
                   (v->script_wait != 2 || v->sh.img_passes >= v->sh.max_passes);
    const int scale = v->sh.img_scale, block = v->sh.img_block;
    const double ms = v->sh.img_ms;
    pthread_mutex_unlock(&v->sh.lock);
    if (!*fresh && !(full_now && v->script_wait))
        return v->script_wait ? 0 : script_step(v, 0);
    if (*fresh) {
        double ft = now_s();
        v->orbit_frames++;
        v->orbit_scale = scale;
        v->orbit_block = block;
        v->orbit_ms += ms;
        v->orbit_blocks += scale == 0 ? block : 1;
        v->fps = v->fps_t > 0 ? 1.0 / fmax(ft - v->fps_t, 1e-6) : 0;
        v->fps_t = ft;
    }
    double b0 = now_s();
    blit(v, fw, fh);
    if (v->orbit_until > 0)
        v->orbit_blit_s += now_s() - b0;
    if (*fresh && v->cameras && record_frame(v))
        return 1;
    return script_step(v, full_now); /* (a screenshot reads the frame just put) */
}

/* The main thread's loop: input, camera and light, requests, blits. */
static void run(viewer *v)
{
    int quit = script_step(v, 0); /* the script's set-up runs before the light moves */
    double last = now_s();
    int idle = 0;
    while (!glfwWindowShouldClose(v->win) && !quit) {
        /* still: sleep until input (a finished frame posts an empty event) */
        glfwWaitEventsTimeout(idle ? 0.5 : 1.0 / 120);
        double t = now_s(), dt = t - last;
        last = t;
        held_keys(v, dt);
        orbit(v, t, dt);
        /* the light holds still while the script waits for a full frame */
        const int lit = !v->paused && !v->script_wait;
        if (lit)
            v->light_t += dt;
        int moving = t - v->last_input < 0.15 || lit;
        int fw, fh;
        glfwGetFramebufferSize(v->win, &fw, &fh);
        nb_scene s;
        scene_now(v, fw > 0 ? fw : 1, fh > 0 ? fh : 1, &s);
        /* moving: a temporal frame, or a preview's scale: about 30 ms at
         * the last full frame's cost */
        double full = full_frame_ms(v);
        pthread_mutex_lock(&v->sh.lock);
        const int temporal = v->sh.temporal;
        pthread_mutex_unlock(&v->sh.lock);
        post(v, &s, !moving ? 1 : temporal ? 0 : full > 120 ? 4 : full > 30 ? 2 : 1);
        int fresh;
        quit = show(v, &s, fw, fh, &fresh);
        idle = !moving && !fresh && !v->script;
    }
}

/* Undoes what open_viewer did, however far it got. */
static void close_viewer(viewer *v)
{
    if (v->running) {
        pthread_mutex_lock(&v->sh.lock);
        v->sh.quit = 1;
        cancel_frame(v, 1); /* Esc does not wait for the frame */
        pthread_cond_signal(&v->sh.wake);
        pthread_mutex_unlock(&v->sh.lock);
        pthread_join(v->thread, NULL);
    }
    if (v->sync) {
        pthread_cond_destroy(&v->sh.wake);
        pthread_mutex_destroy(&v->sh.lock);
    }
    if (v->cameras)
        fclose(v->cameras);
    nb_display_close(v->display); /* (its X11 resources before the window) */
    if (v->win)
        glfwDestroyWindow(v->win);
    if (v->glfw)
        glfwTerminate();
    free(v->sh.img);
    free(v->sh.img8);
    nb_renderer_destroy(v->r);
    nb_volume_destroy(v->vol);
    nb_volume_destroy(v->ao);
    free(v);
}

const char *nb_viewer_glfw_version(void) { return glfwGetVersionString(); }

int nb_viewer_main(int argc, char **argv)
{
    viewer *v = calloc(1, sizeof *v);
    if (!v)
        return 1;
    v->sh.max_passes = 64;
    v->sh.temporal = 1;
    int rc = parse_args(v, argc, argv);
    nb_output_handle_signals(); /* a save cut short leaves no temporary behind */
    if (rc == 0 && (rc = open_viewer(v)) == 0)
        run(v);
    if (rc == 0 && v->script_failed)
        rc = 1;
    close_viewer(v);
    return rc < 0 ? 0 : rc;
}
