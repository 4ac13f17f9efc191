/* downsample.h: the rule of --downsample K, for the NRRD path (volume.c)
 * and the VDB one (vdb.cpp): one definition, in C and C++ alike.
 *
 * An axis of `full` cells becomes n = ceil(full / K) texels over the same
 * box: texel t spans cells t full / n .. (t + 1) full / n, and its value
 * is the mean of the cells under it, each weighed by how much of it lies
 * there (a box filter).  Where K divides full that is the mean of K cells;
 * elsewhere the texels are a little narrower than K cells, and the box
 * does not grow. */
#ifndef NB_DOWNSAMPLE_H
#define NB_DOWNSAMPLE_H

/* Texels of an axis of full cells at a downsample of k. */
static inline long long nb_downsample_n(long long full, int k) { return (full + k - 1) / k; }

/* The cells under texel t: first .. last. */
static inline void nb_downsample_cells(long long t, long long full, long long n, long long *first,
                                       long long *last)
{
    *first = t * full / n;
    *last = ((t + 1) * full + n - 1) / n - 1;
}

/* The weight of cell i in texel t (those of a texel sum to 1). */
static inline double nb_downsample_weight(long long t, long long i, long long full, long long n)
{
    const long long lo = t * full > i * n ? t * full : i * n;
    const long long hi = (t + 1) * full < (i + 1) * n ? (t + 1) * full : (i + 1) * n;
    return hi > lo ? (double)(hi - lo) / (double)full : 0.0;
}

#endif
