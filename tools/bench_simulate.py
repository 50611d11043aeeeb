"""Shift simulation speed: an 8-hour shift, 10 vehicles, exactly 1,000 tasks, every rule,
with vehicles that pass through each other (``congestion`` off) and that block each other
(on, ``wh_rl.fleet.traffic``).

Goals: congestion off, under 10 s with ``nearest`` and ``dqn`` within 5 times that
(issue 12); congestion on, under 30 s with ``nearest`` and the learned dispatcher under
5 ms a decision (issue 42). The
tasks are the first 1,000 arrivals of replication 0's Poisson stream at 125 an hour
(``shift=paper``), so they span about 8 hours. Two timings of the same tasks:

- ``light``: ``shift=paper`` as shipped (1 s a cell, 10 s to load and to unload):
  vehicles are mostly idle, a free vehicle rarely has two tasks to choose from;
- ``busy``: slower vehicles (``--busy-cell-seconds``, ``--busy-handling-seconds``):
  queues form, so nearly every choice is a real one (and a dqn search).

Times are the wall time of ``wh_rl.fleet.shift.run_shift`` (events and choices), not the
start-up (imports, distance table, model load: printed apart), ``torch.get_num_threads()``
threads.

    python tools/bench_simulate.py --model models/paper-4tasks.pt
    python tools/bench_simulate.py --rules nearest dqn --scenarios busy
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import replace

import torch

from wh_rl.common.errors import UserError
from wh_rl.config.fleet import RULES, ShiftConfig, ShiftError, SimulateConfig
from wh_rl.decision.search import first_reached
from wh_rl.fleet import rules as dispatch
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.metrics import replication_metrics
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import prepare
from wh_rl.fleet.tasks import draw_tasks

TASKS, HOURS, VEHICLES, RATE = 1000, 8.0, 10, 125.0
NEAREST_GOAL_S, DQN_FACTOR = 10.0, 5.0
CONGESTED_GOAL_S, LEARNED_GOAL_MS = 30.0, 5.0
STATIONS = [[24, 7], [24, 18]]  # conf/shift/paper.yaml


def thousand_tasks(plan):
    """The first ``TASKS`` arrivals of a stream long enough to hold them."""
    longer = replace(plan.cfg.shift, hours=HOURS * 1.25)
    tasks = draw_tasks(plan.site, longer, 0)[:TASKS]
    if len(tasks) < TASKS:
        raise SystemExit(f"bench_simulate: the stream drew only {len(tasks)} tasks")
    return tasks


def full_search(selector, vehicles, tasks) -> list[int]:
    """``TaskSelector``'s own search to its step limit (what ``first_reached`` shortens)."""
    return selector(vehicles, tasks)["selected_task"].tolist()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="models/paper-4tasks.pt", help="the dqn rule's model")
    parser.add_argument("--dispatch-model", default="models/dispatch.pt", help="the learned rule's model")
    parser.add_argument("--congestion", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument("--rules", nargs="+", default=list(RULES[1:]) + ["dqn"], choices=RULES)
    parser.add_argument("--scenarios", nargs="+", default=["light", "busy"], choices=["light", "busy"])
    parser.add_argument("--busy-cell-seconds", type=float, default=4.0)
    parser.add_argument("--busy-handling-seconds", type=float, default=45.0, help="to load, and again to unload")
    parser.add_argument("--unbatched", action="store_true", help="also time dqn with batch_decisions=false")
    parser.add_argument("--full-search", action="store_true",
                        help="also time dqn with TaskSelector's own search (no stop when a search loops)")
    args = parser.parse_args()
    start = time.perf_counter()
    shift = ShiftConfig(rule="dqn", model=args.model, stations=STATIONS, vehicles=VEHICLES, hours=HOURS,
                        arrivals_per_hour=RATE, priority_shares=[0.7, 0.2, 0.1], due_after_s=[1800, 900, 300],
                        replications=1)
    try:
        plan = prepare(SimulateConfig(shift=shift))
    except UserError as err:
        raise SystemExit(f"bench_simulate: {err}") from None
    print(f"start-up (map, distance table, {args.model}): {time.perf_counter() - start:.1f} s; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    tasks = thousand_tasks(plan)
    print(f"{len(tasks)} tasks arriving over {tasks[-1].arrival_s / 3600:.2f} h, {VEHICLES} vehicles, "
          f"layout {plan.site.layout.name}")
    timings = {"light": {}, "busy": {"cell_seconds": args.busy_cell_seconds,
                                     "pickup_seconds": args.busy_handling_seconds,
                                     "dropoff_seconds": args.busy_handling_seconds}}
    warm = time.perf_counter()  # the site's BFS rows are computed when first asked for: not a rule's cost
    for scenario in args.scenarios:
        cfg = replace(plan.cfg.shift, rule="nearest", **timings[scenario])
        run_shift(plan.site, cfg, tasks, make_rule(cfg, plan.site, 0))
    print(f"warm-up (the distance rows of the cells the shifts use): {time.perf_counter() - warm:.1f} s")
    runs = [(rule, True, False) for rule in args.rules]
    runs += [("dqn", False, False)] * args.unbatched + [("dqn", True, True)] * args.full_search
    print("| scenario | congestion | rule | decisions | choices among 2+ | dqn searches | utilisation | wall s | "
          "ms/decision | vs nearest | goal |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    reference = {}  # (scenario, congestion) -> the first dqn run's decisions, which every other dqn run must repeat
    for scenario in args.scenarios:
        for congestion in args.congestion:
            nearest_s = None
            for rule, batch, full in runs:
                cfg = replace(plan.cfg.shift, rule=rule, batch_decisions=batch, congestion=congestion == "on",
                              model=args.dispatch_model if rule == "learned" else plan.cfg.shift.model,
                              **timings[scenario])
                dispatch.first_reached = full_search if full else first_reached
                try:
                    rule_made = make_rule(cfg, plan.site, 0, plan.model if rule == "dqn" else None)
                except ShiftError as err:
                    raise SystemExit(f"bench_simulate: {err}") from None
                began = time.perf_counter()
                record = run_shift(plan.site, cfg, tasks, rule_made)
                wall = time.perf_counter() - began
                nearest_s = wall if rule == "nearest" else nearest_s
                row(scenario, congestion, rule, batch, full, record, cfg, plan, wall, nearest_s, reference)


def goal(rule: str, congestion: str, wall: float, decision_ms: float) -> str:
    """The goal a row is held to, and whether it met it."""
    if rule == "nearest":
        budget = NEAREST_GOAL_S if congestion == "off" else CONGESTED_GOAL_S
    elif rule == "dqn" and congestion == "off":
        budget = DQN_FACTOR * NEAREST_GOAL_S
    elif rule == "learned":
        return f"< {LEARNED_GOAL_MS:g} ms/decision: {'met' if decision_ms < LEARNED_GOAL_MS else 'missed'}"
    else:
        return ""
    return f"< {budget:g} s: {'met' if wall < budget else 'missed'}"


def row(scenario, congestion, rule, batch, full, record, cfg, plan, wall, nearest_s, reference) -> None:
    """Print one table row: the run's counts, wall time, time a decision and its goal."""
    figures = replication_metrics(record, cfg, plan.site.layout.cell_ft)
    ratio = f"{wall / nearest_s:.1f}x" if nearest_s else "-"
    label = rule + (" (batch_decisions=false)" if not batch else "") + (" (TaskSelector's search)" if full else "")
    if rule == "dqn":
        same = reference.setdefault((scenario, congestion), record.decisions) == record.decisions
        label += "" if same else " (OTHER CHOICES than the first dqn run)"
    searches = sum(d.search is not None for d in record.decisions)
    real = sum(d.open_tasks >= 2 for d in record.decisions)
    print(f"| {scenario} | {congestion} | {label} | {len(record.decisions)} | {real} | "
          f"{searches if rule == 'dqn' else '-'} | {figures['utilisation']:.2f} | {wall:.2f} | "
          f"{figures['decision_ms']:.3f} | {ratio} | {goal(rule, congestion, wall, figures['decision_ms'])} |",
          flush=True)


if __name__ == "__main__":
    main()
