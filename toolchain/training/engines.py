"""Where the study's models train: in this process, or spread over a Ray cluster as tasks.

In: the pooled samples, the `ModelJob`s, the training config and an `Engine`. Out: one `TrainedModel` per
job, in job order. The jobs are cut into groups of `models_per_task` consecutive models (0 = one group of
all); each group is one batched training (`train_batched`). The local engine trains the groups one after
the other; the Ray engine places the pooled samples once in the object store and runs each group as a
task, so with the same groups both give the same models bit for bit. The grouping itself is part of the
study's config: elementwise kernels round a model's numbers by where it sits in the batched tensors, so
other groups give other last bits (not another protocol).

Ray is an optional extra (`pip install -c constraints.txt '.[ray]'`); `address` is a running cluster's
(`ray start --head` on one machine, `ray start --address HEAD:6379` on the others), None for a local one.
Every worker needs this package installed, as the driver has it.
"""

from __future__ import annotations

import importlib
import importlib.util
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from toolchain.errors import ToolchainError
from toolchain.training.batched import DEVICES, ModelJob, train_batched, training_device
from toolchain.training.native import load as load_native
from toolchain.training.trainer import TrainConfig, TrainedModel

ENGINES = ("local", "ray")
RAY_INSTALL = "pip install -c constraints.txt '.[ray]'"


def ray_module() -> Any:
    """Ray, loaded when the Ray engine is asked for (an optional extra, and half a second to import)."""
    if importlib.util.find_spec("ray") is None:
        raise ToolchainError(f"--engine ray needs Ray, which is not installed: {RAY_INSTALL}")
    return importlib.import_module("ray")


@dataclass(frozen=True)
class Engine:
    name: str = "local"          # local | ray
    address: str | None = None   # Ray: a running cluster's address; None = start a local one
    num_cpus: int | None = None  # Ray, local cluster: its worker CPUs (None = all of this machine's)
    device: str = "cpu"          # where each batched training runs: cpu | cuda | mps

    def __post_init__(self) -> None:
        if self.name not in ENGINES:
            raise ToolchainError(f"--engine {self.name!r}: choose one of {', '.join(ENGINES)}")
        if self.device not in DEVICES:
            raise ToolchainError(f"--device {self.device!r}: choose one of {', '.join(DEVICES)}")
        if self.name == "local":  # on Ray the device is the workers' and is checked there
            training_device(self.device, TrainConfig())
        if self.name == "ray":
            ray_module()


def model_groups(n_jobs: int, models_per_task: int) -> list[list[int]]:
    """Consecutive job indices in groups of `models_per_task` (0 or more than n_jobs: one group)."""
    if models_per_task < 0:
        raise ToolchainError(f"models_per_task {models_per_task}: must be >= 0 (0 = all models in one group)")
    size = models_per_task or n_jobs
    return [list(range(start, min(start + size, n_jobs))) for start in range(0, n_jobs, size)]


def _train_group(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list[ModelJob], config: TrainConfig,
                 device: str, driver_path: str) -> list[TrainedModel]:
    """One Ray task. A CPU worker must run the step the driver would (`NativeStatus.path`: the fused step,
    the block kernels or torch ops): they round differently, and the models would silently differ from
    an in-process run."""
    native = load_native()
    if device == "cpu" and native.path != driver_path:
        raise ToolchainError(f"Ray worker {socket.gethostname()}: {native.reason}, where the driver runs the "
                             f"{driver_path}; give every machine the same compiler and CPU features (AVX2 + FMA for "
                             "the fused step), or set TOOLCHAIN_NATIVE_KERNELS=blocks (or 0) everywhere")
    return train_batched(pool_x, pool_y, jobs, config, progress=None, device=device)


def train_models(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list[ModelJob], config: TrainConfig,
                 engine: Engine | None = None, models_per_task: int = 0,
                 progress: Callable[[str], None] | None = None) -> list[TrainedModel]:
    """Every job's model, trained by `engine` in groups of `models_per_task`."""
    engine = engine or Engine()
    groups = model_groups(len(jobs), models_per_task)
    if engine.name == "local":
        models: list[TrainedModel] = []
        for g, group in enumerate(groups):
            if progress and len(groups) > 1:
                progress(f"group {g + 1}/{len(groups)}: models {group[0] + 1}..{group[-1] + 1} of {len(jobs)}")
            models += train_batched(pool_x, pool_y, [jobs[i] for i in group], config, progress=progress,
                                    device=engine.device)
        return models
    return _train_on_ray(pool_x, pool_y, jobs, config, engine, groups, progress)


def _train_on_ray(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list[ModelJob], config: TrainConfig,
                  engine: Engine, groups: list[list[int]], progress: Callable[[str], None] | None
                  ) -> list[TrainedModel]:
    ray = ray_module()
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if engine.address:
            kwargs["address"] = engine.address
        elif engine.num_cpus:
            kwargs["num_cpus"] = engine.num_cpus
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ToolchainError(f"--engine ray{f' --address {engine.address}' if engine.address else ''}: "
                                 f"cannot reach the cluster: {exc}") from None
    try:
        if engine.device == "cuda" and ray.cluster_resources().get("GPU", 0) < 1:
            raise ToolchainError("--device cuda on Ray: the cluster has no GPU (ray.cluster_resources() lists "
                                 "none); start the workers on GPU machines or leave --device out")
        x_ref, y_ref = ray.put(np.ascontiguousarray(pool_x)), ray.put(np.ascontiguousarray(pool_y))
        driver_path = load_native().path
        remote = ray.remote(num_cpus=1, num_gpus=1 if engine.device == "cuda" else 0)(_train_group)
        pending = {remote.remote(x_ref, y_ref, [jobs[i] for i in group], config, engine.device, driver_path): g
                   for g, group in enumerate(groups)}
        results: dict[int, list[TrainedModel]] = {}
        with tqdm(total=len(jobs), unit="model", desc=f"study on ray ({len(groups)} tasks)",
                  disable=progress is None) as bar:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                g = pending.pop(ready[0])
                try:
                    results[g] = ray.get(ready[0])
                except ray.exceptions.RayTaskError as exc:  # a worker's ToolchainError, without Ray's wrapping
                    if isinstance(exc.cause, ToolchainError):
                        raise exc.cause from None
                    raise
                bar.update(len(groups[g]))
    finally:
        if started:
            ray.shutdown()
    return [m for g in range(len(groups)) for m in results[g]]


__all__ = ["ENGINES", "Engine", "model_groups", "train_models"]
