/*
 * fcnn_tcn.h - the int8 causal TCN, one sample at a time (fcnn_tcn.c beside it, on the generated header
 * fcnn_tcn_model.h). Equal bit for bit to toolchain/deploy/tcn_int8.py GoldenStream.
 */
#ifndef FCNN_TCN_H
#define FCNN_TCN_H

#include <stdint.h>

/* Start a new stream: the next sample is taken as if it had filled the whole window. */
void fcnn_tcn_reset(void);

/* One sample of raw int16 CAN counts [14] in, the int8 output at that sample out. */
int8_t fcnn_tcn_step(const int16_t *raw);

#endif /* FCNN_TCN_H */
