"""Integer-only int8 quantization of a folded FCNN (the TFLite Micro / CMSIS-NN scheme).

In: a `FoldedModel`, calibration inputs in physical units [N, 14] (training data), the DBC's
`InputScaling` of the inputs (default: the shipped DBC's).
Out: a `QuantizedModel` (qmodel.py) exactly per docs/contracts.md "int8 scheme":
weights symmetric int8 per output channel (-127..127), activations asymmetric int8 per tensor with
ranges calibrated on the calibration data ("minmax", or "percentile": the central `percentile` % of
each tensor's values), int32 biases with the input zero point folded in, requantization by an int32
multiplier in [2^30, 2^31) and a right shift, ReLU as a clamp at the zero point, and the input
quantization folded from the DBC's raw int16 counts through the standardization.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolchain.deploy.fold import FoldedLayer, FoldedModel
from toolchain.deploy.golden import INT32_MAX
from toolchain.deploy.qmodel import QuantizedDense, QuantizedModel
from toolchain.errors import ToolchainError
from toolchain.interface import InputScaling, default_scaling

CALIBRATION_METHODS = ("minmax", "percentile")


@dataclass(frozen=True)
class QuantParams:
    scale: float
    zero_point: int


def quantize_multiplier(m: float) -> tuple[int, int]:
    """Real multiplier m > 0 -> (mult, shift) with mult in [2^30, 2^31), m ~= mult * 2^-shift, shift 1..62."""
    if not (m > 0.0 and math.isfinite(m)):
        raise ToolchainError(f"requantization multiplier {m!r} is not a positive finite number")
    frac, exp = math.frexp(m)  # m = frac * 2^exp, frac in [0.5, 1)
    mult = round(frac * 2**31)
    if mult == 2**31:
        mult, exp = 2**30, exp + 1
    shift = 31 - exp
    if not 1 <= shift <= 62:
        raise ToolchainError(f"requantization multiplier {m:.3e} is outside what a 1..62 bit shift can "
                             "express; the activation ranges are degenerate (check the calibration data)")
    return int(mult), int(shift)


def requantize(acc: np.ndarray, mult: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Rounding right shift of acc * mult by shift (int64 arithmetic, half rounds up)."""
    acc = np.asarray(acc, dtype=np.int64)
    shift = np.asarray(shift, dtype=np.int64)
    return (acc * np.asarray(mult, dtype=np.int64) + (np.int64(1) << (shift - 1))) >> shift


def tensor_range(values: np.ndarray, method: str, percentile: float) -> tuple[float, float]:
    """Calibrated (lo, hi) of one activation tensor, always containing 0."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if method == "minmax":
        lo, hi = float(values.min()), float(values.max())
    elif method == "percentile":
        if not 50.0 < percentile <= 100.0:
            raise ToolchainError(f"calibration percentile must be in (50, 100], got {percentile}")
        lo, hi = (float(v) for v in np.percentile(values, [100.0 - percentile, percentile]))
    else:
        raise ToolchainError(f"unknown calibration method '{method}'; use one of {', '.join(CALIBRATION_METHODS)}")
    return min(lo, 0.0), max(hi, 0.0)


def asymmetric_params(lo: float, hi: float) -> QuantParams:
    """int8 scale and zero point mapping [lo, hi] (lo <= 0 <= hi) onto -128..127, 0 exactly representable."""
    scale = max(hi - lo, 1e-8) / 255.0
    zp = int(np.clip(round(-128.0 - lo / scale), -128, 127))
    return QuantParams(scale, zp)


def _input_quant(a: np.ndarray, b_plus_zp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per channel the largest shift S <= 62 whose in_mult = round(a 2^S) and in_bias fit int32."""
    mults, biases, shifts = [], [], []
    for ac, bc in zip(a, b_plus_zp):
        for s in range(62, 0, -1):
            mult = round(float(ac) * 2.0**s)
            bias = round(float(bc) * 2.0**s) + 2 ** (s - 1)
            if abs(mult) <= INT32_MAX and abs(bias) <= INT32_MAX:
                break
        else:
            raise ToolchainError("input quantization cannot be expressed in int32 (a DBC scale or the "
                                 "standardization is extreme); check the DBC scales and the training data")
        mults.append(mult)
        biases.append(bias)
        shifts.append(s)
    return (np.asarray(mults, dtype=np.int32), np.asarray(biases, dtype=np.int32),
            np.asarray(shifts, dtype=np.int32))


def quantize(
    folded: FoldedModel,
    calibration_x: np.ndarray,
    scaling: InputScaling | None = None,
    *,
    method: str = "minmax",
    percentile: float = 99.99,
) -> QuantizedModel:
    """Quantize `folded` with activation ranges calibrated on `calibration_x` (physical units [N, 14])."""
    x = np.asarray(calibration_x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != folded.layers[0].in_dim or len(x) == 0:
        raise ToolchainError(f"calibration data must be [N, {folded.layers[0].in_dim}] with N > 0, got {x.shape}")
    if not np.isfinite(x).all():
        bad = np.unique(np.nonzero(~np.isfinite(x))[0])[:5]
        raise ToolchainError(f"calibration data has non-finite values in rows {bad.tolist()}...; clean the data")
    scaling = scaling if scaling is not None else default_scaling()
    # Calibrate on what the firmware sees: the inputs after their round trip through CAN counts.
    x = scaling.round_trip(x)
    return quantize_stack(folded.layers, folded.mean, folded.std, folded.activations(x), scaling,
                          method=method, percentile=percentile)


def quantize_stack(folded_layers: tuple[FoldedLayer, ...], mean: np.ndarray, std: np.ndarray,
                   activations: list[np.ndarray], scaling: InputScaling, *, method: str = "minmax",
                   percentile: float = 99.99) -> QuantizedModel:
    """The scheme on a stack of dense layers whose calibration tensors are given: `activations[0]` the
    standardized inputs, `activations[k + 1]` layer k's outputs (any number of rows each)."""
    params = [asymmetric_params(*tensor_range(t, method, percentile)) for t in activations]

    s0, z0 = params[0].scale, params[0].zero_point
    a = scaling.scale / (std * s0)
    b = (scaling.offset - mean) / (std * s0)
    in_mult, in_bias, in_shift = _input_quant(a, b + z0)

    layers = []
    for k, layer in enumerate(folded_layers):
        qin, qout = params[k], params[k + 1]
        absmax = np.abs(layer.weight).max(axis=1)
        # An all-zero row gets s_w = s_y / s_x: multiplier 1, bias in output steps.
        w_scale = np.where(absmax > 0, absmax / 127.0, qout.scale / qin.scale)
        wq = np.clip(np.round(layer.weight / w_scale[:, None]), -127, 127).astype(np.int64)
        bias = np.round(layer.bias / (qin.scale * w_scale)) - qin.zero_point * wq.sum(axis=1)
        if np.abs(bias).max() > INT32_MAX:
            raise ToolchainError(f"layer {k}: int32 bias overflow (|bias| up to {np.abs(bias).max():.3g}); "
                                 "the calibrated activation range is too narrow for this model")
        mq = [quantize_multiplier(float(qin.scale * ws / qout.scale)) for ws in w_scale]
        layers.append(QuantizedDense(
            weights=wq.astype(np.int8),
            weight_scales=w_scale.astype(np.float64),
            bias=bias.astype(np.int32),
            multiplier=np.asarray([m for m, _ in mq], dtype=np.int32),
            shift=np.asarray([s for _, s in mq], dtype=np.int32),
            input_scale=float(qin.scale), input_zp=int(qin.zero_point),
            output_scale=float(qout.scale), output_zp=int(qout.zero_point),
            act_min=int(qout.zero_point) if layer.relu else -128, act_max=127,
        ))
    return QuantizedModel(in_mult=in_mult, in_bias=in_bias, in_shift=in_shift,
                          scaling=scaling, layers=tuple(layers))
