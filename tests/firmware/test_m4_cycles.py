"""Cortex-M4 cycles from the executed instruction stream: hand-counted kernels, the two real paths."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from firmware_model import ROOT as FIRMWARE_ROOT
from toolchain.deploy import firmware
from toolchain.deploy.m4_timing import FLASH_168MHZ, ZERO_WAIT, MemoryModel, disassemble, estimate
from toolchain.deploy.m4_trace import function_spans, trace_call


@pytest.fixture(scope="module")
def arm():
    if not (firmware.arm_toolchain_available() and firmware.qemu_available()):
        pytest.skip("arm-none-eabi-gcc / qemu-system-arm not installed (CI installs them: .ci/run)")


KERNELS = Path(__file__).resolve().parent / "m4_kernels"
TARGET = FIRMWARE_ROOT / "targets" / "cortex-m4"

# (function, instructions, cycles at zero wait states, data words read from flash), each counted by hand
# in the comments of kernels.S from the TRM's Table 3-1 and Table 7-1
HAND = [
    ("k_alu", 6, 8, 0),
    ("k_loads", 5, 8, 0),
    ("k_dependent", 3, 7, 0),
    ("k_loop", 10, 15, 0),
    ("k_multiple", 6, 19, 0),
    ("k_flash", 4, 8, 3),
]


@pytest.fixture(scope="module")
def kernels_elf(arm, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("m4-kernels") / "kernels.elf"
    cc = shutil.which("arm-none-eabi-gcc")
    assert cc is not None
    subprocess.run([cc, "-O1", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard",
                    f"-I{TARGET}", str(KERNELS / "kernels.S"), str(KERNELS / "main.c"), str(TARGET / "startup.c"),
                    str(TARGET / "semihost.c"), "-nostartfiles", "--specs=nano.specs",
                    f"-Wl,-T,{TARGET / 'mps2_an386.ld'}", "-o", str(out)], check=True)
    return out


@pytest.mark.parametrize("function, instructions, cycles, flash_beats", HAND, ids=[h[0] for h in HAND])
def test_hand_counted_kernels(kernels_elf, function, instructions, cycles, flash_beats):
    code = disassemble(kernels_elf)
    trace = trace_call(kernels_elf, function)
    assert len(trace) == instructions
    zero = estimate(trace, code, ZERO_WAIT)
    assert (zero.cycles, zero.flash_beats) == (cycles, flash_beats)
    slow = estimate(trace, code, MemoryModel("3 wait states", 3))
    assert slow.cycles == cycles + 3 * flash_beats


@pytest.fixture(scope="module")
def real_paths(arm, model, tmp_path_factory):
    """The test model's image: one traced inference of each path and the timed runs."""
    elf = firmware.build_m4_image(model.header, tmp_path_factory.mktemp("m4-cycles"))
    code = disassemble(elf)
    traces = {path: trace_call(elf, fn) for path, fn in (("int8", "fcnn_infer_s8"), ("float", "fcnn_infer_f32"))}
    return elf, code, traces, firmware.run_m4_image(elf)


def test_the_trace_is_one_timed_inference(real_paths):
    """Instructions traced from entry to return equal the SysTick-derived count per inference, up to the
    call's own cost in the timing loop (BL, argument set-up, storing the result: under 8 instructions) and
    the SysTick count's resolution (two counts of whole 40-instruction ticks over the runs)."""
    _, _, traces, run = real_paths
    systick, resolution = run.instructions_per_inference(), 2 * firmware.INSTRUCTIONS_PER_TICK / run.runs
    for path, trace in traces.items():
        assert -resolution <= systick[path] - len(trace) < 8, (path, systick[path], len(trace))


def test_real_paths_cost_cycles_reproducibly_and_flash_costs_more(real_paths):
    elf, code, traces, _ = real_paths
    again = trace_call(elf, "fcnn_infer_s8")
    assert again.pcs == traces["int8"].pcs
    for path, trace in traces.items():
        zero, flash = estimate(trace, code, ZERO_WAIT), estimate(trace, code, FLASH_168MHZ)
        assert estimate(again if path == "int8" else trace, code, ZERO_WAIT).cycles == zero.cycles
        assert len(trace) < zero.cycles < 4 * len(trace)
        assert flash.cycles == zero.cycles + FLASH_168MHZ.flash_wait_states * zero.flash_beats > zero.cycles
        assert sum(c for _, c, _ in zero.top(1000)) == zero.cycles
    int8 = estimate(traces["int8"], code, ZERO_WAIT)
    assert int8.top(1)[0][0] == "smlad"  # the MACs dominate the int8 path


def test_the_slow_build_costs_more_cycles(arm, model, real_paths, tmp_path):
    _, code, traces, _ = real_paths
    slow_elf = firmware.build_m4_image(model.header, tmp_path, extra_cflags=["-DFCNN_NO_FAST_PATH"])
    slow_code = disassemble(slow_elf)
    for path, fn in (("int8", "fcnn_infer_s8"), ("float", "fcnn_infer_f32")):
        slow = estimate(trace_call(slow_elf, fn), slow_code, ZERO_WAIT)
        assert slow.cycles > estimate(traces[path], code, ZERO_WAIT).cycles


def test_weights_in_ram_take_the_flash_wait_states_away_and_keep_the_bits(arm, model, real_paths, tmp_path):
    from toolchain.deploy import firmware_cost

    default = firmware_cost.measure(model.header, tmp_path / "flash")
    in_ram = firmware_cost.measure(model.header, tmp_path / "ram", extra_cflags=["-DFCNN_WEIGHTS_IN_RAM"])
    elf, _, _, _ = real_paths
    vectors = firmware.run_m4_image(elf).q
    ram_elf = firmware.build_m4_image(model.header, tmp_path / "ram-image", extra_cflags=["-DFCNN_WEIGHTS_IN_RAM"])
    assert (firmware.run_m4_image(ram_elf).q == vectors).all()
    for path in ("int8", "float"):
        cyc, base = in_ram["cycles_per_inference"][path], default["cycles_per_inference"][path]
        assert cyc["zero_wait"] == base["zero_wait"]       # the same instructions
        assert base["flash_5ws"] > 1.5 * cyc["flash_5ws"]  # the weights no longer come from flash
        assert cyc["flash_5ws"] < 1.05 * cyc["zero_wait"]  # only code constants do
    assert in_ram["flash_bytes"]["int8"] == default["flash_bytes"]["int8"]  # initial values stay in flash
    assert in_ram["ram_bytes"]["int8"] > default["ram_bytes"]["int8"] + 5750  # the int8 weights are in RAM


def test_cycles_by_function_add_up_to_the_call(real_paths):
    elf, code, traces, _ = real_paths
    est = estimate(traces["int8"], code, ZERO_WAIT)
    by_function = est.by_function(function_spans(elf))
    assert sum(by_function.values()) == est.cycles
    assert not [name for name in by_function if name.startswith("0x")], by_function  # every address in a function
    assert "fcnn_infer_s8" in by_function and next(iter(by_function)).startswith("fcnn_dense_s8")
