"""`pytest -m latency`: the figures of this checkout against the committed baseline (toolchain/bench/data/).

One measurement per session (fold, quantize, build, QEMU, host timing, short HIL runs against the bus
floor, the node's count under callgrind); each test checks one group of figures and prints the
side-by-side table. The last tests build deliberately worse variants and prove the checks catch them.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from toolchain.bench.baseline import compare, load_baseline
from toolchain.bench.measure import bridge_figures, measure, reference_models
from toolchain.bench.reference import DEFAULT_BASELINE, DEFAULT_REFERENCE_DIR, load_reference

pytestmark = pytest.mark.latency


@pytest.fixture(scope="module")
def baseline():
    return load_baseline(DEFAULT_BASELINE)


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("bench")


@pytest.fixture(scope="module")
def measured(bench_dir):
    return measure(DEFAULT_REFERENCE_DIR, bench_dir, progress=lambda _: None)


def _check_group(show, baseline, measured, prefix):
    group = {"figures": {k: v for k, v in baseline["figures"].items() if k.startswith(prefix)}}
    assert group["figures"], f"baseline has no {prefix}* figures"
    checks = compare(group, {"figures": {k: v for k, v in measured["figures"].items() if k.startswith(prefix)}})
    show(prefix + "*", checks)
    bad = [c for c in checks if not c.ok]
    assert not bad, "regressions:\n" + "\n".join(f"{c.name}: {c.note}" for c in bad)


# One test per group of figures, each with the rule of baseline.py that applies to it.
GROUPS = {
    "int8_outputs_equal_committed_golden": ("int8.",),
    "firmware_instructions_within_2pct": ("firmware.instructions.",),
    "firmware_cycles_within_2pct": ("firmware.cycles.", "firmware.cycles_flash_5ws."),
    "flash_and_ram_within_2pct": ("firmware.flash_bytes.", "firmware.ram_bytes."),
    "host_cost_ratios_within_margin": ("host.cost_ratio.",),
    "node_instructions_within_2pct": ("bridge.instructions.",),
    "hil_p99_over_bus_floor_within_margin": ("hil.",),
    "virtual_clock_latencies_exact": ("bus.",),
    "tcn_outputs_exact_and_cost_within_2pct": ("tcn.",),
}


@pytest.mark.parametrize("prefixes", GROUPS.values(), ids=GROUPS.keys())
def test_figures_keep_their_rule(show_table, baseline, measured, prefixes):
    for prefix in prefixes:
        _check_group(show_table, baseline, measured, prefix)


def test_slow_kernel_build_is_caught(show_table, baseline, tmp_path):
    """The int8 kernel with its fast path compiled out: same bits, more instructions -> must fail."""
    slow = measure(DEFAULT_REFERENCE_DIR, tmp_path, extra_cflags=("-DFCNN_NO_FAST_PATH",), skip_timing=True,
                   progress=lambda _: None)
    checks = {c.name: c for c in compare(baseline, slow) if not c.name.startswith(("host.", "hil.", "bridge."))}
    show_table("variant built with -DFCNN_NO_FAST_PATH (must fail)", list(checks.values()))
    assert not checks["firmware.instructions.int8"].ok
    assert not checks["firmware.cycles.int8"].ok and not checks["firmware.cycles.float"].ok
    assert all(checks[n].ok for n in ("int8.golden", "int8.host_c", "int8.m4"))
    assert not checks["tcn.instructions"].ok and checks["tcn.m4"].ok  # the TCN runs on the same int8 kernel


def test_weight_changed_by_one_step_is_caught(show_table, baseline, tmp_path):
    """One int8 weight moved one step toward zero: every int8 output check must fail (the firmware runs the
    same model)."""

    def bump(qmodel):
        import dataclasses

        layer = qmodel.layers[0]
        w = layer.weights.copy()
        i = int(np.argmax(np.abs(w[0])))
        w[0, i] += -1 if w[0, i] > 0 else 1  # toward zero: stays within -127..127
        return dataclasses.replace(qmodel, layers=(dataclasses.replace(layer, weights=w),) + qmodel.layers[1:])

    altered = measure(DEFAULT_REFERENCE_DIR, tmp_path, qmodel_hook=bump, skip_timing=True, progress=lambda _: None)
    checks = {c.name: c for c in compare(baseline, altered)}
    show_table("variant with one int8 weight moved one step (must fail)",
               [checks[n] for n in ("int8.golden", "int8.host_c", "int8.m4")])
    assert not any(checks[n].ok for n in ("int8.golden", "int8.host_c", "int8.m4"))


# Loaded into the counting child through PYTHONPATH: every frame is decoded through cantools once more
# on its way in, the per-call overhead the precompiled codec exists to avoid.
_CANTOOLS_IN_THE_HOT_PATH = """
import can_bridge.node as node

_handle = node.InferenceNode.handle


def handle(self, msg, now_ns):
    self.codec.dbc.db.decode_message(msg.arbitration_id, bytes(msg.data))
    return _handle(self, msg, now_ns)


node.InferenceNode.handle = handle
"""


def test_node_decoding_through_cantools_is_caught(show_table, baseline, measured, bench_dir, tmp_path,
                                                  monkeypatch):
    """The same node with cantools' decoder back in its frame path: both bridge counts must fail."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_CANTOOLS_IN_THE_HOT_PATH)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")])))
    ref = load_reference(DEFAULT_REFERENCE_DIR)
    _, qmodel = reference_models(ref)
    slowed = bridge_figures(ref, bench_dir / "host" / "libfcnn.so", qmodel, tmp_path / "count")
    checks = compare({"figures": {k: v for k, v in baseline["figures"].items() if k in slowed}},
                     {"figures": slowed})
    show_table("variant node decoding every frame through cantools (must fail)", checks)
    assert len(checks) == 2 and not any(c.ok for c in checks)
