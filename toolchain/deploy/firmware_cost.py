"""Firmware cost on the Cortex-M4: a generated header in, instructions, cycles, flash and RAM of the model out.

`measure(header, work_dir, *, extra_cflags=())` builds the Cortex-M4 test image (firmware.py), runs it
under QEMU with `-icount shift=0` (one instruction per virtual nanosecond, SysTick at 25 MHz: 40
instructions a tick, so the counts are deterministic) and returns

    {"instructions_per_inference": {"int8": n, "float": n},
     "flash_bytes": {"int8": n, "float": n, "total": n, "image_text": n},
     "ram_bytes": {"int8": n, "float": n, "static": n, "stack_int8": n, "stack_float": n},
     "cycles_per_inference": {"int8": {"zero_wait": n, "flash_5ws": n}, "float": {...}},
     "cycles": {"int8": {...}, "float": {...}},   # per memory model: us, cycles per MAC, top 10, by function
     "goals": {...}, "meets_goals": {...}, "model_hash": ..., "extra_cflags": [...],
     "int8_layout": "dsp" | "plain"}

Cycles: one inference of each path single-stepped under QEMU (m4_trace) and costed with the Cortex-M4
TRM's instruction timings (m4_timing), at zero wait states and with the weights in flash behind 5 wait
states (an STM32F4 at 168 MHz).

Instructions: (ticks of COST_RUNS inferences - ticks of the same loop without inference) * 40 / runs.
Flash: the model's sections in the linker map (`-ffunction-sections -fdata-sections`, so one input
section per function and array): int8 = int8 weights, tables and code plus the shared entry points,
float likewise; `image_text` is `arm-none-eabi-size`'s text of the whole test image. RAM: static data
of the path's model arrays (.data/.bss: none, unless built with -DFCNN_WEIGHTS_IN_RAM, which moves the
header's arrays to RAM; their initial values still count as flash) plus the stack high-water mark of one
inference, measured by painting the stack.
`int8_layout` says whether the header laid the int8 layers out for the DSP kernel (dsp_layout.dsp_layers) or
plainly (a model outside that kernel's bounds, or a -DFCNN_NO_FAST_PATH build).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

from toolchain.deploy import firmware
from toolchain.deploy.m4_timing import FLASH_168MHZ, ZERO_WAIT, disassemble, estimate
from toolchain.deploy.m4_trace import function_spans, trace_call
from toolchain.errors import ToolchainError

GOALS = {"int8_instructions": 7000, "float_instructions": 13000, "flash_bytes": 10 * 1024, "ram_bytes": 512,
         "int8_cycles": 8500}
CPU_HZ = 168e6  # the default clock of the cycle figures' us (an STM32F4's maximum; [deploy] cpu_hz)
MEMORY_MODELS = {"zero_wait": ZERO_WAIT, "flash_5ws": FLASH_168MHZ}
ENTRY_POINTS = {"int8": "fcnn_infer_s8", "float": "fcnn_infer_f32"}
# One input section per line pair: " .text.fcnn_dense_s8\n  0x00000120  0x1a4 file.o" (or on one line).
_SECTION = re.compile(r"^ \.(text|rodata|data|bss)\.(\w+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)", re.M)
_SHARED = {"fcnn_model", "fcnn_model_info", "fcnn_model_hash", "fcnn_n_inputs", "fcnn_output_zp",
           "fcnn_output_scale", "fcnn_moment", "fcnn_moment_counts"}
_FLOAT = {"fcnn_dbc_scale", "fcnn_dbc_offset"}


def _path_of(name: str) -> str | None:
    if not name.startswith("fcnn_") or name == "fcnn_vectors":
        return None  # the test image: startup, semihosting, printing, test vectors
    if name in _SHARED:
        return "shared"
    return "float" if ("f32" in name or name in _FLOAT) else "int8"


def model_sections(map_text: str) -> dict[str, dict[str, int]]:
    """Bytes of the model's input sections in a GNU ld map, by path ("int8", "float", "shared") and kind."""
    linked = map_text.split("Linker script and memory map", 1)[-1]  # skip the discarded sections
    sizes: dict[str, dict[str, int]] = {p: {"flash": 0, "ram": 0} for p in ("int8", "float", "shared")}
    for kind, name, _addr, size in _SECTION.findall(linked):
        path = _path_of(name)
        if path is not None:
            n = int(size, 16)
            sizes[path]["flash"] += n if kind != "bss" else 0  # .data: its initial values stay in flash
            sizes[path]["ram"] += n if kind in ("data", "bss") else 0
    return sizes


def image_text_bytes(elf: Path) -> int:
    size_tool = shutil.which("arm-none-eabi-size")
    if size_tool is None:
        raise ToolchainError("arm-none-eabi-size not found: install gcc-arm-none-eabi")
    out = subprocess.run([size_tool, str(elf)], capture_output=True, text=True, check=True).stdout
    return int(out.splitlines()[1].split()[0])


def measure(header: Path, work_dir: Path, *, extra_cflags: Sequence[str] = (), cpu_hz: float = CPU_HZ) -> dict:
    """Instructions per inference, flash and RAM of the model in `header` on the emulated Cortex-M4."""
    work_dir = Path(work_dir)
    elf = firmware.build_m4_image(header, work_dir, extra_cflags=extra_cflags)
    run = firmware.run_m4_image(elf)
    sections = model_sections((work_dir / "fcnn_m4.map").read_text())
    shared = sections["shared"]
    flash = {p: sections[p]["flash"] + shared["flash"] for p in ("int8", "float")}
    flash["total"] = sum(s["flash"] for s in sections.values())
    flash["image_text"] = image_text_bytes(elf)
    static_ram = sum(s["ram"] for s in sections.values())
    ram = {"int8": sections["int8"]["ram"] + shared["ram"] + run.stack_bytes["int8"],
           "float": sections["float"]["ram"] + shared["ram"] + run.stack_bytes["float"],
           "static": static_ram, "stack_int8": run.stack_bytes["int8"], "stack_float": run.stack_bytes["float"]}
    instructions = {p: round(v, 1) for p, v in run.instructions_per_inference().items()}
    cycles = m4_cycles(elf, _macs(Path(header)), cpu_hz)
    per_inference = {p: {m: c[m]["cycles"] for m in MEMORY_MODELS} for p, c in cycles.items()}
    return {
        "instructions_per_inference": instructions,
        "cycles_per_inference": per_inference,
        "cycles": cycles,
        "flash_bytes": flash,
        "ram_bytes": ram,
        "goals": dict(GOALS),
        "meets_goals": {
            "int8_instructions": instructions["int8"] <= GOALS["int8_instructions"],
            "float_instructions": instructions["float"] <= GOALS["float_instructions"],
            "int8_flash": flash["int8"] <= GOALS["flash_bytes"],
            "int8_ram": ram["int8"] <= GOALS["ram_bytes"],
            "float_ram": ram["float"] <= GOALS["ram_bytes"],
            "int8_cycles": per_inference["int8"]["zero_wait"] <= GOALS["int8_cycles"],
        },
        "systick_ticks": dict(run.ticks),
        "inferences": run.runs,
        "model_hash": run.model_hash,
        "extra_cflags": list(extra_cflags),
        "int8_layout": "dsp" if _dsp_layout(Path(header), extra_cflags) else "plain",
    }


def _dsp_layout(header: Path, extra_cflags: Sequence[str]) -> bool:
    return "#define FCNN_DSP_LAYOUT 1" in header.read_text() and "-DFCNN_NO_FAST_PATH" not in extra_cflags


def m4_cycles(elf: Path, n_macs: int, cpu_hz: float = CPU_HZ) -> dict[str, dict]:
    """Per path: the traced instruction count and, per memory model, cycles, us at `cpu_hz`, cycles per MAC,
    data words read from flash, the ten mnemonics that cost the most and the cycles per function."""
    code = disassemble(elf)
    spans = function_spans(elf)
    out: dict[str, dict] = {}
    for path, function in ENTRY_POINTS.items():
        trace = trace_call(elf, function)
        out[path] = {"traced_instructions": len(trace)}
        for key, memory in MEMORY_MODELS.items():
            est = estimate(trace, code, memory)
            out[path][key] = {"cycles": est.cycles, "us": round(est.cycles / cpu_hz * 1e6, 2), "cpu_hz": cpu_hz,
                              "cycles_per_mac": round(est.cycles / n_macs, 3), "flash_words": est.flash_beats,
                              "memory": memory.name, "top10": est.to_dict()["top10"],
                              "by_function": est.by_function(spans)}
    return out


def _macs(header: Path) -> int:
    m = re.search(r"#define FCNN_N_MACS (\d+)", header.read_text())
    if m is None:
        raise ToolchainError(f"{header}: no FCNN_N_MACS (a header from toolchain.deploy.header has it)")
    return int(m.group(1))
