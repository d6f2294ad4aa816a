"""The study on 1 and 2 Ray workers against the in-process engine, same models, same machine.

Usage: python benchmarks/study_scaling.py [--config configs/study-20k.toml] [--models-per-task 18]
                                          [--out benchmarks/results/study_scaling.json]

On the cached full synthetic twin, with the optimized task set of the selection stage: the study's
training (all 36 models, the config's rows and the paper's epochs and early stopping) three times:
in process, on a local Ray cluster of 1 worker CPU, and of 2. Each run's wall time, training rows per
second (rows seen over all epochs and models) and whether the models are bit-identical to the
in-process run with the same grouping. The in-process engine runs its groups one after the other on one
thread (`batched.INTRA_OP_THREADS`), so 2 workers on a 2-core machine can use the second core.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from toolchain.config import load_section
from toolchain.data import ensure_twin, load_dataset
from toolchain.interface import TARGET_COLUMN
from toolchain.selection import SelectionConfig, select_tasks
from toolchain.training import StudyConfig, TrainConfig
from toolchain.training.engines import Engine, train_models
from toolchain.training.study import StudyPlan, plan_study
from toolchain.training.trainer import TrainedModel


def _rows_seen(plan: StudyPlan, models: list[TrainedModel]) -> int:
    return int(sum(len(j.train_idx) * len(m.history["val_loss"]) for j, m in zip(plan.jobs, models)))


def _same(a: TrainedModel, b: TrainedModel) -> bool:
    sa, sb = a.model.state_dict(), b.model.state_dict()
    return all(torch.equal(sa[k], sb[k]) for k in sa) and a.history == b.history


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, default=Path("configs/study-20k.toml"))
    parser.add_argument("--models-per-task", type=int, default=18)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/study_scaling.json"))
    args = parser.parse_args()
    config = load_section(StudyConfig, args.config, "study")
    config = dataclasses.replace(config, train=load_section(TrainConfig, args.config, "training"),
                                 models_per_task=args.models_per_task)
    dataset = load_dataset(Path(ensure_twin(seed=config.seed)))
    tasks = select_tasks(dataset, SelectionConfig()).selected_tasks
    plan = plan_study(dataset, tasks, config)
    x = plan.pool_x()
    y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    runs, reference = {}, None
    for label, engine in (("local", Engine("local")), ("ray_1_worker", Engine("ray", num_cpus=1)),
                          ("ray_2_workers", Engine("ray", num_cpus=2))):
        print(f"[study_scaling] {label}: {len(plan.jobs)} models in groups of {config.models_per_task}",
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        models = train_models(x, y, plan.jobs, config.train, engine, config.models_per_task, progress=print)
        wall = time.perf_counter() - t0
        reference = reference or models
        runs[label] = {"wall_s": round(wall, 2), "rows_per_s": round(_rows_seen(plan, models) / wall),
                       "identical_to_local": all(_same(a, b) for a, b in zip(reference, models))}
        print(f"[study_scaling] {label}: {wall:.1f} s, {runs[label]['rows_per_s']:,} rows/s", file=sys.stderr)
    result = {
        "config": str(args.config), "models": len(plan.jobs), "models_per_task": config.models_per_task,
        "train_rows_per_model": [int(len(j.train_idx)) for j in plan.jobs],
        "machine": {"cpus": len(os.sched_getaffinity(0)), "platform": platform.platform()},
        "runs": runs,
        "speedup_2_vs_1_worker": round(runs["ray_1_worker"]["wall_s"] / runs["ray_2_workers"]["wall_s"], 2),
        "command": " ".join(sys.argv),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "train_rows_per_model"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
