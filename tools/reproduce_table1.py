"""Reproduce the paper's Table 1: train 2, 3 and 4 tasks, evaluate, write the report.

For each task count, one after another (each in its own process, so the wall times
are comparable):

1. ``python -m wh_rl.train experiment=table1 task_count=<k> seed=<s> train.max_minutes=<m>``
   into ``<runs>/<k>tasks`` (a finished run is kept; an interrupted one is resumed);
2. its greedy policy exported to ``<models>/paper-<k>tasks.pt`` (``wh_rl.decision.export_model``);
3. ``python -m wh_rl.evaluate checkpoint=<models>/paper-<k>tasks.pt replications=10000 seed=<s>``
   (the Table 1 protocol, with the baselines on the same scenarios), plus a
   ``--check-replications`` evaluation kept for the test that the shipped models reproduce;
4. the time to accuracy: the first greedy evaluation during training at or above the
   paper's within-0-ft figure (wall time and action steps).

Then ``<out>/table1.json`` (``eval.json`` format, all task counts), ``<out>/table1.md``
(ours beside the paper's, baselines, time to accuracy, commands, machine, commit,
date) and the learning curves ``<out>/curves_<k>tasks.png``.

    python tools/reproduce_table1.py                         # 2, 3, 4 tasks, 28 minutes each
    python tools/reproduce_table1.py --tasks 4 --minutes 60 optim.lr=5e-4
    python tools/reproduce_table1.py --report-only           # rebuild the report from the runs
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from plot_curves import CurveError, plot_run, read_scalar  # noqa: E402
from provenance import provenance  # noqa: E402

from wh_rl.checkpoint import load_checkpoint  # noqa: E402
from wh_rl.decision import export_model  # noqa: E402
from wh_rl.evaluate import PAPER_TABLE1, format_stat  # noqa: E402
from wh_rl.metrics import FT_THRESHOLDS  # noqa: E402

BASELINES = ("shortest_path", "rectilinear", "random")


def run(command: list[str], log: Path) -> None:
    """Run a wh_rl entry point, its output appended to ``log``; stop on failure."""
    print("+", shlex.join(command), flush=True)
    with open(log, "a") as stream:
        code = subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT, cwd=ROOT)
    if code:
        sys.exit(f"reproduce_table1: {command[2]} failed (exit {code}); see {log}")


def train_command(args, task_count: int, run_dir: Path) -> list[str]:
    saved = run_dir / "checkpoint.pt"
    if saved.is_file():  # an interrupted run goes on from its checkpoint
        return [sys.executable, "-m", "wh_rl.train", f"resume={run_dir}", "train.progress=false"]
    return [sys.executable, "-m", "wh_rl.train", "experiment=table1", f"task_count={task_count}", f"seed={args.seed}",
            f"train.max_minutes={args.minutes}", "train.progress=false", f"hydra.run.dir={run_dir}", *args.overrides]


def evaluate_command(model: Path, replications: int, seed: int, out: Path) -> list[str]:
    return [sys.executable, "-m", "wh_rl.evaluate", f"checkpoint={model}", f"replications={replications}",
            f"seed={seed}", f"hydra.run.dir={out}"]


def time_to_accuracy(run_dir: Path, target: float) -> tuple[dict | None, dict]:
    """The first greedy evaluation during training at or above ``target`` % within 0 ft
    (None if none), and the best one."""
    scalars = run_dir / "logs" / "scalars" / "eval"
    steps, accuracy = read_scalar(scalars / "within_0ft.csv")
    _, frames = read_scalar(scalars / "frames.csv")
    _, wall = read_scalar(scalars / "wall_seconds.csv")
    evaluations = [{"within_0ft": value, "replications": replications, "frames": int(frame), "wall_minutes": seconds / 60}
                   for replications, value, frame, seconds in zip(steps, accuracy, frames, wall)]
    reached = next((e for e in evaluations if e["within_0ft"] >= target), None)
    return reached, max(evaluations, key=lambda e: e["within_0ft"])


def reproduce(args, task_count: int) -> None:
    run_dir = args.runs / f"{task_count}tasks"
    run_dir.mkdir(parents=True, exist_ok=True)
    log = run_dir / "reproduce.log"
    saved = run_dir / "checkpoint.pt"
    if not (saved.is_file() and load_checkpoint(saved).get("finished")):
        run(train_command(args, task_count, run_dir), log)
    model = export_model(run_dir, args.models / f"paper-{task_count}tasks.pt")
    run(evaluate_command(model, args.replications, args.seed, run_dir / "evaluate"), log)
    run(evaluate_command(model, args.check_replications, args.seed, run_dir / "evaluate_check"), log)


def report(args) -> None:
    table, check, check_baselines, rows = {}, {}, {}, []
    for task_count in args.tasks:
        run_dir = args.runs / f"{task_count}tasks"
        evaluation = run_dir / "evaluate"
        table.update(json.loads((evaluation / "eval.json").read_text()))
        baselines = json.loads((evaluation / "baselines.json").read_text())
        check.update(json.loads((run_dir / "evaluate_check" / "eval.json").read_text()))
        for rule, report in json.loads((run_dir / "evaluate_check" / "baselines.json").read_text()).items():
            check_baselines.setdefault(rule, {}).update(report)
        progress = load_checkpoint(args.models / f"paper-{task_count}tasks.pt")["progress"]
        reached, best = time_to_accuracy(run_dir, PAPER_TABLE1[str(task_count)]["0"][0])
        rows.append((task_count, baselines, progress, reached, best))
        try:
            plot_run(run_dir, args.out / f"curves_{task_count}tasks.png")
        except CurveError as err:  # a run shorter than one block of 100 replications
            print(f"reproduce_table1: no curves for {task_count} tasks: {err}", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table1.json").write_text(json.dumps(table, indent=2) + "\n")
    (args.out / "table1_check.json").write_text(json.dumps(
        {"replications": args.check_replications, "seed": args.seed, "eval": check, "baselines": check_baselines},
        indent=2) + "\n")
    (args.out / "table1.md").write_text(markdown(args, table, rows))
    print(f"reproduce_table1: wrote {args.out / 'table1.md'}, table1.json, table1_check.json and the curves")


def markdown(args, table: dict, rows: list) -> str:
    tasks = [str(k) for k, *_ in rows]
    lines = ["# Table 1: reproduction", "",
             f"Our DQN (the paper's network, `experiment=table1`, seed {args.seed}) beside Li et al. (2018), Table 1:",
             f"% of {args.replications:,} greedy replications (blocks of 100) whose selected task is within X ft of the closest",
             "task; mean over blocks (standard deviation). Baselines are scored on the same scenarios.", "",
             "| within | " + " | ".join(f"{k} tasks: ours | {k} tasks: paper" for k in tasks) + " |",
             "|---" + "|---:|---:" * len(tasks) + "|"]
    for ft in FT_THRESHOLDS:
        cells = []
        for k in tasks:
            ours, paper = table[k][str(ft)], PAPER_TABLE1[k][str(ft)]
            mark = " ✓" if ours["mean"] >= paper[0] else ""
            cells += [format_stat(ours) + mark, f"{paper[0]:.2f} ({paper[1]:.2f})"]
        lines.append(f"| {ft} ft | " + " | ".join(cells) + " |")
    lines.append("| no selection | " + " | ".join(f"{table[k]['no_selection']:.2f}% | -" for k in tasks) + " |")
    lines.append("| mean search steps | " + " | ".join(f"{table[k]['mean_steps']:.2f} | -" for k in tasks) + " |")
    met = sum(table[k][str(ft)]["mean"] >= PAPER_TABLE1[k][str(ft)][0] for k in tasks for ft in FT_THRESHOLDS)
    lines += ["", f"✓: at or above the paper's mean. {met} of {len(tasks) * len(FT_THRESHOLDS)} cells.", "",
              "## Baselines on the same scenarios (within 0 ft / 15 ft)", "",
              "| tasks | exact shortest path | rectilinear distance | random choice |", "|---:|---:|---:|---:|"]
    for k, baselines, *_ in rows:
        lines.append(f"| {k} | " + " | ".join(
            f"{baselines[rule][str(k)]['0']['mean']:.2f} / {baselines[rule][str(k)]['15']['mean']:.2f}"
            for rule in BASELINES) + " |")
    lines += ["", "## Training budget and time to accuracy", "",
              "Time to accuracy: the first greedy evaluation during training (`eval.blocks` blocks of 100, every",
              "`eval.interval_replications`) at or above the paper's within-0-ft figure.", "",
              "| tasks | trained for | action steps | replications | time to paper's 0-ft figure | best greedy evaluation |",
              "|---:|---:|---:|---:|---|---|"]

    def when(e: dict) -> str:
        return f"{e['within_0ft']:.0f}% at {e['wall_minutes']:.1f} min, {e['frames']:,} steps"

    for k, _, progress, reached, best in rows:
        lines.append(f"| {k} | {progress['wall_seconds'] / 60:.1f} min | {progress['frames']:,} | "
                     f"{progress['replications']:,} | {when(reached) if reached else 'not reached'} | {when(best)} |")
    overrides = " ".join(args.overrides)
    lines += ["", "## How this was made", "", "```bash",
              f"python tools/reproduce_table1.py --tasks {' '.join(tasks)} --seed {args.seed} --minutes {args.minutes}"
              + (f" {overrides}" if overrides else ""),
              "# or, per task count, from the shipped models:",
              f"python -m wh_rl.evaluate checkpoint=models/paper-4tasks.pt replications={args.replications} seed={args.seed}",
              "```", "",
              f"- {provenance()}.",
              "- Recipe: `conf/experiment/table1.yaml`; its deviations from the paper, what was tried and what these",
              "  results say: `docs/recipe.md`. Decision latency of these models: `docs/benchmarks.md`.",
              f"- Runs (not in the repository): `{args.runs.relative_to(ROOT) if args.runs.is_relative_to(ROOT) else args.runs}"
              "/<k>tasks` (training logs, checkpoints, evaluations); curves: `curves_<k>tasks.png` beside this file.", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--minutes", type=float, default=28.0, help="training wall-time budget per task count")
    parser.add_argument("--replications", type=int, default=10_000, help="evaluation replications (Table 1: 10,000)")
    parser.add_argument("--check-replications", type=int, default=500,
                        help="replications of the small evaluation that tests reproduce from the shipped models")
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "table1")
    parser.add_argument("--models", type=Path, default=ROOT / "models")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results")
    parser.add_argument("--report-only", action="store_true", help="skip training and evaluation")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for training, e.g. optim.lr=5e-4")
    args = parser.parse_args()
    bad = [k for k in args.tasks if str(k) not in PAPER_TABLE1]
    if bad:
        sys.exit(f"reproduce_table1: --tasks {bad}: the paper's Table 1 has 2, 3 and 4 tasks only")
    if not args.report_only:
        args.models.mkdir(parents=True, exist_ok=True)
        for task_count in args.tasks:
            reproduce(args, task_count)
    report(args)


if __name__ == "__main__":
    main()
