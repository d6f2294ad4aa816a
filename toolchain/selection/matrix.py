"""Matrix M: one row per subject x task, the cycle-averaged signals of that subject's cycles of that task.

Input: the tidy sample table and cycle table of `toolchain.data` (columns of `toolchain.data.schema`),
the study tasks and a `SelectionConfig`. Output: `FeatureMatrix` with M (rows x len(signals)*n_points),
a table saying which subject and task each row is and how many cycles it averages, and the rows and
subjects that were left out, each with its reason.

Each cycle [start, end] (seconds) of each chosen side is resampled by linear interpolation at
`n_points` equally spaced instants from start to end; a row is the mean over its cycles. A cycle is
invalid when it lies outside its trial's samples, has fewer than two samples, or touches a NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from toolchain.data.schema import CYCLE_COLUMNS
from toolchain.errors import ToolchainError
from toolchain.selection.catalog import StudyTasks
from toolchain.selection.config import SelectionConfig

_TRIAL_KEY = ["subject", "task", "trial", "side"]


@dataclass
class FeatureMatrix:
    """M and its bookkeeping. `rows` has subject, task, (trial,) n_cycles; row i of `values` is row i."""

    values: np.ndarray
    rows: pd.DataFrame
    feature_names: list[str]
    excluded_rows: pd.DataFrame  # subject, task, (trial,) n_cycles, reason
    excluded_subjects: list[dict[str, object]]  # subject, reason and the counts of its rule (see select.py)

    @property
    def subjects(self) -> list[str]:
        return sorted(self.rows["subject"].unique().tolist())


def _require_columns(frame: pd.DataFrame, needed: list[str], what: str) -> None:
    missing = [c for c in needed if c not in frame.columns]
    if missing:
        raise ToolchainError(
            f"dataset {what}: missing column(s) {', '.join(missing)}; load the data with "
            f"toolchain.data.load_dataset so the table has the schema's columns"
        )


def _cycle_curves(
    samples: pd.DataFrame, cycles: pd.DataFrame, config: SelectionConfig
) -> tuple[pd.DataFrame, np.ndarray]:
    """Resample every cycle; returns the cycle table with a `valid` column and curves [n_cycles, F]."""
    signals = list(config.signals)
    n_points = config.n_points
    curves = np.full((len(cycles), len(signals) * n_points), np.nan)
    valid = np.zeros(len(cycles), dtype=bool)
    cycles = cycles.reset_index(drop=True)
    starts, ends = cycles["start"].to_numpy(dtype=float), cycles["end"].to_numpy(dtype=float)
    cycle_groups = cycles.groupby(_TRIAL_KEY, sort=False).indices
    for key, trial in samples.groupby(_TRIAL_KEY, sort=False, observed=True):
        index = cycle_groups.get(tuple(str(k) for k in key))
        if index is None:
            continue
        trial = trial.sort_values("time", kind="stable")
        t = trial["time"].to_numpy(dtype=float)
        v = trial[signals].to_numpy(dtype=float)
        for i in index:
            start, end = starts[i], ends[i]
            lo, hi = np.searchsorted(t, [start, end])
            lo = max(lo - 1, 0)
            hi = min(hi + 1, len(t))
            # the cycle must lie within the samples (no extrapolation) and span two or more of them
            if not (end > start and start >= t[0] and end <= t[-1] and hi - lo >= 2):
                continue
            window = v[lo:hi]
            if not np.isfinite(window).all():
                continue
            grid = np.linspace(start, end, n_points)
            curves[i] = np.concatenate([np.interp(grid, t[lo:hi], window[:, s]) for s in range(len(signals))])
            valid[i] = True
    cycles = cycles.assign(valid=valid)
    return cycles, curves


def build_matrix(
    samples: pd.DataFrame, cycles: pd.DataFrame, tasks: StudyTasks, config: SelectionConfig
) -> FeatureMatrix:
    """Matrix M of the study tasks in `samples`/`cycles` (see the module docstring)."""
    _require_columns(samples, ["subject", "task", "trial", "side", "time", *config.signals], "samples")
    _require_columns(cycles, list(CYCLE_COLUMNS), "cycles")
    row_key = ["subject", "task"] + (["trial"] if config.row_unit == "trial" else [])

    in_study = samples["task"].isin(tasks.names) & samples["side"].isin(config.sides)
    samples = samples.loc[in_study, ["subject", "task", "trial", "side", "time", *config.signals]]
    if samples.empty:
        raise ToolchainError(
            f"dataset samples: no rows of a study task ({', '.join(tasks.names)}) on side(s) "
            f"{', '.join(config.sides)}; check the data folder and the [selection] sides"
        )
    cycles = cycles.loc[cycles["task"].isin(tasks.names) & cycles["side"].isin(config.sides)]
    # plain strings from here on: the loader's categoricals would order rows by category, not by name
    cycles = cycles.astype({c: str for c in _TRIAL_KEY})
    cycles, curves = _cycle_curves(samples, cycles, config)

    # every subject x task (x trial) that has samples is a candidate row, with or without cycles
    candidates = samples[row_key].drop_duplicates().astype(str)
    counted = (cycles.assign(n=1, n_valid=cycles["valid"].astype(int))
               .groupby(row_key, sort=False)[["n", "n_valid"]].sum())
    candidates = candidates.merge(counted.reset_index(), on=row_key, how="left").fillna({"n": 0, "n_valid": 0})
    candidates = candidates.astype({"n": int, "n_valid": int})

    too_few = candidates["n_valid"] < config.min_cycles
    excluded = candidates.loc[too_few].copy()
    excluded["reason"] = [
        f"{nv} valid of {n} cycles, fewer than min_cycles={config.min_cycles}"
        for nv, n in zip(excluded["n_valid"], excluded["n"])
    ]
    kept = candidates.loc[~too_few]

    # subjects covering too few of the study tasks present in the data leave M entirely
    tasks_present = [t for t in tasks.names if t in set(kept["task"])]
    coverage = kept.groupby("subject")["task"].nunique()
    needed = int(np.ceil(config.min_task_coverage * len(tasks_present)))
    dropped_subjects = []
    for subject in sorted(candidates["subject"].unique()):
        covered = int(coverage.get(subject, 0))
        if covered == 0:
            reason = f"no study task with {config.min_cycles} or more valid cycles (min_cycles)"
        elif covered < needed:
            reason = (f"valid rows for {covered} of {len(tasks_present)} study tasks, fewer than "
                      f"min_task_coverage={config.min_task_coverage} requires ({needed})")
        else:
            continue
        dropped_subjects.append({"subject": subject, "tasks_covered": covered, "tasks_needed": needed,
                                 "reason": reason})
    dropped_names = {d["subject"] for d in dropped_subjects}
    kept = kept.loc[~kept["subject"].isin(dropped_names)]
    if kept.empty:
        raise ToolchainError(
            f"dataset: no subject x task has {config.min_cycles} or more valid cycles; lower "
            f"[selection] min_cycles or check the cycle table (toolchain cycles)"
        )

    kept = kept.assign(_order=kept["task"].map(tasks.order)).sort_values(["_order", *row_key], kind="stable")
    valid_cycles = cycles.loc[cycles["valid"]]
    row_of_cycle = valid_cycles.groupby(row_key, sort=False).indices
    values = np.vstack([curves[valid_cycles.index[row_of_cycle[tuple(r)]]].mean(axis=0)
                        for r in kept[row_key].itertuples(index=False)])
    rows = kept[row_key].assign(n_cycles=kept["n_valid"].to_numpy()).reset_index(drop=True)
    excluded = excluded.assign(_order=excluded["task"].map(tasks.order)).sort_values(["_order", *row_key])
    excluded = excluded[row_key + ["n_valid", "reason"]].rename(columns={"n_valid": "n_cycles"}).reset_index(drop=True)
    names = [f"{s}[{p}]" for s in config.signals for p in range(config.n_points)]
    return FeatureMatrix(values=values, rows=rows, feature_names=names,
                         excluded_rows=excluded, excluded_subjects=dropped_subjects)
