/* test_alloc.c: allocation failure.  The library's allocator fails the Nth
 * allocation, for every N through a whole run: load (a header and its
 * data, or the procedural cloud), create a renderer, render (every light
 * path, computed occlusion, accumulated passes, a subset of the tiles),
 * write.  Each
 * run ends in NB_ERR_NOMEM at the step that failed or in success; a failed
 * run writes no file; LeakSanitizer (the ASan build) checks that nothing
 * leaks. */
#include <unistd.h>

#include "check.h"
#include "internal.h"
#include "nimbus_test.h"

/* The frames of one run, each in a way that allocates something of its own:
 * a light volume, a deep map, computed occlusion, accumulated passes, a
 * subset of the tiles. */
static nb_status frames(nb_renderer *r, const nb_volume *v, float *px, nb_err *err)
{
    nb_scene sc;
    nb_scene_defaults(&sc, 7);
    sc.volume = v;
    sc.width = 20, sc.height = 15, sc.steps = 8, sc.light_steps = 4, sc.shadow_lod = 1.5;
    nb_status s = nb_render(r, &sc, px, err);
    sc.shadow_lod = 0;
    const nb_light_path paths[2] = { NB_LIGHT_VOLUME, NB_LIGHT_DEEP };
    for (int i = 0; i < 2 && s == NB_OK; i++) {
        sc.light = paths[i];
        s = nb_render(r, &sc, px, err);
    }
    sc.ambient_occlusion = NB_AO_COMPUTE;
    if (s == NB_OK)
        s = nb_render(r, &sc, px, err);
    const nb_render_extras acc = { .accumulate = 1 };
    for (int i = 0; i < 2 && s == NB_OK; i++)
        s = nb_render_ex(r, &sc, px, &acc, err);
    const int tiles[2] = { 3, 0 };
    const nb_render_extras some = { .tiles = tiles, .ntiles = 2 };
    if (s == NB_OK)
        s = nb_render_ex(r, &sc, px, &some, err);
    return s;
}

/* One whole run; returns the status of the first step that failed. */
static nb_status one_run(const char *header, const char *out, int *allocs_reached)
{
    nb_err err;
    nb_volume *v = NULL;
    nb_renderer *r = NULL;
    float *px = malloc(20 * 15 * 4 * sizeof *px);
    nb_status s = header ? nb_nrrd_load(header, &v, &err) : nb_volume_procedural(&v, &err);
    if (s == NB_OK) {
        nb_renderer_desc d = { .threads = 2, .tile = 8 };
        s = nb_renderer_create(&d, &r, &err);
    }
    if (s == NB_OK)
        s = frames(r, v, px, &err);
    if (s == NB_OK)
        s = nb_image_write(out, 20, 15, px, &err);
    if (s != NB_OK && s != NB_ERR_NOMEM)
        CHECK(0, "unexpected failure: %s (%s)", nb_status_string(s), err.msg);
    *allocs_reached = s == NB_OK;
    free(px);
    nb_renderer_destroy(r);
    nb_volume_destroy(v);
    return s;
}

static void fail_every_allocation(const char *header)
{
    char out[600];
    snprintf(out, sizeof out, "%s/alloc.png", test_dir());
    int n, done = 0;
    for (n = 1; n < 10000 && !done; n++) {
        unlink(out);
        nb_alloc_fail_at(n);
        nb_status s = one_run(header, out, &done);
        nb_alloc_fail_at(0);
        if (s != NB_OK)
            CHECK(access(out, F_OK) != 0, "allocation %d failed, yet %s exists", n, out);
    }
    CHECK(done, "never succeeded");
    CHECK(access(out, F_OK) == 0, "the run that succeeded wrote no image");
    printf("  %s: %d allocations, each made to fail once\n", header ? header : "procedural", n - 2);
    CHECK(n - 2 >= 5, "only %d allocations: is the hook in place?", n - 2);
}

static void procedural_run(void) { fail_every_allocation(NULL); }

static void header_run(void)
{
    char raw[600], hdr[600];
    snprintf(raw, sizeof raw, "%s/g.raw", test_dir());
    snprintf(hdr, sizeof hdr, "%s/g.nhdr", test_dir());
    uint8_t t[6 * 5 * 4];
    for (int i = 0; i < 120; i++)
        t[i] = (uint8_t)(i * 37);
    FILE *f = fopen(raw, "wb");
    fwrite(t, 1, sizeof t, f);
    fclose(f);
    f = fopen(hdr, "w");
    fputs("NRRD0004\ntype: uint8\ndimension: 3\nsizes: 6 5 4\nencoding: raw\n"
          "space origin: (-0.5,-0.4,-0.3)\nspace directions: (0.2,0,0) (0,0.2,0) (0,0,0.2)\n"
          "data file: g.raw\n",
          f);
    fclose(f);
    fail_every_allocation(hdr);
}

static const nb_case cases[] = {
    { "procedural_run", procedural_run },
    { "header_run", header_run },
};
NB_TEST_MAIN(cases)
