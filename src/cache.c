/* cache.c: the renderer's cache: keys, entries that own their buffers, and
 * what each entry is keyed on.
 *
 * THE CACHE: what outlives a frame, and what invalidates it
 * Each entry is made from some of the scene's inputs and kept with their
 * key; a frame whose key differs rebuilds the entry, one whose key is the
 * same reuses it.  Nothing else invalidates an entry.
 *
 *   entry    key                                   holds
 *   boxes    the volume (its serial number)        Embree's scene of the box
 *   kscene   the volume, and every scene field     the kernels' scene: mip
 *            but the camera, the size and spp      levels, medium, light
 *   accum    every scene field but spp             the sum of the passes so
 *                                                  far (nb_render_extras
 *                                                  .accumulate), their count
 *   ao       the volume and sigma_t of channel 0   computed ambient occlusion
 *            (--ambient-occlusion compute)         at level 0's texel centres
 *   light    the light path, the volume, the       the light volume (its
 *            light direction, the shadow level     depths at level 0's texel
 *            and, for --light volume, M (not the   centres) or the deep
 *            medium: depths are in units of        shadow map
 *            sigma_t; not the camera)
 *
 * The occupancy map is the volume's own (volume.c), made at load.
 * Keys use the volume's serial number, not its address, so a volume freed
 * and another made at the same address is a miss.
 */
#include <string.h>

#include "cache.h"
#include "internal.h"

void nb_key_add(nb_key *k, const double *v, int n)
{
    for (int i = 0; i < n; i++) {
        if (k->n >= NB_KEY_MAX) { /* too long to hold: it will match nothing */
            k->n = NB_KEY_MAX + 1;
            return;
        }
        k->v[k->n++] = v[i];
    }
}

int nb_cached_stale(nb_cached *c, const nb_key *k)
{
    if (c->valid && k->n <= NB_KEY_MAX && c->key.n == k->n &&
        !memcmp(c->key.v, k->v, (size_t)k->n * sizeof *k->v))
        return 0;
    c->key = *k;
    c->valid = 1;
    c->builds++;
    return 1;
}

void nb_cached_drop(nb_cached *c) { c->valid = 0; }

void *nb_entry_room(nb_entry *e, size_t need, size_t want)
{
    if (e->buf && need <= e->cap)
        return e->buf;
    nb_entry_free(e);
    if (want > need && (e->buf = nb_malloc_large(want)))
        e->cap = want;
    else if ((e->buf = nb_malloc_large(need)))
        e->cap = need;
    else
        nb_cached_drop(&e->c);
    return e->buf;
}

void nb_entry_free(nb_entry *e)
{
    nb_free(e->buf);
    e->buf = NULL;
    e->cap = 0;
}

void nb_key_volume(nb_key *k, const nb_scene *s)
{
    double serial = (double)nb_volume_serial(s->volume);
    nb_key_add(k, &serial, 1);
}

/* Every field the kernels' scene is made from (nb_kscene_setup), the light
 * path and the occlusion (attached to it each frame), and whether passes
 * are averaged. */
void nb_key_kscene(nb_key *k, const nb_scene *s, int passes)
{
    nb_key_volume(k, s);
    const double ints[5] = { s->mode, s->steps, s->light_steps, s->composite, passes };
    nb_key_add(k, ints, 5);
    nb_key_add(k, &s->min_transmittance, 1);
    const double paths[3] = { s->light, s->ambient_occlusion,
                              s->ao_volume ? (double)nb_volume_serial(s->ao_volume) : 0 };
    nb_key_add(k, paths, 3);
    nb_key_add(k, s->absorption, 3);
    nb_key_add(k, s->scattering, 3);
    nb_key_add(k, s->light_color, 3);
    nb_key_add(k, s->ambient, 3);
    nb_key_add(k, s->background, 3);
    nb_key_add(k, s->light_dir, 3);
    nb_key_add(k, &s->shadow_lod, 1);
}

/* Every field of the scene but spp: what an accumulated pass depends on. */
void nb_key_accum(nb_key *k, const nb_scene *s)
{
    nb_key_kscene(k, s, 1);
    const double cam[6] = { s->width, s->height, s->distance, s->pitch, s->yaw, s->fov };
    nb_key_add(k, cam, 6);
}

/* The light volume's inputs: the path, the volume, the light, the shadow
 * level, and M for `volume` (a deep map does not depend on it). */
void nb_key_light(nb_key *k, const nb_scene *s)
{
    nb_key_volume(k, s);
    /* (a deep map's texel follows N: bake.c's deep_layout) */
    const double path[2] = { s->light, s->light == NB_LIGHT_VOLUME ? s->light_steps
                                       : s->light == NB_LIGHT_DEEP ? s->steps
                                                                   : 0 };
    nb_key_add(k, path, 2);
    nb_key_add(k, s->light_dir, 3);
    nb_key_add(k, &s->shadow_lod, 1);
}

/* Computed occlusion: the volume and sigma_t of channel 0. */
void nb_key_ao(nb_key *k, const nb_scene *s)
{
    nb_key_volume(k, s);
    const double sigma = s->absorption[0] + s->scattering[0];
    nb_key_add(k, &sigma, 1);
}
