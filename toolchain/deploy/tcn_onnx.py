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

from collections.abc import Sequence

import numpy as np
import onnx
from onnx import TensorProto, helper

from toolchain.deploy.onnx_float import OUTPUT_NAME, const, finish_model, metadata, standardize_nodes
from toolchain.deploy.onnx_qdq import OUTPUT_Q_NAME, q_dq, qdq_dense_nodes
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


def _taps(nodes: list, inits: list, x: str, i: int, width: int) -> str:
    """Rows [N * L, C] -> [N * L / k, k * C]: k consecutive positions of one window side by side."""
    inits.append(const(f"conv{i}_taps_shape", np.array([-1, width], dtype=np.int64)))
    nodes.append(helper.make_node("Reshape", [x, f"conv{i}_taps_shape"], [f"conv{i}_taps"], name=f"conv{i}_taps"))
    return f"conv{i}_taps"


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
    last = len(folded.layers) - 1
    for i, layer in enumerate(folded.layers):
        if i < last:
            x = _taps(nodes, inits, x, i, layer.weight.shape[1])
        inits += [const(f"fc{i}_weight", layer.weight.astype(np.float32)),
                  const(f"fc{i}_bias", layer.bias.astype(np.float32))]
        y = OUTPUT_NAME if i == last else f"fc{i}"
        nodes.append(helper.make_node("Gemm", [x, f"fc{i}_weight", f"fc{i}_bias"], [y], name=f"fc{i}", transB=1))
        x = y
        if layer.relu:
            nodes.append(helper.make_node("Relu", [x], [f"relu{i}"], name=f"relu{i}"))
            x = f"relu{i}"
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
    first = qmodel.layers[0]
    q_dq(nodes, inits, x, "act0", first.input_scale, first.input_zp, "act0_dq")
    x = "act0_dq"
    last = len(qmodel.layers) - 1
    for i, layer in enumerate(qmodel.layers):
        if i < last:
            x = _taps(nodes, inits, x, i, layer.in_dim)
        y = qdq_dense_nodes(nodes, inits, i, layer, x, folded.layers[i].relu)
        dq_out = OUTPUT_NAME if i == last else f"act{i + 1}_dq"
        q_name = q_dq(nodes, inits, y, f"act{i + 1}", layer.output_scale, layer.output_zp, dq_out)
        x = dq_out
    nodes.append(helper.make_node("Identity", [q_name], [OUTPUT_Q_NAME], name="output_int8"))
    outputs = [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 1]),
               helper.make_tensor_value_info(OUTPUT_Q_NAME, TensorProto.INT8, ["N", 1])]
    return finish_model("hip_moment_tcn_qdq", nodes, inits, outputs,
                        _props(folded, fingerprint, task_set, {"precision": "int8 QDQ", "int8_output": OUTPUT_Q_NAME}),
                        "Causal TCN hip-moment estimator, int8 per-channel QDQ; numbers of the quantized TCN.",
                        inputs=[window])
