/* test_render.c: whole frames: the camera convention, the invariance of
 * the image under threads and tiles, the procedural cloud's determinism,
 * and the float kernel against the double one. */
#define _POSIX_C_SOURCE 200809L
#include <pthread.h>
#include <stdint.h>
#include <time.h>

#include "ktest.h"
#include "nimbus_test.h"

#define PI NB_PI

static nb_volume *procedural(void)
{
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_procedural(&v, &err) == NB_OK, "%s", err.msg);
    return v;
}

/* 4x4 matrices, row-major, for an independent camera. */
static void mul(const double a[16], const double b[16], double c[16])
{
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            c[4 * i + j] = 0;
            for (int k = 0; k < 4; k++)
                c[4 * i + j] += a[4 * i + k] * b[4 * k + j];
        }
}

/* Gauss-Jordan with partial pivoting. */
static void invert(const double m[16], double inv[16])
{
    double a[4][8];
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 8; j++)
            a[i][j] = j < 4 ? m[4 * i + j] : (j - 4 == i);
    for (int c = 0; c < 4; c++) {
        int p = c;
        for (int r = c + 1; r < 4; r++)
            if (fabs(a[r][c]) > fabs(a[p][c]))
                p = r;
        for (int j = 0; j < 8; j++) {
            double t = a[c][j];
            a[c][j] = a[p][j];
            a[p][j] = t;
        }
        double piv = a[c][c];
        for (int j = 0; j < 8; j++)
            a[c][j] /= piv;
        for (int r = 0; r < 4; r++)
            if (r != c) {
                double f = a[r][c];
                for (int j = 0; j < 8; j++)
                    a[r][j] -= f * a[c][j];
            }
    }
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            inv[4 * i + j] = a[i][j + 4];
}

/* docs/spec.md: view = T(0, 0, -distance) . Rx(pitch) . Ry(yaw); camera at
 * inverse(view) . (0, 0, 0, 1); pixel directions through inverse(view). */
static void spec_camera(const nb_scene *s, double px, double py, double o[3], double d[3])
{
    double cp = cos(s->pitch), sp = sin(s->pitch), cy = cos(s->yaw), sy = sin(s->yaw);
    const double T[16] = { 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, -s->distance, 0, 0, 0, 1 };
    const double Rx[16] = { 1, 0, 0, 0, 0, cp, -sp, 0, 0, sp, cp, 0, 0, 0, 0, 1 };
    const double Ry[16] = { cy, 0, sy, 0, 0, 1, 0, 0, -sy, 0, cy, 0, 0, 0, 0, 1 };
    double tr[16], view[16], inv[16];
    mul(T, Rx, tr);
    mul(tr, Ry, view);
    invert(view, inv);
    for (int a = 0; a < 3; a++)
        o[a] = inv[4 * a + 3];
    double W = s->width, H = s->height, th = tan(s->fov / 2);
    double xn = 2 * (px + 0.5) / W - 1, yn = 1 - 2 * (py + 0.5) / H;
    const double v[3] = { xn * th * W / H, yn * th, -1 };
    double n = 0;
    for (int a = 0; a < 3; a++) {
        d[a] = inv[4 * a] * v[0] + inv[4 * a + 1] * v[1] + inv[4 * a + 2] * v[2];
        n += d[a] * d[a];
    }
    for (int a = 0; a < 3; a++)
        d[a] /= sqrt(n);
}

static void camera_matches_the_matrix_inverse(void)
{
    const double views[][6] = {
        /* distance, pitch, yaw, fov, W, H */
        { 2.5, PI / 12, PI / 2, PI / 2, 640, 480 },
        { 0.1, -0.7, 2.9, 0.3, 33, 17 },
        { 1e4, 1.4, -5, 2.5, 1, 1 },
        { 0, 0, 0, PI / 2, 8, 8 },
    };
    for (int v = 0; v < 4; v++) {
        nb_scene s;
        nb_scene_defaults(&s, 5);
        s.distance = views[v][0], s.pitch = views[v][1], s.yaw = views[v][2], s.fov = views[v][3];
        s.width = (int)views[v][4], s.height = (int)views[v][5];
        const double pix[][2] = { { 0, 0 }, { s.width - 1, s.height - 1 }, { s.width / 2.0, 0 } };
        for (int p = 0; p < 3; p++) {
            double o[3], d[3], wo[3], wd[3];
            nb_camera_ray(&s, pix[p][0], pix[p][1], o, d);
            spec_camera(&s, pix[p][0], pix[p][1], wo, wd);
            for (int a = 0; a < 3; a++) {
                CHECK_NEAR(o[a], wo[a], 1e-12 * (1 + s.distance), "view %d origin %d", v, a);
                CHECK_NEAR(d[a], wd[a], 1e-14, "view %d pixel %d direction %d", v, p, a);
            }
        }
    }
    /* The defaults: the camera at (-2.5 cos 15deg, 2.5 sin 15deg, 0), the
     * image's centre looking at the origin. */
    nb_scene s;
    nb_scene_defaults(&s, 5);
    double o[3], d[3];
    nb_camera_ray(&s, 319.5, 239.5, o, d);
    CHECK_NEAR(o[0], -2.5 * cos(PI / 12), 1e-14, "default camera x");
    CHECK_NEAR(o[1], 2.5 * sin(PI / 12), 1e-14, "default camera y");
    CHECK_NEAR(o[2], 0, 1e-14, "default camera z");
    for (int a = 0; a < 3; a++)
        CHECK_NEAR(d[a], -o[a] / 2.5, 1e-14, "centre ray axis %d", a);
}

static int same(const float *a, const float *b, size_t n)
{
    return a && b && !memcmp(a, b, n * sizeof *a);
}

static void threads_and_tiles_change_no_pixel(void)
{
    nb_volume *v = procedural();
    const char *kernels[8];
    int nk = 0;
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++)
        kernels[nk++] = (*k)->name;
    const int modes[] = { 5, 7 };
    for (int k = 0; k < nk; k++)
        for (int m = 0; m < 2; m++) {
            nb_scene s;
            nb_scene_defaults(&s, modes[m]);
            s.volume = v;
            s.width = 67, s.height = 53, s.steps = 16, s.light_steps = 8;
            float *base = render_image(&s, kernels[k], 0, 16);
            const int threads[] = { 1, 2, 3 }, tiles[] = { 1, 7, 16, 64 };
            for (int t = 0; t < 3; t++)
                for (int i = 0; i < 4; i++) {
                    float *img = render_image(&s, kernels[k], threads[t], tiles[i]);
                    CHECK(same(base, img, 67 * 53 * 4), "%s mode %d: %d threads, tile %d differs",
                          kernels[k], modes[m], threads[t], tiles[i]);
                    free(img);
                }
            free(base);
        }
    nb_volume_destroy(v);
}

/* A frame in parts: the tiles shared among three renderers of other
 * thread counts, in a scrambled order, in chunks into one buffer (as ranks
 * share a frame), give the whole frame's pixels and cost map bit for bit;
 * pixels of tiles not asked for are left alone; bad lists are refused. */
static void tiles_rendered_in_parts_make_the_frame(void)
{
    nb_volume *v = procedural();
    const int modes[] = { 1, 5, 7 }, w = 71, h = 45, npx = w * h;
    nb_renderer *r[3] = { test_renderer(NULL, 2, 8), test_renderer(NULL, 1, 8),
                          test_renderer(NULL, 0, 8) };
    nb_err err;
    float *whole = malloc((size_t)npx * 4 * sizeof *whole),
          *parts = malloc((size_t)npx * 4 * sizeof *parts);
    uint64_t *cw = malloc((size_t)npx * sizeof *cw), *cp = malloc((size_t)npx * sizeof *cp);
    for (int m = 0; m < 3; m++) {
        nb_scene s;
        nb_scene_defaults(&s, modes[m]);
        s.volume = v;
        s.width = w, s.height = h, s.steps = 24, s.light_steps = 6, s.spp = m == 2 ? 3 : 1;
        nb_render_extras all = { .cost = cw };
        CHECK(nb_render_ex(r[0], &s, whole, &all, &err) == NB_OK, "%s", err.msg);
        const int n = nb_render_tiles(r[0], &s);
        int *order = malloc((size_t)n * sizeof *order);
        for (int i = 0; i < n; i++)
            order[i] = (int)((i * 37u + 11u) % (unsigned)n); /* 37 is prime to n = 54 */
        memset(parts, 0xff, (size_t)npx * 4 * sizeof *parts);
        memset(cp, 0xff, (size_t)npx * sizeof *cp);
        for (int at = 0, k = 0; at < n; k++) {
            const int count = at + 1 + k % 5 <= n ? 1 + k % 5 : n - at;
            nb_render_extras ex = { .cost = cp, .tiles = order + at, .ntiles = count };
            CHECK(nb_render_ex(r[k % 3], &s, parts, &ex, &err) == NB_OK, "%s", err.msg);
            if (at == 0) { /* only the first chunk's tiles are written */
                int rect[4], inside = 0, outside_kept = 1;
                for (int y = 0; y < h; y++)
                    for (int x = 0; x < w; x++) {
                        int in = 0;
                        for (int j = 0; j < count; j++) {
                            nb_render_tile_rect(r[0], &s, order[j], rect);
                            in |= x >= rect[0] && x < rect[2] && y >= rect[1] && y < rect[3];
                        }
                        inside += in;
                        uint32_t bits;
                        memcpy(&bits, &parts[4 * (y * w + x)], 4);
                        if (!in && (bits != 0xffffffffu || cp[y * w + x] != UINT64_MAX))
                            outside_kept = 0;
                    }
                CHECK(inside == 64 && outside_kept,
                      "mode %d: the first tile wrote %d pixels, "
                      "others kept: %d",
                      modes[m], inside, outside_kept);
            }
            at += count;
        }
        CHECK(same(whole, parts, (size_t)npx * 4), "mode %d: the parts differ from the frame",
              modes[m]);
        CHECK(!memcmp(cw, cp, (size_t)npx * sizeof *cw), "mode %d: the cost maps differ", modes[m]);
        int dup[2] = { 3, 3 }, out[1] = { n }, neg[1] = { -1 };
        nb_render_extras bad[] = { { .tiles = dup, .ntiles = 2 },
                                   { .tiles = out, .ntiles = 1 },
                                   { .tiles = neg, .ntiles = 1 },
                                   { .tiles = order, .ntiles = n + 1 },
                                   { .tiles = order, .ntiles = 2, .accumulate = 1 } };
        for (int b = 0; b < 5; b++)
            CHECK(nb_render_ex(r[0], &s, parts, &bad[b], &err) == NB_ERR_ARG,
                  "bad tile list %d accepted", b);
        free(order);
    }
    for (int i = 0; i < 3; i++)
        nb_renderer_destroy(r[i]);
    free(whole), free(parts), free(cw), free(cp);
    nb_volume_destroy(v);
}

/* One renderer, many frames: the pool is reused without drift. */
static void a_renderer_renders_many_frames(void)
{
    nb_volume *v = procedural();
    nb_scene s;
    nb_scene_defaults(&s, 4);
    s.volume = v;
    s.width = 40, s.height = 30;
    nb_renderer *r = test_renderer(NULL, 2, 8);
    nb_err err;
    float *a = malloc(40 * 30 * 4 * sizeof *a), *b = malloc(40 * 30 * 4 * sizeof *b);
    CHECK(nb_render(r, &s, a, &err) == NB_OK, "%s", err.msg);
    for (int i = 0; i < 50; i++) {
        CHECK(nb_render(r, &s, b, &err) == NB_OK, "%s", err.msg);
        CHECK(same(a, b, 40 * 30 * 4), "frame %d differs", i);
    }
    free(a);
    free(b);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* Cancelling from another thread, in the middle of a long frame. */
typedef struct canceller {
    nb_renderer *r;
    pthread_barrier_t *go;
} canceller;

static void *cancel_soon(void *arg)
{
    canceller *c = arg;
    pthread_barrier_wait(c->go);
    struct timespec t = { 0, 20 * 1000 * 1000 };
    nanosleep(&t, NULL);
    nb_renderer_cancel(c->r, 1);
    return NULL;
}

static double lump(const double u[3])
{
    const double x = u[0] - 0.5, y = u[1] - 0.5, z = u[2] - 0.5;
    return x * x + y * y + z * z < 0.16 ? 2.0 : 0.0;
}

/* A cancelled occlusion bake is not kept: the next frame computes it again
 * and is a fresh renderer's, bit for bit. */
static void occlusion_bake_can_be_cancelled(void)
{
    nb_volume *v = test_grid(16, lump);
    nb_scene s = test_scene(v, 6, 16);
    s.width = 24, s.height = 18, s.light_steps = 4, s.ambient_occlusion = NB_AO_COMPUTE;
    float *fresh = render_image(&s, NULL, 2, 8), *b = malloc(24 * 18 * 4 * sizeof *b);
    nb_renderer *r = test_renderer(NULL, 2, 8);
    nb_err err;
    nb_frame_stats fs;
    nb_renderer_cancel(r, 1);
    CHECK(nb_render(r, &s, b, &err) == NB_CANCELLED, "the occlusion frame was not cancelled");
    nb_renderer_cancel(r, 0);
    CHECK(nb_render(r, &s, b, &err) == NB_OK, "%s", err.msg);
    nb_renderer_stats(r, &fs);
    CHECK(fs.ao_ms > 0, "a cancelled occlusion bake was kept");
    CHECK(same(fresh, b, 24 * 18 * 4), "the frame after a cancelled bake differs");
    free(fresh);
    free(b);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* nb_renderer_cancel: a frame started while it is on returns NB_CANCELLED;
 * one cancelled from another thread mid-way returns NB_CANCELLED; a
 * cancelled pass restarts the accumulation; once off, frames are as
 * before, bit for bit.  For every kernel, and the light volume's and the
 * deep map's bakes. */
static void frames_can_be_cancelled(void)
{
    nb_volume *v = procedural();
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
        nb_scene s = test_scene(v, 5, 64);
        s.width = 40, s.height = 30;
        nb_renderer *r = test_renderer((*k)->name, 2, 8);
        nb_err err;
        float *a = malloc(40 * 30 * 4 * sizeof *a), *b = malloc(40 * 30 * 4 * sizeof *b);
        CHECK(nb_render(r, &s, a, &err) == NB_OK, "%s", err.msg);
        nb_renderer_cancel(r, 1);
        CHECK(nb_render(r, &s, b, &err) == NB_CANCELLED, "%s: not cancelled", (*k)->name);
        for (int path = NB_LIGHT_VOLUME; path <= NB_LIGHT_DEEP; path++) {
            s.light = path; /* the bake stops too, and is not kept */
            nb_renderer_cancel(r, 1);
            CHECK(nb_render(r, &s, b, &err) == NB_CANCELLED, "%s: the bake went on", (*k)->name);
            nb_renderer_cancel(r, 0);
            nb_cache_counts c0, c1;
            nb_renderer_cache_counts(r, &c0);
            CHECK(nb_render(r, &s, b, &err) == NB_OK, "%s", err.msg);
            nb_renderer_cache_counts(r, &c1);
            CHECK(c1.light == c0.light + 1, "%s: a cancelled %s was kept", (*k)->name,
                  nb_light_path_name(s.light));
        }
        s.light = NB_LIGHT_MARCH;
        CHECK(nb_render(r, &s, b, &err) == NB_OK && same(a, b, 40 * 30 * 4),
              "%s: the frame after a cancel differs", (*k)->name);
        /* accumulation: two passes, a cancelled one, then a pass is pass 1 */
        nb_render_extras ex = { .accumulate = 1 };
        nb_frame_stats fs;
        CHECK(nb_render_ex(r, &s, b, &ex, &err) == NB_OK &&
                  nb_render_ex(r, &s, b, &ex, &err) == NB_OK,
              "%s", err.msg);
        nb_renderer_cancel(r, 1);
        CHECK(nb_render_ex(r, &s, b, &ex, &err) == NB_CANCELLED, "%s: pass not cancelled",
              (*k)->name);
        nb_renderer_cancel(r, 0);
        CHECK(nb_render_ex(r, &s, b, &ex, &err) == NB_OK, "%s", err.msg);
        nb_renderer_stats(r, &fs);
        CHECK(fs.passes == 1, "%s: %d passes after a cancelled one", (*k)->name, fs.passes);
        /* from another thread, during a frame of N = M = 2000 (seconds) */
        s.steps = s.light_steps = 2000;
        pthread_barrier_t go;
        pthread_barrier_init(&go, NULL, 2);
        canceller cc = { r, &go };
        pthread_t th;
        pthread_create(&th, NULL, cancel_soon, &cc);
        pthread_barrier_wait(&go);
        CHECK(nb_render(r, &s, b, &err) == NB_CANCELLED, "%s: not cancelled mid-frame", (*k)->name);
        pthread_join(th, NULL);
        pthread_barrier_destroy(&go);
        nb_renderer_cancel(r, 0);
        free(a);
        free(b);
        nb_renderer_destroy(r);
    }
    nb_volume_destroy(v);
}

/* cache.c's rule: an entry is rebuilt exactly when its key changes,
 * and a cached frame is the frame a fresh renderer makes. */
static void cache_rebuilds_only_what_changed(void)
{
    nb_scene s;
    nb_scene_defaults(&s, 5);
    nb_volume *v = procedural();
    s.volume = v;
    nb_renderer *r = test_renderer(NULL, 2, 16);
    nb_err err;
    s.width = 37, s.height = 23, s.steps = 16, s.light_steps = 4;
    float *px = malloc(64 * 48 * 4 * sizeof *px);
    /* each step: what changes, then the builds expected of boxes and kscene */
    static const struct {
        const char *what;
        unsigned boxes, kscene;
    } steps[] = {
        { "first frame", 1, 1 },
        { "same scene", 1, 1 },
        { "camera and size", 1, 1 },
        { "light direction", 1, 2 },
        { "N", 1, 3 },
        { "shadow LOD", 1, 4 },
        { "another volume", 2, 5 },
        { "same again", 2, 5 },
        { "a volume at a freed one's address", 3, 6 },
    };
    nb_volume *other = NULL;
    for (size_t i = 0; i < sizeof steps / sizeof steps[0]; i++) {
        switch (i) {
        case 2: s.yaw += 0.3, s.distance = 3, s.width = 64, s.height = 48; break;
        case 3: nb_light_dir_at(0.7, s.light_dir); break;
        case 4: s.steps = 24; break;
        case 5: s.shadow_lod = 1; break;
        case 6: other = procedural(), s.volume = other; break;
        case 8:
            nb_volume_destroy(other);
            other = procedural(); /* may well reuse the address */
            s.volume = other;
            break;
        }
        CHECK(nb_render(r, &s, px, &err) == NB_OK, "%s", err.msg);
        nb_cache_counts c;
        nb_renderer_cache_counts(r, &c);
        CHECK(c.boxes == steps[i].boxes && c.kscene == steps[i].kscene,
              "%s: built boxes %u, kscene %u times; want %u, %u", steps[i].what, c.boxes, c.kscene,
              steps[i].boxes, steps[i].kscene);
        float *fresh = render_image(&s, NULL, 1, 32);
        CHECK(same(px, fresh, (size_t)s.width * s.height * 4),
              "%s: the cached frame differs "
              "from a fresh renderer's",
              steps[i].what);
        free(fresh);
    }
    /* a failed frame leaves the cache usable */
    s.steps = 0;
    CHECK(nb_render(r, &s, px, &err) == NB_ERR_ARG, "0 steps");
    s.steps = 24;
    CHECK(nb_render(r, &s, px, &err) == NB_OK, "%s", err.msg);
    free(px);
    nb_renderer_destroy(r);
    nb_volume_destroy(other);
    nb_volume_destroy(v);
}

/* Workers: one per thread, each on cache lines of its own, and the
 * frame's counters are their sums. */
static void workers_own_their_cache_lines(void)
{
    nb_volume *v = procedural();
    nb_renderer *r = test_renderer(NULL, 3, 8);
    nb_err err;
    size_t size = 0;
    const char *prev = NULL;
    for (int i = 0; i < 3; i++) {
        const char *w = nb_renderer_worker_at(r, i, &size);
        CHECK(w && (uintptr_t)w % 64 == 0, "worker %d at %p is not on a cache line", i, (void *)w);
        CHECK(size % 64 == 0 && size >= 64, "a worker is %zu bytes", size);
        CHECK(!prev || w - prev == (ptrdiff_t)size, "workers %d and %d overlap", i - 1, i);
        prev = w;
    }
    CHECK(nb_renderer_worker_at(r, 3, &size) == NULL, "a fourth worker");
    nb_scene s;
    nb_scene_defaults(&s, 4);
    s.volume = v;
    s.width = 45, s.height = 31, s.steps = 10;
    float *px = malloc(45 * 31 * 4 * sizeof *px);
    for (int frame = 0; frame < 2; frame++) { /* counters restart each frame */
        CHECK(nb_render(r, &s, px, &err) == NB_OK, "%s", err.msg);
        nb_frame_stats fs;
        nb_renderer_stats(r, &fs);
        CHECK(fs.rays > 0 && fs.rays <= 45 * 31, "frame %d: %llu rays", frame,
              (unsigned long long)fs.rays);
        CHECK(fs.hits > 0 && fs.hits <= fs.rays, "%llu hits", (unsigned long long)fs.hits);
        CHECK(fs.view_samples == fs.hits * 10 && fs.light_samples == 0,
              "frame %d: %llu view samples for %llu hits at N = 10", frame,
              (unsigned long long)fs.view_samples, (unsigned long long)fs.hits);
    }
    free(px);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

static void procedural_cloud_is_deterministic(void)
{
    nb_volume *v = procedural();
    nb_volume_info info;
    nb_volume_get_info(v, &info);
    CHECK(info.nx == 128 && info.ny == 64 && info.nz == 128, "%d %d %d", info.nx, info.ny, info.nz);
    CHECK(info.type == NB_U8, "type");
    uint64_t h = 1469598103934665603ull; /* FNV-1a over the texels */
    long filled = 0;
    for (int k = 0; k < info.nz; k++)
        for (int j = 0; j < info.ny; j++)
            for (int i = 0; i < info.nx; i++) {
                int t = (int)lround(nb_volume_texel(v, 0, i, j, k) * 255);
                filled += t > 0;
                h = (h ^ (uint64_t)t) * 1099511628211ull;
            }
    printf("  procedural: %ld of %d texels non-zero, hash %016llx\n", filled,
           info.nx * info.ny * info.nz, (unsigned long long)h);
    CHECK(h == NB_PROCEDURAL_HASH, "texel hash %016llx changed", (unsigned long long)h);
    CHECK(filled > 50000 && filled < 600000, "%ld texels non-zero", filled);
    nb_volume_destroy(v);
}

static void check_kernel(const char *kernel, image_diff d, void *user)
{
    const int mode = *(const int *)user;
    printf("  %-7s mode %d: max |kernel - reference| %.2e, rms %.2e\n", kernel, mode, d.max, d.rms);
    CHECK(d.max < 1.0 / 4096, "%s mode %d: max difference %g", kernel, mode, d.max);
}

/* Every float kernel against the double reference at the defaults. */
static void kernels_match_reference(void)
{
    nb_volume *v = procedural();
    for (int mode = 1; mode <= 7; mode++) {
        nb_scene s;
        nb_scene_defaults(&s, mode);
        s.volume = v;
        s.width = 96, s.height = 72;
        free(each_kernel_vs_reference(&s, check_kernel, &mode));
    }
    nb_volume_destroy(v);
}

static void bad_requests_are_refused(void)
{
    nb_renderer *r;
    nb_err err;
    nb_renderer_desc bad_kernel = { .kernel = "avx9" }, bad_tile = { .tile = -3 },
                     bad_threads = { .threads = 100000 };
    CHECK(nb_renderer_create(&bad_kernel, &r, &err) == NB_ERR_ARG && !r, "unknown kernel");
    CHECK(nb_renderer_create(&bad_tile, &r, &err) == NB_ERR_ARG, "tile -3");
    CHECK(nb_renderer_create(&bad_threads, &r, &err) == NB_ERR_ARG, "100000 threads");
    nb_renderer_desc d = { .threads = 0 };
    CHECK(nb_renderer_create(&d, &r, &err) == NB_OK, "%s", err.msg);
    nb_scene s;
    nb_scene_defaults(&s, 5);
    float px[4];
    s.width = s.height = 1;
    CHECK(nb_render(r, &s, px, &err) == NB_ERR_ARG, "no volume");
    nb_volume *v = procedural();
    s.volume = v;
    s.steps = 0;
    CHECK(nb_render(r, &s, px, &err) == NB_ERR_ARG && strstr(err.msg, "steps"), "0 steps: %s",
          err.msg);
    s.steps = 64;
    s.scattering[0] = 1;
    CHECK(nb_render(r, &s, px, &err) == NB_ERR_ARG && strstr(err.msg, "mode 7"), "rgb in mode 5");
    s.scattering[0] = NAN;
    CHECK(nb_render(r, &s, px, &err) == NB_ERR_ARG, "NaN scattering");
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

static const nb_case cases[] = {
    { "camera_matches_the_matrix_inverse", camera_matches_the_matrix_inverse },
    { "threads_and_tiles_change_no_pixel", threads_and_tiles_change_no_pixel },
    { "a_renderer_renders_many_frames", a_renderer_renders_many_frames },
    { "tiles_rendered_in_parts_make_the_frame", tiles_rendered_in_parts_make_the_frame },
    { "frames_can_be_cancelled", frames_can_be_cancelled },
    { "procedural_cloud_is_deterministic", procedural_cloud_is_deterministic },
    { "kernels_match_reference", kernels_match_reference },
    { "cache_rebuilds_only_what_changed", cache_rebuilds_only_what_changed },
    { "workers_own_their_cache_lines", workers_own_their_cache_lines },
    { "bad_requests_are_refused", bad_requests_are_refused },
    { "occlusion_bake_can_be_cancelled", occlusion_bake_can_be_cancelled },
};
NB_TEST_MAIN(cases)
