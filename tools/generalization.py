"""One selector for every layout: the shipped model scored on maps it never saw, beside the rules.

For each map (the held-out suite, the paper layout zero-shot, the maps larger than any in
training, the long-rack sites: ``wh_rl.warehouse.suite``) and each task count (``--tasks``), ``--replications`` greedy
replications of ``--model`` (by default ``models/general.pt``) in blocks of 100, and the exact,
rectilinear and random rules on the same scenarios; on the paper layout also the paper's network
trained on that very map (``models/paper-<k>tasks.pt``, 2-4 tasks), on the same scenarios (checked).
Writes ``<out>/generalization.json``, one shape throughout::

    {"<model or rule>": {"<map>": {"<k>": {"<ft>": {"mean", "std"}, "no_selection", "mean_steps", ...}}}}

(the shipped model under ``general``, the paper layout as ``paper``) and ``<out>/generalization.md``.

    python tools/generalization.py                                   # 2, 3, 4, 6 tasks, 1,000 a map
    python tools/generalization.py --model runs/general/dqn --tasks 4 --replications 200 --out /tmp/g
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import absolute_path, at_least_one
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.config import EvaluateConfig
from wh_rl.learner.evaluation import evaluate_on, format_stat, policy_config
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.metrics import FT_THRESHOLDS
from wh_rl.warehouse.suite import ZERO_SHOT, heldout_layouts, large_layouts, long_layouts

ROOT = Path(__file__).resolve().parents[1]

RULES = ("shortest_path", "rectilinear", "random")
GENERAL = "general"
TRAINED_ON_PAPER = "paper_cnn on paper"
"""The paper's network trained on the paper layout for each task count (Table 1's models)."""
GROUPS = ("held-out suite", "paper layout (zero-shot)", "larger than any in training", "long-rack sites")


def map_groups() -> dict[str, list]:
    return {GROUPS[0]: heldout_layouts(), GROUPS[1]: [load_layout(ZERO_SHOT)], GROUPS[2]: large_layouts(),
            GROUPS[3]: long_layouts()}


def max_steps(layout, group: str) -> int | None:
    """The search limit: the checkpoint's on most maps; on the long-rack sites, whose ways round are far longer
    than any training map's, the map's pathway cells (no shortest path visits more)."""
    return layout.num_pathway_cells if group == GROUPS[3] else None


def score(model: Path, task_count: int, layout, args, steps: int | None = None) -> dict:
    """``{"dqn": report, "<rule>": report}`` of ``model`` on ``layout`` with ``task_count`` tasks, searches of
    at most ``steps`` moves (None: the checkpoint's ``env.max_steps``)."""
    run = EvaluateConfig(checkpoint=str(model), task_count=task_count, replications=args.replications,
                         seed=args.seed, device="cpu", max_steps=steps)
    checkpoint, cfg = policy_config(run)
    return evaluate_on(checkpoint, cfg, run, layout, args.replications)[1]


def collect(args) -> dict:
    """Every figure of the report, as ``{model or rule: {map: {k: report}}}``."""
    results: dict = {GENERAL: {}, TRAINED_ON_PAPER: {}, **{rule: {} for rule in RULES}}
    for group, layouts in map_groups().items():
        for layout in layouts:
            name = ZERO_SHOT if group == GROUPS[1] else layout.name
            for task_count in args.tasks:
                started = time.monotonic()
                reports = score(args.model, task_count, layout, args, max_steps(layout, group))
                for key, report in reports.items():
                    results.setdefault(GENERAL if key == "dqn" else key, {}).setdefault(name, {})[str(task_count)] = report
                reference = args.models_dir / f"paper-{task_count}tasks.pt"
                if name == ZERO_SHOT and reference.is_file():
                    theirs = score(reference, task_count, layout, args)
                    if any(theirs[rule] != reports[rule] for rule in RULES):
                        sys.exit(f"generalization: {reference} was scored on other scenarios than {args.model}")
                    results[TRAINED_ON_PAPER].setdefault(name, {})[str(task_count)] = theirs["dqn"]
                print(f"generalization: {name}, {task_count} tasks: {reports['dqn']['0']['mean']:.2f}% within 0 ft "
                      f"(rectilinear {reports['rectilinear']['0']['mean']:.2f}%), {time.monotonic() - started:.0f} s",
                      file=sys.stderr, flush=True)
    return results


def cell(report: dict | None) -> str:
    return "–" if report is None else format_stat(report["0"])


def markdown(args, results: dict, seconds: float) -> str:
    general = results[GENERAL]
    lines = ["# One selector for every layout", "",
             f"`{shown(args.model)}` (`model=planner`, trained by `experiment=generalize`: `docs/recipe.md`) scored",
             "greedily on maps it never saw, beside the exact-path, rectilinear and random rules on the same",
             f"scenarios: {args.replications:,} replications a map and task count in blocks of 100; % within X ft of the",
             "closest task, mean over blocks (std). On the paper layout also the paper's network trained on it",
             "(`models/paper-<k>tasks.pt`, Table 1's models), on the same scenarios.", ""]
    for group, layouts in map_groups().items():
        names = [ZERO_SHOT if group == GROUPS[1] else layout.name for layout in layouts]
        sizes = {name: f"{layout.height}x{layout.width}" for name, layout in zip(names, layouts)}
        lines += [f"## {group[0].upper()}{group[1:]}", ""]
        if group == GROUPS[3]:
            lines += ["Racks the length of the hall (`suite=long`: `wh_rl.warehouse.suite`), searched for at most as many",
                      "moves as the map has pathway cells (`max_steps`; the checkpoint trained with 250).", ""]
        for task_count in map(str, args.tasks):
            columns = [GENERAL] + ([TRAINED_ON_PAPER] if group == GROUPS[1] else []) + list(RULES)
            lines += [f"| {task_count} tasks, within 0 ft | size | " + " | ".join(columns)
                      + " | general no selection | general mean steps |",
                      "|---|---|" + "---:|" * (len(columns) + 2)]
            for name in names:
                cells = [cell(results[c].get(name, {}).get(task_count)) for c in columns]
                report = general[name][task_count]
                lines.append(f"| {name} | {sizes[name]} | " + " | ".join(cells)
                             + f" | {report['no_selection']:.2f}% | {report['mean_steps']:.2f} |")
            lines.append("")
    lines += ["## Every threshold (the general model)", "",
              "| map | tasks | " + " | ".join(f"{ft} ft" for ft in FT_THRESHOLDS) + " |",
              "|---|---:|" + "---:|" * len(FT_THRESHOLDS)]
    for name, by_k in general.items():
        for task_count, report in by_k.items():
            lines.append(f"| {name} | {task_count} | " + " | ".join(format_stat(report[str(ft)]) for ft in FT_THRESHOLDS)
                         + " |")
    lines += ["", *goals(args, results), "", "## How this was made", "", "```bash",
              f"python tools/generalization.py --model {shown(args.model)} --tasks {' '.join(map(str, args.tasks))} "
              f"--replications {args.replications} --seed {args.seed}",
              "```", "", f"- {provenance()}; {seconds / 60:.1f} minutes, one process.", ""]
    return "\n".join(lines)


def goals(args, results: dict) -> list[str]:
    """The issue's goals at 4 tasks, each with the figure that meets or misses it."""
    four = "4"
    if int(four) not in args.tasks:
        return []
    general, rect = results[GENERAL], results["rectilinear"]
    held = [layout.name for layout in heldout_layouts()]
    large = [layout.name for layout in large_layouts() if layout.height * layout.width > 60 * 60]
    held_figures = [general[name][four]["0"]["mean"] for name in held]
    mean = sum(held_figures) / len(held_figures)
    lines = ["## Goals (4 tasks, within 0 ft)", "", "| goal | reached? |", "|---|---|"]

    def row(text: str, ok: bool, figure: str) -> None:
        lines.append(f"| {text} | {'yes' if ok else 'no'}: {figure} |")

    row("held-out suite mean >= 98%", mean >= 98, f"{mean:.2f}%")
    row("every held-out map >= 95%", min(held_figures) >= 95, f"lowest {min(held_figures):.2f}%")
    above = [general[n][four]["0"]["mean"] > rect[n][four]["0"]["mean"] for n in held]
    row("every held-out map above the rectilinear rule", all(above), f"{sum(above)} of {len(above)} maps")
    worst = max(general[n][four]["no_selection"] for n in held)
    row("no selection < 0.5% on the held-out suite", worst < 0.5, f"at most {worst:.2f}% on a map")
    paper = general[ZERO_SHOT][four]["0"]["mean"]
    row("paper layout zero-shot >= 95%", paper >= 95, f"{paper:.2f}%")
    for name in large:
        figure = general[name][four]["0"]["mean"]
        row(f"{name} (larger than any in training) >= 95%", figure >= 95, f"{figure:.2f}%")
    every = min(general[n][k]["0"]["mean"] for n in general for k in general[n])
    row(">= 99.5% on every map and task count, long-rack sites included", every >= 99.5, f"lowest {every:.2f}%")
    unselected = max(general[n][k]["no_selection"] for n in general for k in general[n])
    row("0% no selection on every map and task count", unselected == 0, f"at most {unselected:.2f}% on a map")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=absolute_path, default=ROOT / "models" / "general.pt",
                        help="model file or training run of the layout-general selector")
    parser.add_argument("--tasks", type=int, nargs="+", default=[2, 3, 4, 6])
    parser.add_argument("--replications", type=at_least_one, default=1000, help="a map and task count (blocks of 100)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--models-dir", type=absolute_path, default=ROOT / "models",
                        help="where paper-<k>tasks.pt, the paper network trained on the paper layout, are")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "docs" / "results")
    args = parser.parse_args(argv)
    if args.replications % 100:
        parser.error(f"--replications {args.replications}: give whole blocks of 100")
    started = time.monotonic()
    try:
        results = collect(args)
    except UserError as err:
        print(f"generalization: error: {err}", file=sys.stderr)
        return 2
    write_text(args.out / "generalization.json", json.dumps(results, indent=2) + "\n")
    write_text(args.out / "generalization.md", markdown(args, results, time.monotonic() - started))
    print(f"generalization: wrote {args.out / 'generalization.md'} and generalization.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
