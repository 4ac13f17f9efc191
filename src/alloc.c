/* alloc.c: the library's allocator, with a hook that fails the Nth call.
 *
 * nb_alloc_fail_at(n) makes the n-th allocation from now fail (n >= 1) and
 * every later one succeed; n = 0 turns the hook off.  The counter is
 * atomic, so the hook also works while a frame renders on several threads.
 */
#include <stdatomic.h>
#include <stdlib.h>

#include "internal.h"
#include "nimbus_test.h"

static atomic_long countdown; /* 0: off; otherwise allocations left + 1 */

void nb_alloc_fail_at(long n)
{
    atomic_store(&countdown, n > 0 ? n : 0);
}

static int should_fail(void)
{
    long c = atomic_load(&countdown);
    while (c > 0) {
        if (atomic_compare_exchange_weak(&countdown, &c, c - 1))
            return c == 1;
    }
    return 0;
}

void *nb_malloc(size_t n)
{
    return should_fail() ? NULL : malloc(n ? n : 1);
}

void *nb_calloc(size_t count, size_t n)
{
    return should_fail() ? NULL : calloc(count ? count : 1, n ? n : 1);
}

void nb_free(void *p)
{
    free(p);
}
