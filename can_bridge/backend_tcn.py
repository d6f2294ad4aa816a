"""The int8 TCN as a stateful node backend: one sample per `infer`, its window kept between calls.

The C streaming step (firmware_model/tcn, built for the host by `tcn_firmware.build_tcn_host_library`)
or, without a library, the numpy `GoldenStream`; both give the golden model's bits. The node resets it
after any fault and holds torque until `window` good samples have filled it again (node.py).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from toolchain.deploy.tcn_int8 import GoldenStream, QuantizedTCN
from toolchain.interface import N_INPUTS


class TcnBackend:
    """`infer(raw)`: the next raw int16 sample [14] of the stream -> Nm/kg; `reset()`: a new stream;
    `predict(raw)`: rows [N, 14] as one stream from a reset (it leaves the backend reset)."""

    name = "tcn_int8"

    def __init__(self, qtcn: QuantizedTCN, library: Path | None = None) -> None:
        self.qtcn = qtcn
        self.window = qtcn.window
        self._zp, self._scale = float(qtcn.qmodel.output_zp), float(qtcn.qmodel.output_scale)
        self._raw = np.zeros(N_INPUTS, dtype=np.int16)
        self._stream: GoldenStream | None = None
        if library is None:
            self._stream = GoldenStream(qtcn)
            self.label = f"numpy tcn (int8, window {self.window})"
        else:
            lib = ctypes.CDLL(str(Path(library).resolve()))
            lib.fcnn_tcn_step.restype = ctypes.c_int8
            lib.fcnn_tcn_step.argtypes = [ctypes.c_void_p]
            lib.fcnn_tcn_reset.restype, lib.fcnn_tcn_reset.argtypes = None, []
            self._lib = lib
            self.label = f"c tcn (int8, window {self.window})"
        self.reset()

    def reset(self) -> None:
        if self._stream is not None:
            self._stream.reset()
        else:
            self._lib.fcnn_tcn_reset()

    def step_q(self, raw: np.ndarray) -> int:
        """The int8 output of the next sample."""
        if self._stream is not None:
            return self._stream.step(raw)
        self._raw[:] = raw
        return int(self._lib.fcnn_tcn_step(self._raw.ctypes.data))

    def infer(self, raw: np.ndarray) -> float:
        return (self.step_q(raw) - self._zp) * self._scale

    def predict(self, raw: np.ndarray) -> np.ndarray:
        self.reset()
        out = np.array([self.infer(r) for r in np.asarray(raw, dtype=np.int16).reshape(-1, N_INPUTS)])
        self.reset()
        return out
