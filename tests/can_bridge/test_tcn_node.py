"""The node with a stateful backend (the int8 TCN): the window is reset by every fault, and the fail-safe
holds torque at zero until it is full again; the C and numpy streaming backends give the same bits."""

from __future__ import annotations

import numpy as np
import pytest
from node_kit import CODEC, CaptureBus, F, feed, frames_of, sample_raw

from can_bridge.backend_tcn import TcnBackend
from can_bridge.backends import StatefulBackend
from can_bridge.node import ActuatorConfig, InferenceNode, NodeConfig
from toolchain.deploy.tcn_firmware import build_tcn_host_library, reference_tcn
from toolchain.deploy.tcn_int8 import GoldenStream

QTCN = reference_tcn()
W = QTCN.window  # 64 samples: 320 ms at 200 Hz


class Recording(TcnBackend):
    """The numpy TCN backend, noting each int8 output and each reset."""

    def __init__(self) -> None:
        self.outputs: list[int] = []
        self.resets = 0
        super().__init__(QTCN)
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        super().reset()

    def step_q(self, raw: np.ndarray) -> int:
        q = super().step_q(raw)
        self.outputs.append(q)
        return q


def tcn_node() -> tuple[InferenceNode, CaptureBus, Recording]:
    bus, backend = CaptureBus(), Recording()
    act = ActuatorConfig(gain=1.0, body_mass_kg=10.0, max_torque_nm=100.0, max_rate_nm_per_s=1e9)
    return InferenceNode(bus, backend, NodeConfig(), act, CODEC), bus, backend


def fresh_stream(seqs: range) -> list[int]:
    stream = GoldenStream(QTCN)
    return [stream.step(np.array(sample_raw(s), dtype=np.int16)) for s in seqs]


def run(node: InferenceNode, seqs: range) -> None:
    for s in seqs:
        feed(node, frames_of(s))


def test_the_tcn_backend_is_stateful_with_its_window():
    backend = TcnBackend(QTCN)
    assert isinstance(backend, StatefulBackend) and backend.window == W == 64


def test_torque_waits_for_a_full_window_from_the_start():
    node, bus, _ = tcn_node()
    run(node, range(W - 1))
    assert node.e2e_state == "INIT"
    assert all(c[2] == 0.0 and c[3] == F["recovering"] for c in bus.commands())
    run(node, range(W - 1, W + 3))
    assert node.e2e_state == "VALID"
    assert all(c[3] & F["recovering"] == 0 for c in bus.commands()[W - 1:])


@pytest.mark.parametrize("fault", ["gap", "stale"])
def test_a_fault_resets_the_window_and_holds_torque_until_it_is_full_again(fault):
    node, bus, backend = tcn_node()
    run(node, range(W + 5))
    assert node.e2e_state == "VALID" and backend.resets == 0
    if fault == "gap":
        start = W + 5 + 3  # three samples lost
    else:
        node.on_timer(node.next_due_ns)  # no data for the stale timeout: fail-safe command, window broken
        start = W + 5
    before, outputs_before = len(bus.commands()), len(backend.outputs)
    run(node, range(start, start + W + 4))
    after = bus.commands()[before:]
    assert backend.resets == 1
    # the window restarts at the first sample after the fault: its outputs are a fresh stream's
    assert backend.outputs[outputs_before:] == fresh_stream(range(start, start + W + 4))
    held = [c[3] & (F["recovering"] | F["seq_gap"]) != 0 for c in after]
    # a gap flags its own sample; after a stale spell the next sample is the window's first good one
    first_torque = W if fault == "gap" else W - 1
    assert held == [True] * first_torque + [False] * (len(after) - first_torque), [c[3] for c in after]
    assert all(c[2] == 0.0 for c in after[:first_torque])


def test_the_c_streaming_backend_equals_the_numpy_one(tmp_path):
    c_backend = TcnBackend(QTCN, build_tcn_host_library(QTCN, tmp_path))
    numpy_backend = TcnBackend(QTCN)
    rng = np.random.default_rng(0)
    raw = np.cumsum(rng.integers(-400, 400, size=(300, 14)), axis=0).clip(-32000, 32000).astype(np.int16)
    got, want = [], []
    for i, r in enumerate(raw):
        if i == 170:  # a new stream mid-way
            c_backend.reset()
            numpy_backend.reset()
        got.append(c_backend.step_q(r))
        want.append(numpy_backend.step_q(r))
    assert got == want
    np.testing.assert_array_equal(c_backend.predict(raw), numpy_backend.predict(raw))
    assert c_backend.label.startswith("c tcn") and numpy_backend.label.startswith("numpy tcn")
