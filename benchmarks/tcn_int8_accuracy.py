"""The TCN's int8 error on the twin: one LOSO fold model, float vs the integer-only golden stream.

    python benchmarks/tcn_int8_accuracy.py [--fold 0] [--max-train-rows 20000] [--out ...json]

Trains the default TCN (training/tcn.py) on fold `fold`'s all-task condition of the study plan (the
other subjects' rows, capped as in configs/study-tcn-20k.toml), quantizes it on 4,096 of its training
windows, and compares on every test row of the left-out subject: the float TCN and the int8 golden
model (tcn_int8.golden_windows on the raw int16 CAN counts of each window; the same bits as the C and
Cortex-M4 step), each against the measured moment, and int8 against float. It also exports the float
and QDQ ONNX graphs (deploy/tcn_onnx.py, the window as input) and runs them with ONNX Runtime on the
same windows: float ONNX against the float TCN, QDQ against the golden int8 outputs (as written, and
with ORT's fused int8 kernels). Writes benchmarks/results/tcn_int8_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from toolchain.data import ensure_twin, load_dataset
from toolchain.deploy.onnx_float import save
from toolchain.deploy.onnx_qdq import OUTPUT_Q_NAME
from toolchain.deploy.tcn_int8 import fold_tcn, golden_windows, quantize_tcn
from toolchain.deploy.tcn_onnx import WINDOW_NAME, export_tcn_float, export_tcn_qdq
from toolchain.deploy.verify import IntCompare, onnx_predict
from toolchain.interface import TARGET_COLUMN, default_scaling
from toolchain.selection import SelectionConfig, select_tasks
from toolchain.training import StudyConfig
from toolchain.training.stats import r2, rmse
from toolchain.training.study import plan_study
from toolchain.training.tcn_batched import train_tcn_models

RESULTS = Path(__file__).resolve().parent / "results" / "tcn_int8_accuracy.json"
CHUNK = 16384  # windows per ONNX Runtime call (a window is 64 x 14 floats)


def chunked_onnx(path: Path, windows: np.ndarray, output: str = "hip_moment", fuse_int8: bool = True) -> np.ndarray:
    return np.concatenate([onnx_predict(path, windows[i:i + CHUNK], output, fuse_int8, input_name=WINDOW_NAME)
                           for i in range(0, len(windows), CHUNK)])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fold", type=int, default=0)
    parser.add_argument("--max-train-rows", type=int, default=20000)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    config = StudyConfig(max_train_rows=args.max_train_rows, model="tcn")
    dataset = load_dataset(Path(ensure_twin(seed=config.seed)))
    tasks = select_tasks(dataset, SelectionConfig()).selected_tasks
    plan = plan_study(dataset, tasks, config)
    job = plan.job(args.fold, "all")
    history = plan.history(config.tcn.window)
    pool_x = plan.pool_x()
    pool_y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    print(f"[tcn_int8] training {job.name} on {len(job.train_idx):,} rows", file=sys.stderr)
    model = train_tcn_models(pool_x, pool_y, history, [job], config.train, config.tcn)[0]
    rng = np.random.default_rng(config.seed)
    calib = pool_x[history[rng.choice(job.train_idx, 4096, replace=False)]]
    scaling = default_scaling()
    qtcn = quantize_tcn(fold_tcn(model), calib, scaling)
    test = plan.test_idx[args.fold]
    windows = pool_x[history[test]]
    y = pool_y[test]
    float_pred = model.predict(windows).astype(np.float64)
    raw = scaling.to_raw(windows.reshape(-1, windows.shape[-1])).reshape(windows.shape)
    golden_q = golden_windows(qtcn, raw)
    int8_pred = qtcn.dequantize_output(golden_q)
    folded = fold_tcn(model)
    with tempfile.TemporaryDirectory() as tmp:
        float_onnx = save(export_tcn_float(folded, fingerprint=dataset.fingerprint, task_set=tasks),
                          Path(tmp) / "tcn_float.onnx")
        qdq_onnx = save(export_tcn_qdq(qtcn, folded, fingerprint=dataset.fingerprint, task_set=tasks),
                        Path(tmp) / "tcn_qdq.onnx")
        physical = scaling.to_physical(raw.reshape(-1, raw.shape[-1])).reshape(raw.shape)  # what the firmware sees
        onnx_float_pred = chunked_onnx(float_onnx, windows)
        qdq = IntCompare.of(chunked_onnx(qdq_onnx, physical, output=OUTPUT_Q_NAME, fuse_int8=False), golden_q)
        fused = IntCompare.of(chunked_onnx(qdq_onnx, physical, output=OUTPUT_Q_NAME), golden_q)
    result = {
        "model": job.name, "train_rows": int(len(job.train_idx)), "test_rows": int(len(test)),
        "best_epoch": model.best_epoch, "epochs_run": len(model.history["val_loss"]),
        "float": {"rmse": rmse(y, float_pred), "r2": r2(y, float_pred)},
        "int8": {"rmse": rmse(y, int8_pred), "r2": r2(y, int8_pred)},
        "int8_vs_float_rmse": rmse(float_pred, int8_pred),
        "output_step_nm_per_kg": float(qtcn.qmodel.output_scale),
        "onnx_float_vs_float_max_abs": float(np.abs(onnx_float_pred - float_pred).max()),
        "onnx_qdq_vs_golden": {"max_steps": qdq.max_steps, "frac_equal": qdq.frac_equal},
        "onnx_qdq_ort_fused_vs_golden": {"max_steps": fused.max_steps, "frac_equal": fused.frac_equal},
        "command": "python benchmarks/tcn_int8_accuracy.py",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
