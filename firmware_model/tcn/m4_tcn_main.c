/*
 * m4_tcn_main.c - the Cortex-M4 image of the int8 TCN (QEMU mps2-an386): streams FCNN_TCN_M4_SAMPLES
 * samples of a fixed pseudo-random input (the LCG below, which toolchain/deploy/tcn_firmware.py
 * repeats) through fcnn_tcn_step and prints every output as two hex digits, "tcn:" first. One step
 * past the window goes through tcn_timed_step, so a debugger can trace one steady-state sample alone.
 */
#include <stdint.h>

#include "fcnn_tcn.h"
#include "semihost.h"

#define FCNN_TCN_M4_SAMPLES 200
#define FCNN_TCN_M4_TIMED 100 /* the sample tcn_timed_step takes */

__attribute__((noinline)) int8_t tcn_timed_step(const int16_t *raw);

int8_t tcn_timed_step(const int16_t *raw)
{
    return fcnn_tcn_step(raw);
}

static uint32_t lcg = 12345u;

static void next_sample(int16_t *raw)
{
    for (int32_t c = 0; c < 14; ++c) {
        lcg = lcg * 1664525u + 1013904223u;
        raw[c] = (int16_t)((int32_t)((lcg >> 16) % 6001u) - 3000);
    }
}

int main(void)
{
    static const char hex[] = "0123456789abcdef";
    char line[2 * FCNN_TCN_M4_SAMPLES + 8] = "tcn:";
    int16_t raw[14];
    fcnn_tcn_reset();
    for (int32_t n = 0; n < FCNN_TCN_M4_SAMPLES; ++n) {
        next_sample(raw);
        const uint8_t q = (uint8_t)(n == FCNN_TCN_M4_TIMED ? tcn_timed_step(raw) : fcnn_tcn_step(raw));
        line[4 + 2 * n] = hex[q >> 4];
        line[5 + 2 * n] = hex[q & 15u];
    }
    line[4 + 2 * FCNN_TCN_M4_SAMPLES] = '\n';
    line[5 + 2 * FCNN_TCN_M4_SAMPLES] = '\0';
    semihost_write(line);
    return 0;
}
