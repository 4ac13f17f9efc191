/* test_volume.c: the NRRD header reader and the raw loader: good headers
 * load what they say, every lying header is one clear error naming the
 * file and the fault, and the practice's data sets load when present. */
#define _GNU_SOURCE
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include "check.h"
#include "internal.h"

#define dir test_dir()

static void make_dir(void) { (void)test_dir(); }

static void write_file(const char *name, const void *data, size_t n)
{
    char path[512];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    CHECK(f != NULL, "cannot write %s", path);
    if (f) {
        fwrite(data, 1, n, f);
        fclose(f);
    }
}

static nb_status load_text(const char *text, nb_volume **v, nb_err *err)
{
    make_dir();
    write_file("h.nhdr", text, strlen(text));
    char path[512];
    snprintf(path, sizeof path, "%s/h.nhdr", dir);
    return nb_nrrd_load(path, v, err);
}

#define HEAD "NRRD0004\ntype: uint8\ndimension: 3\nencoding: raw\n"
#define BOX2 "space origin: (-0.75,-0.5,-0.25)\nspace directions: (0.5,0,0) (0,1,0) (0,0,0.5)\n"

static void a_good_header_loads(void)
{
    make_dir();
    uint8_t t[4 * 2 * 1];
    for (int i = 0; i < 8; i++)
        t[i] = (uint8_t)(i * 30);
    write_file("g.raw", t, sizeof t);
    nb_volume *v;
    nb_err err;
    nb_status s = load_text(HEAD "# a comment\nsizes: 4 2 1\nkey:=value\ncontent: test\n" BOX2
                                 "data file: g.raw\n",
                            &v, &err);
    CHECK(s == NB_OK, "%s", err.msg);
    if (s != NB_OK)
        return;
    nb_volume_info i;
    nb_volume_get_info(v, &i);
    CHECK(i.nx == 4 && i.ny == 2 && i.nz == 1 && i.type == NB_U8, "sizes");
    /* origin is texel 0's centre: the box reaches half a texel out */
    const double lo[3] = { -1, -1, -0.5 }, hi[3] = { 1, 1, 0 };
    for (int a = 0; a < 3; a++) {
        CHECK_NEAR(i.bbox_min[a], lo[a], 1e-15, "bbox_min %d", a);
        CHECK_NEAR(i.bbox_max[a], hi[a], 1e-15, "bbox_max %d", a);
    }
    CHECK_NEAR(nb_volume_texel(v, 0, 3, 1, 0), 210 / 255.0, 1e-15, "texel (3,1,0)");
    nb_volume_destroy(v);
}

static void float_grids_load_in_either_byte_order(void)
{
    make_dir();
    float f[2 * 2 * 2];
    uint32_t be[8];
    for (int i = 0; i < 8; i++) {
        f[i] = 0.125f * i;
        memcpy(&be[i], &f[i], 4);
        be[i] = __builtin_bswap32(be[i]);
    }
    write_file("f.raw", f, sizeof f);
    uint8_t skipped[16 + sizeof be];
    memset(skipped, 0xee, 16);
    memcpy(skipped + 16, be, sizeof be);
    write_file("fbe.raw", skipped, sizeof skipped);
    const char *headers[] = {
        "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: little\n"
        "axis mins: 0 0 0\naxis maxs: 1 2 3\ndata file: f.raw\n",
        "NRRD0005\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: big\n"
        "byte skip: 16\nspacings: 0.5 1 1.5\ndata file: fbe.raw\n",
        "NRRD0005\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: big\n"
        "byte skip: -1\nspacings: 0.5 1 1.5\ndata file: fbe.raw\n",
    };
    for (int h = 0; h < 3; h++) {
        nb_volume *v;
        nb_err err;
        nb_status s = load_text(headers[h], &v, &err);
        CHECK(s == NB_OK, "header %d: %s", h, err.msg);
        if (s != NB_OK)
            continue;
        nb_volume_info i;
        nb_volume_get_info(v, &i);
        CHECK(i.type == NB_F32, "type");
        CHECK_NEAR(nb_volume_texel(v, 0, 1, 1, 1), 0.875, 0, "header %d texel 7", h);
        CHECK_NEAR(i.bbox_max[2] - i.bbox_min[2], 3, 1e-15, "header %d box z", h);
        nb_volume_destroy(v);
    }
}

typedef struct bad {
    const char *what, *header;
    nb_status status;
    const char *says; /* a piece of the message */
} bad;

/* Headers that lie about their data, and what their error must say. */
static const bad lying[] = {
    { "file too long", HEAD "sizes: 2 2 1\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT,
      "has 8 bytes" },
    { "short file", HEAD "sizes: 2 2 2\n" BOX2 "data file: 7.raw\n", NB_ERR_FORMAT, "has 7 bytes" },
    { "one byte more", HEAD "sizes: 2 2 2\n" BOX2 "data file: 9.raw\n", NB_ERR_FORMAT, "need 8" },
    { "unknown type", "NRRD0004\ntype: quaternion\ndimension: 3\nsizes: 2 2 2\n",
      NB_ERR_UNSUPPORTED, "type 'quaternion'" },
    { "unsupported type", "NRRD0004\ntype: short\n", NB_ERR_UNSUPPORTED, "uint8 or float" },
    { "size 0", HEAD "sizes: 2 0 2\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT, "sizes" },
    { "negative size", HEAD "sizes: 2 -2 2\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT, "sizes" },
    { "fractional size", HEAD "sizes: 2 2.5 2\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT,
      "sizes" },
    { "two sizes", HEAD "sizes: 2 2\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT, "sizes" },
    { "sizes overflow", HEAD "sizes: 65536 65536 65536\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT,
      "2^31" },
    { "size past 2^16", HEAD "sizes: 99999999999 1 1\n" BOX2 "data file: 8.raw\n", NB_ERR_FORMAT,
      "sizes" },
    { "no data file", HEAD "sizes: 2 2 2\n" BOX2 "data file: missing.raw\n", NB_ERR_NOT_FOUND,
      "scripts/get-data" },
    { "not NRRD", "P6\n2 2\n255\n", NB_ERR_FORMAT, "not a NRRD header" },
    { "empty", "", NB_ERR_FORMAT, "empty" },
    { "gzip", "NRRD0004\ntype: uint8\nencoding: gzip\n", NB_ERR_UNSUPPORTED, "encoding 'gzip'" },
    { "2-D", "NRRD0004\ntype: uint8\ndimension: 2\n", NB_ERR_FORMAT, "3-D" },
    { "no sizes", HEAD BOX2 "data file: 8.raw\n", NB_ERR_FORMAT, "'sizes'" },
    { "no type", "NRRD0004\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: 8.raw\n" BOX2,
      NB_ERR_FORMAT, "'type'" },
    { "no box", HEAD "sizes: 2 2 2\ndata file: 8.raw\n", NB_ERR_FORMAT, "no box" },
    { "rotated grid",
      HEAD "sizes: 2 2 2\nspace origin: (0,0,0)\nspace directions: (1,1,0) (0,1,0) "
           "(0,0,1)\ndata file: 8.raw\n",
      NB_ERR_UNSUPPORTED, "axis-aligned" },
    { "flipped axis",
      HEAD "sizes: 2 2 2\nspace origin: (0,0,0)\nspace directions: (-1,0,0) (0,1,0) "
           "(0,0,1)\ndata file: 8.raw\n",
      NB_ERR_UNSUPPORTED, "positive" },
    { "NaN origin",
      HEAD "sizes: 2 2 2\nspace origin: (nan,0,0)\nspace directions: (1,0,0) (0,1,0) "
           "(0,0,1)\ndata file: 8.raw\n",
      NB_ERR_FORMAT, "space origin" },
    { "empty box", HEAD "sizes: 2 2 2\naxis mins: 0 0 0\naxis maxs: 1 0 1\ndata file: 8.raw\n",
      NB_ERR_FORMAT, "bbox_min < bbox_max" },
    { "spacings past 1e30", HEAD "sizes: 2 2 2\nspacings: 1 2e30 1\ndata file: 8.raw\n",
      NB_ERR_UNSUPPORTED, "the box reaches -2e+30 on axis y; nimbus takes boxes within +-1e+30" },
    { "a box past -1e30",
      HEAD "sizes: 2 2 2\naxis mins: 0 0 -1.5e30\naxis maxs: 1 1 1\ndata file: 8.raw\n",
      NB_ERR_UNSUPPORTED, "reaches -1.5e+30 on axis z" },
    { "not a field", HEAD "sizes 2 2 2\n", NB_ERR_FORMAT, "field: value" },
    { "attached data", HEAD "sizes: 2 2 2\n" BOX2 "\nxxxxxxxx", NB_ERR_UNSUPPORTED, "attached" },
    { "NaN texel",
      "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n" BOX2
      "data file: nan.raw\n",
      NB_ERR_FORMAT, "texel (1, 1, 0) is nan" },
    { "negative texel",
      "NRRD0004\ntype: float\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n" BOX2
      "data file: neg.raw\n",
      NB_ERR_FORMAT, ">= 0" },
    { "bad endian", HEAD "endian: middle\n", NB_ERR_FORMAT, "little or big" },
    { "bad byte skip", HEAD "byte skip: -7\n", NB_ERR_FORMAT, "byte skip" },
    { "multi-file data", HEAD "data file: LIST\n", NB_ERR_FORMAT, "one file name" },
};

static void lying_headers_are_clear_errors(void)
{
    make_dir();
    uint8_t t[64] = { 0 };
    write_file("8.raw", t, 8);
    write_file("9.raw", t, 9);
    write_file("7.raw", t, 7);
    float nan4[8] = { 0, 0, 0, NAN, 0, 0, 0, 0 }, neg[8] = { 0, -1, 0, 0, 0, 0, 0, 0 };
    write_file("nan.raw", nan4, sizeof nan4);
    write_file("neg.raw", neg, sizeof neg);
    for (size_t i = 0; i < sizeof lying / sizeof lying[0]; i++) {
        nb_volume *v = (nb_volume *)&v;
        nb_err err = { "" };
        nb_status s = load_text(lying[i].header, &v, &err);
        CHECK(s == lying[i].status, "%s: status %s, want %s (%s)", lying[i].what,
              nb_status_string(s), nb_status_string(lying[i].status), err.msg);
        CHECK(v == NULL, "%s: a volume came back", lying[i].what);
        CHECK(strstr(err.msg, lying[i].says) != NULL, "%s: message '%s' lacks '%s'", lying[i].what,
              err.msg, lying[i].says);
        CHECK(strstr(err.msg, "h.nhdr") != NULL, "%s: message '%s' names no file", lying[i].what,
              err.msg);
    }
    nb_volume *v;
    nb_err err;
    CHECK(nb_nrrd_load("/nonexistent/x.nhdr", &v, &err) == NB_ERR_IO &&
              strstr(err.msg, "/nonexistent/x.nhdr"),
          "missing header: %s", err.msg);
}

static void the_search_path_finds_data(void)
{
    make_dir();
    char sub[300];
    snprintf(sub, sizeof sub, "%s/data", dir);
    mkdir(sub, 0700);
    uint8_t t[8] = { 1, 2, 3, 4, 5, 6, 7, 8 };
    char path[400];
    snprintf(path, sizeof path, "%s/elsewhere.raw", sub);
    FILE *f = fopen(path, "wb");
    fwrite(t, 1, 8, f);
    fclose(f);
    const char *h = HEAD "sizes: 2 2 2\n" BOX2 "data file: elsewhere.raw\n";
    nb_volume *v;
    nb_err err;
    unsetenv("NIMBUS_DATA_PATH");
    CHECK(load_text(h, &v, &err) == NB_ERR_NOT_FOUND, "found without the path");
    char env[700];
    snprintf(env, sizeof env, "/nonexistent::%s", sub);
    setenv("NIMBUS_DATA_PATH", env, 1);
    nb_status s = load_text(h, &v, &err);
    CHECK(s == NB_OK, "with NIMBUS_DATA_PATH: %s", err.msg);
    if (s == NB_OK)
        nb_volume_destroy(v);
    unsetenv("NIMBUS_DATA_PATH");
}

typedef struct dataset {
    const char *name;
    int n[3];
    double lo[3], hi[3];
} dataset;

static void the_practices_data_sets_load(void)
{
    char probe[1024];
    snprintf(probe, sizeof probe, "%s/disney_cloud.data", NB_DATA_DIR);
    if (access(probe, R_OK) != 0)
        SKIP("no %s: the practice's data is not beside the project", probe);
    const dataset sets[] = {
        { "disney_cloud", { 126, 86, 154 }, { -1.26, -0.86, -1.54 }, { 1.26, 0.86, 1.54 } },
        { "disney_cloud_ao", { 126, 86, 154 }, { -1.26, -0.86, -1.54 }, { 1.26, 0.86, 1.54 } },
        { "bunny", { 64, 64, 64 }, { -1, -1, -1 }, { 1, 1, 1 } },
        { "cloud", { 128, 64, 64 }, { -2, -1, -1 }, { 2, 1, 1 } },
    };
    for (int i = 0; i < 4; i++) {
        char path[1024];
        snprintf(path, sizeof path, "%s/%s.nhdr", NB_VOLUMES_DIR, sets[i].name);
        nb_volume *v;
        nb_err err;
        nb_status s = nb_nrrd_load(path, &v, &err);
        CHECK(s == NB_OK, "%s", err.msg);
        if (s != NB_OK)
            continue;
        nb_volume_info info;
        nb_volume_get_info(v, &info);
        CHECK(info.nx == sets[i].n[0] && info.ny == sets[i].n[1] && info.nz == sets[i].n[2],
              "%s: %d x %d x %d", sets[i].name, info.nx, info.ny, info.nz);
        for (int a = 0; a < 3; a++) {
            CHECK_NEAR(info.bbox_min[a], sets[i].lo[a], 1e-12, "%s bbox_min %d", sets[i].name, a);
            CHECK_NEAR(info.bbox_max[a], sets[i].hi[a], 1e-12, "%s bbox_max %d", sets[i].name, a);
        }
        double maxv = 0;
        for (int k = 0; k < info.nz; k += 3)
            for (int j = 0; j < info.ny; j += 3)
                for (int x = 0; x < info.nx; x += 3)
                    maxv = fmax(maxv, nb_volume_texel(v, 0, x, j, k));
        CHECK(maxv > 0.2, "%s: nearly empty (max %g)", sets[i].name, maxv);
        nb_volume_destroy(v);
    }
}

static void create_checks_its_arguments(void)
{
    const double lo[3] = { 0, 0, 0 }, hi[3] = { 1, 1, 1 }, flat[3] = { 1, 0, 1 };
    uint8_t t[8] = { 0 };
    nb_volume *v;
    nb_err err;
    CHECK(nb_volume_create(0, 2, 2, NB_U8, t, lo, hi, "x", &v, &err) == NB_ERR_ARG, "size 0");
    CHECK(nb_volume_create(2, 2, 2, NB_U8, t, lo, flat, "x", &v, &err) == NB_ERR_FORMAT,
          "flat box");
    CHECK(nb_volume_create(2, 2, 2, (nb_voxel_type)9, t, lo, hi, "x", &v, &err) == NB_ERR_ARG,
          "type");
}

/* nb_volume_open picks the reader from the file's first bytes, whatever
 * its name; a file no reader takes is refused, naming it. */
static void open_picks_the_reader(void)
{
    make_dir();
    uint8_t t[8] = { 0, 50, 100, 150, 200, 250, 255, 1 };
    write_file("o.raw", t, sizeof t);
    const char *h = HEAD "sizes: 2 2 2\n" BOX2 "data file: o.raw\n";
    write_file("named.weird", h, strlen(h));
    write_file("junk.nhdr", "P6\n2 2\n255\n", 11);
    write_file("empty.nhdr", "", 0);
    static const struct {
        const char *file;
        nb_status want;
        const char *says;
    } rows[] = {
        { "named.weird", NB_OK, "" },
        { "junk.nhdr", NB_ERR_UNSUPPORTED, "not a volume nimbus reads" },
        { "empty.nhdr", NB_ERR_UNSUPPORTED, "not a volume nimbus reads" },
        { "missing.nhdr", NB_ERR_IO, "cannot open" },
    };
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        char path[512];
        snprintf(path, sizeof path, "%s/%s", dir, rows[i].file);
        nb_volume *v = (nb_volume *)&v;
        nb_err err = { "" };
        nb_status s = nb_volume_open(path, &v, &err);
        CHECK(s == rows[i].want, "%s: %s (%s)", rows[i].file, nb_status_string(s), err.msg);
        if (s != NB_OK) {
            CHECK(v == NULL && strstr(err.msg, rows[i].says) && strstr(err.msg, rows[i].file),
                  "%s: '%s'", rows[i].file, err.msg);
            continue;
        }
        CHECK_NEAR(nb_volume_texel(v, 0, 1, 1, 1), 1 / 255.0, 1e-15, "%s: texel (1,1,1)",
                   rows[i].file);
        nb_volume_destroy(v);
    }
}

static const nb_case cases[] = {
    { "open_picks_the_reader", open_picks_the_reader },
    { "a_good_header_loads", a_good_header_loads },
    { "float_grids_load_in_either_byte_order", float_grids_load_in_either_byte_order },
    { "lying_headers_are_clear_errors", lying_headers_are_clear_errors },
    { "the_search_path_finds_data", the_search_path_finds_data },
    { "the_practices_data_sets_load", the_practices_data_sets_load },
    { "create_checks_its_arguments", create_checks_its_arguments },
};
NB_TEST_MAIN(cases)
