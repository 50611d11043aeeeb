"""The study's engine from 1 to N local workers: one batch of the dispatch study's jobs (a shift
config each), timed with each worker count in one run, and the speed-up against one.

    tools/run python tools/bench_engine.py --workers 1 2
"""

from __future__ import annotations

import argparse
import sys
import time

from wh_rl.common.engine import run_jobs
from wh_rl.common.provenance import provenance
from wh_rl.study.dispatch import simulate


def batch(jobs: int) -> list[list[str]]:
    """``jobs`` shifts like the study's: paper map, 10 vehicles near capacity, the tuned rules."""
    rules = ("nearest", "hungarian", "hungarian_urgency", "rolling_horizon")
    return [["shift=paper", "shift.vehicles=10", "shift.arrivals_per_hour=480", "shift.hours=0.5",
             "shift.replications=2", f"shift.seed={i}", f"shift.rule={rules[i % len(rules)]}",
             "shift.urgency_weight_s=1000", "shift.horizon_s=80"] for i in range(jobs)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--jobs", type=int, default=12, help="shifts in the batch")
    args = parser.parse_args(argv)
    jobs = batch(args.jobs)
    simulate(jobs[0])  # warm this process's imports before the first timing
    print(f"{provenance()}\n\n{args.jobs} jobs (paper map, 10 vehicles, 480/h, 0.5 h, 2 replications each)\n")
    print("| workers | wall s | speed-up |\n|---:|---:|---:|")
    first = None
    for workers in args.workers:
        start = time.perf_counter()
        done = sum(1 for _ in run_jobs(simulate, jobs, workers))
        seconds = time.perf_counter() - start
        first = first or seconds
        assert done == len(jobs)
        print(f"| {workers} | {seconds:.1f} | {first / seconds:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
