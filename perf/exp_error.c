/* exp_error.c: nimbus-exp-error, each kernel's e^x and e^x - 1 (the
 * march's: nb_kernel.exp) against double libm on every float of
 * [-104, 89], or every K-th (--every K): the largest error in ulps and
 * where.  kernels/exp_simd.h quotes its output. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kernel.h"

int main(int argc, char **argv)
{
    long every = 1;
    if (argc == 3 && !strcmp(argv[1], "--every"))
        every = strtol(argv[2], NULL, 10);
    if (argc == 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
        puts("usage: nimbus-exp-error [--every K]\n"
             "Each kernel's e^x and e^x - 1 against double libm on every float (or every K-th)\n"
             "of [-104, 89]: the largest error in ulps, and where.");
        return 0;
    }
    if ((argc != 1 && argc != 3) || every < 1 || every > 1000000000) {
        fputs("nimbus-exp-error: usage: nimbus-exp-error [--every K]  (K: 1..1e9)\n", stderr);
        return 2;
    }
    enum { CHUNK = 1 << 16 };
    static float x[CHUNK], e[CHUNK], m[CHUNK];
    const float ends[2] = { 89.0f, -104.0f };
    uint32_t top[2];
    memcpy(top, ends, sizeof top);
    printf("| kernel | floats | exp, ulps | at x | expm1, ulps | at x "
           "|\n|---|---:|---:|---:|---:|---:|\n");
    for (const nb_kernel *const *k = nb_kernels_available(); *k; k++) {
        if ((*k)->exact_rays)
            continue;
        double we = 0, wm = 0;
        float xe = 0, xm = 0;
        uint64_t count = 0;
        for (int sign = 0; sign < 2; sign++) { /* by their bits: +0 to 89, -0 to -104 */
            uint64_t b = sign ? 0x80000000u : 0;
            while (b <= top[sign]) {
                int n = 0;
                for (; n < CHUNK && b <= top[sign]; n++, b += (uint64_t)every) {
                    const uint32_t u = (uint32_t)b;
                    memcpy(&x[n], &u, sizeof u);
                }
                (*k)->exp(n, x, e, m);
                for (int i = 0; i < n; i++) {
                    const double ue = nb_float_ulps(e[i], exp((double)x[i])),
                                 um = nb_float_ulps(m[i], expm1((double)x[i]));
                    if (ue > we)
                        we = ue, xe = x[i];
                    if (um > wm)
                        wm = um, xm = x[i];
                }
                count += (uint64_t)n;
            }
        }
        printf("| %s | %llu | %.3f | %.9g | %.3f | %.9g |\n", (*k)->name, (unsigned long long)count,
               we, xe, wm, xm);
        fflush(stdout);
    }
    return 0;
}
