/*
 * fcnn_tcn.c - the int8 causal TCN streamed one sample at a time.
 *
 * Convolution l reads its input at t, t - d_l, ..., t - (k - 1) d_l: it keeps the last (k - 1) d_l + 1
 * inputs in a ring (rows of C_in int8 values), gathers its k taps oldest first into one vector and runs
 * the FCNN's int8 dense kernel on it (the header lays each convolution out as a dense layer over
 * k * C_in inputs, tap-major). After a reset the first sample fills every ring, as if it had been there
 * for a whole window. Static state: one stream per image. Build it with the FCNN's src/fcnn_dense_s8.c
 * and src/fcnn_quantize_input.c, -Iinclude -Isrc -Itcn and the folder of fcnn_tcn_model.h.
 */
#include <string.h>

#include "fcnn_kernels.h"
#include "fcnn_tcn.h"
#include "fcnn_tcn_model.h"

static int8_t history[FCNN_TCN_HISTORY_BYTES];
static int32_t newest[FCNN_TCN_N_CONVS]; /* ring row of each convolution's newest input */
static int32_t started;

void fcnn_tcn_reset(void)
{
    started = 0;
}

int8_t fcnn_tcn_step(const int16_t *raw)
{
    int8_t x[FCNN_TCN_MAX_WIDTH];
    int8_t y[FCNN_TCN_MAX_WIDTH];
    int8_t taps[FCNN_TCN_MAX_TAPS];
    int8_t *ring = history;
    fcnn_quantize_input_s8(&fcnn_input_quant, raw, x);
    for (int32_t l = 0; l < FCNN_TCN_N_CONVS; ++l) {
        const int32_t c = fcnn_tcn_in_channels[l];
        const int32_t d = fcnn_tcn_dilations[l];
        const int32_t span = (FCNN_TCN_KERNEL - 1) * d + 1;
        if (!started) {
            for (int32_t r = 0; r < span; ++r) {
                memcpy(ring + r * c, x, (size_t)c);
            }
            newest[l] = span - 1;
        } else {
            newest[l] = newest[l] + 1 == span ? 0 : newest[l] + 1;
            memcpy(ring + newest[l] * c, x, (size_t)c);
        }
        for (int32_t tap = 0; tap < FCNN_TCN_KERNEL; ++tap) {
            int32_t row = newest[l] - (FCNN_TCN_KERNEL - 1 - tap) * d;
            row += row < 0 ? span : 0;
            memcpy(taps + tap * c, ring + row * c, (size_t)c);
        }
        fcnn_dense_s8(&fcnn_layers_s8[l], taps, y);
        memcpy(x, y, (size_t)fcnn_layers_s8[l].out_dim);
        ring += span * c;
    }
    started = 1;
    fcnn_dense_s8(&fcnn_layers_s8[FCNN_TCN_N_CONVS], x, y);
    return y[0];
}
