/* framing.c: a loaded volume framed for the command line's scenes
 * (nb_cli_frame): the library's nb_volume_framing applied to the camera's
 * defaults and the densities, and said.  No state beyond the nb_cli.
 */
#include <stdio.h>

#include "cli.h"

int nb_cli_frame(nb_cli *c, nb_volume *vol)
{
    nb_volume_framing(vol, &c->framing);
    const nb_framing *f = &c->framing;
    const int scaled = !(c->open.density_scale > 0) && f->density != 1;
    nb_err err;
    if (scaled && nb_volume_scale_densities(vol, f->density, &err) != NB_OK) {
        nb_cli_say(&c->voice, "%s\n", err.msg);
        return 1;
    }
    c->framed = 1;
    nb_scene s; /* frame 0's, framed */
    nb_cli_scene_at(c, 0, &s);
    c->scene = s;
    if (c->quiet || (!scaled && f->scale == 1 && !f->target[0] && !f->target[1] && !f->target[2]))
        return 0;
    char dens[160] = "", why[96] = "";
    if (f->own_units)
        snprintf(why, sizeof why, " (99.9%% of them were under %g: brought to 1)", f->dense);
    if (scaled)
        snprintf(dens, sizeof dens, ", densities times %g%s", f->density, why);
    nb_cli_say(&c->voice,
               "framed on the volume's box, %g times the practice's: the camera orbits "
               "(%g, %g, %g) at distance %g%s (--look-at, --distance and --density-scale "
               "set them)\n",
               f->scale, f->target[0], f->target[1], f->target[2], f->distance, dens);
    return 0;
}
