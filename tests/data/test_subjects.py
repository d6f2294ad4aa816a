"""The paper's subject rule: a subject with too few cyclic-task trials leaves selection and study alike."""

from __future__ import annotations

import dataclasses

import pytest

from toolchain.data.subjects import too_few_cyclic_trials
from toolchain.errors import ToolchainError
from toolchain.selection import SelectionConfig, select_tasks
from toolchain.training import StudyConfig, run_study
from toolchain.training.study import plan_study
from toolchain.training.summary import summary_markdown

TASKS = ["normal_walk", "stairs_up", "sit_to_stand"]


@pytest.fixture(scope="module")
def one_short(quick_dataset):
    """The quick twin with all but one of AB02's cyclic-task trials removed."""
    samples, cycles = quick_dataset.samples, quick_dataset.cycles
    cyclic = quick_dataset.catalog.cyclic_tasks()
    keep_trial = str(samples.loc[(samples["subject"] == "AB02") & samples["task"].isin(cyclic), "trial"].iloc[0])

    def without(table):
        gone = (table["subject"].astype(str) == "AB02") & table["task"].astype(str).isin(cyclic) \
            & (table["trial"].astype(str) != keep_trial)
        return table[~gone.to_numpy()].reset_index(drop=True)

    return dataclasses.replace(quick_dataset, samples=without(samples), cycles=without(cycles))


def test_the_short_subject_is_found(quick_dataset, one_short) -> None:
    cyclic = quick_dataset.catalog.cyclic_tasks()
    assert too_few_cyclic_trials(quick_dataset.samples, cyclic, 0.5) == []
    dropped = too_few_cyclic_trials(one_short.samples, cyclic, 0.5)
    assert [(d.subject, d.cyclic_trials, d.required) for d in dropped] == [("AB02", 1, 4)]  # median 8 -> 4
    assert too_few_cyclic_trials(one_short.samples, cyclic, 0.0) == []


def test_selection_drops_it_and_n_follows(quick_dataset, one_short) -> None:
    config = SelectionConfig(k_max=4, n_init=4)
    full, short = select_tasks(quick_dataset, config), select_tasks(one_short, config)
    assert "AB02" in full.matrix.subjects and "AB02" not in short.matrix.subjects
    assert set(short.weights["N"]) == {len(full.matrix.subjects) - 1}
    doc = short.to_json()
    excluded = {d["subject"]: d for d in doc["matrix"]["excluded_subjects"]}
    assert excluded["AB02"]["rule"] == "min_cyclic_trial_share" and "cyclic" in excluded["AB02"]["reason"]
    assert doc["matrix"]["n_subjects"] == len(full.matrix.subjects) - 1


def test_study_drops_it_and_the_folds_follow(quick_dataset, one_short) -> None:
    config = StudyConfig().quick()
    full, short = plan_study(quick_dataset, TASKS, config), plan_study(one_short, TASKS, config)
    assert len(short.subjects) == len(full.subjects) - 1 and "AB02" not in short.subjects
    assert "AB02" not in set(short.pool["subject"].astype(str))  # out of every training pool too
    assert len(short.jobs) == len(full.jobs) - 3
    result = run_study(one_short, TASKS, dataclasses.replace(config, folds=2), progress=None)
    dropped = result.to_json()["dropped_subjects"]
    assert [d["subject"] for d in dropped] == ["AB02"] and dropped[0]["required"] == 4
    assert "Dropped from the analysis: AB02" in summary_markdown(result.to_json(), [])


def test_share_outside_0_1_is_named() -> None:
    with pytest.raises(ToolchainError, match="min_cyclic_trial_share must be within 0..1"):
        SelectionConfig(min_cyclic_trial_share=1.5)
    with pytest.raises(ToolchainError, match="study config: min_cyclic_trial_share"):
        StudyConfig(min_cyclic_trial_share=-0.1)
