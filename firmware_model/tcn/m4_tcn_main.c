/*
 * m4_tcn_main.c - the Cortex-M4 image of the int8 TCN (QEMU mps2-an386): streams FCNN_TCN_M4_SAMPLES
 * samples of a fixed pseudo-random input (the LCG below, which toolchain/deploy/tcn_firmware.py
 * repeats) through fcnn_tcn_step and prints every output as two hex digits, "tcn:" first. One step
 * past the window goes through tcn_timed_step, so a debugger can trace one steady-state sample alone.
 * Then one more step on a painted stack: "stack:" and the bytes that step used, in decimal.
 */
#include <stdint.h>

#include "fcnn_tcn.h"
#include "semihost.h"

#define FCNN_TCN_M4_SAMPLES 200
#define STACK_PATTERN 0xA5C3E1F0u

extern uint32_t __stack_limit;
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

/* Paint the free stack, run one step, find the deepest word written. */
static __attribute__((noinline)) uint32_t stack_bytes(const int16_t *raw)
{
    uint32_t *sp;
    __asm volatile("mov %0, sp" : "=r"(sp));
    for (uint32_t *p = &__stack_limit; p < sp - 16; ++p) {
        *p = STACK_PATTERN;
    }
    volatile int8_t q = fcnn_tcn_step(raw);
    (void)q;
    uint32_t *p = &__stack_limit;
    while (p < sp && *p == STACK_PATTERN) {
        ++p;
    }
    return (uint32_t)((uintptr_t)sp - (uintptr_t)p);
}

static void put_decimal(const char *label, uint32_t v)
{
    char text[32];
    char digits[12];
    int32_t n = 0, k = 0;
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v > 0u);
    while (*label) {
        text[k++] = *label++;
    }
    while (n > 0) {
        text[k++] = digits[--n];
    }
    text[k++] = '\n';
    text[k] = '\0';
    semihost_write(text);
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
    next_sample(raw);
    put_decimal("stack:", stack_bytes(raw));
    return 0;
}
