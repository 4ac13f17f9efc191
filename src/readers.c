/* readers.c: the volume readers' and writers' table: a file's reader by its
 * first bytes (NRRD, OpenVDB), a writer by the extension asked for.  Each
 * reader makes its volume through volume.c's nb_volume_wrap; this file
 * knows only the readers' entry points (internal.h).  Any thread. */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <string.h>
#include <strings.h>

#include "internal.h"

/* A NRRD takes a downsample and a density scale; a grid is a VDB's. */
static nb_status nrrd_load(const char *path, const nb_volume_request *rq, nb_volume **out,
                           nb_err *err)
{
    if (rq && rq->grid)
        return nb_fail(err, NB_ERR_ARG, "%s: --grid is for VDB files (a NRRD holds one grid)",
                       path);
    nb_status s = nb_nrrd_load(path, out, err);
    return s == NB_OK ? nb_volume_finish_request(out, rq, err) : s;
}

/* The readers nb_volume_open chooses from, by the file's first bytes. */
static const struct reader {
    const char *format;
    int (*sniff)(const char *head, size_t n);
    nb_status (*load)(const char *path, const nb_volume_request *rq, nb_volume **out, nb_err *err);
} readers[] = {
    { "NRRD", nb_nrrd_sniff, nrrd_load },
    { "OpenVDB", nb_vdb_sniff, nb_vdb_load },
};

nb_status nb_volume_open(const char *path, nb_volume **out, nb_err *err)
{
    return nb_volume_open_ex(path, NULL, out, err);
}

static int ends_with(const char *s, const char *ext)
{
    size_t n = strlen(s), e = strlen(ext);
    return n > e && !strcasecmp(s + n - e, ext);
}

nb_status nb_volume_save(const nb_volume *v, const char *path, nb_voxel_type type, nb_err *err)
{
    const char *base = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
    if (!strcasecmp(base, ".nhdr") || !strcasecmp(base, ".vdb"))
        return nb_fail(err, NB_ERR_ARG, "%s: a name is needed before the extension", path);
    if (ends_with(path, ".nhdr"))
        return nb_nrrd_save(v, path, type, err);
    if (ends_with(path, ".vdb"))
        return nb_vdb_save(v, path, err);
    return nb_fail(err, NB_ERR_UNSUPPORTED,
                   "%s: a volume is written as NAME.nhdr (a NRRD "
                   "header and NAME.raw) or NAME.vdb",
                   path);
}

nb_status nb_volume_finish_request(nb_volume **v, const nb_volume_request *rq, nb_err *err)
{
    nb_status s = NB_OK;
    if (rq && rq->downsample > 1) {
        nb_volume *full = *v;
        s = nb_volume_downsample(full, rq->downsample, v, err);
        nb_volume_destroy(full);
    }
    if (s == NB_OK && rq && rq->density_scale > 0 && rq->density_scale != 1 &&
        (s = nb_volume_scale_densities(*v, rq->density_scale, err)) != NB_OK) {
        nb_volume_destroy(*v);
        *v = NULL;
    }
    if (s == NB_OK && rq && rq->bricks && (s = nb_volume_brick(*v, err)) != NB_OK) {
        nb_volume_destroy(*v);
        *v = NULL;
    }
    return s;
}

nb_status nb_volume_open_ex(const char *path, const nb_volume_request *rq, nb_volume **out,
                            nb_err *err)
{
    *out = NULL;
    const char *why;
    FILE *f = nb_open_read(path, &why);
    if (!f)
        return nb_fail(err, NB_ERR_IO, "%s: cannot open: %s", path, why);
    char head[16];
    size_t n = fread(head, 1, sizeof head, f);
    fclose(f);
    for (size_t i = 0; i < sizeof readers / sizeof readers[0]; i++)
        if (readers[i].sniff(head, n))
            return readers[i].load(path, rq, out, err);
    return nb_fail(err, NB_ERR_UNSUPPORTED,
                   "%s: not a volume nimbus reads (a detached NRRD "
                   "header, .nhdr, or an OpenVDB file, .vdb)",
                   path);
}
