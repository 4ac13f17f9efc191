/* volumes.c: `nimbus convert` and `nimbus info`: volume files in and out,
 * NRRD and OpenVDB, through the library's readers and writers. */
#define _POSIX_C_SOURCE 200809L
#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "app.h"
#include "cli.h"

static const char convert_usage[] =
    "usage: nimbus convert IN OUT [options]\n"
    "\n"
    "Writes the volume IN (a .nhdr, a .vdb, a name in volumes/, or procedural) as OUT:\n"
    "NAME.nhdr (a detached NRRD header and NAME.raw beside it) or NAME.vdb (an\n"
    "OpenVDB float grid named density; zeros are its background).  OUT is written\n"
    "whole or not at all.\n"
    "\n"
    "  --type T             uint8 or float, for a .nhdr (default: IN's; floats are\n"
    "                       clamped to [0, 1] and rounded for uint8)\n"
    "  --grid NAME          IN's grid, for a VDB (default density, else its only\n"
    "                       float grid)\n"
    "  --density-scale S    IN's densities times S (default 1)\n"
    "  --downsample K       IN as the mean of K^3 voxels (a float grid)\n"
    "  --negative zero|refuse  IN's values below 0, for a VDB: read as 0 (default),\n"
    "                       or refused\n"
    "  --level-set fog|refuse  IN's level set, for a VDB: read as a fog volume, or\n"
    "                       refused (default)\n"
    "  --storage dense|bricks  IN's level 0 dense (default, where it fits), or as\n"
    "                       its occupied bricks\n"
    "  --max-memory GIB     refuse a VDB grid that needs more (default: half the\n"
    "                       machine's memory)\n"
    "  -h, --help           this text\n";

static const char info_usage[] =
    "usage: nimbus info FILE... [--grid NAME] [--density-scale S] [--downsample K]\n"
    "                           [--max-memory GIB] [--negative zero|refuse]\n"
    "                           [--level-set fog|refuse] [--storage dense|bricks]\n"
    "\n"
    "For each volume (a .nhdr, a .vdb, a name in volumes/, or procedural): its\n"
    "texels, type, box, value range, the share of empty occupancy bricks, the\n"
    "memory nimbus needs for it and how render frames it; for a VDB, the grid read\n"
    "and every grid of the file: type, class, voxel size, active voxels, values and\n"
    "the memory nimbus would need for it.\n";

enum { O_TYPE = 300, O_VOLUME /* .. O_VOLUME + 6: cli.h's NB_CLI_VOLUME_OPTIONS */ };

static const struct option options[] = {
    { "type", required_argument, 0, O_TYPE },
    NB_CLI_VOLUME_OPTIONS(O_VOLUME),
    { "help", no_argument, 0, 'h' },
    { 0, 0, 0, 0 },
};

/* The options both commands take; the rest of argv (the files) from
 * *first.  0, -1 after --help, or 2 after a message. */
static int parse(const nb_cli_voice *voice, const char *usage, int argc, char **argv,
                 nb_volume_request *rq, nb_voxel_type *type, int *first)
{
    const char *prog = voice->prog;
    memset(rq, 0, sizeof *rq);
    optind = 1;
    opterr = 0;
    int o;
    while ((o = getopt_long(argc, argv, ":h", options, NULL)) != -1) {
        switch (o) {
        case 'h': fputs(usage, stdout); return -1;
        case O_TYPE:
            if (!type || (strcmp(optarg, "uint8") && strcmp(optarg, "float"))) {
                fprintf(stderr, "%s: --type: '%s' is not uint8 or float\n", prog, optarg);
                return 2;
            }
            *type = strcmp(optarg, "uint8") ? NB_F32 : NB_U8;
            break;
        case O_VOLUME + NB_CLI_GRID:
        case O_VOLUME + NB_CLI_DENSITY_SCALE:
        case O_VOLUME + NB_CLI_DOWNSAMPLE:
        case O_VOLUME + NB_CLI_MAX_MEMORY:
        case O_VOLUME + NB_CLI_NEGATIVE:
        case O_VOLUME + NB_CLI_LEVEL_SET:
        case O_VOLUME + NB_CLI_STORAGE:
            if (nb_cli_volume_option(voice, o - O_VOLUME, optarg, rq))
                return 2;
            break;
        case ':':
            fprintf(stderr, "%s: option '%s' needs a value\n", prog, argv[optind - 1]);
            return 2;
        default:
            fprintf(stderr, "%s: unknown option '%s' (see %s)\n", prog, argv[optind - 1],
                    voice->help);
            return 2;
        }
    }
    *first = optind;
    return 0;
}

static const nb_cli_voice convert_voice = { .prog = "nimbus convert",
                                            .help = "nimbus convert --help" };
static const nb_cli_voice info_voice = { .prog = "nimbus info", .help = "nimbus info --help" };

int nb_app_convert(int argc, char **argv)
{
    nb_volume_request rq;
    nb_voxel_type type = (nb_voxel_type)-1;
    int first, rc = parse(&convert_voice, convert_usage, argc, argv, &rq, &type, &first);
    if (rc)
        return rc < 0 ? 0 : rc;
    if (argc - first != 2) {
        fprintf(stderr, "nimbus convert: want IN and OUT (see nimbus convert --help)\n");
        return 2;
    }
    const char *in = argv[first], *out = argv[first + 1];
    nb_err err;
    if (nb_output_check(out, &err) != NB_OK) {
        fprintf(stderr, "nimbus convert: %s\n", err.msg);
        return 1;
    }
    nb_output_handle_signals();
    nb_volume *v = NULL;
    double t0 = nb_clock_ms();
    rq.light_paths = 1u << NB_LIGHT_MARCH; /* nothing baked: the grid's memory */
    if ((rc = nb_cli_load_volume(&convert_voice, in, &rq, &v)))
        return rc;
    double t1 = nb_clock_ms();
    nb_volume_info vi;
    nb_volume_get_info(v, &vi);
    if (type != NB_U8 && type != NB_F32)
        type = vi.type;
    nb_status s = nb_volume_save(v, out, type, &err);
    double t2 = nb_clock_ms();
    nb_volume_destroy(v);
    if (s != NB_OK) {
        fprintf(stderr, "nimbus convert: %s\n", err.msg);
        return s == NB_ERR_UNSUPPORTED || s == NB_ERR_ARG ? 2 : 1;
    }
    printf("%s (%d x %d x %d, %s) -> %s: read %.0f ms, written %.0f ms\n", in, vi.nx, vi.ny, vi.nz,
           vi.type == NB_U8 ? "uint8" : "float", out, t1 - t0, t2 - t1);
    return 0;
}

int nb_app_info(int argc, char **argv)
{
    nb_volume_request rq;
    int first, rc = parse(&info_voice, info_usage, argc, argv, &rq, NULL, &first);
    if (rc)
        return rc < 0 ? 0 : rc;
    if (first >= argc) {
        fprintf(stderr, "nimbus info: want a FILE (see nimbus info --help)\n");
        return 2;
    }
    rq.list_grids = 1;
    /* read as render reads it by default (the march, its default light);
     * the listing gives each light path's memory */
    nb_scene defaults;
    nb_scene_defaults(&defaults, 5);
    rq.light_paths = 1u << defaults.light;
    memcpy(rq.light_dir, defaults.light_dir, sizeof rq.light_dir);
    for (int i = first; i < argc; i++) {
        nb_volume *v = NULL;
        double t0 = nb_clock_ms();
        if (nb_cli_load_volume(&info_voice, argv[i], &rq, &v)) {
            rc = 1;
            continue;
        }
        double ms = nb_clock_ms() - t0;
        nb_volume_info vi;
        nb_volume_get_info(v, &vi);
        printf("%s\n  texels      %d x %d x %d, %s, %d mip levels\n"
               "  box         (%.6g, %.6g, %.6g) .. (%.6g, %.6g, %.6g)\n"
               "  densities   %.6g .. %.6g\n"
               "  occupancy   %lld of %lld bricks of %d^3 empty (%.1f%%)\n"
               "  memory      %.1f MiB in nimbus at most (loaded in %.0f ms)\n",
               vi.name, vi.nx, vi.ny, vi.nz, vi.type == NB_U8 ? "uint8" : "float", vi.levels,
               vi.bbox_min[0], vi.bbox_min[1], vi.bbox_min[2], vi.bbox_max[0], vi.bbox_max[1],
               vi.bbox_max[2], vi.vmin, vi.vmax, vi.empty_bricks, vi.bricks, vi.brick,
               vi.bricks ? 100.0 * vi.empty_bricks / vi.bricks : 0.0, vi.bytes / (1 << 20), ms);
        if (vi.stored > 0)
            printf("  storage     bricks: %.4g texels stored, %.2f%% of the box's (--storage)\n",
                   vi.stored, 100 * vi.stored / ((double)vi.nx * vi.ny * vi.nz));
        nb_framing f;
        nb_volume_framing(v, &f);
        printf("  framing     scale %g: the camera orbits (%.6g, %.6g, %.6g) at distance %.6g",
               f.scale, f.target[0], f.target[1], f.target[2], f.distance);
        if (f.density != 1 && !(rq.density_scale > 0))
            printf(", densities times %g", f.density);
        if (f.own_units && !(rq.density_scale > 0))
            printf(" (99.9%% of them under %g)", f.dense);
        printf("\n");
        const char *grids = nb_volume_grids(v);
        for (const char *l = grids; l && *l;) { /* a VDB's: the one read, then the file's */
            const char *e = strchr(l, '\n');
            const int n = e ? (int)(e - l) : (int)strlen(l);
            printf("  %s%.*s\n", l == grids ? "" : "  ", n, l);
            l += n + (e != NULL);
        }
        nb_volume_destroy(v);
    }
    return rc;
}
