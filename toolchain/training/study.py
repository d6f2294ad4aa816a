"""`run_study`: the paper's leave-one-subject-out study over three training conditions.

In: a loaded dataset (`toolchain.data.load_dataset`), the optimized task set of the selection stage and
a `StudyConfig`. Out: a `StudyResult` (per-fold and per-task RMSE and R², statistics, estimates of every
left-out subject); `result.write(folder)` writes results.json, results.csv, summary.md and the figures.

Per fold (one left-out subject) and condition (all 20 study tasks / the optimized set / the cyclic
tasks): the other subjects' samples of the condition's tasks are split 80/20 into training and
validation by 2 s time blocks within each trial, stratified by task (`split.py`: whole blocks, both
sides together, so neighbouring samples do not leak across the split); the model is tested on every
study task of the left-out subject. All folds x conditions train together in one batched network
(`batched.py`), or in groups of `models_per_task`, here or as Ray tasks (`engines.py`). The models of
one fold share their seed (initial weights, batch-order and dropout streams), so within a fold the
conditions differ only in their data.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from toolchain.config import from_mapping, to_dict
from toolchain.data.subjects import DroppedSubject, check_share, too_few_cyclic_trials
from toolchain.errors import ToolchainError
from toolchain.interface import INPUT_COLUMNS, TARGET_COLUMN
from toolchain.training import stats
from toolchain.training.baselines import (
    RANDOM_PREFIX,
    TRANSFER_PREFIX,
    parse_baselines,
    random_summary,
    random_task_sets,
    transfer_summary,
)
from toolchain.training.batched import ModelJob
from toolchain.training.conditions import CONDITIONS, condition_tasks
from toolchain.training.curve import add_curve_conditions, curve_summary
from toolchain.training.engines import Engine, train_models
from toolchain.training.figures import write_figures
from toolchain.training.forward import forward_selection, forward_summary
from toolchain.training.split import DEFAULT_BLOCK_S, DEFAULT_VAL_FRACTION, SplitRule
from toolchain.training.summary import summary_markdown
from toolchain.training.tcn import TCNConfig, history_index
from toolchain.training.tcn_batched import TrainedTCN, train_tcn_models
from toolchain.training.trainer import TrainConfig, TrainedModel

REFERENCE_CONDITION = "cyclic"  # the paper reports RMSE reductions against the cyclic-task models
RESULTS_JSON, RESULTS_CSV, SUMMARY_MD = "results.json", "results.csv", "summary.md"
QUICK_EPOCHS, QUICK_PATIENCE, QUICK_MAX_TRAIN_ROWS = 8, 3, 3000
MODELS = ("fcnn", "tcn")


@dataclass
class StudyConfig:
    """The LOSO study. `train` is the per-model training config (the paper's by default)."""

    train: TrainConfig = field(default_factory=TrainConfig)
    folds: int = 0                  # left-out subjects, the first N in sorted order; 0 = every subject
    val_fraction: float = DEFAULT_VAL_FRACTION
    block_s: float = DEFAULT_BLOCK_S
    max_train_rows: int = 0         # cap on each model's training rows (seeded subsample; validation rows
                                    # are capped in proportion, max_train_rows * val / (1 - val)); 0 = no cap
    seed: int = 0
    models_per_task: int = 0        # models per batched training (a Ray task); 0 = all in one (see engines.py)
    min_cyclic_trial_share: float = 0.5  # the paper's subject rule (toolchain.data.subjects); 0 = every subject
    baselines: tuple[str, ...] = ()  # "random:N[:mix]", "transfer", "forward", "curve" (see baselines.py)
    alpha: float = 0.05             # significance level of the ANOVA and the corrected pairwise tests
    model: str = "fcnn"             # "fcnn" (the paper's) or "tcn" (tcn.py, shaped by `tcn`)
    tcn: TCNConfig = field(default_factory=TCNConfig)

    def __post_init__(self) -> None:
        if isinstance(self.train, dict):
            self.train = from_mapping(TrainConfig, self.train, source="study config [train]")
        if isinstance(self.tcn, dict):
            self.tcn = from_mapping(TCNConfig, self.tcn, source="study config [tcn]")
        if self.model not in MODELS:
            raise ToolchainError(f"study config: model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.model == "tcn" and self.baselines:
            raise ToolchainError("study config: the baselines train FCNNs; run them with model = \"fcnn\"")
        if int(self.folds) < 0 or int(self.max_train_rows) < 0 or int(self.models_per_task) < 0:
            raise ToolchainError(f"study config: folds, max_train_rows and models_per_task must be >= 0, got "
                                 f"{self.folds}, {self.max_train_rows} and {self.models_per_task}")
        if not 0 < self.alpha < 1:
            raise ToolchainError(f"study config: alpha must be in (0, 1), got {self.alpha}")
        check_share(self.min_cyclic_trial_share, "study config")
        self.baselines = tuple(str(b) for b in self.baselines)
        parse_baselines(self.baselines)

    @property
    def split_rule(self) -> SplitRule:
        return SplitRule(self.val_fraction, self.block_s, int(self.max_train_rows))

    def quick(self) -> StudyConfig:
        """A smoke-run version: few epochs, short patience, capped training rows."""
        train = replace(self.train, epochs=min(self.train.epochs, QUICK_EPOCHS),
                        patience=min(self.train.patience, QUICK_PATIENCE))
        cap = min(self.max_train_rows or QUICK_MAX_TRAIN_ROWS, QUICK_MAX_TRAIN_ROWS)
        return replace(self, train=train, max_train_rows=cap)


@dataclass
class StudyPlan:
    """What every model of the study trains, validates and is tested on, as rows of `pool`."""

    pool: pd.DataFrame                  # study-task samples of every subject (both sides), positional
    condition_tasks: dict[str, list[str]]
    subjects: list[str]                 # left-out subject of each fold, in fold order
    test_idx: list[np.ndarray]          # per fold: rows of the left-out subject (all study tasks)
    jobs: list[ModelJob]                # fold-major: jobs[f * len(conditions) + c]
    dropped_subjects: list[DroppedSubject] = field(default_factory=list)  # out of the analysis as a whole
    curve_conditions: dict[int, str] = field(default_factory=dict)  # curve baseline: k -> condition trained
    _history: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _pool_x: np.ndarray | None = field(default=None, repr=False)

    @property
    def conditions(self) -> tuple[str, ...]:
        """The three conditions, then any baseline task sets (random_01, ..., only_<task>, curve_k01, ...),
        in job order."""
        return tuple(self.condition_tasks)

    def job(self, fold: int, condition: str) -> ModelJob:
        return self.jobs[fold * len(self.conditions) + self.conditions.index(condition)]

    def xy(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = self.pool.iloc[idx]
        return rows[list(INPUT_COLUMNS)].to_numpy(np.float64), rows[TARGET_COLUMN].to_numpy(np.float64)

    def pool_x(self) -> np.ndarray:
        """The pool's inputs [N, 14] in physical units (converted once)."""
        if self._pool_x is None:
            self._pool_x = self.pool[list(INPUT_COLUMNS)].to_numpy(np.float64)
        return self._pool_x

    def inputs(self, idx: np.ndarray, window: int) -> np.ndarray:
        """The model inputs of rows `idx`: samples [N, 14] (window 1), else windows [N, window, 14]
        (`tcn.history_index`: the same trial and side, in time order)."""
        if window == 1:
            return self.pool_x()[idx]
        return self.pool_x()[self.history(window)[idx]]

    def history(self, window: int) -> np.ndarray:
        """Every pool row's window of `window` rows (computed once per window length)."""
        if window not in self._history:
            self._history[window] = history_index(self.pool, window)
        return self._history[window]


def plan_study(dataset: Any, optimized_tasks: list[str], config: StudyConfig,
               curve_sets: dict[int, list[str]] | None = None) -> StudyPlan:
    """The rows of every model's training, validation and test data (no training). `curve_sets`: the
    selection's task set for each K (the curve baseline's)."""
    tasks = condition_tasks(dataset, list(optimized_tasks))
    baselines = parse_baselines(config.baselines)
    if baselines.random is not None:
        sets = random_task_sets(tasks["all"], tasks["cyclic"], tasks["optimized"], baselines.random, config.seed)
        tasks.update({f"{RANDOM_PREFIX}{i + 1:02d}": s for i, s in enumerate(sets)})
    if baselines.transfer:
        tasks.update({f"{TRANSFER_PREFIX}{t}": [t] for t in tasks["all"]})
    curve_conditions = {}
    if baselines.curve:
        if not curve_sets:
            raise ToolchainError("--baseline curve needs the selection's task set for each K (task_selection.json "
                                 "key 'task_count_curve'); rerun `toolchain select-tasks`, or leave --selection out")
        curve_conditions = add_curve_conditions(tasks, curve_sets)
    conditions = tuple(tasks)
    samples = dataset.samples
    dropped = too_few_cyclic_trials(samples, tasks["cyclic"], config.min_cyclic_trial_share)
    if dropped:
        samples = samples[~samples["subject"].astype(str).isin([d.subject for d in dropped]).to_numpy()]
    pool = samples[samples["task"].astype(str).isin(tasks["all"]).to_numpy()].reset_index(drop=True)
    subject = pool["subject"].astype(str).to_numpy()
    task = pool["task"].astype(str).to_numpy()
    subjects = sorted(set(subject))
    if len(subjects) < 2:
        raise ToolchainError(f"the LOSO study needs at least two subjects with study-task samples; "
                             f"{dataset.root or 'the dataset'} has {len(subjects)}")
    n_folds = len(subjects) if config.folds == 0 else config.folds
    if n_folds > len(subjects):
        raise ToolchainError(f"--folds {n_folds}: the dataset has only {len(subjects)} subjects")
    in_condition = {c: np.isin(task, t) for c, t in tasks.items()}
    jobs, test_idx, rule = [], [], config.split_rule
    for fold, left_out in enumerate(subjects[:n_folds]):
        test_idx.append(np.flatnonzero(subject == left_out))
        seed = int(np.random.SeedSequence([config.seed, fold]).generate_state(1)[0])
        for condition in conditions:
            rows = np.flatnonzero((subject != left_out) & in_condition[condition])
            if len(rows) == 0:
                raise ToolchainError(f"fold {left_out}, condition {condition}: no training samples of "
                                     f"{', '.join(tasks[condition])} in the other subjects")
            train, val = rule.cap(*rule.split(pool, rows, seed), seed)
            jobs.append(ModelJob(train, val, seed=seed, name=f"{left_out}/{condition}"))
    return StudyPlan(pool=pool, condition_tasks=tasks, subjects=subjects[:n_folds], test_idx=test_idx, jobs=jobs,
                     dropped_subjects=dropped, curve_conditions=curve_conditions)


@dataclass
class StudyResult:
    config: StudyConfig
    plan: StudyPlan
    metrics: pd.DataFrame                   # condition, subject, task ("" = all tasks), n, rmse, r2
    estimates: dict[tuple[str, str], np.ndarray]  # (condition, subject) -> estimates on its test rows
    training: list[dict[str, Any]]          # per model: name, rows, best epoch, epochs run, stopped early
    statistics: dict[str, Any] = field(default_factory=dict)
    fingerprint: str | None = None
    baselines: dict[str, Any] = field(default_factory=dict)  # "random": baselines.random_summary

    def per_fold(self, condition: str, metric: str) -> list[float]:
        """`metric` ("rmse" or "r2") over all study tasks of each fold, in fold order."""
        rows = self.metrics[(self.metrics["condition"] == condition) & (self.metrics["task"] == "")]
        return rows.set_index("subject").loc[self.plan.subjects, metric].astype(float).tolist()

    def median_subject(self, condition: str = "optimized") -> str:
        """The left-out subject with the median RMSE (the lower middle one for an even fold count)."""
        values = self.per_fold(condition, "rmse")
        order = np.argsort(values, kind="stable")
        return self.plan.subjects[int(order[(len(order) - 1) // 2])]

    def to_json(self) -> dict[str, Any]:
        conditions = {}
        for condition in CONDITIONS:
            rows = self.metrics[self.metrics["condition"] == condition]
            overall = rows[rows["task"] == ""].set_index("subject").loc[self.plan.subjects]
            per_task = {}
            for task in self.plan.condition_tasks["all"]:
                t = rows[rows["task"] == task].set_index("subject").reindex(self.plan.subjects)
                per_task[task] = {"rmse": stats.mean_sd(t["rmse"].tolist()), "r2": stats.mean_sd(t["r2"].tolist()),
                                  "per_fold_rmse": [stats.finite_or_none(v) for v in t["rmse"]],
                                  "per_fold_r2": [stats.finite_or_none(v) for v in t["r2"]]}
            conditions[condition] = {
                "tasks": self.plan.condition_tasks[condition],
                "per_fold": [{"subject": s, "rmse": stats.finite_or_none(r.rmse), "r2": stats.finite_or_none(r.r2),
                              "n_test": int(r.n)} for s, r in overall.iterrows()],
                "rmse": stats.mean_sd(overall["rmse"].tolist()),
                "r2": stats.mean_sd(overall["r2"].tolist()),
                "per_task": per_task,
            }
        return {
            "subjects": self.plan.subjects,
            "dropped_subjects": [d.to_dict() for d in self.plan.dropped_subjects],
            "conditions": conditions,
            "rmse_reduction_vs_cyclic": self.statistics["rmse_reduction_vs_cyclic"],
            "statistics": {"rmse": self.statistics["rmse"], "r2": self.statistics["r2"]},
            "median_subject": self.median_subject(),
            "split": (f"80/20 by {self.config.block_s:g} s time blocks within each trial (both sides together), "
                      "stratified by task; validation for early stopping only"),
            "training": self.training,
            "baselines": self.baselines,
            "config": to_dict(self.config),
            "data_fingerprint": self.fingerprint,
        }

    def write(self, folder: Path) -> list[Path]:
        """results.json, results.csv, summary.md and the two figures into `folder` (created if needed)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        doc = self.to_json()
        (folder / RESULTS_JSON).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        self.metrics.to_csv(folder / RESULTS_CSV, index=False, float_format="%.6g")
        figures = write_figures(self, folder)
        (folder / SUMMARY_MD).write_text(summary_markdown(doc, [p.name for p in figures]))
        return [folder / RESULTS_JSON, folder / RESULTS_CSV, folder / SUMMARY_MD, *figures]


def _stderr(line: str) -> None:
    print(f"[study] {line}", file=sys.stderr, flush=True)


def evaluate(plan: StudyPlan, models: Sequence[TrainedModel | TrainedTCN],
             conditions: tuple[str, ...] | None = None) -> tuple[pd.DataFrame, dict]:
    """RMSE and R² of every model on its left-out subject: over all study tasks and per task. `models` are
    fold-major over `conditions` (default: the plan's)."""
    conditions = plan.conditions if conditions is None else conditions
    records, estimates = [], {}
    pool_tasks = plan.pool["task"].astype(str).to_numpy()  # once, not per fold: the pool has every subject
    for fold, subject in enumerate(plan.subjects):
        _, y = plan.xy(plan.test_idx[fold])
        tasks = pool_tasks[plan.test_idx[fold]]
        inputs: dict[int, np.ndarray] = {}  # the fold's test inputs, per window length
        for c, condition in enumerate(conditions):
            model = models[fold * len(conditions) + c]
            window = getattr(model, "window", 1)
            if window not in inputs:
                inputs[window] = plan.inputs(plan.test_idx[fold], window)
            pred = model.predict(inputs[window])
            estimates[(condition, subject)] = pred
            records.append({"condition": condition, "subject": subject, "task": "", "n": len(y),
                            "rmse": stats.rmse(y, pred), "r2": stats.r2(y, pred)})
            for task in plan.condition_tasks["all"]:
                m = tasks == task
                if m.any():
                    records.append({"condition": condition, "subject": subject, "task": task, "n": int(m.sum()),
                                    "rmse": stats.rmse(y[m], pred[m]), "r2": stats.r2(y[m], pred[m])})
    return pd.DataFrame.from_records(records), estimates


def run_study(dataset: Any, optimized_tasks: list[str], config: StudyConfig | None = None,
              progress: Callable[[str], None] | None = _stderr, engine: Engine | None = None,
              task_clusters: dict[str, int] | None = None,
              curve_sets: dict[int, list[str]] | None = None) -> StudyResult:
    """Train every fold x condition model (batched), test each on its left-out subject, compare conditions.
    From the selection: `task_clusters` (each task's cluster) orders the transfer baseline's matrix,
    `curve_sets` (the task set of each K) are the curve baseline's sets."""
    config = config or StudyConfig()
    plan = plan_study(dataset, optimized_tasks, config, curve_sets)
    if progress:
        for d in plan.dropped_subjects:
            progress(f"subject {d.subject} dropped from the analysis: {d.reason}")
        progress(f"{len(plan.subjects)} folds x {len(plan.conditions)} task sets = {len(plan.jobs)} models; "
                 f"training rows per model {min(len(j.train_idx) for j in plan.jobs):,}.."
                 f"{max(len(j.train_idx) for j in plan.jobs):,}")
    pool_x = plan.pool_x()
    pool_y = plan.pool[TARGET_COLUMN].to_numpy(np.float64)
    models: list[TrainedModel | TrainedTCN] = []
    if config.model == "tcn":
        if engine is not None and (engine.name != "local" or engine.device != "cpu"):
            raise ToolchainError(f"study: the TCN trains in this process on the CPU only, not on --engine "
                                 f"{engine.name} --device {engine.device}")
        if progress:
            progress(f"TCN: {config.tcn.window}-sample window (receptive field), channels {config.tcn.channels}, "
                     f"kernel {config.tcn.kernel}, dilations {list(config.tcn.dilations)}")
        models += train_tcn_models(pool_x, pool_y, plan.history(config.tcn.window), plan.jobs, config.train,
                                   config.tcn, progress)
    else:
        models += train_models(pool_x, pool_y, plan.jobs, config.train, engine, config.models_per_task, progress)
    metrics, estimates = evaluate(plan, models)
    training = [_training_record(j, m) for j, m in zip(plan.jobs, models)]
    result = StudyResult(config=config, plan=plan, metrics=metrics, estimates=estimates, training=training,
                         fingerprint=getattr(dataset, "fingerprint", None))
    per_fold_rmse = {c: result.per_fold(c, "rmse") for c in CONDITIONS}
    result.statistics = {
        "rmse": stats.compare_conditions(per_fold_rmse, config.alpha),
        "r2": stats.compare_conditions({c: result.per_fold(c, "r2") for c in CONDITIONS}, config.alpha),
        "rmse_reduction_vs_cyclic": stats.reduction_vs(per_fold_rmse, REFERENCE_CONDITION),
    }
    _add_baselines(result, pool_x, pool_y, engine, progress, task_clusters)
    if progress:
        for c in CONDITIONS:
            r, q = stats.mean_sd(per_fold_rmse[c]), stats.mean_sd(result.per_fold(c, "r2"))
            progress(f"{c:>9}: RMSE {_fmt(r)} Nm/kg, R² {_fmt(q)}")
    return result


def _training_record(job: ModelJob, model: TrainedModel | TrainedTCN) -> dict[str, Any]:
    return {"model": job.name, "train_rows": int(len(job.train_idx)), "val_rows": int(len(job.val_idx)),
            "seed": job.seed, "best_epoch": model.best_epoch, "epochs_run": len(model.history["val_loss"]),
            "stopped_early": model.stopped_early, "best_val_mse": stats.finite_or_none(model.best_val_loss)}


def _add_baselines(result: StudyResult, pool_x: np.ndarray, pool_y: np.ndarray, engine: Engine | None,
                   progress: Callable[[str], None] | None, task_clusters: dict[str, int] | None) -> None:
    """The baselines' blocks of `result.baselines`; forward selection trains its models here (its sets are
    known only step by step), and its final models join the metrics as condition "forward"."""
    plan, config = result.plan, result.config
    baselines = parse_baselines(config.baselines)
    rmse = {c: result.per_fold(c, "rmse") for c in plan.conditions}
    r2 = {c: result.per_fold(c, "r2") for c in plan.conditions}
    if baselines.random is not None:
        randoms = [c for c in plan.conditions if c.startswith(RANDOM_PREFIX)]
        result.baselines["random"] = random_summary(randoms, [plan.condition_tasks[c] for c in randoms], rmse, r2,
                                                    baselines.random)
    if baselines.transfer:
        result.baselines["transfer"] = transfer_summary(plan.condition_tasks["all"], _transfer_rmse(result.metrics),
                                                        task_clusters)
    if baselines.curve:
        result.baselines["curve"] = curve_summary(plan.curve_conditions, plan.condition_tasks, rmse, r2)
    if baselines.forward:
        folds = forward_selection(
            plan.pool, pool_x, pool_y, [(s, plan.job(f, "all")) for f, s in enumerate(plan.subjects)],
            plan.condition_tasks["all"], len(plan.condition_tasks["optimized"]), config.split_rule, config.train,
            engine, config.models_per_task, progress)
        metrics, estimates = evaluate(plan, [f.model for f in folds], ("forward",))
        result.metrics = pd.concat([result.metrics, metrics], ignore_index=True)
        result.estimates.update(estimates)
        keep = ("forward", "optimized", "all")
        result.baselines["forward"] = forward_summary(
            folds, {c: result.per_fold(c, "rmse") for c in keep}, {c: result.per_fold(c, "r2") for c in keep},
            plan.condition_tasks["optimized"])


def _transfer_rmse(metrics: pd.DataFrame) -> dict[tuple[str, str], float]:
    """Mean over folds of the RMSE on each test task of each single-task model (folds without the task skipped)."""
    rows = metrics[metrics["condition"].str.startswith(TRANSFER_PREFIX) & (metrics["task"] != "")]
    means = rows.assign(train=rows["condition"].str.removeprefix(TRANSFER_PREFIX)).groupby(["train", "task"])["rmse"]
    return {(str(a), str(b)): float(v) for (a, b), v in means.mean().items() if np.isfinite(v)}


def _fmt(ms: dict) -> str:
    mean, sd = ms["mean"], ms["sd"]
    if mean is None:
        return "n/a"
    return f"{mean:.3f}" + ("" if sd is None or not math.isfinite(sd) else f" ± {sd:.3f}")
