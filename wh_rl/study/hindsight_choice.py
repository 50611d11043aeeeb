"""The study's hindsight row: one executed plan a replication, chosen across the point's replications at once.

A hindsight job (``shift.rule=hindsight``) reports per replication the plan nearest its candidates' ideal point
and the front of every plan it executed (``HindsightPlan.front``); every online rule's run on the same stream is
an executable plan too (its orders with its assignment times repeat it: ``PlanRule``). Judged one replication
at a time, a plan that is best on one figure may leave the point's mean above some rule on the other; a planner
that knows every stream can instead spend the slack of one replication on another. ``choose_plans`` picks one
option a replication so that the point's mean p95 wait and mean weighted tardiness are both at most ``t`` times
the lowest of any online rule's, ``t`` as small as it can be (the ideal point, relative): a multiple-choice
integer program, solved exactly by scipy's ``milp`` (HiGHS). ``t <= 1`` is the goal: at or below every rule.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from wh_rl.fleet.hindsight import goal_figures

PLAN = "plan"
"""The source named for an option of the hindsight job's own (its plan or its front)."""


def choose_plans(options: list[np.ndarray], target: np.ndarray) -> tuple[list[int], float]:
    """Per replication the index of one of its ``options`` (``[k_r, 2]``: p95 wait, weighted tardiness) with the
    means over the replications at most ``t * target`` on both figures, ``t`` the least it can be, and of those
    choices the one with the least sum of the two means, each relative to its target; and ``t``. A zero target
    asks for zero on that figure (an option with it exists when a rule has it)."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    sizes = [len(o) for o in options]
    if not sizes or min(sizes) == 0:
        raise ValueError("choose_plans: every replication needs at least one option")
    count, replications, target = sum(sizes), len(options), np.asarray(target, dtype=float)
    stacked, starts = np.concatenate(options), np.cumsum([0] + sizes[:-1])
    one_each = np.zeros((replications, count + 1))
    for r, start in enumerate(starts):
        one_each[r, start:start + sizes[r]] = 1.0
    constraints = [LinearConstraint(one_each, 1.0, 1.0),
                   LinearConstraint(np.hstack([stacked.T / replications, -target[:, None]]), -np.inf, 0.0)]
    integrality = np.r_[np.ones(count), 0.0]

    def solve(cost: np.ndarray, most_t: float):
        solution = milp(cost, integrality=integrality, constraints=constraints,
                        bounds=Bounds(0.0, np.r_[np.ones(count), most_t]), options={"mip_rel_gap": 0.0})
        if solution.x is None:
            raise ValueError(f"choose_plans: no choice meets a zero target ({solution.message})")
        return solution.x

    least_t = solve(np.r_[np.zeros(count), 1.0], np.inf)[-1]
    relative = np.where(target > 0, 1.0 / np.where(target > 0, target, 1.0), 0.0)  # a zero target is met exactly
    picked = solve(np.r_[stacked @ relative / replications, 0.0], least_t * (1 + 1e-9) + 1e-12)[:-1].round() > 0
    return [int(np.flatnonzero(picked[start:start + size])[0]) for start, size in zip(starts, sizes)], float(least_t)


def hindsight_row(job_figures: list[dict], online: dict[str, list[dict]], kept: tuple[str, ...]) -> dict:
    """The study's hindsight entry from the job's per-replication figures (each with its ``front``, where the job
    reported one) and each online rule's per-replication figures on the same streams: ``per_replication`` of
    the chosen plans (the ``kept`` figures), where they came from (``chosen``: how many replications took the
    job's own plans, how many each rule's run; a run with the figures of one of the job's plans counts as the
    job's), ``t`` (``choose_plans``) and ``front_plans``, the mean size of the job's fronts."""
    options, sources = [], []
    for r, figures in enumerate(job_figures):
        mine = [figures] + list(figures.get("front", ()))
        shown = {goal_figures(f) for f in mine}  # a run with the figures of one of the job's plans is that choice
        theirs = [(rule, runs[r]) for rule, runs in online.items() if goal_figures(runs[r]) not in shown]
        options.append(mine + [run for _, run in theirs])
        sources.append([PLAN] * len(mine) + [rule for rule, _ in theirs])
    target = np.array([min(np.mean([goal_figures(f)[k] for f in runs]) for runs in online.values()) for k in range(2)])
    chosen, ratio = choose_plans([np.array([goal_figures(f) for f in row]) for row in options], target)
    picked = [row[k] for row, k in zip(options, chosen)]
    return {"per_replication": {name: [f.get(name) for f in picked] for name in kept},
            "chosen": dict(Counter(row[k] for row, k in zip(sources, chosen))), "t": ratio,
            "front_plans": float(np.mean([len(f.get("front", ())) for f in job_figures]))}
