"""QDQ ONNX export of the int8 model, hand-built with onnx.helper from the `QuantizedModel`'s numbers.

In: a `QuantizedModel`, the `FoldedModel` (for the standardization) and provenance. Out: an ONNX graph
with input "sensors" [N, 14] float32 in physical units: standardize -> QuantizeLinear(s0, z0) ->
DequantizeLinear, then per layer Gemm(DQ(int8 weights, per-channel scales), DQ(int32 bias, scale
s_x * s_w)) [-> Relu] -> QuantizeLinear(s_y, z_y) -> DequantizeLinear. Outputs "hip_moment" [N, 1]
(Nm/kg) and "hip_moment_q" [N, 1] int8, the latter comparable step for step with the golden model.
ONNX Runtime evaluates requantization in float and rounds half to even, where the golden model uses
an integer multiplier and rounds half up, so outputs can differ by an int8 step: `verify` measures it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import onnx
from onnx import TensorProto, helper

from toolchain.deploy.fold import FoldedModel
from toolchain.deploy.onnx_float import OUTPUT_NAME, const, finish_model, metadata, standardize_nodes
from toolchain.deploy.qmodel import QuantizedDense, QuantizedModel

OUTPUT_Q_NAME = "hip_moment_q"


def q_dq(nodes: list, inits: list, x: str, name: str, scale: float, zp: int, dq_out: str) -> str:
    """x -> QuantizeLinear -> (int8 tensor `name`_q) -> DequantizeLinear -> dq_out; returns the int8 name."""
    inits += [const(f"{name}_scale", np.array(scale, dtype=np.float32)),
              const(f"{name}_zp", np.array(zp, dtype=np.int8))]
    nodes.append(helper.make_node("QuantizeLinear", [x, f"{name}_scale", f"{name}_zp"], [f"{name}_q"],
                                  name=f"{name}_quantize"))
    nodes.append(helper.make_node("DequantizeLinear", [f"{name}_q", f"{name}_scale", f"{name}_zp"], [dq_out],
                                  name=f"{name}_dequantize"))
    return f"{name}_q"


def qdq_dense_nodes(nodes: list, inits: list, k: int, layer: QuantizedDense, x: str, relu: bool) -> str:
    """Layer k on the dequantized activations x: Gemm(DQ(int8 weights), DQ(int32 bias)) [-> Relu];
    returns its float output's name (to be quantized by the caller)."""
    w_scale = layer.weight_scales.astype(np.float32)
    # QDQ subtracts the input zero point in DequantizeLinear, so the bias is the one before the
    # zero point was folded into it: bias + z_x * sum_i w[o, i].
    bias = layer.bias.astype(np.int64) + layer.input_zp * layer.weights.astype(np.int64).sum(axis=1)
    b_scale = (np.float64(layer.input_scale) * layer.weight_scales).astype(np.float32)
    inits += [const(f"fc{k}_w_q", layer.weights.astype(np.int8)),
              const(f"fc{k}_w_scale", w_scale),
              const(f"fc{k}_w_zp", np.zeros(layer.out_dim, dtype=np.int8)),
              const(f"fc{k}_b_q", bias.astype(np.int32)),
              const(f"fc{k}_b_scale", b_scale),
              const(f"fc{k}_b_zp", np.zeros(layer.out_dim, dtype=np.int32))]
    nodes += [
        helper.make_node("DequantizeLinear", [f"fc{k}_w_q", f"fc{k}_w_scale", f"fc{k}_w_zp"], [f"fc{k}_w"],
                         name=f"fc{k}_w_dequantize", axis=0),
        helper.make_node("DequantizeLinear", [f"fc{k}_b_q", f"fc{k}_b_scale", f"fc{k}_b_zp"], [f"fc{k}_b"],
                         name=f"fc{k}_b_dequantize", axis=0),
        helper.make_node("Gemm", [x, f"fc{k}_w", f"fc{k}_b"], [f"fc{k}"], name=f"fc{k}", transB=1),
    ]
    if not relu:
        return f"fc{k}"
    nodes.append(helper.make_node("Relu", [f"fc{k}"], [f"relu{k}"], name=f"relu{k}"))
    return f"relu{k}"


def qdq_layer_nodes(nodes: list, inits: list, qmodel: QuantizedModel, relus: Sequence[bool], x: str,
                    before: Callable[[int, str], str] | None = None) -> list[onnx.ValueInfoProto]:
    """From the standardized x: quantize the input, then each layer's QDQ Gemm [-> Relu] and the
    quantization of its output, to "hip_moment" and "hip_moment_q"; `before(k, x)` may add nodes ahead
    of layer k and return its input's name. Returns the graph outputs."""
    l0 = qmodel.layers[0]
    q_dq(nodes, inits, x, "act0", l0.input_scale, l0.input_zp, "act0_dq")
    x = "act0_dq"
    last = len(qmodel.layers) - 1
    for k, layer in enumerate(qmodel.layers):
        if before is not None:
            x = before(k, x)
        y = qdq_dense_nodes(nodes, inits, k, layer, x, relus[k])
        dq_out = OUTPUT_NAME if k == last else f"act{k + 1}_dq"
        q_name = q_dq(nodes, inits, y, f"act{k + 1}", layer.output_scale, layer.output_zp, dq_out)
        x = dq_out
    nodes.append(helper.make_node("Identity", [q_name], [OUTPUT_Q_NAME], name="output_int8"))
    return [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 1]),
            helper.make_tensor_value_info(OUTPUT_Q_NAME, TensorProto.INT8, ["N", 1])]


def export_qdq(qmodel: QuantizedModel, folded: FoldedModel, *, fingerprint: str,
               task_set: Sequence[str]) -> onnx.ModelProto:
    """The int8 model as a QDQ graph (opset 17, per-channel weight quantization on axis 0)."""
    nodes, inits, x = standardize_nodes(folded)
    outputs = qdq_layer_nodes(nodes, inits, qmodel, [layer.relu for layer in folded.layers], x)
    return finish_model("hip_moment_fcnn_qdq", nodes, inits, outputs,
                        metadata(fingerprint, task_set, {"precision": "int8 QDQ",
                                                         "int8_output": OUTPUT_Q_NAME}),
                        "FCNN hip-moment estimator, int8 per-channel QDQ; numbers of quantized.json.")
