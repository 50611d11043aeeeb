"""Reproduce the paper's Table 1: train 2, 3 and 4 tasks for several seeds, evaluate, report.

1. ``python -m wh_rl.train experiment=table1 task_count=<k> seed=<s> train.max_frames=<f>``
   into ``<runs>/<k>tasks/seed<s>`` for every task count and seed (the budget: ``--frames``
   action steps or ``--minutes`` of wall time, by default the recipe's own), ``--jobs`` at a time
   (each its own process, one thread each; a finished run is kept, an interrupted one
   resumed); with ``--paper-preset`` also ``experiment=paper`` (the literal reading of the
   paper) at the same budget into ``<runs>/paper_preset/<k>tasks`` (first seed);
2. each run's greedy policy exported (``wh_rl.learner.policy.export_model``) and evaluated with the
   Table 1 protocol (``python -m wh_rl.evaluate ... replications=10000 seed=<eval seed>``:
   every run on the same scenarios, the baselines beside it);
3. the best seed's model (within 0 ft) copied to ``<models>/paper-<k>tasks.pt`` and
   evaluated again on ``--check-replications`` for the test that the shipped models reproduce
   (``--no-ship`` leaves the shipped models and ``table1_check.json`` alone, ``--keep-shipped K``
   those of task count K: its entry in ``table1_check.json`` is carried over);
4. the time to accuracy of each run: the first greedy evaluation during training at or above
   the paper's within-0-ft figure (wall minutes and action steps).

Each evaluated run is recorded in ``<records>/<k>tasks/seed<s>`` (``<records>/paper_preset/<k>tasks``;
``--records`` defaults to ``<out>/runs``):
its training summary and curves, the config it trained with and its evaluations, a few hundred
kB to commit beside the report, which is made from the records alone. A recorded run counts as
finished and scored even when its run directory is gone (a new checkout), so a table can be
trained over several sessions. The best recorded seed of each task count, seeds recorded by
earlier invocations included, also keeps its exported ``model.pt`` (about 7 MB) in its record, and
no other seed does, so that a later checkout can still ship it.

Then ``<out>/table1.json`` (per task count: the mean over seeds, ``seeds``, ``best_seed``, and
``paper_preset``), ``<out>/table1.md`` (seed mean, worst seed, paper, literal preset,
baselines, time to accuracy, commands, machine, commit, date) and the learning curves
``<out>/curves_<k>tasks.png`` of the best seeds.

    python tools/reproduce_table1.py --seeds 0 1 2 --paper-preset      # the whole table
    python tools/reproduce_table1.py --tasks 4 --seeds 0 --frames 2000000 optim.lr=5e-4
    python tools/reproduce_table1.py --tasks 4 --seeds 0 --minutes 30  # a wall-time budget instead
    python tools/reproduce_table1.py --seeds 0 1 2 --report-only       # rebuild the report from the records
    python tools/reproduce_table1.py --seeds 0 1 2 --no-train          # evaluate and report the finished runs

A report covers the runs that have been evaluated: a planned seed without one is left out of
the means and named as missing (``seeds_missing`` in ``table1.json``, a line in ``table1.md``).

The protocol lives in the package: ``wh_rl.study.table1`` (the runs, the jobs, shipping),
``wh_rl.study.records`` (a run's record and its figures), ``wh_rl.study.table1_report``.
"""

from __future__ import annotations

import argparse

from wh_rl.common.cli import at_least_one
from wh_rl.study.records import finished
from wh_rl.study.table1 import (
    add_budget_arguments,
    add_path_arguments,
    check_replications,
    check_task_counts,
    evaluate_all,
    planned_runs,
    resolve_budget,
    resolve_records,
    train_all,
)
from wh_rl.study.table1_report import report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (Table 1 goal: 0 1 2)")
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the evaluation scenarios (the same for every run)")
    add_budget_arguments(parser)
    parser.add_argument("--jobs", type=at_least_one, default=1, help="training runs at a time (2 cores here: at most 2)")
    parser.add_argument("--paper-preset", type=int, nargs="*", metavar="K",
                        help="also train experiment=paper (the literal reading) at the same budget, first seed, "
                             "for these task counts (none given: every --tasks)")
    parser.add_argument("--replications", type=int, default=10_000, help="evaluation replications (Table 1: 10,000)")
    parser.add_argument("--check-replications", type=int, default=500,
                        help="replications of the small evaluation that tests reproduce from the shipped models")
    add_path_arguments(parser)
    parser.add_argument("--report-only", action="store_true", help="skip training and evaluation (the report from the records)")
    parser.add_argument("--no-train", action="store_true",
                        help="skip training: evaluate the finished runs and report them (missing seeds are named)")
    parser.add_argument("--no-ship", action="store_true",
                        help="leave <models> and table1_check.json as they are (runs that should not replace the shipped models)")
    parser.add_argument("--keep-shipped", type=int, nargs="+", default=[], metavar="K",
                        help="task counts whose shipped model stays (a better one than this table's best seed)")
    parser.add_argument("overrides", nargs="*",
                        help="Hydra overrides for every run (the recipe itself lives in conf/experiment/table1.yaml), "
                             "e.g. layout=small train.replications=120 for a toy run")
    args = parser.parse_args()
    check_task_counts("reproduce_table1", {"--tasks": args.tasks, "--paper-preset": args.paper_preset or [],
                                           "--keep-shipped": args.keep_shipped})
    check_replications("reproduce_table1", {"--replications": args.replications,
                                            "--check-replications": args.check_replications})
    resolve_budget(args, "reproduce_table1")
    resolve_records(args)
    if not args.report_only:
        args.models.mkdir(parents=True, exist_ok=True)
        runs = planned_runs(args)
        if not args.no_train:
            train_all(args, runs)
        evaluate_all(args, [r for r in runs if finished(r)])
    report(args)


if __name__ == "__main__":
    main()
