"""ONNX export of the tree TCN, float and QDQ, with the sensor window as input.

In: a `FoldedTCN` (and, for QDQ, its `QuantizedTCN`) and provenance. Out: ONNX graphs with input
"sensor_window" [N, W, 14] float32 in physical units, oldest sample first (the windows the TCN is
trained on, `training.tcn.history_index`), and output "hip_moment" [N, 1] in Nm/kg at the window's
newest sample (the QDQ graph also "hip_moment_q" [N, 1] int8, comparable step for step with
`tcn_int8.golden_windows`). The window's rows are standardized in the graph as the FCNN's inputs are;
each convolution of the tree is a Reshape that puts k consecutive positions side by side (tap-major,
the oldest first, as `fold_tcn` lays out its weights) and then the FCNN's Gemm [+ Relu] layer, float or
QDQ (`onnx_float`, `onnx_qdq`); after the last convolution one position is left, and the head reads it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import onnx
from onnx import TensorProto, helper

from toolchain.deploy.onnx_float import OUTPUT_NAME, const, finish_model, float_layer_nodes, metadata, standardize_nodes
from toolchain.deploy.onnx_qdq import OUTPUT_Q_NAME, qdq_layer_nodes
from toolchain.deploy.tcn_int8 import FoldedTCN, QuantizedTCN
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS

WINDOW_NAME = "sensor_window"


def _window_rows(folded: FoldedTCN) -> tuple[list[onnx.NodeProto], list[TensorProto], str, onnx.ValueInfoProto]:
    """sensor_window [N, W, 14] -> standardized rows [N * W, 14]."""
    inits = [const("window_rows_shape", np.array([-1, N_INPUTS], dtype=np.int64))]
    nodes = [helper.make_node("Reshape", [WINDOW_NAME, "window_rows_shape"], ["window_rows"], name="window_rows")]
    std_nodes, std_inits, x = standardize_nodes(folded, source="window_rows")
    value = helper.make_tensor_value_info(WINDOW_NAME, TensorProto.FLOAT, ["N", folded.config.window, N_INPUTS])
    return nodes + std_nodes, inits + std_inits, x, value


def _taps(nodes: list, inits: list, last: int, widths: Sequence[int]) -> Callable[[int, str], str]:
    """Ahead of convolution i (not the head): rows [N * L, C] -> [N * L / k, k * C], k consecutive
    positions of one window side by side."""

    def before(i: int, x: str) -> str:
        if i == last:
            return x
        inits.append(const(f"conv{i}_taps_shape", np.array([-1, widths[i]], dtype=np.int64)))
        nodes.append(helper.make_node("Reshape", [x, f"conv{i}_taps_shape"], [f"conv{i}_taps"],
                                      name=f"conv{i}_taps"))
        return f"conv{i}_taps"

    return before


def _props(folded: FoldedTCN, fingerprint: str, task_set: Sequence[str], extra: dict[str, str]) -> dict[str, str]:
    c = folded.config
    return metadata(fingerprint, task_set, {
        "model": "tcn", "input_name": WINDOW_NAME, "window": str(c.window), "kernel": str(c.kernel),
        "dilations": ",".join(str(d) for d in c.dilations),
        "input_order": f"{WINDOW_NAME}[n, j, i]: sample j of window n (0 the oldest, {c.window - 1} the newest), "
                       "input i in input_names order",
        **extra})


def export_tcn_float(folded: FoldedTCN, *, fingerprint: str, task_set: Sequence[str]) -> onnx.ModelProto:
    """The folded float TCN as an ONNX graph taking windows in physical units."""
    nodes, inits, x, window = _window_rows(folded)
    widths = [layer.weight.shape[1] for layer in folded.layers]
    float_layer_nodes(nodes, inits, folded.layers, x, _taps(nodes, inits, len(widths) - 1, widths))
    out = helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 1])
    return finish_model("hip_moment_tcn_float", nodes, inits, [out],
                        _props(folded, fingerprint, task_set, {"precision": "float32"}),
                        "Causal TCN hip-moment estimator (tree of dilated convolutions as Gemms over k taps), "
                        "standardization in the graph.", inputs=[window])


def export_tcn_qdq(qtcn: QuantizedTCN, folded: FoldedTCN, *, fingerprint: str,
                   task_set: Sequence[str]) -> onnx.ModelProto:
    """The int8 TCN as a QDQ graph (opset 17, per-channel weights), numbers of `qtcn.qmodel`."""
    qmodel = qtcn.qmodel
    if len(qmodel.layers) != len(folded.layers) or qtcn.window != folded.config.window:
        raise ToolchainError("TCN QDQ export: the quantized and folded TCN have different shapes")
    nodes, inits, x, window = _window_rows(folded)
    widths = [layer.in_dim for layer in qmodel.layers]
    outputs = qdq_layer_nodes(nodes, inits, qmodel, [layer.relu for layer in folded.layers], x,
                              _taps(nodes, inits, len(widths) - 1, widths))
    return finish_model("hip_moment_tcn_qdq", nodes, inits, outputs,
                        _props(folded, fingerprint, task_set, {"precision": "int8 QDQ", "int8_output": OUTPUT_Q_NAME}),
                        "Causal TCN hip-moment estimator, int8 per-channel QDQ; numbers of the quantized TCN.",
                        inputs=[window])
