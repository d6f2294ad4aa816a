"""The paper's subject rule: a subject with too few cyclic-task trials leaves the analysis as a whole.

The paper drops one of its 12 subjects "for insufficient cyclic task trials", so the task weights use
N = 11 and the study has 11 folds. Here a subject is dropped when its trials of cyclic study tasks
(distinct trial folders with samples) number fewer than `share` x the median subject's; the selection
stage (matrix M, N in S/N) and the study (its folds and training pools) apply the same rule to the same
samples, so they drop the same subjects, and both record them with the reason.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from toolchain.errors import ToolchainError


@dataclass(frozen=True)
class DroppedSubject:
    subject: str
    cyclic_trials: int
    required: int
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_share(share: float, where: str) -> None:
    if not 0.0 <= float(share) <= 1.0:
        raise ToolchainError(f"{where}: min_cyclic_trial_share must be within 0..1 (0 = keep every subject), "
                             f"got {share}")


def too_few_cyclic_trials(samples: pd.DataFrame, cyclic_tasks: list[str], share: float) -> list[DroppedSubject]:
    """The subjects whose cyclic-task trials are fewer than `share` x the median subject's (0 = none)."""
    subjects = sorted(str(s) for s in pd.unique(samples["subject"]))
    if share <= 0 or not subjects:
        return []
    trials = samples.loc[samples["task"].astype(str).isin(cyclic_tasks), ["subject", "trial"]].astype(str)
    counts = trials.drop_duplicates().groupby("subject")["trial"].nunique().reindex(subjects, fill_value=0)
    required = math.ceil(share * float(np.median(counts.to_numpy())))
    return [DroppedSubject(subject, int(n), required,
                           f"{int(n)} trials of cyclic study tasks, fewer than min_cyclic_trial_share={share} of "
                           f"the median subject's {float(np.median(counts.to_numpy())):g} ({required})")
            for subject, n in counts.items() if n < required]
