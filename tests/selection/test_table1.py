"""The paper's Table 1 as printed (all 24 rows) against Eq. 1, the catalog's weights and the selection rule."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from toolchain import cli
from toolchain.data import load_catalog
from toolchain.errors import ToolchainError
from toolchain.selection.catalog import study_tasks
from toolchain.selection.printed import check_printed_table, r_interval, read_printed_table

PUBLISHED = ["normal walk", "stairs up", "stairs down", "lunges", "jump", "cutting", "sit to stand", "lift weight"]
FACTORS = ("a_over_b", "a_over_c", "s_over_n")


def test_every_printed_row_follows_eq1(paper_table1) -> None:
    table = read_printed_table(paper_table1)
    assert len(table) == 24 and sorted(table["cluster"].unique()) == list(range(1, 9))
    check = check_printed_table(table)
    assert not check.inconsistent, [f"{r.cluster} {r.task}" for r in check.inconsistent]


@pytest.mark.parametrize("mutant", ["drop a_over_b", "drop a_over_c", "drop s_over_n", "drop w",
                                    "a_over_c for a_over_b", "a_over_b for a_over_c", "a_over_b for s_over_n"])
def test_a_formula_with_a_factor_dropped_or_swapped_is_caught(paper_table1, mutant: str) -> None:
    table = read_printed_table(paper_table1)
    caught = 0
    for row in table.itertuples(index=False):
        f = {name: getattr(row, name) for name in (*FACTORS, "w")}
        if mutant.startswith("drop "):
            f[mutant.split()[1]] = 1.0
        else:
            used, _, replaced = mutant.split()
            f[replaced] = f[used]
        r = f["a_over_b"] * f["a_over_c"] * f["s_over_n"] * f["w"]
        low, high = r_interval(row.a_over_b, row.a_over_c, row.s_over_n, row.w)
        caught += not (low - 5e-6 <= r <= high + 5e-6) or not np.isclose(r, row.r, rtol=0, atol=5e-6)
    assert caught >= 12, f"{mutant}: only {caught} of 24 rows tell it from Eq. 1"


def test_an_altered_printed_factor_is_reported(paper_table1, tmp_path) -> None:
    table = pd.read_csv(paper_table1)
    table.loc[5, "a_over_c"] = round(table.loc[5, "a_over_c"] * 0.8, 3)
    altered = tmp_path / "table1.csv"
    table.to_csv(altered, index=False)
    check = check_printed_table(read_printed_table(altered))
    assert [(r.cluster, r.task) for r in check.inconsistent] == [(int(table.loc[5, "cluster"]),
                                                                   table.loc[5, "task"].lower().replace(" ", "_"))]


def test_printed_weights_are_the_catalogs(paper_table1) -> None:
    tasks = study_tasks(load_catalog())
    for row in read_printed_table(paper_table1).itertuples(index=False):
        assert tasks.weight(row.task) == pytest.approx(row.w), row.task


def test_the_rule_on_the_printed_table_picks_tire_run_where_the_paper_picked_lunges(paper_table1) -> None:
    check = check_printed_table(read_printed_table(paper_table1), PUBLISHED)
    assert check.picked[0] == "tire_run" and "lunges" not in check.picked
    assert [(d.cluster, d.top_task, d.published) for d in check.disagreements] == [(1, "tire_run", ("lunges",))]
    assert check.disagreements[0].top_r == pytest.approx(0.110) and check.disagreements[0].published_r == (0.0728,)


def test_check_table_command(paper_table1, tmp_path, capsys) -> None:
    assert cli.main(["select-tasks", "--check-table", str(paper_table1), "--published", ",".join(PUBLISHED)]) == 0
    out = capsys.readouterr().out
    assert "24 of 24" in out and "cluster 1: top R per cluster picks tire_run (R 0.11000)" in out
    bad = tmp_path / "bad.csv"
    pd.read_csv(paper_table1).assign(r=lambda t: t["r"] * 1.5).to_csv(bad, index=False)
    assert cli.main(["select-tasks", "--check-table", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "0 of 24" in out and "outside" in out
    assert cli.main(["select-tasks", "--published", "lunges"]) == 2  # a user error, named
    assert "--published goes with --check-table" in capsys.readouterr().err


def test_a_malformed_table_names_file_and_column(tmp_path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("cluster,task,a_over_b,a_over_c,w,r\n1,Lunges,0.1,0.2,0.9,0.01\n")
    with pytest.raises(ToolchainError, match=r"t\.csv: missing column\(s\) s_over_n"):
        read_printed_table(path)
    path.write_text("cluster,task,a_over_b,a_over_c,s_over_11,w,r\n1,Lunges,x,0.2,1,0.9,0.01\n")
    with pytest.raises(ToolchainError, match="column a_over_b: not a number >= 0 in data row.s. 1"):
        read_printed_table(path)
