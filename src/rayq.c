/* rayq.c: the volumes' boxes as an Embree scene (see rayq.h). */
#include <assert.h>
#include <embree3/rtcore.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "internal.h"
#include "rayq.h"

enum { MAX_BOXES = 64 };

/* Embree drops a primitive whose bounds pass +-1.844e18 (its FLT_LARGE)
 * from the scene: a box of 1e19 with the camera inside rendered as
 * background.  Boxes are scaled to within 2^60 (1.15e18). */
#define EMBREE_RANGE 0x1p60

struct nb_rayq {
    RTCDevice device;
    RTCScene scene;
    int nboxes;
    double bmin[MAX_BOXES][3], bmax[MAX_BOXES][3];
    /* What Embree sees: the boxes, and each ray's origin and direction,
     * times scale, a power of two <= 1 that brings the boxes within
     * EMBREE_RANGE (a ray's t is the same: o s + t d s) */
    double scale;
    float fmin[MAX_BOXES][3], fmax[MAX_BOXES][3];
    char error[256];
};

static void on_error(void *user, enum RTCError code, const char *str)
{
    nb_rayq *q = user;
    snprintf(q->error, sizeof q->error, "Embree error %d: %s", (int)code, str ? str : "");
}

static void box_bounds(const struct RTCBoundsFunctionArguments *args)
{
    const nb_rayq *q = args->geometryUserPtr;
    const float *lo = q->fmin[args->primID], *hi = q->fmax[args->primID];
    struct RTCBounds *b = args->bounds_o;
    b->lower_x = lo[0], b->lower_y = lo[1], b->lower_z = lo[2];
    b->upper_x = hi[0], b->upper_y = hi[1], b->upper_z = hi[2];
}

/* RTCRayHitN is structure-of-arrays: field f of ray i at [f * N + i]. */
enum {
    F_OX,
    F_OY,
    F_OZ,
    F_TNEAR,
    F_DX,
    F_DY,
    F_DZ,
    F_TIME,
    F_TFAR,
    F_MASK,
    F_ID,
    F_FLAGS,
    F_NGX,
    F_NGY,
    F_NGZ,
    F_U,
    F_V,
    F_PRIM,
    F_GEOM
};

/* docs/spec.md's slab test in float for the n rays of a packet of N,
 * mirroring nb_slab_ref (kernels/reference.c): a zero component has no
 * crossing; tmin is clamped to 0.  The rays are float already;
 * test_interval.table_embree ties this to the table.  Every lane at once,
 * the branches as selects, which the compiler vectorises when N is a
 * constant (box_intersect). */
static inline __attribute__((always_inline)) void
box_lanes(const struct RTCIntersectFunctionNArguments *args, const unsigned N, const float *lo,
          const float *hi)
{
    float *f = (float *)args->rayhit;
    unsigned *u = (unsigned *)args->rayhit;
    float t0[16], t1[16];
    int take[16];
    for (unsigned i = 0; i < N; i++) { /* the reads, then the writes */
        float a0 = 0.0f, a1 = INFINITY;
        int inside = 1;
        for (int a = 0; a < 3; a++) {
            const float o = f[(F_OX + a) * N + i], d = f[(F_DX + a) * N + i];
            const float inv = 1.0f / d, n = (lo[a] - o) * inv, g = (hi[a] - o) * inv;
            const int swap = n > g, crosses = d != 0.0f;
            const float near = swap ? g : n, far = swap ? n : g;
            inside &= crosses | !((o < lo[a]) | (o > hi[a]));
            a0 = (crosses & (near > a0)) ? near : a0;
            a1 = (crosses & (far < a1)) ? far : a1;
        }
        t0[i] = a0, t1[i] = a1;
        take[i] = (args->valid[i] == -1) & inside & (a0 < a1) & (a0 >= f[F_TNEAR * N + i]) &
                  (a0 < f[F_TFAR * N + i]);
    }
    for (unsigned i = 0; i < N; i++)
        if (take[i]) {
            f[F_TFAR * N + i] = t0[i];
            f[F_U * N + i] = t1[i];
            f[F_V * N + i] = 0;
            u[F_PRIM * N + i] = args->primID;
            u[F_GEOM * N + i] = args->geomID;
        }
}

NB_VECTOR_CLONES static void box_intersect(const struct RTCIntersectFunctionNArguments *args)
{
    const nb_rayq *q = args->geometryUserPtr;
    const float *lo = q->fmin[args->primID], *hi = q->fmax[args->primID];
    assert(args->N <= 16); /* Embree's widest packet */
    if (args->N == 16)     /* rtcIntersect16's packets: every call here (counted) */
        box_lanes(args, 16, lo, hi);
    else
        box_lanes(args, args->N, lo, hi);
}

nb_status nb_rayq_create(nb_rayq **out, nb_err *err)
{
    *out = NULL;
    nb_rayq *q = nb_calloc(1, sizeof *q);
    if (!q)
        return nb_fail(err, NB_ERR_NOMEM, "out of memory for the ray queries");
    /* One box needs no build threads: keep Embree's pool out of the way. */
    q->device = rtcNewDevice("threads=1,set_affinity=0");
    if (!q->device) {
        nb_free(q);
        return nb_fail(err, NB_ERR_UNSUPPORTED, "Embree: cannot create a device (error %d)",
                       (int)rtcGetDeviceError(NULL));
    }
    rtcSetDeviceErrorFunction(q->device, on_error, q);
    *out = q;
    return NB_OK;
}

void nb_rayq_destroy(nb_rayq *q)
{
    if (!q)
        return;
    if (q->scene)
        rtcReleaseScene(q->scene);
    rtcReleaseDevice(q->device);
    nb_free(q);
}

nb_status nb_rayq_set_boxes(nb_rayq *q, int n, const double (*bmin)[3], const double (*bmax)[3],
                            nb_err *err)
{
    if (n < 1 || n > MAX_BOXES)
        return nb_fail(err, NB_ERR_ARG, "1..%d boxes (got %d)", MAX_BOXES, n);
    if (q->scene)
        rtcReleaseScene(q->scene);
    q->scene = NULL;
    q->error[0] = '\0';
    memcpy(q->bmin, bmin, n * sizeof *bmin);
    memcpy(q->bmax, bmax, n * sizeof *bmax);
    double far = 0;
    for (int b = 0; b < n; b++)
        for (int a = 0; a < 3; a++)
            far = fmax(far, fmax(fabs(bmin[b][a]), fabs(bmax[b][a])));
    q->scale = 1;
    while (far * q->scale > EMBREE_RANGE) /* at most ~900 halvings: far is finite */
        q->scale *= 0.5;
    for (int b = 0; b < n; b++)
        for (int a = 0; a < 3; a++) {
            q->fmin[b][a] = (float)(bmin[b][a] * q->scale);
            q->fmax[b][a] = (float)(bmax[b][a] * q->scale);
        }
    q->nboxes = n;
    RTCScene scene = rtcNewScene(q->device);
    RTCGeometry g = rtcNewGeometry(q->device, RTC_GEOMETRY_TYPE_USER);
    if (!scene || !g) {
        if (g)
            rtcReleaseGeometry(g);
        if (scene)
            rtcReleaseScene(scene);
        return nb_fail(err, NB_ERR_NOMEM, "Embree: %s", q->error[0] ? q->error : "out of memory");
    }
    rtcSetGeometryUserPrimitiveCount(g, (unsigned)n);
    rtcSetGeometryUserData(g, q);
    rtcSetGeometryBoundsFunction(g, box_bounds, NULL);
    rtcSetGeometryIntersectFunction(g, box_intersect);
    rtcCommitGeometry(g);
    rtcAttachGeometry(scene, g);
    rtcReleaseGeometry(g);
    rtcSetSceneFlags(scene, RTC_SCENE_FLAG_ROBUST);
    rtcCommitScene(scene);
    if (q->error[0]) {
        rtcReleaseScene(scene);
        return nb_fail(err, NB_ERR_UNSUPPORTED, "%s", q->error);
    }
    q->scene = scene;
    return NB_OK;
}

NB_VECTOR_CLONES void nb_rayq_intervals16(const nb_rayq *q, const double o[3], int n,
                                          const double (*d)[3], double *tmin, double *tmax,
                                          uint8_t *hit)
{
    assert(n >= 1 && n <= 16);
    _Alignas(64) struct RTCRayHit16 rh;
    _Alignas(64) int valid[16];
    const double sc = q->scale;
    const float ox = (float)(o[0] * sc), oy = (float)(o[1] * sc), oz = (float)(o[2] * sc);
    for (int i = 0; i < 16; i++) { /* loops the compiler vectorises */
        valid[i] = i < n ? -1 : 0;
        rh.ray.org_x[i] = ox, rh.ray.org_y[i] = oy, rh.ray.org_z[i] = oz;
        rh.ray.tnear[i] = 0.0f;
        rh.ray.tfar[i] = INFINITY;
        rh.ray.time[i] = 0.0f;
        rh.ray.mask[i] = ~0u;
        rh.ray.id[i] = (unsigned)i;
        rh.ray.flags[i] = 0;
        rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
    for (int i = 0; i < 16; i++) {
        const int k = i < n ? i : 0;
        rh.ray.dir_x[i] = (float)(d[k][0] * sc), rh.ray.dir_y[i] = (float)(d[k][1] * sc);
        rh.ray.dir_z[i] = (float)(d[k][2] * sc);
    }
    struct RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
    rtcIntersect16(valid, q->scene, &ctx, &rh);
    for (int i = 0; i < 16; i++) { /* all 16 (the lanes past n: misses), which vectorises */
        const int h = rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
        hit[i] = (uint8_t)h;
        tmin[i] = h ? rh.ray.tfar[i] : 0.0;
        tmax[i] = h ? rh.hit.u[i] : 0.0;
    }
}
