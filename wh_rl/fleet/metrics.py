"""A shift's figures: per replication, then mean and std over replications.

Waiting runs from a task's arrival to the moment a vehicle reaches its pickup cell;
the 95th percentile is numpy's (linear interpolation). Throughput and utilisation
count the shift's window only (``hours``): tasks delivered by its end per hour, and
the share of vehicle time between a claim and the unloading's end that falls inside
it. Lateness is ``max(0, done - due)`` over the tasks with a due time, and
``late_share`` the share of those delivered after it; ``weighted_tardiness_s`` weighs
each task's lateness by its class weight (``wh_rl.fleet.rules.class_weight``):
``sum(w * lateness) / sum(w)``. ``blocked_s_per_task`` is the mean time a trip took
beyond the same trip with no other vehicle (waiting for, or driving round, other
vehicles; 0 without congestion). ``decision_ms`` is wall time
(the only figure that is not a function of the seed). A figure with nothing to
measure (no due times, no choice among two or more tasks, no search) is None.
"""

from __future__ import annotations

import numpy as np

from wh_rl.config.fleet import ShiftConfig
from wh_rl.fleet.rules import class_weight
from wh_rl.fleet.shift import ShiftRecord

METRICS = (
    "tasks", "empty_travel_cells_per_task", "empty_travel_ft_per_task", "loaded_travel_cells_per_task",
    "loaded_travel_ft_per_task", "wait_s_mean", "wait_s_p95", "tasks_per_hour", "late_share", "lateness_s_mean",
    "weighted_tardiness_s", "blocked_s_per_task", "utilisation", "undelivered_at_end", "last_delivery_h", "decision_ms", "nearest_choice_share",
)
"""Every rule's figures, in report order."""
DQN_METRICS = ("dqn_search_share", "dqn_search_failed_share", "dqn_offered_nearest_share", "dqn_preselected_share")
"""The ``dqn`` rule's own: the share of choices that ran a search; of the searches, the
share that reached no task (and fell back), whose offered cells held an exact-nearest
open task, and that left open cells out (more than K)."""


def _share(flags: list[bool]) -> float | None:
    return float(np.mean(flags)) if flags else None


def replication_metrics(record: ShiftRecord, shift: ShiftConfig, cell_ft: float) -> dict[str, float | None]:
    """The figures of one simulated shift: ``METRICS``, and ``DQN_METRICS`` for the ``dqn`` rule."""
    hours, dqn = shift.hours, shift.rule == "dqn"
    deliveries = record.deliveries
    count = len(deliveries)
    end = hours * 3600.0
    empty = sum(d.empty_cells for d in deliveries) / count
    loaded = sum(d.loaded_cells for d in deliveries) / count
    waits = np.array([d.pickup_s - d.task.arrival_s for d in deliveries])
    due = [(d.done_s, d.task.due_s) for d in deliveries if d.task.due_s is not None]
    weights = [class_weight(shift, d.task.priority) for d in deliveries if d.task.due_s is not None]
    busy = sum(max(0.0, min(d.done_s, end) - min(d.assigned_s, end)) for d in deliveries)
    choices = [d for d in record.decisions if d.open_tasks >= 2]
    figures = {
        "tasks": float(count),
        "empty_travel_cells_per_task": empty,
        "empty_travel_ft_per_task": empty * cell_ft,
        "loaded_travel_cells_per_task": loaded,
        "loaded_travel_ft_per_task": loaded * cell_ft,
        "wait_s_mean": float(waits.mean()),
        "wait_s_p95": float(np.percentile(waits, 95)),
        "tasks_per_hour": sum(d.done_s <= end for d in deliveries) / hours,
        "late_share": _share([done > due_s for done, due_s in due]),
        "lateness_s_mean": float(np.mean([max(0.0, done - due_s) for done, due_s in due])) if due else None,
        "weighted_tardiness_s": float(np.average([max(0.0, done - due_s) for done, due_s in due], weights=weights))
        if due else None,
        "blocked_s_per_task": sum(d.blocked_s for d in deliveries) / count,
        "utilisation": busy / (record.vehicles * end),
        "undelivered_at_end": float(sum(d.done_s > end for d in deliveries)),
        "last_delivery_h": max(d.done_s for d in deliveries) / 3600.0,
        "decision_ms": 1e3 * record.rule_seconds / len(record.decisions),
        "nearest_choice_share": _share([d.distance == d.nearest_distance for d in choices]),
    }
    searched = [d for d in record.decisions if d.search is not None]
    if dqn:
        figures.update({
            "dqn_search_share": len(searched) / len(record.decisions),
            "dqn_search_failed_share": _share([d.search == "failed" for d in searched]),
            "dqn_offered_nearest_share": _share([d.offered_nearest for d in searched]),
            "dqn_preselected_share": _share([d.preselected for d in searched]),
        })
    return figures


def summarize(per_replication: list[dict[str, float | None]]) -> dict[str, dict[str, float | None]]:
    """``{name: {"mean", "std"}}`` over the replications where a figure exists (sample
    std, n-1; 0.0 for one value; both None where no replication has the figure)."""
    names = [name for name in (*METRICS, *DQN_METRICS) if any(name in r for r in per_replication)]
    summary = {}
    for name in names:
        values = np.array([r[name] for r in per_replication if r.get(name) is not None], dtype=float)
        summary[name] = {
            "mean": float(values.mean()) if values.size else None,
            "std": (float(values.std(ddof=1)) if values.size > 1 else 0.0) if values.size else None,
        }
    return summary
