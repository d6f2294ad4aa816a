"""The study's one-page summary (summary.md) from the results.json document."""

from __future__ import annotations

from typing import Any

PAPER = {"all": (0.28, 0.05, 0.64), "optimized": (0.30, 0.05, 0.57), "cyclic": (0.38, 0.08, 0.32)}
PAPER_REDUCTION = {"all": "27.11 ± 6.18", "optimized": "20.60 ± 9.80"}


def _ms(d: dict[str, Any], unit: str = "") -> str:
    if d.get("mean") is None:
        return "n/a"
    sd = d.get("sd")
    return f"{d['mean']:.3f}{'' if sd is None else f' ± {sd:.3f}'}{unit}"


def _p(p: float | None) -> str:
    return "n/a" if p is None else f"{p:.3g}"


def _model(config: dict[str, Any]) -> str:
    if config.get("model", "fcnn") != "tcn":
        return "the paper's FCNN (14 -> 3 x 50 -> 1)"
    tcn = config["tcn"]
    window = 1 + (tcn["kernel"] - 1) * sum(tcn["dilations"])
    return (f"a causal TCN over the last {window} samples ({tcn['channels']} channels, kernel {tcn['kernel']}, "
            f"dilations {', '.join(str(d) for d in tcn['dilations'])}); the paper's figures are an FCNN's")


def summary_markdown(doc: dict[str, Any], figures: list[str]) -> str:
    conds = doc["conditions"]
    lines = [
        "# Leave-one-subject-out study", "",
        f"Model: {_model(doc.get('config', {}))}. "
        f"{len(doc['subjects'])} folds (left-out subjects: {', '.join(doc['subjects'])}). "
        f"Split: {doc['split']}. Test: every study task of the left-out subject."
        + "".join(f" Dropped from the analysis: {d['subject']} ({d['reason']})."
                  for d in doc.get("dropped_subjects", [])),
        "",
        "| condition | tasks | RMSE [Nm/kg] | R² | RMSE reduction vs cyclic [%] | paper RMSE / R² |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, c in conds.items():
        red = doc["rmse_reduction_vs_cyclic"].get(name)
        paper = PAPER[name]
        lines.append(f"| {name} | {len(c['tasks'])} | {_ms(c['rmse'])} | {_ms(c['r2'])} | "
                     f"{_ms(red) if red else '(reference)'} | {paper[0]:.2f} ± {paper[1]:.2f} / {paper[2]:.2f} |")
    lines += ["", f"Optimized tasks: {', '.join(conds['optimized']['tasks'])}.", "", "## Statistics", ""]
    for metric, label in (("rmse", "RMSE"), ("r2", "R²")):
        s = doc["statistics"][metric]
        lines.append(f"- {label}: {s['test']}, F = {_p(s['F'])}, p = {_p(s['p'])}"
                     + (f" ({s['note']})" if s["note"] else ""))
        for pair in s["pairwise"]:
            lines.append(f"  - {pair['a']} vs {pair['b']}: mean difference {pair['mean_difference']:+.4f}, "
                         f"p = {_p(pair['p_raw'])} raw, {_p(pair['p_bonferroni'])} Bonferroni"
                         f"{' (significant)' if pair['significant'] else ''}")
    lines += ["", f"Pairwise test: {doc['statistics']['rmse']['pairwise_test']}; only run when the ANOVA "
              f"p < {doc['statistics']['rmse']['alpha']}.",
              f"Paper, RMSE reduction vs cyclic: all {PAPER_REDUCTION['all']} %, optimized "
              f"{PAPER_REDUCTION['optimized']} %.", "", "## Per task (RMSE, mean ± sd over folds)", "",
              "| task | all | optimized | cyclic |", "|---|---:|---:|---:|"]
    for task in conds["all"]["tasks"]:
        lines.append(f"| {task} | " + " | ".join(_ms(conds[c]["per_task"][task]["rmse"]) for c in conds) + " |")
    lines += _random_baseline(doc.get("baselines", {}).get("random"))
    lines += _transfer(doc.get("baselines", {}).get("transfer"))
    lines += _curve(doc.get("baselines", {}).get("curve"))
    lines += _forward(doc.get("baselines", {}).get("forward"), conds["optimized"]["tasks"])
    epochs = [m["epochs_run"] for m in doc["training"]]
    per_task = doc["config"].get("models_per_task", 0)
    how = f"in batched groups of {per_task}" if per_task and per_task < len(epochs) else "in one batched network"
    lines += ["", f"Training: {len(epochs)} models {how}, epochs run {min(epochs)}..{max(epochs)} "
              f"(max {doc['config']['train']['epochs']}, patience {doc['config']['train']['patience']}).", ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _random_baseline(block: dict[str, Any] | None) -> list[str]:
    if block is None:
        return []
    mix = ", the optimized set's cyclic / non-cyclic mix" if block["same_mix"] else ""
    rmse = sorted(s["rmse"] for s in block["sets"])
    return ["", "## Baseline: random task sets", "",
            f"{block['n_sets']} seeded random sets of {len(block['sets'][0]['tasks'])} tasks{mix}, each trained and "
            f"tested like the conditions (RMSE over folds: {rmse[0]:.3f} .. {rmse[-1]:.3f}, median "
            f"{rmse[len(rmse) // 2]:.3f} Nm/kg).",
            f"- optimized RMSE {block['optimized']['rmse']:.3f}: better than {block['rmse_better_than']:.0%} of the "
            f"random sets, one-sided permutation p = {block['rmse_p_value']:.3f}",
            f"- optimized R² {block['optimized']['r2']:.3f}: better than {block['r2_better_than']:.0%}, "
            f"p = {block['r2_p_value']:.3f}"]


def _transfer(block: dict[str, Any] | None) -> list[str]:
    if block is None:
        return []
    diagonal = [v for v in block["diagonal"] if v is not None]
    lines = ["", "## Baseline: task transfer", "",
             f"One model per fold and task, trained on that task alone, tested on every task of the left-out subject "
             f"({len(block['tasks'])} x {len(block['tasks'])} matrix in results.json and the figure). Own-task RMSE "
             f"(the diagonal): {min(diagonal):.3f} .. {max(diagonal):.3f} Nm/kg."]
    if block.get("within_cluster_mean") is not None:
        lines.append(f"- mean RMSE on another task of the same cluster {block['within_cluster_mean']:.3f}, of another "
                     f"cluster {block['between_cluster_mean']:.3f} Nm/kg")
    return lines


def _curve(block: dict[str, Any] | None) -> list[str]:
    if block is None:
        return []
    enough = block["smallest_k_within"]
    lines = ["", "## Baseline: task-count curve", "",
             "The paper's method with K fixed at k clusters (one top-R task each), each set trained and tested like "
             f"the conditions. All tasks: RMSE {_ms(block['all']['rmse'])}, R² {_ms(block['all']['r2'])}. "
             + (f"Smallest k within {block['within']:.0%} of the all-task RMSE: {enough}." if enough is not None
                else f"No k comes within {block['within']:.0%} of the all-task RMSE."),
             "", "| k | tasks | RMSE [Nm/kg] | R² | set |", "|---:|---:|---:|---:|---|"]
    for p in block["points"]:
        mark = " (optimized)" if p["is_optimized"] else ""
        named = ", ".join(p["tasks"]) if p["n_tasks"] <= 6 else f"{p['n_tasks']} tasks"
        lines.append(f"| {p['k']} | {p['n_tasks']} | {_ms(p['rmse'])} | {_ms(p['r2'])} | {named}{mark} |")
    return lines


def _forward(block: dict[str, Any] | None, optimized: list[str]) -> list[str]:
    if block is None:
        return []
    vs_opt, vs_all = block["rmse_vs_optimized"], block["rmse_vs_all"]
    counts = ", ".join(f"{t} {n}" for t, n in block["task_counts"].items())
    lines = ["", "## Baseline: forward selection", "",
             f"Greedy forward selection of {block['size']} tasks in each fold, nested: criterion "
             f"{block['criterion']}; the left-out subject only tests the final model "
             f"({block['candidate_models']} candidate models trained).",
             f"- RMSE {_ms(block['rmse'])} Nm/kg, R² {_ms(block['r2'])}",
             f"- vs optimized: mean difference {_signed(vs_opt['mean_difference'])} Nm/kg, paired t p = "
             f"{_p(vs_opt['p'])}; vs all: {_signed(vs_all['mean_difference'])}, p = {_p(vs_all['p'])}",
             f"- folds choosing each task: {counts}",
             "", "| left-out subject | tasks, in the order added | shared with optimized | RMSE |",
             "|---|---|---:|---:|"]
    for f in block["folds"]:
        rmse = "n/a" if f["rmse"] is None else f"{f['rmse']:.3f}"
        lines.append(f"| {f['subject']} | {', '.join(f['tasks'])} | {f['shared_with_optimized']}/{len(optimized)} | "
                     f"{rmse} |")
    return lines


def _signed(value: float | None) -> str:
    return "n/a" if value is None else f"{value:+.4f}"
