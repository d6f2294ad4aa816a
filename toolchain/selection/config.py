"""`SelectionConfig`: the `[selection]` table of a toolchain TOML file, with its checks.

Every choice the task-set optimization makes is here, so that a run is reproducible from its config
alone (the seed included).
"""

from __future__ import annotations

from dataclasses import dataclass

from toolchain.data.schema import SIDES
from toolchain.data.subjects import check_share
from toolchain.errors import ToolchainError
from toolchain.interface import INPUT_COLUMNS, TARGET_COLUMN

SCALINGS = ("standard", "signal", "none")
ROW_UNITS = ("task", "trial")
_SIGNAL_COLUMNS = set(INPUT_COLUMNS) | {TARGET_COLUMN}


@dataclass(frozen=True)
class SelectionConfig:
    """Options of `select_tasks`.

    signals          sample-table columns averaged over cycles and concatenated into one row of M
    n_points         points each cycle is linearly interpolated to (101 = 0..100 % of the cycle)
    sides            sides whose cycles go into a row: ("l", "r") pools both hips' cycles of that
                     subject and task (default); ("r",) uses the right side only, as the paper does
    row_unit         "task": one row per subject x task (the paper's M); "trial": one row per
                     subject x trial folder, e.g. each walking speed its own row
    min_cycles       a row needs at least this many valid cycles, else it is left out and reported
    min_task_coverage  a subject whose valid rows cover less than this fraction of the study tasks
                     found in the data is left out of M entirely (the paper drops one subject with
                     too few cyclic trials, so N = 11)
    min_cyclic_trial_share  the paper's subject rule (`toolchain.data.subjects`): a subject with fewer
                     cyclic-task trials than this share of the median subject's leaves the analysis
                     (M, N, and the study's folds); 0 keeps every subject
    scaling          "standard": z-score every column of M (scikit-learn StandardScaler);
                     "signal": divide each signal's block by that signal's overall standard
                     deviation, keeping the shape within a signal; "none": raw SI units
    variance_threshold  keep the fewest principal components whose cumulative explained variance
                     reaches this fraction
    k_min, k_max     range of K for k-means; K = the best mean silhouette score (ties: smaller K)
    n_init           k-means initialisations per K (the best inertia is kept)
    seed             seeds k-means
    top_n            tasks per cluster in table1.csv
    ellipsoid_confidence  coverage of the per-cluster confidence ellipsoids in the figures
    """

    signals: tuple[str, ...] = ("hip_angle", "hip_velocity", "hip_moment")
    n_points: int = 101
    sides: tuple[str, ...] = ("l", "r")
    row_unit: str = "task"
    min_cycles: int = 3
    min_task_coverage: float = 0.5
    min_cyclic_trial_share: float = 0.5
    scaling: str = "standard"
    variance_threshold: float = 0.70
    k_min: int = 2
    k_max: int = 15
    n_init: int = 20
    seed: int = 0
    top_n: int = 3
    ellipsoid_confidence: float = 0.99

    def __post_init__(self) -> None:
        where = "selection config"
        if not self.signals or any(s not in _SIGNAL_COLUMNS for s in self.signals):
            raise ToolchainError(
                f"{where}: signals {list(self.signals)} must be non-empty sample-table columns, "
                f"e.g. hip_angle, hip_velocity, {TARGET_COLUMN}"
            )
        if len(set(self.signals)) != len(self.signals):
            raise ToolchainError(f"{where}: signals {list(self.signals)} repeat a column; list each once")
        if not self.sides or any(s not in SIDES for s in self.sides):
            raise ToolchainError(f"{where}: sides {list(self.sides)} must be a non-empty subset of {list(SIDES)}")
        if self.row_unit not in ROW_UNITS:
            raise ToolchainError(f"{where}: row_unit {self.row_unit!r} must be one of {list(ROW_UNITS)}")
        if self.scaling not in SCALINGS:
            raise ToolchainError(f"{where}: scaling {self.scaling!r} must be one of {list(SCALINGS)}")
        if not isinstance(self.n_points, int) or self.n_points < 2:
            raise ToolchainError(f"{where}: n_points must be an integer >= 2, got {self.n_points!r}")
        if not isinstance(self.min_cycles, int) or self.min_cycles < 1:
            raise ToolchainError(f"{where}: min_cycles must be an integer >= 1, got {self.min_cycles!r}")
        check_share(self.min_cyclic_trial_share, where)
        if not 0.0 <= self.min_task_coverage <= 1.0:
            raise ToolchainError(f"{where}: min_task_coverage must lie in [0, 1], got {self.min_task_coverage}")
        if not 0.0 < self.variance_threshold <= 1.0:
            raise ToolchainError(
                f"{where}: variance_threshold must lie in (0, 1], got {self.variance_threshold}"
            )
        if not (isinstance(self.k_min, int) and isinstance(self.k_max, int) and 2 <= self.k_min <= self.k_max):
            raise ToolchainError(
                f"{where}: need integers 2 <= k_min <= k_max, got k_min={self.k_min!r}, k_max={self.k_max!r}"
            )
        if not isinstance(self.n_init, int) or self.n_init < 1:
            raise ToolchainError(f"{where}: n_init must be an integer >= 1, got {self.n_init!r}")
        if not isinstance(self.seed, int):
            raise ToolchainError(f"{where}: seed must be an integer, got {self.seed!r}")
        if not isinstance(self.top_n, int) or self.top_n < 1:
            raise ToolchainError(f"{where}: top_n must be an integer >= 1, got {self.top_n!r}")
        if not 0.0 < self.ellipsoid_confidence < 1.0:
            raise ToolchainError(
                f"{where}: ellipsoid_confidence must lie in (0, 1), got {self.ellipsoid_confidence}"
            )
