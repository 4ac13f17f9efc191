/* march_impl.h: the reference march, one ray at a time, in double.
 *
 * Included by reference.c.  It defines SPEC.md's conventions once: the
 * slab test (ref_slab), the texel-centre rule (ref_sample_level), mip
 * blending (ref_sample_lod) and the stages with their compositing
 * (ref_trace).  The SIMD march (march_simd.h) mirrors these definitions;
 * tests/test_stages.c, test_sample.c, test_accuracy.c and test_extremes.c
 * tie them together.
 */

#define R(x) ((double)(x))

/* SPEC.md's intersect_bbox with tmin clamped to 0.  A zero direction
 * component has no slab crossing: the ray is inside that slab for every t,
 * or for none (o on a face counts as inside).  Never produces NaN for
 * finite inputs.  Returns whether the interval is non-empty. */
static int ref_slab(const double o[3], const double d[3], const double bmin[3], const double bmax[3],
                    double *tmin, double *tmax)
{
    double lo = R(0), hi = R(INFINITY);
    for (int a = 0; a < 3; a++) {
        if (d[a] == R(0)) {
            if (o[a] < bmin[a] || o[a] > bmax[a])
                hi = R(-INFINITY);
            continue;
        }
        double inv = R(1) / d[a];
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
    if (!(x > R(0)))              /* also catches NaN */
        x = R(0);
    if (x > R(n - 1))
        x = R(n - 1);
    int i = (int)x;
    if (i > n - 2)
        i = n > 1 ? n - 2 : 0;
    *i0 = i;
    *step = n > 1;
    *f = x - R(i);
}

/* Trilinear density at world point p on one level (GL_LINEAR, CLAMP_TO_EDGE). */
static double ref_sample_level(const nb_klevel *lv, const double p[3])
{
    int i[3], s[3];
    double f[3];
    for (int a = 0; a < 3; a++)
        ref_axis(p[a] * R(lv->scale[a]) + R(lv->offset[a]), lv->n[a], &i[a], &s[a], &f[a]);
    const long sx = s[0], sy = (long)s[1] * lv->n[0], sz = (long)s[2] * lv->n[0] * lv->n[1];
    const long base = i[0] + (long)lv->n[0] * (i[1] + (long)lv->n[1] * i[2]);
    double c[8];
    for (int k = 0; k < 8; k++) {
        long idx = base + ((k & 1) ? sx : 0) + ((k & 2) ? sy : 0) + ((k & 4) ? sz : 0);
        c[k] = lv->u8 ? R(lv->u8[idx]) : R(lv->f[idx]);
    }
    double x00 = c[0] + f[0] * (c[1] - c[0]), x10 = c[2] + f[0] * (c[3] - c[2]);
    double x01 = c[4] + f[0] * (c[5] - c[4]), x11 = c[6] + f[0] * (c[7] - c[6]);
    double y0 = x00 + f[1] * (x10 - x00), y1 = x01 + f[1] * (x11 - x01);
    return (y0 + f[2] * (y1 - y0)) * R(lv->vscale);
}

/* Density at a fractional mip level: GL_LINEAR_MIPMAP_LINEAR between the two
 * nearest levels, levels past the last clamped to it. */
static double ref_sample_lod(const nb_klevel *lv, int nlevels, double lod, const double p[3])
{
    if (!(lod > R(0)))
        return ref_sample_level(&lv[0], p);
    if (lod >= R(nlevels - 1))
        return ref_sample_level(&lv[nlevels - 1], p);
    int k = (int)lod;
    double w = lod - R(k);
    double a = ref_sample_level(&lv[k], p);
    if (w == R(0))
        return a;
    double b = ref_sample_level(&lv[k + 1], p);
    return a + w * (b - a);
}

/* 1 - exp(-tau) without cancellation for small tau. */
static inline double ref_opacity(double tau)
{
    return -expm1(-tau);
}

/* Optical depth toward the light from p (SPEC.md stage 5): M midpoint
 * samples over the part of the light ray inside the box, per channel. */
static void ref_light_depth(const nb_kscene *ks, const double p[3], int nch, double tauL[3])
{
    double L[3], bmin[3], bmax[3], t0, t1;
    for (int a = 0; a < 3; a++) {
        L[a] = R(ks->light_dir[a]);
        bmin[a] = R(ks->bmin[a]);
        bmax[a] = R(ks->bmax[a]);
    }
    ref_slab(p, L, bmin, bmax, &t0, &t1);
    /* p lies in the box, so the exit is ahead; rounding may put p just past
     * a face, where the light ray has no length in the box. */
    double sL = t1 > R(0) ? t1 : R(0);
    if (!(sL < R(INFINITY)))
        sL = R(0);
    double ds = sL / R(ks->light_steps), sum = R(0);
    double lod = R(ks->shadow_lod);
    for (int j = 0; j < ks->light_steps; j++) {
        double s = (R(j) + R(0.5)) * ds, q[3] = { p[0] + s * L[0], p[1] + s * L[1], p[2] + s * L[2] };
        sum += ref_sample_lod(ks->level, ks->nlevels, lod, q);
    }
    for (int c = 0; c < nch; c++)
        tauL[c] = R(ks->sigma_t[c]) * sum * ds;
}

/* The march of one camera ray: SPEC.md's stages 1..7 and compositing. */
static void ref_trace(const nb_kscene *ks, const double o[3], const double d[3], double tmin,
                      double tmax, int hit, double out[4], nb_kstats *st)
{
    const double B[3] = { R(ks->background[0]), R(ks->background[1]), R(ks->background[2]) };
    if (!hit || !(tmin < tmax)) {
        out[0] = B[0], out[1] = B[1], out[2] = B[2], out[3] = R(0);
        return;
    }
    const double len = tmax - tmin;
    const int mode = ks->mode;
    if (mode == 1) {
        out[0] = out[1] = out[2] = len / R(4);
        out[3] = R(1);
        return;
    }
    if (mode == 3) {
        double tm = (tmin + tmax) * R(0.5), p[3] = { o[0] + tm * d[0], o[1] + tm * d[1], o[2] + tm * d[2] };
        out[0] = out[1] = out[2] = ref_sample_level(&ks->level[0], p);
        out[3] = R(1);
        st->view++;
        return;
    }
    const int N = ks->steps;
    const double dt = len / R(N);
    if (mode == 2 || mode == 4) {
        double sum;
        if (mode == 2) {
            sum = len;
        } else {
            sum = R(0);
            for (int i = 0; i < N; i++) {
                double t = tmin + (R(i) + R(0.5)) * dt, p[3] = { o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2] };
                sum += ref_sample_level(&ks->level[0], p);
            }
            sum *= dt;
            st->view += (uint64_t)N;
        }
        double a = ref_opacity(sum * R(ks->sigma_a[0]));
        const double rgb[3] = { R(1), R(0.5), R(0.5) };
        for (int c = 0; c < 3; c++)
            out[c] = rgb[c] * a + B[c] * (R(1) - a);
        out[3] = a;
        return;
    }

    /* Modes 5..7.  A grey medium has one transmittance for all channels:
     * it marches one channel with two sums, sun = sum e^-tauL e^-tau dt rho
     * and sky = sum e^-tau dt rho, so color = sigma_s/4pi (Lc sun + La sky)
     * per channel.  A chromatic medium marches three. */
    const int nch = ks->chromatic ? 3 : 1;
    const double inv4pi = R(1.0 / (4.0 * 3.14159265358979323846));
    const int ambient = mode >= 6;
    double tau[3] = { 0, 0, 0 }, sun[3] = { 0, 0, 0 }, sky[3] = { 0, 0, 0 }, sig_t[3], color[3];
    for (int c = 0; c < 3; c++)
        sig_t[c] = R(ks->sigma_t[c]);
    for (int i = 0; i < N; i++) {
        double t = tmin + (R(i) + R(0.5)) * dt, p[3] = { o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2] };
        double rho = ref_sample_level(&ks->level[0], p);
        if (rho == R(0))
            continue; /* adds nothing to tau or color: exact to skip */
        double tauL[3];
        for (int c = 0; c < nch; c++)
            tau[c] += sig_t[c] * rho * dt;
        ref_light_depth(ks, p, nch, tauL);
        st->light += (uint64_t)ks->light_steps;
        for (int c = 0; c < nch; c++) {
            double w = exp(-tau[c]) * dt * rho;
            sun[c] += exp(-tauL[c]) * w;
            if (ambient)
                sky[c] += w;
        }
    }
    st->view += (uint64_t)N;
    for (int c = 0; c < 3; c++) {
        int k = c < nch ? c : 0;
        tau[c] = tau[k];
        color[c] = (R(ks->light_color[c]) * sun[k] + (ambient ? R(ks->ambient[c]) * sky[k] : R(0))) *
                   R(ks->sigma_s[c]) * inv4pi;
    }
    if (ks->physical) {
        for (int c = 0; c < 3; c++)
            out[c] = color[c] + B[c] * exp(-tau[c]);
        out[3] = mode == 7 ? R(1) : ref_opacity(tau[0]);
    } else if (mode == 7) {
        for (int c = 0; c < 3; c++) {
            double op = ref_opacity(tau[c]);
            out[c] = B[c] * (R(1) - op) + color[c] * op;
        }
        out[3] = R(1);
    } else {
        double a = ref_opacity(tau[0]);
        for (int c = 0; c < 3; c++)
            out[c] = color[c] * a + B[c] * (R(1) - a);
        out[3] = a;
    }
}

#undef R
