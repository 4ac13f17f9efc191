/* kscene.c: the kernels' derived scene fields (kernel.h's f-prefixed and
 * light_ fields), filled whenever the renderer's scene changes
 * (nb_kscene_prepare) and by the bakes for their own scenes; any thread,
 * on a scene nobody else is reading. */
#include <math.h>

#include "kernel.h"

void nb_kscene_lod(nb_kscene *ks, double lod)
{
    ks->shadow_lod = lod;
    int top = ks->nlevels - 1;
    if (!(lod > 0)) {
        ks->lod_mode = 0, ks->lod_k0 = 0, ks->lod_w = 0;
    } else if (lod >= top) {
        ks->lod_mode = top == 0 ? 0 : 1, ks->lod_k0 = top, ks->lod_w = 0;
    } else {
        int k = (int)lod;
        ks->lod_k0 = k;
        ks->lod_w = (float)(lod - k);
        ks->lod_mode = ks->lod_w == 0 ? 1 : 2;
    }
}

void nb_klevel_prepare(nb_klevel *l)
{
    for (int a = 0; a < 3; a++) {
        l->fscale[a] = (float)l->scale[a];
        l->foffset[a] = (float)l->offset[a];
        l->fnmax[a] = (float)(l->n[a] - 1);
        l->imax[a] = l->n[a] > 1 ? l->n[a] - 2 : 0;
    }
    l->fvscale = (float)l->vscale;
    const int32_t e = l->brick ? (1 << l->oshift) + 1 : 0;
    l->sx = l->n[0] > 1;
    l->sy = l->n[1] > 1 ? (l->brick ? e : l->n[0]) : 0;
    l->sz = l->n[2] > 1 ? (l->brick ? e * e : l->n[0] * l->n[1]) : 0;
}

void nb_kscene_jensen(nb_kscene *ks, double gain)
{
    ks->light_jensen = gain;
    /* the halves of an odd M differ in length: no correction there */
    ks->flight_jensen = ks->light_steps % 2 ? 0.0f : (float)(gain / 8);
}

void nb_kscene_prepare(nb_kscene *ks)
{
    for (int i = 0; i < ks->nlevels; i++) {
        nb_klevel *l = &ks->level[i];
        nb_klevel_prepare(l);
        for (int a = 0; a < 3; a++) {
            /* A coordinate x = p scale + offset, p = o + t d, carries a few
             * float roundings of p scale, offset and x: 2^-20 of their sizes
             * (8 ulps) bounds them, with a sixty-fourth of a texel on top. */
            double big = fmax(fabs(ks->bmin[a]), fabs(ks->bmax[a])) * fabs(l->scale[a]) +
                         fabs(l->offset[a]) + l->n[a];
            l->fmargin[a] = (float)(1.0 / 64 + big * 0x1p-20);
        }
    }
    nb_kscene_lod(ks, ks->shadow_lod);
    const double inv4pi = 1.0 / (4.0 * NB_PI);
    for (int c = 0; c < 3; c++) {
        double L = ks->light_dir[c];
        ks->flight[c] = (float)L;
        ks->light_inv[c] = L != 0 ? (float)(1.0 / L) : 0.0f;
        ks->light_face[c] = (float)(L > 0 ? ks->bmax[c] : ks->bmin[c]);
        ks->fsigma_t[c] = (float)ks->sigma_t[c];
        ks->fsigma_s4pi[c] = (float)(ks->sigma_s[c] * inv4pi);
        ks->flight_color[c] = (float)ks->light_color[c];
        ks->fambient[c] = (float)ks->ambient[c];
        ks->fbackground[c] = (float)ks->background[c];
    }
    ks->fsigma_a = (float)ks->sigma_a[0];
    for (int k = 0; k < 3; k++)
        for (int a = 0; a < 4; a++)
            ks->flight_xf[k][a] = (float)ks->light_xf[k][a];
    nb_kscene_jensen(ks, ks->light_jensen);
    ks->stops = ks->min_transmittance > 0;
    ks->stop_tau = ks->stops ? -log(ks->min_transmittance) : INFINITY;
    ks->fstop_tau = (float)ks->stop_tau;
}
