"""One shift of a vehicle fleet as a discrete-event simulation (SimPy).

Model (every number a ``shift`` key):

- Tasks join the open list at their arrival time. A vehicle with no task is free;
  free vehicles choose among the open, unclaimed tasks by the rule
  (``wh_rl.fleet.rules``) in the order they became free (ties: the lower vehicle id),
  and a claimed task is offered to nobody else. Free vehicles that find no open task
  wait where they are and choose when a task arrives.
- A vehicle drives empty from its cell to the pickup (one cell per ``cell_seconds``),
  takes ``pickup_seconds`` to load, drives loaded to the drop-off, takes
  ``dropoff_seconds`` to unload and is free again at the drop-off cell.
- ``congestion`` false: vehicles do not block each other (any number may share a
  cell or an aisle) and drive the exact shortest paths. ``congestion`` true (the
  default): a cell holds one vehicle, each trip is planned around the others'
  (``wh_rl.fleet.traffic``), times run in whole ticks of ``cell_seconds``, and a free
  vehicle with nothing to do drives back to its home cell, where it waits.
- The shift runs until every task is delivered; arrivals stop at the shift's end.

All choices at one simulated moment are made in one step after every event of that
moment (a zero-delay timeout queued behind them), so vehicles that become free
together are asked together and a batched rule (``dqn``) runs their searches as one batch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import simpy

from wh_rl.config.fleet import ShiftConfig
from wh_rl.fleet.rules import Choice
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task
from wh_rl.fleet.traffic import Traffic, ticks


@dataclass(frozen=True, slots=True)
class Delivery:
    """What happened to one task: ``assigned_s`` (claimed by ``vehicle`` standing on
    ``start_cell``), ``pickup_s`` (the vehicle reaches the pickup cell), ``done_s``
    (unloaded); travel in cells."""

    task: Task
    vehicle: int
    start_cell: int
    assigned_s: float
    empty_cells: int
    pickup_s: float
    loaded_cells: int
    done_s: float
    blocked_s: float = 0.0
    """How much longer the trip took than it would have with no other vehicle (0 without congestion)."""


@dataclass(frozen=True, slots=True)
class Decision:
    """One choice: the rule's task and the exact-path choice (the nearest rule's) among
    the ``open_tasks`` open, unclaimed tasks, with their path lengths; the rest as in
    ``wh_rl.fleet.rules.Choice``."""

    time_s: float
    vehicle: int
    cell: int
    open_tasks: int
    task: int
    distance: int
    nearest_task: int
    nearest_distance: int
    search: str | None
    offered_nearest: bool | None
    preselected: bool | None


@dataclass(frozen=True)
class ShiftRecord:
    """A simulated shift: its tasks, their deliveries (by task id), every decision, the
    wall time the rule took and, with congestion, each vehicle's driven paths
    (``wh_rl.fleet.traffic.Traffic.tracks``: (first tick, a cell per tick) pieces)."""

    tasks: list[Task]
    deliveries: list[Delivery]
    decisions: list[Decision]
    rule_seconds: float
    vehicles: int
    tracks: list[list[tuple[int, list[int]]]] | None = None


class _Dispatcher:
    """The free vehicles and open tasks, and the choices made between them."""

    def __init__(self, env: simpy.Environment, site: Site, rule, batch: bool, locate=None):
        self.env, self.site, self.rule = env, site, rule
        self.batch = (batch and rule.batchable) or rule.joint
        self.locate = locate  # (vehicle, now) -> its cell, when free vehicles move (congestion)
        self.free: list[tuple[float, int, int, simpy.Event]] = []  # (free since, vehicle, cell, its request)
        self.open: list[Task] = []  # unclaimed, in arrival order
        self.busy: dict[int, tuple[int, float]] = {}  # vehicle -> (its drop-off, when it is free again)
        self.decisions: list[Decision] = []
        self.rule_seconds = 0.0
        self._pending = False

    def request(self, vehicle: int, cell: int) -> simpy.Event:
        """An event that a free vehicle waits on; its value is the task it claims."""
        event = self.env.event()
        self.free.append((self.env.now, vehicle, cell, event))
        self._wake()
        return event

    def arrive(self, event: simpy.Event) -> None:
        self.open.append(event.value)
        self._wake()

    def _wake(self) -> None:
        if not self._pending:
            self._pending = True
            self.env.timeout(0).callbacks.append(self._decide)

    def _decide(self, _event) -> None:
        self._pending = False
        if self.locate is not None:
            self.free = [(since, v, self.locate(v, self.env.now), event) for since, v, _, event in self.free]
        self.free.sort(key=lambda free: free[:2])
        while self.free and self.open:
            asked = self.free if self.batch else self.free[:1]
            start = time.perf_counter()
            by_vehicle = {"vehicles": [v for _, v, _, _ in asked]} if getattr(self.rule, "by_vehicle", False) else {}
            choices = self.rule.choose([cell for _, _, cell, _ in asked], self.open, self.env.now,
                                       list(self.busy.values()), **by_vehicle)
            self.rule_seconds += time.perf_counter() - start
            claimed: set[int] = set()
            answered = 0
            for (_, vehicle, cell, event), choice in zip(asked, choices):
                if choice is not None and choice.depends & claimed:
                    break  # made before an earlier vehicle's claim changed its options: ask again
                answered += 1
                if choice is None:
                    continue  # the rule keeps this vehicle free for now
                claimed.add(choice.task.id)
                self._record(vehicle, cell, choice)
                self.open.remove(choice.task)
                event.succeed(choice.task)
            kept = [free for free in self.free[:answered] if not free[3].triggered]
            self.free = kept + self.free[answered:]
            if not claimed:
                break

    def _record(self, vehicle: int, cell: int, choice: Choice) -> None:
        distance = self.site.distance[cell]
        nearest = min(self.open, key=lambda task: (distance[task.pickup], task.arrival_s, task.id))
        self.decisions.append(Decision(
            self.env.now, vehicle, cell, len(self.open), choice.task.id, int(distance[choice.task.pickup]),
            nearest.id, int(distance[nearest.pickup]), choice.search, choice.offered_nearest, choice.preselected))


def _vehicle(env: simpy.Environment, dispatcher: _Dispatcher, site: Site, shift: ShiftConfig, vehicle: int,
             cell: int, deliveries: list, traffic: Traffic | None):
    """A vehicle's life: claim a task, drive empty, load, drive loaded, unload; again."""
    seconds = shift.cell_seconds
    while True:
        task = yield dispatcher.request(vehicle, cell)
        assigned = env.now
        if traffic is None:  # the durations as the shift always summed them, so that times stay bit for bit
            empty = int(site.distance[cell, task.pickup])
            loaded = int(site.distance[task.pickup, task.dropoff])
            start, blocked = cell, 0.0
            to_pickup = empty * seconds
            to_done = shift.pickup_seconds + loaded * seconds + shift.dropoff_seconds
        else:
            trip = traffic.plan(vehicle, assigned, seconds, task.pickup, task.dropoff)
            start, empty, loaded = traffic.tracks[vehicle][-1][1][0], trip.empty_cells, trip.loaded_cells
            blocked = trip.blocked_ticks * seconds
            to_pickup = trip.pickup_tick * seconds - assigned
            to_done = (trip.done_tick - trip.pickup_tick) * seconds
        dispatcher.busy[vehicle] = (task.dropoff, assigned + to_pickup + to_done)
        yield env.timeout(to_pickup)
        pickup = env.now
        yield env.timeout(to_done)
        del dispatcher.busy[vehicle]
        done = env.now
        deliveries[task.id] = Delivery(task, vehicle, start, assigned, empty, pickup, loaded, done, blocked)
        cell = task.dropoff


@dataclass
class RunningShift:
    """A shift set up and not yet run (``start_shift``): step ``env`` (SimPy) to drive it."""

    env: simpy.Environment
    dispatcher: _Dispatcher
    deliveries: list
    traffic: Traffic | None
    tasks: list[Task]

    def record(self) -> ShiftRecord:
        d = self.dispatcher
        return ShiftRecord(self.tasks, self.deliveries, d.decisions, d.rule_seconds, len(d.site.start_cells),
                           None if self.traffic is None else self.traffic.tracks)


def start_shift(site: Site, shift: ShiftConfig, tasks: list[Task], rule) -> RunningShift:
    """Set up ``tasks`` (ids 0..n-1 in arrival order) and ``len(site.start_cells)`` vehicles
    under ``rule``; a rule with a ``traffic`` attribute is given the shift's reservations."""
    env = simpy.Environment()
    traffic = None
    if shift.congestion:
        traffic = Traffic(site.layout, site.start_cells, site.distance, ticks(shift.pickup_seconds, shift.cell_seconds),
                          ticks(shift.dropoff_seconds, shift.cell_seconds))
    if hasattr(rule, "traffic"):
        rule.traffic = traffic
    locate = None if traffic is None else \
        (lambda v, now: traffic.position(v, ticks(now, shift.cell_seconds)))
    dispatcher = _Dispatcher(env, site, rule, shift.batch_decisions, locate)
    deliveries: list[Delivery | None] = [None] * len(tasks)
    for task in tasks:  # queued now, so that arrivals at one moment keep their order
        env.timeout(task.arrival_s, value=task).callbacks.append(dispatcher.arrive)
    for vehicle, cell in enumerate(site.start_cells):
        env.process(_vehicle(env, dispatcher, site, shift, vehicle, cell, deliveries, traffic))
    return RunningShift(env, dispatcher, deliveries, traffic, tasks)


def run_shift(site: Site, shift: ShiftConfig, tasks: list[Task], rule) -> ShiftRecord:
    """Simulate ``tasks`` (ids 0..n-1 in arrival order) served by ``len(site.start_cells)``
    vehicles under ``rule``, until every task is delivered."""
    running = start_shift(site, shift, tasks, rule)
    running.env.run()
    return running.record()
