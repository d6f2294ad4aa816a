"""Throughput of the uncapped study's training against this machine's sgemm peak, and its memory.

Usage: python benchmarks/study_throughput.py [--epochs 1] [--engine local|ray] [--models-per-task 0]
                                             [--out benchmarks/results/study_throughput.json] [--profile]

On the cached full synthetic twin, every fold x condition model of the paper's protocol with every
training row (batch 64, Adam 1e-3), for `--epochs` epochs (early stopping cannot end a 1-epoch run, so
every row is seen once per epoch). Reported: wall time, training rows per second, achieved GFLOP/s
(forward + backward multiply-accumulates x 2 per row, 34.5 kFLOP for the 14-50-50-50-1 FCNN) beside a
1024 x 1024 float32 torch matmul on the same threads in the same run (the sgemm peak), and the peak
resident memory of the process. The goal of the paper's full study (<= 20 min, >= 30 % of the peak) is
checked against these numbers: a full study is about 28 to 100 of these epochs.

--profile runs the same epoch under cProfile and adds where the time went: the fused native epoch (one
call: every step's row gathers, matmuls, BatchNorm/ReLU/dropout and Adam for every model), or, on the
other paths, the matmuls (torch.bmm and baddbmm), the native BatchNorm/ReLU/dropout kernels forward
and backward, Adam and the row gathers; on every path the validation pass, the standardizers' fit,
the epoch shuffles, and the rest (Python and small torch ops). cProfile's own cost lands in "rest", so
the run is slower than without it.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import json
import platform
import pstats
import resource
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from toolchain.data import ensure_twin, load_dataset
from toolchain.interface import N_INPUTS, TARGET_COLUMN
from toolchain.selection import SelectionConfig, select_tasks
from toolchain.training import StudyConfig
from toolchain.training.batched import INTRA_OP_THREADS
from toolchain.training.engines import Engine, train_models
from toolchain.training.native import load as load_native
from toolchain.training.study import plan_study

WIDTHS = (N_INPUTS, 50, 50, 50, 1)
MACS_FORWARD = sum(a * b for a, b in zip(WIDTHS, WIDTHS[1:]))
FLOP_PER_ROW = 2 * 3 * MACS_FORWARD  # forward + backward (input and weight gradients) ~ 3 x forward


def sgemm_gflops(threads: int, n: int = 1024, repeats: int = 20) -> float:
    """Best of `repeats` n x n float32 matmuls on `threads` torch threads, in GFLOP/s."""
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b = torch.randn(n, n), torch.randn(n, n)
        a @ b
        best = min(_timed(lambda: a @ b) for _ in range(repeats))
    finally:
        torch.set_num_threads(old)
    return 2 * n ** 3 / best / 1e9


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


TRAINING = ("train_step", "_train_batched")  # the callers that make a call part of the training steps


def time_split(stats: pstats.Stats, wall: float) -> dict[str, float]:
    """Seconds of the epoch per part: training-step leaves by their own time, as called from the step
    (the validation pass is one part of its own, whole)."""
    table = stats.stats  # type: ignore[attr-defined]

    def own(suffix: str, name: str, cumulative: bool = False) -> float:
        total = 0.0
        for (file, _, func), (_, _, _, _, callers) in table.items():
            if func == name and file.endswith(suffix):
                total += sum(v[3 if cumulative else 2] for (_, _, caller), v in callers.items() if caller in TRAINING)
        return total

    def whole(suffix: str, name: str) -> float:
        return sum(v[3] for (file, _, func), v in table.items() if func == name and file.endswith(suffix))

    parts = {
        "fused native epoch (steps, gathers, Adam)": whole("step.py", "__call__"),
        "matmuls (bmm, baddbmm)": own("~", "<built-in method torch.bmm>") + own("~", "<built-in method torch.baddbmm>"),
        "native kernels, forward": own("step.py", "forward"),
        "native kernels, backward": own("step.py", "backward"),
        "Adam (fused kernel)": whole("~", "<built-in method torch._fused_adam_>"),
        "row gathers (training)": own("batched.py", "gather", cumulative=True),
        "dropout keys, step rows": whole("dropout.py", "step_keys") + whole("step.py", "of"),
        "validation pass": whole("batched.py", "_validate") + whole("step.py", "validate"),
        "standardizers (fit on each model's rows)": whole("model.py", "fit"),
        "epoch batches (shuffles)": whole("trainer.py", "epoch_batches"),
    }
    parts["rest (Python, small torch ops, cProfile)"] = wall - sum(parts.values())
    return {part: round(seconds, 1) for part, seconds in parts.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--epochs", type=int, default=1)
    parser.add_argument("--engine", choices=("local", "ray"), default="local")
    parser.add_argument("--models-per-task", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/study_throughput.json"))
    parser.add_argument("--profile", action="store_true", help="add where the time goes (under cProfile)")
    args = parser.parse_args()
    config = StudyConfig(models_per_task=args.models_per_task)
    train = dataclasses.replace(config.train, epochs=args.epochs)
    dataset = load_dataset(Path(ensure_twin(seed=config.seed)))
    tasks = select_tasks(dataset, SelectionConfig()).selected_tasks
    plan = plan_study(dataset, tasks, config)
    x = plan.pool_x()
    y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    rows = [len(j.train_idx) for j in plan.jobs]
    print(f"[study_throughput] {len(plan.jobs)} models, {sum(rows):,} training rows ({min(rows):,}..{max(rows):,} "
          f"per model), {args.epochs} epoch(s), engine {args.engine}", file=sys.stderr, flush=True)
    peak_before = sgemm_gflops(INTRA_OP_THREADS)
    profiler = cProfile.Profile() if args.profile else None
    t0 = time.perf_counter()
    if profiler is not None:
        profiler.enable()
    models = train_models(x, y, plan.jobs, train, Engine(args.engine), args.models_per_task,
                          progress=lambda line: print(f"[study_throughput] {line}", file=sys.stderr, flush=True))
    wall = time.perf_counter() - t0
    if profiler is not None:
        profiler.disable()
    peak_after = sgemm_gflops(INTRA_OP_THREADS)
    seen = sum(n * len(m.history["val_loss"]) for n, m in zip(rows, models))
    gflops = seen * FLOP_PER_ROW / wall / 1e9
    peak = max(peak_before, peak_after)
    result = {
        "models": len(plan.jobs), "train_rows": sum(rows), "train_rows_min_max": [min(rows), max(rows)],
        "epochs": args.epochs, "engine": args.engine, "models_per_task": args.models_per_task,
        "threads": INTRA_OP_THREADS, "step": load_native().reason, "wall_s": round(wall, 1),
        "rows_per_s": round(seen / wall),
        "flop_per_row": FLOP_PER_ROW, "achieved_gflops": round(gflops, 2),
        "sgemm_peak_gflops": round(peak, 1), "share_of_peak": round(gflops / peak, 4),
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "torch": torch.__version__},
        "command": " ".join(sys.argv),
    }
    if profiler is not None:
        result["profile_s"] = time_split(pstats.Stats(profiler), wall)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
