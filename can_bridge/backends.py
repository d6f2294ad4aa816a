"""Inference backends of the node, found by name in a small registry (python-can style plug-ins).

In: in-memory objects (the host firmware library and the quantized model, an ONNX model, an FCNN and
its standardizer) or, through `from_artifacts`, the artifacts folder of `toolchain build-model` (read
through `ArtifactLayout`). Out: an object with `infer(raw) -> float` (one sample of 14 int16 CAN counts
-> hip moment in Nm/kg; preallocated buffers, the hot path) and `predict(raw) -> float64[N]` (a batch,
for checks). Built in: `c` (firmware library via ctypes, int8 or float, here), `onnx` (ONNX Runtime,
one thread, no spinning, IOBinding; `backend_onnx`) and `torch` (the reference model; `backend_torch`),
each module loaded only when its backend is asked for. More can be plugged in through the entry-point
group `can_bridge.backends` (name = "module:Class"). Raw counts become physical units
through the model's `InputScaling`.
"""

from __future__ import annotations

import ctypes
import functools
import importlib
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from toolchain.deploy.firmware import FirmwareLibrary
from toolchain.deploy.qmodel import QuantizedModel
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS, InputScaling, default_scaling
from toolchain.layout import ArtifactLayout

ENTRY_POINT_GROUP = "can_bridge.backends"
BACKENDS: dict[str, str] = {
    "c": "can_bridge.backends:CBackend",
    "onnx": "can_bridge.backend_onnx:OnnxBackend",
    "torch": "can_bridge.backend_torch:TorchBackend",
}
# HEARTBEAT `backend` codes (VAL_ table of exo.dbc).
HEARTBEAT_CODES = {"c_int8": 0, "c_float": 1, "onnx": 2, "torch": 3}


@runtime_checkable
class Backend(Protocol):
    name: str          # a HEARTBEAT_CODES key, or any name for plug-ins
    label: str         # human-readable, e.g. "c (int8)"

    def infer(self, raw: np.ndarray) -> float: ...      # int16 [14] -> Nm/kg

    def predict(self, raw: np.ndarray) -> np.ndarray: ...  # int16 [N,14] -> float64 [N]


@runtime_checkable
class StatefulBackend(Backend, Protocol):
    """A backend with memory (a temporal model): `infer` takes the next sample of a stream and uses the
    last `window` samples; `reset()` starts a new stream. `predict` runs its rows as one stream from a
    reset. The node resets it after every fault and holds torque for `window` samples (node.py)."""

    window: int

    def reset(self) -> None: ...


class CBackend:
    """The host firmware library: batches through `toolchain.deploy.firmware.FirmwareLibrary`, one sample
    (the node's hot path) through the C entry points `fcnn_infer_s8` / `fcnn_infer_f32` bound once with
    ctypes to preallocated buffers, so a call costs about a microsecond. `qmodel` (the quantized model the
    library was built from) gives the int8 output scale and the input scaling of the float path."""

    def __init__(self, library: FirmwareLibrary, *, precision: str = "int8", qmodel: QuantizedModel | None = None,
                 scaling: InputScaling | None = None) -> None:
        if precision not in ("int8", "float"):
            raise ToolchainError(f"c backend: precision must be 'int8' or 'float', not {precision!r}")
        if precision == "int8" and qmodel is None:
            raise ToolchainError("c backend: int8 needs the quantized model (deploy/quantized.json)")
        self.lib = library
        self.precision = precision
        self.name = "c_int8" if precision == "int8" else "c_float"
        self.label = f"c ({precision})"
        self.scaling = scaling or (qmodel.scaling if qmodel is not None else default_scaling())
        self._raw = np.zeros(N_INPUTS, dtype=np.int16)
        self._x = np.zeros(N_INPUTS, dtype=np.float32)
        self._scale = self.scaling.scale.astype(np.float32)
        self._offset = self.scaling.offset.astype(np.float32)
        if qmodel is not None:
            self._out_zp = float(qmodel.output_zp)
            self._out_scale = float(qmodel.output_scale)
        self._one = self._bind_one(library)

    def _bind_one(self, library: FirmwareLibrary) -> Any:
        """`fcnn_infer_s8(raw)` or `fcnn_infer_f32(x)` of the library file, on this backend's buffer."""
        path = getattr(library, "path", None)
        if path is None:  # a library object without a file: go through its batch interface
            return None
        cdll = ctypes.CDLL(str(Path(path).resolve()))
        fn = cdll.fcnn_infer_s8 if self.precision == "int8" else cdll.fcnn_infer_f32
        fn.argtypes = [ctypes.c_void_p]
        fn.restype = ctypes.c_int8 if self.precision == "int8" else ctypes.c_float
        buffer = self._raw if self.precision == "int8" else self._x
        return functools.partial(fn, buffer.ctypes.data)

    @classmethod
    def from_artifacts(cls, artifacts: Path, precision: str = "int8", **_: Any) -> CBackend:
        layout = ArtifactLayout(artifacts)
        library = layout.need(layout.host_library, "firmware library")
        qmodel = QuantizedModel.from_json(layout.need(layout.quantized_json, "quantized model"))
        return cls(FirmwareLibrary(library), precision=precision, qmodel=qmodel)

    def infer(self, raw: np.ndarray) -> float:
        if self.precision == "int8":
            self._raw[:] = raw
            q = self._one() if self._one is not None else int(self.lib.infer_s8(self._raw[None])[0])
            return (q - self._out_zp) * self._out_scale
        np.multiply(raw, self._scale, out=self._x)
        self._x += self._offset
        return float(self._one() if self._one is not None else self.lib.infer_f32(self._x[None])[0])

    def predict(self, raw: np.ndarray) -> np.ndarray:
        raw = np.ascontiguousarray(raw, dtype=np.int16)
        if self.precision == "int8":
            return (self.lib.infer_s8(raw).astype(np.float64) - self._out_zp) * self._out_scale
        x = (raw * self._scale + self._offset).astype(np.float32)
        return self.lib.infer_f32(x).astype(np.float64)


def available_backends() -> dict[str, str]:
    found = dict(BACKENDS)
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def load_backend(name: str, artifacts: Path, **options: Any) -> Backend:
    """Backend `name` built from an artifacts folder (`options` go to its `from_artifacts`)."""
    registry = available_backends()
    if name not in registry:
        raise ToolchainError(f"unknown backend {name!r}; choose one of {', '.join(sorted(registry))}")
    module_name, _, cls_name = registry[name].partition(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    backend = cls.from_artifacts(Path(artifacts), **options)
    if not isinstance(backend, Backend):
        raise ToolchainError(f"backend {name!r} ({registry[name]}) lacks infer/predict/name/label")
    return backend
