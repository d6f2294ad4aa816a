/*
 * fcnn_types.h - parameter structs of the FCNN firmware model.
 *
 * The generated header fcnn_model.h (toolchain.deploy) fills these structs with the model's numbers;
 * the kernels in src/ read them. No layer size lives in the C code: everything comes from here.
 * Integer arithmetic is specified in docs/contracts.md ("int8 scheme") and mirrored bit for bit by the
 * Python golden model (toolchain/deploy/golden.py).
 */
#ifndef FCNN_TYPES_H
#define FCNN_TYPES_H

#include <stdint.h>

/* Input quantization, per input channel c, from the raw int16 CAN counts:
 *   q[c] = sat_s8( ((int64)raw[c] * mult[c] + bias[c]) >> shift[c] )      (arithmetic shift)
 * bias[c] already holds the zero point and the rounding half. */
typedef struct {
    int32_t n_inputs;
    const int32_t *mult;
    const int32_t *bias;
    const int32_t *shift;
    /* DSP layout, when every channel allows it, instead of mult/bias/shift: [n_inputs][4]
     * {m, bias_lo, bias_hi, j}, q[c] = sat_s8(hi32((int64)raw[c] * m + bias64) >> j) (the same value:
     * toolchain/deploy/dsp_layout.py dsp_input). NULL otherwise. */
    const int32_t *fast;
} fcnn_input_quant_t;

/* FCNN_DSP_AVAILABLE: the Cortex-M4 int8 kernel can be built (DSP extension, fast path on). The generated
 * header then lays the int8 layers out for it and defines FCNN_DSP_LAYOUT 1, unless the model falls
 * outside the bounds that kernel relies on (toolchain/deploy/dsp_layout.py checks them offline); otherwise
 * it lays them out plainly for the portable kernels (FCNN_DSP_LAYOUT 0). Both give the same bits. */
#if defined(__ARM_FEATURE_DSP) && !defined(FCNN_NO_FAST_PATH)
#define FCNN_DSP_AVAILABLE 1
#else
#define FCNN_DSP_AVAILABLE 0
#endif

/* FCNN_WEIGHTS_IN_RAM (GCC and Clang): the generated header's arrays go in data sections of their own
 * (.data.<name>), which the start-up code copies from flash to RAM, so inference reads its weights without
 * flash wait states (5 on an STM32F4 at 168 MHz) at the cost of their size in RAM. Off by default. */
#if defined(FCNN_WEIGHTS_IN_RAM) && defined(__GNUC__)
#define FCNN_PLACE(name) __attribute__((section(".data." #name)))
#else
#define FCNN_PLACE(name)
#endif

/* One int8 dense layer, weights symmetric per output channel:
 *   acc[o] = bias[o] + sum_i weights[o * in_dim + i] * x[i]                 (int32; input zp folded in bias)
 *   y[o]   = clamp(output_zp + ((int64)acc[o] * multiplier[o] + (1 << (shift[o] - 1))) >> shift[o],
 *                  act_min, act_max)                                          (ReLU = act_min at zero point)
 *
 * DSP layout (FCNN_DSP_LAYOUT 1; weights, bias, multiplier, shift are NULL). The layer reads int16 inputs
 * x'[i] = x[i] - in_offset (in_offset 0 for layer 0, the previous layer's act_min after it) and writes
 * y - act_min as int16. Rows go in pairs a = 2p, b = 2p+1, a zero row pads an odd count:
 * - packed: one int16 lane per input, v = 256 * w[b][i] + w[a][i], two lanes a word (inputs 2g, 2g+1);
 *   the words of three pairs (a block) interleaved, the block's words padded to an odd count; the pairs
 *   after the last block in input order (see fcnn_dense_s8.c and toolchain/deploy/dsp_layout.py).
 * - requant, the plan: per block of three pairs the accumulator starts S0 A0 S1 A1 S2 A2, each pair's
 *   {bias_a + 256 * bias_b (mod 2^32), bias_a} with in_offset folded into both biases, then per row
 *   {mult, r, k}: row a: shift = 32 + k, r = 2^(k-1) + output_zp * 2^k; row b is requantized from
 *   256 * acc, so its k and r carry 8 more bits; y = clamp(SMMLA(acc, mult, r) >> k, act_min, 127).
 *   Each pair after the last block follows as {S0 A0} and its two rows (one if the other is the padding
 *   row); zero words follow until six words come after the last block. */
typedef struct {
    int32_t in_dim;
    int32_t out_dim;
    const int8_t *weights;     /* [out_dim][in_dim], row-major (plain layout) */
    const int32_t *bias;       /* [out_dim] (plain layout) */
    const int32_t *multiplier; /* [out_dim], in [2^30, 2^31) (plain layout) */
    const int32_t *shift;      /* [out_dim], total right shift, 1..62 (plain layout) */
    const uint32_t *packed;    /* DSP layout: the weight words */
    const int32_t *requant;    /* DSP layout: the plan, see above */
    int8_t output_zp;
    int8_t act_min;
    int8_t act_max;
} fcnn_dense_s8_t;

/* One float dense layer: y[o] = bias[o] + sum_i weights[o * in_dim + i] * x[i], then ReLU if relu != 0.
 * The first layer has the input standardization folded in, so it takes physical units. */
typedef struct {
    int32_t in_dim;
    int32_t out_dim;
    const float *weights; /* [out_dim][in_dim], row-major */
    const float *bias;    /* [out_dim] */
    int32_t relu;
} fcnn_dense_f32_t;

/* The whole model as the generated header lays it out (fcnn_model.h defines `fcnn_model`). */
typedef struct {
    int32_t n_layers;
    int32_t max_width;                  /* widest tensor, inputs included */
    const fcnn_input_quant_t *input;
    const fcnn_dense_s8_t *layers_s8;   /* [n_layers] */
    const fcnn_dense_f32_t *layers_f32; /* [n_layers] */
    const float *dbc_scale;             /* [n_inputs]: physical = raw * dbc_scale + dbc_offset */
    const float *dbc_offset;
    int32_t output_zp;
    float output_scale;                 /* Nm/kg per int8 step */
    int32_t counts_mult;                /* int8 -> DBC hip_moment counts: see fcnn_moment_counts() */
    int32_t counts_shift;
    const char *hash;                   /* sha256 of every number above, hex */
} fcnn_model_t;

#endif /* FCNN_TYPES_H */
