"""How the hindsight reference converges with the solver's time (``shift.hindsight_seconds``) and
its window (``wh_rl.fleet.hindsight.WINDOW_TASKS``; 0: the whole shift in one routing problem).

For one shift (``wh_rl.simulate`` overrides), every replication is planned with each time limit
of ``--seconds`` and each window of ``--windows``, warm-started from the first rule of
``shift.hindsight_starts`` (default rolling_horizon with the shift's weights; the others are not
candidates here); the table gives, per limit, the model's cost against the warm start's, the
share of replications where the solver's plan was kept (its executed score, p95 wait plus
``SCORE_TARDINESS_WEIGHT`` x weighted tardiness, no worse than the warm start's), and the executed
figures, beside the warm start rule's own. Replications run on ``--jobs`` processes (``wh_rl.common.engine``).

    tools/run python tools/hindsight_convergence.py --jobs 2 shift=paper shift.vehicles=3 \\
        shift.arrivals_per_hour=281 shift.hours=1 shift.replications=10 shift.urgency_weight_s=1000 \\
        shift.horizon_s=80 --seconds 1 2 5 10 --windows 120 0
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

from wh_rl.common.engine import run_jobs
from wh_rl.common.errors import UserError
from wh_rl.config.fleet import ShiftError
from wh_rl.fleet import hindsight
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.metrics import replication_metrics
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import compose, prepare

FIGURES = ("wait_s_p95", "weighted_tardiness_s", "wait_s_mean")


def replication(job: tuple[list[str], int, list[tuple[float, int]]]) -> dict:
    """One replication: the warm start rule's figures, and per (time limit, window) the plan's (see the module)."""
    overrides, r, limits = job
    plan = prepare(compose(overrides))
    site, shift, tasks = plan.site, plan.cfg.shift, plan.tasks[r]
    online = hindsight.start_shift(shift, shift.hindsight_starts[0])
    rule = replication_metrics(run_shift(site, online, tasks, make_rule(online, site, r)), online, 1.0)
    rows = {}
    for seconds, window in limits:
        planned = hindsight.plan(site, replace(shift, hindsight_seconds=seconds), tasks,
                                 [(online, make_rule(online, site, r))], window)
        figures = replication_metrics(run_shift(site, shift, tasks, hindsight.PlanRule(planned.orders, planned.not_before)), shift, 1.0)
        rows[seconds, window] = {"cost_ratio": planned.solved_cost / planned.start_cost, "kept": planned.solver_kept,
                         **{key: figures[key] or 0.0 for key in FIGURES}}
    return {"rule": {key: rule[key] or 0.0 for key in FIGURES}, "limits": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", nargs="+", type=float, default=[1.0, 2.0, 5.0, 10.0])
    parser.add_argument("--windows", nargs="+", type=int, default=[hindsight.WINDOW_TASKS],
                        help="tasks a routing problem (0: the whole shift)")
    parser.add_argument("--jobs", type=int, default=1, help="local processes")
    parser.add_argument("overrides", nargs="*", help="wh_rl.simulate overrides of the shift (before --seconds)")
    args = parser.parse_args(argv)
    if args.jobs < 1 or min(args.seconds) <= 0 or min(args.windows) < 0:
        parser.error("--jobs must be at least 1, every --seconds positive and every --windows at least 0")
    overrides = [*args.overrides, "shift.rule=hindsight"]
    try:
        cfg = compose(overrides)
        prepare(cfg)
        if not cfg.shift.hindsight_starts:
            raise ShiftError("shift.hindsight_starts=[]: give the rule to start from")
    except UserError as err:
        print(f"hindsight_convergence: {err}", file=sys.stderr)
        return 1
    started = time.monotonic()
    limits = [(seconds, window) for window in args.windows for seconds in args.seconds]
    jobs = [(overrides, r, limits) for r in range(cfg.shift.replications)]
    results = [result for _, result in sorted(run_jobs(replication, jobs, args.jobs))]
    start = cfg.shift.hindsight_starts[0].rule
    print(f"{cfg.shift.replications} replications, warm start {start}; "
          f"{(time.monotonic() - started) / 60:.1f} min with {args.jobs} process(es)\n")
    print("| plan | model cost / warm start's | solver's plan kept | p95 wait s | weighted tardiness s | mean wait s |")
    print("|---|---:|---:|---:|---:|---:|")
    mean = {key: np.mean([r["rule"][key] for r in results]) for key in FIGURES}
    print(f"| {start} (the warm start) | 1 | | "
          + " | ".join(f"{mean[key]:.1f}" for key in FIGURES) + " |")
    for seconds, window in limits:
        rows = [r["limits"][seconds, window] for r in results]
        shape = f"a window of {window} tasks" if window else "the whole shift"
        print(f"| hindsight, {seconds:g} s, {shape} | {np.mean([row['cost_ratio'] for row in rows]):.4f} | "
              f"{sum(row['kept'] for row in rows)}/{len(rows)} | "
              + " | ".join(f"{np.mean([row[key] for row in rows]):.1f}" for key in FIGURES) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
