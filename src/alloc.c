/* alloc.c: the library's allocator, with a hook that fails the Nth call.
 *
 * nb_alloc_fail_at(n) makes the n-th allocation from now fail (n >= 1) and
 * every later one succeed; n = 0 turns the hook off.  The counter is
 * atomic, so the hook also works while a frame renders on several threads.
 */
#define _DEFAULT_SOURCE
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

#include "internal.h"
#include "nimbus_test.h"

static atomic_long countdown; /* 0: off; otherwise allocations left + 1 */

void nb_alloc_fail_at(long n) { atomic_store(&countdown, n > 0 ? n : 0); }

static int should_fail(void)
{
    long c = atomic_load(&countdown);
    while (c > 0) {
        if (atomic_compare_exchange_weak(&countdown, &c, c - 1))
            return c == 1;
    }
    return 0;
}

void *nb_malloc(size_t n) { return should_fail() ? NULL : malloc(n ? n : 1); }

void *nb_calloc(size_t count, size_t n)
{
    return should_fail() ? NULL : calloc(count ? count : 1, n ? n : 1);
}

void *nb_calloc64(size_t count, size_t n)
{
    if (n && count > (SIZE_MAX - 63) / n)
        return NULL;
    size_t bytes = (count * n + 63) & ~(size_t)63;
    void *p = should_fail() ? NULL : aligned_alloc(64, bytes ? bytes : 64);
    if (p)
        memset(p, 0, bytes);
    return p;
}

void *nb_malloc_large(size_t n)
{
    enum { HUGE = 2u << 20 };
    if (n < 4 * (size_t)HUGE)
        return nb_malloc(n);
    if (should_fail() || n > SIZE_MAX - HUGE)
        return NULL;
    size_t bytes = (n + HUGE - 1) & ~(size_t)(HUGE - 1);
    void *p = aligned_alloc(HUGE, bytes);
    if (p)
        madvise(p, bytes, MADV_HUGEPAGE); /* a hint: fewer page faults if the kernel agrees */
    return p;
}

void nb_free(void *p) { free(p); }
