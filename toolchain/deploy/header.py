"""C header generator: a QuantizedModel plus the float layers in, the text of `fcnn_model.h` out.

`emit_header(qmodel, float_layers, meta) -> str`. The header fills the structs of
firmware_model/include/fcnn_types.h: layer sizes as named constants, `static const` int8 weights,
int32 biases, per-channel multipliers and shifts, zero points and clamps, the input quantization, the
output scale and zero point, the conversion to DBC COMMAND.hip_moment counts, and the float weights of
the float path. Emitting is deterministic: the same inputs give byte-identical text.

`float_layers` is what the float C path computes, taking *physical* inputs (standardization folded
into layer 0): a sequence whose items are either objects with `.weight` [out, in], `.bias` [out] and
`.relu` (e.g. `FoldedModel.physical_layers()`), or tuples `(weight, bias, relu)`; they are stored as
float32. `meta` is a mapping of short strings (source config, data fingerprint, task set, ...) written
into the comment block; values that are not strings are written as compact JSON.

The int8 layers are written twice, chosen by the preprocessor (fcnn_types.h `FCNN_DSP_LAYOUT`): plainly
([out][in] int8 weights, bias, multiplier, shift) for the portable C and `FCNN_NO_FAST_PATH` builds,
and in the Cortex-M4 DSP kernel's layout, whose numbers `dsp_layout` computes. Both give the golden
model's bits. This module only writes C text.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from toolchain.deploy.dsp_layout import DspLayer, dsp_input, dsp_layers
from toolchain.deploy.golden import counts_params, validate_qmodel
from toolchain.deploy.qmodel import QuantizedDense, QuantizedModel
from toolchain.errors import ToolchainError
from toolchain.interface import INPUT_COLUMNS, N_INPUTS

FloatLayer = tuple[np.ndarray, np.ndarray, bool]
_PER_LINE_INT = 16
_PER_LINE_FLOAT = 6


def float_layers_of(layers: Sequence[Any]) -> list[FloatLayer]:
    """Normalise the accepted float layer forms to [(W float32 [out, in], b float32 [out], relu)]."""
    out: list[FloatLayer] = []
    for k, layer in enumerate(layers):
        if hasattr(layer, "weight"):
            w, b, relu = layer.weight, layer.bias, layer.relu
        else:
            try:
                w, b, relu = layer
            except (TypeError, ValueError):
                raise ToolchainError(f"float layer {k}: expected (weight, bias, relu) or an object with "
                                     ".weight/.bias/.relu, got {type(layer).__name__}") from None
        w = np.asarray(w, dtype=np.float32)
        b = np.asarray(b, dtype=np.float32)
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise ToolchainError(f"float layer {k}: weight {w.shape} and bias {b.shape} do not match")
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise ToolchainError(f"float layer {k}: non-finite weights or biases; the trained model is broken")
        out.append((w, b, bool(relu)))
    return out


def model_hash(qmodel: QuantizedModel, float_layers: Sequence[FloatLayer]) -> str:
    """sha256 over every number the header carries (canonical byte order)."""
    digest = hashlib.sha256()
    for arr in (qmodel.in_mult, qmodel.in_bias, qmodel.in_shift, qmodel.scaling.scale, qmodel.scaling.offset):
        digest.update(np.ascontiguousarray(arr, dtype="<f8" if arr.dtype.kind == "f" else "<i8").tobytes())
    for layer in qmodel.layers:
        for arr in (layer.weights, layer.bias, layer.multiplier, layer.shift):
            digest.update(np.ascontiguousarray(arr, dtype="<i8").tobytes())
        digest.update(np.asarray([layer.output_zp, layer.act_min, layer.act_max, layer.input_zp], "<i8").tobytes())
        digest.update(np.asarray([layer.output_scale], "<f8").tobytes())
    for w, b, relu in float_layers:
        digest.update(np.ascontiguousarray(w, "<f4").tobytes() + np.ascontiguousarray(b, "<f4").tobytes())
        digest.update(b"R" if relu else b"L")
    return digest.hexdigest()


def _c_float(v: float) -> str:
    text = np.format_float_scientific(np.float32(v), unique=True, trim="-", exp_digits=2)
    return text.replace(".e", "e") + "f"


def _c_int(v: int) -> str:
    v = int(v)
    return "(-2147483647 - 1)" if v == -(2**31) else str(v)


def _array(ctype: str, name: str, size: str, values: Sequence[str], per_line: int, comment: str = "") -> str:
    lines = [f"/* {comment} */"] if comment else []
    lines.append(f"static const {ctype} {name}[{size}] FCNN_PLACE({name}) = {{")
    for i in range(0, len(values), per_line):
        lines.append("    " + ", ".join(values[i:i + per_line]) + ",")
    lines.append("};")
    return "\n".join(lines)


def _matrix(ctype: str, name: str, size: str, rows: np.ndarray, fmt: Any, per_line: int, comment: str) -> str:
    lines = [f"/* {comment} */", f"static const {ctype} {name}[{size}] FCNN_PLACE({name}) = {{"]
    for o, row in enumerate(rows):
        vals = [fmt(v) for v in row]
        for i in range(0, len(vals), per_line):
            tail = f"  /* row {o} */" if i == 0 else ""
            lines.append("    " + ", ".join(vals[i:i + per_line]) + "," + tail)
    lines.append("};")
    return "\n".join(lines)


def _check_match(qmodel: QuantizedModel, layers: list[FloatLayer]) -> None:
    if len(layers) != len(qmodel.layers):
        raise ToolchainError(f"{len(layers)} float layers but {len(qmodel.layers)} int8 layers; pass the "
                             "folded model the quantized model was made from")
    for k, ((w, _, relu), q) in enumerate(zip(layers, qmodel.layers)):
        if w.shape != q.weights.shape:
            raise ToolchainError(f"layer {k}: float weights {w.shape} but int8 weights {q.weights.shape}")
        if relu != (k < len(layers) - 1) or (q.act_min == -128 and relu and q.output_zp != -128):
            raise ToolchainError(f"layer {k}: ReLU on the hidden layers and a linear head expected")


def _input_plain(qmodel: QuantizedModel) -> list[str]:
    return [
        _array("int32_t", "fcnn_in_mult", "FCNN_N_INPUTS", [_c_int(v) for v in qmodel.in_mult], 7),
        _array("int32_t", "fcnn_in_bias", "FCNN_N_INPUTS", [_c_int(v) for v in qmodel.in_bias], 7),
        _array("int32_t", "fcnn_in_shift", "FCNN_N_INPUTS", [_c_int(v) for v in qmodel.in_shift], _PER_LINE_INT),
        "static const fcnn_input_quant_t fcnn_input_quant = {",
        "    .n_inputs = FCNN_N_INPUTS, .mult = fcnn_in_mult, .bias = fcnn_in_bias, .shift = fcnn_in_shift,",
        "};",
    ]


def _zp_line(q: QuantizedDense) -> str:
    return f"        .output_zp = {q.output_zp}, .act_min = {q.act_min}, .act_max = {q.act_max},"


def int8_plain(qmodel: QuantizedModel) -> list[str]:
    """The int8 path laid out plainly: [out][in] weights, bias, multiplier, shift."""
    lines, table = ["#define FCNN_INPUT_FAST 0", *_input_plain(qmodel)], []
    for k, q in enumerate(qmodel.layers):
        lines += [
            "",
            _matrix("int8_t", f"fcnn_l{k}_weights", f"FCNN_L{k}_OUT * FCNN_L{k}_IN", q.weights, _c_int,
                    25, f"layer {k} weights [out][in], symmetric per output channel"),
            _array("int32_t", f"fcnn_l{k}_bias", f"FCNN_L{k}_OUT", [_c_int(v) for v in q.bias], 8,
                   "int32 bias, input zero point folded in"),
            _array("int32_t", f"fcnn_l{k}_mult", f"FCNN_L{k}_OUT", [_c_int(v) for v in q.multiplier], 8,
                   "requantization multiplier, [2^30, 2^31)"),
            _array("int32_t", f"fcnn_l{k}_shift", f"FCNN_L{k}_OUT", [_c_int(v) for v in q.shift], _PER_LINE_INT,
                   "total right shift"),
        ]
        table += [
            "    {",
            f"        .in_dim = FCNN_L{k}_IN, .out_dim = FCNN_L{k}_OUT, .weights = fcnn_l{k}_weights,",
            f"        .bias = fcnn_l{k}_bias, .multiplier = fcnn_l{k}_mult, .shift = fcnn_l{k}_shift,",
            _zp_line(q),
            "    },",
        ]
    return lines + ["", "static const fcnn_dense_s8_t fcnn_layers_s8[FCNN_N_LAYERS] = {", *table, "};"]


def _int8_dsp(qmodel: QuantizedModel, dsp: list[DspLayer]) -> list[str]:
    """The int8 path in the Cortex-M4 DSP kernel's layout (fcnn_types.h)."""
    fast = dsp_input(qmodel)
    if fast is None:
        lines = ["#define FCNN_INPUT_FAST 0", *_input_plain(qmodel)]
    else:
        lines = ["#define FCNN_INPUT_FAST 1",
                 _array("int32_t", "fcnn_in_fast", "FCNN_N_INPUTS * 4", [_c_int(v) for v in fast.ravel()], 8,
                        "per channel {m, bias_lo, bias_hi, j}: q = sat8(hi32(raw * m + bias64) >> j)"),
                 "static const fcnn_input_quant_t fcnn_input_quant = {",
                 "    .n_inputs = FCNN_N_INPUTS, .fast = fcnn_in_fast,",
                 "};"]
    table = []
    for k, (q, d) in enumerate(zip(qmodel.layers, dsp)):
        lines += [
            "",
            _array("uint32_t", f"fcnn_l{k}_packed", str(len(d.words)), [f"0x{int(v):08x}u" for v in d.words], 8,
                   f"layer {k} weights in the DSP kernel's order: int16 lanes 256 * w[2p+1][i] + w[2p][i]"),
            _array("int32_t", f"fcnn_l{k}_plan", str(len(d.plan)), [_c_int(v) for v in d.plan], 8,
                   "per block {bias_a + 256 * bias_b, bias_a} x 2 pairs (input offset folded in), then {mult, r, k} "
                   "x 4 rows"),
        ]
        table += [
            "    {",
            f"        .in_dim = FCNN_L{k}_IN, .out_dim = FCNN_L{k}_OUT,",
            _zp_line(q),
            f"        .packed = fcnn_l{k}_packed, .requant = fcnn_l{k}_plan,",
            "    },",
        ]
    return lines + ["", "static const fcnn_dense_s8_t fcnn_layers_s8[FCNN_N_LAYERS] = {", *table, "};"]


def _int8_body(qmodel: QuantizedModel) -> list[str]:
    lines = ["/* ---- int8 path ---- */", ""]
    for k, q in enumerate(qmodel.layers):
        kind = "ReLU" if k < len(qmodel.layers) - 1 else "linear head"
        lines.append(f"/* Layer {k}: {q.in_dim} -> {q.out_dim}, {kind}. Input scale {q.input_scale:.6g} zp "
                     f"{q.input_zp}; output scale {q.output_scale:.6g} zp {q.output_zp}. */")
    lines += ["", "/* Input quantization per channel: q = sat8(((int64)raw * mult + bias) >> shift). Channels: "
              + ", ".join(INPUT_COLUMNS) + ". */"]
    dsp, why = dsp_layers(qmodel)
    if dsp is None:
        return lines + [f"/* Plain layout only: the DSP kernel's bounds do not hold ({why}). */",
                        "#define FCNN_DSP_LAYOUT 0", *int8_plain(qmodel)]
    return lines + ["#if FCNN_DSP_AVAILABLE /* Cortex-M4 fast path: see fcnn_types.h */", "#define FCNN_DSP_LAYOUT 1",
                    *_int8_dsp(qmodel, dsp), "", "#else /* portable C and FCNN_NO_FAST_PATH */",
                    "#define FCNN_DSP_LAYOUT 0", *int8_plain(qmodel), "#endif /* FCNN_DSP_AVAILABLE */"]


def emit_header(qmodel: QuantizedModel, float_layers: Sequence[Any], meta: Mapping[str, Any]) -> str:
    """The text of fcnn_model.h for `qmodel` (int8 path) and `float_layers` (float path, physical units)."""
    validate_qmodel(qmodel)
    layers = float_layers_of(float_layers)
    _check_match(qmodel, layers)
    digest = model_hash(qmodel, layers)
    counts_mult, counts_shift = counts_params(qmodel)
    dims = [N_INPUTS] + [q.out_dim for q in qmodel.layers]
    arch = " -> ".join(f"{d}" + (" (ReLU)" if 0 < i < len(dims) - 1 else "") for i, d in enumerate(dims))
    macs = sum(q.in_dim * q.out_dim for q in qmodel.layers)

    head = [
        "/*",
        " * fcnn_model.h - the hip-moment FCNN for firmware_model/ (int8 and float paths).",
        " *",
        " * Generated by toolchain.deploy.header.emit_header (`toolchain build-model`); do not edit:",
        " * re-run the build instead. Integer arithmetic: docs/contracts.md \"int8 scheme\", mirrored",
        " * bit for bit by toolchain/deploy/golden.py. Struct layouts: fcnn_types.h.",
        " *",
        f" * model hash:   sha256:{digest}",
        f" * network:      {arch}, {macs} MACs",
        " * int8 input:   raw int16 CAN counts of the DBC input signals, in the order below",
        " * float input:  physical units (rad, rad/s, m/s^2), standardization folded into layer 0",
        " * output:       hip flexion moment, Nm/kg = (q - FCNN_OUTPUT_ZP) * FCNN_OUTPUT_SCALE",
    ]
    for key in sorted(meta):
        value = meta[key]
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True, separators=(",", ":"))
        head.append(f" * {key + ':':<13} {text}".rstrip().replace("*/", "* /"))
    head += [" */", "#ifndef FCNN_MODEL_H", "#define FCNN_MODEL_H", "", '#include "fcnn_types.h"', ""]

    consts = [
        f'#define FCNN_MODEL_HASH "{digest}"',
        f"#define FCNN_N_INPUTS {N_INPUTS}",
        f"#define FCNN_N_OUTPUTS {dims[-1]}",
        f"#define FCNN_N_LAYERS {len(qmodel.layers)}",
        f"#define FCNN_MAX_WIDTH {max(dims)}",
        f"#define FCNN_N_MACS {macs}",
    ]
    for k, q in enumerate(qmodel.layers):
        consts += [f"#define FCNN_L{k}_IN {q.in_dim}", f"#define FCNN_L{k}_OUT {q.out_dim}"]
    consts += [
        "",
        "/* Output: int8 q -> Nm/kg, and -> DBC COMMAND.hip_moment counts (0.001 Nm/kg):",
        " * counts = sat16(((q - FCNN_OUTPUT_ZP) * FCNN_COUNTS_MULT + 2^(FCNN_COUNTS_SHIFT-1))"
        " >> FCNN_COUNTS_SHIFT) */",
        f"#define FCNN_OUTPUT_ZP ({qmodel.output_zp})",
        f"#define FCNN_OUTPUT_SCALE {_c_float(qmodel.output_scale)}",
        f"#define FCNN_COUNTS_MULT {counts_mult}",
        f"#define FCNN_COUNTS_SHIFT {counts_shift}",
    ]

    body = _int8_body(qmodel)
    body += ["", "/* ---- float path (physical inputs) ---- */"]
    table = []
    for k, (w, b, relu) in enumerate(layers):
        body += [
            "",
            _matrix("float", f"fcnn_l{k}_weights_f32", f"FCNN_L{k}_OUT * FCNN_L{k}_IN", w, _c_float,
                    _PER_LINE_FLOAT, f"layer {k} float weights [out][in]"
                    + (", standardization folded in" if k == 0 else "")),
            _array("float", f"fcnn_l{k}_bias_f32", f"FCNN_L{k}_OUT", [_c_float(v) for v in b], _PER_LINE_FLOAT),
        ]
        table.append(f"    {{ .in_dim = FCNN_L{k}_IN, .out_dim = FCNN_L{k}_OUT, .weights = fcnn_l{k}_weights_f32,"
                     f" .bias = fcnn_l{k}_bias_f32, .relu = {int(relu)} }},")
    body += ["", "static const fcnn_dense_f32_t fcnn_layers_f32[FCNN_N_LAYERS] = {"] + table + ["};"]

    body += [
        "",
        "/* ---- the model ---- */",
        "",
        _array("float", "fcnn_dbc_scale", "FCNN_N_INPUTS", [_c_float(v) for v in qmodel.scaling.scale], 7,
               "DBC scaling of the inputs: physical = raw * scale + offset"),
        _array("float", "fcnn_dbc_offset", "FCNN_N_INPUTS", [_c_float(v) for v in qmodel.scaling.offset], 7),
        "static const fcnn_model_t fcnn_model = {",
        "    .n_layers = FCNN_N_LAYERS, .max_width = FCNN_MAX_WIDTH, .input = &fcnn_input_quant,",
        "    .layers_s8 = fcnn_layers_s8, .layers_f32 = fcnn_layers_f32,",
        "    .dbc_scale = fcnn_dbc_scale, .dbc_offset = fcnn_dbc_offset,",
        "    .output_zp = FCNN_OUTPUT_ZP, .output_scale = FCNN_OUTPUT_SCALE,",
        "    .counts_mult = FCNN_COUNTS_MULT, .counts_shift = FCNN_COUNTS_SHIFT, .hash = FCNN_MODEL_HASH,",
        "};",
        "",
        "/* The one way in: firmware_model/src/fcnn_model.c passes this to the kernels. */",
        "static inline const fcnn_model_t *fcnn_model_get(void) { return &fcnn_model; }",
    ]
    tail = ["", "#endif /* FCNN_MODEL_H */", ""]
    return "\n".join(head + consts + [""] + body + tail)
