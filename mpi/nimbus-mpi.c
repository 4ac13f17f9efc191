/* nimbus-mpi.c: nimbus render and nimbus-sweep over MPI ranks.
 *
 *   mpirun -np K nimbus-mpi render [--share dynamic|static] [--balance] [render's options]
 *   mpirun -np K nimbus-mpi sweep [nimbus-sweep's options]
 *
 * MPI stays here: the library only renders the subset of a frame's tiles
 * it is given (nb_render_extras.tiles), and app/ and perf/ take an
 * nb_cli_share / nb_sweep_share whose callbacks this file fills.
 *
 * A still: its tiles are shared among the ranks, each rendering its share
 * on its own thread pool.  Dynamic sharing (the default): rank 0 orders
 * the tiles by their estimated cost, dearest first (nb_render_estimate),
 * and hands them out on request, 2 tiles per thread at a time; every rank
 * keeps two requests out, so a chunk is there when it is done with one;
 * rank 0 renders chunks too, and a thread of its own answers.  Static sharing (for measuring): rank r renders tiles
 * r T / K .. (r + 1) T / K - 1 of the T in scanline order.  Each rank sends
 * its tiles' pixels (and trace events, cost map) to rank 0 as soon as a
 * chunk is done, while it renders the next; rank 0 puts them in place as
 * they come (its answering thread) and writes the image: the same pixels
 * as one process's, bit for bit, since no pixel depends on which process,
 * thread or tile renders it.
 *
 * A sequence: frame i is rank i mod K's, rendered whole and written by it,
 * in rounds of one frame a rank, each checked a round later by every rank
 * (round_check): a rank that failed or died stops the others there.
 * A sweep: rank 0 finds the reference and sends it; point i is rank
 * i mod K's; rank 0 gathers the points and writes the CSV and the plots.
 *
 * Waiting: every wait is a non-blocking call polled, with 0.1 ms naps
 * after the first 0.5 ms, not MPI's blocking calls, which spin a core that
 * a rank's threads need.
 * A rank that fails says why and all ranks exit 1 (the callbacks' agree);
 * a rank that dies makes mpirun end the job, and each rank's signal
 * handler removes its temporaries, or, after a SIGKILL, its reaper
 * (nb_output_reap_on_kill): no partial file is left.
 */
#define _POSIX_C_SOURCE 200809L
#include <limits.h>
#include <math.h>
#include <mpi.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "sweep.h"

static const char usage[] =
    "usage: mpirun -np K nimbus-mpi render [--share dynamic|static] [--balance]\n"
    "                                      [nimbus render's options]\n"
    "       mpirun -np K nimbus-mpi sweep [nimbus-sweep's options]\n"
    "\n"
    "nimbus render and nimbus-sweep shared among MPI ranks (processes, on one machine\n"
    "or several: see the README, \"Running nimbus on several machines\").\n"
    "\n"
    "render: a single frame's tiles are shared among the ranks, each rendering on its\n"
    "own threads (--threads, per rank); rank 0 writes the image, the same pixels as\n"
    "nimbus render's.  A sequence's frames (a START:STOP:COUNT range) go round the\n"
    "ranks, each writing its own.  Its own options:\n"
    "  --share dynamic      rank 0 hands out the tiles on request, dearest first by\n"
    "                       their estimated cost (the default)\n"
    "  --share static       rank r renders the r-th K-th of the tiles, in scanline order\n"
    "  --balance            print, for a single frame, each rank's tiles, its busy time,\n"
    "                       when it finished and the bytes sent to rank 0\n"
    "sweep: rank 0 finds the reference; the points are shared among the ranks (times\n"
    "are each rank's own); rank 0 writes the CSV and the plots.\n"
    "\n"
    "Exit status: as nimbus render's and nimbus-sweep's; 1 when any rank failed.\n";

enum { TAG_ASK = 1, TAG_GIVE, TAG_PART, TAG_HEAD, TAG_POINTS };
enum { CHUNK_MAX = 2 * NB_THREADS_MAX, AHEAD = 2 };
#define PIXEL_BYTES (4 * sizeof(float)) /* a pixel of the image: RGBA floats */

typedef struct run {
    nb_cli_share cli;
    nb_sweep_share sweep;
    int rank, ranks, dynamic, balance;
    int *tile_rank;       /* rank 0: each tile's rank, for the trace */
    MPI_Request round_rq; /* a sequence's round under way (nb_cli_share.round) */
    int round_rc, round_all;
} run;

/* ---- waiting without spinning ------------------------------------------ */

static void nap(void)
{
    const struct timespec ts = { 0, 100000 };
    nanosleep(&ts, NULL);
}

/* Polls for the first 0.5 ms (a message under way moves only while MPI is
 * called: napping between calls would slow a big one to a crawl), then
 * naps between polls. */
static void wait_for(MPI_Request *rq)
{
    const double t0 = nb_clock_ms();
    for (int done = 0;;) {
        MPI_Test(rq, &done, MPI_STATUS_IGNORE);
        if (done)
            return;
        if (nb_clock_ms() - t0 > 0.5)
            nap();
    }
}

/* MPI counts are ints: big buffers go in parts of at most 1 GiB, each
 * sent to `peer`, received from it, or broadcast from rank 0. */
typedef enum { SEND, RECV, BCAST } transfer;

static void transfer_bytes(void *buf, size_t n, int peer, int tag, transfer how)
{
    char *p = buf;
    do {
        int part = n > (1u << 30) ? 1 << 30 : (int)n;
        MPI_Request rq;
        if (how == SEND)
            MPI_Isend(p, part, MPI_BYTE, peer, tag, MPI_COMM_WORLD, &rq);
        else if (how == RECV)
            MPI_Irecv(p, part, MPI_BYTE, peer, tag, MPI_COMM_WORLD, &rq);
        else
            MPI_Ibcast(p, part, MPI_BYTE, 0, MPI_COMM_WORLD, &rq);
        wait_for(&rq);
        p += part, n -= (size_t)part;
    } while (n);
}

/* ---- the callbacks every program shares --------------------------------- */

static int agree(void *user, int rc)
{
    int all = 0;
    MPI_Request rq;
    MPI_Iallreduce(&rc, &all, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD, &rq);
    wait_for(&rq);
    return all;
}

/* The round before's largest rc, and this round's begun (not if last). */
static int round_check(void *user, int rc, int last)
{
    run *m = user;
    wait_for(&m->round_rq); /* at once when none is under way */
    const int before = m->round_all;
    m->round_all = 0;
    if (!last) {
        m->round_rc = rc;
        MPI_Iallreduce(&m->round_rc, &m->round_all, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD,
                       &m->round_rq);
    }
    return before;
}

static int bcast(void *user, void *buf, size_t n)
{
    transfer_bytes(buf, n, 0, 0, BCAST);
    return 0;
}

/* Point i is rank i mod ranks': each sends all of pts, rank 0 keeps theirs. */
static int gather(void *user, void *pts, size_t size, int n)
{
    run *m = user;
    if (m->rank > 0) {
        transfer_bytes(pts, size * (size_t)n, 0, TAG_POINTS, SEND);
        return 0;
    }
    char *theirs = malloc(size * (size_t)n + 1);
    if (!theirs) {
        fprintf(stderr, "nimbus-mpi: out of memory\n");
        MPI_Abort(MPI_COMM_WORLD, 1);
    }
    for (int r = 1; r < m->ranks; r++) {
        transfer_bytes(theirs, size * (size_t)n, r, TAG_POINTS, RECV);
        for (int i = r; i < n; i += m->ranks)
            memcpy((char *)pts + size * (size_t)i, theirs + size * (size_t)i, size);
    }
    free(theirs);
    return 0;
}

/* ---- a still's tiles ---------------------------------------------------- */

/* What a rank did with its share of a frame. */
typedef struct share_stats {
    double busy_ms, end_ms; /* rendering; when its last tile was done      */
    double tiles, bytes;    /* its tiles; bytes it sent to rank 0          */
    double wait_ms, waits;  /* waiting for its next tiles; how many times  */
    double cancelled;       /* 1: it stopped at --max-seconds               */
} share_stats;

typedef struct part {
    nb_renderer *r;
    const nb_scene *s;
    float *rgba;
    const nb_render_extras *ex;
    double origin;
    share_stats st;  /* st.tiles: the tiles this rank rendered */
    double order_ms; /* rank 0, dynamic: estimating and ordering the tiles */
} part;

static void fail(const char *who, const nb_err *err)
{
    fprintf(stderr, "%s: %s\n", who, err->msg);
    MPI_Abort(MPI_COMM_WORLD, 1); /* the others wait on this rank: end them all */
}

/* Renders tiles[0..n): 0, or 1 once the frame is cancelled (--max-seconds:
 * the rest of its tiles are left, but the rank goes on answering, so that
 * every rank ends the frame together). */
static int render_part(part *p, const int *tiles, int n, const char *who)
{
    if (n == 0 || p->st.cancelled)
        return (int)p->st.cancelled;
    nb_render_extras ex = { .trace = p->ex->trace,
                            .cost = p->ex->cost,
                            .tiles = tiles,
                            .ntiles = n,
                            .clock_origin_ms = p->origin };
    nb_err err;
    double t0 = nb_clock_ms();
    nb_status st = nb_render_ex(p->r, p->s, p->rgba, &ex, &err);
    if (st == NB_CANCELLED)
        return (int)(p->st.cancelled = 1);
    if (st != NB_OK)
        fail(who, &err);
    double t1 = nb_clock_ms();
    p->st.busy_ms += t1 - t0;
    p->st.end_ms = t1 - p->origin;
    p->st.tiles += n;
    return 0;
}

/* Sharing statically: rank k's tiles start here (k = ranks: the end). */
static int share_start(int ntiles, int k, int ranks)
{
    return (int)((long long)ntiles * k / ranks);
}

static int threads_of(const nb_renderer *r)
{
    int t = nb_renderer_threads(r);
    return t > 0 ? t : 1;
}

/* The pixels of tiles[0..n) of img, packed into buf tile after tile
 * (to = 1), or unpacked from it into place (to = 0); elem bytes a pixel.
 * Returns the bytes. */
static size_t pack(const nb_renderer *r, const nb_scene *s, const int *tiles, int n, void *img,
                   size_t elem, char *buf, int to)
{
    size_t at = 0;
    for (int i = 0; i < n; i++) {
        int rect[4];
        nb_render_tile_rect(r, s, tiles[i], rect);
        const size_t row = (size_t)(rect[2] - rect[0]) * elem;
        for (int y = rect[1]; y < rect[3]; y++) {
            char *px = (char *)img + ((size_t)y * s->width + rect[0]) * elem;
            if (to)
                memcpy(buf + at, px, row);
            else
                memcpy(px, buf + at, row);
            at += row;
        }
    }
    return at;
}

/* A part: some tiles of a rank's, sent to rank 0 as soon as they are
 * rendered: the header, the tile numbers, their float RGBA, and their
 * trace events and costs when the frame has them. */
typedef struct part_head {
    int n, trace, cost, pad;
} part_head;

/* What tile t adds to a part: its number, its pixels (float RGBA, and
 * their costs), its trace event. */
static size_t tile_bytes(const part *p, int t)
{
    int rect[4];
    nb_render_tile_rect(p->r, p->s, t, rect);
    const size_t pixels = (size_t)(rect[2] - rect[0]) * (size_t)(rect[3] - rect[1]);
    return sizeof(int) + pixels * (PIXEL_BYTES + (p->ex->cost ? sizeof *p->ex->cost : 0)) +
           (p->ex->trace ? sizeof(nb_tile_event) : 0);
}

/* The bytes of a part of tiles[0..n). */
static size_t part_bytes(const part *p, const int *tiles, int n)
{
    size_t bytes = sizeof(part_head);
    for (int i = 0; i < n; i++)
        bytes += tile_bytes(p, tiles[i]);
    return bytes;
}

/* The parts in flight from a rank > 0: a slot's buffer is reused once its
 * send is done. */
enum { PART_BYTES = 1 << 20, SLOTS = 2 };
typedef struct outbox {
    char *buf[SLOTS];
    size_t cap[SLOTS];
    MPI_Request rq[SLOTS];
    int next;
} outbox;

static void send_tiles(part *p, outbox *o, const int *tiles, int n)
{
    const nb_render_extras *ex = p->ex;
    while (n > 0) {
        /* as many tiles as fit in PART_BYTES, one at least */
        int k = 1;
        size_t bytes = part_bytes(p, tiles, 1);
        for (size_t more; k < n && bytes + (more = tile_bytes(p, tiles[k])) <= PART_BYTES; k++)
            bytes += more;
        const int slot = o->next;
        o->next = (o->next + 1) % SLOTS;
        wait_for(&o->rq[slot]);
        if (bytes > o->cap[slot]) {
            free(o->buf[slot]);
            if (!(o->buf[slot] = malloc(bytes))) {
                nb_err err = { .msg = "out of memory for the tiles to send" };
                fail("nimbus-mpi", &err);
            }
            o->cap[slot] = bytes;
        }
        char *at = o->buf[slot];
        *(part_head *)at = (part_head){ k, ex->trace != NULL, ex->cost != NULL, 0 };
        at += sizeof(part_head);
        memcpy(at, tiles, (size_t)k * sizeof *tiles);
        at += (size_t)k * sizeof *tiles;
        at += pack(p->r, p->s, tiles, k, p->rgba, PIXEL_BYTES, at, 1);
        if (ex->trace)
            for (int i = 0; i < k; i++, at += sizeof *ex->trace)
                memcpy(at, &ex->trace[tiles[i]], sizeof *ex->trace);
        if (ex->cost)
            pack(p->r, p->s, tiles, k, ex->cost, sizeof *ex->cost, at, 1);
        MPI_Isend(o->buf[slot], (int)bytes, MPI_BYTE, 0, TAG_PART, MPI_COMM_WORLD, &o->rq[slot]);
        p->st.bytes += (double)bytes;
        tiles += k, n -= k;
    }
}

/* The rank's last word: its parts are all out, then its figures. */
static void close_outbox(part *p, outbox *o)
{
    for (int i = 0; i < SLOTS; i++) {
        wait_for(&o->rq[i]);
        free(o->buf[i]);
    }
    p->st.bytes += sizeof p->st;
    transfer_bytes(&p->st, sizeof p->st, 0, TAG_HEAD, SEND);
}

/* Rank 0's side: the parts and figures of the other ranks, as they come
 * (from the answering thread while rank 0 renders, when sharing
 * dynamically).  A part's tiles are other ranks' pixels, never rank 0's. */
typedef struct inbox {
    const run *m;
    part *p;
    share_stats *all;
    int heads, ntiles; /* ranks whose figures came; the frame's tiles */
    char *buf;
    size_t cap;
} inbox;

static void corrupt(const inbox *in, int from, const char *what)
{
    nb_err err;
    snprintf(err.msg, sizeof err.msg, "rank %d sent a bad part (%s)", from, what);
    fail(in->m->cli.program, &err);
}

/* The message ms probed (TAG_PART or TAG_HEAD) received and put in place. */
static void receive(inbox *in, const MPI_Status *ms)
{
    const int from = ms->MPI_SOURCE;
    if (ms->MPI_TAG == TAG_HEAD) {
        transfer_bytes(&in->all[from], sizeof in->all[from], from, TAG_HEAD, RECV);
        in->heads++;
        return;
    }
    int bytes = 0;
    MPI_Get_count(ms, MPI_BYTE, &bytes);
    if (bytes < (int)sizeof(part_head))
        corrupt(in, from, "short");
    if ((size_t)bytes > in->cap) {
        free(in->buf);
        if (!(in->buf = malloc((size_t)bytes))) {
            nb_err err = { .msg = "out of memory for the tiles to receive" };
            fail(in->m->cli.program, &err);
        }
        in->cap = (size_t)bytes;
    }
    transfer_bytes(in->buf, (size_t)bytes, from, TAG_PART, RECV);
    const part *p = in->p;
    part_head h;
    memcpy(&h, in->buf, sizeof h);
    const int *tiles = (const int *)(in->buf + sizeof h);
    if (h.n < 1 || h.n > in->ntiles || sizeof h + (size_t)h.n * sizeof(int) > (size_t)bytes)
        corrupt(in, from, "its tile count");
    for (int i = 0; i < h.n; i++)
        if (tiles[i] < 0 || tiles[i] >= in->ntiles)
            corrupt(in, from, "a tile number");
    if (part_bytes(p, tiles, h.n) != (size_t)bytes || h.trace != !!p->ex->trace ||
        h.cost != !!p->ex->cost)
        corrupt(in, from, "its size");
    char *at = in->buf + sizeof h + (size_t)h.n * sizeof(int);
    at += pack(p->r, p->s, tiles, h.n, p->rgba, PIXEL_BYTES, at, 0);
    if (h.trace)
        for (int i = 0; i < h.n; i++, at += sizeof *p->ex->trace)
            memcpy(&p->ex->trace[tiles[i]], at, sizeof *p->ex->trace);
    if (h.cost)
        pack(p->r, p->s, tiles, h.n, p->ex->cost, sizeof *p->ex->cost, at, 0);
}

/* Rank 0, sharing statically: every other rank's parts, after its own. */
static void receive_all(inbox *in)
{
    while (in->heads < in->m->ranks - 1) {
        int got = 0;
        MPI_Status ms;
        MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &got, &ms);
        if (got)
            receive(in, &ms);
        else
            nap();
    }
}

typedef struct costed {
    float cost;
    int tile;
} costed;

static int dearer_first(const void *a, const void *b)
{
    const costed *x = a, *y = b;
    return x->cost < y->cost ? 1 : x->cost > y->cost ? -1 : x->tile - y->tile;
}

/* The tiles, dearest first by their estimated cost; sorted gets the
 * costs in that order (estimated samples, and 16 a pixel).  0, or -1 when there is no
 * estimate: scanline order, and no costs. */
static int order_by_cost(const part *p, int *order, float *sorted, int ntiles)
{
    for (int t = 0; t < ntiles; t++)
        order[t] = t;
    float *cost = malloc((size_t)ntiles * sizeof *cost);
    costed *c = malloc((size_t)ntiles * sizeof *c);
    nb_estimate e;
    nb_err err;
    int rc = -1;
    if (cost && c && nb_render_estimate(p->r, p->s, cost, &e, &err) == NB_OK) {
        for (int t = 0; t < ntiles; t++) {
            int rect[4];
            nb_render_tile_rect(p->r, p->s, t, rect);
            /* a pixel costs something with no density too: its ray, its box
             * query, its write; about 16 samples' time */
            c[t] = (costed){ cost[t] + 16.0f * (rect[2] - rect[0]) * (rect[3] - rect[1]), t };
        }
        qsort(c, (size_t)ntiles, sizeof *c, dearer_first);
        for (int t = 0; t < ntiles; t++)
            order[t] = c[t].tile, sorted[t] = c[t].cost;
        rc = 0;
    }
    free(cost);
    free(c);
    return rc;
}

/* Rank 0 of a dynamic share.  A thread of its own answers the other
 * ranks (it alone calls MPI until the frame is done: MPI_THREAD_SERIALIZED),
 * polling every nap, so an answer never waits for rank 0's own tiles; the
 * main thread takes chunks from the same list under the lock. */
typedef struct dispenser {
    pthread_mutex_t lock;
    const int *order;
    const float *cost; /* the tiles' estimated samples, in order; or NULL */
    double left;       /* the samples of the tiles not handed out        */
    int ntiles, next, ranks;
    int *tile_rank;
    nb_progress_fn progress;
    void *progress_user;
    inbox *in; /* the other ranks' parts, received as they come  */
} dispenser;

/* Samples a chunk should hold per thread: about 2 ms at the estimate's
 * nominal rate, well over the 0.2 ms an answer can take. */
#define CHUNK_SAMPLES 3e5

/* The next chunk for rank `to`, with `threads` threads: its first tile's
 * place in the order; *n its length (0: none left).  A tile a thread at
 * least, and more while the chunk's estimated samples stay under
 * CHUNK_SAMPLES a thread and a 2 K-th of what is left (so the cheap tiles
 * at the end go many at a time, and the last chunks stay small enough to
 * even out); without an estimate, 2 tiles a thread. */
static int hand_out(dispenser *d, int threads, int to, int *n)
{
    pthread_mutex_lock(&d->lock);
    const int at = d->next, left = d->ntiles - at;
    int k = 0;
    if (!d->cost) {
        k = 2 * threads < left ? 2 * threads : left;
    } else {
        const double most = fmin(threads * CHUNK_SAMPLES, d->left / (2.0 * d->ranks));
        double sum = 0;
        while (k < left && k < CHUNK_MAX && (k < threads || sum + d->cost[at + k] <= most))
            sum += d->cost[at + k++];
        d->left -= sum;
    }
    for (int i = 0; i < k; i++)
        d->tile_rank[d->order[at + i]] = to;
    d->next += k;
    if (d->progress && k)
        d->progress(d->progress_user, d->next, d->ntiles);
    pthread_mutex_unlock(&d->lock);
    *n = k;
    return at;
}

static void *answer(void *arg)
{
    dispenser *d = arg;
    int give[1 + CHUNK_MAX];
    for (int finished = 0; finished < AHEAD * (d->ranks - 1) || d->in->heads < d->ranks - 1;) {
        int got = 0;
        MPI_Status ms;
        MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &got, &ms);
        if (!got) {
            nap();
            continue;
        }
        if (ms.MPI_TAG != TAG_ASK) {
            receive(d->in, &ms);
            continue;
        }
        int threads = 1;
        MPI_Recv(&threads, 1, MPI_INT, ms.MPI_SOURCE, TAG_ASK, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        int n;
        const int at =
            hand_out(d, threads > 0 && threads <= NB_THREADS_MAX ? threads : 1, ms.MPI_SOURCE, &n);
        give[0] = n;
        memcpy(give + 1, d->order + at, (size_t)n * sizeof *give);
        finished += n == 0;
        MPI_Send(give, 1 + n, MPI_INT, ms.MPI_SOURCE, TAG_GIVE, MPI_COMM_WORLD);
    }
    return NULL;
}

static void dispense(run *m, part *p, inbox *in, int ntiles, nb_progress_fn progress,
                     void *progress_user)
{
    int *order = malloc((size_t)ntiles * sizeof *order);
    float *cost = malloc((size_t)ntiles * sizeof *cost);
    if (!order || !cost) {
        nb_err err = { .msg = "out of memory for the tile order" };
        fail(m->cli.program, &err);
    }
    double t0 = nb_clock_ms(), left = 0;
    const int have = order_by_cost(p, order, cost, ntiles) == 0;
    for (int t = 0; have && t < ntiles; t++)
        left += cost[t];
    p->order_ms = nb_clock_ms() - t0;
    dispenser d = { .order = order,
                    .cost = have ? cost : NULL,
                    .left = left,
                    .ntiles = ntiles,
                    .ranks = m->ranks,
                    .tile_rank = m->tile_rank,
                    .progress = progress,
                    .progress_user = progress_user,
                    .in = in };
    pthread_mutex_init(&d.lock, NULL);
    pthread_t thread;
    const int threaded = m->ranks > 1 && pthread_create(&thread, NULL, answer, &d) == 0;
    if (m->ranks > 1 && !threaded) {
        nb_err err = { .msg = "cannot start the thread that hands out tiles" };
        fail(m->cli.program, &err);
    }
    for (;;) {
        int n;
        const int at = hand_out(&d, threads_of(p->r), 0, &n);
        if (!n)
            break;
        if (render_part(p, order + at, n, m->cli.program))
            break; /* the answering thread still serves the others */
    }
    if (threaded)
        pthread_join(thread, NULL);
    pthread_mutex_destroy(&d.lock);
    free(order);
    free(cost);
}

/* A rank > 0 of a dynamic share: keeps AHEAD requests out, asking again
 * as it starts each chunk, so one chunk waits while it renders another and
 * an answer that comes late costs nothing; each chunk's pixels go to rank
 * 0 while it renders the next.  Answers come in the order asked; once one
 * is empty, so are the ones after it. */
static void take(const run *m, part *p, outbox *o)
{
    int threads = nb_renderer_threads(p->r), give[AHEAD][1 + CHUNK_MAX];
    MPI_Request rq[AHEAD];
    for (int k = 0; k < AHEAD; k++) {
        MPI_Send(&threads, 1, MPI_INT, 0, TAG_ASK, MPI_COMM_WORLD);
        MPI_Irecv(give[k], 1 + CHUNK_MAX, MPI_INT, 0, TAG_GIVE, MPI_COMM_WORLD, &rq[k]);
    }
    int cur = 0, left = AHEAD, out[AHEAD];
    for (int k = 0; k < AHEAD; k++)
        out[k] = 1;
    for (; left; cur = (cur + 1) % AHEAD) {
        if (!out[cur])
            continue;
        int ready = 0;
        MPI_Test(&rq[cur], &ready, MPI_STATUS_IGNORE);
        if (!ready) {
            double w0 = nb_clock_ms();
            wait_for(&rq[cur]);
            p->st.wait_ms += nb_clock_ms() - w0, p->st.waits++;
        }
        if (give[cur][0] == 0) { /* none left: the later answers are empty too */
            left--, out[cur] = 0;
            continue;
        }
        MPI_Send(&threads, 1, MPI_INT, 0, TAG_ASK, MPI_COMM_WORLD);
        if (!render_part(p, give[cur] + 1, give[cur][0], m->cli.program))
            send_tiles(p, o, give[cur] + 1, give[cur][0]);
        MPI_Irecv(give[cur], 1 + CHUNK_MAX, MPI_INT, 0, TAG_GIVE, MPI_COMM_WORLD, &rq[cur]);
    }
}

static void print_balance(const run *m, const share_stats *all, int ntiles, double order_ms,
                          double gathered, double waited)
{
    double sum = 0, top = 0, bytes = 0;
    for (int r = 0; r < m->ranks; r++) {
        sum += all[r].end_ms;
        top = all[r].end_ms > top ? all[r].end_ms : top;
        bytes += all[r].bytes;
        printf("rank %d: %4.0f tiles, busy %7.1f ms, done at %7.1f ms, waited %.0f times "
               "(%.1f ms) for tiles, %8.0f bytes sent\n",
               r, all[r].tiles, all[r].busy_ms, all[r].end_ms, all[r].waits, all[r].wait_ms,
               all[r].bytes);
    }
    printf("%s sharing of %d tiles over %d ranks: the last rank done at %.1f ms, %.3f x the "
           "mean (1 = balanced); %.0f bytes to rank 0",
           m->dynamic ? "dynamic" : "static", ntiles, m->ranks, top, top / (sum / m->ranks), bytes);
    if (m->dynamic)
        printf("; ordering the tiles took %.1f ms", order_ms);
    printf("\nthe frame was whole on rank 0 at %.1f ms, %.1f ms after rank 0's own last tile "
           "(waiting for the others and receiving)\n",
           gathered, waited);
}

static nb_status render_still(void *user, nb_renderer *r, const nb_scene *s, float *rgba,
                              nb_render_extras *ex, nb_err *err)
{
    run *m = user;
    const int ntiles = nb_render_tiles(r, s);
    part p = { .r = r, .s = s, .rgba = rgba, .ex = ex };
    share_stats *all = calloc((size_t)m->ranks, sizeof *all);
    free(m->tile_rank);
    m->tile_rank = m->rank == 0 ? calloc((size_t)ntiles, sizeof *m->tile_rank) : NULL;
    if (!all || (m->rank == 0 && !m->tile_rank)) {
        free(all);
        snprintf(err->msg, sizeof err->msg, "out of memory for the tile lists");
        return NB_ERR_NOMEM;
    }
    m->cli.tile_rank = m->tile_rank;
    MPI_Request rq; /* one clock origin for every rank's trace */
    MPI_Ibarrier(MPI_COMM_WORLD, &rq);
    wait_for(&rq);
    p.origin = nb_clock_ms();
    inbox in = { .m = m, .p = &p, .all = all, .ntiles = ntiles };
    outbox out = { .rq = { MPI_REQUEST_NULL, MPI_REQUEST_NULL } };
    if (!m->dynamic) {
        const int lo = share_start(ntiles, m->rank, m->ranks),
                  hi = share_start(ntiles, m->rank + 1, m->ranks);
        int *t = malloc((size_t)(hi - lo + 1) * sizeof *t);
        if (!t) {
            nb_err e = { .msg = "out of memory for the tile lists" };
            fail(m->cli.program, &e);
        }
        for (int i = lo; i < hi; i++)
            t[i - lo] = i;
        if (!render_part(&p, t, hi - lo, m->cli.program) && m->rank > 0)
            send_tiles(&p, &out, t, hi - lo);
        free(t);
        if (m->rank == 0) {
            for (int k = 0; k < m->ranks; k++)
                for (int i = share_start(ntiles, k, m->ranks);
                     i < share_start(ntiles, k + 1, m->ranks); i++)
                    m->tile_rank[i] = k;
            receive_all(&in);
        }
    } else if (m->rank == 0) {
        dispense(m, &p, &in, ntiles, ex->progress, ex->progress_user);
    } else {
        take(m, &p, &out);
    }
    if (m->rank > 0) {
        close_outbox(&p, &out);
    } else {
        const double gathered = nb_clock_ms() - p.origin;
        all[0] = p.st;
        if (m->balance)
            print_balance(m, all, ntiles, p.order_ms, gathered, gathered - p.st.end_ms);
    }
    int cancelled = (int)p.st.cancelled;
    for (int k = 1; m->rank == 0 && k < m->ranks; k++)
        cancelled |= all[k].cancelled != 0;
    free(in.buf);
    free(all);
    if (cancelled) {
        snprintf(err->msg, sizeof err->msg, "the frame was cancelled");
        return NB_CANCELLED;
    }
    return NB_OK;
}

/* ---- main ----------------------------------------------------------------- */

/* render's own options out of argv; 0, 1 after --help, 2 after an error. */
static int own_options(int *argc, char **argv, run *m)
{
    int n = 1;
    for (int i = 1; i < *argc; i++) {
        const char *a = argv[i], *v = NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            if (m->rank == 0)
                fputs(usage, stdout);
            return 1;
        }
        if (!strcmp(a, "--balance")) {
            m->balance = 1;
            continue;
        }
        if (!strncmp(a, "--share=", 8))
            v = a + 8;
        else if (!strcmp(a, "--share"))
            v = i + 1 < *argc ? argv[++i] : "";
        if (!v) {
            argv[n++] = argv[i];
            continue;
        }
        if (strcmp(v, "dynamic") && strcmp(v, "static")) {
            if (m->rank == 0)
                fprintf(stderr, "nimbus-mpi: --share: '%s' is not dynamic or static\n", v);
            return 2;
        }
        m->dynamic = !strcmp(v, "dynamic");
    }
    *argc = n;
    argv[n] = NULL;
    return 0;
}

int main(int argc, char **argv)
{
    int provided;
    nb_output_reap_on_kill(); /* before MPI's threads: a fork is safe here */
    /* rank 0's answering thread calls MPI while the main thread does not */
    MPI_Init_thread(&argc, &argv, MPI_THREAD_SERIALIZED, &provided);
    run m = { .dynamic = 1, .round_rq = MPI_REQUEST_NULL };
    MPI_Comm_rank(MPI_COMM_WORLD, &m.rank);
    MPI_Comm_size(MPI_COMM_WORLD, &m.ranks);
    if (provided < MPI_THREAD_SERIALIZED) {
        if (m.rank == 0)
            fprintf(stderr, "nimbus-mpi: this MPI does not let a second thread call it "
                            "(MPI_THREAD_SERIALIZED)\n");
        MPI_Finalize();
        return 1;
    }
    char who[64] = "nimbus-mpi";
    if (m.rank > 0)
        snprintf(who, sizeof who, "nimbus-mpi rank %d", m.rank);
    int rc;
    if (argc < 2 || (strcmp(argv[1], "render") && strcmp(argv[1], "sweep"))) {
        const int help = argc >= 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"));
        if (m.rank == 0)
            fputs(usage, help ? stdout : stderr);
        rc = help ? 0 : 2;
    } else if (!strcmp(argv[1], "render")) {
        int n = argc - 1;
        rc = own_options(&n, argv + 1, &m);
        /* clang-format off */
        m.cli = (nb_cli_share){ .rank = m.rank, .ranks = m.ranks, .program = who,
                                .render_still = render_still, .agree = agree,
                                .round = round_check, .user = &m };
        /* clang-format on */
        if (rc == 0)
            rc = nb_cli_render_with(n, argv + 1, &m.cli);
        else
            rc = rc == 1 ? 0 : rc;
    } else {
        /* clang-format off */
        m.sweep = (nb_sweep_share){ .rank = m.rank, .ranks = m.ranks, .agree = agree,
                                    .bcast = bcast, .gather = gather, .user = &m };
        /* clang-format on */
        if (m.rank > 0 && !freopen("/dev/null", "w", stdout)) /* rank 0 prints the tables */
            perror("nimbus-mpi: /dev/null");
        rc = nb_sweep_main(argc - 1, argv + 1, &m.sweep);
    }
    free(m.tile_rank);
    MPI_Finalize();
    return rc;
}
