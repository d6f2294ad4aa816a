"""The causal TCN in the FCNN's int8 scheme, and its numpy golden model, windowed and streaming.

In: a `TrainedTCN` (training/tcn_batched.py) whose dilations are 1, k, k^2, ... (a tree), calibration
windows in physical units [N, W, 14]. Out: a `QuantizedTCN`, whose `qmodel` is an ordinary
`QuantizedModel`: the input quantization, then one `QuantizedDense` per convolution with the
k taps x C_in inputs of an output position as its inputs (tap-major: the oldest tap's channels first),
then the head. Weights are symmetric int8 per output channel, activations asymmetric int8 per tensor
(each layer's outputs at every position, calibrated on the windows), requantization by multiplier and
shift: `quantize.quantize_stack`, the FCNN's own code.

Two golden forms, equal bit for bit (a test):
- `golden_windows`: raw int16 windows [N, W, 14] -> int8 [N], layer by layer on k consecutive
  positions at a time, as the tree is trained;
- `GoldenStream`: one raw sample in, one int8 out, with a ring buffer per layer of the past outputs
  its next layer reads (dilated form: layer l reads its input d_l samples apart). It starts as if its
  first sample had been there for a whole window, as the training windows pad a trial's start, so from
  the first sample on its output equals the window model on that padded window. One sample costs
  one dense step per layer: sum over layers of k * C_in * C_out MACs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolchain.deploy.fold import FoldedLayer
from toolchain.deploy.golden import as_raw_counts, dense_s8, quantize_input
from toolchain.deploy.qmodel import QuantizedModel
from toolchain.deploy.quantize import quantize_stack
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS, InputScaling, default_scaling
from toolchain.training.tcn import TCNConfig
from toolchain.training.tcn_batched import TrainedTCN


@dataclass(frozen=True)
class FoldedTCN:
    """The TCN as dense layers over k positions (float64), standardized inputs."""

    layers: tuple[FoldedLayer, ...]  # the convolutions, then the head
    mean: np.ndarray
    std: np.ndarray
    config: TCNConfig

    def activations(self, windows: np.ndarray) -> list[np.ndarray]:
        """Standardized inputs [N * W, 14], each convolution's outputs at every position it computes
        [rows, C], the head's [N, 1]: the calibration tensors."""
        h = (np.asarray(windows, dtype=np.float64) - self.mean) / self.std
        out = [h.reshape(-1, N_INPUTS)]
        k = self.config.kernel
        for layer in self.layers[:-1]:
            n, length, c = h.shape
            h = layer(h.reshape(n, length // k, k * c).reshape(-1, k * c)).reshape(n, length // k, -1)
            out.append(h.reshape(-1, h.shape[-1]))
        out.append(self.layers[-1](h[:, -1, :]))
        return out

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return self.activations(windows)[-1][:, 0]


def fold_tcn(trained: TrainedTCN) -> FoldedTCN:
    """The trained TCN's convolutions as dense layers ([C_out, k * C_in], tap-major) and its head."""
    config = trained.model.config
    if not config.is_tree:
        raise ToolchainError(f"int8 TCN: dilations {list(config.dilations)} with kernel {config.kernel} are not "
                             f"1, k, k^2, ...; only a tree-shaped TCN is deployed")
    layers = []
    for conv in trained.model.conv_layers():
        w = conv.weight.detach().double().numpy()  # [C_out, C_in, k]
        assert conv.bias is not None
        layers.append(FoldedLayer(w.transpose(0, 2, 1).reshape(w.shape[0], -1).copy(),
                                  conv.bias.detach().double().numpy().copy(), relu=True))
    head = trained.model.head
    layers.append(FoldedLayer(head.weight.detach().double().numpy().copy(),
                              head.bias.detach().double().numpy().copy(), relu=False))
    return FoldedTCN(tuple(layers), trained.standardizer.mean.copy(), trained.standardizer.std.copy(), config)


@dataclass(frozen=True)
class QuantizedTCN:
    qmodel: QuantizedModel  # input quantization, the convolutions (k * C_in inputs each), the head
    kernel: int
    dilations: tuple[int, ...]

    @property
    def window(self) -> int:
        return 1 + (self.kernel - 1) * sum(self.dilations)

    def dequantize_output(self, q: np.ndarray) -> np.ndarray:
        return self.qmodel.dequantize_output(q)


def quantize_tcn(folded: FoldedTCN, calibration_windows: np.ndarray, scaling: InputScaling | None = None, *,
                 method: str = "minmax", percentile: float = 99.99) -> QuantizedTCN:
    """Quantize with ranges calibrated on `calibration_windows` (physical units [N, W, 14])."""
    w = np.asarray(calibration_windows, dtype=np.float64)
    if w.ndim != 3 or w.shape[1:] != (folded.config.window, N_INPUTS) or len(w) == 0:
        raise ToolchainError(f"int8 TCN: calibration windows must be [N, {folded.config.window}, {N_INPUTS}] "
                             f"with N > 0, got {list(w.shape)}")
    if not np.isfinite(w).all():
        raise ToolchainError("int8 TCN: calibration windows have non-finite values; clean the data")
    scaling = scaling if scaling is not None else default_scaling()
    w = scaling.round_trip(w.reshape(-1, N_INPUTS)).reshape(w.shape)  # what the firmware sees
    qmodel = quantize_stack(folded.layers, folded.mean, folded.std, folded.activations(w), scaling,
                            method=method, percentile=percentile)
    return QuantizedTCN(qmodel, folded.config.kernel, folded.config.dilations)


def golden_windows(qtcn: QuantizedTCN, raw_windows: np.ndarray) -> np.ndarray:
    """Raw int16 windows [N, W, 14] -> int8 outputs [N] (the tree, k positions at a time)."""
    raw = as_raw_counts(np.asarray(raw_windows).reshape(-1, N_INPUTS))
    n = len(raw) // qtcn.window
    if n * qtcn.window != len(raw) or np.asarray(raw_windows).ndim != 3:
        raise ToolchainError(f"int8 TCN: raw windows must be [N, {qtcn.window}, {N_INPUTS}]")
    h = quantize_input(qtcn.qmodel, raw).reshape(n, qtcn.window, N_INPUTS)
    k = qtcn.kernel
    for layer in qtcn.qmodel.layers[:-1]:
        _, length, c = h.shape
        h = dense_s8(layer, h.reshape(-1, k * c)).reshape(n, length // k, -1)
    return dense_s8(qtcn.qmodel.layers[-1], h[:, -1, :])[:, 0]


class GoldenStream:
    """The int8 TCN one sample at a time (see the module docstring); `reset()` starts a new trial."""

    def __init__(self, qtcn: QuantizedTCN) -> None:
        self.qtcn = qtcn
        # Layer l reads its input at t, t - d_l, ..., t - (k - 1) d_l: keep the last (k - 1) d_l + 1.
        self.spans = [(qtcn.kernel - 1) * d + 1 for d in qtcn.dilations]
        self.buffers: list[np.ndarray] = []

    def reset(self) -> None:
        self.buffers = []

    def step(self, raw: np.ndarray) -> int:
        """One raw int16 sample [14] -> the int8 output at that sample."""
        x = quantize_input(self.qtcn.qmodel, as_raw_counts(np.asarray(raw).reshape(1, N_INPUTS)))[0]
        if not self.buffers:
            return self._start(x)
        return self._advance(x)

    def _start(self, x: np.ndarray) -> int:
        """The first sample, as if it had been there for a whole window: every layer's history is the
        constant its input produces."""
        value = x
        for span, layer in zip(self.spans, self.qtcn.qmodel.layers[:-1]):
            self.buffers.append(np.repeat(value[None, :], span, axis=0))
            value = dense_s8(layer, np.tile(value, self.qtcn.kernel)[None, :])[0]
        return int(dense_s8(self.qtcn.qmodel.layers[-1], value[None, :])[0, 0])

    def _advance(self, x: np.ndarray) -> int:
        value = x
        for buf, d, layer in zip(self.buffers, self.qtcn.dilations, self.qtcn.qmodel.layers[:-1]):
            buf[:-1] = buf[1:]
            buf[-1] = value  # the buffer holds this layer's input, oldest first
            value = dense_s8(layer, buf[::d].reshape(1, -1))[0]  # its k taps, d apart
        return int(dense_s8(self.qtcn.qmodel.layers[-1], value[None, :])[0, 0])
