"""Learning curves like the paper's Figures 6-8, from training runs' CSV logs.

For each run directory (``python -m wh_rl.train`` output with the CSV logger): the
share of replications within 0/5/10/15 ft of the closest task, per 100 replications.
Dashed: the training (exploration, epsilon-greedy) replications; solid: the greedy
evaluations (exploitation, epsilon = 0) made during training. One PNG per task count,
``curves_<k>tasks.png`` (``curves_<k>tasks_seed<s>.png`` when several runs share one).

    python tools/plot_curves.py outputs/2026-12-14/02-00-00 --out docs/results
    python tools/plot_curves.py runs/table1/* --out docs/results

Needs matplotlib: ``pip install -e .[plot]``.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from wh_rl.common.errors import UserError
from wh_rl.study.curves import CurveError, plot_run, run_config


def output_names(runs: list[Path]) -> list[str]:
    """Each run's PNG: ``curves_<k>tasks.png``, with ``_seed<s>`` where runs share a task count."""
    configs = [run_config(run) for run in runs]
    shared = Counter(cfg["task_count"] for cfg in configs)
    return [f"curves_{cfg['task_count']}tasks" + (f"_seed{cfg['seed']}" if shared[cfg["task_count"]] > 1 else "")
            + ".png" for cfg in configs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="wh_rl.train run directories")
    parser.add_argument("--out", type=Path, default=Path("."), help="folder for the PNG files")
    args = parser.parse_args(argv)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("plot_curves: matplotlib is not installed (pip install -e .[plot])", file=sys.stderr)
        return 2
    try:
        names = output_names(args.runs)
        if len(set(names)) < len(names):
            raise CurveError("two runs share a task count and a seed; plot them separately")
        for run, name in zip(args.runs, names):
            print(plot_run(run, args.out / name))
    except (UserError, OSError, KeyError) as err:
        print(f"plot_curves: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
