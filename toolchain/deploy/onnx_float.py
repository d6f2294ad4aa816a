"""Float ONNX export of a folded FCNN, built node by node with onnx.helper (deterministic bytes).

In: a `FoldedModel` and provenance (training data fingerprint, task set). Out: an ONNX ModelProto with
input "sensors" [N, 14] float32 in physical units, the standardization inside the graph (Sub, Div),
then Gemm/Relu per folded layer, and output "hip_moment" [N, 1] float32 in Nm/kg. metadata_props
record the input names, order and units, the output unit, the fingerprint, the task set and the
toolchain version. `check(model)` runs onnx.checker with full_check (shape inference included).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from toolchain import __version__
from toolchain.deploy.fold import FoldedLayer, FoldedModel
from toolchain.errors import ToolchainError
from toolchain.interface import INPUT_COLUMNS, INPUT_UNITS, TARGET_COLUMN, TARGET_UNIT

OPSET = 17
IR_VERSION = 8  # opset 17's IR version; keeps the files readable by older runtimes
INPUT_NAME = "sensors"
OUTPUT_NAME = "hip_moment"


def metadata(fingerprint: str, task_set: Sequence[str], extra: dict[str, str] | None = None) -> dict[str, str]:
    """The metadata_props both ONNX files carry."""
    props = {
        "input_names": json.dumps(list(INPUT_COLUMNS)),
        "input_units": json.dumps([INPUT_UNITS[c] for c in INPUT_COLUMNS]),
        "input_order": "sensors[:, i] is input_names[i]; the same order as the DBC and the C header",
        "output_name": TARGET_COLUMN,
        "output_unit": TARGET_UNIT,
        "training_data_fingerprint": str(fingerprint),
        "task_set": json.dumps(list(task_set)),
        "toolchain_version": __version__,
    }
    props.update(extra or {})
    return props


def const(name: str, array: np.ndarray) -> TensorProto:
    return numpy_helper.from_array(np.ascontiguousarray(array), name=name)


class Standardized(Protocol):
    """What the graph's standardization reads (a FoldedModel, a FoldedTCN)."""

    @property
    def mean(self) -> np.ndarray: ...

    @property
    def std(self) -> np.ndarray: ...


def standardize_nodes(folded: Standardized, source: str = INPUT_NAME
                      ) -> tuple[list[onnx.NodeProto], list[TensorProto], str]:
    """source -> (source - mean) / std; returns nodes, initializers and the output tensor name."""
    inits = [const("std_mean", folded.mean.astype(np.float32)), const("std_std", folded.std.astype(np.float32))]
    nodes = [helper.make_node("Sub", [source, "std_mean"], ["centered"], name="standardize_sub"),
             helper.make_node("Div", ["centered", "std_std"], ["standardized"], name="standardize_div")]
    return nodes, inits, "standardized"


def finish_model(graph_name: str, nodes: list, inits: list, outputs: list, props: dict[str, str], doc: str,
                 inputs: list | None = None) -> onnx.ModelProto:
    """The checked model; its input is "sensors" [N, 14] unless `inputs` says otherwise."""
    inputs = inputs or [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", len(INPUT_COLUMNS)])]
    graph = helper.make_graph(nodes, graph_name, inputs, outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="hipmoment-toolchain", producer_version=__version__,
                              doc_string=doc)
    model.ir_version = IR_VERSION
    helper.set_model_props(model, props)
    check(model)
    return model


def float_layer_nodes(nodes: list, inits: list, layers: Sequence[FoldedLayer], x: str,
                      before: Callable[[int, str], str] | None = None) -> None:
    """Gemm [-> Relu] per layer from x to "hip_moment"; `before(k, x)` may add nodes ahead of layer k
    and return its input's name."""
    for k, layer in enumerate(layers):
        if before is not None:
            x = before(k, x)
        inits += [const(f"fc{k}_weight", layer.weight.astype(np.float32)),
                  const(f"fc{k}_bias", layer.bias.astype(np.float32))]
        y = OUTPUT_NAME if k == len(layers) - 1 else f"fc{k}"
        nodes.append(helper.make_node("Gemm", [x, f"fc{k}_weight", f"fc{k}_bias"], [y], name=f"fc{k}", transB=1))
        x = y
        if layer.relu:
            nodes.append(helper.make_node("Relu", [x], [f"relu{k}"], name=f"relu{k}"))
            x = f"relu{k}"


def export_float(folded: FoldedModel, *, fingerprint: str, task_set: Sequence[str]) -> onnx.ModelProto:
    """The folded float model as an ONNX graph taking physical units."""
    nodes, inits, x = standardize_nodes(folded)
    float_layer_nodes(nodes, inits, folded.layers, x)
    out = helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 1])
    return finish_model("hip_moment_fcnn_float", nodes, inits, [out],
                        metadata(fingerprint, task_set, {"precision": "float32"}),
                        "FCNN hip-moment estimator, BatchNorm folded, standardization in the graph.")


def check(model: onnx.ModelProto) -> None:
    try:
        onnx.checker.check_model(model, full_check=True)
    except onnx.checker.ValidationError as exc:
        raise ToolchainError(f"exported ONNX graph '{model.graph.name}' fails onnx.checker: {exc}") from None


def save(model: onnx.ModelProto, path: Path) -> Path:
    path = Path(path)
    path.write_bytes(model.SerializeToString(deterministic=True))
    return path
