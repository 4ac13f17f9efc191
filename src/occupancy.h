/* occupancy.h: the occupancy map's bricks (kernel.h's nb_klevel.occ), one
 * definition for the volume (volume.c) and the VDB reader (vdb.cpp), in C
 * and C++ alike: bricks of 2^NB_OCC_SHIFT lower corners per axis, lower
 * corners 0 .. max(n - 2, 0). */
#ifndef NB_OCCUPANCY_H
#define NB_OCCUPANCY_H

#include <stddef.h>
#include <stdint.h>

/* Chosen by measurement (docs/measurements.md, 'Empty space'). */
#ifndef NB_OCC_SHIFT
#define NB_OCC_SHIFT 4
#endif

/* Bricks along an axis of n texels. */
static inline int nb_occ_bricks(int n)
{
    const int nc = n > 1 ? n - 1 : 1;
    return ((nc - 1) >> NB_OCC_SHIFT) + 1;
}

/* Marks the bricks whose fetches can read a texel of the box lo..hi
 * (inclusive): a texel t is read by the fetches whose lower corner is
 * t - 1 or t on each axis (within 0 .. n - 2), so it marks the bricks of
 * those corners. */
static inline void nb_occ_mark(uint8_t *occ, const int n[3], const int onb[3], const int lo[3],
                               const int hi[3])
{
    int b[3][2];
    for (int a = 0; a < 3; a++) {
        const int nc = n[a] > 1 ? n[a] - 1 : 1;
        b[a][0] = (lo[a] > 0 ? lo[a] - 1 : 0) >> NB_OCC_SHIFT;
        b[a][1] = (hi[a] < nc ? hi[a] : nc - 1) >> NB_OCC_SHIFT;
    }
    for (int k = b[2][0]; k <= b[2][1]; k++)
        for (int j = b[1][0]; j <= b[1][1]; j++)
            for (int i = b[0][0]; i <= b[0][1]; i++)
                occ[i + (size_t)onb[0] * (j + (size_t)onb[1] * k)] = 1;
}

#endif
