"""Dispatching rules: which open task a free vehicle takes.

A rule answers for several free vehicles at once, all looking at the same open,
unclaimed tasks (in arrival order). Each answer is a ``Choice`` that names the task
and ``depends``: the tasks whose claim by an earlier vehicle could change it. The
dispatcher (``wh_rl.fleet.shift``) accepts the answers in the vehicles' order until one
depends on a task claimed before it, and asks again for the rest, so the choices are
exactly those made one vehicle at a time; a rule that is not ``batchable`` is asked
for one vehicle at a time. A ``joint`` rule (the assignments) decides for all free
vehicles together, and may keep a vehicle free (a None answer). A rule whose
``by_vehicle`` is true is also given the free vehicles' ids (``vehicles=``): the
hindsight plan's executor (``wh_rl.fleet.hindsight.PlanRule``) follows each vehicle's route.

Rules (ties go to the oldest task, then the lowest id):

- ``nearest``: the shortest exact path to the pickup;
- ``rectilinear``: the shortest Manhattan distance, ignoring racks (the shortest-
  travel-distance rule of Egbelu and Tanchoco, 1984);
- ``fcfs``: the oldest task;
- ``random``: uniform over the open tasks (its own seeded stream);
- ``priority_nearest``: the highest priority class, then the nearest;
- ``hungarian``: the minimum-cost assignment of all free vehicles to the open tasks,
  the cost a vehicle's exact path length to the pickup in seconds
  (``scipy.optimize.linear_sum_assignment``);
- ``hungarian_urgency``: the same, the cost less ``urgency_weight_s`` times the task's
  urgency (``urgency``) and less ``age_weight`` times the seconds it has waited (0 by
  default; a large weight takes the oldest tasks first, each by the vehicle nearest it);
- ``rolling_horizon``: ``hungarian_urgency`` that also counts the vehicles that become
  free within ``horizon_s`` (at their drop-off, the cost plus the wait until then); a
  task it gives to one of those stays open for now;
- ``policy``: ``rolling_horizon`` with the richer cost of ``shift.policy``
  (``wh_rl.fleet.policy``), whose parameters are what policy search fits;
- ``learned``: the learned dispatcher (``wh_rl.fleet.learned``): ``policy`` with the
  parameters that policy search fit for the site and fleet (``python -m wh_rl.train_dispatch``);
- ``hindsight``: not an online rule but the reference for them: a plan made knowing
  every arrival of the replication (``wh_rl.fleet.hindsight``), then executed;
- ``dqn``: a trained ``wh_rl.decision.selector.TaskSelector`` searches toward the ``K``
  (its training ``task_count``) open pickup cells nearest by Manhattan distance and
  takes the task it reaches; see ``DqnRule`` for the cases it does not search.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.decision.search import first_reached
from wh_rl.decision.selector import TaskSelector
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task
from wh_rl.learner.checkpoint import CheckpointError
from wh_rl.warehouse.layout import LayoutError

RULE_STREAM = 1
"""The random rule's stream (``np.random.default_rng([seed, replication, stream])``),
apart from the arrivals' so that the rule cannot change them."""


@dataclass(frozen=True, slots=True)
class Choice:
    """A vehicle's answer. ``search``: for ``dqn``, ``"found"`` or ``"failed"`` when a
    search ran (None otherwise); ``offered_nearest``: whether the cells it searched
    held an exact-nearest open task; ``preselected``: whether open pickup cells were
    left out (more than ``K``)."""

    task: Task
    depends: frozenset[int]
    search: str | None = None
    offered_nearest: bool | None = None
    preselected: bool | None = None


class KeyRule:
    """The open task with the smallest ``key(vehicle cell, task)``; the choice depends
    only on that task (removing any other leaves the minimum where it is)."""

    batchable, joint = True, False

    def __init__(self, key: Callable[[int, Task], tuple]):
        self.key = key

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=()) -> list[Choice]:
        chosen = [min(tasks, key=lambda task, cell=cell: self.key(cell, task)) for cell in cells]
        return [Choice(task, frozenset((task.id,))) for task in chosen]


class RandomRule:
    """A uniform draw over the open tasks, one vehicle at a time (a draw depends on them all)."""

    batchable, joint = False, False

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=()) -> list[Choice]:
        everything = frozenset(task.id for task in tasks)
        return [Choice(tasks[int(self.rng.integers(len(tasks)))], everything) for _ in cells]


class DqnRule:
    """A trained selector's choice among the ``k`` open pickup cells nearest by
    Manhattan distance (ties: the cell whose oldest task is older).

    Several open tasks on one cell are one target, standing for its oldest task. The
    rule does not search where there is nothing to choose: with one open pickup cell
    it takes its oldest task, and a vehicle standing on an open pickup cell takes that
    cell's oldest task (the search env cannot place a task under the vehicle). With
    fewer open cells than ``k`` the search sees just those (the network reads the map
    image, which takes any number of tasks; repeating a cell to pad is impossible, two
    tasks cannot share a cell). A search that reaches no task within the selector's
    ``env.max_steps`` falls back to the Manhattan-nearest offered cell. Searches of
    the vehicles asked together run as one batch, each stopped once it loops
    (``wh_rl.decision.search``: the same choices as ``TaskSelector``, sooner).
    """

    batchable, joint = True, False

    def __init__(self, site: Site, selector: TaskSelector):
        self.site = site
        self.selector = selector
        self.k = min(selector.cfg.task_count, site.layout.num_task_candidates - 1)  # the env needs a spare candidate

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=()) -> list[Choice]:
        by_cell: dict[int, list[Task]] = {}
        for task in tasks:  # arrival order: each list's first task is its oldest
            by_cell.setdefault(task.pickup, []).append(task)
        choices: list[Choice | None] = [None] * len(cells)
        searches = []
        for i, cell in enumerate(cells):
            if cell in by_cell or len(by_cell) == 1:
                target = cell if cell in by_cell else next(iter(by_cell))
                choices[i] = Choice(by_cell[target][0], frozenset(t.id for t in by_cell[target]))
                continue
            ranked = sorted(by_cell, key=lambda c, v=cell: (self.site.rectilinear(v, c), by_cell[c][0].arrival_s,
                                                            by_cell[c][0].id))
            searches.append((i, cell, ranked[:self.k], len(ranked) > self.k))
        if searches:
            vehicles = torch.tensor([self.site.rc(cell) for _, cell, _, _ in searches])
            offered = torch.tensor([[self.site.rc(c) for c in cand] for _, _, cand, _ in searches])
            selected = first_reached(self.selector, vehicles, offered)
            for (i, cell, cand, preselected), pick in zip(searches, selected):
                distances = self.site.distance[cell]
                nearest = min(int(distances[c]) for c in by_cell)
                target = cand[pick] if pick >= 0 else cand[0]
                choices[i] = Choice(by_cell[target][0], frozenset(t.id for c in cand for t in by_cell[c]),
                                    search="found" if pick >= 0 else "failed",
                                    offered_nearest=min(int(distances[c]) for c in cand) == nearest,
                                    preselected=preselected)
        return choices


def class_weight(shift: ShiftConfig, priority: int) -> float:
    """The weight of priority class ``priority`` (``shift.priority_weights``; null: ``priority + 1``)."""
    return float(shift.priority_weights[priority]) if shift.priority_weights else float(priority + 1)


def urgency(shift: ShiftConfig, task: Task, now: float) -> float:
    """How pressing ``task`` is at ``now``: its class weight times the share of its due
    window (arrival to due time) gone by, past 1 once it is late; 0 without a due time."""
    if task.due_s is None:
        return 0.0
    return class_weight(shift, task.priority) * (now - task.arrival_s) / max(task.due_s - task.arrival_s, 1e-9)


class AssignmentRule:
    """``hungarian``, ``hungarian_urgency`` and ``rolling_horizon`` (the module's list):
    one ``linear_sum_assignment`` over a cost matrix of vehicles by open tasks."""

    batchable, joint = True, True

    def __init__(self, site: Site, shift: ShiftConfig, urgency_weight_s: float, horizon_s: float | None,
                 age_weight: float = 0.0):
        self.site, self.shift = site, shift
        self.urgency_weight_s, self.horizon_s, self.age_weight = urgency_weight_s, horizon_s, age_weight

    def reach(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        """Seconds until each row's vehicle could reach each task's pickup: rows the free vehicles, then
        (``rolling_horizon``) the busy ones free within the horizon (at their drop-off, once free)."""
        pickups = np.fromiter((task.pickup for task in tasks), dtype=np.int64, count=len(tasks))
        seconds = self.shift.cell_seconds
        starts = [(cell, 0.0) for cell in cells]
        if self.horizon_s is not None:
            starts += [(cell, free_at - now) for cell, free_at in busy if free_at - now <= self.horizon_s]
        return np.stack([self.site.distance[cell][pickups] * seconds + ready for cell, ready in starts])

    def costs(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        """Rows as ``reach``'s; columns: the tasks; seconds."""
        return self.less_urgency(self.reach(cells, tasks, now, busy), tasks, now)

    def less_urgency(self, reach: np.ndarray, tasks: Sequence[Task], now: float) -> np.ndarray:
        """``reach`` less ``urgency_weight_s`` times each task's urgency and ``age_weight`` times its wait so far."""
        cost = reach
        if self.urgency_weight_s:
            cost = cost - self.urgency_weight_s * self.urgencies(tasks, now)
        if self.age_weight:
            cost = cost - self.age_weight * self.waited(tasks, now)
        return cost

    def urgencies(self, tasks: Sequence[Task], now: float) -> np.ndarray:
        """Each task's ``urgency`` at ``now``."""
        return np.array([urgency(self.shift, task, now) for task in tasks])

    @staticmethod
    def waited(tasks: Sequence[Task], now: float) -> np.ndarray:
        """The seconds each task has waited at ``now``."""
        return np.array([now - task.arrival_s for task in tasks])

    def assignment(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        """The matrix ``choose`` assigns on: ``costs``; a column past the tasks means "stay free"."""
        return self.costs(cells, tasks, now, busy)

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=()) -> list[Choice | None]:
        rows, columns = linear_sum_assignment(self.assignment(cells, tasks, now, busy))
        choices: list[Choice | None] = [None] * len(cells)
        for row, column in zip(rows, columns):
            if row < len(cells) and column < len(tasks):
                choices[row] = Choice(tasks[column], frozenset())
        return choices


def load_selector(shift: ShiftConfig, site: Site) -> TaskSelector:
    """``shift.model`` as a ``TaskSelector`` on the shift's map, checked by building its
    search env once (a model whose network does not take the map is a ``ShiftError``)."""
    try:
        selector = TaskSelector.from_checkpoint(shift.model, layout=site.layout, device=shift.device)
        selector.env(1, 1)  # builds the search env on the map and loads the network
    except (CheckpointError, LayoutError, ValueError) as err:
        raise ShiftError(f"shift.model={shift.model}: {err}") from None
    return selector
