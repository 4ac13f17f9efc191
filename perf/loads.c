/* loads.c: nimbus-loads, what reading one fetch's texels costs this CPU:
 * a vector of lanes' elements, each from its own random index, by a
 * hardware gather or by scalar loads put into a vector, from tables of a
 * few sizes.  The kernels' choices rest on it: the 8-byte pack read by
 * scalar loads, float pairs by 64-bit gathers, and no 16-bit light texel
 * (docs/measurements.md, 'The kept-light march, counted').  Each method is
 * compiled for its instruction set by a target attribute, and runs only
 * where the CPU has it. */
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#include <immintrin.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

enum { NIDX = 1 << 12 }; /* indices a pass: 16 KB of them, in L1 */

static volatile uint64_t sink; /* what the methods read goes here: no load is dropped */

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Each method reads NIDX lanes' elements at idx[] (texel indices into a
 * table of floats; an 8-byte element is texels i and i + 1) and returns
 * a sum of what it read, so that no load is dropped. */
typedef uint64_t (*method_fn)(const float *tab, const uint32_t *idx);

__attribute__((target("avx512f"))) static uint64_t gather16x4(const float *tab, const uint32_t *idx)
{
    __m512i acc = _mm512_setzero_si512();
    for (int k = 0; k < NIDX; k += 16) {
        const __m512i id = _mm512_loadu_si512(idx + k);
        acc = _mm512_add_epi32(acc, _mm512_i32gather_epi32(id, (const void *)tab, 4));
    }
    return (uint64_t)(uint32_t)_mm512_reduce_add_epi32(acc);
}

__attribute__((target("avx512f"))) static uint64_t gather16x8(const float *tab, const uint32_t *idx)
{
    __m512i acc = _mm512_setzero_si512();
    for (int k = 0; k < NIDX; k += 16) {
        const __m512i id = _mm512_loadu_si512(idx + k);
        acc = _mm512_add_epi64(
            acc, _mm512_i32gather_epi64(_mm512_castsi512_si256(id), (const void *)tab, 4));
        acc = _mm512_add_epi64(
            acc, _mm512_i32gather_epi64(_mm512_extracti64x4_epi64(id, 1), (const void *)tab, 4));
    }
    return (uint64_t)_mm512_reduce_add_epi64(acc);
}

__attribute__((target("avx512f"))) static uint64_t scalar16x8(const float *tab, const uint32_t *idx)
{
    __m512i acc = _mm512_setzero_si512();
    for (int k = 0; k < NIDX; k += 16) {
        uint64_t q[16];
        for (int j = 0; j < 16; j++)
            memcpy(&q[j], tab + idx[k + j], 8);
        acc = _mm512_add_epi64(acc, _mm512_loadu_si512(q));
        acc = _mm512_add_epi64(acc, _mm512_loadu_si512(q + 8));
    }
    return (uint64_t)_mm512_reduce_add_epi64(acc);
}

__attribute__((target("avx2"))) static uint64_t sum_epi64(__m256i a)
{
    uint64_t v[4];
    _mm256_storeu_si256((__m256i *)v, a);
    return v[0] + v[1] + v[2] + v[3];
}

__attribute__((target("avx2"))) static uint64_t gather8x4(const float *tab, const uint32_t *idx)
{
    __m256i acc = _mm256_setzero_si256();
    for (int k = 0; k < NIDX; k += 8) {
        const __m256i id = _mm256_loadu_si256((const __m256i *)(idx + k));
        acc = _mm256_add_epi32(acc, _mm256_i32gather_epi32((const int *)tab, id, 4));
    }
    return sum_epi64(acc);
}

__attribute__((target("avx2"))) static uint64_t gather8x8(const float *tab, const uint32_t *idx)
{
    __m256i acc = _mm256_setzero_si256();
    for (int k = 0; k < NIDX; k += 8) {
        const __m256i id = _mm256_loadu_si256((const __m256i *)(idx + k));
        const long long *base = (const long long *)(const void *)tab;
        acc = _mm256_add_epi64(acc, _mm256_i32gather_epi64(base, _mm256_castsi256_si128(id), 4));
        acc =
            _mm256_add_epi64(acc, _mm256_i32gather_epi64(base, _mm256_extracti128_si256(id, 1), 4));
    }
    return sum_epi64(acc);
}

__attribute__((target("avx2"))) static uint64_t scalar8x8(const float *tab, const uint32_t *idx)
{
    __m256i acc = _mm256_setzero_si256();
    for (int k = 0; k < NIDX; k += 8) {
        uint64_t q[8];
        for (int j = 0; j < 8; j++)
            memcpy(&q[j], tab + idx[k + j], 8);
        acc = _mm256_add_epi64(acc, _mm256_loadu_si256((const __m256i *)q));
        acc = _mm256_add_epi64(acc, _mm256_loadu_si256((const __m256i *)(q + 4)));
    }
    return sum_epi64(acc);
}

typedef struct method {
    const char *isa, *what;
    int lanes;
    method_fn fn;
} method;

static const method methods[] = {
    { "avx512f", "one vpgatherdd (16 x 4 bytes)", 16, gather16x4 },
    { "avx512f", "two vpgatherdq (16 x 8 bytes)", 16, gather16x8 },
    { "avx512f", "16 scalar 8-byte loads", 16, scalar16x8 },
    { "avx2", "one vpgatherdd (8 x 4 bytes)", 8, gather8x4 },
    { "avx2", "two vpgatherdq (8 x 8 bytes)", 8, gather8x8 },
    { "avx2", "8 scalar 8-byte loads", 8, scalar8x8 },
};

static int has_isa(const char *isa)
{
    __builtin_cpu_init();
    return !strcmp(isa, "avx512f") ? __builtin_cpu_supports("avx512f")
                                   : __builtin_cpu_supports("avx2");
}

int main(int argc, char **argv)
{
    long reps = 9;
    if (argc == 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
        puts("usage: nimbus-loads [--reps R]\n"
             "What a vector of lanes' texels costs to read on this CPU, each lane from its own\n"
             "random index: hardware gathers against scalar loads, from tables of 64 KiB\n"
             "(past most L1 caches), 1 MiB and 64 MiB (past the caches). The least of R\n"
             "repetitions (default 9), each 64 passes over 2^12 lanes, in ns a vector; the\n"
             "methods this CPU lacks are left out.");
        return 0;
    }
    if (argc == 3 && !strcmp(argv[1], "--reps"))
        reps = strtol(argv[2], NULL, 10);
    else if (argc != 1)
        reps = 0;
    if (reps < 1 || reps > 1000) {
        fputs("nimbus-loads: usage: nimbus-loads [--reps R]  (R: 1..1000)\n", stderr);
        return 2;
    }
    static const size_t sizes[] = { (size_t)64 << 10, (size_t)1 << 20, (size_t)64 << 20 };
    enum { NSIZES = sizeof sizes / sizeof sizes[0] };
    float *tab = malloc(sizes[NSIZES - 1] + 8);
    uint32_t *idx = malloc(NIDX * sizeof *idx);
    if (!tab || !idx) {
        fputs("nimbus-loads: out of memory\n", stderr);
        return 1;
    }
    for (size_t i = 0; i < sizes[NSIZES - 1] / 4 + 2; i++)
        tab[i] = (float)(i & 1023);
    printf("| method | lanes | 64 KiB, ns | 1 MiB, ns | 64 MiB, ns |\n|---|---:|---:|---:|---:|\n");
    for (size_t m = 0; m < sizeof methods / sizeof methods[0]; m++) {
        if (!has_isa(methods[m].isa))
            continue;
        printf("| %s | %d |", methods[m].what, methods[m].lanes);
        for (int s = 0; s < NSIZES; s++) {
            uint32_t x = 12345u; /* the same indices for every method */
            const uint32_t texels = (uint32_t)(sizes[s] / 4);
            for (int i = 0; i < NIDX; i++) {
                x = x * 1664525u + 1013904223u;
                idx[i] = (uint32_t)(((uint64_t)x * texels) >> 32);
            }
            const int passes = 64; /* a timed repetition: 64 passes over the indices */
            double best = 1e30;
            for (long r = 0; r < reps; r++) {
                const double t0 = now();
                for (int p = 0; p < passes; p++)
                    sink += methods[m].fn(tab, idx);
                const double t = now() - t0;
                best = t < best ? t : best;
            }
            printf(" %.2f |", best / ((double)passes * NIDX / methods[m].lanes) * 1e9);
        }
        printf("\n");
    }
    free(tab);
    free(idx);
    return 0;
}
