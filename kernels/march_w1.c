/* march_w1.c: the SIMD march at width 1 in portable C: the fallback that
 * runs everywhere, and the baseline the wider kernels are measured
 * against.  Kernel name "scalar". */
#include "simd_scalar.h"
#define KERNEL_NAME "scalar"
#define KERNEL_ISA  NULL
#include "march_simd.h"
