"""The causal TCN of the training stage: its windows, causality and receptive field, the batched trainer
(models independent, Adam as torch's, the FCNN's protocol) and a LOSO study with it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from toolchain.errors import ToolchainError
from toolchain.interface import N_INPUTS
from toolchain.training import StudyConfig, TrainConfig, run_study
from toolchain.training.batched import ModelJob
from toolchain.training.model import Standardizer
from toolchain.training.tcn import TCNConfig, history_index
from toolchain.training.tcn_batched import TrainedTCN, init_tcn, train_tcn_models
from toolchain.training.trainer import epoch_batches, model_seeds

SMALL = TCNConfig(channels=4, kernel=2, dilations=(1, 2, 4))  # window 8


def trial_table(lengths: dict[tuple[str, str, str], int], seed: int = 0) -> pd.DataFrame:
    """Rows of several (subject, trial, side) sequences at 200 Hz, shuffled."""
    rng = np.random.default_rng(seed)
    frames = []
    for (subject, trial, side), n in lengths.items():
        frames.append(pd.DataFrame({"subject": subject, "trial": trial, "side": side,
                                    "time": 10.0 + np.arange(n) / 200.0}))
    table = pd.concat(frames, ignore_index=True)
    return table.iloc[rng.permutation(len(table))].reset_index(drop=True)


def test_a_window_is_the_rows_of_its_own_trial_and_side_back_in_time():
    table = trial_table({("AB01", "walk_1", "l"): 12, ("AB01", "walk_1", "r"): 12, ("AB02", "walk_1", "l"): 5})
    idx = history_index(table, 6)
    assert idx.shape == (len(table), 6)
    assert (idx[:, -1] == np.arange(len(table))).all()
    for row in range(len(table)):
        window = table.iloc[idx[row]]
        for key in ("subject", "trial", "side"):
            assert (window[key] == table[key][row]).all()
        times = window["time"].to_numpy()
        first = table[(table[["subject", "trial", "side"]] == table.loc[row, ["subject", "trial", "side"]]).all(axis=1)
                      ]["time"].min()
        want = np.maximum(table["time"][row] - np.arange(5, -1, -1) / 200.0, first)
        np.testing.assert_allclose(times, want)  # padded with the trial's first sample at its start


def test_the_receptive_field_is_the_window():
    assert SMALL.window == 1 + 1 * (1 + 2 + 4) == 8
    assert TCNConfig().window == 64
    assert TCNConfig(kernel=3, dilations=(1, 2, 4, 8)).window == 31
    with pytest.raises(ToolchainError, match="kernel >= 2"):
        TCNConfig(kernel=1)
    model = init_tcn(0, SMALL, torch.float64).eval()
    with pytest.raises(ToolchainError, match="receptive field is 8"):
        model(torch.zeros(2, 9, N_INPUTS, dtype=torch.float64))


def test_the_tree_form_computes_the_dilated_convolutions_output():
    model = init_tcn(1, SMALL, torch.float64)
    x = torch.randn(5, SMALL.window, N_INPUTS, dtype=torch.float64)
    h = x.transpose(1, 2)
    for conv in model.conv_layers():
        h = torch.relu(conv(h))  # nn.Conv1d with its dilation, every position
    with torch.no_grad():
        np.testing.assert_allclose(model(x).numpy(), model.head(h[:, :, -1]).numpy(), rtol=1e-12, atol=1e-14)
    assert SMALL.is_tree and not TCNConfig(kernel=3, dilations=(1, 2)).is_tree


@pytest.mark.parametrize("config", [SMALL, TCNConfig(channels=4, kernel=3, dilations=(1, 2))])
def test_the_output_at_t_ignores_later_inputs_and_uses_the_whole_window(config):
    """Causality on a streamed trial: changing samples after t changes nothing at t; changing the sample
    exactly W - 1 back changes the output at t; one further back changes nothing."""
    n = 40
    table = trial_table({("AB01", "walk_1", "l"): n}, seed=3).sort_values("time").reset_index(drop=True)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(n, N_INPUTS))
    model = init_tcn(5, config, torch.float64).eval()
    with torch.no_grad():
        for conv in model.convs:
            conv.bias.fill_(2.0)  # every ReLU open, so no path from the window's first sample is cut
    trained = TrainedTCN(model, Standardizer(np.zeros(N_INPUTS), np.ones(N_INPUTS)), {}, 1, 0.0, False, 0)
    idx = history_index(table, config.window)
    base = trained.predict(x[idx])
    t = 20
    later = x.copy()
    later[t + 1:] += rng.normal(size=later[t + 1:].shape)
    np.testing.assert_array_equal(trained.predict(later[idx])[: t + 1], base[: t + 1])
    assert not np.allclose(trained.predict(later[idx])[t + 1:], base[t + 1:])
    edge = x.copy()
    edge[t - config.window + 1] += 1.0
    assert trained.predict(edge[idx])[t] != base[t]
    beyond = x.copy()
    beyond[t - config.window] += 1.0
    assert trained.predict(beyond[idx])[t] == base[t]


@pytest.fixture(scope="module")
def pool():
    table = trial_table({("AB01", f"walk_{k}", s): 90 for k in (1, 2) for s in "lr"}, seed=2)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(len(table), N_INPUTS)) * rng.uniform(0.5, 3.0, N_INPUTS) + rng.normal(size=N_INPUTS)
    y = np.tanh(x[:, 0]) + 0.3 * x[:, 1] * x[:, 2]
    return x, y, history_index(table, SMALL.window), table


def jobs_of(n_rows: int, sizes: list[int]) -> list[ModelJob]:
    rng = np.random.default_rng(9)
    out = []
    for k, n in enumerate(sizes):
        rows = rng.permutation(n_rows)
        out.append(ModelJob(rows[:n], rows[n:n + 40], seed=100 + k, name=f"m{k}"))
    return out


F64 = TrainConfig(epochs=3, patience=5, batch_size=16, dtype="float64")


DILATED = TCNConfig(channels=4, kernel=3, dilations=(1, 2))  # window 7, not a tree: grouped convolutions


@pytest.mark.parametrize("config", [SMALL, DILATED])
def test_models_trained_together_equal_models_trained_alone(pool, config):
    """Different row counts (so different steps per epoch): each model of the group is the model it would
    be on its own."""
    x, y, _, _ = pool
    hist = history_index(pool[3], config.window)
    jobs = jobs_of(len(x), [200, 150, 77])
    together = train_tcn_models(x, y, hist, jobs, F64, config)
    for job, model in zip(jobs, together):
        alone = train_tcn_models(x, y, hist, [job], F64, config)[0]
        for a, b in zip(model.model.parameters(), alone.model.parameters()):
            np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), rtol=1e-10, atol=1e-12)
        assert model.history["val_loss"] == pytest.approx(alone.history["val_loss"], rel=1e-10)


@pytest.mark.parametrize("config", [SMALL, DILATED])
def test_one_model_follows_torch_adam_on_the_trainers_batches(pool, config):
    """The protocol written out with torch.optim.Adam and nn.Conv1d: the same seed streams, the same
    batches (every training row once per epoch), the same best epoch's weights."""
    x, y, _, _ = pool
    hist = history_index(pool[3], config.window)
    job = jobs_of(len(x), [130])[0]
    got = train_tcn_models(x, y, hist, [job], F64, config)[0]

    init_seed, order_seed, _ = model_seeds(job.seed)
    model = init_tcn(init_seed, config, torch.float64)
    std = Standardizer.fit(x[job.train_idx])
    xs = torch.from_numpy(std.transform(x, np.float64))
    yt = torch.from_numpy(y)
    opt = torch.optim.Adam(model.parameters(), lr=F64.lr, betas=F64.betas, eps=F64.adam_eps)
    rng = np.random.default_rng(order_seed)
    best, best_state, seen = np.inf, None, []
    for _ in range(F64.epochs):
        rows, sizes = epoch_batches(rng, len(job.train_idx), F64.batch_size)
        for r, n in zip(rows, sizes):
            batch = torch.from_numpy(job.train_idx[r[:n]])
            seen.append(batch.numpy())
            loss = ((model(xs[torch.from_numpy(hist)[batch]])[:, 0] - yt[batch]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            val = float(((model(xs[torch.from_numpy(hist[job.val_idx])])[:, 0] - yt[job.val_idx]) ** 2).mean())
        if val < best:
            best, best_state = val, {k: v.clone() for k, v in model.state_dict().items()}
    counts = np.bincount(np.concatenate(seen), minlength=len(x))
    assert (counts[job.train_idx] == F64.epochs).all() and counts.sum() == F64.epochs * len(job.train_idx)
    assert got.best_val_loss == pytest.approx(best, rel=1e-9)
    for name, value in got.model.state_dict().items():
        np.testing.assert_allclose(value.numpy(), best_state[name].numpy(), rtol=1e-9, atol=1e-12)


def test_a_stopped_model_keeps_its_best_epoch(pool):
    x, y, hist, _ = pool
    cfg = TrainConfig(epochs=30, patience=1, batch_size=16, lr=0.05, dtype="float64")  # noisy: stops early
    model = train_tcn_models(x, y, hist, jobs_of(len(x), [200]), cfg, SMALL)[0]
    assert model.stopped_early and len(model.history["val_loss"]) < 30
    assert model.best_val_loss == min(model.history["val_loss"])
    assert model.best_epoch == int(np.argmin(model.history["val_loss"])) + 1


def test_a_loso_study_with_the_tcn(small_study_dataset, tmp_path):
    config = StudyConfig(train=TrainConfig(epochs=2, patience=2), max_train_rows=400, folds=2, model="tcn",
                         tcn=SMALL)
    result = run_study(small_study_dataset, ["normal_walk", "stairs_up"], config, progress=None)
    result.write(tmp_path)
    assert "Model: a causal TCN over the last 8 samples (4 channels" in (tmp_path / "summary.md").read_text()
    doc = result.to_json()
    assert doc["config"]["model"] == "tcn" and doc["config"]["tcn"]["dilations"] == [1, 2, 4]
    for condition in ("all", "optimized", "cyclic"):
        assert all(np.isfinite(f["rmse"]) and f["rmse"] > 0 for f in doc["conditions"][condition]["per_fold"])
    assert len(doc["training"]) == 6 and all(m["train_rows"] == 400 for m in doc["training"])


def test_study_config_refuses_an_unknown_model_and_tcn_baselines():
    with pytest.raises(ToolchainError, match="model must be one of fcnn, tcn"):
        StudyConfig(model="lstm")
    with pytest.raises(ToolchainError, match="baselines train FCNNs"):
        StudyConfig(model="tcn", baselines=("transfer",))
    with pytest.raises(ToolchainError, match="unknown key"):
        StudyConfig(model="tcn", tcn={"chanels": 8})
    assert StudyConfig(tcn={"channels": 8, "dilations": [1, 2]}).tcn.window == 4


def test_the_tcn_study_refuses_ray(small_study_dataset):
    pytest.importorskip("ray", reason="Ray is the optional extra '.[ray]' (CI installs it)")
    from toolchain.training.engines import Engine

    config = StudyConfig(train=TrainConfig(epochs=1), max_train_rows=200, folds=2, model="tcn", tcn=SMALL)
    with pytest.raises(ToolchainError, match="TCN trains in this process on the CPU only, not on --engine ray"):
        run_study(small_study_dataset, ["normal_walk"], config, progress=None, engine=Engine("ray"))
