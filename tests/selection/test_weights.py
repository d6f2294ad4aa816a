"""Eq. 1 (R = A/B x A/C x S/N x w) on hand-counted clusterings, and the one-task-per-cluster pick."""

from __future__ import annotations

import pandas as pd
import pytest

from toolchain.selection.printed import r_interval
from toolchain.selection.weights import pick_tasks, r_score, task_weights, top_table


def assignments(rows: list[tuple[str, str, int]]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["subject", "task", "cluster"])


# Three subjects; walk has two rows for AB01 (e.g. row_unit = "trial"), so S differs from A.
HAND_BUILT = assignments([
    ("AB01", "walk", 1), ("AB01", "walk", 1), ("AB02", "walk", 1), ("AB03", "walk", 2),
    ("AB01", "run", 1), ("AB02", "run", 2), ("AB03", "run", 2),
    ("AB01", "jump", 2), ("AB02", "jump", 2), ("AB03", "jump", 2),
])
WEIGHTS = {"walk": 1.0, "run": 0.9, "jump": 0.8}


def test_r_matches_hand_computation(study_tasks_of):
    table = task_weights(HAND_BUILT, study_tasks_of(WEIGHTS)).set_index(["cluster", "task"])
    # cluster 1: B = 4 (walk x3, run x1); cluster 2: B = 6; C(walk) = 4, C(run) = 3, C(jump) = 3; N = 3
    expected = {
        (1, "walk"): (3, 4, 4, 2, (3 / 4) * (3 / 4) * (2 / 3) * 1.0),
        (1, "run"): (1, 4, 3, 1, (1 / 4) * (1 / 3) * (1 / 3) * 0.9),
        (2, "walk"): (1, 6, 4, 1, (1 / 6) * (1 / 4) * (1 / 3) * 1.0),
        (2, "run"): (2, 6, 3, 2, (2 / 6) * (2 / 3) * (2 / 3) * 0.9),
        (2, "jump"): (3, 6, 3, 3, (3 / 6) * (3 / 3) * (3 / 3) * 0.8),
    }
    assert set(table.index) == set(expected)
    for key, (a, b, c, s, r) in expected.items():
        row = table.loc[key]
        assert (row["A"], row["B"], row["C"], row["S"], row["N"]) == (a, b, c, s, 3), key
        assert row["R"] == pytest.approx(r, rel=1e-12), key
    assert table.loc[(2, "jump"), "rank"] == 1 and table.loc[(2, "walk"), "rank"] == 3


def test_pick_takes_top_task_of_each_cluster(study_tasks_of):
    pick = pick_tasks(task_weights(HAND_BUILT, study_tasks_of(WEIGHTS)))
    assert pick.selected_tasks == ["walk", "jump"]
    assert pick.per_cluster == {1: "walk", 2: "jump"}
    assert pick.notes == []


def test_later_cluster_takes_next_best_when_top_task_is_taken(study_tasks_of):
    # walk tops both clusters: 3 of 4 rows in cluster 1 and 3 of 5 rows in cluster 2
    rows = [(f"AB{i:02d}", "walk", 1) for i in range(1, 4)] + [("AB01", "stairs", 1)]
    rows += [(f"AB{i:02d}", "walk", 2) for i in range(4, 7)] + [("AB02", "lunge", 2), ("AB03", "lunge", 2)]
    table = task_weights(assignments(rows), study_tasks_of({"walk": 1.0, "stairs": 1.0, "lunge": 0.9}))
    assert table.loc[table["cluster"] == 2].iloc[0]["task"] == "walk"
    pick = pick_tasks(table)
    assert pick.selected_tasks == ["walk", "lunge"]
    assert len(pick.notes) == 1
    assert "cluster 2" in pick.notes[0] and "walk" in pick.notes[0] and "cluster 1" in pick.notes[0]
    assert "lunge" in pick.notes[0]


def test_cluster_with_only_taken_tasks_adds_none(study_tasks_of):
    rows = [("AB01", "walk", 1), ("AB02", "walk", 1), ("AB03", "walk", 2)]
    pick = pick_tasks(task_weights(assignments(rows), study_tasks_of({"walk": 1.0})))
    assert pick.selected_tasks == ["walk"]
    assert pick.per_cluster == {1: "walk", 2: None}
    assert "adds no task" in pick.notes[0]


def test_ties_in_r_break_by_catalog_order(study_tasks_of):
    rows = [("AB01", "b", 1), ("AB01", "a", 1)]
    table = task_weights(assignments(rows), study_tasks_of({"b": 1.0, "a": 1.0}))
    assert table["task"].tolist() == ["b", "a"]


def test_ties_equal_as_fractions_break_by_catalog_order_not_rounding(study_tasks_of):
    # cluster 1 (B = 12, N = 5): p has R = 2/12 * 2/3 * 2/5 * 0.9, q has R = 3/12 * 3/3 * 1/5 * 0.8;
    # both are 1/25 exactly, but the float products differ in the last bit
    rows = [("AB01", "p", 1), ("AB02", "p", 1), ("AB04", "p", 2)] + [("AB03", "q", 1)] * 3
    rows += [(f"AB0{i}", "f", 1) for i in (1, 2, 3, 4, 5, 1, 2)]
    table = task_weights(assignments(rows), study_tasks_of({"p": 0.9, "q": 0.8, "f": 0.01}))
    first = table.loc[table["cluster"] == 1]
    assert first["R"].iloc[0] == pytest.approx(0.04) and first["R"].iloc[1] == pytest.approx(0.04)
    assert (2 / 12) * (2 / 3) * (2 / 5) * 0.9 != (3 / 12) * (3 / 3) * (1 / 5) * 0.8
    assert first["task"].tolist() == ["p", "q", "f"]


def test_top_table_keeps_top_n_per_cluster(study_tasks_of):
    table = task_weights(HAND_BUILT, study_tasks_of(WEIGHTS))
    top = top_table(table, 2)
    assert top.groupby("cluster").size().to_dict() == {1: 2, 2: 2}
    assert list(top.columns) == ["cluster", "rank", "task", "A", "B", "C", "S", "N", "A/B", "A/C", "S/N", "w", "R"]


# Rows printed the way the paper's Table 1 prints them (factors to 3 decimals, N = 11), from counts
# chosen here, so that the check also runs on counts it knows; the paper's own 24 printed rows go
# through the same interval check in test_table1.py.
PRINTED_FROM_COUNTS = [
    (7, 19, 11, 7, 11, 1.0), (3, 13, 11, 3, 11, 0.9), (10, 27, 12, 9, 11, 0.8), (1, 31, 11, 1, 11, 0.9),
    (11, 40, 22, 10, 11, 1.0), (2, 9, 24, 2, 11, 0.8),
]


@pytest.mark.parametrize("counts", PRINTED_FROM_COUNTS)
def test_eq1_lands_in_the_interval_its_rounded_factors_allow(counts):
    a, b, c, s, n, w = counts
    printed = [round(x, 3) for x in (a / b, a / c, s / n)]
    lo, hi = r_interval(*printed, w)
    assert lo <= r_score(*printed, w) <= hi
    assert lo <= r_score(a / b, a / c, s / n, w) <= hi
    # the interval is tight enough to catch a formula that drops a factor below 1
    for dropped in range(3):
        factors = [a / b, a / c, s / n]
        if round(factors[dropped], 3) < 0.99:
            factors[dropped] = 1.0
            assert not lo <= r_score(*factors, w) <= hi
