/* reference.c: the double-precision kernel, the oracle every faster kernel is
 * tested against, one ray at a time.
 *
 * It defines docs/spec.md's conventions once (docs/spec.md): the slab test
 * (ref_slab), the texel-centre rule (ref_sample_level), mip blending
 * (ref_sample_lod) and the stages with their compositing (ref_trace).  The
 * SIMD march (march_simd.h) mirrors these definitions in float;
 * tests/test_stages.c, test_sample.c, test_accuracy.c and test_extremes.c
 * tie them together.
 */
#include <math.h>
#include <stddef.h>

#include "kernel.h"

/* docs/spec.md's intersect_bbox with tmin clamped to 0.  A zero direction
 * component has no slab crossing: the ray is inside that slab for every t,
 * or for none (o on a face counts as inside).  Never produces NaN for
 * finite inputs.  Returns whether the interval is non-empty. */
static int ref_slab(const double o[3], const double d[3], const double bmin[3],
                    const double bmax[3], double *tmin, double *tmax)
{
    double lo = 0, hi = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0) {
            if (o[a] < bmin[a] || o[a] > bmax[a])
                hi = -INFINITY;
            continue;
        }
        double inv = 1 / d[a];
        double t0 = (bmin[a] - o[a]) * inv, t1 = (bmax[a] - o[a]) * inv;
        if (t0 > t1) {
            double tt = t0;
            t0 = t1;
            t1 = tt;
        }
        if (t0 > lo)
            lo = t0;
        if (t1 < hi)
            hi = t1;
    }
    *tmin = lo;
    *tmax = hi;
    return lo < hi;
}

/* One axis of the texel-centre rule: texel coordinate x (texel i's centre
 * at i), clamped to the outermost centres; the lower corner i0 and weight f
 * of the upper corner i0 + step. */
static inline void ref_axis(double x, int n, int *i0, int *step, double *f)
{
    if (!(x > 0)) /* also catches NaN */
        x = 0;
    if (x > n - 1)
        x = n - 1;
    int i = (int)x;
    if (i > n - 2)
        i = n > 1 ? n - 2 : 0;
    *i0 = i;
    *step = n > 1;
    *f = x - i;
}

/* Trilinear density at world point p on one level (GL_LINEAR, CLAMP_TO_EDGE). */
static double ref_sample_level(const nb_klevel *lv, const double p[3])
{
    int i[3], s[3];
    double f[3];
    for (int a = 0; a < 3; a++)
        ref_axis(p[a] * lv->scale[a] + lv->offset[a], lv->n[a], &i[a], &s[a], &f[a]);
    const long e = lv->brick ? (1 << lv->oshift) + 1 : 0;
    const long sx = s[0], sy = (long)s[1] * (lv->brick ? e : lv->n[0]),
               sz = (long)s[2] * (lv->brick ? e * e : (long)lv->n[0] * lv->n[1]);
    const long base = nb_klevel_corner(lv, i[0], i[1], i[2]);
    double c[8];
    for (int k = 0; k < 8; k++) {
        long idx = base + ((k & 1) ? sx : 0) + ((k & 2) ? sy : 0) + ((k & 4) ? sz : 0);
        c[k] = lv->u8 ? (double)lv->u8[idx] : (double)lv->f[idx];
    }
    double x00 = c[0] + f[0] * (c[1] - c[0]), x10 = c[2] + f[0] * (c[3] - c[2]);
    double x01 = c[4] + f[0] * (c[5] - c[4]), x11 = c[6] + f[0] * (c[7] - c[6]);
    double y0 = x00 + f[1] * (x10 - x00), y1 = x01 + f[1] * (x11 - x01);
    return (y0 + f[2] * (y1 - y0)) * lv->vscale;
}

/* Density at a fractional mip level: GL_LINEAR_MIPMAP_LINEAR between the two
 * nearest levels, levels past the last clamped to it. */
static double ref_sample_lod(const nb_klevel *lv, int nlevels, double lod, const double p[3])
{
    if (!(lod > 0))
        return ref_sample_level(&lv[0], p);
    if (lod >= nlevels - 1)
        return ref_sample_level(&lv[nlevels - 1], p);
    int k = (int)lod;
    double w = lod - k;
    double a = ref_sample_level(&lv[k], p);
    if (w == 0)
        return a;
    double b = ref_sample_level(&lv[k + 1], p);
    return a + w * (b - a);
}

/* 1 - exp(-tau) without cancellation for small tau. */
static inline double ref_opacity(double tau) { return -expm1(-tau); }

/* Optical depth toward the light from p in units of sigma_t (docs/spec.md
 * stage 5): M midpoint samples over the part of the light ray inside the
 * box.  Passes: *jensen gets the second correction's term (march_simd.h,
 * light_depth): channel c's depth is the result + sigma_t[c] *jensen. */
static double ref_light_integral(const nb_kscene *ks, const double p[3], double offset,
                                 double *jensen)
{
    double L[3], bmin[3], bmax[3], t0, t1;
    for (int a = 0; a < 3; a++) {
        L[a] = ks->light_dir[a];
        bmin[a] = ks->bmin[a];
        bmax[a] = ks->bmax[a];
    }
    ref_slab(p, L, bmin, bmax, &t0, &t1);
    /* p lies in the box, so the exit is ahead; rounding may put p just past
     * a face, where the light ray has no length in the box. */
    double sL = t1 > 0 ? t1 : 0;
    if (!(sL < INFINITY))
        sL = 0;
    double ds = sL / ks->light_steps, sum[2] = { 0, 0 };
    double lod = ks->shadow_lod;
    for (int j = 0; j < ks->light_steps; j++) {
        double s = (j + offset) * ds, q[3] = { p[0] + s * L[0], p[1] + s * L[1], p[2] + s * L[2] };
        sum[j & 1] += ref_sample_lod(ks->level, ks->nlevels, lod, q);
    }
    *jensen = 0;
    if (!ks->step_integral)
        return (sum[0] + sum[1]) * ds;
    /* passes: less the offset rule's first-order error, and the spread of
     * its even and odd halves (march_simd.h) */
    const double qe[3] = { p[0] + sL * L[0], p[1] + sL * L[1], p[2] + sL * L[2] };
    const double f0 = ref_sample_lod(ks->level, ks->nlevels, lod, p);
    const double fL = ref_sample_lod(ks->level, ks->nlevels, lod, qe);
    const double depth = (sum[0] + sum[1]) * ds + ds * (offset - 0.5) * (f0 - fL);
    if (ks->light_steps % 2 == 0) {
        const double D = ds * (2 * (sum[0] - sum[1]) + (fL - f0));
        *jensen = ks->light_jensen / 8 * D * D;
    }
    return depth > 0 ? depth : 0;
}

/* The reference march of one camera ray, in the phases of the SIMD
 * mirror (march_simd.h): the closed forms of stages 1-3, the absorption of
 * stages 2 and 4, the scattering of stages 5-7 one view step at a time,
 * and the compositing. */

/* Stages 1 and 3: the chord over 4, and the mid-point sample. */
static void closed_form(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                        double tmax, double out[4], nb_kstats *st)
{
    if (ks->mode == 1) {
        out[0] = out[1] = out[2] = (tmax - tmin) / 4;
    } else {
        double tm = (tmin + tmax) * 0.5,
               p[3] = { o[0] + tm * d[0], o[1] + tm * d[1], o[2] + tm * d[2] };
        out[0] = out[1] = out[2] = ref_sample_level(&ks->level[0], p);
        st->view++;
    }
    out[3] = 1;
}

/* Stages 2 and 4: the optical depth of the chord (constant, or N samples),
 * its opacity over the background. */
static void absorb(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                   double tmax, double view, double out[4], nb_kstats *st)
{
    const double len = tmax - tmin, *B = ks->background;
    const int N = ks->steps;
    const double dt = len / N;
    double sum;
    if (ks->mode == 2) {
        sum = len;
    } else {
        sum = 0;
        int i = 0;
        while (i < N) {
            double t = tmin + (i + view) * dt,
                   p[3] = { o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2] };
            sum += ref_sample_level(&ks->level[0], p);
            i++;
            if (ks->stops && sum * dt * ks->sigma_a[0] >= ks->stop_tau)
                break; /* early termination (kernel.h) */
        }
        sum *= dt;
        st->view += (uint64_t)i;
    }
    double a = ref_opacity(sum * ks->sigma_a[0]);
    const double rgb[3] = { 1, 0.5, 0.5 };
    for (int c = 0; c < 3; c++)
        out[c] = rgb[c] * a + B[c] * (1 - a);
    out[3] = a;
}

/* Stages 5-7's sums.  A grey medium has one transmittance for all
 * channels: it marches one channel with two sums, sun = sum e^-tauL e^-tau
 * dt rho and sky = sum e^-tau dt rho, so color = sigma_s/4pi (Lc sun + La
 * sky) per channel.  A chromatic medium marches three (nch). */
typedef struct ref_march {
    int nch, ambient;
    double tau[3], sun[3], sky[3];
    double zw, ww; /* sum w t and sum w, w channel 0's weight of a step */
} ref_march;

/* The light's optical depth at p, in units of sigma_t: the deep map, the
 * light volume, or the march (with the passes' second correction in
 * *jensen). */
static double light_at(const nb_kscene *ks, const double p[3], double light, double *jensen)
{
    *jensen = 0;
    if (ks->light_path == NB_KLIGHT_DEEP) { /* light-aligned texels */
        double q[3];
        for (int k = 0; k < 3; k++)
            q[k] = ks->light_xf[k][0] * p[0] + ks->light_xf[k][1] * p[1] +
                   ks->light_xf[k][2] * p[2] + ks->light_xf[k][3];
        return ref_sample_level(&ks->light, q);
    }
    /* a light volume: its grid, on level 0's texel centres (kernel.h) */
    return ks->light_path == NB_KLIGHT_VOLUME ? ref_sample_level(&ks->light, p)
                                              : ref_light_integral(ks, p, light, jensen);
}

/* One view step of density rho > 0 at p, t along the ray, of length dt,
 * into m. */
static void scatter_step(const nb_kscene *ks, const double p[3], double t, double rho, double dt,
                         double light, ref_march *m, nb_kstats *st)
{
    const double *sig_t = ks->sigma_t;
    double tauL[3], w[3];
    for (int c = 0; c < m->nch; c++) /* the step's integral of e^-tau: see nb_kscene */
        w[c] = !ks->step_integral ? 0
               : sig_t[c] > 0     ? exp(-m->tau[c]) * -expm1(-sig_t[c] * rho * dt) / sig_t[c]
                                  : exp(-m->tau[c]) * rho * dt;
    for (int c = 0; c < m->nch; c++)
        m->tau[c] += sig_t[c] * rho * dt;
    double jensen;
    const double depth = light_at(ks, p, light, &jensen);
    for (int c = 0; c < m->nch; c++)
        tauL[c] = sig_t[c] * (depth + sig_t[c] * jensen);
    st->light += ks->light_path != NB_KLIGHT_MARCH ? 1u : (uint64_t)ks->light_steps;
    for (int c = 0; c < m->nch; c++) {
        if (!ks->step_integral)
            w[c] = exp(-m->tau[c]) * dt * rho;
        m->sun[c] += exp(-tauL[c]) * w[c];
        if (m->ambient) /* ambient occlusion: its own grid (kernel.h) */
            m->sky[c] += ks->ao ? w[c] * ref_sample_level(&ks->ao_level, p) : w[c];
    }
    m->zw += w[0] * t;
    m->ww += w[0];
}

/* Early termination (kernel.h): past the depth on every channel. */
static int stopped(const nb_kscene *ks, const ref_march *m)
{
    if (!ks->stops)
        return 0;
    double least = m->tau[0];
    for (int c = 1; c < m->nch; c++)
        least = m->tau[c] < least ? m->tau[c] : least;
    return least >= ks->stop_tau;
}

/* The sums of m as a pixel: physical, the practice's per-channel
 * opacity (stage 7), or its grey opacity. */
static void composite(const nb_kscene *ks, ref_march *m, double out[4])
{
    const double inv4pi = 1.0 / (4.0 * NB_PI), *B = ks->background;
    double color[3];
    for (int c = 0; c < 3; c++) {
        int k = c < m->nch ? c : 0;
        m->tau[c] = m->tau[k];
        color[c] =
            (ks->light_color[c] * m->sun[k] + (m->ambient ? ks->ambient[c] * m->sky[k] : 0)) *
            ks->sigma_s[c] * inv4pi;
    }
    const double *tau = m->tau;
    if (ks->physical) {
        for (int c = 0; c < 3; c++)
            out[c] = color[c] + B[c] * exp(-tau[c]);
        out[3] = ks->mode == 7 ? 1 : ref_opacity(tau[0]);
    } else if (ks->mode == 7) {
        for (int c = 0; c < 3; c++) {
            double op = ref_opacity(tau[c]);
            out[c] = B[c] * (1 - op) + color[c] * op;
        }
        out[3] = 1;
    } else {
        double a = ref_opacity(tau[0]);
        for (int c = 0; c < 3; c++)
            out[c] = color[c] * a + B[c] * (1 - a);
        out[3] = a;
    }
}

/* *z: the depth the ray's light comes from (kernel.h's nb_kstats.depth). */
static void ref_trace(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                      double tmax, int hit, double view, double light, double out[4], nb_kstats *st,
                      double *z)
{
    const double *B = ks->background;
    *z = -1;
    if (!hit || !(tmin < tmax)) {
        out[0] = B[0], out[1] = B[1], out[2] = B[2], out[3] = 0;
        return;
    }
    if (!nb_kstage_scatters(ks->mode))
        *z = (tmin + tmax) / 2;
    if (ks->mode == 1 || ks->mode == 3) {
        closed_form(ks, o, d, tmin, tmax, out, st);
        return;
    }
    if (!nb_kstage_scatters(ks->mode)) {
        absorb(ks, o, d, tmin, tmax, view, out, st);
        return;
    }
    const int N = ks->steps;
    const double dt = (tmax - tmin) / N;
    ref_march m = { .nch = ks->chromatic ? 3 : 1, .ambient = nb_kstage_ambient(ks->mode) };
    int i = 0;
    for (; i < N && !nb_kstats_cancelled(st) && !stopped(ks, &m); i++) {
        double t = tmin + (i + view) * dt,
               p[3] = { o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2] };
        double rho = ref_sample_level(&ks->level[0], p);
        if (rho != 0) /* a zero adds nothing to tau or color: exact to skip */
            scatter_step(ks, p, t, rho, dt, light, &m, st);
    }
    st->view += (uint64_t)i;
    composite(ks, &m, out);
    if (m.ww > 0)
        *z = m.zw / m.ww;
}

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
    nb_ref_trace_at(ks, o, d, tmin, tmax, hit, 0.5, 0.5, out);
}

void nb_ref_trace_at(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                     double tmax, int hit, double view, double light, double out[4])
{
    nb_kstats st = { 0 };
    double z;
    ref_trace(ks, o, d, tmin, tmax, hit, view, light, out, &st, &z);
}

static void ref_span(const nb_kscene *ks, const nb_span *sp, float *rgba, nb_kstats *st)
{
    for (int i = 0; i < sp->n; i++) {
        double out[4];
        uint64_t before = st->view + st->light;
        double z;
        ref_trace(ks, sp->o, sp->d[i], sp->tmin[i], sp->tmax[i], sp->hit[i], sp->view[i],
                  sp->light[i], out, st, &z);
        if (st->depth)
            st->depth[i] = (float)z;
        if (st->cost)
            st->cost[i] += st->view + st->light - before;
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

static void ref_light_bake(const nb_kscene *ks, int n, const float (*p)[3], float *depth)
{
    for (int i = 0; i < n; i++) { /* midpoint rays: no pass corrections */
        const double q[3] = { p[i][0], p[i][1], p[i][2] };
        double unused;
        depth[i] = (float)ref_light_integral(ks, q, 0.5, &unused);
    }
}

static void ref_sample_line(const nb_kscene *ks, int n, const double o[3], const double step[3],
                            float *out)
{
    for (int k = 0; k < n; k++) {
        const double q[3] = { o[0] + k * step[0], o[1] + k * step[1], o[2] + k * step[2] };
        out[k] = (float)ref_sample_lod(ks->level, ks->nlevels, ks->shadow_lod, q);
    }
}

static void ref_exp(int n, const float *x, float *e, float *em1)
{
    for (int k = 0; k < n; k++)
        e[k] = (float)exp(x[k]), em1[k] = (float)expm1(x[k]);
}

const nb_kernel nb_kernel_reference = { .name = "reference",
                                        .isa = NULL,
                                        .width = 1,
                                        .reads_pack = 0,
                                        .exact_rays = 1,
                                        .span = ref_span,
                                        .sample = ref_sample,
                                        .light_bake = ref_light_bake,
                                        .sample_line = ref_sample_line,
                                        .exp = ref_exp };
