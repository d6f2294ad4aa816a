"""The study's engines: in-process and on a Ray cluster give the same models, bit for bit."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
import torch

from toolchain.errors import ToolchainError
from toolchain.interface import INPUT_COLUMNS, TARGET_COLUMN
from toolchain.training import engines
from toolchain.training.engines import Engine, model_groups, train_models
from toolchain.training.native import NativeStatus
from toolchain.training.study import StudyConfig, plan_study

TASKS = ["normal_walk", "stairs_up", "sit_to_stand"]


@pytest.fixture(scope="module")
def small_plan(quick_dataset):
    config = dataclasses.replace(StudyConfig(folds=2).quick(), models_per_task=2)
    plan = plan_study(quick_dataset, TASKS, config)
    x = plan.pool[list(INPUT_COLUMNS)].to_numpy(np.float64)
    y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    return config, plan, x, y


def _same(a, b) -> bool:
    sa, sb = a.model.state_dict(), b.model.state_dict()
    return (sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
            and a.history == b.history and a.best_epoch == b.best_epoch
            and np.array_equal(a.standardizer.mean, b.standardizer.mean))


def test_model_groups_cut_consecutive_jobs():
    assert model_groups(6, 0) == [[0, 1, 2, 3, 4, 5]]
    assert model_groups(5, 2) == [[0, 1], [2, 3], [4]]
    assert model_groups(3, 10) == [[0, 1, 2]]
    with pytest.raises(ToolchainError, match="models_per_task"):
        model_groups(3, -1)


def test_local_groups_equal_separate_batched_runs(small_plan):
    config, plan, x, y = small_plan
    grouped = train_models(x, y, plan.jobs, config.train, Engine("local"), models_per_task=2)
    alone = train_models(x, y, plan.jobs[2:4], config.train, Engine("local"), models_per_task=0)
    assert len(grouped) == len(plan.jobs) == 6
    assert all(_same(a, b) for a, b in zip(grouped[2:4], alone))


def test_a_worker_without_the_drivers_kernels_refuses(small_plan, monkeypatch):
    # A Ray task runs _train_group; a CPU worker whose step would round differently from the driver's says so.
    config, plan, x, y = small_plan
    monkeypatch.setattr(engines, "load_native", lambda: NativeStatus(None, "no C compiler (test)"))
    with pytest.raises(ToolchainError, match="no C compiler .test.*driver runs the fused step"):
        engines._train_group(x, y, plan.jobs[:1], config.train, "cpu", driver_path="fused step")


def test_unknown_engine_is_an_error():
    with pytest.raises(ToolchainError, match="--engine"):
        Engine("spark")


@pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                    reason="Ray is an optional extra (pip install -c constraints.txt '.[ray]'); CI installs it")
def test_ray_engine_equals_local_engine_bit_for_bit(small_plan):
    config, plan, x, y = small_plan
    local = train_models(x, y, plan.jobs, config.train, Engine("local"), config.models_per_task)
    on_ray = train_models(x, y, plan.jobs, config.train, Engine("ray", num_cpus=2), config.models_per_task)
    assert len(on_ray) == len(local) == 6
    for a, b in zip(local, on_ray):
        assert _same(a, b), "a model trained on Ray differs from the in-process one"
