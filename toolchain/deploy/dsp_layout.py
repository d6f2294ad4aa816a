"""The int8 layers in the Cortex-M4 DSP kernel's layout: the numbers, not the C text.

In: a `QuantizedModel`. Out: per layer a `DspLayer` (`dsp_layers`), the packed weight words in the
order the kernel reads them and its plan of accumulator starts and requantization constants, and the
input quantization's DSP form (`dsp_input`); or why a model falls outside the kernel's bounds (the
header then lays the model out plainly). The layout (fcnn_types.h, firmware_model/src/fcnn_dense_s8.c):
row pairs packed as int16 lanes 256 * w[2p+1][i] + w[2p][i], the words of three pairs (a block)
interleaved, the input offset folded into the bias, requantization constants for SMMLA. `toolchain.deploy.header` writes
these numbers out; the tests emulate the kernel on them in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolchain.deploy.golden import INT32_MAX
from toolchain.deploy.qmodel import QuantizedDense, QuantizedModel


@dataclass(frozen=True)
class DspLayer:
    """One int8 layer in the DSP kernel's layout (see fcnn_types.h and firmware_model/src/fcnn_dense_s8.c)."""
    words: np.ndarray    # uint32, the packed weight words in the order the kernel reads them
    plan: np.ndarray     # int64: accumulator starts {S0, A0} and row constants {mult, r, k}, see _plan


class DspUnfit(Exception):
    """The layer is outside the DSP kernel's bounds; the header falls back to the plain layout."""


def _pair_words(weights: np.ndarray) -> np.ndarray:
    """int8 [out, in] -> uint32 [pairs, in_pad / 2]: lanes v = 256 * w[2p+1][i] + w[2p][i], input 2g low."""
    out_dim, in_dim = weights.shape
    w = np.zeros((out_dim + out_dim % 2, in_dim + in_dim % 2), dtype=np.int64)
    w[:out_dim, :in_dim] = weights
    lanes = (256 * w[1::2] + w[0::2]).astype(np.int16).view(np.uint16).astype(np.uint32)
    return lanes[:, 0::2] | (lanes[:, 1::2] << 16)


BLOCK_PAIRS = 3  # row pairs per block of the kernel's unrolled loop (six accumulators)


def _kernel_order(pairs: np.ndarray) -> np.ndarray:
    """Per block of three pairs, the input words padded to an odd count with a zero word: per step of two
    words g, g+1 [p0 g, p1 g, p2 g, p0 g+1, p1 g+1, p2 g+1], then the last word [p0, p1, p2]; the pairs
    after the last block each in input order (unpadded)."""
    n_pairs, n_words = pairs.shape
    padded = np.zeros((n_pairs, n_words | 1), dtype=np.uint32)
    padded[:, :n_words] = pairs
    n_blocks = n_pairs // BLOCK_PAIRS
    chunks = []
    for p in range(0, BLOCK_PAIRS * n_blocks, BLOCK_PAIRS):
        block = padded[p:p + BLOCK_PAIRS]
        chunks += [block[:, :-1].reshape(BLOCK_PAIRS, -1, 2).transpose(1, 2, 0).ravel(), block[:, -1]]
    chunks += list(pairs[BLOCK_PAIRS * n_blocks:])
    return np.concatenate(chunks).astype(np.uint32)


def _int32_bits(v: np.ndarray) -> np.ndarray:
    """Integers mod 2^32 as int32 values (what the C code holds)."""
    v = np.asarray(v, dtype=np.int64) & 0xFFFFFFFF
    return np.where(v > INT32_MAX, v - 2**32, v)


def _smmla_constants(mult: np.ndarray, k: np.ndarray, zp: int, worst_scaled: np.ndarray) -> np.ndarray:
    """r = 2^(k-1) + zp * 2^k; raise DspUnfit unless SMMLA + r cannot wrap and the result fits int16."""
    if (k < 1).any() or (k > 31).any():
        raise DspUnfit("a requantization shift is outside 33..62 (even rows) or 25..55 (odd rows)")
    r = (1 << (k - 1)) + zp * (1 << k)
    bound = np.abs(r) + (worst_scaled * mult >> 32) + 1
    if (bound > INT32_MAX).any() or (((bound >> k) + 1) > 2**15 - 1).any():
        raise DspUnfit("the requantization could overflow int32 or an int16 lane")
    return r


def dsp_layer(layer: QuantizedDense, in_offset: int, x_max: int) -> DspLayer:
    """The layer for the DSP kernel; its int16 inputs x' = x - in_offset satisfy |x'| <= x_max."""
    if layer.act_max != 127:
        raise DspUnfit("act_max is not 127")
    w = layer.weights.astype(np.int64)
    rows = layer.out_dim + layer.out_dim % 2
    bias, mult, shift, worst = (np.zeros(rows, dtype=np.int64) for _ in range(4))
    bias[:layer.out_dim] = layer.bias.astype(np.int64) + in_offset * w.sum(axis=1)
    mult[:], shift[:] = 2**30, 33  # the padding row: any valid constants, its output is never read
    mult[:layer.out_dim], shift[:layer.out_dim] = layer.multiplier, layer.shift
    worst[:layer.out_dim] = np.abs(bias[:layer.out_dim]) + x_max * np.abs(w).sum(axis=1)
    if np.abs(bias).max() > INT32_MAX:
        raise DspUnfit("the bias with the input offset folded in overflows int32")
    if worst[1::2].max() >= 2**23:
        raise DspUnfit("an odd row's accumulator could leave +-2^23 (256 * acc must fit int32)")
    k = shift - 32
    k[1::2] += 8  # odd rows are requantized from 256 * acc
    r = np.zeros(rows, dtype=np.int64)
    r[0::2] = _smmla_constants(mult[0::2], k[0::2], layer.output_zp, worst[0::2])
    r[1::2] = _smmla_constants(mult[1::2], k[1::2], layer.output_zp, 256 * worst[1::2])
    pair_init = np.stack([_int32_bits(bias[0::2] + 256 * bias[1::2]), bias[0::2]], axis=1)
    return DspLayer(_kernel_order(_pair_words(layer.weights)), _plan(pair_init, np.stack([mult, r, k], axis=1),
                                                                  layer.out_dim % 2 == 1))


def _plan(pair_init: np.ndarray, requant: np.ndarray, odd_rows: bool) -> np.ndarray:
    """The stream the kernel walks: per block of three pairs {S0 A0 S1 A1 S2 A2} then {mult, r, k} of its
    six rows; then each pair after the last block as {S0 A0} and its two rows (one if the other is the
    padding row of an odd row count); zero words follow until six words come after the last block (the
    block loop reads the next block's starts ahead)."""
    n_pairs, chunks = len(pair_init), []
    n_blocks = n_pairs // BLOCK_PAIRS
    for p in range(0, BLOCK_PAIRS * n_blocks, BLOCK_PAIRS):
        chunks += [pair_init[p:p + BLOCK_PAIRS].ravel(), requant[2 * p:2 * p + 2 * BLOCK_PAIRS].ravel()]
    after = 0
    for p in range(BLOCK_PAIRS * n_blocks, n_pairs):
        rows = requant[2 * p:2 * p + (1 if odd_rows and p == n_pairs - 1 else 2)]
        chunks.append(np.concatenate([pair_init[p], rows.ravel()]))
        after += len(chunks[-1])
    if n_blocks and after < 2 * BLOCK_PAIRS:
        chunks.append(np.zeros(2 * BLOCK_PAIRS - after, np.int64))
    return np.concatenate(chunks)


def dsp_layers(qmodel: QuantizedModel) -> tuple[list[DspLayer] | None, str]:
    """The int8 layers in the DSP layout, or (None, why not)."""
    out, offset, x_max = [], 0, 128
    for k, layer in enumerate(qmodel.layers):
        try:
            out.append(dsp_layer(layer, offset, x_max))
        except DspUnfit as why:
            return None, f"layer {k}: {why}"
        offset, x_max = layer.act_min, layer.act_max - layer.act_min
    return out, ""


def dsp_input(qmodel: QuantizedModel) -> np.ndarray | None:
    """[14, 4] {m, bias_lo, bias_hi, j} with floor((raw*mult + bias) / 2^shift) == hi32(raw*m + bias64) >> j,
    or None if a channel's multiplier cannot be scaled up to a shift of 32 within int32."""
    rows = []
    for mult, bias, shift in zip(qmodel.in_mult.tolist(), qmodel.in_bias.tolist(), qmodel.in_shift.tolist()):
        up = max(32 - shift, 0)  # (raw*m + b) * 2^up / 2^(shift+up): same floor
        m, b = mult << up, bias << up
        if abs(m) > INT32_MAX:
            return None
        rows.append([m, b & 0xFFFFFFFF, b >> 32, shift + up - 32])
    out = np.asarray(rows, dtype=np.int64)
    out[:, 1:3] = _int32_bits(out[:, 1:3])
    return out
