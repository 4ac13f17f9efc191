/* test_temporal.c: temporal frames (src/temporal.c): a still camera
 * converges to nb_render's spp = K bytes, a moving sharp edge leaves no
 * ghost, threads and tiles change no byte, a history written late is the
 * same, and the kernels' depths follow the reference kernel's. */
#include <stdint.h>

#include "ktest.h"
#include "nimbus_test.h"
#include "renderer.h"

static nb_scene small(const nb_volume *v, int mode, int w, int h)
{
    nb_scene s = test_scene(v, mode, 24);
    s.width = w, s.height = h, s.light_steps = 6;
    s.light = NB_LIGHT_DEEP;
    return s;
}

/* Frames of a turning camera, then the camera still: the k-th still call
 * is nb_render's spp = k, bit for bit, and its 8 bits are the PNG
 * writer's rounding of it. */
static void still_frames_are_spp_k(void)
{
    nb_volume *v = test_procedural();
    nb_scene s = small(v, 6, 41, 27);
    nb_renderer *r = test_renderer(NULL, 2, 8);
    const size_t n = (size_t)s.width * s.height;
    float *img = malloc(n * 4 * sizeof *img);
    uint8_t *b8 = malloc(n * 4);
    nb_err err;
    nb_temporal t = { .block = 2, .bgra8 = b8 };
    for (int f = 0; f < 6; f++) {
        s.yaw += 0.02;
        CHECK(nb_render_temporal(r, &s, img, &t, &err) == NB_OK, "%s", err.msg);
        nb_frame_stats fs;
        nb_renderer_stats(r, &fs);
        CHECK(fs.block == (f ? 2 : 1), "frame %d: K %d (the first is whole)", f, fs.block);
    }
    for (int k = 1; k <= 4; k++) {
        CHECK(nb_render_temporal(r, &s, img, &t, &err) == NB_OK, "%s", err.msg);
        nb_frame_stats fs;
        nb_renderer_stats(r, &fs);
        CHECK(fs.passes == k, "still call %d: %d passes", k, fs.passes);
        nb_scene one = s;
        one.spp = k;
        float *want = render_image(&one, NULL, 1, 32);
        CHECK(want && !memcmp(img, want, n * 4 * sizeof *img), "still call %d is not spp %d", k, k);
        int bad = 0;
        for (size_t i = 0; want && i < n; i++)
            for (int c = 0; c < 3; c++) {
                const float f = want[4 * i + c] < 0 ? 0 : want[4 * i + c] > 1 ? 1 : want[4 * i + c];
                bad += b8[4 * i + 2 - c] != (uint8_t)lroundf(f * 255);
            }
        CHECK(bad == 0, "still call %d: %d 8-bit values off", k, bad);
        free(want);
    }
    free(img);
    free(b8);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* A dense cube of sharp faces in an empty box, the camera turning so that
 * it crosses the screen: every pixel further than 2K pixels from a ray
 * that meets the cube (a texel wider each way) is the background, exactly,
 * in every frame. */
static void no_ghost_behind_a_moving_edge(void)
{
    enum { N = 32 };
    static float grid[N * N * N];
    for (int k = 0; k < N; k++)
        for (int j = 0; j < N; j++)
            for (int i = 0; i < N; i++)
                grid[(k * N + j) * N + i] =
                    i >= 12 && i < 20 && j >= 12 && j < 20 && k >= 12 && k < 20 ? 5.0f : 0.0f;
    const double lo[3] = { -0.5, -0.5, -0.5 }, hi[3] = { 0.5, 0.5, 0.5 };
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_create(N, N, N, NB_F32, grid, lo, hi, "cube", &v, &err) == NB_OK, "%s",
          err.msg);
    if (!v)
        return;
    nb_scene s = small(v, 6, 96, 64);
    s.distance = 1.6;
    const double texel = 1.0 / N, cmin[3] = { 12 * texel - 0.5 - texel, 12 * texel - 0.5 - texel,
                                              12 * texel - 0.5 - texel };
    const double cmax[3] = { 20 * texel - 0.5 + texel, 20 * texel - 0.5 + texel,
                             20 * texel - 0.5 + texel };
    nb_renderer *r = test_renderer(NULL, 2, 16);
    const int w = s.width, h = s.height, K = 2, m = 2 * K;
    float *img = malloc((size_t)w * h * 4 * sizeof *img);
    uint8_t *near = malloc((size_t)w * h);
    const nb_temporal t = { .block = K };
    int ghosts = 0, frames = 0, cube_seen = 0;
    for (int f = 0; f < 40; f++, frames++) {
        s.yaw = -0.8 + 0.04 * f;
        s.pitch = 0.02 * f;
        CHECK(nb_render_temporal(r, &s, img, &t, &err) == NB_OK, "%s", err.msg);
        memset(near, 0, (size_t)w * h);
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                double o[3], d[3], t0, t1;
                nb_camera_ray(&s, x, y, o, d);
                if (!nb_ray_box(o, d, cmin, cmax, &t0, &t1))
                    continue;
                cube_seen++;
                for (int b = y - m; b <= y + m; b++)
                    for (int a = x - m; a <= x + m; a++)
                        if (a >= 0 && a < w && b >= 0 && b < h)
                            near[b * w + a] = 1;
            }
        for (int i = 0; i < w * h; i++) {
            const float *p = img + 4 * i;
            if (!near[i] && (p[0] != (float)s.background[0] || p[1] != (float)s.background[1] ||
                             p[2] != (float)s.background[2] || p[3] != 0))
                ghosts++;
        }
    }
    CHECK(cube_seen > 0, "the cube is never on screen");
    CHECK(ghosts == 0, "%d pixels away from the cube are not the background, over %d frames",
          ghosts, frames);
    free(img);
    free(near);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* The same frames of a turning camera, whatever the threads and tiles. */
static void threads_and_tiles_change_no_byte(void)
{
    nb_volume *v = test_procedural();
    nb_scene s = small(v, 5, 45, 31);
    const size_t n = (size_t)s.width * s.height * 4;
    nb_renderer *a = test_renderer(NULL, 1, 8), *b = test_renderer(NULL, 2, 32);
    float *ia = malloc(n * sizeof *ia), *ib = malloc(n * sizeof *ib);
    nb_err err;
    const nb_temporal t = { .block = 3 };
    for (int f = 0; f < 12; f++) {
        s.yaw += 0.03;
        nb_light_dir_at(0.1 * f, s.light_dir);
        CHECK(nb_render_temporal(a, &s, ia, &t, &err) == NB_OK, "%s", err.msg);
        CHECK(nb_render_temporal(b, &s, ib, &t, &err) == NB_OK, "%s", err.msg);
        CHECK(!memcmp(ia, ib, n * sizeof *ia), "frame %d differs", f);
    }
    free(ia);
    free(ib);
    nb_renderer_destroy(a);
    nb_renderer_destroy(b);
    nb_volume_destroy(v);
}

/* Each kernel's depths (nb_kstats.depth) against the reference kernel's:
 * the same rays have one or none, within 1e-3 of the box's diagonal. */
static void depths_follow_the_reference(void)
{
    nb_volume *v = test_procedural();
    for (int mode = 4; mode <= 6; mode += 2) {
        nb_scene s = small(v, mode, 37, 23);
        const size_t n = (size_t)s.width * s.height;
        float *ref = malloc(n * sizeof *ref), *got = malloc(n * sizeof *got),
              *img = malloc(n * 4 * sizeof *img);
        nb_err err;
        nb_renderer *rr = test_renderer("reference", 2, 16);
        const nb_part whole = { 1, 0, 0, -1, img, ref };
        CHECK(nb_render_part(rr, &s, &whole, &err) == NB_OK, "%s", err.msg);
        nb_renderer_destroy(rr);
        int lit = 0;
        for (size_t i = 0; i < n; i++)
            lit += ref[i] >= 0;
        CHECK(lit > 40, "stage %d: only %d of %zu pixels have a depth", mode, lit, n);
        for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
            if ((*k)->exact_rays)
                continue;
            nb_renderer *r = test_renderer((*k)->name, 2, 16);
            const nb_part part = { 1, 0, 0, -1, img, got };
            CHECK(nb_render_part(r, &s, &part, &err) == NB_OK, "%s", err.msg);
            int bad = 0;
            double worst = 0;
            for (size_t i = 0; i < n; i++) {
                if ((ref[i] >= 0) != (got[i] >= 0)) {
                    bad++;
                    continue;
                }
                worst = fmax(worst, fabs(ref[i] - got[i]));
            }
            CHECK(bad == 0,
                  "stage %d, %s: %d pixels have a depth the reference has not (or "
                  "none where it has)",
                  mode, (*k)->name, bad);
            CHECK(worst <= 1e-3 * sqrt(3.0), "stage %d, %s: depths %g off", mode, (*k)->name,
                  worst);
            nb_renderer_destroy(r);
        }
        free(ref);
        free(got);
        free(img);
    }
    nb_volume_destroy(v);
}

/* A fast turn's frame (the fill alone, no history read) does not write
 * its history until a frame reads it: frames turning fast and slow in
 * turn, some with the caller's floats and some with 8 bits only, are the
 * same bytes as those of a renderer that writes every history at once. */
static void a_history_written_late_is_the_same(void)
{
    nb_volume *v = test_procedural();
    nb_scene s = small(v, 6, 43, 29);
    const size_t n = (size_t)s.width * s.height;
    nb_renderer *r[2] = { test_renderer(NULL, 2, 8), test_renderer(NULL, 2, 8) };
    float *img[2] = { malloc(n * 4 * sizeof(float)), malloc(n * 4 * sizeof(float)) };
    uint8_t *b8[2] = { malloc(n * 4), malloc(n * 4) };
    nb_err err;
    int read_after_fill = 0;
    for (int f = 0; f < 14; f++) {
        const int fast = f % 3 != 2, floats = f % 4 != 1;
        s.yaw += fast ? 0.3 : 0.002;
        for (int q = 0; q < 2; q++) {
            nb_temporal_history_at_once(q == 0);
            const nb_temporal t = { .block = 2 + (f & 1), .bgra8 = b8[q] };
            CHECK(nb_render_temporal(r[q], &s, floats ? img[q] : NULL, &t, &err) == NB_OK, "%s",
                  err.msg);
        }
        nb_frame_stats fs;
        nb_renderer_stats(r[1], &fs);
        read_after_fill += f > 0 && !fast && fs.reused > 0;
        CHECK(!floats || !memcmp(img[0], img[1], n * 4 * sizeof(float)), "frame %d's floats differ",
              f);
        CHECK(!memcmp(b8[0], b8[1], n * 4), "frame %d's 8 bits differ", f);
    }
    nb_temporal_history_at_once(0);
    CHECK(read_after_fill >= 3, "only %d slow frames read a history a fast one made",
          read_after_fill);
    for (int q = 0; q < 2; q++) {
        free(img[q]);
        free(b8[q]);
        nb_renderer_destroy(r[q]);
    }
    nb_volume_destroy(v);
}

/* Bad requests are refused before anything is rendered. */
static void bad_requests_are_refused(void)
{
    nb_volume *v = test_procedural();
    nb_scene s = small(v, 6, 16, 12);
    nb_renderer *r = test_renderer(NULL, 1, 8);
    float img[16 * 12 * 4];
    nb_err err;
    const nb_temporal bad[] = {
        { .block = 9 },       { .block = -1 },         { .budget_ms = -1 },
        { .history = 65535 }, { .light_history = -2 }, { .passes = 65537 }
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        CHECK(nb_render_temporal(r, &s, img, &bad[i], &err) == NB_ERR_ARG, "case %zu accepted", i);
    s.width = 0;
    CHECK(nb_render_temporal(r, &s, img, NULL, &err) == NB_ERR_ARG, "a 0-wide frame accepted");
    s.width = 1, s.height = 1; /* smaller than a block: K follows the image */
    const nb_temporal k4 = { .block = 4 };
    for (int f = 0; f < 3; f++) {
        s.yaw += 0.1;
        CHECK(nb_render_temporal(r, &s, img, &k4, &err) == NB_OK, "%s", err.msg);
    }
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

static const nb_case cases[] = {
    { "bad_requests_are_refused", bad_requests_are_refused },
    { "still_frames_are_spp_k", still_frames_are_spp_k },
    { "no_ghost_behind_a_moving_edge", no_ghost_behind_a_moving_edge },
    { "threads_and_tiles_change_no_byte", threads_and_tiles_change_no_byte },
    { "depths_follow_the_reference", depths_follow_the_reference },
    { "a_history_written_late_is_the_same", a_history_written_late_is_the_same },
};
NB_TEST_MAIN(cases)
