"""The TCN in the int8 scheme: folding to dense layers over k positions, quantization error, and the
streaming golden model (ring buffers, one step per sample) equal bit for bit to the windowed one."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from toolchain.deploy.onnx_float import save
from toolchain.deploy.onnx_qdq import OUTPUT_Q_NAME
from toolchain.deploy.tcn_int8 import GoldenStream, fold_tcn, golden_windows, quantize_tcn
from toolchain.deploy.tcn_onnx import WINDOW_NAME, export_tcn_float, export_tcn_qdq
from toolchain.deploy.verification import QDQ_MAX_STEPS, QDQ_MIN_EQUAL
from toolchain.deploy.verify import IntCompare, onnx_predict
from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS, default_scaling
from toolchain.training.batched import ModelJob
from toolchain.training.model import Standardizer
from toolchain.training.tcn import TCNConfig, history_index
from toolchain.training.tcn_batched import TrainedTCN, init_tcn, train_tcn_models
from toolchain.training.trainer import TrainConfig

CONFIG = TCNConfig(channels=8, kernel=2, dilations=(1, 2, 4, 8))  # window 16


def raw_sequence(n: int, seed: int) -> np.ndarray:
    """Smooth raw int16 counts [n, 14]: sums of slow sines, as sensors move."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 200.0
    freq, phase, amp = rng.uniform(0.5, 3.0, (3, N_INPUTS)), rng.uniform(0, 6.3, (3, N_INPUTS)), \
        rng.uniform(300, 2500, (3, N_INPUTS))
    x = sum(amp[j] * np.sin(2 * np.pi * freq[j] * t + phase[j]) for j in range(3))
    return np.round(x + rng.normal(0, 20, x.shape)).astype(np.int16)


def windows_index(n: int, window: int) -> np.ndarray:
    table = pd.DataFrame({"subject": "AB01", "trial": "walk_1", "side": "l", "time": np.arange(n) / 200.0})
    return history_index(table, window)


def windows_of(raw: np.ndarray, window: int) -> np.ndarray:
    return raw[windows_index(len(raw), window)]


@pytest.fixture(scope="module")
def trained() -> TrainedTCN:
    """A TCN trained for a few epochs on a causal target of its inputs (a lagged, smoothed mix), so its
    output moves as a trained model's does."""
    raw = raw_sequence(4000, 0)
    physical = default_scaling().to_physical(raw)
    z = (physical - physical.mean(axis=0)) / physical.std(axis=0)
    y = np.tanh(np.convolve(z[:, 0] - z[:, 3], np.ones(6) / 6)[:len(z)]) + 0.5 * np.roll(z[:, 5], 4)
    jobs = [ModelJob(np.arange(0, 3000), np.arange(3000, 4000), seed=7)]
    hist = windows_index(len(raw), CONFIG.window)
    return train_tcn_models(physical, y, hist, jobs, TrainConfig(epochs=6, patience=6), CONFIG)[0]


@pytest.fixture(scope="module")
def quantized(trained):
    calib = default_scaling().to_physical(windows_of(raw_sequence(3000, 1), CONFIG.window))
    return quantize_tcn(fold_tcn(trained), calib)


def test_the_folded_dense_layers_compute_the_tcn(trained):
    physical = default_scaling().to_physical(windows_of(raw_sequence(500, 2), CONFIG.window))
    np.testing.assert_allclose(fold_tcn(trained).predict(physical), trained.predict(physical), rtol=1e-4, atol=1e-5)


def test_int8_outputs_follow_the_float_tcn(trained, quantized):
    physical = default_scaling().to_physical(raw := windows_of(raw_sequence(3000, 3), CONFIG.window))
    want = fold_tcn(trained).predict(physical)
    got = quantized.dequantize_output(golden_windows(quantized, raw))
    err = np.sqrt(np.mean((got - want) ** 2))
    assert err < 0.05 * want.std(), (err, want.std())  # unseen sequences, the calibration's distribution


def test_streaming_one_sample_at_a_time_equals_the_window_model(quantized):
    """Two trials through one stream (reset between): every output equals the windowed golden model on
    that sample's window, the first W - 1 included (the window padded with the trial's first sample)."""
    stream = GoldenStream(quantized)
    for seed in (4, 5):
        raw = raw_sequence(300, seed)
        stream.reset()
        got = np.array([stream.step(r) for r in raw], dtype=np.int8)
        np.testing.assert_array_equal(got, golden_windows(quantized, windows_of(raw, quantized.window)))


def test_one_sample_costs_one_dense_step_per_layer(quantized):
    macs = sum(layer.in_dim * layer.out_dim for layer in quantized.qmodel.layers)
    assert macs == 14 * 2 * 8 + 3 * (8 * 2 * 8) + 8  # k * C_in * C_out per convolution, the head's 8


def test_only_a_tree_shaped_tcn_is_deployed():
    model = init_tcn(0, TCNConfig(channels=4, kernel=3, dilations=(1, 2)), torch.float64)
    trained = TrainedTCN(model, Standardizer(np.zeros(N_INPUTS), np.ones(N_INPUTS)), {}, 1, 0.0, False, 0)
    with pytest.raises(ToolchainError, match="only a tree-shaped TCN is deployed"):
        fold_tcn(trained)


# ONNX: the window as input, float and QDQ (toolchain/deploy/tcn_onnx.py)


def test_float_onnx_takes_the_window_and_computes_the_tcn(trained, tmp_path):
    folded = fold_tcn(trained)
    model = export_tcn_float(folded, fingerprint="test", task_set=["walk"])
    dims = [d.dim_value or d.dim_param for d in model.graph.input[0].type.tensor_type.shape.dim]
    assert model.graph.input[0].name == WINDOW_NAME and dims == ["N", CONFIG.window, N_INPUTS]
    props = {p.key: p.value for p in model.metadata_props}
    assert props["model"] == "tcn" and props["window"] == str(CONFIG.window) and props["dilations"] == "1,2,4,8"
    physical = default_scaling().to_physical(windows_of(raw_sequence(500, 6), CONFIG.window))
    got = onnx_predict(save(model, tmp_path / "tcn.onnx"), physical, input_name=WINDOW_NAME)
    np.testing.assert_allclose(got, folded.predict(physical), rtol=1e-4, atol=1e-5)
    later = physical.copy()
    later[:, -1] += 1.0  # the newest sample is the one the output is for: it must move it
    assert not np.allclose(onnx_predict(tmp_path / "tcn.onnx", later, input_name=WINDOW_NAME), got)


def test_qdq_onnx_follows_the_golden_model(trained, quantized, tmp_path):
    folded = fold_tcn(trained)
    path = save(export_tcn_qdq(quantized, folded, fingerprint="test", task_set=["walk"]), tmp_path / "tcn_qdq.onnx")
    raw = windows_of(raw_sequence(3000, 7), CONFIG.window)
    physical = default_scaling().to_physical(raw)  # what the firmware sees
    got = IntCompare.of(onnx_predict(path, physical, output=OUTPUT_Q_NAME, fuse_int8=False, input_name=WINDOW_NAME),
                        golden_windows(quantized, raw))
    # ONNX Runtime requantizes in float and rounds half to even, the golden model by integer multiplier
    assert got.max_steps <= QDQ_MAX_STEPS and got.frac_equal >= QDQ_MIN_EQUAL, got


def test_qdq_export_refuses_a_quantized_tcn_of_another_shape(trained, quantized):
    other = fold_tcn(trained)
    other = type(other)(other.layers[1:], other.mean, other.std, other.config)
    with pytest.raises(ToolchainError, match="different shapes"):
        export_tcn_qdq(quantized, other, fingerprint="test", task_set=[])
