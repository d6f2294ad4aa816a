"""`toolchain study [--data DIR] --out OUT [--quick] [--folds N] [--config FILE] [--selection FILE]
[--engine local|ray [--address ADDR]] [--models-per-task N] [--device cpu|cuda|mps]
[--baseline random:N[:mix] | transfer | curve | forward ...]`.

The leave-one-subject-out study of `toolchain.training.run_study` over all / optimized / cyclic tasks.
The optimized task set comes from --selection (a task_selection.json), else OUT/selection/
task_selection.json when an earlier `select-tasks` wrote it, else the selection stage is run here.
With no --data the cached synthetic twin is used (the quick twin with --quick). Writes OUT/study/
(results.json, results.csv, summary.md, figures, manifest.json) all or nothing.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from toolchain.data import Dataset
    from toolchain.selection import SelectionSummary


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "study",
        help="leave-one-subject-out study: all vs optimized vs cyclic tasks, with statistics and figures",
        description="Train one model per left-out subject and training condition (all 20 study tasks, the "
                    "optimized set, the 8 cyclic tasks), all in one batched network: the paper's FCNN, or "
                    "with [study] model = \"tcn\" a causal TCN over the last samples ([study.tcn]); test on "
                    "every study task of the left-out subject; ANOVA and Bonferroni-corrected paired t-tests. "
                    "Writes OUT/study/.",
    )
    parser.add_argument("--data", type=Path, default=None,
                        help="dataset root (ProcessedData layout); default: the cached synthetic twin")
    parser.add_argument("--out", type=Path, required=True, help="artifacts folder; writes OUT/study/")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: few epochs, short patience, capped training rows per model")
    parser.add_argument("--folds", type=int, default=None,
                        help="number of left-out subjects (the first N in sorted order); default: all")
    parser.add_argument("--config", type=Path, default=None,
                        help="TOML file with [study] and [training] tables (and [selection], if run here)")
    parser.add_argument("--selection", type=Path, default=None,
                        help="task_selection.json holding the optimized task set (key 'selected_tasks')")
    parser.add_argument("--engine", choices=("local", "ray"), default="local",
                        help="train in this process, or spread the models over a Ray cluster as tasks "
                             "(pip install -c constraints.txt '.[ray]')")
    parser.add_argument("--address", default=None,
                        help="--engine ray: the cluster's address (ray start --head prints it); default: a local "
                             "cluster on this machine")
    parser.add_argument("--models-per-task", type=int, default=None,
                        help="models per batched training, i.e. per Ray task (default: the config's, 0 = all in "
                             "one); the same value gives the same models on either engine")
    parser.add_argument("--device", choices=("cpu", "cuda", "mps"), default="cpu",
                        help="where each batched training runs (cuda/mps: when torch sees one; on Ray, each "
                             "task asks the cluster for a GPU with cuda); default: the CPU, with native kernels")
    parser.add_argument("--baseline", action="append", default=None, metavar="SPEC",
                        help="repeatable. random:N: N seeded random task sets of the optimized set's size, trained "
                             "and tested like the conditions, and where the optimized set falls among them "
                             "(random:N:mix keeps its cyclic / non-cyclic mix); transfer: one model per task, tested "
                             "on every task (the cluster-ordered matrix); curve: the method with K = 1..20 clusters, "
                             "RMSE against the number of tasks; forward: greedy forward selection of as many tasks "
                             "as the optimized set, nested in each fold")
    parser.set_defaults(func=run)


def _has_table(path: Path, name: str) -> bool:
    import tomllib

    with Path(path).open("rb") as fh:  # load_section has already reported a missing or broken file
        return name in tomllib.load(fh)


def optimized_tasks(args: argparse.Namespace, dataset: Dataset) -> SelectionSummary:
    """The selection the study uses when no --selection is given."""
    from toolchain.layout import ArtifactLayout
    from toolchain.selection import SelectionSummary, read_selection

    earlier = ArtifactLayout(args.out).task_selection
    if earlier.is_file():
        return read_selection(earlier)
    from toolchain.config import load_section
    from toolchain.selection import SelectionConfig, select_tasks

    result = select_tasks(dataset, load_section(SelectionConfig, args.config, "selection"))
    return SelectionSummary.from_document(result.to_json(), "select_tasks")


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from toolchain.artifacts import staged_output, write_manifest
    from toolchain.config import load_section, to_dict
    from toolchain.data import ensure_twin, load_dataset
    from toolchain.errors import ToolchainError
    from toolchain.layout import ArtifactLayout
    from toolchain.selection import read_selection
    from toolchain.training import StudyConfig, TrainConfig, run_study
    from toolchain.training.engines import Engine

    config = load_section(StudyConfig, args.config, "study")
    if args.config is not None and _has_table(args.config, "training"):
        config = dataclasses.replace(config, train=load_section(TrainConfig, args.config, "training"))
    if args.folds is not None:
        if args.folds < 2:
            raise ToolchainError(f"--folds {args.folds}: the statistics need at least 2 folds")
        config = dataclasses.replace(config, folds=args.folds)
    if args.quick:
        config = config.quick()
    if args.models_per_task is not None:
        config = dataclasses.replace(config, models_per_task=args.models_per_task)
    if args.baseline:
        config = dataclasses.replace(config, baselines=tuple(args.baseline))
    engine = Engine(args.engine, address=args.address, device=args.device)
    if engine.name == "local":  # with the study's own training config (e.g. float64 on MPS), before loading data
        from toolchain.training.batched import training_device

        training_device(engine.device, config.train)
    if args.data is not None and not Path(args.data).exists():
        raise ToolchainError(f"--data {args.data}: no such folder; give a ProcessedData root or leave --data out")
    root = Path(args.data) if args.data is not None else Path(ensure_twin(quick=args.quick, seed=config.seed))
    given = read_selection(args.selection) if args.selection is not None else None  # fail before loading
    dataset = load_dataset(root)
    selection = given if given is not None else optimized_tasks(args, dataset)
    tasks = selection.selected_tasks
    result = run_study(dataset, tasks, config, engine=engine, task_clusters=selection.task_clusters,
                       curve_sets=selection.curve_sets)
    final = ArtifactLayout(args.out).study
    with staged_output(final) as folder:
        result.write(folder)
        write_manifest(folder, stage="study", config=to_dict(config),
                       inputs={"data": str(root), "data_fingerprint": getattr(dataset, "fingerprint", None),
                               "optimized_tasks": tasks, "optimized_tasks_from": selection.source,
                               "config_file": str(args.config) if args.config else None,
                               "engine": engine.name, "ray_address": engine.address, "device": engine.device})
    print((final / "summary.md").read_text().split("\n## Per task")[0].rstrip())
    print(f"wrote {final}")
    return 0
