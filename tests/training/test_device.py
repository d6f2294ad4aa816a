"""The batched trainer on a GPU (CUDA, MPS) agrees with the CPU; without one, asking for it is a clear error."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from toolchain.errors import ToolchainError
from toolchain.training import TrainConfig
from toolchain.training.batched import ModelJob, train_batched


def _problem() -> tuple[np.ndarray, np.ndarray, list[ModelJob]]:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1500, 14))
    y = np.sin(x[:, 0]) + 0.2 * x[:, 1] * x[:, 2]
    jobs = [ModelJob(rng.permutation(1200)[:n], np.arange(1200, 1500), seed=s) for s, n in ((1, 700), (2, 1000))]
    return x, y, jobs


def _available(device: str) -> bool:
    return torch.cuda.is_available() if device == "cuda" else torch.backends.mps.is_available()


@pytest.mark.parametrize("device", ["cuda", "mps"])
def test_gpu_matches_cpu(device: str) -> None:
    if not _available(device):
        pytest.skip(f"torch sees no {device} device on this machine; the GPU path runs where there is one")
    x, y, jobs = _problem()
    # float32 (MPS has no float64): a rounding difference in a near-zero gradient moves a weight by a
    # fraction of Adam's lr in the first steps, so weights agree to 5e-4 and losses much tighter.
    cfg = TrainConfig(epochs=2, patience=2)
    on_cpu = train_batched(x, y, jobs, cfg)
    on_gpu = train_batched(x, y, jobs, cfg, device=device)
    for a, b in zip(on_cpu, on_gpu):
        np.testing.assert_allclose(a.history["val_loss"], b.history["val_loss"], rtol=2e-4)
        for (name, va), vb in zip(a.model.state_dict().items(), b.model.state_dict().values()):
            assert vb.device.type == "cpu"
            torch.testing.assert_close(va, vb, rtol=0, atol=5e-4, msg=name)
        np.testing.assert_allclose(a.predict(x), b.predict(x), atol=5e-3)


@pytest.mark.parametrize("device", ["cuda", "mps"])
def test_missing_gpu_is_named(device: str) -> None:
    if _available(device):
        pytest.skip(f"this machine has a {device} device")
    x, y, jobs = _problem()
    with pytest.raises(ToolchainError, match=f"training device {device}: torch sees no"):
        train_batched(x, y, jobs, TrainConfig(epochs=1), device=device)


def test_unknown_device_is_named() -> None:
    x, y, jobs = _problem()
    with pytest.raises(ToolchainError, match="must be one of cpu, cuda, mps"):
        train_batched(x, y, jobs, TrainConfig(epochs=1), device="tpu")
