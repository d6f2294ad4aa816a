"""LOSO study training speed: every fold x condition model batched vs one model after another.

Usage: python benchmarks/loso_speed.py [--data DIR] [--quick] [--epochs 2] [--folds N] [--repeats 3]
                                        [--max-train-rows N] [--out benchmarks/results/loso_speed.json]

Both sides train the same models of the same study plan (`toolchain.training.study.plan_study`: the
same left-out subjects, conditions, training and validation rows) for the same number of epochs
(patience = epochs, so no model stops early and both do identical work):
- batched: `toolchain.training.batched.train_batched`, all models in one network;
- sequential: the plain PyTorch recipe, one model after another: TensorDataset + DataLoader(shuffle,
  batch 64), FCNN, torch.optim.Adam, MSE, validation after each epoch, best-state snapshot.
Both are timed in the same run on the same machine, both with one torch thread (what `train_batched`
uses; the sequential loop gets the same so that neither side gains or loses from thread contention).
On a shared, noisy machine one pair of timings can be off by a lot, so the pair is repeated
(`--repeats`, batched first in even repeats, sequential first in odd ones) and the result is the
median of the per-repeat ratios, with every repeat in the file. Goal: >= 10x.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, TensorDataset

from toolchain.data import ensure_twin, load_dataset
from toolchain.interface import TARGET_COLUMN
from toolchain.training.batched import train_batched
from toolchain.training.model import Standardizer
from toolchain.training.study import StudyConfig, plan_study
from toolchain.training.trainer import TrainConfig, batch_sizes, init_fcnn, model_seeds

GOAL = 10.0
PAPER_TASKS = ["normal_walk", "stairs_up", "stairs_down", "lunges", "jump", "cutting", "sit_to_stand", "lift_weight"]
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "loso_speed.json"


def train_one_dataloader(x_tr: np.ndarray, y_tr: np.ndarray, x_va: np.ndarray, y_va: np.ndarray,
                         cfg: TrainConfig, seed: int) -> float:
    """One FCNN the usual way; returns its best validation MSE."""
    init_seed, order_seed, _ = model_seeds(seed)
    standardizer = Standardizer.fit(x_tr)
    train = TensorDataset(torch.from_numpy(standardizer.transform(x_tr)), torch.from_numpy(y_tr.astype(np.float32)))
    # Every row once per epoch, as the toolchain trains; only a lone last row is dropped (BatchNorm
    # rejects a 1-row batch; the toolchain's trainers cut the last 65 rows 33 + 32 instead).
    loader = DataLoader(train, batch_size=cfg.batch_size, shuffle=True, drop_last=len(train) % cfg.batch_size == 1,
                        generator=torch.Generator().manual_seed(order_seed))
    xv, yv = torch.from_numpy(standardizer.transform(x_va)), torch.from_numpy(y_va.astype(np.float32))
    model = init_fcnn(init_seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=cfg.betas, eps=cfg.adam_eps)
    best, best_state, bad = float("inf"), copy.deepcopy(model.state_dict()), 0
    for _ in range(cfg.epochs):
        model.train()
        for xb, yb in loader:
            loss = F.mse_loss(model(xb)[:, 0], yb)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        model.eval()
        with torch.no_grad():
            val = float(F.mse_loss(model(xv)[:, 0], yv))
        if val < best:
            best, best_state, bad = val, copy.deepcopy(model.state_dict()), 0
        else:
            bad += 1
            if bad >= cfg.patience:
                break
    model.load_state_dict(best_state)
    return best


def time_batched(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list, cfg: TrainConfig) -> tuple[float, float]:
    """Seconds for every model batched, and the median best validation MSE."""
    t0 = time.perf_counter()
    models = train_batched(pool_x, pool_y, jobs, cfg, progress=lambda line: print(f"[batched] {line}", file=sys.stderr))
    return time.perf_counter() - t0, float(np.median([m.best_val_loss for m in models]))


def time_sequential(pool_x: np.ndarray, pool_y: np.ndarray, jobs: list, cfg: TrainConfig) -> tuple[float, float]:
    """Seconds for every model trained one after another, and the median best validation MSE."""
    best_val, t0 = [], time.perf_counter()
    for k, job in enumerate(jobs):
        best_val.append(train_one_dataloader(pool_x[job.train_idx], pool_y[job.train_idx],
                                             pool_x[job.val_idx], pool_y[job.val_idx], cfg, job.seed))
        print(f"[sequential] model {k + 1}/{len(jobs)} ({job.name}): best val MSE {best_val[-1]:.4f}, "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return time.perf_counter() - t0, float(np.median(best_val))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=None, help="dataset root; default: the synthetic twin")
    parser.add_argument("--quick", action="store_true", help="use the quick twin (4 subjects)")
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--folds", type=int, default=0, help="left-out subjects; 0 = every subject")
    parser.add_argument("--max-train-rows", type=int, default=20_000, help="cap per model, 0 = none")
    parser.add_argument("--repeats", type=int, default=3, help="timed (batched, sequential) pairs")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.repeats < 1:
        parser.error("--epochs and --repeats must be >= 1")
    torch.set_num_threads(1)

    root = args.data or ensure_twin(quick=args.quick, seed=0)
    dataset = load_dataset(root)
    cfg = TrainConfig(epochs=args.epochs, patience=args.epochs)
    plan = plan_study(dataset, PAPER_TASKS, StudyConfig(train=cfg, folds=args.folds,
                                                        max_train_rows=args.max_train_rows))
    pool_x = plan.pool_x()
    pool_y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    n_models = len(plan.jobs)
    print(f"{n_models} models, {args.epochs} epochs, training rows per model "
          f"{min(len(j.train_idx) for j in plan.jobs)}..{max(len(j.train_idx) for j in plan.jobs)}", file=sys.stderr)

    repeats = []
    for r in range(args.repeats):
        sides = {"batched": time_batched, "sequential": time_sequential}
        timed = {}
        for side in (["batched", "sequential"] if r % 2 == 0 else ["sequential", "batched"]):
            timed[side] = sides[side](pool_x, pool_y, plan.jobs, cfg)
        ratio = timed["sequential"][0] / timed["batched"][0]
        repeats.append({"first": "batched" if r % 2 == 0 else "sequential",
                        "batched_s": round(timed["batched"][0], 3), "sequential_s": round(timed["sequential"][0], 3),
                        "speedup": round(ratio, 2), "load_average_1min": round(os.getloadavg()[0], 2),
                        "median_best_val_mse": {side: t[1] for side, t in timed.items()}})
        print(f"repeat {r + 1}/{args.repeats}: batched {timed['batched'][0]:.1f} s, sequential "
              f"{timed['sequential'][0]:.1f} s: {ratio:.1f}x", file=sys.stderr)

    speedup = float(np.median([rep["speedup"] for rep in repeats]))
    steps = int(sum(len(batch_sizes(len(j.train_idx), cfg.batch_size)) for j in plan.jobs) * args.epochs)
    result = {
        "benchmark": "loso_speed",
        "what": "LOSO study training: all fold x condition models batched vs one after another (DataLoader loop)",
        "command": "python benchmarks/loso_speed.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "data": str(root), "data_fingerprint": dataset.fingerprint,
        "models": n_models, "folds": len(plan.subjects), "epochs": args.epochs,
        "max_train_rows": args.max_train_rows, "optimizer_steps_total": steps,
        "speedup": round(speedup, 2), "speedup_is": "median over repeats of sequential_s / batched_s",
        "speedup_min": min(rep["speedup"] for rep in repeats), "speedup_max": max(rep["speedup"] for rep in repeats),
        "batched_s_median": float(np.median([rep["batched_s"] for rep in repeats])),
        "sequential_s_median": float(np.median([rep["sequential_s"] for rep in repeats])),
        "goal": GOAL, "goal_met": speedup >= GOAL, "repeats": repeats,
        "machine": {"cpus": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
                    "python": platform.python_version(), "platform": platform.platform()},
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(args.out)
    each = ", ".join(f"{rep['speedup']:.1f}" for rep in repeats)
    print(f"median of {args.repeats}: {speedup:.1f}x (goal {GOAL:g}x; repeats {each}) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
