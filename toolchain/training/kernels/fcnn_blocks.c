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

#if defined(__x86_64__) && defined(__GNUC__)
#define FUSED_STEP 1
#include <immintrin.h>
#define TARGET_FMA __attribute__((target("avx2,fma")))
#define MR 5 /* rows of a matmul register tile: the hidden width 50 is 10 tiles */
#define MASK __m256i
#define EVAL_CHUNK 256 /* validation rows per pass of fcnn_eval_sse */
#else
#define FUSED_STEP 0
#endif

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

/* 1 when this library has the fused step and the CPU runs it (AVX2 and FMA). */
int fcnn_fused_step_available(void)
{
#if FUSED_STEP
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
    return 0;
#endif
}

/* Elements of the fused step's work buffer (fcnn_step.inc). */
long fcnn_step_work_size(int L, int I, int F, int B)
{
    const long wide = I > F ? I : F;
    return (long)I * B + 2L * L * F * B + 2L * L * F + wide * B + 2L * F * B + 3L * B + (long)B * I;
}

/* Elements of fcnn_eval_sse's work buffer (fcnn_step.inc). */
long fcnn_eval_work_size(int L, int I, int F)
{
#if FUSED_STEP
    const long wide = I > F ? I : F, chunk = EVAL_CHUNK;
    return (long)F * (I + (L - 1L) * F) + (long)L * F + chunk * I + chunk + wide * chunk + (long)F * chunk;
#else
    (void)L, (void)I, (void)F;
    return 0;
#endif
}

#define REAL float
#define NAME(name) name##_f32
#define SQRT sqrtf
#include "fcnn_blocks.inc"
#if FUSED_STEP
/* The lanes added as ((l0 + l4) + (l2 + l6)) + ((l1 + l5) + (l3 + l7)), as lane_total does. */
static inline TARGET_FMA float hsum_f32(__m256 v)
{
    const __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    const __m128 t = _mm_add_ps(s, _mm_movehl_ps(s, s));
    return _mm_cvtss_f32(_mm_add_ss(t, _mm_shuffle_ps(t, t, 1)));
}

/* out[c * ld_out + r] = in[r * ld_in + c] for an 8 x 8 block. */
static inline TARGET_FMA void transpose8_f32(const float *in, long ld_in, float *out, long ld_out)
{
    __m256 r[8], t[8], u[8];
    for (int i = 0; i < 8; i++) r[i] = _mm256_loadu_ps(in + i * ld_in);
    for (int i = 0; i < 8; i += 2) {
        t[i] = _mm256_unpacklo_ps(r[i], r[i + 1]);
        t[i + 1] = _mm256_unpackhi_ps(r[i], r[i + 1]);
    }
    for (int i = 0; i < 8; i += 4) {
        u[i] = _mm256_shuffle_ps(t[i], t[i + 2], _MM_SHUFFLE(1, 0, 1, 0));
        u[i + 1] = _mm256_shuffle_ps(t[i], t[i + 2], _MM_SHUFFLE(3, 2, 3, 2));
        u[i + 2] = _mm256_shuffle_ps(t[i + 1], t[i + 3], _MM_SHUFFLE(1, 0, 1, 0));
        u[i + 3] = _mm256_shuffle_ps(t[i + 1], t[i + 3], _MM_SHUFFLE(3, 2, 3, 2));
    }
    for (int i = 0; i < 4; i++) {
        _mm256_storeu_ps(out + i * ld_out, _mm256_permute2f128_ps(u[i], u[i + 4], 0x20));
        _mm256_storeu_ps(out + (i + 4) * ld_out, _mm256_permute2f128_ps(u[i], u[i + 4], 0x31));
    }
}

#define VEC __m256
#define VL 8
#define VHSUM hsum_f32
#define VTRANSPOSE_BLOCK transpose8_f32
#define VZERO _mm256_setzero_ps
#define VLOAD _mm256_loadu_ps
#define VSTORE _mm256_storeu_ps
#define VMASKLOAD _mm256_maskload_ps
#define VMASKSTORE _mm256_maskstore_ps
#define VSET1 _mm256_set1_ps
#define VFMA _mm256_fmadd_ps
#define VADD _mm256_add_ps
#define VSUB _mm256_sub_ps
#define VMUL _mm256_mul_ps
#define VDIV _mm256_div_ps
#define VSQRT _mm256_sqrt_ps
#define VAND _mm256_and_ps
#define VMAX _mm256_max_ps
#define VCMPGT(a, b) _mm256_cmp_ps(a, b, _CMP_GT_OQ)
#define VCASTMASK _mm256_castsi256_ps
#define VMASK(r) _mm256_cmpgt_epi32(_mm256_set1_epi32(r), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7))
#include "fcnn_step.inc"
#undef VEC
#undef VL
#undef VZERO
#undef VLOAD
#undef VSTORE
#undef VMASKLOAD
#undef VMASKSTORE
#undef VSET1
#undef VFMA
#undef VADD
#undef VSUB
#undef VMUL
#undef VDIV
#undef VSQRT
#undef VAND
#undef VMAX
#undef VCMPGT
#undef VCASTMASK
#undef VHSUM
#undef VTRANSPOSE_BLOCK
#undef VMASK
#endif
#undef REAL
#undef NAME
#undef SQRT

#define REAL double
#define NAME(name) name##_f64
#define SQRT sqrt
#include "fcnn_blocks.inc"
#if FUSED_STEP
/* The lanes added as (l0 + l2) + (l1 + l3), as lane_total does for 8 lanes. */
static inline TARGET_FMA double hsum_f64(__m256d v)
{
    const __m128d s = _mm_add_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd(v, 1));
    return _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)));
}

/* out[c * ld_out + r] = in[r * ld_in + c] for a 4 x 4 block. */
static inline TARGET_FMA void transpose4_f64(const double *in, long ld_in, double *out, long ld_out)
{
    __m256d r[4], t[4];
    for (int i = 0; i < 4; i++) r[i] = _mm256_loadu_pd(in + i * ld_in);
    t[0] = _mm256_unpacklo_pd(r[0], r[1]);
    t[1] = _mm256_unpackhi_pd(r[0], r[1]);
    t[2] = _mm256_unpacklo_pd(r[2], r[3]);
    t[3] = _mm256_unpackhi_pd(r[2], r[3]);
    _mm256_storeu_pd(out, _mm256_permute2f128_pd(t[0], t[2], 0x20));
    _mm256_storeu_pd(out + ld_out, _mm256_permute2f128_pd(t[1], t[3], 0x20));
    _mm256_storeu_pd(out + 2 * ld_out, _mm256_permute2f128_pd(t[0], t[2], 0x31));
    _mm256_storeu_pd(out + 3 * ld_out, _mm256_permute2f128_pd(t[1], t[3], 0x31));
}

#define VEC __m256d
#define VL 4
#define VHSUM hsum_f64
#define VTRANSPOSE_BLOCK transpose4_f64
#define VZERO _mm256_setzero_pd
#define VLOAD _mm256_loadu_pd
#define VSTORE _mm256_storeu_pd
#define VMASKLOAD _mm256_maskload_pd
#define VMASKSTORE _mm256_maskstore_pd
#define VSET1 _mm256_set1_pd
#define VFMA _mm256_fmadd_pd
#define VADD _mm256_add_pd
#define VSUB _mm256_sub_pd
#define VMUL _mm256_mul_pd
#define VDIV _mm256_div_pd
#define VSQRT _mm256_sqrt_pd
#define VAND _mm256_and_pd
#define VMAX _mm256_max_pd
#define VCMPGT(a, b) _mm256_cmp_pd(a, b, _CMP_GT_OQ)
#define VCASTMASK _mm256_castsi256_pd
#define VMASK(r) _mm256_cmpgt_epi64(_mm256_set1_epi64x(r), _mm256_setr_epi64x(0, 1, 2, 3))
#include "fcnn_step.inc"
#endif
