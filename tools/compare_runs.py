"""Training runs side by side, as one markdown table: what each changed, the budget it used and
its Table 1 figures, for probes of a recipe change against the recipe's own run.

    python tools/compare_runs.py runs/table1/4tasks/seed0 runs/probes/*_4tasks_seed0
    python tools/compare_runs.py --evaluate runs/probes/*    # score the runs not yet scored first

A run directory is a finished ``wh_rl.train`` run. Its greedy figures come from
``<run>/evaluate/eval.json``, the Table 1 protocol of ``tools/reproduce_table1.py``;
``--evaluate`` writes it where it is missing (``--replications``, ``--eval-seed``: the table's
scenarios by default). The "best" and "time to paper" columns read the evaluations made during
training (``logs/scalars/eval``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from reproduce_table1 import Run, evaluate_runs, evaluation, scored, time_to_accuracy  # noqa: E402

from wh_rl.evaluate import PAPER_TABLE1, format_stat  # noqa: E402

COMMON = {"train.progress=false"}
"""Overrides every scripted run passes, left out of the table."""


def load_run(directory: Path) -> tuple[Run, list[str], dict]:
    """The run, its command-line overrides and its training summary; a clear exit if unfinished."""
    summary_path = directory / "train_summary.json"
    if not summary_path.is_file():
        sys.exit(f"compare_runs: {summary_path} not found: {directory} is not a finished training run")
    config = yaml.safe_load((directory / ".hydra" / "config.yaml").read_text())
    overrides = yaml.safe_load((directory / ".hydra" / "overrides.yaml").read_text()) or []
    run = Run(config["task_count"], config["seed"], config["experiment"], directory)
    return run, [o for o in overrides if o not in COMMON], json.loads(summary_path.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="finished wh_rl.train run directories")
    parser.add_argument("--evaluate", action="store_true", help="score the runs without evaluate/eval.json first")
    parser.add_argument("--replications", type=int, default=10_000)
    parser.add_argument("--eval-seed", type=int, default=0)
    args = parser.parse_args()
    loaded = [load_run(d) for d in args.runs]
    if args.evaluate:
        evaluate_runs([r for r, _, _ in loaded], args.replications, args.eval_seed)
    unscored = [str(r.directory) for r, _, _ in loaded if not scored(r)]
    if unscored:
        sys.exit(f"compare_runs: no evaluate/eval.json in {', '.join(unscored)} (rerun with --evaluate)")
    print("| run | overrides | threads | updates | action steps | greedy within 0 ft | no selection | "
          "best evaluation during training | time to the paper's figure |")
    print("|---|---|---:|---:|---:|---:|---:|---|---|")
    for r, overrides, summary in loaded:
        figures = evaluation(r)
        progress = summary["progress"]
        reached, best = time_to_accuracy(r.directory, PAPER_TABLE1[str(r.task_count)]["0"][0])
        when = f"{reached['wall_minutes']:.1f} min" if reached else "not reached"
        print(f"| {r.directory} | {' '.join(f'`{o}`' for o in overrides)} | {summary.get('threads', '-')} | "
              f"{progress['updates']:,} | {progress['frames']:,} | {format_stat(figures['0'])} | "
              f"{figures['no_selection']:.2f}% | {best['within_0ft']:.0f}% at {best['wall_minutes']:.1f} min | {when} |")


if __name__ == "__main__":
    main()
