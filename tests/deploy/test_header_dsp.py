"""The header's Cortex-M4 DSP layout, checked on the host: a numpy model of what the kernel computes on
the packed words and the plan (mod 2^32 SMLAD sums, SMMLA requantization, int16 lane clamps) must give
the golden model's bits; models outside the kernel's bounds must fall back to the plain layout."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from toolchain.deploy.dsp_layout import BLOCK_PAIRS, dsp_input, dsp_layers
from toolchain.deploy.golden import golden_activations, quantize_input, random_qmodel
from toolchain.deploy.header import emit_header

M32 = 2**32


def wrap32(v):
    """int64 values -> the int32 a register holds (two's complement)."""
    v = np.asarray(v, dtype=np.int64) % M32
    return np.where(v >= 2**31, v - M32, v)


def lanes(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """uint32 words -> (low, high) int16 lanes as int64."""
    w = np.asarray(words, dtype=np.uint32)
    return (w & 0xFFFF).astype(np.uint16).view(np.int16).astype(np.int64), \
        (w >> 16).astype(np.uint16).view(np.int16).astype(np.int64)


def sxtb16(words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = np.asarray(words, dtype=np.uint32)
    return (w & 0xFF).astype(np.uint8).view(np.int8).astype(np.int64), \
        ((w >> 16) & 0xFF).astype(np.uint8).view(np.int8).astype(np.int64)


def smlad(acc, words, lo_x, hi_x):
    lo, hi = lanes(words)
    return wrap32(acc + lo * lo_x + hi * hi_x)


def requant(acc, mult, r, k, act_min):
    t = wrap32((acc * mult >> 32) + r)  # SMMLA: r + high word of the 64-bit product
    u = t >> k
    assert (np.abs(u) < 2**15).all(), "the header promised the value fits an int16 lane"
    return np.clip(np.clip(u, -128, 127) - act_min, 0, 255)  # SSAT16, SSUB16, USAT16


def emulate_layer(d, layer, x: np.ndarray) -> np.ndarray:
    """int16 x' [N, in] -> int16 y - act_min [N, out], walking words and plan as the C kernel does."""
    n, in_dim = x.shape
    n_words = (in_dim + 1) // 2
    xp = np.zeros((n, 2 * (n_words | 1)), dtype=np.int64)  # a block's last word may be a padding word
    xp[:, :in_dim] = x
    x_lo, x_hi = xp[:, 0::2], xp[:, 1::2]
    n_pairs, bp = (layer.out_dim + 1) // 2, BLOCK_PAIRS
    words, plan = list(d.words), list(d.plan)
    out = []

    def pair_sums(s, a, pair_words):
        for g, w in enumerate(pair_words):
            s = smlad(s, w, x_lo[:, g], x_hi[:, g])
            lo, hi = sxtb16(w)
            a = wrap32(a + lo * x_lo[:, g] + hi * x_hi[:, g])
        return s, a

    block_words = bp * (n_words | 1)
    for _ in range(n_pairs // bp):
        block, words = words[:block_words], words[block_words:]
        body = np.asarray(block[:-bp]).reshape(-1, 2, bp)  # step, word of the step, pair
        for q in range(bp):
            pair_words = list(body[:, :, q].ravel()) + [block[-bp + q]]
            s, a = pair_sums(np.full(n, plan[2 * q], np.int64), np.full(n, plan[2 * q + 1], np.int64), pair_words)
            rq = np.asarray(plan[2 * bp + 6 * q:2 * bp + 6 * q + 6]).reshape(2, 3)
            out += [requant(a, *rq[0], layer.act_min), requant(wrap32(s - a), *rq[1], layer.act_min)]
        plan = plan[8 * bp:]
    for p in range(bp * (n_pairs // bp), n_pairs):
        s, a = pair_sums(np.full(n, plan[0], np.int64), np.full(n, plan[1], np.int64), words[:n_words])
        words = words[n_words:]
        out.append(requant(a, *plan[2:5], layer.act_min))
        if p < n_pairs - 1 or layer.out_dim % 2 == 0:
            out.append(requant(wrap32(s - a), *plan[5:8], layer.act_min))
            plan = plan[8:]
    assert not words, "every packed word is read once"
    return np.stack(out, axis=1)[:, :layer.out_dim]


def emulate(qmodel, raw: np.ndarray) -> list[np.ndarray]:
    layers, why = dsp_layers(qmodel)
    assert layers is not None, why
    x = quantize_input(qmodel, raw).astype(np.int64)
    acts = []
    for d, layer in zip(layers, qmodel.layers):
        y = emulate_layer(d, layer, x)
        acts.append((y + layer.act_min).astype(np.int8))
        x = y
    return acts


def raw_vectors(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    extremes = rng.choice(np.array([-32768, -32767, 0, 32766, 32767]), (n // 10, 14))
    return np.concatenate([rng.integers(-32768, 32768, (n, 14)), rng.integers(-3000, 3001, (n, 14)),
                           extremes]).astype(np.int16)


@pytest.mark.parametrize("seed, dims", [(0, (14, 50, 50, 50, 1)), (3, (14, 7, 6, 5, 3, 1)), (4, (14, 9, 1)),
                                        (5, (14, 13, 2, 1)), (6, (14, 51, 27, 1)), (7, (14, 1, 1)),
                                        (8, (14, 12, 16, 6, 1)), (9, (14, 8, 10, 12, 1))])
def test_dsp_layout_arithmetic_equals_golden(seed, dims):
    qmodel = random_qmodel(seed, dims)
    raw = raw_vectors(600, seed)
    for k, (got, want) in enumerate(zip(emulate(qmodel, raw), golden_activations(qmodel, raw)[1:])):
        np.testing.assert_array_equal(got, want, err_msg=f"layer {k}")


def test_fast_input_quantization_equals_scheme():
    for seed in range(4):
        qmodel = random_qmodel(seed)
        fast = dsp_input(qmodel)
        assert fast is not None
        raw = raw_vectors(2000, seed).astype(np.int64)
        m, lo, hi, j = (fast[:, c] for c in range(4))
        v = raw * m + ((hi << 32) | (lo & 0xFFFFFFFF))
        got = np.clip((v >> 32) >> j, -128, 127)
        np.testing.assert_array_equal(got, quantize_input(qmodel, raw.astype(np.int16)))


def test_input_multiplier_too_wide_for_a_shift_of_32_keeps_the_plain_form():
    qmodel = random_qmodel(0)
    shift = qmodel.in_shift.copy()
    mult = qmodel.in_mult.copy()
    shift[2], mult[2] = 20, 2**30  # 2^30 * 2^12 does not fit int32
    assert dsp_input(dataclasses.replace(qmodel, in_shift=shift, in_mult=mult)) is None


@pytest.mark.parametrize("change, reason", [
    (lambda q: dataclasses.replace(q, act_max=100, act_min=min(q.act_min, 100)), "act_max"),
    (lambda q: dataclasses.replace(q, shift=np.full_like(q.shift, 30)), "shift"),
])
def test_models_outside_the_kernel_bounds_get_the_plain_layout_only(change, reason):
    qmodel = random_qmodel(1)
    layers = list(qmodel.layers)
    layers[1] = change(layers[1])
    odd = dataclasses.replace(qmodel, layers=tuple(layers))
    dsp, why = dsp_layers(odd)
    assert dsp is None and why.startswith("layer 1") and reason in why
    float_layers = [(np.zeros(q.weights.shape), np.zeros(q.out_dim), k < 3) for k, q in enumerate(odd.layers)]
    text = emit_header(odd, float_layers, {})
    assert "FCNN_DSP_AVAILABLE" not in text and "#define FCNN_DSP_LAYOUT 0" in text
    assert "fcnn_l1_packed" not in text and "fcnn_l1_weights" in text


def test_header_offers_both_layouts_when_the_kernel_fits():
    qmodel = random_qmodel(2)
    float_layers = [(np.zeros(q.weights.shape), np.zeros(q.out_dim), k < 3) for k, q in enumerate(qmodel.layers)]
    text = emit_header(qmodel, float_layers, {})
    assert "#if FCNN_DSP_AVAILABLE" in text and "#define FCNN_DSP_LAYOUT 1" in text
    assert "fcnn_l0_packed" in text and "fcnn_l0_weights" in text and "#define FCNN_INPUT_FAST 1" in text
