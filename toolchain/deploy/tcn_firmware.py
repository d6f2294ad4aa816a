"""The int8 TCN on the emulated Cortex-M4: build the image, run it, and cost one streamed sample.

`build_tcn_m4_image(header, out_dir)` compiles firmware_model/tcn (the streaming step and
m4_tcn_main.c) with the FCNN's int8 kernels and the Cortex-M4 start-up code, with the firmware's
flags and warnings, against a generated `fcnn_tcn_model.h`. `run_tcn_m4_image(elf)` runs it under
QEMU and returns the int8 output of each of its samples and the stack one step uses (painted), and
`m4_input()` the raw samples it streams (the image's LCG), so a test can compare it with
`tcn_int8.GoldenStream`. `tcn_m4_cost(elf)` traces
one steady-state sample (`tcn_timed_step`, past the window) and costs it in instructions and, with
`m4_timing`, in cycles at zero wait states and with the weights in flash at 5 wait states.
`reference_tcn()` is the seeded model the cost benchmark and the regression baseline measure.
`build_tcn_host_library(qtcn, out_dir)` builds the same streaming step for this machine (a shared
library with `fcnn_tcn_reset` / `fcnn_tcn_step`), for the HIL node's TCN backend.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from firmware_model import ROOT as FIRMWARE_ROOT
from toolchain.deploy import firmware
from toolchain.deploy.m4_timing import FLASH_168MHZ, ZERO_WAIT, disassemble, estimate
from toolchain.deploy.m4_trace import trace_call
from toolchain.deploy.tcn_header import emit_tcn_header
from toolchain.deploy.tcn_int8 import QuantizedTCN, fold_tcn, quantize_tcn
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS, default_scaling
from toolchain.training.model import Standardizer
from toolchain.training.tcn import TCNConfig, history_index
from toolchain.training.tcn_batched import TrainedTCN, init_tcn

M4_SAMPLES = 200  # m4_tcn_main.c FCNN_TCN_M4_SAMPLES
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-mcpu=cortex-m4", "-mthumb",
          "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-ffunction-sections", "-fdata-sections")
SOURCES = ("tcn/fcnn_tcn.c", "tcn/m4_tcn_main.c", "src/fcnn_dense_s8.c", "src/fcnn_quantize_input.c",
           "targets/cortex-m4/startup.c", "targets/cortex-m4/semihost.c")


def reference_tcn(seed: int = 11) -> QuantizedTCN:
    """The cost reference: the default TCN shape with seeded weights (the cost does not depend on their
    values), standardized and quantized on seeded smooth raw sequences (sums of sines, as sensors move)."""
    config = TCNConfig()
    model = init_tcn(seed, config, torch.float64).eval()
    scaling = default_scaling()
    trained = TrainedTCN(model, Standardizer.fit(scaling.to_physical(_smooth_raw(4000, 1))), {}, 1, 0.0, False, 0)
    table = pd.DataFrame({"subject": "s", "trial": "t", "side": "l", "time": np.arange(4000) / 200.0})
    windows = _smooth_raw(4000, 2)[history_index(table, config.window)]
    return quantize_tcn(fold_tcn(trained), scaling.to_physical(windows))


def _smooth_raw(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 200.0
    x = sum(rng.uniform(300, 2500, N_INPUTS) * np.sin(2 * np.pi * rng.uniform(0.5, 3.0, N_INPUTS) * t
                                                       + rng.uniform(0, 6.3, N_INPUTS)) for _ in range(3))
    return np.round(x).astype(np.int16)


def build_tcn_m4_image(header: Path, out_dir: Path, extra_cflags: Sequence[str] = ()) -> Path:
    """`out_dir/fcnn_tcn_m4.elf` for the model in `header` (a fcnn_tcn_model.h); `extra_cflags` as the
    FCNN's builds take them (e.g. -DFCNN_NO_FAST_PATH, which the int8 dense kernel honours)."""
    cc = shutil.which(firmware.ARM_CC)
    if cc is None:
        raise ToolchainError(f"{firmware.ARM_CC} not found: install gcc-arm-none-eabi and libnewlib-arm-none-eabi")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    elf = out_dir / "fcnn_tcn_m4.elf"
    includes = [f"-I{FIRMWARE_ROOT / d}" for d in ("include", "src", "tcn", "targets/cortex-m4")]
    cmd = [cc, *CFLAGS, *extra_cflags, *includes, f"-I{Path(header).parent}",
           *(str(FIRMWARE_ROOT / s) for s in SOURCES),
           "-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections",
           f"-Wl,-T,{FIRMWARE_ROOT / 'targets/cortex-m4/mps2_an386.ld'}", "-o", str(elf)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise ToolchainError(f"building the Cortex-M4 TCN image against {header} failed:\n{done.stderr[-2000:]}")
    return elf


HOST_SOURCES = ("tcn/fcnn_tcn.c", "src/fcnn_quantize_input.c", "src/fcnn_dense_s8.c")


def build_tcn_host_library(qtcn: QuantizedTCN, out_dir: Path, provenance: Mapping[str, Any] | None = None) -> Path:
    """`out_dir/libfcnn_tcn.so`: the C streaming step of `qtcn` for this machine (its header written
    beside it as fcnn_tcn_model.h, with `provenance` in it), with the firmware's warnings as errors."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise ToolchainError("no C compiler (gcc or cc) on PATH: install one to build the TCN's host library")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fcnn_tcn_model.h").write_text(emit_tcn_header(qtcn, provenance or {"source": "build_tcn_host_library"}))
    lib = out_dir / "libfcnn_tcn.so"
    includes = [f"-I{FIRMWARE_ROOT / d}" for d in ("include", "src", "tcn")]
    cmd = [cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-fPIC", "-shared", *includes,
           f"-I{out_dir}", *(str(FIRMWARE_ROOT / s) for s in HOST_SOURCES), "-o", str(lib)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise ToolchainError(f"building the TCN host library in {out_dir} failed:\n{done.stderr[-2000:]}")
    return lib


def m4_input() -> np.ndarray:
    """The raw int16 samples [M4_SAMPLES, 14] the image streams (its LCG)."""
    state, out = 12345, np.empty((M4_SAMPLES, N_INPUTS), dtype=np.int16)
    for n in range(M4_SAMPLES):
        for c in range(N_INPUTS):
            state = (state * 1664525 + 1013904223) & 0xFFFFFFFF
            out[n, c] = (state >> 16) % 6001 - 3000
    return out


@dataclass(frozen=True)
class TcnM4Run:
    q: np.ndarray     # int8 [M4_SAMPLES]: the output of each streamed sample
    stack_bytes: int  # the stack one more step used (painted-stack high-water mark)


def run_tcn_m4_image(elf: Path, timeout_s: float = 120) -> TcnM4Run:
    """What the emulated Cortex-M4 printed: the int8 output of each streamed sample, one step's stack."""
    done = subprocess.run([firmware.QEMU, *firmware.QEMU_ARGS, "-kernel", str(elf)], capture_output=True,
                          text=True, timeout=timeout_s)
    out = done.stdout + done.stderr  # QEMU sends semihosting console output to stderr
    line = next((s.strip() for s in out.splitlines() if s.startswith("tcn:")), None)
    if done.returncode != 0 or line is None or len(line) != 4 + 2 * M4_SAMPLES:
        raise ToolchainError(f"{elf}: the Cortex-M4 TCN image did not print its outputs (exit {done.returncode}): "
                             f"{out[-500:]}")
    stack = next((s.strip()[6:] for s in out.splitlines() if s.startswith("stack:")), "")
    if not stack.isdigit():
        raise ToolchainError(f"{elf}: the Cortex-M4 TCN image did not print its stack use: {out[-300:]}")
    return TcnM4Run(np.frombuffer(bytes.fromhex(line[4:]), dtype=np.int8).copy(), int(stack))


def tcn_m4_cost(elf: Path, cpu_hz: float = 168e6) -> dict[str, dict[str, float]]:
    """Instructions and cycles (zero wait states, weights in flash at 5 wait states) of one sample."""
    trace = trace_call(elf, "tcn_timed_step")
    code = disassemble(elf)
    out: dict[str, dict[str, float]] = {}
    for key, memory in (("zero_wait", ZERO_WAIT), ("flash_5ws", FLASH_168MHZ)):
        est = estimate(trace, code, memory)
        out[key] = {"instructions": len(trace), "cycles": est.cycles, "us": round(est.cycles / cpu_hz * 1e6, 2)}
    return out
