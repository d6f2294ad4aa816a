"""The golden model: the int8 scheme of docs/contracts.md in vectorised numpy, bit for bit.

In: a `QuantizedModel` and raw int16 CAN counts [N, 14] (DBC order = `INPUT_COLUMNS`).
Out: the int8 network output [N] (`golden_forward`), or every intermediate int8 tensor
(`golden_activations`), and the DBC COMMAND `hip_moment` raw counts (`moment_counts`).
All intermediates are int64, so nothing wraps; the C code (firmware_model/) must equal this exactly.

Also here: `validate_qmodel` (the ranges the C kernels rely on) and `random_qmodel` (random but valid
parameters, for tests and benchmarks without a
trained model; random parameters reach corners a calibrated model never does).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from toolchain.deploy.qmodel import QuantizedDense, QuantizedModel
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS, InputScaling

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
# DBC COMMAND.hip_moment: signed 16 bit, 0.001 Nm/kg per count.
COUNTS_SCALE = 0.001
COUNTS_MAX_SHIFT = 24


def as_raw_counts(raw: np.ndarray) -> np.ndarray:
    """Raw CAN counts [N, 14] as a contiguous int16 array; raise unless they are integers within int16."""
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.shape[1] != N_INPUTS:
        raise ToolchainError(f"raw counts must be [N, {N_INPUTS}], got shape {raw.shape}")
    if raw.dtype != np.int16:
        if not np.issubdtype(raw.dtype, np.integer) or (raw.size and (raw.min() < -32768 or raw.max() > 32767)):
            raise ToolchainError(f"raw counts must be int16 CAN counts, got dtype {raw.dtype}; "
                                 "convert physical values with InputScaling.to_raw")
    return np.ascontiguousarray(raw, dtype=np.int16)


def validate_qmodel(qmodel: QuantizedModel, taps: tuple[int, ...] | None = None) -> None:
    """Raise ToolchainError unless every number is in the range the C kernels rely on. `taps`: how many
    of the previous layer's outputs each layer reads side by side (a TCN's kernel for its convolutions,
    1 for its head); None = 1 for every layer (the FCNN)."""
    def bad(where: str, what: str) -> ToolchainError:
        return ToolchainError(f"quantized model, {where}: {what}; re-run the quantizer (toolchain.deploy.quantize)")

    for name in ("in_mult", "in_bias", "in_shift"):
        if np.shape(getattr(qmodel, name)) != (N_INPUTS,):
            raise bad(name, f"needs {N_INPUTS} entries, has shape {np.shape(getattr(qmodel, name))}")
    if not ((qmodel.in_shift >= 1) & (qmodel.in_shift <= 62)).all():
        raise bad("in_shift", "every shift must be in 1..62")
    if not qmodel.layers:
        raise bad("layers", "no layers")
    fan_in = N_INPUTS
    taps = taps if taps is not None else (1,) * len(qmodel.layers)
    for k, (layer, n_taps) in enumerate(zip(qmodel.layers, taps, strict=True)):
        where = f"layer {k}"
        w = np.asarray(layer.weights)
        fan_in *= n_taps
        if w.ndim != 2 or w.shape[1] != fan_in:
            raise bad(where, f"weights have shape {w.shape}, expected [out, {fan_in}]")
        if w.dtype != np.int8 or (w.astype(np.int64) < -127).any():
            raise bad(where, "weights must be int8 in -127..127 (symmetric)")
        for name in ("bias", "multiplier", "shift"):
            if np.shape(getattr(layer, name)) != (layer.out_dim,):
                raise bad(where, f"{name} must have {layer.out_dim} entries")
        mult = np.asarray(layer.multiplier, dtype=np.int64)
        if ((mult < 2**30) | (mult > INT32_MAX)).any():
            raise bad(where, "multipliers must be in [2^30, 2^31)")
        shift = np.asarray(layer.shift, dtype=np.int64)
        if ((shift < 1) | (shift > 62)).any():
            raise bad(where, "shifts must be in 1..62")
        if not (-128 <= layer.act_min <= layer.act_max <= 127 and -128 <= layer.output_zp <= 127
                and -128 <= layer.input_zp <= 127):
            raise bad(where, f"zero points / clamp out of int8 (zp {layer.output_zp}, "
                             f"clamp {layer.act_min}..{layer.act_max})")
        # The C accumulator is int32: the worst case over all int8 inputs must fit.
        worst = np.abs(np.asarray(layer.bias, dtype=np.int64)) + 128 * np.abs(w.astype(np.int64)).sum(axis=1)
        if worst.max() > INT32_MAX:
            raise bad(where, f"an int32 accumulator could overflow (worst case {int(worst.max())})")
        fan_in = layer.out_dim
    if qmodel.layers[-1].out_dim != 1:
        raise bad("head", f"must have one output, has {qmodel.layers[-1].out_dim}")


def quantize_input(qmodel: QuantizedModel, raw: np.ndarray) -> np.ndarray:
    """Raw int16 counts [N, 14] -> the first layer's int8 input [N, 14]."""
    r = as_raw_counts(raw).astype(np.int64)
    q = (r * qmodel.in_mult.astype(np.int64) + qmodel.in_bias.astype(np.int64)) >> qmodel.in_shift.astype(np.int64)
    return np.clip(q, -128, 127).astype(np.int8)


def dense_s8(layer: QuantizedDense, x: np.ndarray) -> np.ndarray:
    """One int8 dense layer: int8 [N, in] -> int8 [N, out] (int64 accumulation and requantization)."""
    acc = np.asarray(x, dtype=np.int64) @ layer.weights.astype(np.int64).T + layer.bias.astype(np.int64)
    shift = layer.shift.astype(np.int64)
    scaled = (acc * layer.multiplier.astype(np.int64) + (np.int64(1) << (shift - 1))) >> shift
    return np.clip(layer.output_zp + scaled, layer.act_min, layer.act_max).astype(np.int8)


def golden_activations(qmodel: QuantizedModel, raw: np.ndarray) -> list[np.ndarray]:
    """The int8 input of layer 0, then the int8 output of every layer, for raw counts [N, 14]."""
    acts = [quantize_input(qmodel, raw)]
    for layer in qmodel.layers:
        acts.append(dense_s8(layer, acts[-1]))
    return acts


def golden_forward(qmodel: QuantizedModel, raw: np.ndarray) -> np.ndarray:
    """Raw int16 counts [N, 14] -> int8 network output [N]; the reference the firmware must equal."""
    return golden_activations(qmodel, raw)[-1][:, 0]


def counts_params(qmodel: QuantizedModel) -> tuple[int, int]:
    """(mult, shift) of the int8 output -> COMMAND.hip_moment counts conversion, mult < 2^23.

    counts = sat16(((q - zp) * mult + 2^(shift-1)) >> shift), mult * 2^-shift ~= out_scale / 0.001.
    (q - zp) is within +-255, so the product fits int32 in the C code.
    """
    ratio = qmodel.output_scale / COUNTS_SCALE
    if not (ratio > 0 and np.isfinite(ratio)):
        raise ToolchainError(f"output scale {qmodel.output_scale!r} is not positive and finite")
    for shift in range(COUNTS_MAX_SHIFT, 0, -1):
        mult = int(round(ratio * 2**shift))
        if mult < 2**23:
            return mult, shift
    raise ToolchainError(f"output scale {qmodel.output_scale:.4g} Nm/kg per step is too coarse for the "
                         "DBC hip_moment signal (0.001 Nm/kg per count); check the calibration range")


def moment_counts(qmodel: QuantizedModel, q: np.ndarray) -> np.ndarray:
    """int8 network output -> DBC COMMAND.hip_moment raw counts (int16, 0.001 Nm/kg), integers only."""
    mult, shift = counts_params(qmodel)
    d = np.asarray(q, dtype=np.int64) - qmodel.output_zp
    return np.clip((d * mult + (1 << (shift - 1))) >> shift, -32768, 32767).astype(np.int16)


def random_qmodel(seed: int, dims: tuple[int, ...] = (N_INPUTS, 50, 50, 50, 1)) -> QuantizedModel:
    """A QuantizedModel with random but valid parameters (any zero points, shifts, saturating biases).

    The scales are made consistent enough that activations spread over the int8 range rather than
    sitting at a clamp, so that every layer is exercised.
    """
    rng = np.random.default_rng(seed)
    if dims[0] != N_INPUTS or dims[-1] != 1:
        raise ToolchainError(f"dims must start with {N_INPUTS} and end with 1, got {dims}")
    # A per-channel gain mapping a few thousand counts onto the int8 range; shifts small enough that
    # mult and bias (offsets up to +-40 steps) fit int32 without clipping.
    in_shift = rng.integers(12, 26, N_INPUTS)
    gain = rng.uniform(0.01, 0.05, N_INPUTS) * rng.choice([-1.0, 1.0], N_INPUTS)
    in_mult = np.round(gain * 2.0**in_shift)
    in_bias = np.round(rng.uniform(-40, 40, N_INPUTS) * 2.0**in_shift) + 2.0 ** (in_shift - 1)

    base = QuantizedModel(
        in_mult=in_mult.astype(np.int32), in_bias=in_bias.astype(np.int32), in_shift=in_shift.astype(np.int32),
        scaling=InputScaling.int16(0.001), layers=(),
    )
    # Biases and multipliers are set from a probe batch so that each layer's outputs spread over
    # a few dozen steps around a random zero point instead of sitting at a clamp.
    x = quantize_input(base, rng.integers(-3000, 3001, (512, N_INPUTS)))
    layers = []
    in_zp = -128
    for k in range(len(dims) - 1):
        n_in, n_out = dims[k], dims[k + 1]
        head = k == len(dims) - 2
        w = rng.integers(-127, 128, (n_out, n_in)).astype(np.int8)
        acc = x.astype(np.int64) @ w.astype(np.int64).T
        spread = acc.std(axis=0) + 1.0
        bias = np.round(-np.median(acc, axis=0) + rng.normal(0, 0.5, n_out) * spread)
        real_m = 40.0 / spread * rng.uniform(0.5, 2.0, n_out)
        exp = np.floor(np.log2(real_m)).astype(np.int64) + 1
        mult = np.round(real_m / 2.0**exp * 2**31).astype(np.int64).clip(2**30, 2**31 - 1)
        out_zp = int(rng.integers(-20, 21)) if head else int(rng.integers(-128, -40))
        layer = QuantizedDense(
            weights=w, weight_scales=rng.uniform(1e-3, 1e-2, n_out), bias=bias.astype(np.int32),
            multiplier=mult.astype(np.int32), shift=(31 - exp).astype(np.int32),
            input_scale=float(rng.uniform(0.01, 0.1)), input_zp=in_zp,
            output_scale=float(rng.uniform(0.005, 0.05)), output_zp=out_zp,
            act_min=-128 if head else out_zp, act_max=127,
        )
        layers.append(layer)
        x = dense_s8(layer, x)
        in_zp = out_zp
    model = dataclasses.replace(base, layers=tuple(layers))
    validate_qmodel(model)
    return model
