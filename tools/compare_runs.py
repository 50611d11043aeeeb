"""Training runs side by side, as one markdown table: what each changed, the budget it used and
its Table 1 figures, for probes of a recipe change against the recipe's own run.

    python tools/compare_runs.py runs/table1/4tasks/seed0 runs/probes/*_4tasks_seed0
    python tools/compare_runs.py --evaluate runs/probes/*    # score the runs not yet scored first
    python tools/compare_runs.py --curve 100000 runs/table1/4tasks/seed0 runs/probes/*_4tasks_seed0

A run directory is a finished ``wh_rl.train`` run, or its record (``docs/results/runs/...``: its
overrides are not kept there, the column says so). Its greedy figures come from
``<run>/evaluate/eval.json``, the Table 1 protocol of ``tools/reproduce_table1.py``;
``--evaluate`` writes it where it is missing (``--replications``, ``--eval-seed``: the table's
scenarios by default). The "best" and "time to paper" columns read the evaluations made during
training (``logs/scalars/eval``); ``--curve STEPS`` adds a second table of them: each run's mean
within 0 ft over the evaluations in each stretch of STEPS action steps (after its start, up to and
including its end), so two runs' learning curves can be read side by side.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from wh_rl.common.cli import at_least_one
from wh_rl.learner.evaluation import format_stat
from wh_rl.study.records import (
    Run,
    checked_config,
    evaluation,
    paper_timing,
    scored,
    train_summary,
    training_evaluations,
)
from wh_rl.study.table1 import evaluate_runs

COMMON = {"train.progress=false"}
"""Overrides every scripted run passes, left out of the table."""


def load_run(directory: Path) -> tuple[Run, list[str] | None, dict]:
    """The run (a run directory, or its record from ``tools/reproduce_table1.py``), its command-line
    overrides (None for a record, which does not keep them) and its training summary; a clear exit
    naming the file if it is unfinished or a file of it cannot be read."""
    summary_path = directory / "train_summary.json"
    if not summary_path.is_file():
        sys.exit(f"compare_runs: {summary_path} not found: {directory} is not a finished training run")
    config = checked_config(directory, "compare_runs")
    overrides_path = directory / ".hydra" / "overrides.yaml"
    overrides = None
    if overrides_path.is_file():
        try:
            overrides = yaml.safe_load(overrides_path.read_text()) or []
        except (yaml.YAMLError, UnicodeDecodeError) as err:
            sys.exit(f"compare_runs: {overrides_path}: not readable YAML ({type(err).__name__})")
        if not isinstance(overrides, list):
            sys.exit(f"compare_runs: {overrides_path}: not Hydra's list of overrides")
    summary = train_summary(directory, "compare_runs")
    run = Run(config["task_count"], config["seed"], config.get("experiment", "table1"), directory)
    return run, None if overrides is None else [o for o in overrides if o not in COMMON], summary


def table_row(r: Run, overrides: list[str] | None, summary: dict, curve: list[dict]) -> str:
    """One run's row (``curve``: its ``training_evaluations``); a clear exit naming the file if its
    evaluation cannot be read."""
    figures = evaluation(r, "compare_runs")
    reached, best = paper_timing(curve, r.task_count)
    changed = "(a record: not kept)" if overrides is None else " ".join(f"`{o}`" for o in overrides)
    when = f"{reached['wall_minutes']:.1f} min" if reached else "not reached"
    progress = summary["progress"]
    return (f"| {r.directory} | {changed} | {summary.get('threads', '-')} | {progress['updates']:,} | "
            f"{progress['frames']:,} | {format_stat(figures['0'])} | {figures['no_selection']:.2f}% | "
            f"{best['within_0ft']:.0f}% at {best['wall_minutes']:.1f} min | {when} |")


def curve_table(runs: list[Run], curves: list[list[dict]], steps: int) -> list[str]:
    """The ``--curve`` table of ``runs`` and their ``training_evaluations``: a row per run, a column
    per stretch of ``steps`` action steps up to the longest run's last evaluation, each cell the mean
    within 0 ft of the run's evaluations in that stretch (``-`` where it made none)."""
    stretches = -(-max(e["frames"] for curve in curves for e in curve) // steps)

    def label(i: int) -> str:
        return "–".join(f"{n // 1000:,}k" if n % 1000 == 0 and n else f"{n:,}" for n in (i * steps, (i + 1) * steps))

    def cell(curve: list[dict], i: int) -> str:
        values = [e["within_0ft"] for e in curve if i * steps < e["frames"] <= (i + 1) * steps]
        return f"{sum(values) / len(values):.1f}" if values else "-"

    return ([f"| run | {' | '.join(label(i) for i in range(stretches))} |", "|---|" + "---:|" * stretches]
            + [f"| {r.directory} | {' | '.join(cell(curve, i) for i in range(stretches))} |"
               for r, curve in zip(runs, curves)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="finished wh_rl.train run directories or their records")
    parser.add_argument("--evaluate", action="store_true", help="score the runs without evaluate/eval.json first")
    parser.add_argument("--replications", type=int, default=10_000)
    parser.add_argument("--eval-seed", type=int, default=0)
    parser.add_argument("--curve", type=at_least_one, metavar="STEPS",
                        help="also print the training evaluations' mean within 0 ft per STEPS action steps")
    args = parser.parse_args()
    loaded = [load_run(d) for d in args.runs]
    if args.evaluate:
        evaluate_runs([r for r, _, _ in loaded], args.replications, args.eval_seed)
    unscored = [str(r.directory) for r, _, _ in loaded if not scored(r)]
    if unscored:
        sys.exit(f"compare_runs: no evaluate/eval.json in {', '.join(unscored)} (rerun with --evaluate)")
    runs = [r for r, _, _ in loaded]
    curves = [training_evaluations(r.directory, "compare_runs") for r in runs]  # a damaged curve: one clear exit
    rows = [table_row(*each, curve) for each, curve in zip(loaded, curves)]  # all read before printing: never half a table
    curve = [] if args.curve is None else curve_table(runs, curves, args.curve)
    print("| run | overrides | threads | updates | action steps | greedy within 0 ft | no selection | "
          "best evaluation during training | time to the paper's figure |")
    print("|---|---|---:|---:|---:|---:|---:|---|---|")
    print("\n".join(rows))
    if curve:
        print(f"\nTraining evaluations within 0 ft (%), mean per {args.curve:,} action steps:\n")
        print("\n".join(curve))


if __name__ == "__main__":
    main()
