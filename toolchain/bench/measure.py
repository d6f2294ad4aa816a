"""Measure every regression figure on the committed reference (see baseline.py for the rules).

reference model -> fold -> quantize -> golden int8 outputs -> header -> host library and Cortex-M4 image
-> int8 outputs of both, QEMU instruction counts, flash and RAM -> the can_bridge backends built from
those objects -> host per-sample cost of each backend vs the numpy kernel -> short 1 kHz HIL runs (c
backend) against the bus floor (can_bridge.floor) in the same run -> the inference node's instructions
per sample under callgrind.
"""

from __future__ import annotations

import platform
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from can_bridge.backend_onnx import OnnxBackend
from can_bridge.backend_torch import TorchBackend
from can_bridge.backends import Backend, CBackend
from can_bridge.checker import match_commands
from can_bridge.floor import run_floor
from can_bridge.hil import HilConfig, run_session, stats_us
from can_bridge.streamer import SensorTrace
from toolchain.bench import bridge_count
from toolchain.bench.baseline import COUNT_MARGIN
from toolchain.bench.host_cost import numpy_reference, time_per_call
from toolchain.bench.reference import Reference, load_reference
from toolchain.deploy import firmware, firmware_cost, onnx_float
from toolchain.deploy.fold import FoldedModel, fold_fcnn
from toolchain.deploy.golden import golden_forward
from toolchain.deploy.header import emit_header
from toolchain.deploy.qmodel import QuantizedModel
from toolchain.deploy.quantize import quantize
from toolchain.deploy.tcn_firmware import build_tcn_m4_image, m4_input, reference_tcn, run_tcn_m4_image, tcn_m4_cost
from toolchain.deploy.tcn_header import emit_tcn_header
from toolchain.deploy.tcn_int8 import GoldenStream
from toolchain.errors import ToolchainError
from toolchain.interface import default_scaling
from toolchain.training.model import Standardizer

HOST_RATIO_MARGIN = 0.5    # per-call cost ratios: +50 % (a shared 2-core CI machine moves them ~20 %)
# HIL p99 over the bus floor measured in the same run (medians of 5 rounds, 8 runs per condition, 2-vCPU
# VM): 1.45-2.38 idle, 1.29-1.82 without SCHED_FIFO, 1.40-1.84 with 2 busy processes, 0.94-1.32 with both.
# A tail statistic, so +100 %; 7 rounds by default.
HIL_RATIO_MARGIN = 1.0
BUS_SECONDS = 0.5          # virtual-clock runs of the bus figures (deterministic)
BRIDGE_SAMPLES = 400       # counted samples of the node's frame path (after a warm-up)
HOST_BACKENDS = ("c_int8", "c_float", "onnx", "torch")


def _figure(kind: str, value: Any, what: str, margin: float | None = None) -> dict[str, Any]:
    spec = {"kind": kind, "value": value, "what": what}
    if margin is not None:
        spec["margin"] = margin
    return spec


def reference_models(ref: Reference, qmodel_hook: Callable | None = None) -> tuple[FoldedModel, QuantizedModel]:
    """The reference FCNN folded and quantized as build-model does it (`qmodel_hook` alters the result)."""
    folded = fold_fcnn(ref.fcnn(), Standardizer.from_dict(ref.standardizer))
    qmodel = quantize(folded, ref.calibration_x, method=ref.calibration["method"],
                      percentile=float(ref.calibration.get("percentile", 99.99)))
    if qmodel_hook is not None:
        qmodel = qmodel_hook(qmodel)
    return folded, qmodel


@dataclass(frozen=True)
class _Built:
    """The reference's deployed forms, as the backends take them."""

    folded: FoldedModel
    qmodel: QuantizedModel
    library: Path

    def backend(self, label: str, ref: Reference) -> Backend:
        if label in ("c_int8", "c_float"):
            return CBackend(firmware.FirmwareLibrary(self.library), precision=label[2:], qmodel=self.qmodel)
        if label == "onnx":
            return OnnxBackend(onnx_float.export_float(self.folded, fingerprint=ref.digest, task_set=[]))
        if label == "torch":
            return TorchBackend(ref.fcnn(), Standardizer.from_dict(ref.standardizer))
        raise ToolchainError(f"bench: no backend {label!r}")


def _host_costs(ref: Reference, built: _Built, rounds: int) -> tuple[dict, dict]:
    raw = ref.vectors_raw[:16]  # short rounds: a round that a context switch hits is simply not the fastest
    phys = [x.astype(np.float32) for x in built.qmodel.scaling.to_physical(raw)]
    candidates: dict[str, tuple[Callable, list[np.ndarray]]] = {"numpy_reference": (
        numpy_reference(built.folded.physical_layers()), phys)}
    for label in HOST_BACKENDS:
        candidates[label] = (built.backend(label, ref).infer, [np.ascontiguousarray(r) for r in raw])
    ns = time_per_call(candidates, rounds=rounds)
    ref_ns = ns.pop("numpy_reference")
    return {label: v / ref_ns for label, v in ns.items()}, {"numpy_reference_ns": ref_ns, **ns}


def _trace(ref: Reference) -> SensorTrace:
    return SensorTrace(ref.trace_x, ref.trace_y, ref.trace_trial.astype(object), 200.0,
                       str(ref.source.get("held_out_subject", "reference")), ref.body_mass_kg)


def bridge_figures(ref: Reference, library: Path, qmodel: QuantizedModel, work_dir: Path) -> dict[str, dict[str, Any]]:
    """bridge.instructions.{classic,fd}: the inference node's instructions per sample (callgrind)."""
    raw = default_scaling().to_raw(_trace(ref).resampled(1000.0).take(BRIDGE_SAMPLES + bridge_count.WARMUP_SAMPLES).x)
    figures = {}
    for span, n in bridge_count.count(library, qmodel, raw, work_dir).items():
        figures[f"bridge.instructions.{span}"] = _figure(
            "count", round(n, 1), f"instructions per sample, inference node ({span} frames, c int8 backend; "
            "callgrind)", COUNT_MARGIN)
        figures[f"bridge.instructions.{span}"]["setup"] = bridge_count.setup()
    return figures


def bus_figures(ref: Reference, built: _Built, m4_cycles: float) -> dict[str, dict[str, Any]]:
    """bus.virtual_latency_ns.{classic,fd}: every sample's sensor-to-command latency on the virtual clock
    (the DBC's bitrates, node time from this build's Cortex-M4 count): deterministic, so gated exactly."""
    figures = {}
    backend = built.backend("c_int8", ref)
    for plan, fd in (("classic", False), ("fd", True)):
        cfg = HilConfig(backend="c", rate_hz=1000.0, duration_s=BUS_SECONDS, fd=fd, clock="virtual",
                        node_time="m4", m4_cycles=m4_cycles, figures=False, progress=False)
        trace = _trace(ref).resampled(cfg.rate_hz).take(cfg.n_samples)
        session = run_session(cfg, default_scaling().to_raw(trace.x), backend, trace.body_mass_kg)
        check = match_commands(session.log, session.node.command)
        figures[f"bus.virtual_latency_ns.{plan}"] = _figure(
            "exact", check.latency_ns.astype(int).tolist(),
            f"sensor-to-command latency of every sample [ns], {plan} frames, virtual clock at 1 kHz on the DBC's "
            "bitrates, c int8 backend, node time from the Cortex-M4 cycle count")
    return figures


def _hil_rounds(ref: Reference, built: _Built, rounds: int, seconds: float) -> dict[str, Any]:
    """`rounds` pairs of short 1 kHz runs, the bus floor (an echo node) and the c backend's inference
    node, in alternating order, so whatever the machine does meanwhile falls on both alike. Untimed bus:
    the figure is the emulator's own cost over the floor."""
    cfg = HilConfig(backend="c", rate_hz=1000.0, duration_s=seconds, figures=False, progress=False, clock="untimed")
    trace = _trace(ref).resampled(cfg.rate_hz).take(cfg.n_samples)
    raw = default_scaling().to_raw(trace.x)
    backend = built.backend("c_int8", ref)
    p99: dict[str, list[float]] = {"floor": [], "node": []}
    misses = 0
    for i in range(rounds):
        for kind in (("floor", "node") if i % 2 == 0 else ("node", "floor")):
            if kind == "floor":
                check = run_floor(cfg, raw)
            else:
                session = run_session(cfg, raw, backend, trace.body_mass_kg)
                check = match_commands(session.log, session.node.command)
                misses += check.deadline_misses()["total"]
            if check.latency_ns.size == 0:
                raise RuntimeError(f"the HIL {kind} run answered none of its {raw.shape[0]} samples")
            p99[kind].append(stats_us(check.latency_ns)["p99"])
    return {"rounds": rounds, "seconds_per_run": seconds, "p99_us": p99,
            "floor_p99_us": float(np.median(p99["floor"])), "node_p99_us": float(np.median(p99["node"])),
            "node_deadline_misses": misses}


def tcn_figures(work_dir: Path, extra_cflags: tuple[str, ...] = ()) -> dict[str, dict[str, Any]]:
    """The reference TCN (tcn_firmware.reference_tcn): its golden and Cortex-M4 outputs over the image's
    streamed samples (exact), and one steady-state sample's instructions and cycles (counts)."""
    qtcn = reference_tcn()
    work_dir.mkdir(parents=True, exist_ok=True)
    header = work_dir / "fcnn_tcn_model.h"
    header.write_text(emit_tcn_header(qtcn, {"generator": "toolchain bench"}))
    elf = build_tcn_m4_image(header, work_dir / "m4", extra_cflags)
    stream = GoldenStream(qtcn)
    golden = [stream.step(r) for r in m4_input()]
    cost = tcn_m4_cost(elf)
    return {
        "tcn.golden": _figure("exact", golden, "int8 TCN golden stream outputs on the M4 image's samples"),
        "tcn.m4": _figure("exact", run_tcn_m4_image(elf).q.astype(int).tolist(),
                          "int8 TCN Cortex-M4 image outputs, streamed one sample at a time"),
        "tcn.instructions": _figure("count", cost["zero_wait"]["instructions"],
                                    "instructions of one streamed TCN sample on the Cortex-M4 (traced)", COUNT_MARGIN),
        "tcn.cycles": _figure("count", cost["zero_wait"]["cycles"],
                              "Cortex-M4 cycles of one streamed TCN sample, zero_wait (TRM timings)", COUNT_MARGIN),
        "tcn.cycles_flash_5ws": _figure("count", cost["flash_5ws"]["cycles"],
                                        "Cortex-M4 cycles of one streamed TCN sample, flash_5ws (TRM timings)",
                                        COUNT_MARGIN),
    }


def measure(reference_dir: Path, work_dir: Path, *, extra_cflags: tuple[str, ...] = (),
            qmodel_hook: Callable | None = None, hil_seconds: float = 0.6, hil_rounds: int = 7,
            host_rounds: int = 60, skip_timing: bool = False,
            progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Every figure of the baseline, measured now. `extra_cflags`/`qmodel_hook` build altered variants;
    `skip_timing` leaves out what runs on the host (the backends' cost, HIL, the node's count)."""
    if hil_rounds < 1 or hil_seconds <= 0:
        raise ToolchainError(f"HIL: {hil_rounds} rounds of {hil_seconds} s; needs >= 1 round of > 0 s")
    work_dir = Path(work_dir)
    ref = load_reference(reference_dir)
    progress(f"reference {ref.digest}: folding and quantizing")
    folded, qmodel = reference_models(ref, qmodel_hook)
    figures: dict[str, dict[str, Any]] = {}
    golden = golden_forward(qmodel, ref.vectors_raw)
    figures["int8.golden"] = _figure("exact", golden.astype(int).tolist(),
                                     "golden-model int8 outputs on the committed test vectors")

    header = work_dir / "fcnn_model.h"
    header.write_text(emit_header(qmodel, folded.physical_layers(),
                                  {"generator": "toolchain bench", "reference": ref.digest}))
    progress("building the host library and reading its int8 outputs")
    lib_path = firmware.build_host_library(header, work_dir / "host", extra_cflags=extra_cflags)
    host = firmware.FirmwareLibrary(lib_path).infer_s8(ref.vectors_raw)
    figures["int8.host_c"] = _figure("exact", np.asarray(host).astype(int).tolist(),
                                     "host C library int8 outputs on the committed test vectors")

    progress("Cortex-M4 image under QEMU -icount shift=0: outputs, instructions, flash, RAM")
    elf = firmware.build_m4_image(header, work_dir / "m4", vectors_raw=ref.vectors_raw, extra_cflags=extra_cflags)
    m4 = firmware.run_m4_image(elf).q
    figures["int8.m4"] = _figure("exact", np.asarray(m4).astype(int).tolist(),
                                 "Cortex-M4 image int8 outputs on the committed test vectors")
    cost = firmware_cost.measure(header, work_dir / "cost", extra_cflags=extra_cflags)
    for path, n in sorted(cost["instructions_per_inference"].items()):
        figures[f"firmware.instructions.{path}"] = _figure(
            "count", n, f"instructions per inference, {path} path (QEMU -icount shift=0)", COUNT_MARGIN)
    for path, models in sorted(cost["cycles_per_inference"].items()):
        for model, n in sorted(models.items()):
            name = "cycles" if model == "zero_wait" else f"cycles_{model}"
            figures[f"firmware.{name}.{path}"] = _figure(
                "count", n, f"Cortex-M4 cycles per inference, {path} path, {model} (executed instructions, TRM "
                            "timings)", COUNT_MARGIN)
    for group in ("flash_bytes", "ram_bytes"):
        for part, n in sorted(cost[group].items()):
            figures[f"firmware.{group}.{part}"] = _figure("count", int(n), f"{group.replace('_', ' ')}: {part}",
                                                          COUNT_MARGIN)
    progress("the int8 TCN on the Cortex-M4: outputs over its streamed samples, one sample's cost")
    figures.update(tcn_figures(work_dir / "tcn", extra_cflags))
    info: dict[str, Any] = {"reference": ref.digest, "machine": platform.machine(),
                            "python": platform.python_version(), "firmware_cost": cost}
    built = _Built(folded, qmodel, lib_path)
    progress("virtual-clock HIL at 1 kHz, classic and FD frames: every sample's latency")
    figures.update(bus_figures(ref, built, cost["cycles_per_inference"]["int8"]["zero_wait"]))
    if not skip_timing:
        progress("host per-sample cost of each backend vs the numpy kernel (same run)")
        ratios, ns = _host_costs(ref, built, host_rounds)
        for label, r in ratios.items():
            figures[f"host.cost_ratio.{label}"] = _figure(
                "ratio", round(r, 4), f"per-sample cost of the {label} backend / numpy kernel", HOST_RATIO_MARGIN)
        progress(f"HIL at 1 kHz: {hil_rounds} x ({hil_seconds:g} s bus floor + {hil_seconds:g} s c backend)")
        hil = _hil_rounds(ref, built, hil_rounds, hil_seconds)
        figures["hil.p99_over_floor.c"] = _figure(
            "ratio", round(hil["node_p99_us"] / hil["floor_p99_us"], 3),
            "HIL sensor-to-command p99 at 1 kHz, c backend / the bus floor's p99 (echo node), "
            "medians of interleaved runs", HIL_RATIO_MARGIN)
        hil["node_p99_over_numpy_kernel"] = round(hil["node_p99_us"] * 1e3 / ns["numpy_reference_ns"], 3)
        info.update(host_ns_per_call=ns, hil=hil)
        progress(f"inference node's frame path under callgrind: {BRIDGE_SAMPLES} samples, classic and FD")
        figures.update(bridge_figures(ref, lib_path, qmodel, work_dir / "bridge"))
    return {"figures": figures, "info": info}
