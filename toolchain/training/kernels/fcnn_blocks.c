/* The elementwise half of a batched FCNN training step: BatchNorm (batch statistics), ReLU and
 * dropout of one hidden layer, forward and backward, for k models at once.
 *
 * Layout is feature-major: model m's Linear output for unit f is the row z[(m * F + f) * B + j],
 * j < n_valid[m] the rows of its batch in use (a last, partial batch is padded to B; padded rows
 * are ignored and written as zeros). Parameters are read from, and their gradients written to,
 * strided per-model rows (`pstride`, `gstride` elements apart).
 *
 * Dropout masks come from a counter-based hash (see toolchain/training/dropout.py, the one
 * definition both trainers share): unit u = (layer * F + f) * B + j of a step with 64-bit key K is
 * kept when mix(mix(u ^ lo(K)) ^ hi(K)) >= threshold, so no mask is ever stored or read.
 *
 * Every sum is taken over LANES fixed partial sums combined in a fixed order, and the library is
 * built without FMA contraction: these kernels' results do not depend on the vector width the
 * compiler picks (the matmuls beside them are MKL's, which may differ between CPU types).
 */
#include <math.h>
#include <stdint.h>

#define LANES 8

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define VECTOR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define VECTOR_CLONES
#endif

static inline uint32_t mix32(uint32_t x)
{
    x ^= x >> 16;
    x *= 0x7feb352dU;
    x ^= x >> 15;
    x *= 0x846ca68bU;
    x ^= x >> 16;
    return x;
}

static inline uint32_t unit_bits(uint32_t unit, uint32_t key_lo, uint32_t key_hi)
{
    return mix32(mix32(unit ^ key_lo) ^ key_hi);
}

/* The bits of one unit, as the forward kernels compute them inline (for tests against dropout.py). */
uint32_t fcnn_dropout_bits(uint64_t key, uint32_t unit)
{
    return unit_bits(unit, (uint32_t)key, (uint32_t)(key >> 32));
}

#define REAL float
#define NAME(name) name##_f32
#define SQRT sqrtf
#include "fcnn_blocks.inc"
#undef REAL
#undef NAME
#undef SQRT

#define REAL double
#define NAME(name) name##_f64
#define SQRT sqrt
#include "fcnn_blocks.inc"
