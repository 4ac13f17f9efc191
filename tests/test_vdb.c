/* test_vdb.c: OpenVDB files.  A grid written as a VDB reads back as the
 * same grid (box, sizes, every texel); it renders the NRRD's image; odd and
 * broken files are refused with one clear message and nothing loaded; the
 * memory limit says the size and the downsample that fits; NRRD to NRRD
 * converts types.  Skipped when the build has no OpenVDB. */
#define _GNU_SOURCE
#include <unistd.h>

#include "cli.h"
#include "ktest.h"
#include "nimbus_test.h"

static const char *path_in(const char *name)
{
    static char p[4][512];
    static int k;
    char *s = p[k++ % 4];
    snprintf(s, sizeof p[0], "%s/%s", test_dir(), name);
    return s;
}

/* A random 8-bit grid with zero margins, in an off-centre box. */
static nb_volume *grid8(void)
{
    enum { NX = 21, NY = 13, NZ = 17 };
    static uint8_t t[NX * NY * NZ];
    unsigned s = 99;
    for (int z = 0; z < NZ; z++)
        for (int y = 0; y < NY; y++)
            for (int x = 0; x < NX; x++) {
                s = s * 1664525u + 1013904223u;
                int inside = x > 2 && x < NX - 3 && y > 1 && y < NY - 2 && z > 2 && z < NZ - 2;
                t[(z * NY + y) * NX + x] = inside ? (uint8_t)(s >> 24) : 0;
            }
    const double lo[3] = { -1.3, -0.4, 0.25 }, hi[3] = { 0.8, 0.9, 2.0 };
    nb_volume *v = NULL;
    nb_err err;
    CHECK(nb_volume_create(NX, NY, NZ, NB_U8, t, lo, hi, "grid8", &v, &err) == NB_OK, "%s",
          err.msg);
    return v;
}

/* grid8, written as a VDB file `name` in the test directory. */
static nb_volume *grid8_as_vdb(const char *name)
{
    nb_volume *v = grid8();
    nb_err err;
    CHECK(nb_volume_save(v, path_in(name), NB_F32, &err) == NB_OK, "%s", err.msg);
    return v;
}

static int have_vdb(void)
{
    nb_err err;
    if (nb_vdb_write_odd(path_in("probe.vdb"), NB_VDB_ODD_NAMED, &err) == NB_ERR_UNSUPPORTED) {
        printf("skipped: %s\n", err.msg);
        check_skipped = 1;
        return 0;
    }
    return 1;
}

/* Every texel of a and b, as densities, and their boxes. */
static void same_grid(const nb_volume *a, const nb_volume *b, double tol, const char *what)
{
    nb_volume_info ia, ib;
    nb_volume_get_info(a, &ia);
    nb_volume_get_info(b, &ib);
    CHECK(ia.nx == ib.nx && ia.ny == ib.ny && ia.nz == ib.nz, "%s: %dx%dx%d against %dx%dx%d", what,
          ia.nx, ia.ny, ia.nz, ib.nx, ib.ny, ib.nz);
    for (int c = 0; c < 3; c++) {
        CHECK_NEAR(ib.bbox_min[c], ia.bbox_min[c], 1e-12, "%s: box min %d", what, c);
        CHECK_NEAR(ib.bbox_max[c], ia.bbox_max[c], 1e-12, "%s: box max %d", what, c);
    }
    if (ia.nx != ib.nx || ia.ny != ib.ny || ia.nz != ib.nz)
        return;
    double worst = 0;
    for (int k = 0; k < ia.nz; k++)
        for (int j = 0; j < ia.ny; j++)
            for (int i = 0; i < ia.nx; i++)
                worst = fmax(worst,
                             fabs(nb_volume_texel(a, 0, i, j, k) - nb_volume_texel(b, 0, i, j, k)));
    CHECK(worst <= tol, "%s: a texel differs by %g", what, worst);
}

static void a_grid_reads_back_the_same(void)
{
    if (!have_vdb())
        return;
    nb_volume *v = grid8_as_vdb("g.vdb"), *w = NULL, *x = NULL;
    nb_err err;
    CHECK(nb_volume_open(path_in("g.vdb"), &w, &err) == NB_OK, "%s", err.msg);
    if (w)
        same_grid(v, w, 6e-8, "NRRD grid to VDB"); /* t / 255 in float: within its rounding */
    /* and back to an 8-bit NRRD: the very bytes */
    CHECK(w && nb_volume_save(w, path_in("g.nhdr"), NB_U8, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_volume_open(path_in("g.nhdr"), &x, &err) == NB_OK, "%s", err.msg);
    if (x) {
        same_grid(v, x, 0, "VDB to 8-bit NRRD");
        nb_volume_info xi;
        nb_volume_get_info(x, &xi);
        CHECK(xi.type == NB_U8, "the NRRD is not 8-bit");
    }
    /* NRRD to float NRRD */
    nb_volume *f = NULL;
    CHECK(nb_volume_save(v, path_in("f.nhdr"), NB_F32, &err) == NB_OK &&
              nb_volume_open(path_in("f.nhdr"), &f, &err) == NB_OK,
          "%s", err.msg);
    if (f)
        same_grid(v, f, 6e-8, "8-bit NRRD to float NRRD");
    nb_volume_destroy(f);
    nb_volume_destroy(x);
    nb_volume_destroy(w);
    nb_volume_destroy(v);
}

/* Its VDB renders the NRRD's image, every stage, within float rounding. */
static void a_vdb_renders_the_nrrd_image(void)
{
    if (!have_vdb())
        return;
    nb_volume *v = grid8_as_vdb("r.vdb"), *w = NULL;
    nb_err err;
    CHECK(nb_volume_open(path_in("r.vdb"), &w, &err) == NB_OK, "%s", err.msg);
    for (int mode = 1; w && mode <= 7; mode++) {
        nb_scene s = test_scene(v, mode, 64);
        s.width = 48, s.height = 36;
        nb_scene t = s;
        t.volume = w;
        float *a = render_image(&s, NULL, 2, 16), *b = render_image(&t, NULL, 2, 16);
        double mean;
        double d = a && b ? max_diff(a, b, (size_t)48 * 36 * 4, &mean) : INFINITY;
        printf("  stage %d: VDB against NRRD, max difference %.3g\n", mode, d);
        CHECK(d <= 1e-6, "stage %d: the VDB's image differs by %g", mode, d);
        free(a);
        free(b);
    }
    nb_volume_destroy(w);
    nb_volume_destroy(v);
}

/* Each odd file: one line naming the file and the fault, nothing loaded. */
static void odd_files_are_refused(void)
{
    if (!have_vdb())
        return;
    static const struct {
        int what;
        const char *want;
    } rows[] = {
        { NB_VDB_ODD_NO_FLOAT, "no float grid" },
        { NB_VDB_ODD_EMPTY, "empty" },
        { NB_VDB_ODD_ROTATED, "rotated or sheared" },
        { NB_VDB_ODD_NAN,
          "grid 'density': the value at index (0, 0, 0) is nan; densities must be finite" },
        { NB_VDB_ODD_INF, "the value at index (0, 0, 0) is inf; densities must be finite" },
        { NB_VDB_ODD_TWO_FLOATS, "--grid" },
        { NB_VDB_ODD_HUGE_BOX, "box out of range" },
        { NB_VDB_ODD_FAR_APART, "a side of 1073741827 texels" },
        { NB_VDB_ODD_PAST_BOX_MAX,
          "reaches -1.5e+30 on axis x; nimbus takes boxes within +-1e+30" },
        { NB_VDB_ODD_AT_EDGE, "active voxel at index 2147483000 (axis x), past +-1073741824" },
        { NB_VDB_ODD_TWO_DENSITIES, "--grid 'density#1' .. 'density#2'" },
    };
    nb_err err;
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const char *p = path_in("odd.vdb");
        CHECK(nb_vdb_write_odd(p, rows[i].what, &err) == NB_OK, "%s", err.msg);
        nb_volume *v = NULL;
        err.msg[0] = '\0';
        nb_status s = nb_volume_open(p, &v, &err);
        CHECK(s != NB_OK && !v && strstr(err.msg, rows[i].want) && strstr(err.msg, "odd.vdb") &&
                  !strchr(err.msg, '\n'),
              "case %d: status %d, '%s', want '%s'", rows[i].what, s, err.msg, rows[i].want);
        nb_volume_destroy(v);
    }
    /* a level set: refused, saying how to read it; as fog: 1 inside.  A
     * double grid and a float grid saved as half read as floats. */
    const char *ls = path_in("ls.vdb");
    CHECK(nb_vdb_write_odd(ls, NB_VDB_ODD_LEVEL_SET, &err) == NB_OK, "%s", err.msg);
    nb_volume *vl = NULL;
    CHECK(nb_volume_open(ls, &vl, &err) == NB_ERR_UNSUPPORTED && !vl &&
              strstr(err.msg, "grid 'surface' is a level set") &&
              strstr(err.msg, "--level-set fog"),
          "%s", err.msg);
    nb_volume_request fog = { .level_set_fog = 1 };
    CHECK(nb_volume_open_ex(ls, &fog, &vl, &err) == NB_OK, "%s", err.msg);
    if (vl) {
        nb_volume_info il;
        nb_volume_get_info(vl, &il);
        CHECK(il.vmin == 0 && il.vmax == 1 && il.bbox_max[0] > 0.9 && il.bbox_max[0] < 1.5,
              "the sphere as fog: %g .. %g, box to %g", il.vmin, il.vmax, il.bbox_max[0]);
        CHECK(nb_volume_sample(vl, 0, (double[3]){ 0, 0, 0 }) == 1 &&
                  nb_volume_sample(vl, 0, (double[3]){ 0.5, 0, 0 }) == 1,
              "inside the sphere: not 1");
    }
    nb_volume_destroy(vl);
    const int kinds[2] = { NB_VDB_ODD_DOUBLE, NB_VDB_ODD_HALF };
    for (int k = 0; k < 2; k++) {
        const char *pk = path_in("kind.vdb");
        CHECK(nb_vdb_write_odd(pk, kinds[k], &err) == NB_OK, "%s", err.msg);
        nb_volume *vk = NULL;
        CHECK(nb_volume_open(pk, &vk, &err) == NB_OK, "%s: %s", k ? "half" : "double", err.msg);
        if (vk) {
            nb_volume_info ik;
            nb_volume_get_info(vk, &ik);
            CHECK(ik.nx == 6 && ik.vmin == 0 && ik.vmax == 0.5 &&
                      nb_volume_texel(vk, 0, 1, 1, 1) == 0.5f,
                  "%s: %d texels, %g .. %g", k ? "half" : "double", ik.nx, ik.vmin, ik.vmax);
        }
        nb_volume_destroy(vk);
    }
    /* values below 0: read as 0 and counted, or refused on request, at
     * their index */
    const char *neg = path_in("neg.vdb");
    CHECK(nb_vdb_write_odd(neg, NB_VDB_ODD_NEGATIVE, &err) == NB_OK, "%s", err.msg);
    nb_volume *vn = NULL;
    CHECK(nb_volume_open(neg, &vn, &err) == NB_OK, "%s", err.msg);
    if (vn) {
        nb_volume_info in;
        nb_volume_get_info(vn, &in);
        CHECK(in.negatives == 64 && in.lowest == -0.5 && in.vmin == 0 && in.vmax == 0,
              "negatives %lld, lowest %g, densities %g .. %g", in.negatives, in.lowest, in.vmin,
              in.vmax);
    }
    nb_volume_destroy(vn);
    vn = NULL;
    nb_volume_request refuse = { .refuse_negative = 1 };
    CHECK(nb_volume_open_ex(neg, &refuse, &vn, &err) != NB_OK && !vn &&
              strstr(err.msg, "index (0, 0, 0) is -0.5; densities must be finite and >= 0 "
                              "(--negative refuse"),
          "%s", err.msg);
    /* two grids of one name: each reached by NAME#K */
    const char *two = path_in("two.vdb");
    CHECK(nb_vdb_write_odd(two, NB_VDB_ODD_TWO_DENSITIES, &err) == NB_OK, "%s", err.msg);
    for (int k = 1; k <= 2; k++) {
        char want[32];
        snprintf(want, sizeof want, "density#%d", k);
        nb_volume_request rk = { .grid = want };
        nb_volume *vk = NULL;
        nb_volume_info ik;
        CHECK(nb_volume_open_ex(two, &rk, &vk, &err) == NB_OK, "%s: %s", want, err.msg);
        if (vk) {
            nb_volume_get_info(vk, &ik);
            CHECK(fabs(ik.vmax - (k == 1 ? 0.25 : 0.75)) < 1e-6, "%s: max %g", want, ik.vmax);
        }
        nb_volume_destroy(vk);
    }
    /* a float grid picked by name, or the only one; a missing name lists them */
    const char *p = path_in("named.vdb");
    CHECK(nb_vdb_write_odd(p, NB_VDB_ODD_NAMED, &err) == NB_OK, "%s", err.msg);
    nb_volume *v = NULL;
    CHECK(nb_volume_open(p, &v, &err) == NB_OK, "the only float grid: %s", err.msg);
    CHECK(!v || !nb_volume_grids(v), "grids listed unasked");
    nb_volume_destroy(v);
    v = NULL;
    /* listed (nimbus info): the grid read, then each with its type and class */
    nb_volume_request listed = { .list_grids = 1 };
    CHECK(nb_volume_open_ex(p, &listed, &v, &err) == NB_OK, "%s", err.msg);
    const char *lines = v ? nb_volume_grids(v) : NULL;
    CHECK(lines && strstr(lines, "the grid read: smoke;") &&
              strstr(lines, "labels (int32, unknown): voxels 1 x 1 x 1, 0 active") &&
              strstr(lines, "not read by nimbus") &&
              strstr(lines, "smoke (float, unknown): voxels 1 x 1 x 1, 64 active in 4 x 4 x 4 "
                            "(index 0, 0, 0 .. "
                            "3, 3, 3), "
                            "values 0.5 .. 0.5"),
          "the listing: %s", lines ? lines : "(none)");
    nb_volume_destroy(v);
    v = NULL;
    nb_volume_request rq = { .grid = "fog" };
    CHECK(nb_volume_open_ex(p, &rq, &v, &err) != NB_OK && !v && strstr(err.msg, "smoke") &&
              strstr(err.msg, "labels"),
          "a missing grid: %s", err.msg);
    CHECK(nb_vdb_write_odd(p, NB_VDB_ODD_TWO_FLOATS, &err) == NB_OK, "%s", err.msg);
    rq.grid = "heat";
    CHECK(nb_volume_open_ex(p, &rq, &v, &err) == NB_OK, "--grid heat: %s", err.msg);
    nb_volume_info vi;
    if (v) {
        nb_volume_get_info(v, &vi);
        CHECK(vi.vmax == 0.25, "heat's values: %g", vi.vmax);
    }
    nb_volume_destroy(v);
    /* truncated at every length up to the whole: refused or the whole grid */
    nb_volume *g = grid8();
    CHECK(nb_volume_save(g, path_in("t.vdb"), NB_F32, &err) == NB_OK, "%s", err.msg);
    FILE *f = fopen(path_in("t.vdb"), "rb");
    static char bytes[1 << 16];
    size_t n = f ? fread(bytes, 1, sizeof bytes, f) : 0;
    if (f)
        fclose(f);
    for (size_t cut = 0; cut < n; cut += cut < 64 ? 1 : 97) {
        f = fopen(path_in("cut.vdb"), "wb");
        fwrite(bytes, 1, cut, f);
        fclose(f);
        v = NULL;
        err.msg[0] = '\0';
        nb_status s = nb_volume_open(path_in("cut.vdb"), &v, &err);
        if (v)
            printf("  cut at %zu of %zu loaded\n", cut, n);
        CHECK(s != NB_OK ? !v && err.msg[0] : v != NULL, "cut at %zu: status %d, '%s'", cut, s,
              err.msg);
        if (v)
            same_grid(g, v, 6e-8, "a cut file that loaded");
        nb_volume_destroy(v);
    }
    nb_volume_destroy(g);
}

/* Past the memory limit: the size needed and the downsample that fits;
 * with it, the K^3 means. */
static void the_memory_limit_names_the_way_out(void)
{
    if (!have_vdb())
        return;
    nb_volume *g = grid8_as_vdb("m.vdb"), *v = NULL;
    nb_err err;
    /* rendered with the march: the reader holds the tree (12 leaves of
     * 2,176 bytes) and the 21 x 13 x 17 float texels (18.6 KB): over 36 KB;
     * downsampled 2, 11 x 7 x 9 of them (2.8 KB) fit */
    nb_volume_request rq = { .max_bytes = 36e3, .light_paths = 1u << NB_LIGHT_MARCH };
    CHECK(nb_volume_open_ex(path_in("m.vdb"), &rq, &v, &err) == NB_ERR_NOMEM && !v &&
              strstr(err.msg, "21 x 13 x 17") && strstr(err.msg, "--downsample 2"),
          "over the limit: %s", err.msg);
    rq.downsample = 2;
    CHECK(nb_volume_open_ex(path_in("m.vdb"), &rq, &v, &err) == NB_OK, "%s", err.msg);
    if (v) {
        nb_volume_info vi;
        nb_volume_get_info(v, &vi);
        CHECK(vi.nx == 11 && vi.ny == 7 && vi.nz == 9, "downsampled to %dx%dx%d", vi.nx, vi.ny,
              vi.nz);
        /* texel (4, 2, 3) spans voxels 84/11 .. 105/11 in x (21 voxels in 11
         * texels), 26/7 .. 39/7 in y (13 in 7), 51/9 .. 68/9 in z (17 in 9):
         * the mean of what lies under it, voxel by voxel */
        const int full[3] = { 21, 13, 17 }, n[3] = { 11, 7, 9 }, t[3] = { 4, 2, 3 };
        double sum = 0;
        for (int k = 0; k < 17; k++)
            for (int j = 0; j < 13; j++)
                for (int i = 0; i < 21; i++) {
                    const int c[3] = { i, j, k };
                    double w = 1;
                    for (int a = 0; a < 3; a++) { /* the overlap of [c, c+1] and the texel */
                        const double lo = fmax(c[a], t[a] * (double)full[a] / n[a]),
                                     hi = fmin(c[a] + 1, (t[a] + 1) * (double)full[a] / n[a]);
                        w *= hi > lo ? (hi - lo) * n[a] / full[a] : 0;
                    }
                    sum += w * nb_volume_texel(g, 0, i, j, k);
                }
        CHECK_NEAR(nb_volume_texel(v, 0, 4, 2, 3), sum, 1e-6, "a box filter's mean");
        CHECK_NEAR(vi.bbox_max[0] - vi.bbox_min[0], 2.1, 1e-12, "the box still spans 21 voxels");
    }
    /* a NRRD downsampled is the same grid as its VDB downsampled */
    nb_volume *w = NULL;
    CHECK(nb_volume_save(g, path_in("m.nhdr"), NB_U8, &err) == NB_OK &&
              nb_volume_open_ex(path_in("m.nhdr"), &rq, &w, &err) == NB_OK,
          "%s", err.msg);
    if (v && w)
        same_grid(v, w, 6e-8, "a NRRD and its VDB, downsampled by 2");
    nb_volume_destroy(w);
    nb_volume_destroy(v);
    v = NULL;
    rq = (nb_volume_request){ .density_scale = 4 };
    CHECK(nb_volume_open_ex(path_in("m.vdb"), &rq, &v, &err) == NB_OK, "%s", err.msg);
    if (v)
        CHECK_NEAR(nb_volume_texel(v, 0, 10, 6, 8), 4 * nb_volume_texel(g, 0, 10, 6, 8), 1e-6,
                   "--density-scale 4");
    nb_volume_destroy(v);
    nb_volume_destroy(g);
}

/* A VDB's occupancy map is its own leaves' and tiles': never emptier than
 * the texels' (lossless: skipping on and off give the same frames, bit for
 * bit), at most a leaf's width coarser. */
static void the_occupancy_is_the_grids_own(void)
{
    if (!have_vdb())
        return;
    nb_volume *g = NULL, *v = NULL;
    nb_err err;
    CHECK(nb_volume_procedural(&g, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_volume_save(g, path_in("o.vdb"), NB_F32, &err) == NB_OK &&
              nb_volume_open(path_in("o.vdb"), &v, &err) == NB_OK,
          "%s", err.msg);
    if (!v)
        return;
    nb_volume_info gi, vi;
    nb_volume_get_info(g, &gi);
    nb_volume_get_info(v, &vi);
    printf("  empty bricks: %lld of %lld from the VDB's leaves, %lld from the texels\n",
           vi.empty_bricks, vi.bricks, gi.empty_bricks);
    CHECK(vi.bricks == gi.bricks && vi.empty_bricks <= gi.empty_bricks,
          "the VDB's map is emptier than its texels: %lld > %lld", vi.empty_bricks,
          gi.empty_bricks);
    for (int mode = 4; mode <= 6; mode++) {
        nb_scene s = test_scene(v, mode, 200);
        s.width = 40, s.height = 30;
        float *a = malloc(40 * 30 * 4 * sizeof *a), *b = malloc(40 * 30 * 4 * sizeof *b);
        for (int skip = 0; skip < 2; skip++) {
            nb_renderer_desc d = { .threads = 2, .tile = 8, .no_skip = !skip };
            nb_renderer *r = NULL;
            CHECK(nb_renderer_create(&d, &r, &err) == NB_OK &&
                      nb_render(r, &s, skip ? b : a, &err) == NB_OK,
                  "%s", err.msg);
            nb_renderer_destroy(r);
        }
        CHECK(!memcmp(a, b, 40 * 30 * 4 * sizeof *a), "stage %d: skipping changed a pixel", mode);
        free(a);
        free(b);
    }
    nb_volume_destroy(v);
    nb_volume_destroy(g);
}

/* The practice's data sets as VDB files: the same grids, and stage 6 at
 * 640 x 480 within 1e-6 of the NRRD's image (the check). */
static void data_set_as_vdb(const char *name, const nb_volume *v)
{
    char p[600];
    snprintf(p, sizeof p, "%s/%s.vdb", test_dir(), name);
    nb_volume *w = NULL;
    nb_err err;
    double t0 = nb_clock_ms();
    CHECK(nb_volume_save(v, p, NB_F32, &err) == NB_OK, "%s", err.msg);
    double t1 = nb_clock_ms();
    CHECK(nb_volume_open(p, &w, &err) == NB_OK, "%s", err.msg);
    double t2 = nb_clock_ms();
    if (!w)
        return;
    same_grid(v, w, 6e-8, name);
    nb_scene s = test_scene(v, 6, 64);
    nb_scene t = s;
    t.volume = w;
    float *a = render_image(&s, NULL, 2, 32), *b = render_image(&t, NULL, 2, 32);
    double mean = 0, d = a && b ? max_diff(a, b, (size_t)s.width * s.height * 4, &mean) : INFINITY;
    printf("  %s: written in %.0f ms, read in %.0f ms; stage 6 %dx%d: max difference %.3g, "
           "mean %.3g\n",
           name, t1 - t0, t2 - t1, s.width, s.height, d, mean);
    CHECK(d <= 1e-6, "%s: stage 6 differs by %g", name, d);
    free(a);
    free(b);
    nb_volume_destroy(w);
}

static void data_sets_as_vdb(void)
{
    if (have_vdb())
        each_data_set(data_set_as_vdb);
}

/* The last reader's process's peak resident memory, MB. */
static double reader_mb(void) { return nb_vdb_reader_peak() / (1 << 20); }

/* Only the grid rendered is read: beside three grids of 160^3 voxels
 * (16 MB each dense, in the file and in OpenVDB's tree), a small density
 * costs the reader's process what a small file does, in a file with grid
 * offsets (io::File's) and in one without (io::Stream's, whose grids are
 * skipped by their topology).  A grid past --max-memory is refused from its
 * topology, before its voxels are read.  (Not under a sanitizer: its
 * shadow and quarantine are memory of their own.) */
static void only_the_rendered_grid_is_read(void)
{
    if (!have_vdb())
        return;
    nb_err err;
    nb_volume *v = NULL;
    const char *small = path_in("small.vdb");
    CHECK(nb_vdb_write_odd(small, NB_VDB_ODD_HALF, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_volume_open(small, &v, &err) == NB_OK, "%s", err.msg);
    nb_volume_destroy(v);
    const double base = reader_mb();
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
    const int measured = 0;
#else
    const int measured = 1;
#endif
    /* a grid written as an instance of another reads its tree */
    const char *inst = path_in("instance.vdb");
    CHECK(nb_vdb_write_odd(inst, NB_VDB_ODD_INSTANCE, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_volume_open(inst, &v, &err) == NB_OK, "%s", err.msg);
    if (v) {
        nb_volume_info vi;
        nb_volume_get_info(v, &vi);
        CHECK(vi.nx == 6 && vi.vmax == 0.5f && nb_volume_texel(v, 0, 4, 4, 4) == 0.5f,
              "the instance: %dx%dx%d, %g .. %g", vi.nx, vi.ny, vi.nz, vi.vmin, vi.vmax);
    }
    nb_volume_destroy(v);
    const int kinds[] = { NB_VDB_ODD_BIG_EXTRAS, NB_VDB_ODD_BIG_EXTRAS_STREAM };
    for (int k = 0; k < 2; k++) {
        const char *p = path_in(k ? "extras_stream.vdb" : "extras.vdb");
        CHECK(nb_vdb_write_odd(p, kinds[k], &err) == NB_OK, "%s", err.msg);
        v = NULL;
        CHECK(nb_volume_open(p, &v, &err) == NB_OK, "%s", err.msg);
        if (v) {
            nb_volume_info vi;
            nb_volume_get_info(v, &vi);
            CHECK(vi.nx == 10 && vi.ny == 10 && vi.nz == 10 && vi.vmax == 0.5f,
                  "%s: density read (%dx%dx%d, up to %g)", p, vi.nx, vi.ny, vi.nz, vi.vmax);
        }
        nb_volume_destroy(v);
        const double mb = reader_mb();
        printf("%s: the reader's process at most %.1f MB, %.1f MB over a small file's\n", p, mb,
               mb - base);
        CHECK(!measured || mb - base < 16, "%s: the reader took %.1f MB over a small file's", p,
              mb - base);
    }
    const char *big = path_in("big.vdb");
    CHECK(nb_vdb_write_odd(big, NB_VDB_ODD_BIG_DENSITY, &err) == NB_OK, "%s", err.msg);
    nb_volume_request rq = { .max_bytes = 20e6 };
    v = NULL;
    CHECK(nb_volume_open_ex(big, &rq, &v, &err) == NB_ERR_NOMEM && !v &&
              strstr(err.msg, "162 x 162 x 162"),
          "past the limit: %s", err.msg);
    const double mb = reader_mb();
    printf("refused: the reader's process at most %.1f MB, %.1f MB over a small file's\n", mb,
           mb - base);
    CHECK(!measured || mb - base < 8, "refused, the reader took %.1f MB over a small file's",
          mb - base);
    rq.max_bytes = 0;
    CHECK(nb_volume_open_ex(big, &rq, &v, &err) == NB_OK, "%s", err.msg); /* (it is readable) */
    nb_volume_destroy(v);
}

/* A VDB from elsewhere (off the origin, voxels 0.25 wide) reads with
 * OpenVDB's edges: nimbus's samples, across the box and half a voxel past
 * it, are OpenVDB's own trilinear samples (tools::BoxSampler), the values
 * fading to 0 past the last active voxel. */
static void edges_are_openvdbs(void)
{
    if (!have_vdb())
        return;
    nb_err err;
    const char *p = path_in("off.vdb");
    CHECK(nb_vdb_write_odd(p, NB_VDB_ODD_OFF_ORIGIN, &err) == NB_OK, "%s", err.msg);
    nb_volume *v = NULL;
    CHECK(nb_volume_open(p, &v, &err) == NB_OK, "%s", err.msg);
    if (!v)
        return;
    nb_volume_info vi;
    nb_volume_get_info(v, &vi);
    /* active voxels 5..16 (x): cells from 1 + 0.25 (4 - 1/2) to 1 + 0.25 (17 + 1/2) */
    CHECK(vi.nx == 14 && vi.ny == 14 && vi.nz == 14, "%dx%dx%d texels", vi.nx, vi.ny, vi.nz);
    CHECK_NEAR(vi.bbox_min[0], 1 + 0.25 * 3.5, 1e-12, "the box's x");
    CHECK_NEAR(vi.bbox_max[1], 2 + 0.25 * (-3 + 11 + 1.5), 1e-12, "the box's y");
    enum { N = 4000 };
    static double pts[N][3], want[N];
    uint32_t h = 7;
    for (int i = 0; i < N; i++)
        for (int a = 0; a < 3; a++) { /* the box and 0.125 past it, each side */
            h = h * 1664525u + 1013904223u;
            const double u = (h >> 8) / (double)(1u << 24);
            pts[i][a] = vi.bbox_min[a] - 0.125 + u * (vi.bbox_max[a] - vi.bbox_min[a] + 0.25);
        }
    CHECK(nb_vdb_box_sample(p, N, (const double(*)[3])pts, want, &err) == NB_OK, "%s", err.msg);
    double worst = 0, edge = 0;
    for (int i = 0; i < N; i++) {
        const double got = nb_volume_sample(v, 0, pts[i]);
        worst = fmax(worst, fabs(got - want[i]));
        edge = fmax(edge, want[i] * (pts[i][0] < vi.bbox_min[0] + 0.25)); /* the first voxel */
    }
    printf("nimbus against OpenVDB's BoxSampler at %d points: worst %.3g (OpenVDB up to %.3g "
           "within a voxel of the box's low x face)\n",
           N, worst, edge);
    CHECK(worst < 1e-6, "nimbus's samples differ from OpenVDB's by %g", worst);
    CHECK(edge > 0.05, "the test reaches no density at the edge (%g)", edge);
    nb_volume_destroy(v);
}

/* A corpus of the kinds of file users bring: each opens, as `nimbus render
 * --volume FILE --mode 6` does it (no camera option), framed and lit: the
 * camera outside the box, the volume covering between 1% and 90% of the
 * frame, not cut by its edges (every border pixel's alpha under 0.5), and
 * lit (its brightest covered pixel 0.1 above the background). */
static void a_corpus_opens_framed(void)
{
    if (!have_vdb())
        return;
    static const struct {
        int what;
        const char *name, *extra;
    } files[] = {
        { NB_VDB_ODD_PLUME, "a Houdini-like plume (0.48 voxels, off-origin, half, negatives)",
          NULL },
        { NB_VDB_ODD_PYRO, "a small sim in its own units (0.004 voxels, densities to 80)", NULL },
        { NB_VDB_ODD_OFF_ORIGIN, "noise off the origin (0.25 voxels)", NULL },
        { NB_VDB_ODD_LEVEL_SET, "a level set, as fog", "fog" },
        { NB_VDB_ODD_DOUBLE, "a double grid", NULL },
        { NB_VDB_ODD_HALF, "a half grid", NULL },
        { NB_VDB_ODD_NAMED, "a float grid named smoke beside an int grid", NULL },
    };
    nb_err err;
    nb_renderer *r = NULL;
    CHECK(nb_renderer_create(&(nb_renderer_desc){ .threads = 1 }, &r, &err) == NB_OK, "%s",
          err.msg);
    enum { W = 160, H = 120 };
    static float px[W * H * 4];
    for (size_t f = 0; r && f < sizeof files / sizeof files[0]; f++) {
        const char *p = path_in("corpus.vdb");
        CHECK(nb_vdb_write_odd(p, files[f].what, &err) == NB_OK, "%s", err.msg);
        char *argv[] = { "render",
                         "--volume",
                         (char *)p,
                         "--mode",
                         "6",
                         "--width",
                         "160",
                         "--height",
                         "120",
                         "--level-set",
                         files[f].extra ? (char *)files[f].extra : "refuse",
                         "-q",
                         NULL };
        nb_cli c;
        nb_volume *v = NULL;
        const int opened = nb_cli_parse(12, argv, NULL, &c) == 0 &&
                           nb_cli_load_volume(&c.voice, c.volume, &c.open, &v) == 0 &&
                           nb_cli_frame(&c, v) == 0;
        CHECK(opened, "%s: not opened", files[f].name);
        if (!opened) {
            nb_volume_destroy(v);
            continue;
        }
        nb_scene s = c.scene;
        s.volume = v;
        nb_volume_info vi;
        nb_volume_get_info(v, &vi);
        double r2 = 0; /* the box's bounding sphere, which the camera orbits outside */
        for (int a = 0; a < 3; a++)
            r2 += 0.25 * (vi.bbox_max[a] - vi.bbox_min[a]) * (vi.bbox_max[a] - vi.bbox_min[a]);
        const int inside = !(s.distance > sqrt(r2));
        CHECK(nb_render(r, &s, px, &err) == NB_OK, "%s: %s", files[f].name, err.msg);
        int covered = 0;
        double border = 0, bright = 0;
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                const float *q = px + 4 * (y * W + x);
                if (x == 0 || y == 0 || x == W - 1 || y == H - 1)
                    border = fmax(border, q[3]);
                if (q[3] > 0.05) {
                    covered++;
                    for (int ch = 0; ch < 3; ch++)
                        bright = fmax(bright, q[ch] - s.background[ch]);
                }
            }
        printf("%-64s framed x%g: covers %4.1f%%, border alpha %.3f, brightest +%.2f\n",
               files[f].name, c.framing.scale, 100.0 * covered / (W * H), border, bright);
        CHECK(!inside, "%s: the camera is inside the box", files[f].name);
        CHECK(covered >= 0.01 * W * H && covered <= 0.9 * W * H, "%s: covers %.1f%% of the frame",
              files[f].name, 100.0 * covered / (W * H));
        CHECK(border < 0.5, "%s: cut by the frame's edge (alpha %.2f there)", files[f].name,
              border);
        CHECK(bright > 0.1, "%s: not lit (+%.3f)", files[f].name, bright);
        nb_volume_destroy(v);
    }
    nb_renderer_destroy(r);
}

/* A grid mostly empty is kept as bricks (nimbus's occupancy bricks):
 * asked for, it renders the dense grid's frames bit for bit, every kernel;
 * and a grid whose box would take 39 GB dense opens as bricks by itself,
 * within a few MB, and renders its clouds. */
static void a_sparse_grid_is_kept_as_bricks(void)
{
    if (!have_vdb())
        return;
    nb_err err;
    const char *p = path_in("sparse.vdb");
    CHECK(nb_vdb_write_odd(p, NB_VDB_ODD_SPARSE, &err) == NB_OK, "%s", err.msg);
    nb_volume *dense = NULL, *bricks = NULL;
    nb_volume_request rq = { .bricks = 1 };
    CHECK(nb_volume_open(p, &dense, &err) == NB_OK, "%s", err.msg);
    CHECK(nb_volume_open_ex(p, &rq, &bricks, &err) == NB_OK, "%s", err.msg);
    if (dense && bricks) {
        nb_volume_info di, bi;
        nb_volume_get_info(dense, &di);
        nb_volume_get_info(bricks, &bi);
        const double box = (double)bi.nx * bi.ny * bi.nz;
        printf("sparse: %d x %d x %d texels, %.0f stored as bricks (%.1f%%), %.1f MiB against "
               "%.1f MiB dense\n",
               bi.nx, bi.ny, bi.nz, bi.stored, 100 * bi.stored / box, bi.bytes / (1 << 20),
               di.bytes / (1 << 20));
        CHECK(di.stored == 0 && bi.stored > 0 && bi.stored < 0.2 * box && di.nx == bi.nx &&
                  di.vmax == bi.vmax && di.vmin == bi.vmin,
              "bricks: %g stored of %g", bi.stored, box);
        for (const nb_kernel *const *k = nb_kernels_available(); *k; k++)
            for (int mode = 4; mode <= 6; mode++) {
                nb_scene s = test_scene(dense, mode, 96);
                s.width = 40, s.height = 30, s.light_steps = 8;
                float a[40 * 30 * 4], b[40 * 30 * 4];
                nb_renderer *r = NULL;
                CHECK(nb_renderer_create(&(nb_renderer_desc){ .threads = 2, .kernel = (*k)->name },
                                         &r, &err) == NB_OK &&
                          nb_render(r, &s, a, &err) == NB_OK,
                      "%s", err.msg);
                nb_renderer_destroy(r);
                s.volume = bricks;
                CHECK(nb_renderer_create(&(nb_renderer_desc){ .threads = 2, .kernel = (*k)->name },
                                         &r, &err) == NB_OK &&
                          nb_render(r, &s, b, &err) == NB_OK,
                      "%s", err.msg);
                nb_renderer_destroy(r);
                CHECK(!memcmp(a, b, sizeof a), "%s stage %d: the bricks' frame differs", (*k)->name,
                      mode);
            }
    }
    nb_volume_destroy(dense);
    nb_volume_destroy(bricks);
    /* 3.7 G texels: bricks by themselves (dense would pass the default limit) */
    const char *hp = path_in("huge.vdb");
    CHECK(nb_vdb_write_odd(hp, NB_VDB_ODD_SPARSE_HUGE, &err) == NB_OK, "%s", err.msg);
    nb_volume *v = NULL;
    nb_volume_request big = { .max_bytes = 2e9 };
    CHECK(nb_volume_open_ex(hp, &big, &v, &err) == NB_OK, "%s", err.msg);
    if (!v)
        return;
    nb_volume_info vi;
    nb_volume_get_info(v, &vi);
    const double box = (double)vi.nx * vi.ny * vi.nz;
    printf("huge: %d x %d x %d texels (%.1f GB dense in nimbus), %.3g stored as bricks, %.1f MiB "
           "in nimbus, the reader's process at most %.1f MB\n",
           vi.nx, vi.ny, vi.nz, box * 10.57 / 1e9, vi.stored, vi.bytes / (1 << 20), reader_mb());
    /* (with a deep map of at most 2^27 texels, whatever the box) */
    CHECK(box * 10.57 > 16e9 && vi.stored > 0 && vi.stored < 1e-3 * box &&
              vi.bytes < 64e6 + 4.0 * (1 << 27),
          "huge: %g of %g texels stored, %g bytes", vi.stored, box, vi.bytes);
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
    CHECK(reader_mb() < 256, "huge: the reader took %.1f MB", reader_mb());
#endif
    /* the camera on the cloud at (800, 1900, 1200): it shows */
    nb_scene s = test_scene(v, 5, 64);
    s.width = 32, s.height = 24;
    for (int a = 0; a < 3; a++)
        s.target[a] = vi.bbox_min[a] + (vi.bbox_max[a] - vi.bbox_min[a]) *
                                           ((double[]){ 824.5, 1925.5, 1225.5 })[a] / (&vi.nx)[a];
    s.distance = 120;
    static float px[32 * 24 * 4];
    nb_renderer *r = NULL;
    CHECK(nb_renderer_create(&(nb_renderer_desc){ .threads = 2 }, &r, &err) == NB_OK &&
              nb_render(r, &s, px, &err) == NB_OK,
          "%s", err.msg);
    nb_renderer_destroy(r);
    double most = 0;
    for (int i = 0; i < 32 * 24; i++)
        most = fmax(most, px[4 * i + 3]);
    CHECK(most > 0.1, "huge: the cloud does not show (alpha at most %g)", most);
    nb_scene sv = s;
    sv.mode = 6, sv.light = NB_LIGHT_VOLUME;
    CHECK(nb_renderer_create(&(nb_renderer_desc){ .threads = 2 }, &r, &err) == NB_OK &&
              nb_render(r, &sv, px, &err) == NB_ERR_NOMEM && strstr(err.msg, "--light march"),
          "huge, a light volume: %s", err.msg);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
}

/* The text of a listing's line for grid `name` from `from` on, or "". */
static void listing_part(const char *listing, const char *name, const char *from, char *out,
                         size_t cap)
{
    out[0] = '\0';
    const char *line = listing ? strstr(listing, name) : NULL;
    const char *at = line ? strstr(line, from) : NULL, *end = line ? strchr(line, '\n') : NULL;
    if (at && (!end || at < end))
        snprintf(out, cap, "%.*s", (int)(end ? end - at : (long)strlen(at)), at);
}

/* What convert writes of a VDB it read: its grid's name, index (texel 0 at
 * the same voxel), half floats and its author's metadata; the same texels
 * over the same box. */
static void convert_keeps_the_source(void)
{
    if (!have_vdb())
        return;
    nb_err err;
    const char *kp = path_in("keepsake.vdb"), *cp = path_in("converted.vdb");
    CHECK(nb_vdb_write_odd(kp, NB_VDB_ODD_KEEPSAKE, &err) == NB_OK, "%s", err.msg);
    nb_volume_request rq = { .grid = "smoke", .list_grids = 1 };
    nb_volume *a = NULL, *b = NULL;
    CHECK(nb_volume_open_ex(kp, &rq, &a, &err) == NB_OK, "%s", err.msg);
    CHECK(a && nb_vdb_save(a, cp, &err) == NB_OK, "%s", err.msg);
    CHECK(a && nb_volume_open_ex(cp, &rq, &b, &err) == NB_OK, "%s", err.msg);
    if (!a || !b) {
        nb_volume_destroy(a);
        return;
    }
    same_grid(a, b, 0, "converted"); /* (halves to float and back: exact) */
    const char *la = nb_volume_grids(a), *lb = nb_volume_grids(b);
    char ia[128], ib[128], ma[256], mb[256];
    listing_part(la, "smoke (", "(index", ia, sizeof ia);
    listing_part(lb, "smoke (", "(index", ib, sizeof ib);
    listing_part(la, "smoke (", "; metadata", ma, sizeof ma);
    listing_part(lb, "smoke (", "; metadata", mb, sizeof mb);
    printf("source: %s\nconverted: %s\n", la, lb);
    CHECK(lb && strstr(lb, "smoke (float saved as half, fog volume)"), "converted: %s", lb);
    CHECK(!strncmp(ib, "(index 5, -3, 7 .. 16, 8, 18)", 29) &&
              !strncmp(ia, "(index 5, -3, 7 .. 16, 8, 18)", 29),
          "the index: '%s' from '%s'", ib, ia);
    CHECK(!strcmp(ma, "; metadata: creator=Houdini 20.0.547, frame=42, units=meters, "
                      "wind=[1.5, 0, -2]") &&
              !strcmp(mb, ma),
          "the metadata: '%s' from '%s'", mb, ma);
    nb_volume_destroy(b);
    nb_volume_destroy(a);
}

static const nb_case cases[] = {
    { "convert_keeps_the_source", convert_keeps_the_source },
    { "a_sparse_grid_is_kept_as_bricks", a_sparse_grid_is_kept_as_bricks },
    { "a_corpus_opens_framed", a_corpus_opens_framed },
    { "edges_are_openvdbs", edges_are_openvdbs },
    { "only_the_rendered_grid_is_read", only_the_rendered_grid_is_read },
    { "data_sets_as_vdb", data_sets_as_vdb },
    { "the_occupancy_is_the_grids_own", the_occupancy_is_the_grids_own },
    { "a_grid_reads_back_the_same", a_grid_reads_back_the_same },
    { "a_vdb_renders_the_nrrd_image", a_vdb_renders_the_nrrd_image },
    { "odd_files_are_refused", odd_files_are_refused },
    { "the_memory_limit_names_the_way_out", the_memory_limit_names_the_way_out },
};
NB_TEST_MAIN(cases)
