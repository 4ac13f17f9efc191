/* sweep.c: nimbus-sweep, the speed/accuracy trade, measured.
 *
 * For one volume, stage, camera and image size:
 * 1. A converged reference.  The step counts come from a search: N doubles
 *    (M fixed) until the image changes by less than --tol (max abs, over
 *    RGB) between N and 2N; then M the same way.  The search uses the fast
 *    float kernel, which stays within 2e-7 of the double reference at any
 *    N (docs/extremes.md); the reference image itself is then rendered
 *    once with the double kernel at the counts found.  --ref-n / --ref-m
 *    skip the search.
 * 2. A sweep over N x M (and over --lod settings at the default N and M):
 *    per point, ms per frame (median, min, max of --runs), samples per
 *    second, max abs error, RMS error and PSNR against the reference.
 * 3. sweep.csv, sweep.gp and sweep.png (gnuplot: RMS error against frame
 *    time, each point labelled N/M, the Pareto front drawn), and
 *    heatmap.png, the error image of the --heatmap point.
 * With --scaling it prints instead how cost grows: frame time against
 * pixels, N and M (each with the least-squares line ms = a + b x and its
 * R^2), and one against two threads.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

extern char **environ;

#include "cli.h"
#include "report.h"
#include "sweep.h"

static const char usage[] =
    "usage: nimbus-sweep [options] [nimbus render's scene options]\n"
    "\n"
    "nimbus render's options set the scene every point shares (--volume, --mode,\n"
    "--kernel, --threads, --composite, --absorption, --yaw, --min-transmittance,\n"
    "--ambient-occlusion, ...; see nimbus render --help); physical compositing also\n"
    "gets the scattered light's mean relative error and share within 2% (stages 5-6).\n"
    "The sweep's own:\n"
    "  --size WxH       image size (default 320x240)\n"
    "  --runs R         frames per point; the median is reported (default 5)\n"
    "  --n LIST         view steps to sweep (default 8,16,32,64,128,256)\n"
    "  --m LIST         light steps to sweep (default 4,8,16,32)\n"
    "  --lod LIST       shadow levels of detail to sweep at N=64 M=16 (default 0,1,2)\n"
    "  --spp LIST       passes per pixel: the N x M sweep again for each (default 1)\n"
    "  --light LIST     stages 5-7: light paths, e.g. march,volume,deep (default march):\n"
    "                   the sweep again for each (deep: the N sweep, one M)\n"
    "  --tol T          convergence: max abs change between N and 2N (default 1e-3)\n"
    "  --ref-n N, --ref-m M   the reference's step counts (skips the search)\n"
    "  --heatmap N/M    the point whose error image is drawn (default 64/16)\n"
    "  --out DIR        where sweep.csv, sweep.png and heatmap.png go (default .)\n"
    "  --scaling        print cost growth tables instead of sweeping\n";

typedef struct sweep {
    nb_volume *vol;
    nb_scene base;
    const char *kernel;
    int threads, runs;
    float *ref, *img;
} sweep;

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Renders sc with kernel; times[] gets `runs` frame times.  0 on success. */
static int frame(const nb_scene *sc, const char *kernel, int threads, int runs, float *px,
                 double *times, nb_frame_stats *fs)
{
    nb_renderer_desc d = { .threads = threads, .kernel = kernel };
    nb_renderer *r;
    nb_err err;
    if (nb_renderer_create(&d, &r, &err) != NB_OK) {
        fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
        return -1;
    }
    nb_progress bar;
    nb_progress_start(&bar, kernel, 1);
    nb_render_extras ex = { .progress = nb_progress_update, .progress_user = &bar };
    for (int i = 0; i < runs; i++) {
        if (nb_render_ex(r, sc, px, &ex, &err) != NB_OK) {
            fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
            nb_renderer_destroy(r);
            return -1;
        }
        nb_renderer_stats(r, fs);
        if (times)
            times[i] = fs->ms;
    }
    nb_progress_end(&bar);
    nb_renderer_destroy(r);
    return 0;
}

typedef struct errors {
    double max, rms, psnr;
    double mre, within2; /* stages 5-6, physical: the scattered light's mean
                            relative error over the cloud's pixels, and the
                            share of them within 2% (NAN otherwise)         */
} errors;

/* The cloud's pixels: those where the reference scatters light. */
static void scattered_errors(const nb_scene *sc, const float *a, const float *ref, int npx,
                             errors *e)
{
    e->mre = e->within2 = NAN;
    if (sc->composite != NB_COMPOSITE_PHYSICAL || !nb_stage_scatters(sc->mode) ||
        nb_stage_chromatic(sc->mode))
        return;
    e->mre = nb_report_scattered_error(sc, a, ref, npx, &e->within2);
}

/* Against the reference, over the RGB of every pixel. */
static errors compare(const float *a, const float *ref, int npx, float *heat)
{
    errors e = { 0, 0, 0, NAN, NAN };
    double sq = 0;
    for (int i = 0; i < npx; i++) {
        double m = 0;
        for (int c = 0; c < 3; c++) {
            double d = fabs((double)a[4 * i + c] - ref[4 * i + c]);
            sq += d * d;
            m = d > m ? d : m;
        }
        e.max = m > e.max ? m : e.max;
        if (heat)
            heat[i] = (float)m;
    }
    e.rms = sqrt(sq / (3.0 * npx));
    e.psnr = e.rms > 0 ? 20 * log10(1.0 / e.rms) : INFINITY;
    return e;
}

static double max_change(const float *a, const float *b, int npx)
{
    return compare(a, b, npx, NULL).max;
}

/* Doubles the step count *n (N or M) until the image changes by < tol. */
static int converge(sweep *sw, nb_scene *sc, int *n, int cap, double tol, const char *what)
{
    int npx = sc->width * sc->height;
    nb_frame_stats fs;
    if (frame(sc, sw->kernel, sw->threads, 1, sw->img, NULL, &fs))
        return -1;
    for (;;) {
        memcpy(sw->ref, sw->img, (size_t)npx * 4 * sizeof *sw->img);
        int was = *n;
        *n *= 2;
        if (frame(sc, sw->kernel, sw->threads, 1, sw->img, NULL, &fs))
            return -1;
        double ch = max_change(sw->img, sw->ref, npx);
        printf("  %s %6d -> %6d: max change %.2e\n", what, was, *n, ch);
        if (ch < tol) {
            *n = was;
            return 0;
        }
        if (*n >= cap) {
            printf("  %s: not converged by %d; using it\n", what, *n);
            return 0;
        }
    }
}

typedef struct point {
    int n, m, spp;
    nb_light_path light;
    double lod, ms, ms_min, ms_max, gsps;
    errors e;
    int pareto;
} point;

static int measure(sweep *sw, int n, int m, double lod, int spp, nb_light_path light, point *p)
{
    nb_scene sc = sw->base;
    sc.steps = n, sc.light_steps = m, sc.shadow_lod = lod, sc.spp = spp, sc.light = light;
    double t[64];
    nb_frame_stats fs;
    if (frame(&sc, sw->kernel, sw->threads, sw->runs, sw->img, t, &fs))
        return -1;
    qsort(t, (size_t)sw->runs, sizeof t[0], cmp);
    *p = (point){ n,
                  m,
                  spp,
                  light,
                  lod,
                  t[sw->runs / 2],
                  t[0],
                  t[sw->runs - 1],
                  (fs.view_samples + fs.light_samples) / (t[sw->runs / 2] * 1e6),
                  compare(sw->img, sw->ref, sc.width * sc.height, NULL),
                  0 };
    scattered_errors(&sc, sw->img, sw->ref, sc.width * sc.height, &p->e);
    return 0;
}

static void mark_pareto(point *p, int n)
{
    for (int i = 0; i < n; i++) {
        p[i].pareto = 1;
        for (int j = 0; j < n; j++)
            if (j != i && p[j].ms <= p[i].ms && p[j].e.rms <= p[i].e.rms &&
                (p[j].ms < p[i].ms || p[j].e.rms < p[i].e.rms))
                p[i].pareto = 0;
    }
}

/* s as the inside of a gnuplot single-quoted string: ' doubled, and every
 * control character (a newline would end the string and the command, and
 * what follows it would run) a space.  Only titles go through it: gnuplot
 * is given no file name a user chose (run_gnuplot). */
static void gp_quote(const char *s, char *out, size_t cap)
{
    size_t n = 0;
    for (; *s && n + 2 < cap; s++) {
        const unsigned char c = (unsigned char)*s;
        if (c == '\'')
            out[n++] = '\'';
        out[n++] = c < 0x20 || c == 0x7f ? ' ' : (char)c;
    }
    out[n] = '\0';
}

/* Opens one of the sweep's files for writing (whole or not at all). */
static FILE *open_out(const char *path, nb_output **o)
{
    nb_err err;
    FILE *f = nb_output_begin(path, o, &err) == NB_OK ? nb_output_stream(*o, &err) : NULL;
    if (!f) {
        fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
        nb_output_discard(*o);
        *o = NULL;
    }
    return f;
}

static int close_out(nb_output *o)
{
    nb_err err;
    if (nb_output_commit(o, &err) == NB_OK)
        return 0;
    fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
    return -1;
}

/* Runs gnuplot on sweep.gp in the folder dir, its plot into the file tmp
 * (the output's temporary).  No name a user chose reaches gnuplot, the
 * second interpreter: it runs in dir (the script's files are named there,
 * by nimbus) and writes to its descriptor 3, tmp opened here.  No shell.
 * 0 when it exits 0. */
static int run_gnuplot(const char *dir, const char *tmp)
{
    int fd = open(tmp, O_WRONLY | O_CLOEXEC);
    if (fd < 0)
        return -1;
    char *const argv[] = { "gnuplot", "-e", "out='/dev/fd/3'", "sweep.gp", NULL };
    posix_spawn_file_actions_t fa;
    pid_t pid;
    int ok = posix_spawn_file_actions_init(&fa) == 0;
    ok = ok && posix_spawn_file_actions_adddup2(&fa, fd, 3) == 0 &&
         posix_spawn_file_actions_addchdir_np(&fa, dir) == 0 &&
         posix_spawnp(&pid, "gnuplot", &fa, NULL, argv, environ) == 0;
    posix_spawn_file_actions_destroy(&fa);
    close(fd);
    if (!ok)
        return -1;
    int status;
    while (waitpid(pid, &status, 0) < 0)
        if (errno != EINTR)
            return -1;
    return WIFEXITED(status) && WEXITSTATUS(status) == 0 ? 0 : -1;
}

/* Whether the file at path is a whole PNG: its signature, and its last
 * chunk IEND (gnuplot exits 0 when its writes fail, a full disk leaving a
 * truncated plot). */
static int whole_png(const char *path)
{
    static const unsigned char sig[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
    static const unsigned char iend[12] = {
        0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xae, 0x42, 0x60, 0x82
    };
    unsigned char head[8], tail[12];
    FILE *f = fopen(path, "rb");
    int ok = f && fread(head, 1, 8, f) == 8 && !memcmp(head, sig, 8) &&
             fseek(f, -12, SEEK_END) == 0 && fread(tail, 1, 12, f) == 12 && !memcmp(tail, iend, 12);
    if (f)
        fclose(f);
    return ok;
}

/* sweep.gp and pareto.csv, then sweep.png by gnuplot (into a temporary
 * that is put in place when gnuplot succeeded and wrote a whole PNG). */
static int write_plot(const char *out_dir, const point *p, int n, const char *out_title)
{
    char title[600];
    gp_quote(out_title, title, sizeof title);
    char path[1100];
    snprintf(path, sizeof path, "%s/sweep.gp", out_dir);
    nb_output *go, *po;
    FILE *f = open_out(path, &go);
    if (!f)
        return -1;
    fprintf(f,
            "# nimbus-sweep's plot: gnuplot sweep.gp, in this folder\n"
            "set terminal pngcairo size 1000,700 font 'DejaVu Sans,11' noenhanced\n"
            "if (!exists('out')) out = 'sweep.png'\n"
            "set output out\n"
            "set title '%s'\nset xlabel 'frame time (ms, median)'\n"
            "set ylabel 'RMS error against the converged reference'\n"
            "set logscale xy\nset grid\nset key top right\n"
            "set datafile separator ','\n",
            title);
    /* The Pareto front: its points sorted by time, in a file of its own. */
    char front[1100];
    snprintf(front, sizeof front, "%s/pareto.csv", out_dir);
    FILE *pf = open_out(front, &po);
    if (!pf) {
        nb_output_discard(go);
        return -1;
    }
    int order[256], k = 0;
    for (int i = 0; i < n && k < 256; i++)
        if (p[i].pareto)
            order[k++] = i;
    for (int a = 1; a < k; a++)
        for (int b = a; b > 0 && p[order[b]].ms < p[order[b - 1]].ms; b--) {
            int t = order[b];
            order[b] = order[b - 1];
            order[b - 1] = t;
        }
    for (int i = 0; i < k; i++)
        fprintf(pf, "%.4f,%.6g\n", p[order[i]].ms, p[order[i]].e.rms);
    if (close_out(po) != 0) {
        nb_output_discard(go);
        return -1;
    }
    /* Each kind of point that the sweep has, its points and their labels
     * (gnuplot 5.4 crashes on labels with no valid point beside a series
     * that has some); column 15 is the light path: 0 march, 1 volume, 2
     * deep. */
    static const struct {
        const char *when, *style, *title, *label, *offset;
    } kinds[] = {
        { "$3==0&&$12==1&&$15==0", "pt 7 ps 1.2 lc rgb '#3060c0'", "N x M",
          "sprintf('%d/%d', int($1), int($2))", "0.6,0.6" },
        { "$12>1&&$15==0", "pt 9 ps 1.3 lc rgb '#a030a0'", "N x M x K passes",
          "sprintf('%d/%d/%d', int($1), int($2), int($12))", "0.6,0.6" },
        { "$15==1", "pt 13 ps 1.3 lc rgb '#c08000'", "light volume",
          "sprintf('%d/%d/%d', int($1), int($2), int($12))", "0.6,-0.6" },
        { "$15==2", "pt 11 ps 1.3 lc rgb '#008080'", "deep shadow map",
          "sprintf('%d/%d', int($1), int($12))", "0.6,-0.6" },
        { "$3>0", "pt 5 ps 1.4 lc rgb '#20a040'", "shadow LOD (64/16)", "sprintf('lod %g', $3)",
          "0.6,-0.6" },
    };
    int has[5] = { 0 };
    for (int i = 0; i < n; i++) {
        const int march = p[i].light == NB_LIGHT_MARCH;
        has[0] |= p[i].lod == 0 && p[i].spp == 1 && march;
        has[1] |= p[i].spp > 1 && march;
        has[2] |= p[i].light == NB_LIGHT_VOLUME;
        has[3] |= p[i].light == NB_LIGHT_DEEP;
        has[4] |= p[i].lod > 0;
    }
    fputs("plot 'pareto.csv' using 1:2 with lines lw 2 lc rgb '#d04020' title 'Pareto front'", f);
    for (int i = 0; i < 5; i++)
        if (has[i])
            fprintf(f,
                    ", \\\n     'sweep.csv' every ::1 using (%s?$4:1/0):9 with points %s title "
                    "'%s', \\\n     'sweep.csv' every ::1 using (%s?$4:1/0):9:(%s) with labels "
                    "offset %s font ',8' notitle",
                    kinds[i].when, kinds[i].style, kinds[i].title, kinds[i].when, kinds[i].label,
                    kinds[i].offset);
    fputs("\n", f);
    if (close_out(go) != 0)
        return -1;
    char png[1100];
    snprintf(png, sizeof png, "%s/sweep.png", out_dir);
    nb_output *img;
    nb_err err;
    if (nb_output_begin(png, &img, &err) != NB_OK) {
        fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
        return -1;
    }
    if (run_gnuplot(out_dir, nb_output_temp(img)) != 0) {
        fprintf(stderr, "nimbus-sweep: %s: gnuplot failed\n", png);
        nb_output_discard(img);
        return -1;
    }
    if (!whole_png(nb_output_temp(img))) {
        fprintf(stderr, "nimbus-sweep: %s: gnuplot wrote no whole PNG (a full disk?)\n", png);
        nb_output_discard(img);
        return -1;
    }
    return close_out(img);
}

/* Least squares y = a + b x; prints a, b and R^2 (1: a straight line). */
static void fit(const char *what, const char *unit, double scale, const double *x, const double *y,
                int n)
{
    double sx = 0, sy = 0, sxx = 0, sxy = 0, syy = 0;
    for (int i = 0; i < n; i++) {
        double u = x[i] / scale;
        sx += u, sy += y[i], sxx += u * u, sxy += u * y[i], syy += y[i] * y[i];
    }
    double b = (n * sxy - sx * sy) / (n * sxx - sx * sx), a = (sy - b * sx) / n;
    double ss = 0, st = 0;
    for (int i = 0; i < n; i++) {
        double u = x[i] / scale, e = y[i] - (a + b * u), m = y[i] - sy / n;
        ss += e * e, st += m * m;
    }
    printf("\nfit: ms = %.2f + %.3f per %s of %s  (R^2 = %.4f)\n", a, b, unit, what, 1 - ss / st);
}

static double median_ms(sweep *sw, const nb_scene *sc, int threads)
{
    double t[64];
    nb_frame_stats fs;
    if (frame(sc, sw->kernel, threads, sw->runs, sw->img, t, &fs))
        return NAN;
    qsort(t, (size_t)sw->runs, sizeof t[0], cmp);
    return t[sw->runs / 2];
}

static int scaling(sweep *sw)
{
    const int sizes[][2] = { { 320, 240 }, { 640, 480 }, { 1280, 720 }, { 1920, 1080 } };
    double x[8], y[8];
    printf("\n| pixels | ms |\n|---:|---:|\n");
    for (int i = 0; i < 4; i++) {
        nb_scene sc = sw->base;
        sc.width = sizes[i][0], sc.height = sizes[i][1];
        x[i] = sc.width * sc.height;
        y[i] = median_ms(sw, &sc, sw->threads);
        printf("| %dx%d | %.1f |\n", sc.width, sc.height, y[i]);
    }
    fit("pixels", "megapixel", 1e6, x, y, 4);
    const int counts[2][5] = { { 16, 32, 64, 128, 256 }, { 4, 8, 16, 32, 64 } };
    for (int which = 0; which < 2; which++) {
        if (which == 0)
            printf("\n| N (M = %d) | ms |\n|---:|---:|\n", sw->base.light_steps);
        else
            printf("\n| M (N = %d) | ms |\n|---:|---:|\n", sw->base.steps);
        for (int i = 0; i < 5; i++) {
            nb_scene sc = sw->base;
            *(which ? &sc.light_steps : &sc.steps) = counts[which][i];
            x[i] = counts[which][i];
            y[i] = median_ms(sw, &sc, sw->threads);
            printf("| %d | %.1f |\n", counts[which][i], y[i]);
        }
        fit(which ? "M" : "N", which ? "light step" : "step", 1, x, y, 5);
    }
    printf("\n| size | 1 thread ms | 2 threads ms | ratio |\n|---|---:|---:|---:|\n");
    for (int i = 0; i < 3; i++) {
        nb_scene sc = sw->base;
        sc.width = sizes[i][0], sc.height = sizes[i][1];
        double a = median_ms(sw, &sc, 1), b = median_ms(sw, &sc, 2);
        printf("| %dx%d | %.1f | %.1f | %.2f |\n", sc.width, sc.height, a, b, a / b);
    }
    return 0;
}

typedef struct options {
    nb_cli cli; /* render's options: the scene, --volume, --kernel, --threads */
    const char *volume, *out;
    int mode, w, h, ns[16], nn, ms[16], nm, ref_n, ref_m, hn, hm, scaling;
    double lods[8], tol;
    int nl, spps[8], nspp, physical;
    nb_light_path lights[3];
    int nlight;
} options;

/* One of the program's own options (c, getopt_long's value) into o and
 * sw: 1 if its value is good. */
typedef struct own_sweep {
    options *o;
    sweep *sw;
} own_sweep;

static int own_option(void *user, int c, const char *arg)
{
    options *o = ((own_sweep *)user)->o;
    sweep *sw = ((own_sweep *)user)->sw;
    int ok = 1, one[1], size[1][2];
    double tol[1];
    switch (c) {
    case 's':
        ok = nb_cli_size_list(arg, size, 1) == 1;
        o->w = size[0][0], o->h = size[0][1];
        break;
    case 'r':
        ok = nb_cli_int_list(arg, one, 1) == 1 && (sw->runs = one[0]) >= 1 && sw->runs <= 64;
        break;
    case 'n': ok = (o->nn = nb_cli_int_list_in(arg, o->ns, 16, 1, NB_STEPS_MAX)) > 0; break;
    case 'm': ok = (o->nm = nb_cli_int_list_in(arg, o->ms, 16, 1, NB_STEPS_MAX)) > 0; break;
    case 'l': ok = (o->nl = nb_cli_real_list(arg, o->lods, 8)) > 0; break;
    case 'T': ok = nb_cli_real_list(arg, tol, 1) == 1 && (o->tol = tol[0]) > 0; break;
    case 'N': ok = nb_cli_int_list(arg, one, 1) == 1 && (o->ref_n = one[0]) > 0; break;
    case 'M': ok = nb_cli_int_list(arg, one, 1) == 1 && (o->ref_m = one[0]) > 0; break;
    case 'H': ok = sscanf(arg, "%d/%d", &o->hn, &o->hm) == 2 && o->hn > 0 && o->hm > 0; break;
    case 'o': o->out = arg; break;
    case 'S': o->scaling = 1; break;
    case 'P':
        ok = (o->nspp = nb_cli_int_list_in(arg, o->spps, 8, 1, NB_SPP_MAX)) > 0;
        for (int i = 0; ok && i < o->nspp; i++)
            ok = o->spps[i] >= 1 && o->spps[i] <= NB_SPP_MAX;
        break;
    case 'L': ok = (o->nlight = nb_cli_light_list(arg, o->lights, NB_LIGHT_PATHS)) > 0; break;
    default: ok = 0;
    }
    return ok;
}

/* 0 to go on, 1 after --help, 2 after a usage message. */
static int parse(int argc, char **argv, options *o, sweep *sw)
{
    *o = (options){ .out = ".",
                    .w = 320,
                    .h = 240,
                    .ns = { 8, 16, 32, 64, 128, 256 },
                    .nn = 6,
                    .ms = { 4, 8, 16, 32 },
                    .nm = 4,
                    .hn = 64,
                    .hm = 16,
                    .lods = { 0, 1, 2 },
                    .nl = 3,
                    .tol = 1e-3,
                    .spps = { 1 },
                    .nspp = 1,
                    .nlight = 1 };
    /* clang-format off */
    static const struct option opts[] = {
        { "size", 1, 0, 's' }, { "runs", 1, 0, 'r' },
        { "n", 1, 0, 'n' }, { "m", 1, 0, 'm' }, { "lod", 1, 0, 'l' }, { "tol", 1, 0, 'T' },
        { "ref-n", 1, 0, 'N' }, { "ref-m", 1, 0, 'M' }, { "heatmap", 1, 0, 'H' },
        { "out", 1, 0, 'o' }, { "scaling", 0, 0, 'S' }, { "spp", 1, 0, 'P' },
        { "light", 1, 0, 'L' }, { "help", 0, 0, 'h' }, { 0, 0, 0, 0 },
    };
    /* clang-format on */
    char **own;
    int nown;
    const int rc = nb_cli_split(argc, argv, "nimbus-sweep", opts, &nown, &own, &o->cli);
    if (rc)
        return rc;
    o->cli.open.light_paths = 0; /* its light paths: any (the memory estimate) */
    memset(o->cli.open.light_dir, 0, sizeof o->cli.open.light_dir);
    o->volume = o->cli.volume;
    o->mode = o->cli.scene.mode;
    o->physical = o->cli.scene.composite == NB_COMPOSITE_PHYSICAL;
    o->lights[0] = o->cli.scene.light;
    o->spps[0] = o->cli.scene.spp;
    sw->kernel = o->cli.kernel ? o->cli.kernel : "auto";
    sw->threads = o->cli.threads;
    own_sweep os = { o, sw };
    return nb_cli_own_options(nown, own, "nimbus-sweep", opts, usage, own_option, &os);
}

/* 1. The converged reference into sw->ref; rs gets its step counts. */
static int reference(sweep *sw, const options *o, nb_scene *rs)
{
    *rs = sw->base;
    if (o->ref_n && o->ref_m) {
        rs->steps = o->ref_n, rs->light_steps = o->ref_m;
    } else {
        printf("searching for the converged step counts (tol %.1e, kernel %s):\n", o->tol,
               sw->kernel);
        rs->steps = 64, rs->light_steps = 16;
        if (converge(sw, rs, &rs->steps, 16384, o->tol, "N") ||
            (nb_stage_scatters(o->mode) && converge(sw, rs, &rs->light_steps, 4096, o->tol, "M")))
            return -1;
    }
    printf("reference: N=%d M=%d, double-precision kernel\n", rs->steps, rs->light_steps);
    nb_frame_stats fs;
    return frame(rs, "reference", sw->threads, 1, sw->ref, NULL, &fs);
}

/* 2. The sweep over N x M, then the shadow LODs at 64/16; the count.  Of a
 * shared sweep, this rank measures points i = rank (mod ranks) and rank 0
 * gathers the others'. */
static int sweep_points(sweep *sw, const options *o, point *pts, nb_sweep_share *sh)
{
    typedef struct {
        int n, m, spp;
        double lod;
        nb_light_path light;
    } todo;
    todo *t = malloc(((size_t)o->nn * o->nm * o->nspp * o->nlight + o->nl) * sizeof *t);
    if (!t) {
        fprintf(stderr, "nimbus-sweep: out of memory\n");
        return sh ? (sh->agree(sh->user, 1), -1) : -1;
    }
    int np = 0, rc = 0;
    for (int g = 0; g < (nb_stage_scatters(o->mode) ? o->nlight : 1); g++)
        for (int k = 0; k < o->nspp; k++)
            for (int i = 0; i < o->nn; i++)
                for (int j = 0; j < (nb_stage_scatters(o->mode) ? o->nm : 1); j++) {
                    /* a deep shadow map's light does not depend on M: one M */
                    if (o->lights[g] == NB_LIGHT_DEEP && j > 0)
                        continue;
                    t[np++] =
                        (todo){ o->ns[i], nb_stage_scatters(o->mode) ? o->ms[j] : 16, o->spps[k], 0,
                                nb_stage_scatters(o->mode) ? o->lights[g] : NB_LIGHT_MARCH };
                }
    const int grid = np;
    for (int i = 0; i < o->nl && nb_stage_scatters(o->mode); i++)
        if (o->lods[i] > 0)
            t[np++] = (todo){ 64, 16, 1, o->lods[i], NB_LIGHT_MARCH };
    const int rank = sh ? sh->rank : 0, ranks = sh ? sh->ranks : 1;
    for (int i = rank; i < np && !rc; i += ranks)
        rc = measure(sw, t[i].n, t[i].m, t[i].lod, t[i].spp, t[i].light, &pts[i]) ? 1 : 0;
    free(t);
    if (sh && ((rc = sh->agree(sh->user, rc)) || (rc = sh->gather(sh->user, pts, sizeof *pts, np))))
        return -1;
    if (rc)
        return -1;
    mark_pareto(pts, grid); /* the N x M points, not the LODs */
    return np;
}

/* 3. The CSV, the table, the plot. */
static int write_points(const options *o, const point *pts, int np, const nb_scene *rs,
                        const char *kernel)
{
    char path[1100];
    snprintf(path, sizeof path, "%s/sweep.csv", o->out);
    nb_output *co;
    FILE *csv = open_out(path, &co);
    if (!csv)
        return -1;
    fprintf(csv, "N,M,lod,ms_median,ms_min,ms_max,gsamples_per_s,max_abs_error,rms_error,psnr_db,"
                 "pareto,spp,scattered_mean_rel_error,scattered_within_2pct,light\n");
    printf("\n| N | M | K | LOD | light | ms (median) | min | max | G samples/s | max abs error | "
           "RMS error | PSNR dB | scattered: mean rel. error | within 2%% | Pareto |\n"
           "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|:-:|\n");
    for (int i = 0; i < np; i++) {
        const point *p = &pts[i];
        fprintf(csv, "%d,%d,%g,%.3f,%.3f,%.3f,%.4f,%.6g,%.6g,%.2f,%d,%d,%.6g,%.4f,%d\n", p->n, p->m,
                p->lod, p->ms, p->ms_min, p->ms_max, p->gsps, p->e.max, p->e.rms, p->e.psnr,
                p->pareto, p->spp, p->e.mre, p->e.within2, (int)p->light);
        printf("| %d | %d | %d | %g | %s | %.2f | %.2f | %.2f | %.3f | %.2e | %.2e | %.1f | ", p->n,
               p->m, p->spp, p->lod, nb_light_path_name(p->light), p->ms, p->ms_min, p->ms_max,
               p->gsps, p->e.max, p->e.rms, p->e.psnr);
        if (isnan(p->e.mre))
            printf("- | - | %s |\n", p->pareto ? "*" : "");
        else
            printf("%.2f%% | %.1f%% | %s |\n", 100 * p->e.mre, 100 * p->e.within2,
                   p->pareto ? "*" : "");
    }
    if (close_out(co) != 0)
        return -1;
    char title[256];
    snprintf(title, sizeof title, "%s, stage %d, %dx%d, kernel %s; reference N=%d M=%d", o->volume,
             o->mode, o->w, o->h, kernel, rs->steps, rs->light_steps);
    if (system("command -v gnuplot >/dev/null 2>&1") != 0)
        printf("\nno gnuplot: no plot (apt-get install gnuplot-nox); the CSV is in %s\n", o->out);
    else if (write_plot(o->out, pts, np, title) != 0)
        return fprintf(stderr, "nimbus-sweep: no plot; the CSV is in %s\n", o->out), -1;
    else
        printf("\nplot: %s/sweep.png\n", o->out);
    return 0;
}

/* The error image of the --heatmap point. */
static int heatmap(sweep *sw, const options *o)
{
    point hp;
    float *heat = malloc((size_t)o->w * o->h * sizeof *heat);
    if (!heat || measure(sw, o->hn, o->hm, 0, 1, NB_LIGHT_MARCH, &hp) != 0) {
        free(heat);
        return -1;
    }
    compare(sw->img, sw->ref, o->w * o->h, heat);
    nb_err err;
    char path[1100];
    snprintf(path, sizeof path, "%s/heatmap.png", o->out);
    nb_output *out = NULL;
    int rc = nb_output_begin(path, &out, &err) == NB_OK ? 0 : -1;
    if (rc == 0 && nb_report_heatmap(out, heat, o->w, o->h, hp.e.max, &err) != 0) {
        nb_output_discard(out);
        rc = -1;
    } else if (rc == 0 && nb_output_commit(out, &err) != NB_OK) {
        rc = -1;
    }
    if (rc == 0)
        printf("error image of N=%d M=%d (0 .. %.3g): %s\n", o->hn, o->hm, hp.e.max, path);
    else
        fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
    free(heat);
    return rc;
}

/* --out made, and its table writable, before minutes of sweeping: 0 or 1. */
static int check_out(const options *o)
{
    mkdir(o->out, 0777);
    char probe[1100];
    nb_err err;
    snprintf(probe, sizeof probe, "%s/sweep.csv", o->out);
    if (nb_output_check(probe, &err) == NB_OK)
        return 0;
    fprintf(stderr, "nimbus-sweep: %s\n", err.msg);
    return 1;
}

int nb_sweep_main(int argc, char **argv, nb_sweep_share *sh)
{
    options o;
    sweep sw = { .kernel = "auto", .threads = -1, .runs = 5 };
    int rc = parse(argc, argv, &o, &sw);
    if (rc)
        return rc == 1 ? 0 : rc;
    const int rank0 = !sh || sh->rank == 0;
    nb_output_handle_signals(); /* Ctrl-C leaves no temporary behind */
    /* --scaling renders up to 1920 x 1080 whatever --size says */
    size_t px = o.scaling ? (size_t)1920 * 1080 : (size_t)o.w * o.h;
    sw.ref = malloc(px * 4 * sizeof(float));
    sw.img = malloc(px * 4 * sizeof(float));
    point *pts = calloc((size_t)(o.nn * o.nm * o.nspp * o.nlight + o.nl), sizeof *pts);
    nb_volume *ao = NULL;
    rc = 1;
    if (!sw.ref || !sw.img || !pts) {
        fprintf(stderr, "nimbus-sweep: out of memory\n");
        goto agree;
    }
    if (nb_cli_load_volume(&o.cli.voice, o.volume, &o.cli.open, &sw.vol) ||
        nb_cli_frame(&o.cli, sw.vol) || nb_cli_load_ao(&o.cli, &ao))
        goto agree;
    sw.base = o.cli.scene;
    sw.base.volume = sw.vol;
    sw.base.width = o.w, sw.base.height = o.h;
    printf("nimbus-sweep: volume %s, stage %d, %dx%d, kernel %s\n", o.volume, o.mode, o.w, o.h,
           sw.kernel);
    if (o.scaling && sh && sh->ranks > 1) {
        fprintf(stderr, "nimbus-sweep: --scaling measures one process: run it without mpirun\n");
        rc = 2;
        goto agree;
    }
    if (o.scaling) {
        rc = scaling(&sw);
        goto done;
    }
    rc = rank0 ? check_out(&o) : 0;
agree:
    if (sh && (rc = sh->agree(sh->user, rc)))
        goto done;
    if (rc)
        goto done;
    rc = 1;
    nb_scene rs;
    int np;
    /* a shared sweep's reference is rank 0's, sent to the others */
    int ref_rc = rank0 ? reference(&sw, &o, &rs) != 0 : 0;
    if (sh && ((ref_rc = sh->agree(sh->user, ref_rc)) || sh->bcast(sh->user, &rs, sizeof rs) ||
               sh->bcast(sh->user, sw.ref, (size_t)o.w * o.h * 4 * sizeof *sw.ref)))
        goto done;
    rs.volume = sw.vol, rs.ao_volume = sw.base.ao_volume;
    if (ref_rc || (np = sweep_points(&sw, &o, pts, sh)) < 0)
        goto done;
    if (rank0 && write_points(&o, pts, np, &rs, sw.kernel) != 0)
        rc = 1;
    else if (rank0)
        rc = heatmap(&sw, &o) != 0; /* every file asked for, or exit 1 */
    else
        rc = 0;
    if (sh)
        rc = sh->agree(sh->user, rc);
done:
    free(pts);
    free(sw.ref);
    free(sw.img);
    nb_volume_destroy(sw.vol);
    nb_volume_destroy(ao);
    return rc;
}
