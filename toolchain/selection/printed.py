"""A printed task-weight table (the paper's Table 1 or any in its columns) checked against Eq. 1 and
against a published selection.

In: a CSV with columns cluster, task, a_over_b, a_over_c, s_over_n (S/N; the paper prints S/11), w, r,
as printed (factors rounded to 3 decimals, R to 5), and optionally the published selected tasks.
Out: a `PrintedCheck`: per row the interval of R its rounded factors allow and whether the printed R
lies in it; the toolchain's own pick on the printed R (`weights.pick_tasks`: top R per cluster, a task
taken by an earlier cluster passed over); and each cluster where that pick and the published selection
disagree.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from toolchain.errors import ToolchainError
from toolchain.selection.weights import pick_tasks, r_score

FACTOR_DECIMALS = 3  # the printed factors' rounding
R_DECIMALS = 5       # the printed R's rounding
COLUMNS = ("cluster", "task", "a_over_b", "a_over_c", "s_over_n", "w", "r")
ALIASES = {"s_over_11": "s_over_n"}  # the paper's column name


def task_key(name: str) -> str:
    """A task name as the catalog spells it: 'Tire Run' -> 'tire_run'."""
    return "_".join(str(name).strip().lower().replace("-", " ").split())


@dataclass(frozen=True)
class RowCheck:
    cluster: int
    task: str            # catalog spelling
    r: float             # as printed
    low: float           # R's range over all factors that round to the printed ones
    high: float

    @property
    def consistent(self) -> bool:
        slack = 0.5 * 10.0 ** -R_DECIMALS  # the printed R is itself rounded
        return self.low - slack <= self.r <= self.high + slack


@dataclass(frozen=True)
class Disagreement:
    cluster: int
    top_task: str               # the toolchain's pick on the printed R
    top_r: float
    published: tuple[str, ...]  # published tasks printed in this cluster (with their R)
    published_r: tuple[float, ...]

    def describe(self) -> str:
        theirs = ", ".join(f"{t} (R {r:.5f})" for t, r in zip(self.published, self.published_r)) or "none of its rows"
        return (f"cluster {self.cluster}: top R per cluster picks {self.top_task} (R {self.top_r:.5f}); "
                f"the published selection has {theirs}")


@dataclass(frozen=True)
class PrintedCheck:
    rows: list[RowCheck]
    picked: list[str]                 # the toolchain's rule on the printed R, in cluster order
    published: list[str] | None
    disagreements: list[Disagreement]

    @property
    def inconsistent(self) -> list[RowCheck]:
        return [row for row in self.rows if not row.consistent]


def r_interval(a_over_b: float, a_over_c: float, s_over_n: float, w: float) -> tuple[float, float]:
    """The range of Eq. 1 over all factors that round to the printed ones (w is exact); the factors are
    positive, so R is monotone in each and the range is the product of the bounds."""
    half = 0.5 * 10.0 ** -FACTOR_DECIMALS
    (ab_lo, ab_hi), (ac_lo, ac_hi), (sn_lo, sn_hi) = ((max(f - half, 0.0), f + half)
                                                      for f in (a_over_b, a_over_c, s_over_n))
    return float(r_score(ab_lo, ac_lo, sn_lo, w)), float(r_score(ab_hi, ac_hi, sn_hi, w))


def read_printed_table(path: Path) -> pd.DataFrame:
    """The table with the columns of `COLUMNS`, tasks in catalog spelling; errors name the file and column."""
    try:
        table = pd.read_csv(path).rename(columns=ALIASES)
    except FileNotFoundError:
        raise ToolchainError(f"{path}: no such file") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ToolchainError(f"{path}: not a readable CSV ({exc})") from None
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing:
        raise ToolchainError(f"{path}: missing column(s) {', '.join(missing)}; expected {', '.join(COLUMNS)} "
                             "(s_over_11 is read as s_over_n)")
    for column in COLUMNS[2:]:
        values = pd.to_numeric(table[column], errors="coerce")
        bad = table.index[values.isna() | (values < 0)].tolist()
        if bad:
            raise ToolchainError(f"{path}: column {column}: not a number >= 0 in data row(s) "
                                 f"{', '.join(str(i + 1) for i in bad[:5])}")
        table[column] = values.astype(float)
    cluster = pd.to_numeric(table["cluster"], errors="coerce")
    if cluster.isna().any() or (cluster != cluster.round()).any():
        raise ToolchainError(f"{path}: column cluster: integers expected")
    table["cluster"] = cluster.astype(int)
    table["task"] = table["task"].map(task_key)
    return table[list(COLUMNS)]


def check_printed_table(table: pd.DataFrame, published: list[str] | None = None) -> PrintedCheck:
    """Eq. 1 per row, the toolchain's pick on the printed R, and where it differs from `published`."""
    rows = [RowCheck(int(r.cluster), str(r.task), float(r.r), *r_interval(r.a_over_b, r.a_over_c, r.s_over_n, r.w))
            for r in table.itertuples(index=False)]
    ranked = table.assign(rank=table.groupby("cluster")["r"].rank(ascending=False, method="first").astype(int))
    pick = pick_tasks(ranked)
    chosen = {c: t for c, t in pick.per_cluster.items() if t is not None}
    published_keys = [task_key(t) for t in published or []]
    printed_r = {(int(r.cluster), str(r.task)): float(r.r) for r in table.itertuples(index=False)}
    disagreements = []
    for cluster, task in sorted(chosen.items()) if published is not None else []:
        if task not in published_keys:
            theirs = [t for c, t in printed_r if c == cluster and t in published_keys]
            disagreements.append(Disagreement(cluster, task, printed_r[cluster, task], tuple(theirs),
                                              tuple(printed_r[cluster, t] for t in theirs)))
    return PrintedCheck(rows=rows, picked=pick.selected_tasks,
                        published=published_keys if published is not None else None, disagreements=disagreements)
