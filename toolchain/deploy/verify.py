"""Cross-checks of the deploy artifacts: torch vs folded, ONNX vs torch, int8 vs float, QDQ vs golden.

In: the trained model, the folded and quantized models, ONNX files, inputs. Out: numbers (max errors,
int8-step differences, RMSEs) in small dataclasses; toolchain.deploy.verification holds them to their limits.
`quantization_error_bound` is a worst-case bound, per sample, of |int8 output - float output| in Nm/kg
that follows the integer scheme step by step (rounding of inputs, weights, biases, requantization
multipliers and outputs, plus the part of any float activation outside its calibrated int8 range).
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from toolchain.deploy.fold import FoldedModel
from toolchain.deploy.qmodel import QuantizedModel
from toolchain.training import TrainedModel

FOLD_TOL = 1e-6
ONNX_TOL = 1e-5


def torch_predict(trained: TrainedModel, x: np.ndarray) -> np.ndarray:
    """The trained (unfolded) model in eval mode, physical inputs -> [N] float32 predictions."""
    z = trained.standardizer.transform(x)
    trained.model.eval()
    with torch.no_grad():
        return trained.model(torch.from_numpy(z)).numpy()[:, 0]


def torch_predict_float64(trained: TrainedModel, x: np.ndarray) -> np.ndarray:
    """The trained model in float64 (a copy), physical inputs -> [N] predictions."""
    model = copy.deepcopy(trained.model).double().eval()
    z = (np.asarray(x, dtype=np.float64) - trained.standardizer.mean) / trained.standardizer.std
    with torch.no_grad():
        return model(torch.from_numpy(z)).numpy()[:, 0]


def onnx_predict(path: Path, x: np.ndarray, output: str = "hip_moment", fuse_int8: bool = True,
                 input_name: str = "sensors") -> np.ndarray:
    """Run an ONNX file on physical inputs `x` with ONNX Runtime (1 thread: reproducible).

    `fuse_int8=False` stops at ORT's basic graph optimizations, so a QDQ graph runs as written
    (QuantizeLinear, DequantizeLinear, float Gemm). With the default, ORT fuses QDQ patterns into its
    integer kernels, whose results depend on the CPU: on x86 without a VNNI dot product they multiply
    uint8 by int8 with 16-bit saturating adds, which can move outputs by tens of steps.
    """
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    if not fuse_int8:
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_BASIC
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return sess.run([output], {input_name: np.asarray(x, dtype=np.float32)})[0][:, 0]


def int8_dot_product_isa(cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """The CPU's int8 dot-product extension ONNX Runtime's fused kernels use without saturating, if any."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return None
    line = re.search(r"^(?:flags|Features)\s*:(.*)$", text, re.M)  # x86 | arm64
    flags = set(line.group(1).split()) if line else set()
    for isa in ("avx512_vnni", "avx_vnni", "asimddp"):
        if isa in flags:
            return isa
    return None


def _dist_outside(t: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.maximum(t - hi, 0.0) + np.maximum(lo - t, 0.0)


def quantization_error_bound(qmodel: QuantizedModel, folded: FoldedModel, raw: np.ndarray) -> np.ndarray:
    """Worst-case |golden output - folded float output| [Nm/kg] per sample, inputs as raw int16 [N, 14].

    Float reference: `folded.predict(qmodel.scaling.to_physical(raw))`. Error terms per stage, in real units:
    input rounding (0.5 step + fixed-point error of in_mult/in_bias), for every layer the bias rounding,
    the weight rounding (exact, |(W_q - W) x|), the propagated input error through |W_q|, the output
    rounding (0.5 step), the multiplier error, and the distance of the float value to the int8 range.
    """
    raw = np.asarray(raw, dtype=np.int64)
    x = qmodel.scaling.to_physical(raw)
    acts = folded.activations(x)
    l0 = qmodel.layers[0]
    s0, z0 = l0.input_scale, l0.input_zp
    a = qmodel.scaling.scale / (folded.std * s0)
    b = (qmodel.scaling.offset - folded.mean) / (folded.std * s0)
    two_s = 2.0 ** qmodel.in_shift.astype(np.float64)
    da = np.abs(qmodel.in_mult / two_s - a)
    db = np.abs((qmodel.in_bias - 2.0 ** (qmodel.in_shift - 1)) / two_s - (b + z0))
    err = s0 * (0.5 + np.abs(raw) * da + db)
    err = err + _dist_outside(acts[0], s0 * (-128 - z0), s0 * (127 - z0))
    for k, (ql, fl) in enumerate(zip(qmodel.layers, folded.layers)):
        x_in = acts[k]
        w_deq = ql.weights.astype(np.float64) * ql.weight_scales[:, None]
        pre = x_in @ fl.weight.T + fl.bias
        e_pre = (0.5 * ql.input_scale * ql.weight_scales[None, :]
                 + np.abs(x_in @ (w_deq - fl.weight).T)
                 + err @ np.abs(w_deq).T)
        m_real = ql.input_scale * ql.weight_scales / ql.output_scale
        rel = np.abs(ql.multiplier.astype(np.float64) * 2.0 ** (-ql.shift.astype(np.float64)) - m_real) / m_real
        lo = ql.output_scale * (ql.act_min - ql.output_zp)
        hi = ql.output_scale * (ql.act_max - ql.output_zp)
        err = e_pre + 0.5 * ql.output_scale + (np.abs(pre) + e_pre) * rel[None, :]
        if fl.relu:  # both sides are 0 where the perturbed pre-activation stays <= 0
            err = np.minimum(err, np.maximum(pre + err, 0.0))
        err = err + _dist_outside(acts[k + 1], lo, hi)
    return err[:, 0]


def first_order_error_bound(qmodel: QuantizedModel, folded: FoldedModel, raw: np.ndarray) -> np.ndarray:
    """Linearised worst case of |golden - float| [Nm/kg] per sample, much tighter than the interval bound.

    Every rounding (input, bias, weights, each layer's output) is carried to the output through the
    float model's Jacobian at that sample, so signs cancel as they do in the network, and so is the part
    of each activation the int8 range cuts off. It ignores ReLUs that switch within the error and the
    second-order terms: a few samples may exceed it.
    """
    raw = np.asarray(raw, dtype=np.int64)
    acts = folded.activations(qmodel.scaling.to_physical(raw))
    grad = np.ones((len(raw), 1))  # d output / d pre-activation of layer k (ReLU mask applied)
    total = np.zeros(len(raw))
    for k in range(len(folded.layers) - 1, -1, -1):
        ql, fl = qmodel.layers[k], folded.layers[k]
        w_deq = ql.weights.astype(np.float64) * ql.weight_scales[:, None]
        total += np.abs(grad) @ (0.5 * ql.output_scale + 0.5 * ql.input_scale * ql.weight_scales)
        lo, hi = ql.output_scale * (ql.act_min - ql.output_zp), ql.output_scale * (ql.act_max - ql.output_zp)
        total += np.sum(np.abs(grad) * _dist_outside(acts[k + 1], lo, hi), axis=1)
        total += np.abs(np.sum(grad * (acts[k] @ (w_deq - fl.weight).T), axis=1))
        grad = grad @ fl.weight  # d output / d activation k
        if k > 0:
            grad = grad * (acts[k] > 0)
    s0, z0 = qmodel.layers[0].input_scale, qmodel.layers[0].input_zp
    clipped = _dist_outside(acts[0], s0 * (-128 - z0), s0 * (127 - z0))
    return total + np.sum(np.abs(grad) * (0.5 * s0 + clipped), axis=1)


@dataclass(frozen=True)
class IntCompare:
    """Difference of two int8 output vectors in int8 steps."""

    max_steps: int
    mean_abs_steps: float
    frac_equal: float
    n: int

    @classmethod
    def of(cls, a: np.ndarray, b: np.ndarray) -> IntCompare:
        d = np.abs(np.asarray(a, dtype=np.int64) - np.asarray(b, dtype=np.int64))
        return cls(int(d.max(initial=0)), float(d.mean()) if d.size else 0.0,
                   float((d == 0).mean()) if d.size else 1.0, int(d.size))


def subsample_rows(x: np.ndarray, n: int, seed: int) -> np.ndarray:
    """At most `n` rows of `x`, a seeded subsample in their original order."""
    if len(x) <= n:
        return x
    return x[np.sort(np.random.default_rng(seed).choice(len(x), size=n, replace=False))]


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) ** 2)))
