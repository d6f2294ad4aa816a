"""The FCNN itself and the single-model trainer: shapes, eval determinism, dropout, early stopping."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from toolchain.errors import ToolchainError
from toolchain.training import TrainConfig, train_model, trainer
from toolchain.training.model import FCNN, Standardizer
from toolchain.training.trainer import epoch_batches, init_fcnn


def _problem(n: int = 1200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 14)) * np.linspace(0.1, 5.0, 14) + np.linspace(-3, 3, 14)
    y = np.sin(3 * x[:, 0]) + 0.2 * x[:, 1] - 0.05 * (x[:, 5] - 3.0) ** 2
    return x, y


def test_shape_and_parameter_count() -> None:
    model = FCNN()
    # 3 x (Linear + BatchNorm) hidden blocks and a Linear head: 14*50+50 + 2*50 + 2*(50*50+50+2*50) + 50+1
    assert sum(p.numel() for p in model.parameters()) == 6201
    assert [type(m).__name__ for m in model.blocks[0]] == ["Linear", "BatchNorm1d", "ReLU", "Dropout"]
    assert model.blocks[0][3].p == pytest.approx(0.2)
    assert model(torch.zeros(7, 14)).shape == (7, 1)


def test_eval_is_deterministic_and_dropout_off() -> None:
    model = init_fcnn(3)
    x = torch.randn(256, 14)
    model.train()
    a, b = model(x), model(x)
    assert not torch.allclose(a, b)  # train mode: dropout masks (and batch statistics) differ per call
    model.eval()
    with torch.no_grad():
        e1, e2 = model(x), model(x)
        h = x
        for block in model.blocks:  # the same network with every Dropout removed
            h = torch.relu(block[1](block[0](h)))
        ref = model.head(h)
    assert torch.equal(e1, e2)
    torch.testing.assert_close(e1, ref)


def test_same_seed_same_model_and_different_seed_differs() -> None:
    x, y = _problem()
    cfg = TrainConfig(epochs=3)
    m1 = train_model(x[:960], y[:960], x[960:], y[960:], cfg, seed=5)
    m2 = train_model(x[:960], y[:960], x[960:], y[960:], cfg, seed=5)
    m3 = train_model(x[:960], y[:960], x[960:], y[960:], cfg, seed=6)
    for (k, v1), v2 in zip(m1.model.state_dict().items(), m2.model.state_dict().values()):
        assert torch.equal(v1, v2), k
    assert not np.array_equal(m1.predict(x), m3.predict(x))
    assert not m1.model.training
    np.testing.assert_allclose(m1.standardizer.mean, x[:960].mean(axis=0))


def test_training_learns() -> None:
    x, y = _problem(2000)
    m = train_model(x[:1600], y[:1600], x[1600:], y[1600:], TrainConfig(epochs=15), seed=0)
    assert m.best_val_loss < 0.2 * np.var(y[1600:])


def test_early_stopping_stops_and_restores_best_weights() -> None:
    x, y = _problem()
    # Validation target is the negated training target: fitting the training data makes it worse.
    cfg = TrainConfig(epochs=40, patience=3)
    m = train_model(x[:960], y[:960], x[960:], -y[960:], cfg, seed=1)
    val = m.history["val_loss"]
    assert m.stopped_early
    assert len(val) == m.best_epoch + cfg.patience < cfg.epochs
    assert m.best_epoch == int(np.argmin(val)) + 1
    assert min(val[m.best_epoch:]) > val[m.best_epoch - 1]
    restored = float(np.mean((m.predict(x[960:]) - (-y[960:])) ** 2))
    assert restored == pytest.approx(m.best_val_loss, rel=1e-5)
    assert restored < val[-1]


def test_bad_inputs_raise_toolchain_error() -> None:
    x, y = _problem(200)
    with pytest.raises(ToolchainError, match="shape"):
        train_model(x[:, :13], y, x, y)
    x_nan = x.copy()
    x_nan[7, 3] = np.nan
    with pytest.raises(ToolchainError, match="NaN"):
        train_model(x_nan, y, x, y)
    with pytest.raises(ToolchainError, match="at least 2"):
        train_model(x[:1], y[:1], x, y)


def test_every_row_is_trained_once_per_epoch(monkeypatch: pytest.MonkeyPatch) -> None:
    # 641 rows: 9 full batches, then 65 rows cut 33 + 32 (a lone row would be a batch BatchNorm rejects)
    x, y = _problem(641)
    seen: list[int] = []
    real_forward = trainer.forward_with_masks

    def counting(model, xb, mask):  # type: ignore[no-untyped-def]
        seen.append(len(xb))
        return real_forward(model, xb, mask)

    monkeypatch.setattr(trainer, "forward_with_masks", counting)
    epochs = 3
    train_model(x, y, x[:50], y[:50], TrainConfig(epochs=epochs, patience=epochs))
    assert sum(seen) == epochs * 641
    assert seen[:11] == [64] * 9 + [33, 32]


@pytest.mark.parametrize("n", [2, 63, 64, 65, 128, 129, 641, 1000])
def test_epoch_batches_partition_the_rows(n: int) -> None:
    rows, sizes = epoch_batches(np.random.default_rng(n), n, 64)
    assert rows.shape == (len(sizes), 64) and sizes.min() >= 2 and sizes.max() <= 64
    used = np.concatenate([r[:s] for r, s in zip(rows, sizes)])
    np.testing.assert_array_equal(np.sort(used), np.arange(n))
    assert (sizes[:-2] == 64).all()


def test_standardizer_is_numpys_mean_and_std() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(10_001, 14)) * rng.uniform(0.1, 300, size=14) + rng.uniform(-50, 50, size=14)
    x[:, 5] = 2.5  # a constant input keeps std 1 (no division by zero)
    fitted = Standardizer.fit(x)
    np.testing.assert_allclose(fitted.mean, x.mean(axis=0), rtol=1e-15, atol=0)
    expected_std = x.std(axis=0)
    expected_std[5] = 1.0
    np.testing.assert_allclose(fitted.std, expected_std, rtol=1e-15, atol=0)
