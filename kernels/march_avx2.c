/* march_avx2.c: the SIMD march at width 8, AVX2 + FMA.  Compiled with
 * -mavx2 -mfma; run only where the CPU has both (dispatch.c). */
#include "simd_avx2.h"
#define KERNEL_NAME "avx2"
#define KERNEL_ISA  "avx2"
#include "march_simd.h"
