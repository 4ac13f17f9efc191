/* march_avx512.c: the SIMD march at width 16, AVX-512F.  Compiled with
 * -mavx512f -mfma; run only where the CPU has AVX-512F (dispatch.c). */
#include "simd_avx512.h"
#define KERNEL_NAME "avx512"
#include "march_simd.h"
