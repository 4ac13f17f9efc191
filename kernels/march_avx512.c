/* march_avx512.c: the SIMD march at width 16, AVX-512 (F, BW, VBMI).
 * Compiled with -mavx512f -mavx512bw -mavx512vbmi -mfma; run only where the
 * CPU has all four (dispatch.c).  Reads 8-bit grids through the 8-byte
 * neighbourhood pack. */
#include "simd_avx512.h"
#define KERNEL_NAME "avx512"
#define KERNEL_ISA  "avx512"
#include "march_simd.h"
