/* reference.c: the double-precision kernel, the oracle every faster kernel is
 * tested against.  One ray at a time; march code: march_impl.h. */
#include <math.h>
#include <stddef.h>

#include "kernel.h"

#include "march_impl.h"

int nb_slab_ref(const double o[3], const double d[3], const double bmin[3], const double bmax[3],
                double *tmin, double *tmax)
{
    return ref_slab(o, d, bmin, bmax, tmin, tmax);
}

double nb_sample_level_ref(const nb_klevel *lv, const double p[3])
{
    return ref_sample_level(lv, p);
}

double nb_sample_lod_ref(const nb_klevel *lv, int nlevels, double lod, const double p[3])
{
    return ref_sample_lod(lv, nlevels, lod, p);
}

void nb_ref_trace(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                  double tmax, int hit, double out[4])
{
    nb_kstats st = { 0, 0, NULL };
    ref_trace(ks, o, d, tmin, tmax, hit, out, &st);
}

static void ref_span(const nb_kscene *ks, const nb_span *sp, float *rgba, nb_kstats *st)
{
    for (int i = 0; i < sp->n; i++) {
        double out[4];
        uint64_t before = st->view + st->light;
        ref_trace(ks, sp->o, sp->d[i], sp->tmin[i], sp->tmax[i], sp->hit[i], out, st);
        if (st->cost)
            st->cost[i] += (uint32_t)(st->view + st->light - before);
        for (int c = 0; c < 4; c++)
            rgba[4 * i + c] = (float)out[c];
    }
}

static void ref_sample(const nb_kscene *ks, float lod, int n, const float (*p)[3], float *out)
{
    for (int i = 0; i < n; i++) {
        const double q[3] = { p[i][0], p[i][1], p[i][2] };
        out[i] = (float)ref_sample_lod(ks->level, ks->nlevels, lod, q);
    }
}

const nb_kernel nb_kernel_reference = { "reference", 1, ref_span, ref_sample };
