"""Expected wall time of the uncapped study on 1, 4, 16 and 64 workers, from this machine's measured step
cost and the study's row counts, for the twin and for the real dataset's size.

Usage: python benchmarks/study_projection.py [--throughput benchmarks/results/study_throughput.json]
                                             [--out benchmarks/results/study_projection.json]

1. The batched step's cost on one worker (one thread) is measured here as t(k) = a + b * k for k models
   in a step: one epoch of k equal synthetic models (38,400 rows each, batch 64) for k = 1, 4, 12, 36,
   timed from the trainer's "ready" line to its epoch line (no set-up), fitted by least squares. a is
   the step's fixed cost (Python, op dispatch), b the cost per model.
2. The twin's study plan gives every model's training rows, so its steps per epoch. A group of models
   (one task, `--models-per-task` = ceil(36 / workers)) costs sum over its steps of t(active models);
   an epoch on W workers costs its slowest group: the largest model bounds the time however many
   workers there are. The model is scaled to the measured 1-worker epoch of study_throughput.json (the
   real pool's cache misses, validation and epoch set-up), the same factor for every row of the table.
3. Epochs: 28 (the deployment model's early stop on the twin) and 100 (no early stop: the cap).
4. The real dataset's size: the twin's rows times the ratio of real to twin rows of the same trials
   (the three real trials of ../shared/data/gtech2023-sample against the twin's files of those trials).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from toolchain.data import ensure_twin, load_dataset
from toolchain.selection import SelectionConfig, select_tasks
from toolchain.training import StudyConfig, TrainConfig
from toolchain.training.batched import ModelJob, train_batched
from toolchain.training.engines import model_groups
from toolchain.training.study import plan_study
from toolchain.training.trainer import batch_sizes

PROBE_MODELS = (1, 4, 12, 36)
PROBE_STEPS = 600
WORKERS = (1, 2, 4, 16, 64)
EPOCHS = (28, 100)
SAMPLE = Path(os.environ.get("TOOLCHAIN_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def _stamper(stamps: list[float]) -> Callable[[str], None]:
    return lambda _line: stamps.append(time.perf_counter())


def step_cost() -> tuple[float, float, dict[int, float]]:
    """(a, b) of t(k) = a + b k in seconds, and the measured seconds per step for each probe k."""
    rng = np.random.default_rng(0)
    rows = PROBE_STEPS * 64
    x = rng.normal(size=(rows * 2, 14))
    y = np.sin(x[:, 0]) + 0.1 * x[:, 1] * x[:, 2]
    per_step = {}
    for k in PROBE_MODELS:
        jobs = [ModelJob(rng.permutation(rows * 2)[:rows], np.arange(256), seed=s) for s in range(k)]
        stamps: list[float] = []
        train_batched(x, y, jobs, TrainConfig(epochs=1), progress=_stamper(stamps))
        per_step[k] = (stamps[-1] - stamps[0]) / PROBE_STEPS
        print(f"[study_projection] {k} models: {per_step[k] * 1e3:.2f} ms per step", file=sys.stderr, flush=True)
    ks = np.array(list(per_step))
    b, a = np.polyfit(ks, np.array(list(per_step.values())), 1)
    return float(a), float(b), per_step


def epoch_seconds(steps: np.ndarray, groups: list[list[int]], a: float, b: float) -> float:
    """The slowest group's epoch: sum over its steps of a + b * (models with a batch left)."""
    worst = 0.0
    for group in groups:
        s = np.sort(steps[group])[::-1]
        active_steps = np.sum(s)  # sum over steps of active models = sum of the models' steps
        worst = max(worst, a * float(s[0]) + b * float(active_steps))
    return worst


def real_to_twin_rows(twin_root: Path) -> float | None:
    """Median ratio of real to twin rows over the sample's trials (None without the sample)."""
    ratios = []
    for real in sorted((SAMPLE / "gtech2023-sample").glob("*_angle.csv")):
        subject, trial = real.name.split("_", 1)[0], real.name[5:-len("_angle.csv")]
        twin = twin_root / "ProcessedData" / subject / trial / real.name
        if twin.is_file():
            ratios.append((len(real.read_text().splitlines()) - 1) / (len(twin.read_text().splitlines()) - 1))
    return float(np.median(ratios)) if ratios else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--throughput", type=Path, default=Path("benchmarks/results/study_throughput.json"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/study_projection.json"))
    args = parser.parse_args()
    measured = json.loads(args.throughput.read_text())
    if measured.get("engine") != "local" or measured.get("epochs") != 1:
        raise SystemExit(f"{args.throughput}: expected a 1-epoch in-process run of study_throughput.py")
    a, b, per_step = step_cost()
    config = StudyConfig()
    root = Path(ensure_twin(seed=config.seed))
    dataset = load_dataset(root)
    plan = plan_study(dataset, select_tasks(dataset, SelectionConfig()).selected_tasks, config)
    rows = np.array([len(j.train_idx) for j in plan.jobs])
    steps = np.array([len(batch_sizes(int(n), 64)) for n in rows])
    n_models = len(rows)
    calibration = measured["wall_s"] / epoch_seconds(steps, model_groups(n_models, 0), a, b)
    scale = real_to_twin_rows(root)
    table = []
    for dataset_name, factor in (("twin", 1.0), ("real dataset size", scale)):
        if factor is None:
            continue
        scaled = np.ceil(steps * factor).astype(int)
        for workers in WORKERS:
            per_task = math.ceil(n_models / workers)
            epoch = calibration * epoch_seconds(scaled, model_groups(n_models, per_task), a, b)
            table.append({"data": dataset_name, "workers": workers, "models_per_task": per_task,
                          "tasks": len(model_groups(n_models, per_task)), "epoch_s": round(epoch, 1),
                          **{f"study_min_{e}_epochs": round(epoch * e / 60, 1) for e in EPOCHS}})
    result = {
        "step_cost_s": {"fixed_a": round(a, 6), "per_model_b": round(b, 6),
                        "measured_per_step": {str(k): round(v, 6) for k, v in per_step.items()}},
        "twin_rows_per_model_min_max": [int(rows.min()), int(rows.max())],
        "largest_model_steps_per_epoch": int(steps.max()),
        "measured_1_worker_epoch_s": measured["wall_s"], "calibration": round(calibration, 3),
        "real_to_twin_rows": None if scale is None else round(scale, 3),
        "table": table, "command": " ".join(sys.argv),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
