/*
 * fcnn_dense_s8.c - int8 dense layer: acc = bias + W x (int32), then requantize (int8 scheme, step 2).
 *
 * Three loops, one result. The accumulation is exact in int32 (validate_qmodel bounds every
 * accumulator), so the order of the MACs does not change a bit.
 * - FCNN_DSP_AVAILABLE (Cortex-M4 with DSP, fast path on): fcnn_dense_s8_dsp below, on the header's
 *   packed layout (fcnn_types.h), for every model whose header chose it (FCNN_DSP_LAYOUT).
 * - portable (and a Cortex-M4 model the DSP layout does not fit): four rows per step, each input loaded
 *   once for the four rows (at -O3 the host compiler vectorises the input loop).
 * - FCNN_NO_FAST_PATH: one MAC per step and the 64-bit requantization as written in the scheme.
 */
#include "fcnn_kernels.h"
#include "fcnn_requant.h"

static inline int8_t requant_row(const fcnn_dense_s8_t *layer, int32_t o, int32_t acc)
{
    return fcnn_requant(acc, layer->multiplier[o], layer->shift[o], layer->output_zp, layer->act_min,
                        layer->act_max);
}

#if defined(FCNN_NO_FAST_PATH)
void fcnn_dense_s8(const fcnn_dense_s8_t *layer, const int8_t *in, int8_t *out)
{
    for (int32_t o = 0; o < layer->out_dim; ++o) {
        const int8_t *w = layer->weights + o * layer->in_dim;
        int32_t acc = layer->bias[o];
        for (int32_t i = 0; i < layer->in_dim; ++i) {
            acc += (int32_t)w[i] * in[i];
        }
        out[o] = requant_row(layer, o, acc);
    }
}

#else

void fcnn_dense_s8(const fcnn_dense_s8_t *layer, const int8_t *in, int8_t *out)
{
    const int32_t n_in = layer->in_dim;
    int32_t o = 0;
    for (; o + 4 <= layer->out_dim; o += 4) {
        const int8_t *w = layer->weights + o * n_in;
        int32_t acc[4] = {layer->bias[o], layer->bias[o + 1], layer->bias[o + 2], layer->bias[o + 3]};
        for (int32_t i = 0; i < n_in; ++i) {
            const int32_t x = in[i];
            acc[0] += w[i] * x;
            acc[1] += w[n_in + i] * x;
            acc[2] += w[2 * n_in + i] * x;
            acc[3] += w[3 * n_in + i] * x;
        }
        for (int32_t r = 0; r < 4; ++r) {
            out[o + r] = requant_row(layer, o + r, acc[r]);
        }
    }
    for (; o < layer->out_dim; ++o) {
        const int8_t *w = layer->weights + o * n_in;
        int32_t acc = layer->bias[o];
        for (int32_t i = 0; i < n_in; ++i) {
            acc += w[i] * in[i];
        }
        out[o] = requant_row(layer, o, acc);
    }
}

#endif

#if FCNN_DSP_AVAILABLE

/*
 * The DSP kernel. A word of the packed weights holds, for rows a = 2p and b = 2p+1 and inputs 2g, 2g+1,
 * the int16 lanes v = 256 * w_b + w_a; the input word holds x'[2g], x'[2g+1] as int16 lanes. Per word:
 *   S += SMLAD(v, x)            = sum (256 w_b + w_a) x'   (mod 2^32)
 *   A += SMLAD(SXTB16(v), x)    = sum w_a x'               (the low byte of each lane is w_a)
 * With S starting at bias_a + 256 bias_b and A at bias_a, A ends as row a's accumulator and S - A as
 * 256 times row b's, exact in int32 (the header checks |acc_b| < 2^23). Three instructions per four
 * MACs, no per-weight unpacking. Three row pairs (a block, six accumulators) share each input load: a
 * step loads two input words (LDRD) and six weight words (two LDMs of three) for 24 MACs, 29 cycles on
 * the Cortex-M4 (blocks of two pairs would take 20 for 16), and a block's fixed cost (entry,
 * requantization, loop) is shared by six rows instead of four. A block's input words are padded to an
 * odd count (the padding word's weights are zero), so its last word always runs after the loop.
 *
 * Requantization: for shift = 32 + k, k >= 1,
 *   (acc * m + 2^(shift-1)) >> shift == (floor(acc * m / 2^32) + 2^(k-1)) >> k     (nested floors)
 * and SMMLA gives floor(acc * m / 2^32) + r in one instruction, r = 2^(k-1) + zp * 2^k (row b: from
 * 256 * acc, k + 8; the header checks that nothing wraps and the result fits an int16 lane). A pair's
 * two results are packed into one register and clamped together: SSAT16 at 127 (act_max), SSUB16 and
 * USAT16 at act_min; one store writes the int16 y - act_min of both rows, what the next layer reads.
 */
#include <arm_acle.h>
#include <stddef.h>
#include <string.h>

typedef struct {
    int32_t s, a; /* S and A of a row pair */
} fcnn_acc_t;

#define FCNN_MAC_WORD(s, a, w, x)                      \
    "smlad %[" s "], %[" w "], %[" x "], %[" s "]\n\t" \
    "sxtb16 %[" w "], %[" w "]\n\t"                    \
    "smlad %[" a "], %[" w "], %[" x "], %[" a "]\n\t"

#define FCNN_PAIR_REGS uint32_t w0, w1, x0, x1

#define FCNN_PAIR_OPERANDS                                                                               \
    [s0] "+r"(acc->s), [a0] "+r"(acc->a), [px] "+r"(px), [pw] "+r"(pw), [x0] "=&r"(x0), [x1] "=&r"(x1), \
        [w0] "=&r"(w0), [w1] "=&r"(w1)

/* One row pair over n_words input words (the last pair of an odd pair count). */
static void macs_one_pair(const uint32_t *pw, const uint32_t *px, int32_t n_words, fcnn_acc_t *acc)
{
    FCNN_PAIR_REGS;
#define FCNN_PAIR_STEP                                                                     \
    "ldrd %[x0], %[x1], [%[px]], #8\n\t" "ldrd %[w0], %[w1], [%[pw]], #8\n\t"                \
    FCNN_MAC_WORD("s0", "a0", "w0", "x0") FCNN_MAC_WORD("s0", "a0", "w1", "x1")
    for (int32_t n = n_words >> 2; n > 0; --n) {
        __asm__ volatile(FCNN_PAIR_STEP FCNN_PAIR_STEP : FCNN_PAIR_OPERANDS : : "memory");
    }
    if (n_words & 2) {
        __asm__ volatile(FCNN_PAIR_STEP : FCNN_PAIR_OPERANDS : : "memory");
    }
    if (n_words & 1) {
        acc->s = __smlad(*pw, *px, acc->s);
        acc->a = __smlad(__sxtb16(*pw), *px, acc->a);
    }
}

/* The last row of an odd row count: its pair partner is the zero padding row, so each lane of the
 * packed weights is w_a itself and one SMLAD per word is the whole sum. */
static int32_t macs_one_row(const uint32_t *pw, const uint32_t *px, int32_t n_words, int32_t acc)
{
    FCNN_PAIR_REGS;
#define FCNN_ROW_STEP                                                                      \
    "ldrd %[x0], %[x1], [%[px]], #8\n\t" "ldrd %[w0], %[w1], [%[pw]], #8\n\t"                \
    "smlad %[a], %[w0], %[x0], %[a]\n\t" "smlad %[a], %[w1], %[x1], %[a]\n\t"
#define FCNN_ROW_OPERANDS                                                                                 \
    [a] "+r"(acc), [px] "+r"(px), [pw] "+r"(pw), [x0] "=&r"(x0), [x1] "=&r"(x1), [w0] "=&r"(w0), [w1] "=&r"(w1)
    for (int32_t n = n_words >> 2; n > 0; --n) {
        __asm__ volatile(FCNN_ROW_STEP FCNN_ROW_STEP : FCNN_ROW_OPERANDS : : "memory");
    }
    if (n_words & 2) {
        __asm__ volatile(FCNN_ROW_STEP : FCNN_ROW_OPERANDS : : "memory");
    }
    if (n_words & 1) {
        acc = __smlad(*pw, *px, acc);
    }
    return acc;
}

/* ACLE has no SMMLA and no PKHBT, and GCC makes two instructions of their C (SMULL + ADD, UXTH + ORR). */
static inline int32_t smmla(int32_t a, int32_t b, int32_t c)
{
    int32_t t;
    __asm__("smmla %0, %1, %2, %3" : "=r"(t) : "r"(a), "r"(b), "r"(c));
    return t;
}

static inline uint32_t pkhbt(int32_t lo, int32_t hi)
{
    uint32_t t;
    __asm__("pkhbt %0, %1, %2, lsl #16" : "=r"(t) : "r"(lo), "r"(hi));
    return t;
}

/* One row: acc -> y - act_min (rq = {mult, r, k}). */
static int16_t requant_one_row(int32_t acc, const int32_t *rq, int32_t act_min)
{
    return (int16_t)__usat(__ssat(smmla(acc, rq[0], rq[1]) >> rq[2], 8) - act_min, 8);
}

/* One pair: the int16 y - act_min of rows a and b, one word (rq = {mult, r, k} of row a, then of row b). */
static void requant_one_pair(const fcnn_acc_t *acc, const int32_t *rq, uint32_t amin, int16_t *out)
{
    const int32_t ya = smmla(acc->a, rq[0], rq[1]) >> rq[2];
    const int32_t yb = smmla(acc->s - acc->a, rq[3], rq[4]) >> rq[5]; /* from 256 * acc_b */
    const uint32_t y = __usat16(__ssub16(__ssat16(pkhbt(ya, yb), 8), amin), 8);
    memcpy(out, &y, sizeof y);
}

/* State of the block loop, in memory: the block asm needs thirteen registers for the MACs. */
typedef struct {
    uint32_t amin; /* act_min in both int16 lanes */
    int16_t *out;
    const int32_t *rq; /* the plan (fcnn_types.h) */
    const uint32_t *x;
    int32_t entry;         /* byte offset of the first pass's first step in the unrolled code (then its address) */
    const uint32_t *x_end; /* x after a block's steps (its last, odd word excluded) */
    const int16_t *end;    /* out after the last block */
} fcnn_blocks_t;

/* The byte offsets the block asm addresses the state at ([lr, #offset]). LDM lr {r0, r1, r5} needs amin,
 * out, rq as consecutive words from offset 0, LDRD r0, r1 x and entry as consecutive words. */
#define FCNN_BLOCKS_AMIN 0
#define FCNN_BLOCKS_OUT 4
#define FCNN_BLOCKS_RQ 8
#define FCNN_BLOCKS_X 12
#define FCNN_BLOCKS_ENTRY 16
#define FCNN_BLOCKS_X_END 20
#define FCNN_BLOCKS_END 24

#define FCNN_CHECK_BLOCKS(field, offset)                                                          \
    typedef char fcnn_check_blocks_##field##_offset[offsetof(fcnn_blocks_t, field) == (offset) && \
                                                    sizeof(((fcnn_blocks_t *)0)->field) == 4 ? 1 : -1]
FCNN_CHECK_BLOCKS(amin, FCNN_BLOCKS_AMIN);
FCNN_CHECK_BLOCKS(out, FCNN_BLOCKS_OUT);
FCNN_CHECK_BLOCKS(rq, FCNN_BLOCKS_RQ);
FCNN_CHECK_BLOCKS(x, FCNN_BLOCKS_X);
FCNN_CHECK_BLOCKS(entry, FCNN_BLOCKS_ENTRY);
FCNN_CHECK_BLOCKS(x_end, FCNN_BLOCKS_X_END);
FCNN_CHECK_BLOCKS(end, FCNN_BLOCKS_END);
typedef char fcnn_check_blocks_ldm_amin_out_rq[FCNN_BLOCKS_AMIN == 0 && FCNN_BLOCKS_OUT == FCNN_BLOCKS_AMIN + 4 &&
                                               FCNN_BLOCKS_RQ == FCNN_BLOCKS_OUT + 4 ? 1 : -1];
typedef char fcnn_check_blocks_ldrd_x_entry[FCNN_BLOCKS_ENTRY == FCNN_BLOCKS_X + 4 ? 1 : -1];

#define FCNN_STR_(x) #x
#define FCNN_STR(x) FCNN_STR_(x)
#define FCNN_STATE(field) "[lr, #" FCNN_STR(FCNN_BLOCKS_##field) "]"

/* Steps per pass of the unrolled MAC code, and the bytes of one step (21 32-bit instructions). */
#define FCNN_UNROLL 6
#define FCNN_STEP_BYTES 84
#define FCNN_BLOCK_PAIRS 3 /* toolchain/deploy/dsp_layout.py BLOCK_PAIRS */

/* The requantization of one pair: a = row a's accumulator and s its pair's S, in the registers named;
 * rq (r5) the pair's six constants, read three at a time into r2-r4; r0 act_min in both lanes; r1 out. */
#define FCNN_ROW(acc) "ldmia r5!, {r2, r3, r4}\n\t" "smmla " acc ", " acc ", r2, r3\n\t" "asr " acc ", " acc ", r4\n\t"
#define FCNN_REQUANT_PAIR(s, a)                                                                   \
    "sub " s ", " s ", " a "\n\t" /* 256 * acc_b */                                               \
    FCNN_ROW(a) FCNN_ROW(s)                                                                       \
    "pkhbt " a ", " a ", " s ", lsl #16\n\t" "ssat16 " a ", #8, " a "\n\t"                        \
    "ssub16 " a ", " a ", r0\n\t" "usat16 " a ", #8, " a "\n\t" "str " a ", [r1], #4\n\t"

/* One input word (the register x) into the block's three pairs, their weight words read into r1-r3. */
#define FCNN_BLOCK_WORD(x)                                                          \
    "ldmia r12!, {r1, r2, r3}\n\t"                                                  \
    "smlad r6, r1, " x ", r6\n\t" "sxtb16 r1, r1\n\t" "smlad r7, r1, " x ", r7\n\t" \
    "smlad r8, r2, " x ", r8\n\t" "sxtb16 r2, r2\n\t" "smlad r9, r2, " x ", r9\n\t" \
    "smlad r10, r3, " x ", r10\n\t" "sxtb16 r3, r3\n\t" "smlad r11, r3, " x ", r11\n\t"

#define FCNN_BLOCK_STEP "ldrd r4, r5, [r0], #8\n\t" FCNN_BLOCK_WORD("r4") FCNN_BLOCK_WORD("r5")
#define FCNN_STEPS_2 FCNN_BLOCK_STEP FCNN_BLOCK_STEP
#if FCNN_UNROLL == 6
#define FCNN_UNROLLED FCNN_STEPS_2 FCNN_STEPS_2 FCNN_STEPS_2
#else
#define FCNN_UNROLLED FCNN_STEPS_2 FCNN_STEPS_2 FCNN_STEPS_2 FCNN_STEPS_2
#endif

/* Every block of three pairs; returns the weight pointer after them. r0 inputs, then act_min; r1-r3
 * weights, then out and requantization constants; r4 r5 inputs, then constants and rq; r6-r11 S0 A0 S1
 * A1 S2 A2; r12 weights; lr the state. The MACs enter the unrolled steps part-way (Duff's device), pass
 * through them until the inputs reach x_end, then take the block's last (odd) input word. */
static const uint32_t *blocks(fcnn_blocks_t *state, const uint32_t *weights)
{
    register const uint32_t *pw __asm__("r12") = weights;
    register fcnn_blocks_t *st __asm__("lr") = state;
    __asm__ volatile(
        "ldr r1, " FCNN_STATE(ENTRY) "\n\t"
        "adr r2, 2f\n\t"
        "add r1, r1, r2\n\t"
        "str r1, " FCNN_STATE(ENTRY) "\n\t" /* the entry offset becomes the entry address */
        "ldr r5, " FCNN_STATE(RQ) "\n\t"
        "ldmia r5!, {r6, r7, r8, r9, r10, r11}\n\t" /* S0 A0 S1 A1 S2 A2 of the first block */
        "str r5, " FCNN_STATE(RQ) "\n\t"
        "1:\n\t"
        "ldrd r0, r1, " FCNN_STATE(X) "\n\t" /* x, entry */
        "mov pc, r1\n\t"
        "2:\n\t" FCNN_UNROLLED
        "3:\n\t"
        ".if 3b - 2b != " FCNN_STR(FCNN_UNROLL) " * " FCNN_STR(FCNN_STEP_BYTES) "\n\t"
        ".error \"the unrolled steps are not FCNN_UNROLL * FCNN_STEP_BYTES bytes\"\n\t"
        ".endif\n\t"
        "ldr r1, " FCNN_STATE(X_END) "\n\t"
        "cmp r0, r1\n\t"
        "bne 2b\n\t"
        "ldr r4, [r0]\n\t" FCNN_BLOCK_WORD("r4")
        "ldm lr, {r0, r1, r5}\n\t" /* amin, out, rq */
        FCNN_REQUANT_PAIR("r6", "r7") FCNN_REQUANT_PAIR("r8", "r9") FCNN_REQUANT_PAIR("r10", "r11")
        "ldmia r5!, {r6, r7, r8, r9, r10, r11}\n\t" /* the next block's starts (or what ends the plan) */
        "str r1, " FCNN_STATE(OUT) "\n\t"
        "str r5, " FCNN_STATE(RQ) "\n\t"
        "ldr r2, " FCNN_STATE(END) "\n\t"
        "cmp r1, r2\n\t"
        "blo 1b\n\t"
        : "+r"(pw), "+r"(st)
        :
        : "r0", "r1", "r2", "r3", "r4", "r5", "r6", "r7", "r8", "r9", "r10", "r11", "cc", "memory");
    return pw;
}

void fcnn_dense_s8_dsp(const fcnn_dense_s8_t *layer, const int16_t *in, int16_t *out)
{
    const int32_t n_words = (layer->in_dim + 1) >> 1;
    const int32_t n_pairs = (layer->out_dim + 1) >> 1;
    const int32_t n_blocks = n_pairs / FCNN_BLOCK_PAIRS;
    const uint32_t amin = ((uint32_t)layer->act_min & 0xFFFFu) * 0x10001u;
    const uint32_t *x = (const uint32_t *)(const void *)in;
    const uint32_t *pw = layer->packed;
    const int32_t *rq = layer->requant;
    if (n_blocks > 0) {
        const int32_t n_steps = (n_words | 1) >> 1; /* a block's words are padded to an odd count */
        int32_t skipped = FCNN_UNROLL - n_steps;    /* the steps the first pass skips (it enters part-way) */
        while (skipped < 0) {
            skipped += FCNN_UNROLL;
        }
        fcnn_blocks_t state = {amin, out, rq, x, skipped * FCNN_STEP_BYTES, x + 2 * n_steps,
                               out + 2 * FCNN_BLOCK_PAIRS * n_blocks};
        pw = blocks(&state, pw);
        rq = state.rq - 2 * FCNN_BLOCK_PAIRS; /* the loop read the next block's starts ahead */
        out = state.out;
    }
    /* The pairs after the last block, each {S0 A0} and its rows' constants; the last row of an odd row
     * count has the zero padding row as its partner, so one SMLAD per word is its whole sum. */
    for (int32_t p = FCNN_BLOCK_PAIRS * n_blocks; p < n_pairs; ++p, pw += n_words, rq += 8, out += 2) {
        if (p == n_pairs - 1 && (layer->out_dim & 1)) {
            out[0] = requant_one_row(macs_one_row(pw, x, n_words, rq[1]), rq + 2, layer->act_min);
        } else {
            fcnn_acc_t acc = {rq[0], rq[1]};
            macs_one_pair(pw, x, n_words, &acc);
            requant_one_pair(&acc, rq + 2, amin, out);
        }
    }
}

#endif /* FCNN_DSP_AVAILABLE */
