"""Batched training of many FCNNs equals training each alone with the same seeds and batch order."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from toolchain.training import TrainConfig, batched, train_model
from toolchain.training.batched import ModelJob, train_batched
from toolchain.training.native import NativeStatus
from toolchain.training.native import load as load_native
from toolchain.training.step import FusedEpoch

CPU_STEPS = ("fused step", "block kernels", "torch ops")


def use_step(monkeypatch: pytest.MonkeyPatch, path: str) -> None:
    """Make the batched trainer run the CPU step `path` (one of CPU_STEPS)."""
    status = load_native()
    # CI has a compiler and an AVX2 + FMA CPU: every path is tested there
    assert status.kernels is not None and status.kernels.train_epoch, status.reason
    if path == "block kernels":
        status = NativeStatus(dataclasses.replace(status.kernels, train_epoch={}), "block kernels for the test")
    elif path == "torch ops":
        status = NativeStatus(None, "off for the test")
    monkeypatch.setattr(batched, "load_native", lambda: status)


def _jobs_with_early_stoppers() -> tuple[np.ndarray, np.ndarray, np.ndarray, list[ModelJob]]:
    rng = np.random.default_rng(0)
    n = 2400
    x = rng.normal(size=(n, 14)) * 2.0 + 1.0
    y = np.sin(x[:, 0]) + 0.1 * x[:, 1] * x[:, 2]
    y_flip = -y  # a model validated against -y gets worse as it learns, so it stops early
    # Models 0 and 4 have the same size, so they share a run of Adam rows until model 4 stops early.
    # Every model ends on a partial batch; model 2's 321 rows end in 33 + 32 (no lone row).
    sizes = [(700, 150), (1000, 200), (321, 120), (520, 90), (700, 150)]
    jobs = []
    for m, (n_tr, n_va) in enumerate(sizes):
        perm = rng.permutation(n)
        jobs.append(ModelJob(perm[:n_tr], perm[n_tr:n_tr + n_va], seed=100 + m, name=f"m{m}"))
    # Validation targets differ per model: models 1, 3 and 4 see -y in validation and stop early.
    y_val_of = [y, y_flip, y, y_flip, y_flip]
    pool_x = np.concatenate([x, x])
    pool_y = np.concatenate([y, y_flip])
    for m, job in enumerate(jobs):
        if y_val_of[m] is y_flip:
            job.val_idx = job.val_idx + n
    return x, pool_x, pool_y, jobs


def _train_both(cfg: TrainConfig) -> tuple[np.ndarray, list, list]:
    x, pool_x, pool_y, jobs = _jobs_with_early_stoppers()
    batched = train_batched(pool_x, pool_y, jobs, cfg)
    alone = [train_model(pool_x[j.train_idx], pool_y[j.train_idx], pool_x[j.val_idx], pool_y[j.val_idx],
                         cfg, seed=j.seed) for j in jobs]
    return x, batched, alone


def test_batched_equals_one_by_one() -> None:
    # float64 so that a rounding difference cannot flip a ReLU or an Adam step and grow over 9 epochs
    # (in float32 the two trainers agree to ~1e-7 per step, but chaotic growth makes a fixed tolerance
    # flaky); the float32 path is checked over a shorter run below.
    cfg = TrainConfig(epochs=9, patience=2, dtype="float64")
    x, batched, alone = _train_both(cfg)
    epochs_run = [len(a.history["val_loss"]) for a in alone]
    assert min(epochs_run) < cfg.epochs == max(epochs_run)  # some stopped early, some ran to the end
    for b, a in zip(batched, alone):
        assert b.best_epoch == a.best_epoch and b.stopped_early == a.stopped_early
        np.testing.assert_allclose(b.history["val_loss"], a.history["val_loss"], rtol=1e-10)
        np.testing.assert_allclose(b.history["train_loss"], a.history["train_loss"], rtol=1e-10)
        np.testing.assert_allclose(b.standardizer.mean, a.standardizer.mean)
        for (name, vb), va in zip(b.model.state_dict().items(), a.model.state_dict().values()):
            torch.testing.assert_close(vb, va, rtol=1e-10, atol=1e-12, msg=name)
        np.testing.assert_allclose(b.predict(x), a.predict(x), rtol=1e-6, atol=1e-7)
        assert not b.model.training


def test_batched_equals_one_by_one_in_float32() -> None:
    # Adam's first steps move every weight by about lr * sign(gradient), so a float32 rounding
    # difference in a near-zero gradient can shift that weight by a fraction of lr (1e-3): weights are
    # compared to 5e-4, the losses they give much tighter.
    cfg = TrainConfig(epochs=2, patience=1)
    x, batched, alone = _train_both(cfg)
    for b, a in zip(batched, alone):
        assert b.best_epoch == a.best_epoch and b.stopped_early == a.stopped_early
        np.testing.assert_allclose(b.history["val_loss"], a.history["val_loss"], rtol=2e-5)
        np.testing.assert_allclose(b.history["train_loss"], a.history["train_loss"], rtol=2e-5)
        for (name, vb), va in zip(b.model.state_dict().items(), a.model.state_dict().values()):
            assert vb.dtype == va.dtype == (torch.int64 if "num_batches" in name else torch.float32)
            torch.testing.assert_close(vb, va, rtol=0, atol=5e-4, msg=name)
        np.testing.assert_allclose(b.predict(x), a.predict(x), atol=5e-4)


def test_batched_model_does_not_depend_on_its_neighbours() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(900, 14))
    y = x[:, 0] - x[:, 3] ** 2
    jobs = [ModelJob(np.arange(0, 600), np.arange(600, 900), seed=s) for s in (7, 8, 9)]
    cfg = TrainConfig(epochs=2)
    together = train_batched(x, y, jobs, cfg)
    single = train_batched(x, y, jobs[1:2], cfg)[0]
    np.testing.assert_allclose(together[1].predict(x), single.predict(x), rtol=1e-5, atol=1e-6)
    assert not np.allclose(together[0].predict(x), together[1].predict(x))  # own seed, own model


@pytest.mark.parametrize("batch_size", [64, 21])  # 21: every row's vector tail is a partial one
def test_the_cpu_steps_agree(monkeypatch: pytest.MonkeyPatch, batch_size: int) -> None:
    # The fused native step, the block kernels beside torch matmuls, and the torch-ops step (the CUDA/MPS
    # path) are three implementations of one step.
    _, pool_x, pool_y, jobs = _jobs_with_early_stoppers()
    cfg = TrainConfig(epochs=3, patience=1, dtype="float64", batch_size=batch_size)
    trained = {}
    for path in CPU_STEPS:
        use_step(monkeypatch, path)
        trained[path] = train_batched(pool_x, pool_y, jobs, cfg)
    fused = trained["fused step"]
    for path in CPU_STEPS[1:]:
        for a, b in zip(fused, trained[path]):
            assert a.best_epoch == b.best_epoch
            np.testing.assert_allclose(a.history["val_loss"], b.history["val_loss"], rtol=1e-10)
            np.testing.assert_allclose(a.history["train_loss"], b.history["train_loss"], rtol=1e-10)
            for (name, va), vb in zip(a.model.state_dict().items(), b.model.state_dict().values()):
                torch.testing.assert_close(va, vb, rtol=1e-10, atol=1e-12, msg=f"{path}: {name}")


@pytest.mark.parametrize("path", CPU_STEPS[:2])
def test_every_training_row_is_seen_once_per_epoch(monkeypatch: pytest.MonkeyPatch, path: str) -> None:
    use_step(monkeypatch, path)
    _, pool_x, pool_y, jobs = _jobs_with_early_stoppers()
    rows_per_model: dict[int, int] = {}
    real_batches, real_step, real_fused = batched.epoch_batches, batched.train_step, FusedEpoch.__call__
    drawn: list[np.ndarray] = []

    def recording_batches(rng, n, batch_size):  # type: ignore[no-untyped-def]
        rows, sizes = real_batches(rng, n, batch_size)
        drawn.append(np.sort(np.concatenate([r[:s] for r, s in zip(rows, sizes)])))
        return rows, sizes

    def count(n_valid: list[int]) -> None:
        for j, n in enumerate(n_valid):
            rows_per_model[j] = rows_per_model.get(j, 0) + n

    def counting_step(layout, blocks, params, grads, x, y, rows, keys, rm, rv):  # type: ignore[no-untyped-def]
        count(rows.n_valid.tolist())
        return real_step(layout, blocks, params, grads, x, y, rows, keys, rm, rv)

    def counting_fused(self, active, *args):  # type: ignore[no-untyped-def]
        sizes = args[8]  # [steps, models]: step s trains the first active[s] models
        for s, k in enumerate(active):
            count(sizes[s, :k].tolist())
        return real_fused(self, active, *args)

    monkeypatch.setattr(batched, "epoch_batches", recording_batches)
    monkeypatch.setattr(batched, "train_step", counting_step)
    monkeypatch.setattr(FusedEpoch, "__call__", counting_fused)
    epochs = 2
    train_batched(pool_x, pool_y, jobs, TrainConfig(epochs=epochs, patience=epochs))
    assert sum(rows_per_model.values()) == epochs * sum(len(j.train_idx) for j in jobs)
    assert len(drawn) == epochs * len(jobs)
    for rows in drawn:  # each model's epoch is a permutation of all its training rows
        np.testing.assert_array_equal(rows, np.arange(len(rows)))
    assert sorted(len(r) for r in drawn[:len(jobs)]) == sorted(len(j.train_idx) for j in jobs)


def test_stopped_model_no_longer_changes() -> None:
    _, pool_x, pool_y, jobs = _jobs_with_early_stoppers()
    cfg = TrainConfig(epochs=6, patience=1)
    longer = train_batched(pool_x, pool_y, jobs, cfg)
    shorter = train_batched(pool_x, pool_y, jobs, TrainConfig(epochs=3, patience=1))
    stopped = [m for m, model in enumerate(longer) if model.stopped_early and len(model.history["val_loss"]) <= 3]
    assert stopped  # models that stopped within 3 epochs: training 3 more epochs leaves them as they were
    for m in stopped:
        assert longer[m].history == shorter[m].history and longer[m].best_epoch == shorter[m].best_epoch
        for (name, va), vb in zip(longer[m].model.state_dict().items(), shorter[m].model.state_dict().values()):
            assert torch.equal(va, vb), name
