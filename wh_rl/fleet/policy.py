"""The parametrised assignment (``shift.rule=policy``): ``rolling_horizon``'s assignment of free and
soon-free vehicles to the open tasks, with a richer cost whose parameters (``shift.urgency_weight_s``,
``shift.horizon_s`` and ``shift.policy``) are the policy that policy search fits on the shift's figures.

The cost of vehicle row ``v`` taking task ``j`` (seconds; ``linear_sum_assignment`` minimises the sum):

- ``reach[v, j]``: the travel to the pickup, plus the wait until a soon-free vehicle is free;
- ``- urgency_weight_s * urgency_j - age_weight * (now - arrival_j)`` (``hungarian_urgency``'s terms);
- ``+ loaded_weight * loaded_j``: the loaded leg's seconds;
- ``- slack_weight_s * w_j * exp(-max(slack, 0) / slack_scale_s)``: the pressure of the slack left after the
  trip (``slack = due_j - now - reach - service_j``; ATCS, Lee, Bhaskaran and Pinedo 1997), ``w_j`` the
  class weight; 0 for a task with no due time;
- ``+ next_weight * next_j``: the expected empty leg after it, from ``j``'s drop-off to a pickup drawn as
  the arrivals draw them (the mean over the task candidates);
- ``+ traffic_weight_s * reserved_j``: the vehicle ticks reserved near the pickup, a tick of the next
  minute (``wh_rl.fleet.traffic.Traffic.reserved_near``; 0 without congestion);
- ``+ value_weight_s * V(after)``: the learned cost to go of the vehicle's post-decision state (at ``j``'s
  drop-off, free in ``free_in`` = reach + service seconds, the other open tasks by class; ``wh_rl.fleet.value``).
  Not discounted by ``gamma ** free_in``: V counts only the vehicle's own tasks, and a discount to when it is
  free would make a longer trip (a soon-free row) look cheaper, though the tasks it leaves wait for the others;
  ``free_in`` is one of V's inputs instead. The model is read only where the weight is set;
- with ``idle_cost_s`` set, each row may also stay free at that cost (a vehicle takes no task dearer).

A task given to a soon-free vehicle stays open for now, as in ``rolling_horizon``. With every term at zero
(and ``idle_cost_s`` null) it decides exactly as ``rolling_horizon`` (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wh_rl.config.fleet import ShiftConfig
from wh_rl.fleet.rules import AssignmentRule, class_weight
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task

IDLE = 1e12
"""The cost of an idle column that is not the row's own (never chosen)."""


class PolicyRule(AssignmentRule):
    """``shift.rule=policy`` (see the module)."""

    def __init__(self, site: Site, shift: ShiftConfig, value: tuple | None = None):
        """``value``: a learned value and its weight (``(Value, seconds)``) given in place of the shift's
        ``policy.value_model`` and ``policy.value_weight_s`` (``shift.rule=learned``'s, from its model file)."""
        super().__init__(site, shift, shift.urgency_weight_s, shift.horizon_s, shift.age_weight)
        self.policy = shift.policy
        self.traffic = None  # the shift's reservations, set by wh_rl.fleet.shift.start_shift
        self._candidates = site.layout.task_candidate.flatten().nonzero().flatten().numpy()
        self._next: dict[int, float] = {}  # drop-off cell -> its mean empty leg to a task candidate
        self.value, self.value_weight_s = value if value is not None else (None, 0.0)
        if self.value is None and self.policy.value_weight_s:
            from wh_rl.fleet.value import load_value

            self.value, self.value_weight_s = load_value(self.policy.value_model, shift), self.policy.value_weight_s
        if self.value is not None:
            from wh_rl.fleet.value import Features

            self.features = Features(site, shift)

    def costs(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        policy, shift = self.policy, self.shift
        reach = self.reach(cells, tasks, now, busy)
        cost = self.less_urgency(reach, tasks, now)
        loaded = np.array([self.site.distance[t.pickup, t.dropoff] for t in tasks], dtype=np.float64) * \
            shift.cell_seconds
        if policy.loaded_weight:
            cost = cost + policy.loaded_weight * loaded[None]
        if policy.slack_weight_s:
            service = shift.pickup_seconds + loaded + shift.dropoff_seconds
            due = np.array([np.inf if t.due_s is None else t.due_s for t in tasks])
            weight = np.array([0.0 if t.due_s is None else class_weight(shift, t.priority) for t in tasks])
            slack = np.maximum(due[None] - now - reach - service[None], 0.0)
            cost = cost - policy.slack_weight_s * weight[None] * np.exp(-slack / policy.slack_scale_s)
        if policy.next_weight:
            cost = cost + policy.next_weight * np.array([self._next_leg(t.dropoff) for t in tasks])[None]
        if policy.traffic_weight_s and self.traffic is not None:
            pickups = [t.pickup for t in tasks]
            cost = cost + policy.traffic_weight_s * self.traffic.reserved_near(pickups, int(now / shift.cell_seconds))[None]
        if self.value is not None:
            cost = cost + self.value_weight_s * self.after_value(reach, loaded, tasks, now)
        return cost

    def after_value(self, reach: np.ndarray, loaded: np.ndarray, tasks: Sequence[Task], now: float) -> np.ndarray:
        """``V(after)`` of each row taking each task (``[rows, tasks]``)."""
        free_in = reach + (self.shift.pickup_seconds + loaded + self.shift.dropoff_seconds)[None]
        onehot = np.eye(self.features.classes)[[t.priority for t in tasks]]
        open_by_class = onehot.sum(axis=0)[None] - onehot  # the others still open, by class: [tasks, classes]
        dropoffs = np.broadcast_to(np.array([t.dropoff for t in tasks]), reach.shape)
        after = self.features.of(dropoffs, free_in, np.broadcast_to(open_by_class, (*reach.shape, onehot.shape[1])),
                                 now)
        return self.value(after)

    def _next_leg(self, dropoff: int) -> float:
        """The mean empty leg from ``dropoff`` to a task candidate, seconds."""
        if dropoff not in self._next:
            self._next[dropoff] = float(self.site.distance[dropoff][self._candidates].mean()) * self.shift.cell_seconds
        return self._next[dropoff]

    def assignment(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        """``costs``, and with ``idle_cost_s`` a "stay free" column per row at that cost."""
        cost = self.costs(cells, tasks, now, busy)
        if self.policy.idle_cost_s is None:
            return cost
        idle = np.full((cost.shape[0], cost.shape[0]), IDLE)
        np.fill_diagonal(idle, self.policy.idle_cost_s)
        return np.concatenate([cost, idle], axis=1)
