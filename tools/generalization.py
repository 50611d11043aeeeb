"""Generalisation to layouts never seen in training: train, evaluate, write the report.

For each network (``--models``) and task count (``--tasks``):

1. ``python -m wh_rl.train experiment=generalize model=<m> task_count=<k> seed=<s> train.max_minutes=<min>``
   into ``<runs>/<m>-<k>tasks`` (200 small generated maps, a new one at every reset; see
   ``conf/experiment/generalize.yaml``). A run stopped by a smaller budget is extended to
   ``--minutes``; an interrupted one is resumed. ``--jobs`` runs go at once, each with
   ``cores / jobs`` torch threads;
2. ``python -m wh_rl.evaluate checkpoint=<run> suite=heldout replications=<n>``: the held-out
   suite (``wh_rl.suite``: 8 generated maps of seeds never trained on, ``small``, ``crossdock``),
   the baselines on the same scenarios;
3. ``python -m wh_rl.evaluate checkpoint=<run> layout=paper replications=<n>``: the paper layout,
   zero-shot, beside the policy trained on it (``models/paper-<k>tasks.pt``, same scenarios).

Then ``<out>/generalization.json`` and ``<out>/generalization.md``.

    python tools/generalization.py                          # paper_cnn and fcn, 2, 3, 4 tasks, 15 minutes
    python tools/generalization.py --tasks 4 --models fcn --minutes 30
    python tools/generalization.py --report-only            # rebuild the report from the runs
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from provenance import provenance, shown  # noqa: E402

from wh_rl.atomic import write_text  # noqa: E402
from wh_rl.checkpoint import CheckpointError, load_checkpoint  # noqa: E402
from wh_rl.cli import absolute_path, at_least_one, read_json  # noqa: E402
from wh_rl.config import HELDOUT_SEEDS  # noqa: E402
from wh_rl.evaluate import format_stat  # noqa: E402
from wh_rl.metrics import FT_THRESHOLDS  # noqa: E402
from wh_rl.suite import HANDMADE, ZERO_SHOT  # noqa: E402

MODELS = {
    "paper_cnn": [],
    # A slimmer FCN (a quarter of conf/model/fcn.yaml's width) at the maps' own size: the
    # paper's CNN and it then cost about the same per step on this CPU.
    "fcn": ["env.frame=null", "model.channels=[16,16,32,32,32]", "model.hidden=32"],
}
RULES = ("shortest_path", "rectilinear", "random")


def run_all(commands: list[tuple[list[str], Path]], jobs: int) -> float:
    """Run ``(command, log)`` pairs, ``jobs`` at a time, each with its share of the cores;
    stop after them if any failed. Returns the wall seconds they took."""
    threads = str(max(1, (os.cpu_count() or 1) // jobs))
    started = time.monotonic()

    def call(item: tuple[list[str], Path]) -> int:
        command, log = item
        print("+", shlex.join(command), flush=True)
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as stream:
            return subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT, cwd=ROOT,
                                   env={**os.environ, "OMP_NUM_THREADS": threads})

    with ThreadPoolExecutor(jobs) as pool:
        failed = [log for code, (_, log) in zip(pool.map(call, commands), commands) if code]
    if failed:
        sys.exit(f"generalization: {len(failed)} command(s) failed; see {', '.join(map(str, failed))}")
    return time.monotonic() - started


def train_command(args, model: str, task_count: int, run_dir: Path) -> list[str] | None:
    """The command that trains (or extends) a run to ``args.minutes``; None when it is done."""
    budget = [f"train.max_minutes={args.minutes}", "train.progress=false"]
    saved = run_dir / "checkpoint.pt"
    if saved.is_file():
        checkpoint = load_checkpoint(saved)
        if checkpoint.get("finished") and checkpoint["progress"]["wall_seconds"] >= 60 * args.minutes - 60:
            return None
        return [sys.executable, "-m", "wh_rl.train", f"resume={run_dir}", *budget]
    return [sys.executable, "-m", "wh_rl.train", "experiment=generalize", f"model={model}",
            *MODELS[model], f"task_count={task_count}", f"seed={args.seed}", *budget, f"hydra.run.dir={run_dir}",
            *args.overrides]


def evaluate_command(checkpoint: Path, where: str, replications: int, seed: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "wh_rl.evaluate", f"checkpoint={checkpoint}", where,
            f"replications={replications}", f"seed={seed}", f"hydra.run.dir={out}"]


def run_dir(args, model: str, task_count: int) -> Path:
    return args.runs / f"{model}-{task_count}tasks"


def train_and_evaluate(args) -> None:
    trainings = []
    for task_count in args.tasks:
        for model in args.models:
            directory = run_dir(args, model, task_count)
            command = train_command(args, model, task_count, directory)
            if command:
                trainings.append((command, directory / "generalization.log"))
    run_all(trainings, args.jobs)
    evaluations = []
    for task_count in args.tasks:
        for model in args.models:
            directory = run_dir(args, model, task_count)
            log = directory / "generalization.log"
            evaluations += [
                (evaluate_command(directory, "suite=heldout", args.suite_replications, args.seed, directory / "suite"), log),
                (evaluate_command(directory, f"layout={ZERO_SHOT}", args.paper_replications, args.seed, directory / "paper"), log),
            ]
        reference = args.models_dir / f"paper-{task_count}tasks.pt"
        evaluations.append((evaluate_command(reference, f"layout={ZERO_SHOT}", args.paper_replications, args.seed,
                                             args.runs / f"trained-on-paper-{task_count}tasks"),
                            args.runs / "generalization.log"))
    seconds = run_all(evaluations, args.jobs)
    (args.runs / "evaluation.json").write_text(json.dumps(
        {"evaluations": len(evaluations), "jobs": args.jobs, "wall_seconds": seconds}, indent=2) + "\n")


def rule_reports(suite: dict) -> dict:
    """A suite evaluation's baseline reports on each map (equal for equal scenarios)."""
    return {name: {rule: reports[rule] for rule in RULES} for name, reports in suite["maps"].items()}


def read_evaluation(path: Path):
    """A saved evaluation; a clear exit naming the file when it is missing or damaged."""
    return read_json(path, "generalization", "train and evaluate first (without --report-only)")


def collect(args) -> dict:
    """Every figure of the report, as saved by the evaluations: the networks' columns first,
    then the rules' (the same scenarios for every network: checked)."""
    results = {}
    for task_count in args.tasks:
        entry = {"heldout": {}, "paper": {}, "per_map": {}, "training": {}}
        suites = {}
        for model in args.models:
            directory = run_dir(args, model, task_count)
            suites[model] = read_evaluation(directory / "suite" / "suite.json")
            entry["heldout"][model] = suites[model]["pooled"]["dqn"]
            entry["per_map"][model] = {name: reports["dqn"] for name, reports in suites[model]["maps"].items()}
            entry["paper"][model] = read_evaluation(directory / "paper" / "eval.json")[str(task_count)]
            try:
                entry["training"][model] = load_checkpoint(directory / "checkpoint.pt")["progress"]
            except CheckpointError as err:
                sys.exit(f"generalization: {err}")
        reference = args.runs / f"trained-on-paper-{task_count}tasks"
        entry["paper"]["trained on paper"] = read_evaluation(reference / "eval.json")[str(task_count)]
        suite = suites[args.models[0]]
        if any(rule_reports(other) != rule_reports(suite) for other in suites.values()):
            sys.exit(f"generalization: the {task_count}-task suite evaluations of {', '.join(args.models)} scored "
                     "different scenarios (their baselines differ); rerun them with one seed")
        entry["heldout"].update({rule: suite["pooled"][rule] for rule in RULES})
        entry["per_map"].update({rule: {name: reports[rule] for name, reports in suite["maps"].items()}
                                 for rule in RULES})
        baselines = read_evaluation(reference / "baselines.json")
        entry["paper"].update({rule: baselines[rule][str(task_count)] for rule in RULES})
        results[str(task_count)] = entry
    timing = args.runs / "evaluation.json"
    return {"tasks": results, "evaluation": read_evaluation(timing) if timing.is_file() else None}


def stat_table(reports: dict, title: str) -> list[str]:
    columns = list(reports)
    lines = [f"| {title} | " + " | ".join(columns) + " |", "|---" + "|---:" * len(columns) + "|"]
    for ft in FT_THRESHOLDS:
        lines.append(f"| {ft} ft | " + " | ".join(format_stat(reports[c][str(ft)]) for c in columns) + " |")
    lines.append("| no selection | " + " | ".join(f"{reports[c]['no_selection']:.2f}%" for c in columns) + " |")
    return lines


def markdown(args, collected: dict) -> str:
    results = collected["tasks"]
    suite_maps = f"{len(HELDOUT_SEEDS)} generated maps (seeds {HELDOUT_SEEDS.start:,}–{HELDOUT_SEEDS.stop - 1:,}) + " \
                 + ", ".join(f"`{name}`" for name in HANDMADE)
    lines = ["# Generalisation to layouts never seen in training", "",
             f"Each network trained with `experiment=generalize` (seed {args.seed}) on 200 generated maps of 10–16",
             "cells a side (seeds 0–199, a new map at every reset), then scored greedily on maps it never saw:",
             f"the held-out suite ({suite_maps}; `wh_rl.suite`, {args.suite_replications:,} replications split",
             f"evenly, blocks of 100 on each map) and the paper layout zero-shot ({args.paper_replications:,}",
             "replications), beside the exact-path and rectilinear rules on the same scenarios. Figures: % of",
             "replications whose selected task is within X ft of the closest task, mean over blocks (std).", ""]
    for task_count, entry in results.items():
        lines += [f"## {task_count} tasks", "", *stat_table(entry["heldout"], f"held-out suite ({task_count} tasks)"), "",
                  *stat_table(entry["paper"], f"paper layout ({task_count} tasks)"), ""]
    lines += ["`trained on paper`: `models/paper-<k>tasks.pt`, the paper's network trained on the paper layout",
              "itself (`docs/results/table1.md`), scored on the same scenarios as the zero-shot rows.", "",
              "## Goals", "", "| goal | reached? |", "|---|---|"]
    four = results.get("4")
    if four:
        for model in args.models:
            held = four["heldout"][model]["0"]["mean"]
            lines.append(f"| ≥ 90% within 0 ft, 4 tasks, held-out maps ({model}) | "
                         f"{'yes' if held >= 90 else 'no'}: {held:.2f}% |")
    for task_count, entry in results.items():
        trained = entry["paper"]["trained on paper"]["0"]["mean"]
        for model in args.models:
            zero = entry["paper"][model]["0"]["mean"]
            lines.append(f"| zero-shot on the paper layout within 3 points of the policy trained on it, "
                         f"{task_count} tasks ({model}) | {'yes' if zero >= trained - 3 else 'no'}: "
                         f"{zero:.2f}% vs {trained:.2f}% |")
    lines += ["", "## Each held-out map (within 0 ft)", ""]
    for task_count, entry in results.items():
        columns = list(entry["per_map"])
        lines += [f"| map ({task_count} tasks) | " + " | ".join(columns) + " |", "|---" + "|---:" * len(columns) + "|"]
        for name in entry["per_map"][columns[0]]:
            lines.append(f"| {name} | " + " | ".join(f"{entry['per_map'][c][name]['0']['mean']:.2f}"
                                                    for c in columns) + " |")
        lines.append("")
    lines += ["## Training budget", "", "| network | tasks | trained for | action steps | replications |",
              "|---|---:|---:|---:|---:|"]
    for task_count, entry in results.items():
        for model, progress in entry["training"].items():
            lines.append(f"| {model} | {task_count} | {progress['wall_seconds'] / 60:.1f} min | {progress['frames']:,} | "
                         f"{progress['replications']:,} |")
    timing = collected["evaluation"]
    if timing:
        lines += ["", f"Evaluation: {timing['evaluations']} `wh_rl.evaluate` runs in {timing['wall_seconds'] / 60:.1f} "
                      f"minutes, {timing['jobs']} at a time."]
    overrides = " ".join(args.overrides)
    lines += ["", "## How this was made", "", "```bash",
              f"python tools/generalization.py --tasks {' '.join(results)} --models {' '.join(args.models)} "
              f"--seed {args.seed} --minutes {args.minutes} --jobs {args.jobs} "
              f"--suite-replications {args.suite_replications} --paper-replications {args.paper_replications}"
              + (f" {overrides}" if overrides else ""),
              "# one run by hand:",
              f"python -m wh_rl.train experiment=generalize model=fcn {' '.join(MODELS['fcn'])} task_count=4",
              f"python -m wh_rl.evaluate checkpoint=<run dir> suite=heldout replications={args.suite_replications}",
              "```", "",
              f"- {provenance()}; {args.jobs} runs at a time.",
              "- Recipe, probes and why the greedy searches fail: `docs/recipe.md` (training across layouts).",
              "- Model overrides: " + "; ".join(f"`{m}`: {' '.join(MODELS[m]) or 'none'}" for m in args.models) + ".",
              f"- Runs (not in the repository): `{shown(args.runs)}"
              "/<network>-<k>tasks` (training logs, checkpoints, `suite/` and `paper/` evaluations).", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=15.0, help="training wall-time budget per run")
    parser.add_argument("--jobs", type=at_least_one, default=2, help="runs at a time (each gets cores / jobs threads)")
    parser.add_argument("--suite-replications", type=int, default=1000, help="held-out suite, over its 10 maps")
    parser.add_argument("--paper-replications", type=int, default=1000, help="paper layout, zero-shot")
    parser.add_argument("--runs", type=absolute_path, default=ROOT / "runs" / "generalization")
    parser.add_argument("--models-dir", type=absolute_path, default=ROOT / "models",
                        help="where paper-<k>tasks.pt, the policies trained on the paper layout, are")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "docs" / "results")
    parser.add_argument("--report-only", action="store_true", help="skip training and evaluation")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for training, e.g. optim.lr=1e-3")
    args = parser.parse_args()
    missing = [k for k in args.tasks if not (args.models_dir / f"paper-{k}tasks.pt").is_file()]
    if missing:
        sys.exit(f"generalization: no {args.models_dir}/paper-<k>tasks.pt for --tasks {missing} "
                 "(tools/reproduce_table1.py makes them)")
    if not args.report_only:
        train_and_evaluate(args)
    collected = collect(args)
    write_text(args.out / "generalization.json", json.dumps(collected, indent=2) + "\n")
    write_text(args.out / "generalization.md", markdown(args, collected))
    print(f"generalization: wrote {args.out / 'generalization.md'} and generalization.json")


if __name__ == "__main__":
    main()
