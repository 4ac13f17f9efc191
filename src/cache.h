/* cache.h: what a renderer keeps between frames (cache.c): keys, entries
 * that own their buffers, and what each entry of the renderer is keyed on.
 * Called from the renderer's calling thread only (frame set-up). */
#ifndef NB_CACHE_H
#define NB_CACHE_H

#include <stddef.h>

#include "nimbus.h"

/* The inputs a derived thing was made from, as a list of numbers (ints,
 * serials and doubles are all exact as doubles).  Two keys are equal when
 * every number is the same bit for bit, so -0 and 0 differ: a rebuild too
 * many, never one too few; so is a key with more than NB_KEY_MAX numbers,
 * which matches nothing. */
enum { NB_KEY_MAX = 48 };
typedef struct nb_key {
    int n;
    double v[NB_KEY_MAX];
} nb_key;
void nb_key_add(nb_key *k, const double *v, int n);

/* One cached thing: the key it was made from, and how often it was made
 * (the tests read that).  nb_cached_stale says whether it must be made for
 * key k, and if so takes k; a failed build calls nb_cached_drop. */
typedef struct nb_cached {
    nb_key key;
    int valid;
    unsigned builds;
} nb_cached;
int nb_cached_stale(nb_cached *c, const nb_key *k);
void nb_cached_drop(nb_cached *c);

/* A cached grid or image and the buffer that holds it, which the entry
 * owns: kept while later builds fit in it, grown when one does not. */
typedef struct nb_entry {
    nb_cached c;
    void *buf;  /* NULL before the first build and after a failed one */
    size_t cap; /* bytes buf has room for                              */
} nb_entry;
/* Room for `need` bytes in e's buffer: the one it has when that is large
 * enough, else a new one of `want` bytes (room to grow: want >= need), or
 * of `need` when `want` cannot be had (nb_malloc_large).  On failure the
 * entry is dropped, its buffer freed, and NULL returned. */
void *nb_entry_room(nb_entry *e, size_t need, size_t want);
void nb_entry_free(nb_entry *e);

/* ---- what the renderer's entries are keyed on (see THE CACHE, cache.c) ---- */

void nb_key_volume(nb_key *k, const nb_scene *s);
void nb_key_kscene(nb_key *k, const nb_scene *s, int passes);
void nb_key_accum(nb_key *k, const nb_scene *s);
void nb_key_light(nb_key *k, const nb_scene *s);
void nb_key_ao(nb_key *k, const nb_scene *s);

#endif
