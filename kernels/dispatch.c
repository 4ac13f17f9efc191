/* dispatch.c: which kernels this build has and this CPU runs (by each
 * kernel's `isa`).  The choice is made per renderer; any thread. */
#include <math.h>
#include <string.h>
#include <threads.h>

#include "kernel.h"

static int cpu_has(const char *what)
{
#if NB_HAVE_X86
    __builtin_cpu_init();
    if (!strcmp(what, "avx2"))
        return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    if (!strcmp(what, "avx512"))
        return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
               __builtin_cpu_supports("avx512vbmi") && __builtin_cpu_supports("fma");
#endif
    (void)what;
    return 0;
}

/* Every kernel this build has, best first (the order `auto` picks in),
 * NULL-ended.  Constant: the names the command line takes come from it. */
static const nb_kernel *const built[] = {
#if NB_HAVE_X86
    &nb_kernel_avx512, &nb_kernel_avx2,
#endif
    &nb_kernel_w1,     &nb_kernel_reference, NULL,
};
enum { NBUILT = sizeof built / sizeof built[0] - 1 };

static int runs_here(const nb_kernel *k) { return !k->isa || cpu_has(k->isa); }

const nb_kernel *const *nb_kernels_built(void) { return built; }

/* The CPU check runs once, whichever thread asks first. */
static const nb_kernel *available[NBUILT + 1];
static once_flag available_once = ONCE_FLAG_INIT;

static void find_available(void)
{
    int n = 0;
    for (int i = 0; i < NBUILT; i++)
        if (runs_here(built[i]))
            available[n++] = built[i];
    available[n] = NULL;
}

const nb_kernel *const *nb_kernels_available(void)
{
    call_once(&available_once, find_available);
    return available;
}

const nb_kernel *nb_kernel_find(const char *name, const char **why)
{
    const nb_kernel *const *ok = nb_kernels_available();
    if (!strcmp(name, "auto"))
        return ok[0];
    for (; *ok; ok++)
        if (!strcmp(name, (*ok)->name))
            return *ok;
    for (int i = 0; i < NBUILT; i++)
        if (!strcmp(name, built[i]->name)) {
            if (why)
                *why = "this CPU cannot run it";
            return NULL;
        }
    if (why)
        *why = "no such kernel in this build";
    return NULL;
}

double nb_float_ulps(float got, double want)
{
    if (fabs(want) > 0x1.fffffep127)
        return isinf(got) && (got > 0) == (want > 0) ? 0 : INFINITY;
    int e;
    frexp(fabs(want), &e);
    const double ulp = fabs(want) < 0x1p-126 ? 0x1p-149 : ldexp(1.0, e - 24);
    return fabs((double)got - want) / ulp;
}
