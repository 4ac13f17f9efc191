/* scene.c: docs/spec.md's scene conventions: defaults, the camera's ray through
 * a pixel, the light direction, and the checks of a scene's values.
 * Pure functions of their arguments; callable from any thread.
 */
#include <math.h>
#include <string.h>

#include "internal.h"

void nb_scene_defaults(nb_scene *s, int mode)
{
    memset(s, 0, sizeof *s);
    s->mode = mode;
    s->width = 640;
    s->height = 480;
    s->steps = 64;
    s->light_steps = 16;
    double sa = nb_stage_scatters(mode) ? 0.0 : 1.0;
    for (int c = 0; c < 3; c++) {
        s->absorption[c] = sa;
        s->scattering[c] = 4.0;
        s->light_color[c] = 16.0;
    }
    if (nb_stage_chromatic(mode)) {
        s->scattering[0] = 2.0;
        s->scattering[2] = 8.0;
    }
    const double B[3] = { 0.6, 0.8, 1.0 };
    for (int c = 0; c < 3; c++) {
        s->background[c] = B[c];
        s->ambient[c] = 4.0 * B[c];
    }
    nb_light_dir_at(0.0, s->light_dir);
    s->shadow_lod = 0.0;
    s->light = NB_LIGHT_MARCH;
    s->composite = NB_COMPOSITE_COURSE;
    s->distance = 2.5;
    s->pitch = NB_PI / 12;
    s->yaw = NB_PI / 2;
    s->fov = NB_PI / 2;
    s->spp = 1;
}

int nb_unit(const double v[3], double out[3])
{
    /* scaled by the largest component first: 1e-300,0,0 is a direction
     * although its squared length underflows */
    double m = fmax(fabs(v[0]), fmax(fabs(v[1]), fabs(v[2])));
    if (!(m > 0) || !isfinite(m))
        return 0;
    double u[3] = { v[0] / m, v[1] / m, v[2] / m };
    double n = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
    for (int c = 0; c < 3; c++)
        out[c] = u[c] / n;
    return 1;
}

void nb_light_dir_at(double t, double dir[3])
{
    double x = cos(t), z = sin(t), n = sqrt(x * x + 1.0 + z * z);
    dir[0] = x / n;
    dir[1] = 1.0 / n;
    dir[2] = z / n;
}

/* view = T(0, 0, -distance) . Rx(pitch) . Ry(yaw) . T(-target), so world =
 * target + Ry^T Rx^T view: m is that product, eye its image of the
 * view-space origin.  The view
 * direction through pixel (px, py) is (x_ndc th W/H, y_ndc th, -1), affine
 * in px and py; so is its world image: base + (px + 1/2) ax + (py + 1/2) ay. */
void nb_camera_setup(const nb_scene *s, nb_camera *cam)
{
    double cp = cos(s->pitch), sp = sin(s->pitch), cy = cos(s->yaw), sy = sin(s->yaw);
    const double m[3][3] = { { cy, sy * sp, -sy * cp }, { 0, cp, sp }, { sy, -cy * sp, cy * cp } };
    double th = tan(s->fov / 2), W = s->width, H = s->height;
    /* x_ndc = 2 (px + 1/2) / W - 1, y_ndc = 1 - 2 (py + 1/2) / H */
    const double vbase[3] = { -th * W / H, th, -1 }, vx = 2 * th / H, vy = -2 * th / H;
    for (int a = 0; a < 3; a++) {
        cam->eye[a] = s->target[a] + m[a][2] * s->distance;
        cam->base[a] = m[a][0] * vbase[0] + m[a][1] * vbase[1] + m[a][2] * vbase[2];
        cam->ax[a] = m[a][0] * vx;
        cam->ay[a] = m[a][1] * vy;
    }
}

/* The unit direction through (u, v) on the image plane. */
static inline void camera_dir(const nb_camera *cam, double u, double v, double d[3])
{
    double n2 = 0;
    for (int a = 0; a < 3; a++) {
        d[a] = cam->base[a] + u * cam->ax[a] + v * cam->ay[a];
        n2 += d[a] * d[a];
    }
    double inv = 1.0 / sqrt(n2);
    for (int a = 0; a < 3; a++)
        d[a] *= inv;
}

void nb_camera_ray_at(const nb_camera *cam, double px, double py, double o[3], double d[3])
{
    for (int a = 0; a < 3; a++)
        o[a] = cam->eye[a];
    camera_dir(cam, px + 0.5, py + 0.5, d);
}

NB_VECTOR_CLONES void nb_camera_span(const nb_camera *cam, int x, int y, double (*d)[3])
{
    for (int i = 0; i < NB_SPAN_MAX; i++) /* a lane per pixel: a loop that vectorises */
        camera_dir(cam, (double)(x + i) + 0.5, y + 0.5, d[i]);
}

void nb_camera_ray(const nb_scene *s, double px, double py, double o[3], double d[3])
{
    nb_camera cam;
    nb_camera_setup(s, &cam);
    nb_camera_ray_at(&cam, px, py, o, d);
}

int nb_ray_box(const double o[3], const double d[3], const double bmin[3], const double bmax[3],
               double *tmin, double *tmax)
{
    return nb_slab_ref(o, d, bmin, bmax, tmin, tmax);
}

static int finite_in(double v, double lo, double hi) { return isfinite(v) && v >= lo && v <= hi; }

static nb_status check3(const double v[3], double lo, double hi, const char *what, nb_err *err)
{
    for (int c = 0; c < 3; c++)
        if (!finite_in(v[c], lo, hi))
            return nb_fail(err, NB_ERR_ARG, "%s must be finite, from %g to %g (got %g)", what, lo,
                           hi, v[c]);
    return NB_OK;
}

static int grey(const double v[3]) { return v[0] == v[1] && v[1] == v[2]; }

nb_status nb_scene_validate(const nb_scene *s, nb_err *err)
{
    nb_status st;
    if (s->mode < NB_MODE_MIN || s->mode > NB_MODE_MAX)
        return nb_fail(err, NB_ERR_ARG, "mode must be %d..%d (got %d)", NB_MODE_MIN, NB_MODE_MAX,
                       s->mode);
    if (s->width < 1 || s->width > NB_SIZE_MAX || s->height < 1 || s->height > NB_SIZE_MAX)
        return nb_fail(err, NB_ERR_ARG, "width and height must be 1..%d (got %d x %d)", NB_SIZE_MAX,
                       s->width, s->height);
    if (s->steps < 1 || s->steps > NB_STEPS_MAX || s->light_steps < 1 ||
        s->light_steps > NB_STEPS_MAX)
        return nb_fail(err, NB_ERR_ARG, "steps and light steps must be 1..%d (got %d, %d)",
                       NB_STEPS_MAX, s->steps, s->light_steps);
    if ((st = check3(s->absorption, 0, NB_SIGMA_MAX, "absorption", err)) ||
        (st = check3(s->scattering, 0, NB_SIGMA_MAX, "scattering", err)) ||
        (st = check3(s->light_color, 0, NB_VALUE_MAX, "light colour", err)) ||
        (st = check3(s->ambient, 0, NB_VALUE_MAX, "ambient", err)) ||
        (st = check3(s->background, 0, NB_VALUE_MAX, "background", err)) ||
        (st = check3(s->light_dir, -NB_VALUE_MAX, NB_VALUE_MAX, "light direction", err)))
        return st;
    double unit[3];
    if (!nb_unit(s->light_dir, unit))
        return nb_fail(err, NB_ERR_ARG, "the light direction must not be zero");
    if (!nb_stage_chromatic(s->mode) && (!grey(s->absorption) || !grey(s->scattering)))
        return nb_fail(err, NB_ERR_ARG, "per-channel absorption or scattering needs mode 7");
    if (!finite_in(s->shadow_lod, 0, NB_LOD_MAX))
        return nb_fail(err, NB_ERR_ARG, "shadow LOD must be 0..%d (got %g)", NB_LOD_MAX,
                       s->shadow_lod);
    if (s->ambient_occlusion != NB_AO_OFF && s->ambient_occlusion != NB_AO_GRID &&
        s->ambient_occlusion != NB_AO_COMPUTE)
        return nb_fail(err, NB_ERR_ARG, "unknown ambient occlusion %d", (int)s->ambient_occlusion);
    if (s->ambient_occlusion == NB_AO_GRID && s->ao_volume) {
        nb_volume_info ai;
        nb_volume_get_info(s->ao_volume, &ai);
        if (!(ai.vmax <= 1))
            return nb_fail(err, NB_ERR_ARG,
                           "%s: an occlusion grid holds fractions, 0..1; this one holds values "
                           "up to %g (refused, not clamped: it is likely not an occlusion)",
                           ai.name, ai.vmax);
    }
    if (!finite_in(s->min_transmittance, 0, 1))
        return nb_fail(err, NB_ERR_ARG, "min transmittance must be 0..1 (got %g)",
                       s->min_transmittance);
    if (s->light != NB_LIGHT_MARCH && s->light != NB_LIGHT_VOLUME && s->light != NB_LIGHT_DEEP)
        return nb_fail(err, NB_ERR_ARG, "unknown light path %d", (int)s->light);
    if (s->composite != NB_COMPOSITE_COURSE && s->composite != NB_COMPOSITE_PHYSICAL)
        return nb_fail(err, NB_ERR_ARG, "unknown compositing rule %d", (int)s->composite);
    if ((st = check3(s->target, -NB_BOX_MAX, NB_BOX_MAX, "the camera's target (--look-at)", err)))
        return st;
    if (!finite_in(s->distance, 0, NB_DISTANCE_MAX))
        return nb_fail(err, NB_ERR_ARG, "distance must be finite, 0..%g (got %g)", NB_DISTANCE_MAX,
                       s->distance);
    if (!finite_in(s->pitch, -NB_ANGLE_MAX, NB_ANGLE_MAX) ||
        !finite_in(s->yaw, -NB_ANGLE_MAX, NB_ANGLE_MAX))
        return nb_fail(err, NB_ERR_ARG, "pitch and yaw must be finite (got %g, %g)", s->pitch,
                       s->yaw);
    if (s->spp < 1 || s->spp > NB_SPP_MAX)
        return nb_fail(err, NB_ERR_ARG, "passes per pixel must be 1..%d (got %d)", NB_SPP_MAX,
                       s->spp);
    if (!(s->fov > 0 && s->fov < NB_PI))
        return nb_fail(err, NB_ERR_ARG, "field of view must be between 0 and 180 degrees");
    return NB_OK;
}

static int same3(const double a[3], const double b[3])
{
    return a[0] == b[0] && a[1] == b[1] && a[2] == b[2];
}

int nb_scene_equal(const nb_scene *a, const nb_scene *b)
{
    return a->volume == b->volume && a->mode == b->mode && a->width == b->width &&
           a->height == b->height && a->steps == b->steps && a->light_steps == b->light_steps &&
           same3(a->absorption, b->absorption) && same3(a->scattering, b->scattering) &&
           same3(a->light_color, b->light_color) && same3(a->ambient, b->ambient) &&
           same3(a->background, b->background) && same3(a->light_dir, b->light_dir) &&
           a->shadow_lod == b->shadow_lod && a->composite == b->composite &&
           same3(a->target, b->target) && a->distance == b->distance && a->pitch == b->pitch &&
           a->yaw == b->yaw && a->fov == b->fov && a->spp == b->spp && a->light == b->light &&
           a->min_transmittance == b->min_transmittance &&
           a->ambient_occlusion == b->ambient_occlusion && a->ao_volume == b->ao_volume;
}

static const char *const light_names[NB_LIGHT_PATHS] = { "march", "volume", "deep" };

const char *nb_light_path_name(nb_light_path p)
{
    return (unsigned)p < NB_LIGHT_PATHS ? light_names[p] : "?";
}

nb_status nb_light_path_of(const char *name, nb_light_path *out)
{
    for (int k = 0; k < NB_LIGHT_PATHS; k++)
        if (!strcmp(name, light_names[k])) {
            *out = (nb_light_path)k;
            return NB_OK;
        }
    return NB_ERR_ARG;
}
