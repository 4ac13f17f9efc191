/* footprint.h: the memory a volume takes in nimbus, by one rule for the VDB
 * reader's --max-memory check (made from a grid's topology, before any
 * voxel is read), the figures nimbus info prints, the deep map's room and
 * the dense light grids a bricked volume may have (bake.c).  The terms
 * and the peaks they were checked against: docs/measurements.md
 * ("Memory").  The libraries' own memory (about 75 MB with OpenVDB's) is
 * not counted.  C and C++ (vdb.cpp). */
#ifndef NB_FOOTPRINT_H
#define NB_FOOTPRINT_H

#include <math.h>

#include "nimbus.h"

/* A deep shadow map's texels at most (bake.c makes it coarser past them). */
#define NB_DEEP_TEXELS_MAX (1 << 27)

/* A deep map's axes for the light direction L (unit): e[2] = L, e[0] and
 * e[1] across it. */
static inline void nb_deep_frame(const double L[3], double e[3][3])
{
    int least = 0; /* the axis L leans on least: a helper for e[0] */
    for (int a = 1; a < 3; a++)
        least = fabs(L[a]) < fabs(L[least]) ? a : least;
    double u[3] = { 0, 0, 0 }, e1[3], n1 = 0;
    u[least] = 1;
    for (int a = 0; a < 3; a++) {
        e1[a] = L[(a + 1) % 3] * u[(a + 2) % 3] - L[(a + 2) % 3] * u[(a + 1) % 3];
        n1 += e1[a] * e1[a];
    }
    for (int a = 0; a < 3; a++) {
        e[0][a] = e1[a] / sqrt(n1);
        e[2][a] = L[a];
    }
    for (int a = 0; a < 3; a++)
        e[1][a] = L[(a + 1) % 3] * e[0][(a + 2) % 3] - L[(a + 2) % 3] * e[0][(a + 1) % 3];
}

/* A deep map's texels on its axes, n, for the box's span along them: of
 * texel size *h, made 1.25 times coarser while they pass
 * NB_DEEP_TEXELS_MAX.  Their count. */
static inline double nb_deep_size(const double span[3], double *h, int n[3])
{
    for (;;) {
        double count = 1;
        for (int k = 0; k < 3; k++) {
            const double side = ceil(span[k] / *h) + 1;
            n[k] = side < 2147483647.0 ? (int)side : 2147483647;
            count *= side;
        }
        if (count <= NB_DEEP_TEXELS_MAX)
            return count;
        *h *= 1.25;
    }
}

/* The texels of the deep map of a box of extent ext, level 0's smallest
 * texel h (both finite, h > 0), for the light direction L (unit). */
static inline double nb_deep_texels(const double ext[3], double h, const double u[3])
{
    double e[3][3], span[3];
    nb_deep_frame(u, e);
    for (int k = 0; k < 3; k++)
        span[k] = fabs(e[k][0]) * ext[0] + fabs(e[k][1]) * ext[1] + fabs(e[k][2]) * ext[2];
    int n[3];
    return nb_deep_size(span, &h, n);
}

/* The texels a deep map of texel size h needs at most over a box of extent
 * ext, whatever the light's direction: the box's diagonal across on each
 * axis (bake.c reserves them, so that a turning light does not allocate). */
static inline double nb_deep_room(const double ext[3], double h)
{
    const double diag = sqrt(ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]);
    const double side = ceil(diag / h) + 1, room = side * side * side;
    return room < NB_DEEP_TEXELS_MAX ? room : NB_DEEP_TEXELS_MAX;
}

/* The texels of the deep map of a box of extent ext over n texels a side
 * (its texel is level 0's smallest) for the light direction L (any length),
 * or, L NULL or 0, at most whatever the direction (nb_deep_room). */
static inline double nb_deep_of(const double ext[3], const double n[3], const double *L)
{
    double h = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (!isfinite(ext[a]) || !(ext[a] > 0))
            return 0;
        h = n[a] > 0 && ext[a] / n[a] < h ? ext[a] / n[a] : h;
    }
    if (!isfinite(h) || !(h > 0))
        return 0;
    const double len = L ? sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]) : 0;
    if (!(len > 0) || !isfinite(len))
        return nb_deep_room(ext, h);
    const double u[3] = { L[0] / len, L[1] / len, L[2] / len };
    return nb_deep_texels(ext, h, u);
}

/* Whether a bricked volume may have a light volume or computed occlusion,
 * which are dense over its box (with the near mask: 5 bytes a texel): up
 * to 256 MiB, or four times its bricks' bytes. */
static inline int nb_dense_light_allowed(double texels, double stored)
{
    const double bytes = 5.0 * texels;
    return bytes <= 256.0 * (1 << 20) || bytes <= 4 * 4.0 * stored;
}

typedef struct nb_footprint {
    double texels;  /* level 0's box, in texels                          */
    double stored;  /* bricks: the floats they store (0: dense)          */
    double bricks;  /* bricks: the table's entries                       */
    int u8;         /* 8-bit texels (and their 8-byte pack), not float   */
    double tree;    /* the bytes of the reader's OpenVDB tree (0: none)  */
    double deep;    /* the deep map's texels (nb_deep_of)                */
    unsigned paths; /* 1 << NB_LIGHT_*: the light paths it may be rendered
                       with (computed occlusion as NB_LIGHT_VOLUME); 0: any */
} nb_footprint;

/* The bytes at the peak: the reader's (its tree and the grid it makes,
 * then the grid sent while the parent receives it), or nimbus's: level 0,
 * its mip levels (1/7 more, float; at most 8/7 for bricks), an 8-bit
 * grid's texel pack, and the largest light grid of the paths: a light
 * volume (4 bytes a texel, with the near mask's 1 kept, 2 while built)
 * or a deep map (4 bytes a texel). */
static inline double nb_footprint_bytes(const nb_footprint *f)
{
    const double T = f->texels;
    const double level0 = f->bricks > 0 ? 4.0 * (f->stored + f->bricks) : (f->u8 ? 1.0 : 4.0) * T;
    const double mips = f->bricks > 0 ? 4.0 * f->stored * 8.0 / 7.0 + f->bricks : 4.0 * T / 7.0;
    const double reader = f->tree > 0 ? fmax(f->tree + level0, 2.0 * level0) : 0;
    const unsigned paths = f->paths ? f->paths : (1u << NB_LIGHT_PATHS) - 1;
    double light = 0;
    if (paths & 1u << NB_LIGHT_VOLUME && (f->bricks <= 0 || nb_dense_light_allowed(T, f->stored)))
        light = 5.0 * T;
    if (paths & 1u << NB_LIGHT_DEEP)
        light = fmax(light, 4.0 * f->deep);
    return fmax(reader, level0 + mips + (f->u8 ? 8.0 * T : 0) + light);
}

#endif
