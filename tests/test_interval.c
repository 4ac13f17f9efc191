/* test_interval.c: the slab test (docs/spec.md's intersect_bbox, tmin clamped
 * to 0) against chord lengths worked out by hand, in double and float. */
#include "check.h"
#include "internal.h"
#include "rayq.h"

typedef struct row {
    const char *what;
    double o[3], d[3]; /* d need not be unit: the row is normalised */
    double bmin[3], bmax[3];
    int hit;
    double tmin, tmax; /* in units of the normalised direction */
} row;

#define BOX                                                                                        \
    { -1, -1, -1 }, { 1, 1, 1 }
#define S2 1.4142135623730951
#define S3 1.7320508075688772
#define S5 2.2360679774997897

static const row rows[] = {
    { "axis ray from outside", { -3, 0, 0 }, { 1, 0, 0 }, BOX, 1, 2, 4 },
    { "two zero components, off centre", { -3, 0.5, -0.5 }, { 1, 0, 0 }, BOX, 1, 2, 4 },
    { "negative direction", { 3, 0.2, 0.1 }, { -1, 0, 0 }, BOX, 1, 2, 4 },
    { "zero component outside its slab", { -3, 2, 0 }, { 1, 0, 0 }, BOX, 0, 0, 0 },
    { "negative zero component", { -3, 0, 0 }, { 1, -0.0, -0.0 }, BOX, 1, 2, 4 },
    { "inside, along z", { 0, 0, 0 }, { 0, 0, 1 }, BOX, 1, 0, 1 },
    { "inside, diagonal", { 0, 0, 0 }, { 1, 1, 1 }, BOX, 1, 0, S3 },
    { "inside, off centre", { 0.5, -0.25, 0 }, { -1, 0, 0 }, BOX, 1, 0, 1.5 },
    { "on a face, going in", { -1, 0, 0 }, { 1, 0, 0 }, BOX, 1, 0, 2 },
    { "on a face, going out", { 1, 0, 0 }, { 1, 0, 0 }, BOX, 0, 0, 0 },
    { "in a face's plane, along it", { -1, 0, -3 }, { 0, 0, 1 }, BOX, 1, 2, 4 },
    { "along an edge", { -1, -1, -3 }, { 0, 0, 1 }, BOX, 1, 2, 4 },
    { "through a corner only", { 0, 2, 0 }, { 1, -1, 0 }, BOX, 0, 0, 0 },
    { "just outside a face, parallel", { -1.0000001, 0, -3 }, { 0, 0, 1 }, BOX, 0, 0, 0 },
    { "grazing, nearly parallel",
      { -3, 0.9997, 0 },
      { 1, 1e-4, 0 },
      BOX,
      1,
      2.0000000099999999,
      3.0000000149999999 },
    { "tiny component", { -3, 0, 0 }, { 1, 1e-300, 0 }, BOX, 1, 2, 4 },
    { "clear miss", { -3, 3, 0 }, { 1, 0, 0 }, BOX, 0, 0, 0 },
    { "box behind the ray", { 3, 0, 0 }, { 1, 0, 0 }, BOX, 0, 0, 0 },
    { "asymmetric box, oblique",
      { -1, 0.5, 1 },
      { 2, 0, 1 },
      { 0, 0, 0 },
      { 2, 1, 4 },
      1,
      0.5 * S5,
      1.5 * S5 },
    { "diagonal through two edges", { -2, -2, 0 }, { 1, 1, 0 }, BOX, 1, S2, 3 * S2 },
};

static void unit(const double in[3], double out[3])
{
    double n = sqrt(in[0] * in[0] + in[1] * in[1] + in[2] * in[2]);
    for (int a = 0; a < 3; a++)
        out[a] = in[a] / n;
}

static void table_double(void)
{
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const row *r = &rows[i];
        double d[3], t0, t1;
        unit(r->d, d);
        int hit = nb_ray_box(r->o, d, r->bmin, r->bmax, &t0, &t1);
        CHECK(!isnan(t0) && !isnan(t1), "%s: NaN", r->what);
        CHECK(hit == r->hit, "%s: hit %d, want %d", r->what, hit, r->hit);
        CHECK(t0 >= 0, "%s: tmin %g < 0", r->what, t0);
        if (r->hit) {
            CHECK_NEAR(t0, r->tmin, 1e-12 * (1 + r->tmin), "%s", r->what);
            CHECK_NEAR(t1, r->tmax, 1e-12 * (1 + r->tmax), "%s", r->what);
        }
    }
}

/* Embree's packets (the float kernels' intervals) against the same table:
 * each row alone in lane k of a packet, the other lanes other rays from the
 * same origin. */
static void table_embree(void)
{
    nb_rayq *q;
    nb_err err;
    CHECK(nb_rayq_create(&q, &err) == NB_OK, "%s", err.msg);
    for (size_t i = 0; i < sizeof rows / sizeof rows[0]; i++) {
        const row *r = &rows[i];
        CHECK(nb_rayq_set_boxes(q, 1, (const double(*)[3])r->bmin, (const double(*)[3])r->bmax,
                                &err) == NB_OK,
              "%s", err.msg);
        /* 1e-7 from a face, and a ray through one corner point: below float
         * resolution, and a miss Embree's box culling may not see. */
        if (strstr(r->what, "just outside") || strstr(r->what, "corner only"))
            continue;
        for (int lane = 0; lane < 16; lane += 3) {
            double d[16][3], t0[16], t1[16];
            uint8_t hit[16];
            for (int k = 0; k < 16; k++) {
                const double other[3] = { k - 7.5, 1, 0.5 };
                unit(k == lane ? r->d : other, d[k]);
            }
            int n = lane + 1 + lane % 2 < 16 ? lane + 1 + lane % 2 : 16;
            nb_rayq_intervals16(q, r->o, n, (const double(*)[3])d, t0, t1, hit);
            CHECK(hit[lane] == r->hit, "%s, lane %d: hit %d, want %d", r->what, lane, hit[lane],
                  r->hit);
            /* Grazing exits are ill-conditioned: 1 - 0.9997 loses 12 bits in float. */
            double tol = strstr(r->what, "grazing") ? 1e-3 : 1e-6;
            if (r->hit && hit[lane]) {
                CHECK_NEAR(t0[lane], r->tmin, tol * (1 + r->tmin), "%s, lane %d", r->what, lane);
                CHECK_NEAR(t1[lane], r->tmax, tol * (1 + r->tmax), "%s, lane %d", r->what, lane);
            }
        }
    }
    nb_rayq_destroy(q);
}

/* Rays from random points toward random directions: the interval's ends lie
 * on the box's surface, its middle inside, and nothing is NaN. */
static void random_rays_end_on_the_box(void)
{
    unsigned s = 12345;
    const double bmin[3] = { -1.26, -0.86, -1.54 }, bmax[3] = { 1.26, 0.86, 1.54 };
    int hits = 0;
    for (int i = 0; i < 20000; i++) {
        double o[3], d[3], raw[3];
        for (int a = 0; a < 3; a++) {
            s = s * 1664525u + 1013904223u;
            o[a] = (s >> 8) * (8.0 / 16777216.0) - 4;
            s = s * 1664525u + 1013904223u;
            raw[a] = (s >> 8) * (2.0 / 16777216.0) - 1;
        }
        if (i % 7 == 0)
            raw[i % 3] = 0; /* axis-parallel in one component */
        if (raw[0] == 0 && raw[1] == 0 && raw[2] == 0)
            continue;
        unit(raw, d);
        double t0, t1;
        int hit = nb_ray_box(o, d, bmin, bmax, &t0, &t1);
        CHECK(!isnan(t0) && !isnan(t1), "ray %d: NaN", i);
        if (!hit)
            continue;
        hits++;
        double ends[2] = { t0, t1 };
        for (int e = 0; e < 2; e++) {
            double p[3], out = 0, gap = 1e300;
            for (int a = 0; a < 3; a++) {
                p[a] = o[a] + ends[e] * d[a];
                out = fmax(out, fmax(bmin[a] - p[a], p[a] - bmax[a]));
                gap = fmin(gap, fmin(p[a] - bmin[a], bmax[a] - p[a]));
            }
            CHECK(out <= 1e-12, "ray %d: end %d lies %g outside", i, e, out);
            int origin_inside = ends[e] == 0 && out <= 0;
            CHECK(origin_inside || fabs(gap) <= 1e-12, "ray %d: end %d not on a face (%g)", i, e,
                  gap);
        }
    }
    CHECK(hits > 1000, "only %d of the random rays hit", hits);
}

static const nb_case cases[] = {
    { "table_double", table_double },
    { "table_embree", table_embree },
    { "random_rays_end_on_the_box", random_rays_end_on_the_box },
};
NB_TEST_MAIN(cases)
