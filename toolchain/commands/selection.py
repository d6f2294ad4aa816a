"""`toolchain select-tasks --data DIR --out OUT [--config FILE]`: the optimized task set.
`toolchain select-tasks --check-table TABLE.csv [--published TASKS]`: a printed task-weight table
(e.g. the paper's Table 1) against Eq. 1 and against a published selection; exit 1 when a printed R
does not follow from its printed factors.

Reads the dataset at DIR, runs `toolchain.selection.select_tasks` with the `[selection]` table of FILE
over the defaults, and writes OUT/selection/ (task_selection.json, table1.csv, figures, manifest.json)
all or nothing. Prints K, the variance kept and the selected tasks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from toolchain.selection import SelectionResult


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "select-tasks",
        help="choose the optimized task set (PCA, silhouette k-means, task weights R)",
        description="Task-set optimization of An et al.: matrix M of cycle-averaged hip angle, velocity "
                    "and moment, PCA, k-means with K by silhouette, Eq. 1 task weights. "
                    "Writes OUT/selection/.",
    )
    parser.add_argument("--data", type=Path, default=None, help="dataset root (ProcessedData layout)")
    parser.add_argument("--out", type=Path, default=None, help="artifacts folder; writes OUT/selection/")
    parser.add_argument("--config", type=Path, default=None, help="TOML file with a [selection] table")
    parser.add_argument("--check-table", type=Path, default=None, metavar="TABLE.csv",
                        help="instead of selecting: check a printed table (columns cluster, task, a_over_b, "
                             "a_over_c, s_over_n or s_over_11, w, r) against Eq. 1 and the top-R-per-cluster rule")
    parser.add_argument("--published", default=None, metavar="TASKS",
                        help="with --check-table: the published selection, comma-separated (e.g. 'normal walk,"
                             "stairs up,...'): report each cluster where the rule picks a task it does not have")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from toolchain.artifacts import staged_output, write_manifest
    from toolchain.config import load_section, to_dict
    from toolchain.data import load_dataset
    from toolchain.errors import ToolchainError
    from toolchain.layout import ArtifactLayout
    from toolchain.selection import SelectionConfig, select_tasks

    if args.check_table is not None:
        return check_table(args.check_table, args.published)
    if args.published is not None:
        raise ToolchainError("--published goes with --check-table")
    if args.data is None or args.out is None:
        raise ToolchainError("select-tasks needs --data DIR and --out OUT (or --check-table TABLE.csv)")
    config = load_section(SelectionConfig, args.config, "selection")
    print(f"select-tasks: reading {args.data}", file=sys.stderr)
    dataset = load_dataset(args.data)
    print(f"select-tasks: matrix M, PCA and k-means for K = {config.k_min}..{config.k_max} "
          f"({len(dataset.samples):,} samples, {len(dataset.cycles):,} cycles)", file=sys.stderr)
    result = select_tasks(dataset, config)
    print("select-tasks: writing artifacts and figures", file=sys.stderr)
    final = ArtifactLayout(args.out).selection
    with staged_output(final) as folder:
        result.write(folder)
        write_manifest(folder, stage="selection", config=to_dict(config),
                       inputs={"data": str(args.data), "data_fingerprint": getattr(dataset, "fingerprint", None),
                               "config_file": str(args.config) if args.config else None})
    print(format_summary(result))
    print(f"wrote {final}")
    return 0


def check_table(path: Path, published: str | None) -> int:
    """Print the Eq. 1 check of every printed row, the rule's pick and its disagreements with `published`."""
    from toolchain.selection.printed import check_printed_table, read_printed_table

    tasks = [t for t in published.split(",") if t.strip()] if published is not None else None
    check = check_printed_table(read_printed_table(path), tasks)
    print(f"{path}: {len(check.rows)} rows; Eq. 1 R = (A/B)(A/C)(S/N)w within the rounding of the printed factors: "
          f"{len(check.rows) - len(check.inconsistent)} of {len(check.rows)}")
    for row in check.inconsistent:
        print(f"  row cluster {row.cluster} {row.task}: printed R {row.r:.5f} outside [{row.low:.5f}, {row.high:.5f}]")
    print(f"top R per cluster (a task taken by an earlier cluster passed over): {', '.join(check.picked)}")
    if check.published is not None:
        if check.disagreements:
            for d in check.disagreements:
                print(f"  {d.describe()}")
        else:
            print("  the published selection agrees in every cluster")
    return 1 if check.inconsistent else 0


def format_summary(result: SelectionResult) -> str:
    """K, variance kept and the selected tasks as a plain-text table."""
    c = result.clustering
    lines = [
        f"M: {len(result.matrix.rows)} rows ({result.matrix.rows['subject'].nunique()} subjects), "
        f"{len(result.matrix.excluded_rows)} rows and {len(result.matrix.excluded_subjects)} subjects left out",
        f"PCA: {c.n_components} components keep {c.variance_kept:.2%} of the variance",
        f"k-means: K = {c.k} (silhouette {c.silhouette[c.k]:.3f}; K tried {result.k_tried[0]}..{result.k_tried[1]}"
        + (f", capped from {result.config.k_max} by the rows of M)" if result.k_tried[1] < result.config.k_max
           else ")"),
        "",
        f"{'cluster':>7}  {'task':<16} {'A/B':>6} {'A/C':>6} {'S/N':>6} {'w':>5} {'R':>7}",
    ]
    weights = result.weights
    for cluster_id, task in result.pick.per_cluster.items():
        if task is None:
            lines.append(f"{cluster_id:>7}  {'(none left)':<16}")
            continue
        row = weights.loc[(weights["cluster"] == cluster_id) & (weights["task"] == task)].iloc[0]
        lines.append(f"{cluster_id:>7}  {task:<16} {row['A/B']:>6.3f} {row['A/C']:>6.3f} "
                     f"{row['S/N']:>6.3f} {row['w']:>5.2f} {row['R']:>7.3f}")
    lines += [f"note: {n}" for n in result.clustering_notes + result.pick.notes]
    lines.append(f"selected tasks: {', '.join(result.selected_tasks)}")
    return "\n".join(lines)
