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
        policy = self.policy
        reach = self.reach(cells, tasks, now, busy)
        cost = self.less_urgency(reach, tasks, now)
        loaded = self.loaded(tasks)
        if policy.loaded_weight:
            cost = cost + policy.loaded_weight * loaded[None]
        if policy.slack_weight_s:
            weight, decay = self.slack_decay(reach, loaded, tasks, now)
            cost = cost - policy.slack_weight_s * weight[None] * decay
        if policy.next_weight:
            cost = cost + policy.next_weight * self.next_legs(tasks)[None]
        if policy.traffic_weight_s and self.traffic is not None:
            cost = cost + policy.traffic_weight_s * self.reserved(tasks, now)[None]
        if self.value is not None:
            cost = cost + self.value_weight_s * self.after_value(reach, loaded, tasks, now)
        return cost

    def terms(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> tuple[np.ndarray, dict]:
        """``reach`` and each linear term of the cost as it enters with a weight of 1 (``[rows, tasks]``, by its
        weight's key: the cost is ``reach`` plus the sum of weight times term, the value aside), for imitation
        (``wh_rl.study.imitation``)."""
        reach = self.reach(cells, tasks, now, busy)
        loaded = self.loaded(tasks)
        weight, decay = self.slack_decay(reach, loaded, tasks, now)
        reserved = self.reserved(tasks, now) if self.traffic is not None else np.zeros(len(tasks))
        rows = np.ones_like(reach)
        return reach, {"urgency_weight_s": -self.urgencies(tasks, now) * rows, "age_weight": -self.waited(tasks, now) * rows,
                       "policy.loaded_weight": loaded * rows, "policy.slack_weight_s": -(weight[None] * decay),
                       "policy.next_weight": self.next_legs(tasks) * rows, "policy.traffic_weight_s": reserved * rows}

    def loaded(self, tasks: Sequence[Task]) -> np.ndarray:
        """Each task's loaded leg, seconds."""
        return np.array([self.site.distance[t.pickup, t.dropoff] for t in tasks], dtype=np.float64) * \
            self.shift.cell_seconds

    def slack_decay(self, reach: np.ndarray, loaded: np.ndarray, tasks: Sequence[Task], now: float):
        """Each task's class weight (0 without a due time) and ``exp(-max(slack, 0) / slack_scale_s)`` of each row
        taking it (the ATCS pressure is the weight times this)."""
        shift = self.shift
        service = shift.pickup_seconds + loaded + shift.dropoff_seconds
        due = np.array([np.inf if t.due_s is None else t.due_s for t in tasks])
        weight = np.array([0.0 if t.due_s is None else class_weight(shift, t.priority) for t in tasks])
        slack = np.maximum(due[None] - now - reach - service[None], 0.0)
        return weight, np.exp(-slack / self.policy.slack_scale_s)

    def next_legs(self, tasks: Sequence[Task]) -> np.ndarray:
        return np.array([self._next_leg(t.dropoff) for t in tasks])

    def reserved(self, tasks: Sequence[Task], now: float) -> np.ndarray:
        """The vehicle ticks reserved near each task's pickup (``Traffic.reserved_near``)."""
        return self.traffic.reserved_near([t.pickup for t in tasks], int(now / self.shift.cell_seconds))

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
