/* nimbus.h: the library's public interface.
 *
 * What an image means is defined by docs/spec.md, stage by stage; this header
 * is the way in for the command line (cli/, app/), the viewer, the tests,
 * perf/ and mpi/.
 * Volumes are loaded once and are read-only afterwards; a renderer owns a
 * worker pool and renders one frame at a time.  Every function may be called
 * from any thread, but one renderer renders one frame at a time.
 */
#ifndef NIMBUS_H
#define NIMBUS_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ---- limits -------------------------------------------------------------- */

/* What every entry point accepts: nb_scene_validate, the volume readers,
 * nb_renderer_create, the command line and the viewer check against these,
 * and docs/spec.md quotes them.  Beyond them a frame takes hours, or values
 * leave float range for no visible change. */
enum {
    /* clang-format off */
    NB_MODE_MIN = 1, NB_MODE_MAX = 7,   /* docs/spec.md's stages                  */
    NB_SIZE_MAX = 16384,                /* image width and height, pixels         */
    NB_STEPS_MAX = 1000000,             /* N and M                                */
    NB_LOD_MAX = 24,                    /* shadow level of detail                 */
    NB_THREADS_MAX = 256,
    NB_SPP_MAX = 65536,                 /* passes per pixel                       */
    NB_TILE_MAX = 4096, NB_TILE_DEFAULT = 32, /* tile edge, pixels                */
    NB_GRID_SIDE_MAX = 65536            /* texels along one axis                  */
};
#define NB_GRID_TEXELS_MAX (1LL << 31) /* texels in a grid: indices fit 32 bits  */
#define NB_DOWNSAMPLE_MAX  64         /* --downsample K: K at most            */
#define NB_SIGMA_MAX 1e9               /* absorption and scattering, per unit     */
#define NB_DENSITY_MAX 1e20            /* float texels above it are read as it:
                                          sigma rho stays finite in float, and
                                          a medium that dense is opaque within
                                          1e-20 of a unit at any sigma >= 1e-9 */
#define NB_VALUE_MAX 1e30              /* light colour, ambient, background, and
                                          each component of the light direction    */
#define NB_BOX_MAX 1e30               /* a volume's box within +-it on each axis:
                                         past it a step's rho dt saturates
                                         (docs/extremes.md) */
#define NB_DISTANCE_MAX 1e7            /* camera distance, world units            */
#define NB_ANGLE_MAX 1e6               /* |pitch| and |yaw|, radians              */
/* clang-format on */

/* ---- status ----------------------------------------------------------- */

typedef enum nb_status {
    NB_OK = 0,
    NB_ERR_ARG,         /* a value out of its range, or an unknown name     */
    NB_ERR_IO,          /* a file could not be opened, read or written       */
    NB_ERR_FORMAT,      /* a file's contents contradict its header           */
    NB_ERR_NOT_FOUND,   /* a named file is nowhere on the search path        */
    NB_ERR_UNSUPPORTED, /* a valid request nimbus does not implement         */
    NB_ERR_NOMEM,       /* an allocation failed                              */
    NB_CANCELLED        /* nb_renderer_cancel stopped the frame              */
} nb_status;

/* Detail for a failed call: one line, names the file and the fault; room
 * for two paths of PATH_MAX and the reason. */
typedef struct nb_err {
    char msg[10240];
} nb_err;

const char *nb_status_string(nb_status s);

/* nimbus's version ("0.1"), and the libraries it was built with, as text. */
const char *nb_version(void);
const char *nb_built_with(void);

/* Milliseconds on a monotonic clock from an arbitrary origin: the one clock
 * of the library, the command line, the viewer and perf/. */
double nb_clock_ms(void);

/* ---- volumes (src/volume.c; readers src/readers.c, src/nrrd.c, src/vdb.c,
 * src/procedural.c) ---- */

typedef struct nb_volume nb_volume;

typedef enum nb_voxel_type { NB_U8 = 1, NB_F32 = 2 } nb_voxel_type;

typedef struct nb_volume_info {
    int nx, ny, nz;     /* level-0 texels, x fastest                     */
    nb_voxel_type type; /* U8: density = texel / 255; F32: density as is */
    double bbox_min[3]; /* world units                                   */
    double bbox_max[3];
    int levels;             /* mip levels, level 0 included                  */
    int brick;              /* occupancy bricks: brick^3 lower corners       */
    long long bricks;       /* level 0's bricks, and those where every fetch */
    long long empty_bricks; /* reads zeros (skipped: the occupancy map)      */
    double vmin, vmax;      /* level 0's densities                           */
    double bytes;           /* what nimbus needs for it, at most, whatever
                               the light path (footprint.h: its mips, a
                               light volume or a deep map, the texel pack
                               if 8-bit)                                     */
    double stored;          /* 0: level 0 dense; else kept as bricks of the
                               occupancy map: the texels stored (with the
                               bricks' faces; nb_volume_request.bricks)     */
    char name[160];         /* for messages: the file's name                 */
    long long negatives;    /* a VDB's texels below 0, read as 0 (simulations
                               leave small ones), and the lowest of them      */
    double lowest;
} nb_volume_info;

/* Loads a detached NRRD header (.nhdr) and its raw data file.  The data file
 * is looked for beside the header, then in each directory of the
 * environment variable NIMBUS_DATA_PATH (':'-separated), then in
 * ${XDG_DATA_HOME:-~/.local/share}/nimbus/volumes (scripts/get-data's
 * default), then in the practice's data directory that the build was
 * configured with. */
nb_status nb_nrrd_load(const char *nhdr_path, nb_volume **out, nb_err *err);

/* Opens a volume file, the reader chosen by the file's first bytes (NRRD's
 * "NRRD000n", OpenVDB's magic number); a file no reader takes is
 * NB_ERR_UNSUPPORTED.  Another format is one more reader in readers.c's
 * table. */
nb_status nb_volume_open(const char *path, nb_volume **out, nb_err *err);

/* What opening a volume may ask for beyond its file (zeros: defaults). */
typedef struct nb_volume_request {
    const char *grid;     /* a VDB file's grid: NULL "density", else its
                             only float grid                               */
    double density_scale; /* the densities times this, any format (0: 1)   */
    int downsample;       /* K >= 2: the grid as the mean of K^3 voxels    */
    double max_bytes;     /* refuse a VDB grid that would need more (0:
                             half the machine's memory), saying how much
                             and the downsample that fits                  */
    int refuse_negative;  /* a VDB's values below 0: refused, not read as
                             0 (nb_volume_info.negatives)                  */
    int level_set_fog;    /* a VDB level set read as a fog volume (OpenVDB's
                             sdfToFogVolume), not refused                  */
    int list_grids;       /* a VDB's grids listed (nb_volume_grids)        */
    int bricks;           /* level 0 kept as its occupied bricks of the
                             occupancy map (16^3 texels, each with its upper
                             faces), not dense: the same texels and images */
    unsigned light_paths; /* 1 << NB_LIGHT_*: the light paths it will be
                             rendered with, for max_bytes's estimate
                             (computed occlusion counts as NB_LIGHT_VOLUME);
                             0: any                                       */
    double light_dir[3];  /* toward the light, for a deep map's size; 0: any
                             direction (the most)                         */
} nb_volume_request;

/* nb_volume_open with a request: the reader by the file's first bytes
 * (NRRD's "NRRD000n", OpenVDB's magic number).  A VDB file's grid is
 * densified over its active bounding box; its transform must be a scale
 * and a translation (rotated or sheared grids are refused).  For a NRRD,
 * a grid is refused; its downsample and scale are
 * nb_volume_finish_request's. */
nb_status nb_volume_open_ex(const char *path, const nb_volume_request *rq, nb_volume **out,
                            nb_err *err);

/* Level 0 as a float grid of ceil(n / k) texels a side over the same box,
 * each the mean of the texels under it (a box filter: src/downsample.h):
 * what --downsample gives a NRRD or the procedural cloud (a VDB is
 * downsampled as it is read, by the same rule). */
nb_status nb_volume_downsample(const nb_volume *v, int k, nb_volume **out, nb_err *err);

/* Writes level 0 as a file, its format by the extension: .nhdr a detached
 * NRRD header and NAME.raw beside it (type NB_U8 or NB_F32: floats
 * clamped to [0, 1] and rounded for 8 bits; 8-bit texels as t / 255 for
 * floats), .vdb an OpenVDB float grid named density (zeros are its
 * background).  Whole or not at all, as every output. */
nb_status nb_volume_save(const nb_volume *v, const char *path, nb_voxel_type type, nb_err *err);

/* nb_nrrd_load of a header held in memory (the fuzzers' and tests' entry point).
 * header_dir is where a relative data file is looked for first. */
nb_status nb_nrrd_load_mem(const char *text, size_t len, const char *header_dir, const char *name,
                           nb_volume **out, nb_err *err);

/* Builds a volume from texels in memory (copied): data is nx*ny*nz values of
 * the given type, x fastest. */
nb_status nb_volume_create(int nx, int ny, int nz, nb_voxel_type type, const void *data,
                           const double bbox_min[3], const double bbox_max[3], const char *name,
                           nb_volume **out, nb_err *err);

/* The built-in procedural cloud: deterministic, needs no data file. */
nb_status nb_volume_procedural(nb_volume **out, nb_err *err);
/* The same cloud at size x size/2 x size texels (size even, 2..2048) over
 * the same box: nb_volume_procedural is size 128.  ("procedural:SIZE" on
 * the command line.) */
nb_status nb_volume_procedural_sized(int size, nb_volume **out, nb_err *err);

void nb_volume_destroy(nb_volume *v); /* accepts NULL */
void nb_volume_get_info(const nb_volume *v, nb_volume_info *info);
/* A checksum of the volume: its size, box and level 0's texels (the same
 * volume in two processes gives the same; any changed texel, almost
 * surely another).  0 for NULL. */
uint64_t nb_volume_checksum(const nb_volume *v);

/* How a volume is framed by default: the practice's camera (distance 2.5
 * from the origin, densities per world unit) scaled to the box.  scale is
 * the least power of two k with the box's bounding-sphere radius at most
 * sqrt(6) k: the practice's boxes (radii 1.7 .. 2.45) have k = 1 and keep
 * their images exactly, and the camera is always outside the sphere
 * (distance / radius 1.02 .. 2.04).  The camera orbits the box's centre at
 * 2.5 k (at most NB_DISTANCE_MAX), and densities times 1 / k keep the
 * practice's optical depths across the box.  A centre within 1e-9 of the
 * box's size of 0 is 0.  A float grid whose dense is past 1/4 .. 4 (its
 * own units: 0..50 from a simulation, 0..0.01 a thin fog) is brought to
 * the practice's densities, at most 1: density has 1 / dense too. */
typedef struct nb_framing {
    double target[3], distance, scale;
    double dense;   /* a float grid's densest: the power of two that 99.9% of
                       its non-zero densities are under (1 for an 8-bit
                       grid, whose densities are at most 1)                */
    int own_units;  /* dense past 1/4 .. 4                                 */
    double density; /* the densities' default factor: 1 / scale, and
                       1 / dense in own units                              */
} nb_framing;
void nb_volume_framing(const nb_volume *v, nb_framing *f);

/* A volume read whole (a NRRD's, the procedural cloud) made what rq asks:
 * downsampled (rq->downsample), then its densities scaled
 * (rq->density_scale).  *v replaced; on failure destroyed and NULL.  A
 * VDB's reader does both as it reads. */
nb_status nb_volume_finish_request(nb_volume **v, const nb_volume_request *rq, nb_err *err);

/* A VDB's grids, a line each (name, type, class, voxel size, active
 * voxels, values, the memory nimbus would need), when opened with
 * list_grids; else NULL.  Owned by v. */
const char *nb_volume_grids(const nb_volume *v);

/* Every density of v times s (> 0; the densest at most NB_DENSITY_MAX
 * after): --density-scale for a volume of any format. */
nb_status nb_volume_scale_densities(nb_volume *v, double s, nb_err *err);

/* Density at world point p, sampled as docs/spec.md says (trilinear over texel
 * centres, clamp to edge) at mip level lod (fractional levels blend the two
 * nearest).  Double precision: the reference sampler. */
double nb_volume_sample(const nb_volume *v, double lod, const double p[3]);

/* Texel (i, j, k) of mip level `level`, as a density. */
double nb_volume_texel(const nb_volume *v, int level, int i, int j, int k);
void nb_volume_level_size(const nb_volume *v, int level, int size[3]);

/* ---- scene ------------------------------------------------------------- */

typedef enum nb_composite { NB_COMPOSITE_COURSE = 0, NB_COMPOSITE_PHYSICAL = 1 } nb_composite;

/* How stages 5-7 find the light's optical depth at a view sample
 * (docs/conventions.md, "Light paths"). */
typedef enum nb_light_path {
    NB_LIGHT_MARCH = 0,  /* M samples toward the light at every view sample:
                            docs/spec.md, exact                              */
    NB_LIGHT_VOLUME = 1, /* the same light rays from level 0's texel centres,
                            baked once into a grid and read trilinearly      */
    NB_LIGHT_DEEP = 2,   /* a deep shadow map: one ray per light-aligned
                            texel column, a sample a texel: the converged
                            light, at a cost that does not depend on M       */
} nb_light_path;
enum { NB_LIGHT_PATHS = 3 };
/* The light paths' names ("march", "volume", "deep"): the one table the
 * options, the overlay and perf/'s tables use.  _of: NB_ERR_ARG for a name
 * that is none of them. */
const char *nb_light_path_name(nb_light_path p);
nb_status nb_light_path_of(const char *name, nb_light_path *out);

/* Ambient occlusion (stages 6-7): the ambient light at a view sample times
 * an occlusion value in 0..1 (docs/conventions.md, "Ambient occlusion"). */
typedef enum nb_ao {
    NB_AO_OFF = 0,     /* the practice's stage 6: none                       */
    NB_AO_GRID = 1,    /* read from ao_volume (8-bit: texel / 255), over its
                          own box, trilinearly                               */
    NB_AO_COMPUTE = 2, /* computed by nimbus at level 0's texel centres: the
                          mean transmittance toward NB_AO_DIRECTIONS
                          directions, NB_AO_STEPS midpoint samples each, at
                          sigma_t of channel 0                              */
} nb_ao;
enum { NB_AO_DIRECTIONS = 32, NB_AO_STEPS = 16 };

typedef struct nb_scene {
    const nb_volume *volume;
    int mode;                   /* 1..7, docs/spec.md's stages                         */
    int width, height;          /* pixels                                         */
    int steps;                  /* N: view steps                                  */
    int light_steps;            /* M: light steps per view step                   */
    double absorption[3];       /* sigma_a per channel (grey: all three equal)    */
    double scattering[3];       /* sigma_s per channel                            */
    double light_color[3];      /* Lc                                             */
    double ambient[3];          /* La                                             */
    double background[3];       /* B                                              */
    double light_dir[3];        /* toward the light; normalised by the renderer   */
    double shadow_lod;          /* mip level of the shadow samples (0 = off)      */
    nb_light_path light;        /* stages 5-7: the light's path (default march)   */
    nb_ao ambient_occlusion;    /* stages 6-7 (default off)                      */
    const nb_volume *ao_volume; /* NB_AO_GRID's grid                          */
    double min_transmittance;   /* stages 4-7: a view ray stops once e^-tau is
                                   below it (0, the default: never); 0..1        */
    nb_composite composite;
    double target[3];            /* the point the camera orbits and looks at
                                    (default 0; nb_volume_framing's: the box's
                                    centre), within +-NB_BOX_MAX                */
    double distance, pitch, yaw; /* camera, world units and radians           */
    double fov;                  /* vertical field of view, radians                */
    int spp;                     /* passes averaged per pixel, 1..NB_SPP_MAX: 1 is
                                    the midpoints of docs/spec.md; K > 1 the first
                                    K passes of the progressive sequence, each
                                    sampling elsewhere in every view and light step
                                    (docs/conventions.md, "Passes")                */
} nb_scene;

/* What a stage (nb_scene.mode) models, docs/spec.md: 1-3 have closed forms,
 * 4-7 march N steps; 5-7 scatter light from the light (the light paths,
 * M); 6-7 add the ambient term (occlusion); 7 alone may differ per
 * channel. */
static inline int nb_stage_marches(int mode) { return mode >= 4; }
static inline int nb_stage_scatters(int mode) { return mode >= 5; }
static inline int nb_stage_ambient(int mode) { return mode >= 6; }
static inline int nb_stage_chromatic(int mode) { return mode == 7; }

#define NB_PI 3.14159265358979323846 /* (kernel.h has the same, for the kernels) */

/* Fills s with docs/spec.md's defaults for `mode` (coefficients depend on it). */
void nb_scene_defaults(nb_scene *s, int mode);

/* 1 when every field of a and b is equal (not memcmp: nb_scene has padding).
 * A field added to nb_scene must be added here. */
int nb_scene_equal(const nb_scene *a, const nb_scene *b);

/* L = normalize(cos t, 1, sin t). */
void nb_light_dir_at(double t, double dir[3]);

/* Checks every value (not the volume); the message names the first bad one. */
nb_status nb_scene_validate(const nb_scene *s, nb_err *err);

/* The camera ray through the centre of pixel (px, py), py = 0 the top row:
 * origin o and unit direction d in world space.  The one definition. */
void nb_camera_ray(const nb_scene *s, double px, double py, double o[3], double d[3]);

/* The slab test of docs/spec.md: [tmin, tmax] of the ray o + t d in the box,
 * tmin clamped to 0.  Returns 0 when the ray misses (tmin >= tmax). */
int nb_ray_box(const double o[3], const double d[3], const double bmin[3], const double bmax[3],
               double *tmin, double *tmax);

/* ---- rendering (src/renderer.c, src/frame.c) ---------------------------- */

typedef struct nb_renderer nb_renderer;

typedef struct nb_renderer_desc {
    int threads;        /* workers; 0 = render on the calling thread;
                           -1 = one per online core                       */
    int tile;           /* tile edge in pixels; 0 = the default           */
    const char *kernel; /* "auto", "scalar", "avx2", "avx512", "reference";
                           NULL = $NIMBUS_KERNEL, or else "auto"          */
    int slab_intervals; /* 1: camera rays' box intervals from the plain
                           slab test instead of Embree (for measuring);
                           the reference kernel always uses the slab     */
    int no_skip;        /* 1: do the work empty space needs none of:
                           fetch every sample, empty bricks too, trace
                           every pixel's ray, those off the box's
                           footprint on screen too, and bake a light
                           volume's every texel (for measuring; the
                           image is the same); 0: skip it unless
                           $NIMBUS_NO_SKIP is set                        */
} nb_renderer_desc;

/* What the last frame did (nb_renderer_stats). */
typedef struct nb_frame_stats {
    double ms;                /* the frame time: nb_render_ex from call to
                                 return, set-up and cache rebuilds included;
                                 what every nimbus program reports as ms    */
    uint64_t rays, hits;      /* camera rays traced (not those of pixels off
                                 the box's footprint on screen), and those
                                 that hit the box                            */
    uint64_t view_samples;    /* density samples along camera rays           */
    uint64_t light_samples;   /* density samples along light rays            */
    double light_ms;          /* of ms, building the light volume (0 when the
                                 one kept from an earlier frame served)      */
    double ao_ms;             /* of ms, computing ambient occlusion (0 when
                                 the kept one served)                        */
    uint64_t skipped_samples; /* of those, the ones not fetched: every texel
                                 they would read is 0 (empty bricks; off with
                                 $NIMBUS_NO_SKIP=1)                           */
    int passes;               /* passes averaged in the image: the scene's
                                 spp, or those accumulated so far           */
    int block;                /* nb_render_temporal: K, one pixel of each
                                 K x K block rendered fresh (1 when still);
                                 0 for the other frames                     */
    double reused;            /* nb_render_temporal: of the pixels on the
                                 box, the share whose history served        */
    double resolve_ms;        /* of ms, reprojecting and blending           */
    double parallax_px;       /* nb_render_temporal: the box's parallax since
                                 the history's camera, pixels (nb_temporal) */
} nb_frame_stats;

nb_status nb_renderer_create(const nb_renderer_desc *d, nb_renderer **out, nb_err *err);
void nb_renderer_destroy(nb_renderer *r); /* accepts NULL */
const char *nb_renderer_kernel_name(const nb_renderer *r);
int nb_renderer_threads(const nb_renderer *r);
void nb_renderer_stats(const nb_renderer *r, nb_frame_stats *st);

/* Renders s into rgba: width * height * 4 floats, row 0 at the top, linear
 * RGB already composited over the background, A the stage's opacity. */
nb_status nb_render(nb_renderer *r, const nb_scene *s, float *rgba, nb_err *err);

/* One tile of a frame, as the trace records it (microseconds from the
 * frame's start). */
typedef struct nb_tile_event {
    int tile, worker, x, y, w, h;
    double start_us, end_us;
} nb_tile_event;

/* Called from the workers after each tile: done of total, in tiles, or
 * in estimated samples when the extras give tile_cost.  May be called from
 * several threads at once. */
typedef void (*nb_progress_fn)(void *user, double done, double total);

/* What a frame can report beyond its image; every field may be NULL (or 0). */
typedef struct nb_render_extras {
    nb_tile_event *trace; /* room for nb_render_tiles() events            */
    uint64_t *cost;       /* width * height: samples taken per pixel
                             (view and light, in the pixel's lane)         */
    nb_progress_fn progress;
    void *progress_user;
    const float *tile_cost; /* nb_render_tiles() weights for progress (from
                               nb_render_estimate), or NULL: tiles count 1 */
    int accumulate;         /* 1: render the next pass of the progressive
                               sequence (the scene's spp aside) and return
                               the mean of all passes so far of this very
                               scene; the renderer keeps their sum, and any
                               change of scene, camera or size starts again.
                               After K calls the image is nb_render's with
                               spp = K, bit for bit (K >= 2).               */
    const int *tiles;       /* NULL: every tile.  Else ntiles distinct tile
                               numbers (0 <= t < nb_render_tiles(), tile t
                               at nb_render_tile_rect) rendered in this
                               order: the other pixels of rgba (and cost)
                               are left as they were, so frames rendered in
                               parts (by other processes, say) are the
                               whole frame's pixels bit for bit.  Not with
                               accumulate.                                  */
    int ntiles;
    double clock_origin_ms; /* the trace's times from this nb_clock_ms()
                               reading (a frame rendered in parts shares
                               one); 0: from the call's start              */
} nb_render_extras;

/* While on, frames stop as soon as they see it (before each tile, each
 * view step of the marches, and each task of a bake: a slice of the light
 * volume or of the occlusion grid, a row of the deep shadow map; within
 * milliseconds at the viewer's step counts) and nb_render returns
 * NB_CANCELLED, the image undefined and any
 * accumulation started again.  Any thread may call it, during a frame or
 * not; the flag stays until turned off. */
void nb_renderer_cancel(nb_renderer *r, int on);

/* What a frame will cost, estimated before it is rendered: a probe ray
 * through each tile's centre and corners, 32 density probes along it and
 * 8 toward the light from each probe with density, give the samples each
 * tile will fetch (empty space skipped, early termination ignored), and
 * seconds at a nominal rate per thread (0.15 G samples/s for the SIMD
 * kernels, 0.01 G for the reference: within a factor of 2 or 3 of what
 * was measured).  tile_cost (nb_render_tiles() floats, or NULL) gets each
 * tile's samples.  Up to about 1,500 density samples a tile; it renders
 * nothing. */
typedef struct nb_estimate {
    double samples, seconds;
} nb_estimate;
nb_status nb_render_estimate(const nb_renderer *r, const nb_scene *s, float *tile_cost,
                             nb_estimate *e, nb_err *err);

/* nb_render, and the extras asked for. */
nb_status nb_render_ex(nb_renderer *r, const nb_scene *s, float *rgba, const nb_render_extras *ex,
                       nb_err *err);

/* The number of tiles a frame of s has with this renderer: numbered in
 * scanline order of tiles, tile t covering the pixels x0 <= x < x1,
 * y0 <= y < y1 of rect = {x0, y0, x1, y1}. */
int nb_render_tiles(const nb_renderer *r, const nb_scene *s);
void nb_render_tile_rect(const nb_renderer *r, const nb_scene *s, int t, int rect[4]);

/* Names --kernel takes in this build ("auto" first), NULL-terminated; a
 * name the CPU cannot run is listed but fails nb_renderer_create. */
const char *const *nb_kernel_names(void);

/* 1 if this CPU runs the named kernel ("auto" names the widest it runs:
 * nb_kernel_auto). */
int nb_kernel_runs_here(const char *name);
const char *nb_kernel_auto(void);

/* ---- temporal frames (src/temporal.c) ------------------------------------
 *
 * Frames of a moving camera that reuse the earlier ones, as real-time
 * cloud renderers do: the renderer keeps a history (the last image, per
 * pixel the fresh samples it holds and the depth its light comes from, and
 * the camera); each call renders one pixel of each K x K block fresh, each
 * time a new pass of the progressive sequence, reprojects the history into
 * the new camera, drops it where it cannot be right (its depth disagrees,
 * it is off the history's image or off the box, the box moved too far on
 * screen: parallax_px), and takes the fresh pixels' low frequencies and
 * the history's detail, clipped to the range of the fresh pixels around.
 * The first frame, and a change of anything but the camera and the light,
 * is rendered whole.  The same scene twice (the camera stopped) converges
 * as nb_render_extras' accumulation: the k-th call of one scene is
 * nb_render's image with spp = k, bit for bit, up to `passes`; calls after
 * that return it again. */
typedef struct nb_temporal {
    int block;          /* K, 1..8; 0: the smallest K whose measured cost
                           holds budget_ms, at most one per 2 pixels of a
                           texel on screen and 3 (one per 1.5 and 4 while
                           the box's parallax is under 1.5 pixels): larger
                           K is further off than the practice's single
                           pass                                          */
    double budget_ms;   /* 0: 1000 / 60                                  */
    int history;        /* the most fresh samples a pixel's history weighs
                           (0: 16): the fresh one weighs 1 / (n + 1)      */
    int light_history;  /* the same while the light moves (0: 4)          */
    int passes;         /* a still camera's passes, at most (0: 64)       */
    double parallax_px; /* the history weighs all while the box's corners
                           move under a pixel against its centre between
                           the history's camera and the new one, nothing
                           from this many pixels on (0: 8)                */
    uint8_t *bgra8;     /* NULL, or width * height * 4 bytes: the image in
                           8 bits, B G R and 255, clamped and rounded as
                           the PNG writer does, row 0 at the top          */
} nb_temporal;

/* The next frame of s (its spp aside) into rgba (NULL: only bgra8);
 * t NULL: the defaults.  nb_renderer_stats has its block, reuse and
 * times. */
nb_status nb_render_temporal(nb_renderer *r, const nb_scene *s, float *rgba, const nb_temporal *t,
                             nb_err *err);

/* ---- images (src/image.c; png.c, exr.c, and image.cpp behind a C interface) */

/* PNG and OpenEXR are written by libpng and OpenEXR's C API; the other
 * formats (.tif, .tiff, .hdr float; .jpg, .jpeg, .bmp, .tga, .ppm, .webp
 * 8-bit) and every read go through OpenImageIO, loaded on first use. */
typedef enum nb_image_format {
    NB_IMAGE_NONE = 0,
    NB_IMAGE_PNG,
    NB_IMAGE_EXR,
    NB_IMAGE_OTHER
} nb_image_format;

/* The format a file name asks for by its extension (case-insensitive). */
nb_image_format nb_image_format_of(const char *path);

/* Writes rgba (as nb_render fills it): 8-bit formats as RGB, clamped and
 * rounded, no sRGB curve; EXR as 32-bit float RGBA, unclamped; TIFF float
 * RGBA, HDR float RGB.  Writes a hidden temporary beside `path` and renames
 * it over path only when every write succeeded: no partial file is left,
 * and a failure leaves an old file as it was. */
nb_status nb_image_write(const char *path, int width, int height, const float *rgba, nb_err *err);

/* What can be refused before rendering: an unknown extension, no name
 * before it, and nb_output_check's faults. */
nb_status nb_image_check_path(const char *path, nb_err *err);

/* The image into an output begun with nb_output_begin, not yet committed:
 * for runs that write several files, all or none. */
typedef struct nb_output nb_output;
nb_status nb_image_write_to(nb_output *o, int width, int height, const float *rgba, nb_err *err);

/* Reads an image as float RGBA (alpha 1 where the file has none) into a
 * malloc'd buffer the caller frees with free(). */
nb_status nb_image_read(const char *path, int *width, int *height, float **rgba, nb_err *err);

/* ---- output files (src/output.c) ----------------------------------------
 *
 * Every file nimbus writes goes through these: into a hidden temporary
 * (.NAME.XXXXXX beside the file; in $TMPDIR for a device or pipe), put in
 * place by nb_output_commit only when every write, the flush, the sync and
 * the close succeeded.  Symlinks are written through; a regular file keeps
 * its mode (and, for root, its owner); a file with several hard links is
 * written in place, so they stay one file; a device or a pipe is written
 * into, never replaced.  A failure leaves the target as it was. */

/* The faults that can be found before any work: a directory as the file,
 * a file the user may not write, a missing or unwritable directory, a
 * symlink loop. */
nb_status nb_output_check(const char *path, nb_err *err);

/* 1 if the two names are one file (after symlinks; hard links count),
 * whether or not it exists yet. */
int nb_output_same(const char *a, const char *b);

/* Begins writing path (nb_output_check, then the temporary). */
nb_status nb_output_begin(const char *path, nb_output **out, nb_err *err);
/* The name the caller gave, and the file a writer should fill (by name). */
const char *nb_output_path(const nb_output *o);
const char *nb_output_temp(const nb_output *o);
/* A stdio stream on the temporary, owned by o (closed by commit). */
FILE *nb_output_stream(nb_output *o, nb_err *err);
/* Checks, syncs and puts the file in place; frees o, whatever happens. */
nb_status nb_output_commit(nb_output *o, nb_err *err);
/* The same for n outputs (NULLs skipped), all or none: every one is
 * finished before any is put in place.  (A device or pipe written into
 * cannot be taken back: those go first, so a failure there leaves the
 * files untouched.) */
nb_status nb_output_commit_all(nb_output *const *o, int n, nb_err *err);
/* Removes the temporary and frees o (NULL is fine). */
void nb_output_discard(nb_output *o);

/* Removes every temporary not yet committed or discarded: async-signal-
 * safe, for a signal handler.  nb_output_handle_signals installs one for
 * every signal whose default ends the process (not where one is ignored;
 * for faults, not where a handler is already installed) that removes them,
 * then dies of the signal as before; and ignores SIGPIPE and SIGXFSZ, so a
 * write to a closed pipe or past a file-size limit fails with a message. */
void nb_output_remove_temps(void);
void nb_output_handle_signals(void);
/* Forks, once, a small process that outlives this one by a moment: when
 * this one ends, however (SIGKILL, which no handler sees), it removes the
 * temporaries still listed.  nb_output_handle_signals calls it; a program
 * that starts threads or other libraries first (nimbus-mpi: before
 * MPI_Init) calls it before them. */
void nb_output_reap_on_kill(void);

#ifdef __cplusplus
}
#endif
#endif
