/* nrrd.c: the NRRD reader: a detached header (.nhdr) and its raw data file.
 *
 * The header's fields give the grid (type, sizes, byte order, byte skip) and
 * its box; the data file is looked for beside the header, on
 * NIMBUS_DATA_PATH, in the user's data directory (where scripts/get-data
 * puts it), then in the practice's data directory of the build.  A lying header
 * is one error naming the file and the fault.  The grid itself is built by
 * volume.c (nb_volume_wrap).
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

typedef struct header {
    const char *name;
    int have_type, have_sizes, dimension;
    nb_voxel_type type;
    int sizes[3];
    int big_endian, raw;
    long long byte_skip;
    char data_file[1024];
    int have_origin, have_dirs, have_spacings, have_mins, have_maxs;
    double origin[3], dirs[3][3], spacings[3], mins[3], maxs[3];
} header;

static char *trim(char *s)
{
    while (*s == ' ' || *s == '\t')
        s++;
    char *e = s + strlen(s);
    while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r'))
        *--e = '\0';
    return s;
}

/* n numbers separated by white space, nothing after them. */
static int parse_doubles(const char *s, double *out, int n)
{
    for (int i = 0; i < n; i++) {
        char *end;
        errno = 0;
        out[i] = strtod(s, &end);
        if (end == s || errno == ERANGE || !isfinite(out[i]))
            return 0;
        s = end;
    }
    while (*s == ' ' || *s == '\t')
        s++;
    return *s == '\0';
}

/* A NRRD vector "(a,b,c)". Returns the text after it, or NULL. */
static const char *parse_vector(const char *s, double v[3])
{
    while (*s == ' ' || *s == '\t')
        s++;
    if (*s++ != '(')
        return NULL;
    for (int i = 0; i < 3; i++) {
        char *end;
        errno = 0;
        v[i] = strtod(s, &end);
        if (end == s || errno == ERANGE || !isfinite(v[i]))
            return NULL;
        s = end;
        while (*s == ' ')
            s++;
        if (*s++ != (i < 2 ? ',' : ')'))
            return NULL;
    }
    return s;
}

static nb_status bad_field(const header *h, int line, const char *field, const char *value,
                           const char *want, nb_err *err)
{
    return nb_fail(err, NB_ERR_FORMAT, "%s:%d: bad '%s' value '%s' (%s)", h->name, line, field,
                   value, want);
}

/* The fields of three numbers: their index in parse_field's tables, or -1. */
static int triple_field(const char *key)
{
    static const char *const keys[3] = { "spacings", "axis mins", "axis maxs" };
    for (int k = 0; k < 3; k++)
        if (!strcmp(key, keys[k]))
            return k;
    return -1;
}

static nb_status parse_field(header *h, int line, const char *key, char *val, nb_err *err)
{
    int k; /* a field of three numbers: its index (triple_field) */
    if (!strcmp(key, "type")) {
        if (!strcmp(val, "uchar") || !strcmp(val, "unsigned char") || !strcmp(val, "uint8") ||
            !strcmp(val, "uint8_t"))
            h->type = NB_U8;
        else if (!strcmp(val, "float"))
            h->type = NB_F32;
        else
            return nb_fail(err, NB_ERR_UNSUPPORTED,
                           "%s:%d: type '%s' is not supported (uint8 or "
                           "float)",
                           h->name, line, val);
        h->have_type = 1;
    } else if (!strcmp(key, "dimension")) {
        if (strcmp(val, "3"))
            return bad_field(h, line, key, val, "nimbus reads 3-D grids", err);
        h->dimension = 3;
    } else if (!strcmp(key, "sizes")) {
        double s[3];
        if (!parse_doubles(val, s, 3))
            return bad_field(h, line, key, val, "three whole numbers", err);
        for (int a = 0; a < 3; a++) {
            if (!(s[a] >= 1 && s[a] <= NB_GRID_SIDE_MAX) || s[a] != floor(s[a]))
                return bad_field(h, line, key, val, "each a whole number from 1 to 65536", err);
            h->sizes[a] = (int)s[a];
        }
        h->have_sizes = 1;
    } else if (!strcmp(key, "encoding")) {
        if (strcmp(val, "raw"))
            return nb_fail(err, NB_ERR_UNSUPPORTED, "%s:%d: encoding '%s' is not supported (raw)",
                           h->name, line, val);
        h->raw = 1;
    } else if (!strcmp(key, "endian")) {
        if (!strcmp(val, "little"))
            h->big_endian = 0;
        else if (!strcmp(val, "big"))
            h->big_endian = 1;
        else
            return bad_field(h, line, key, val, "little or big", err);
    } else if (!strcmp(key, "data file") || !strcmp(key, "datafile")) {
        if (!*val || strlen(val) >= sizeof h->data_file || !strncmp(val, "LIST", 4) ||
            strchr(val, '%'))
            return bad_field(h, line, key, val, "one file name", err);
        strcpy(h->data_file, val);
    } else if (!strcmp(key, "byte skip")) {
        char *end;
        errno = 0;
        h->byte_skip = strtoll(val, &end, 10);
        if (end == val || *end || errno || h->byte_skip < -1)
            return bad_field(h, line, key, val, "a whole number >= -1", err);
    } else if (!strcmp(key, "line skip")) {
        if (strcmp(val, "0"))
            return nb_fail(err, NB_ERR_UNSUPPORTED, "%s:%d: line skip is not supported", h->name,
                           line);
    } else if (!strcmp(key, "space origin")) {
        const char *rest = parse_vector(val, h->origin);
        if (!rest || *trim((char *)rest))
            return bad_field(h, line, key, val, "a vector (x,y,z)", err);
        h->have_origin = 1;
    } else if (!strcmp(key, "space directions")) {
        const char *s = val;
        for (int a = 0; a < 3; a++)
            if (!(s = parse_vector(s, h->dirs[a])))
                return bad_field(h, line, key, val, "three vectors (x,y,z)", err);
        if (*trim((char *)s))
            return bad_field(h, line, key, val, "three vectors (x,y,z)", err);
        h->have_dirs = 1;
    } else if ((k = triple_field(key)) >= 0) {
        double *to[3] = { h->spacings, h->mins, h->maxs };
        int *have[3] = { &h->have_spacings, &h->have_mins, &h->have_maxs };
        if (!parse_doubles(val, to[k], 3))
            return bad_field(h, line, key, val, "three numbers", err);
        *have[k] = 1;
    }
    /* Other fields (content, kinds, centers, space, labels, ...) do not
     * change what nimbus reads. */
    return NB_OK;
}

/* The box that the grid's cells fill.  NRRD places sample centres: the
 * origin is the centre of texel 0, so the box reaches half a texel out. */
static nb_status header_box(const header *h, double bmin[3], double bmax[3], nb_err *err)
{
    if (h->have_origin && h->have_dirs) {
        for (int a = 0; a < 3; a++) {
            for (int b = 0; b < 3; b++)
                if (b != a && h->dirs[a][b] != 0)
                    return nb_fail(err, NB_ERR_UNSUPPORTED,
                                   "%s: space directions must be "
                                   "axis-aligned (a diagonal matrix)",
                                   h->name);
            double s = h->dirs[a][a];
            if (!(s > 0))
                return nb_fail(err, NB_ERR_UNSUPPORTED,
                               "%s: space directions must be positive "
                               "(axis %c is %g)",
                               h->name, "xyz"[a], s);
            bmin[a] = h->origin[a] - 0.5 * s;
            bmax[a] = h->origin[a] + (h->sizes[a] - 0.5) * s;
        }
    } else if (h->have_mins && h->have_maxs) {
        memcpy(bmin, h->mins, 3 * sizeof *bmin);
        memcpy(bmax, h->maxs, 3 * sizeof *bmax);
    } else if (h->have_spacings) {
        for (int a = 0; a < 3; a++) {
            bmax[a] = 0.5 * h->sizes[a] * h->spacings[a];
            bmin[a] = -bmax[a];
        }
    } else {
        return nb_fail(err, NB_ERR_FORMAT,
                       "%s: no box: give 'space origin' and 'space "
                       "directions', or 'axis mins' and 'axis maxs', or 'spacings'",
                       h->name);
    }
    return nb_grid_check_box(bmin, bmax, h->name, err);
}

static nb_status parse_header(const char *text, size_t len, header *h, nb_err *err)
{
    char line[4096];
    size_t pos = 0;
    int lineno = 0;
    while (pos < len) {
        size_t e = pos;
        while (e < len && text[e] != '\n')
            e++;
        size_t n = e - pos;
        lineno++;
        if (n >= sizeof line)
            return nb_fail(err, NB_ERR_FORMAT, "%s:%d: line too long", h->name, lineno);
        memcpy(line, text + pos, n);
        line[n] = '\0';
        pos = e + 1;
        if (memchr(line, '\0', n))
            return nb_fail(err, NB_ERR_FORMAT, "%s:%d: NUL byte in a text header", h->name, lineno);
        char *s = trim(line);
        if (lineno == 1) {
            if (strncmp(s, "NRRD000", 7) || s[7] < '1' || s[7] > '5' || s[8])
                return nb_fail(err, NB_ERR_FORMAT,
                               "%s: not a NRRD header (the first line must "
                               "be NRRD0001 .. NRRD0005)",
                               h->name);
            continue;
        }
        if (*s == '\0') {
            if (pos < len && h->data_file[0] == '\0')
                return nb_fail(err, NB_ERR_UNSUPPORTED,
                               "%s: attached data is not supported: "
                               "use a detached header with a 'data file' field",
                               h->name);
            break;
        }
        if (*s == '#' || strstr(s, ":="))
            continue;
        char *colon = strstr(s, ": ");
        if (!colon && s[strlen(s) - 1] == ':')
            colon = s + strlen(s) - 1;
        if (!colon)
            return nb_fail(err, NB_ERR_FORMAT, "%s:%d: expected 'field: value', got '%.60s'",
                           h->name, lineno, s);
        *colon = '\0';
        char *val = trim(colon + 1);
        nb_status st = parse_field(h, lineno, trim(s), val, err);
        if (st != NB_OK)
            return st;
    }
    if (lineno == 0)
        return nb_fail(err, NB_ERR_FORMAT, "%s: empty header", h->name);
    const char *missing = !h->have_type      ? "type"
                          : !h->dimension    ? "dimension"
                          : !h->have_sizes   ? "sizes"
                          : !h->raw          ? "encoding"
                          : !h->data_file[0] ? "data file"
                                             : NULL;
    if (missing)
        return nb_fail(err, NB_ERR_FORMAT, "%s: the header has no '%s' field", h->name, missing);
    return NB_OK;
}

/* ---- the data file -------------------------------------------------------- */

/* Opens dir/file; a file that is there but cannot be read (a FIFO, a
 * directory, a symlink loop, no permission) sets *why, and the search
 * stops there rather than saying "not found". */
static FILE *open_in(const char *dir, size_t dirlen, const char *file, char *path, size_t cap,
                     const char **why)
{
    if (dirlen == 0)
        snprintf(path, cap, "%s", file);
    else
        snprintf(path, cap, "%.*s/%s", (int)dirlen, dir, file);
    const char *w = NULL;
    FILE *f = nb_open_read(path, &w);
    if (!f && errno != ENOENT && errno != ENOTDIR)
        *why = w;
    return f;
}

/* Where scripts/get-data puts the practice's volumes by default:
 * ${XDG_DATA_HOME:-$HOME/.local/share}/nimbus/volumes.  Empty if neither
 * variable is set. */
static void user_data_dir(char *out, size_t cap)
{
    const char *xdg = getenv("XDG_DATA_HOME"), *home = getenv("HOME");
    if (xdg && *xdg)
        snprintf(out, cap, "%s/nimbus/volumes", xdg);
    else if (home && *home)
        snprintf(out, cap, "%s/.local/share/nimbus/volumes", home);
    else
        out[0] = '\0';
}

/* Finds the data file: beside the header, on NIMBUS_DATA_PATH, in the
 * user's data directory, then in the configured data directory.  path
 * receives the name that opened. */
static FILE *find_data(const header *h, const char *header_dir, char *path, size_t cap,
                       nb_status *st, nb_err *err)
{
    FILE *f = NULL;
    const char *why = NULL;
    char user[1024];
    user_data_dir(user, sizeof user);
    if (h->data_file[0] == '/') {
        f = open_in("", 0, h->data_file, path, cap, &why);
    } else {
        f = open_in(header_dir, strlen(header_dir), h->data_file, path, cap, &why);
        const char *env = getenv("NIMBUS_DATA_PATH");
        for (const char *p = env; !f && !why && p && *p;) {
            const char *colon = strchr(p, ':');
            size_t n = colon ? (size_t)(colon - p) : strlen(p);
            if (n)
                f = open_in(p, n, h->data_file, path, cap, &why);
            p += n + (colon != NULL);
        }
        if (!f && !why && user[0])
            f = open_in(user, strlen(user), h->data_file, path, cap, &why);
        if (!f && !why)
            f = open_in(NB_DATA_DIR, strlen(NB_DATA_DIR), h->data_file, path, cap, &why);
    }
    if (f)
        return f;
    if (why)
        *st = nb_fail(err, NB_ERR_IO, "%s: data file '%s': %s", h->name, path, why);
    else
        *st = nb_fail(err, NB_ERR_NOT_FOUND,
                      "%s: data file '%s' not found (looked in '%s', "
                      "$NIMBUS_DATA_PATH, '%s', '%s'); scripts/get-data downloads the practice's "
                      "volumes (the README's 'Data' section)",
                      h->name, h->data_file, header_dir[0] ? header_dir : ".",
                      user[0] ? user : "~/.local/share/nimbus/volumes", NB_DATA_DIR);
    return NULL;
}

static nb_status read_data(const header *h, const char *header_dir, void **out, nb_err *err)
{
    *out = NULL;
    long long count;
    if (!nb_grid_count(h->sizes[0], h->sizes[1], h->sizes[2], &count))
        return nb_fail(err, NB_ERR_FORMAT, "%s: sizes %d %d %d make more than 2^31 texels", h->name,
                       h->sizes[0], h->sizes[1], h->sizes[2]);
    char path[2048];
    nb_status s = NB_OK;
    FILE *f = find_data(h, header_dir, path, sizeof path, &s, err);
    if (!f)
        return s;
    size_t esize = nb_grid_type_size(h->type), bytes = (size_t)count * esize;
    void *data = NULL;
    long long fsize = -1;
    if (fseek(f, 0, SEEK_END) == 0)
        fsize = ftell(f);
    if (fsize < 0) {
        s = nb_fail(err, NB_ERR_IO, "%s: cannot read '%s'", h->name, path);
        goto done;
    }
    long long skip = h->byte_skip == -1 ? fsize - (long long)bytes : h->byte_skip;
    if (skip < 0 || fsize != skip + (long long)bytes) {
        s = nb_fail(err, NB_ERR_FORMAT,
                    "%s: '%s' has %lld bytes; sizes %d x %d x %d of %s "
                    "after a skip of %lld need %lld",
                    h->name, path, fsize, h->sizes[0], h->sizes[1], h->sizes[2],
                    h->type == NB_U8 ? "uint8" : "float", skip < 0 ? 0 : skip,
                    (skip < 0 ? 0 : skip) + (long long)bytes);
        goto done;
    }
    if (!(data = nb_malloc(bytes + NB_GRID_PAD))) {
        s = nb_fail(err, NB_ERR_NOMEM, "%s: out of memory for %zu bytes", h->name, bytes);
        goto done;
    }
    memset((char *)data + bytes, 0, NB_GRID_PAD);
    if (fseek(f, (long)skip, SEEK_SET) != 0 || fread(data, 1, bytes, f) != bytes) {
        s = nb_fail(err, NB_ERR_IO, "%s: reading '%s' failed", h->name, path);
        goto done;
    }
    if (h->type == NB_F32) {
        uint32_t *w = data;
        if (h->big_endian)
            for (long long i = 0; i < count; i++)
                w[i] = __builtin_bswap32(w[i]);
        s = nb_grid_check_densities(data, count, h->sizes, h->name, err);
    }
done:
    fclose(f);
    if (s != NB_OK)
        nb_free(data);
    else
        *out = data;
    return s;
}

nb_status nb_nrrd_load_mem(const char *text, size_t len, const char *header_dir, const char *name,
                           nb_volume **out, nb_err *err)
{
    *out = NULL;
    header h = { .name = name ? name : "header" };
    nb_status s = parse_header(text, len, &h, err);
    double bmin[3], bmax[3];
    if (s == NB_OK)
        s = header_box(&h, bmin, bmax, err);
    void *data = NULL;
    if (s == NB_OK)
        s = read_data(&h, header_dir ? header_dir : "", &data, err);
    if (s != NB_OK)
        return s;
    return nb_volume_wrap(h.sizes[0], h.sizes[1], h.sizes[2], h.type, data, bmin, bmax, h.name, out,
                          err);
}

nb_status nb_nrrd_load(const char *path, nb_volume **out, nb_err *err)
{
    *out = NULL;
    const char *why;
    FILE *f = nb_open_read(path, &why);
    if (!f)
        return nb_fail(err, NB_ERR_IO, "%s: cannot open: %s", path, why);
    enum { MAX_HEADER = 1 << 16 };
    char *text = nb_malloc(MAX_HEADER + 1);
    if (!text) {
        fclose(f);
        return nb_fail(err, NB_ERR_NOMEM, "%s: out of memory", path);
    }
    size_t len = fread(text, 1, MAX_HEADER + 1, f);
    int failed = ferror(f);
    fclose(f);
    nb_status s;
    if (failed) {
        s = nb_fail(err, NB_ERR_IO, "%s: read error", path);
    } else if (len > MAX_HEADER) {
        s = nb_fail(err, NB_ERR_FORMAT, "%s: more than 64 KiB: not a detached header", path);
    } else {
        char dir[1024];
        const char *slash = strrchr(path, '/');
        size_t dl = slash ? (size_t)(slash - path) : 0;
        if (dl >= sizeof dir)
            dl = sizeof dir - 1;
        memcpy(dir, path, dl);
        dir[dl] = '\0';
        if (slash && dl == 0)
            strcpy(dir, "/");
        s = nb_nrrd_load_mem(text, len, dir, path, out, err);
    }
    nb_free(text);
    return s;
}

int nb_nrrd_sniff(const char *head, size_t n)
{
    return n >= 8 && !memcmp(head, "NRRD000", 7) && head[7] >= '1' && head[7] <= '5';
}

/* ---- writing ---------------------------------------------------------------- */

/* Level 0 of v as NAME.nhdr and NAME.raw beside it: both whole, or neither. */
nb_status nb_nrrd_save(const nb_volume *v, const char *path, nb_voxel_type type, nb_err *err)
{
    int nl;
    const nb_klevel *l = nb_volume_levels(v, &nl);
    nb_volume_info vi;
    nb_volume_get_info(v, &vi);
    if (type != NB_U8 && type != NB_F32)
        type = l->f ? NB_F32 : NB_U8;
    char raw[4200];
    const size_t stem = strlen(path) - strlen(".nhdr");
    snprintf(raw, sizeof raw, "%.*s.raw", (int)stem, path);
    const char *raw_name = strrchr(raw, '/') ? strrchr(raw, '/') + 1 : raw;
    for (const char *c = raw_name; *c; c++)
        if ((unsigned char)*c < 0x20 || *c == 0x7f)
            return nb_fail(err, NB_ERR_ARG,
                           "%s: a NRRD header names its data file on one line: a name with a "
                           "line break or other control character cannot be written",
                           path);
    /* the data put in place before the header (o[0] first): a header never
     * names data that is not there (nb_output_commit_all: no signal between) */
    nb_output *o[2] = { NULL, NULL };
    nb_status s = nb_output_begin(raw, &o[0], err);
    if (s == NB_OK)
        s = nb_output_begin(path, &o[1], err);
    FILE *d = s == NB_OK ? nb_output_stream(o[0], err) : NULL;
    FILE *h = d ? nb_output_stream(o[1], err) : NULL;
    if (!h) {
        nb_output_discard(o[0]);
        nb_output_discard(o[1]);
        return s != NB_OK ? s : NB_ERR_IO;
    }
    /* texel centres half a texel inside the box, as the reader reads them */
    double sp[3], org[3];
    for (int a = 0; a < 3; a++) {
        sp[a] = (vi.bbox_max[a] - vi.bbox_min[a]) / l->n[a];
        org[a] = vi.bbox_min[a] + 0.5 * sp[a];
    }
    fprintf(h,
            "NRRD0004\n# written by nimbus %s\ntype: %s\ndimension: 3\n"
            "space dimension: 3\nsizes: %d %d %d\nspace origin: (%.17g,%.17g,%.17g)\n"
            "space directions: (%.17g,0,0) (0,%.17g,0) (0,0,%.17g)\n"
            "kinds: space space space\ncenters: cell cell cell\n%sencoding: raw\n"
            "data file: %s\n",
            nb_version(), type == NB_U8 ? "uint8" : "float", l->n[0], l->n[1], l->n[2], org[0],
            org[1], org[2], sp[0], sp[1], sp[2], type == NB_U8 ? "" : "endian: little\n", raw_name);
    for (int z = 0; z < l->n[2]; z++)
        for (int y = 0; y < l->n[1]; y++)
            for (int i = 0; i < l->n[0]; i++) {
                const double x =
                    nb_klevel_texel(l, i, y, z) * l->vscale; /* --density-scale's too */
                if (type == NB_U8) {
                    double t = x > 0 ? (x < 1 ? x : 1) : 0;
                    fputc((int)(t * 255 + 0.5), d);
                } else {
                    float fv = (float)x;
                    fwrite(&fv, sizeof fv, 1, d); /* little-endian: x86 and arm64 */
                }
            }
    return nb_output_commit_all(o, 2, err);
}
