/* report.c: what the command line and perf/ write besides frames: a
 * frame's tile trace as Chrome trace-event JSON (Perfetto and
 * chrome://tracing open it), heat maps with a labelled colour scale, and a
 * progress bar.  Clients of nimbus.h; any thread may call the progress
 * function, everything else is for one thread. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "report.h"

int nb_report_trace(nb_output *o, const nb_tile_event *ev, const int *proc, int n, int workers,
                    const char *title, nb_err *err)
{
    FILE *f = nb_output_stream(o, err);
    if (!f)
        return -1;
    int procs = 1;
    for (int i = 0; proc && i < n; i++)
        procs = proc[i] >= procs ? proc[i] + 1 : procs;
    fprintf(f,
            "{\"displayTimeUnit\": \"ms\", \"otherData\": {\"frame\": \"%s\"},\n"
            "\"traceEvents\": [\n",
            title);
    for (int p = 0; p < procs; p++) {
        char name[32] = "nimbus frame";
        if (proc)
            snprintf(name, sizeof name, "rank %d", p);
        fprintf(f,
                "%s{\"name\": \"process_name\", \"ph\": \"M\", \"pid\": %d, \"tid\": 0, "
                "\"args\": {\"name\": \"%s\"}}",
                p ? ",\n" : "", p + 1, name);
        for (int w = 0; w < workers; w++)
            fprintf(f,
                    ",\n{\"name\": \"thread_name\", \"ph\": \"M\", \"pid\": %d, "
                    "\"tid\": %d, \"args\": {\"name\": \"nb-worker-%d\"}}",
                    p + 1, w, w);
    }
    for (int i = 0; i < n; i++)
        fprintf(f,
                ",\n{\"name\": \"tile %d\", \"cat\": \"tile\", \"ph\": \"X\", \"pid\": %d, "
                "\"tid\": %d, \"ts\": %.3f, \"dur\": %.3f, "
                "\"args\": {\"x\": %d, \"y\": %d, \"w\": %d, \"h\": %d}}",
                ev[i].tile, (proc ? proc[i] : 0) + 1, ev[i].worker, ev[i].start_us,
                ev[i].end_us - ev[i].start_us, ev[i].x, ev[i].y, ev[i].w, ev[i].h);
    fprintf(f, "\n]}\n");
    return 0; /* nb_output_commit finds any failed write */
}

/* A perceptual ramp (after matplotlib's "inferno"), 0..1. */
static void ramp(double t, float rgb[3])
{
    static const float k[5][3] = { { 0.001f, 0.000f, 0.014f },
                                   { 0.258f, 0.039f, 0.406f },
                                   { 0.578f, 0.148f, 0.404f },
                                   { 0.865f, 0.317f, 0.226f },
                                   { 0.988f, 0.998f, 0.645f } };
    t = t < 0 || isnan(t) ? 0 : t > 1 ? 1 : t;
    int i = t >= 1 ? 3 : (int)(t * 4);
    double w = t * 4 - i;
    for (int c = 0; c < 3; c++)
        rgb[c] = (float)(k[i][c] + w * (k[i + 1][c] - k[i][c]));
}

/* A 3x5 font: digits, capitals and a little punctuation (rows top to
 * bottom, 3 bits each), for scales and the viewer's overlay. */
static const char *glyph(char ch)
{
    static const char set[] = "0123456789.-+eABCDEFGHIJKLMNOPQRSTUVWXYZ /:=()%,[]";
    static const char *const g[] = {
        "111101101101111", "010110010010111", "111001111100111", "111001111001111",
        "101101111001001", "111100111001111", "111100111101111", "111001001001001",
        "111101111101111", "111101111001111", "000000000000010", "000000111000000",
        "000010111010000", "111100111100111", "010101111101101", "110101110101110",
        "011100100100011", "110101101101110", "111100110100111", "111100110100100",
        "011100101101011", "101101111101101", "111010010010111", "001001001101010",
        "101101110101101", "100100100100111", "101111101101101", "111101101101101",
        "010101101101010", "110101110100100", "010101101110011", "110101110101101",
        "011100010001110", "111010010010010", "101101101101111", "101101101101010",
        "101101101111101", "101101010101101", "101101010010010", "111001010100111",
        "000000000000000", "001001010100100", "000010000010000", "000111000111000",
        "010100100100010", "010001001001010", "101001010100101", "000000000010100",
        "110100100100110", "011001001001011"
    };
    if (ch >= 'a' && ch <= 'z')
        ch = (char)(ch - 'a' + 'A');
    const char *p = ch ? strchr(set, ch) : NULL;
    return p ? g[p - set] : NULL;
}

/* Calls put(ctx, x, y) for every lit pixel of s drawn at (x, y), scaled. */
static void paint(const char *s, int x, int y, int scale, void (*put)(void *, int, int), void *ctx)
{
    for (; *s; s++, x += 4 * scale) {
        const char *gl = glyph(*s);
        for (int r = 0; gl && r < 5; r++)
            for (int c = 0; c < 3; c++)
                if (gl[r * 3 + c] == '1')
                    for (int dy = 0; dy < scale; dy++)
                        for (int dx = 0; dx < scale; dx++)
                            put(ctx, x + c * scale + dx, y + r * scale + dy);
    }
}

typedef struct canvas {
    float *f;   /* float RGBA, top row first, or */
    uint8_t *b; /* 8-bit RGBA, bottom row first if bottom_up */
    int w, h, bottom_up;
} canvas;

static void put_pixel(void *ctx, int x, int y)
{
    const canvas *c = ctx;
    if (x < 0 || x >= c->w || y < 0 || y >= c->h)
        return;
    size_t i = 4 * ((size_t)(c->bottom_up ? c->h - 1 - y : y) * c->w + x);
    if (c->f)
        c->f[i] = c->f[i + 1] = c->f[i + 2] = 1.0f;
    else
        memset(c->b + i, 255, 3);
}

static void text(float *img, int w, int h, int x, int y, const char *s, int scale)
{
    canvas c = { img, NULL, w, h, 0 };
    paint(s, x, y, scale, put_pixel, &c);
}

void nb_report_text8(uint8_t *rgba, int w, int h, int x, int y, const char *s, int scale,
                     int bottom_up)
{
    /* a dark band behind the text keeps it legible on any image */
    int len = (int)strlen(s), x1 = x + 4 * scale * len, y1 = y + 6 * scale;
    for (int py = y - scale; py < y1; py++)
        for (int px = x - scale; px < x1; px++)
            if (px >= 0 && px < w && py >= 0 && py < h)
                for (int c = 0; c < 3; c++)
                    rgba[4 * ((size_t)(bottom_up ? h - 1 - py : py) * w + px) + c] /= 3;
    canvas c = { NULL, rgba, w, h, bottom_up };
    paint(s, x, y, scale, put_pixel, &c);
}

int nb_report_heatmap(nb_output *o, const float *v, int w, int h, double vmax, nb_err *err)
{
    const char *path = nb_output_path(o);
    const int bar = 14, margin = 6, labels = 4 * 3 * 9, W = w + margin + bar + margin + labels;
    const int H = h > 64 ? h : 64;
    float *img = calloc((size_t)W * H * 4, sizeof *img);
    if (!img) {
        snprintf(err->msg, sizeof err->msg, "%s: out of memory", path);
        return -1;
    }
    for (size_t i = 0; i < (size_t)W * H; i++)
        img[4 * i + 3] = 1.0f;
    double top = vmax > 0 ? vmax : 1;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            ramp(v[(size_t)y * w + x] / top, img + 4 * ((size_t)y * W + x));
    for (int y = 0; y < H; y++)
        for (int x = 0; x < bar; x++)
            ramp(1.0 - (double)y / (H - 1), img + 4 * ((size_t)y * W + w + margin + x));
    char num[32];
    snprintf(num, sizeof num, "%.3g", top);
    text(img, W, H, w + margin + bar + margin, 0, num, 3);
    text(img, W, H, w + margin + bar + margin, H - 15, "0", 3);
    nb_status s = nb_image_write_to(o, W, H, img, err);
    free(img);
    return s == NB_OK ? 0 : -1;
}

/* ---- progress ---------------------------------------------------------- */

void nb_progress_start(nb_progress *p, const char *what, int enabled)
{
    memset(p, 0, sizeof *p);
    pthread_mutex_init(&p->lock, NULL);
    snprintf(p->what, sizeof p->what, "%s", what);
    p->enabled = enabled && isatty(STDERR_FILENO);
    p->start = p->last = nb_clock_ms() / 1e3;
}

void nb_progress_update(void *user, double done, double total)
{
    nb_progress *p = user;
    if (!p->enabled)
        return;
    double t = nb_clock_ms() / 1e3;
    pthread_mutex_lock(&p->lock);
    /* Only work that takes more than a second shows a bar; ten updates a
     * second at most. */
    if (t - p->start > 1.0 && (t - p->last > 0.1 || done >= total)) {
        double share = total > 0 ? fmin(fmax(done / total, 0), 1) : 0;
        int filled = (int)(30 * share);
        double left = share > 0 ? (t - p->start) * (1 - share) / share : 0;
        fprintf(stderr, "\r%s [%.*s%*s] %3d%%  %.1f s, about %.0f s left  ", p->what, filled,
                "==============================", 30 - filled, "", (int)(100 * share), t - p->start,
                left);
        p->last = t;
        p->shown = 1;
    }
    pthread_mutex_unlock(&p->lock);
}

void nb_progress_end(nb_progress *p)
{
    if (p->shown)
        fputc('\n', stderr);
    pthread_mutex_destroy(&p->lock);
}

/* The scattered light of a stage 5 or 6 pixel: RGB less the background
 * seen through, B (1 - alpha), summed over the channels. */
static double scattered(const float *px, const double B[3])
{
    double l = 0;
    for (int c = 0; c < 3; c++)
        l += px[c] - B[c] * (1 - px[3]);
    return l;
}

double nb_report_scattered_error(const nb_scene *sc, const float *a, const float *ref, int npx,
                                 double *within2)
{
    double sum = 0;
    long n = 0, close = 0;
    for (int i = 0; i < npx; i++) {
        double want = scattered(ref + 4 * i, sc->background);
        if (!(want > 1e-3))
            continue;
        double rel = fabs(scattered(a + 4 * i, sc->background) - want) / want;
        sum += rel;
        close += rel <= 0.02;
        n++;
    }
    if (within2)
        *within2 = n ? (double)close / n : NAN;
    return n ? sum / n : NAN;
}
