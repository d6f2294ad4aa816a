"""Cortex-M4 cost of the int8 TCN per new sample: instructions, cycles, flash and RAM.

    python benchmarks/tcn_cost.py [--out benchmarks/results/tcn_cost.json]

For the default TCN shape (training/tcn.py TCNConfig: window 64, 16 channels, kernel 2, dilations
1..32) with weights from a seeded initialisation (the cost does not depend on their values), quantized
on seeded calibration windows: the Cortex-M4 image of firmware_model/tcn, one steady-state sample
traced under QEMU and costed with the TRM timings (m4_timing) at zero wait states and with the weights
in flash at 5 wait states; the model's flash (its arrays and the TCN and int8 kernel code, from nm), its
static RAM (the rings of past inputs) and the stack one step uses (painted); whether the image's outputs
equal the golden stream.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from toolchain.deploy.tcn_firmware import build_tcn_m4_image, m4_input, reference_tcn, run_tcn_m4_image, tcn_m4_cost
from toolchain.deploy.tcn_header import emit_tcn_header
from toolchain.deploy.tcn_int8 import GoldenStream
from toolchain.training.tcn import TCNConfig

RESULTS = Path(__file__).resolve().parent / "results" / "tcn_cost.json"
MODEL_SYMBOLS = ("fcnn_l", "fcnn_in_", "fcnn_input_quant", "fcnn_layers_s8", "fcnn_tcn_", "fcnn_dense_s8",
                 "fcnn_quantize_input_s8")
STATE_SYMBOLS = ("history", "newest", "started")  # fcnn_tcn.c's static state


def model_bytes(elf: Path) -> tuple[int, int]:
    """(flash, static RAM) bytes of the model's symbols: its arrays, the TCN step and the int8 kernels it
    calls (code and constants), and the TCN's state (the rings of past inputs, their positions)."""
    out = subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], capture_output=True, text=True, check=True).stdout
    flash = ram = 0
    for size, kind, name in (line.split()[1:] for line in out.splitlines() if len(line.split()) == 4):
        if kind in "tTrR" and name.startswith(MODEL_SYMBOLS):
            flash += int(size, 16)
        elif kind in "bBdD" and name in STATE_SYMBOLS:
            ram += int(size, 16)
    return flash, ram


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    config = TCNConfig()
    qtcn = reference_tcn()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "fcnn_tcn_model.h").write_text(emit_tcn_header(qtcn, {"source": "benchmarks/tcn_cost.py"}))
        print("[tcn_cost] building and tracing the Cortex-M4 image", file=sys.stderr)
        elf = build_tcn_m4_image(folder / "fcnn_tcn_model.h", folder / "m4")
        cost = tcn_m4_cost(elf)
        golden = GoldenStream(qtcn)
        run = run_tcn_m4_image(elf)
        bit_exact = bool((run.q == np.array([golden.step(r) for r in m4_input()])).all())
        flash, ram = model_bytes(elf)
    result = {
        "model": f"TCNConfig() (window {config.window}, {config.channels} channels, kernel {config.kernel}, "
                 f"dilations {list(config.dilations)}), init seed 11",
        "macs_per_sample": int(sum(layer.in_dim * layer.out_dim for layer in qtcn.qmodel.layers)),
        "per_sample": cost,
        "flash_bytes": flash,
        "ram_bytes_static": ram,
        "ram_bytes_stack": run.stack_bytes,
        "ram_bytes": ram + run.stack_bytes,
        "bit_exact_200_samples": bit_exact,
        "goals": {"instructions_per_sample": 60000, "flash_bytes": 64 * 1024, "ram_bytes": 8 * 1024},
        "command": "python benchmarks/tcn_cost.py",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
