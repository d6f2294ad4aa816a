"""The int8 TCN in C (firmware_model/tcn/fcnn_tcn.c on the generated fcnn_tcn_model.h), built for the
host with the firmware's warnings and for the Cortex-M4: streamed one sample at a time over whole
trials, it equals the numpy streaming golden model and the windowed one bit for bit; one sample's
Cortex-M4 cost, traced."""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pandas as pd
import pytest
import torch

from toolchain.deploy import firmware
from toolchain.deploy.tcn_firmware import (
    build_tcn_host_library,
    build_tcn_m4_image,
    m4_input,
    run_tcn_m4_image,
    tcn_m4_cost,
)
from toolchain.deploy.tcn_header import emit_tcn_header
from toolchain.deploy.tcn_int8 import GoldenStream, fold_tcn, golden_windows, quantize_tcn
from toolchain.interface import N_INPUTS, default_scaling
from toolchain.training.model import Standardizer
from toolchain.training.tcn import TCNConfig, history_index
from toolchain.training.tcn_batched import TrainedTCN, init_tcn


def raw_trial(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 200.0
    x = sum(rng.uniform(300, 2500, N_INPUTS) * np.sin(2 * np.pi * rng.uniform(0.5, 3.0, N_INPUTS) * t
                                                       + rng.uniform(0, 6.3, N_INPUTS)) for _ in range(3))
    return np.clip(np.round(x + rng.normal(0, 30, x.shape)), -32768, 32767).astype(np.int16)


def windows_of(raw: np.ndarray, window: int) -> np.ndarray:
    table = pd.DataFrame({"subject": "AB01", "trial": "t", "side": "l", "time": np.arange(len(raw)) / 200.0})
    return raw[history_index(table, window)]


@pytest.fixture(scope="module", params=[TCNConfig(), TCNConfig(channels=6, kernel=3, dilations=(1, 3, 9))],
                ids=["default", "kernel3"])
def built(request, tmp_path_factory):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler: .ci/run installs gcc")
    config = request.param
    model = init_tcn(11, config, torch.float64).eval()
    with torch.no_grad():
        for conv in model.conv_layers():
            conv.bias.add_(0.2)  # fewer dead ReLUs than at initialisation, so every layer carries signal
    physical = default_scaling().to_physical(raw_trial(3000, 1))
    trained = TrainedTCN(model, Standardizer.fit(physical), {}, 1, 0.0, False, 0)
    calib = default_scaling().to_physical(windows_of(raw_trial(3000, 2), config.window))
    qtcn = quantize_tcn(fold_tcn(trained), calib)
    folder = tmp_path_factory.mktemp("tcn-host")
    lib = build_tcn_host_library(qtcn, folder, {"source": "tests/firmware/test_tcn_host.py"})
    c = ctypes.CDLL(str(lib))
    c.fcnn_tcn_step.restype = ctypes.c_int8
    c.fcnn_tcn_step.argtypes = [ctypes.POINTER(ctypes.c_int16)]
    return qtcn, c, folder


def test_the_c_stream_equals_the_golden_models_over_whole_trials(built):
    """12,500 samples in five trials, a reset before each: every output of the C step equals the numpy
    stream's and the windowed model's on that sample's (start-padded) window."""
    qtcn, c, _ = built
    for seed in range(10, 15):
        raw = raw_trial(2500, seed)
        golden = GoldenStream(qtcn)
        c.fcnn_tcn_reset()
        got = np.array([c.fcnn_tcn_step(r.ctypes.data_as(ctypes.POINTER(ctypes.c_int16))) for r in raw],
                       dtype=np.int8)
        want = np.array([golden.step(r) for r in raw], dtype=np.int8)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got, golden_windows(qtcn, windows_of(raw, qtcn.window)))
        assert len(np.unique(got)) > 20  # the outputs move: the comparison is not of constants


def test_the_header_is_deterministic_and_states_the_shape(built):
    qtcn, _, folder = built
    text = (folder / "fcnn_tcn_model.h").read_text()
    assert text == emit_tcn_header(qtcn, {"source": "tests/firmware/test_tcn_host.py"})
    assert f"#define FCNN_TCN_WINDOW {qtcn.window}" in text
    assert f"fcnn_tcn_dilations[FCNN_TCN_N_CONVS] = {{{', '.join(map(str, qtcn.dilations))}}}" in text


@pytest.fixture(scope="module")
def m4_image(built):
    if not (firmware.arm_toolchain_available() and firmware.qemu_available()):
        pytest.skip("arm-none-eabi-gcc / qemu-system-arm not installed (CI installs them: .ci/run)")
    qtcn, _, folder = built
    return qtcn, build_tcn_m4_image(folder / "fcnn_tcn_model.h", folder / "m4")


def test_the_cortex_m4_stream_equals_the_golden_model(m4_image):
    qtcn, elf = m4_image
    golden = GoldenStream(qtcn)
    want = np.array([golden.step(r) for r in m4_input()], dtype=np.int8)
    run = run_tcn_m4_image(elf)
    np.testing.assert_array_equal(run.q, want)
    assert 0 < run.stack_bytes < 1024  # the step's frames and its x, y, taps arrays


def test_one_sample_on_the_cortex_m4_costs_what_it_costs_twice(m4_image):
    """One steady-state sample, traced: deterministic to the instruction and the cycle, and the cycles are
    at least the instructions (and more with the weights behind flash wait states)."""
    _, elf = m4_image
    cost, again = tcn_m4_cost(elf), tcn_m4_cost(elf)
    assert cost == again
    assert 1000 < cost["zero_wait"]["instructions"] <= cost["zero_wait"]["cycles"] < cost["flash_5ws"]["cycles"]
