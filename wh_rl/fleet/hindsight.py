"""The hindsight reference (``shift.rule=hindsight``): a plan made knowing every arrival of
the shift, then executed in the SimPy shift. It is not an online rule (no dispatcher can
know the future); it says how much room any dispatcher has on the same arrival stream.

The plan is a vehicle routing problem with release times, solved by OR-Tools' routing
solver (guided local search for ``shift.hindsight_seconds`` a replication, over a rolling
window of ``WINDOW_TASKS`` tasks: ``solve_in_windows``), chosen because
it takes each piece as it is: a node per task, one route per vehicle from its start cell,
a time dimension whose cumul at a task is the moment its vehicle reaches the pickup, and
soft upper bounds for the costs. PyVRP (HGS) has release times too, but its objective is
distance and duration, with no per-task cost of waiting or lateness. Per task ``j``:

- transit from ``i`` to ``j``: ``i``'s service (``pickup_seconds`` + its loaded leg +
  ``dropoff_seconds`` + the congestion allowance) and the empty leg from ``i``'s drop-off
  to ``j``'s pickup, exact path lengths times ``cell_seconds``;
- release: the pickup no sooner than the arrival plus the shortest empty leg to it from
  any start cell or drop-off (the vehicle sets off when the task arrives; the exact leg
  depends on the predecessor, which a node's bound cannot name, so the bound is the
  tightest that holds for every predecessor);
- cost, the study's figures as sums the solver can take (each a soft upper bound on a
  copy of the time dimension, with the same transits and bounds): ``WAIT_WEIGHT`` a
  second of wait (pickup - arrival; the mean wait), ``TAIL_WEIGHT`` a second of wait
  past the warm start's ``TAIL_QUANTILE`` percentile (the p95 wait), and ``LATE_WEIGHT``
  times the class weight a second of lateness (done - due; ``weighted_tardiness_s``), the
  due time planned ``shift.hindsight_due_margin_s`` early: the executed shift runs later
  than the model by the congestion it does not see, and a plan due on the second in the
  model is late in the shift.

The congestion allowance is the warm start's mean ``blocked_s`` a task: the model knows
no other vehicle, and a route of a hundred tasks adds up the small hold-ups of each.

Candidates and warm start: every online rule of ``shift.hindsight_starts`` (each with its
own weights) runs on the same stream; the best run by the choice's score (p95 wait plus
``SCORE_TARDINESS_WEIGHT`` times weighted tardiness) gives the solver its first solution,
its vehicles' orders. The solver's plan is then executed (``PlanRule``: each vehicle takes
the tasks of its route in order, each as soon as it has arrived and the vehicle is free,
with congestion as in every shift), and the plan is the best of it and the rules' runs by
that score (executing a rule's orders with its assignment times repeats its run exactly).
Choosing between executed plans is open to a planner that knows the future; it keeps the
reference at or below every rule it is given, on that score, on every replication.

Search beyond the candidates (``shift.hindsight_evaluations`` executed plans a replication, 0: none):
a choice by one score cannot be at or below two rules that are each best on one figure, so the search
aims at the candidates' ideal point (the lowest p95 wait and the lowest weighted tardiness of their
runs; ``search``). It tries the candidate rules at other weights first: other urgency weights
(``WEIGHT_FACTORS``), other horizons (``HORIZON_FACTORS``), and an age term (``AGE_VARIANTS``: with it
``hungarian_urgency`` comes near ``fcfs``'s tail and keeps its own tardiness), then repairs, a try each
in turn on two chains: from the plan nearest the target, and from the plan of the lowest p95 wait
where it is late past the target (a few late tasks may cost less to move than a long tail). A repair
moves the chain's worst late task (or, once none is late past the target, its longest wait past the
target's p95) to one of the ``REPAIR_SLOTS`` vehicles free soonest after that task's arrival. Each try
is executed in the shift, and a chain goes on from it if it is nearer the target; the search stops when
the target is reached or the evaluations are spent. Every executed plan no other beats on both figures
is reported (``HindsightPlan.front``): a study chooses among them across
its replications (``wh_rl.study.hindsight_choice``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from wh_rl.config.fleet import MAX_WEIGHT_S, ShiftConfig, ShiftError
from wh_rl.fleet.metrics import replication_metrics
from wh_rl.fleet.rules import Choice, class_weight
from wh_rl.fleet.shift import ShiftRecord, run_shift
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task

WAIT_WEIGHT, TAIL_WEIGHT, LATE_WEIGHT = 1, 10, 10
"""The model's cost of a second of wait, of wait past the tail threshold, of weighted lateness."""
TICKS_PER_SECOND = 10
"""The model's integer time unit: 0.1 s."""
TAIL_QUANTILE = 80.0
"""The warm start's wait percentile (in the model) from which ``TAIL_WEIGHT`` applies."""
NO_BOUND = np.iinfo(np.int64).max // 4
SCORE_TARDINESS_WEIGHT = 100
"""Seconds of p95 wait a second of weighted tardiness is worth in the choice between executed plans: the
rules' tardiness is near zero at most study points, and a plan that trades a late urgent task for a shorter
tail is not better on both figures."""
WINDOW_TASKS = 120
"""Tasks a routing problem holds at once (``solve_in_windows``); a shift with no more is solved whole."""
WEIGHT_FACTORS = (0.5, 1.5, 2.0, 3.0)
"""The other urgency weights, as factors of a candidate's own, whose runs ``search`` tries first."""
HORIZON_FACTORS = (0.5, 0.75, 1.5)
"""The other horizons of a ``rolling_horizon`` candidate, as factors of its own, tried next."""
AGE_VARIANTS = ((1.0, 1.0), (3.0, 1.0), (6.0, 3.0), (10.0, 5.0))
"""(``age_weight``, a factor of the urgency weight) of a ``hungarian_urgency`` candidate, tried after the horizons:
an age term takes the oldest tasks first (``fcfs``'s short tail) while the urgency keeps the due ones on time (probed
on the study's paper map, 20 vehicles, load 1.0; on ``rolling_horizon`` it made tasks late there)."""
REPAIR_SLOTS = 3
"""The vehicles (free soonest after the task's arrival) a repair may move a task to."""


@dataclass(frozen=True)
class Model:
    """The routing model's data, in ticks of 1 / ``TICKS_PER_SECOND`` s: per task its release
    (earliest pickup), service, due-less-service bound and lateness weight, the empty legs
    (``empty[a, j]``: from start ``a`` (vehicles first, then tasks' drop-offs) to ``j``'s
    pickup), the tail threshold, and the tick each vehicle is free at its start."""

    vehicles: int
    arrival: np.ndarray
    release: np.ndarray
    service: np.ndarray
    late_after: np.ndarray
    late_weight: np.ndarray
    empty: np.ndarray
    tail_after: np.ndarray
    ready: np.ndarray

    def schedule(self, orders: Sequence[Sequence[int]]) -> np.ndarray:
        """Each task's pickup tick in the model when vehicle ``v`` serves ``orders[v]`` in order."""
        pickup = np.zeros(len(self.arrival), dtype=np.int64)
        for vehicle, order in enumerate(orders):
            free, at = int(self.ready[vehicle]), vehicle
            for task in order:
                pickup[task] = max(self.release[task], free + self.empty[at, task])
                free, at = pickup[task] + self.service[task], self.vehicles + task
        return pickup

    def cost(self, orders: Sequence[Sequence[int]]) -> int:
        """The objective the solver minimises, for a plan (every task in one order)."""
        pickup = self.schedule(orders)
        wait = pickup - self.arrival
        return int(WAIT_WEIGHT * wait.sum() + TAIL_WEIGHT * np.maximum(pickup - self.tail_after, 0).sum()
                   + (self.late_weight * np.maximum(pickup - self.late_after, 0)).sum())


def _ticks(seconds) -> np.ndarray:
    """Seconds as the model's integer ticks."""
    return np.rint(np.asarray(seconds, dtype=np.float64) * TICKS_PER_SECOND).astype(np.int64)


def build_model(site: Site, shift: ShiftConfig, tasks: Sequence[Task], allowance_s: float = 0.0) -> Model:
    """The routing model of ``tasks`` on ``site`` (see the module), ``allowance_s`` added to each
    task's service, each due time ``shift.hindsight_due_margin_s`` early, with no tail cost yet
    (``with_tail``)."""
    cell = shift.cell_seconds
    pickups = np.array([t.pickup for t in tasks], dtype=np.int64)
    starts = list(site.start_cells) + [t.dropoff for t in tasks]
    rows = {c: site.distance[c][pickups] for c in set(starts)}
    empty = _ticks(np.stack([rows[c] for c in starts]) * cell)
    from_anywhere = _ticks(np.min(np.stack(list(rows.values())), axis=0) * cell)
    loaded = np.array([site.distance[t.pickup, t.dropoff] for t in tasks], dtype=np.float64)
    service = _ticks(shift.pickup_seconds + loaded * cell + shift.dropoff_seconds + allowance_s)
    arrival = _ticks([t.arrival_s for t in tasks])
    margin = shift.hindsight_due_margin_s
    late_after = np.array([NO_BOUND if t.due_s is None else int(_ticks(t.due_s - margin)) for t in tasks]) - service
    late_weight = np.array([0 if t.due_s is None else round(LATE_WEIGHT * class_weight(shift, t.priority))
                            for t in tasks], dtype=np.int64)
    return Model(len(site.start_cells), arrival, arrival + from_anywhere, service, late_after, late_weight, empty,
                 np.full(len(tasks), NO_BOUND, dtype=np.int64), np.zeros(len(site.start_cells), dtype=np.int64))


def with_tail(model: Model, orders: Sequence[Sequence[int]]) -> Model:
    """``model`` with the tail cost from the ``TAIL_QUANTILE`` percentile of the waits ``orders`` give in it."""
    wait = model.schedule(orders) - model.arrival
    return replace(model, tail_after=model.arrival + int(np.percentile(wait, TAIL_QUANTILE)))


def solve(model: Model, seconds: float, start: Sequence[Sequence[int]] | None) -> list[list[int]]:
    """The orders (task indices per vehicle) OR-Tools finds in ``seconds``, from ``start``'s
    orders where given (else from its own first solution)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    vehicles, count = model.vehicles, len(model.arrival)
    end = vehicles + count  # one shared end node: a route ends where its last task does
    manager = pywrapcp.RoutingIndexManager(end + 1, vehicles, list(range(vehicles)), [end] * vehicles)
    routing = pywrapcp.RoutingModel(manager)
    transit = np.zeros((end + 1, end + 1), dtype=np.int64)
    transit[:end, vehicles:end] = model.empty  # the empty leg to the next pickup
    transit[vehicles:end, :] += model.service[:, None]  # after the service of the task one leaves
    callback = routing.RegisterTransitMatrix(transit.tolist())  # no arc cost: the objective is the soft bounds'
    horizon = int(max(model.release.max(), model.ready.max()) + transit.max() * (count + 1))
    costs = [(WAIT_WEIGHT, model.arrival, None), (TAIL_WEIGHT, model.tail_after, None),
             (None, model.late_after, model.late_weight)]
    for d, (weight, bound, weights) in enumerate(costs):
        routing.AddDimension(callback, horizon, horizon, False, f"time{d}")
        dimension = routing.GetDimensionOrDie(f"time{d}")
        for vehicle in range(vehicles):
            dimension.CumulVar(routing.Start(vehicle)).SetRange(int(model.ready[vehicle]), int(model.ready[vehicle]))
        for task in range(count):
            index = manager.NodeToIndex(vehicles + task)
            dimension.CumulVar(index).SetMin(int(model.release[task]))
            coefficient = weight if weights is None else int(weights[task])
            if coefficient and bound[task] < NO_BOUND:
                dimension.SetCumulVarSoftUpperBound(index, int(max(bound[task], 0)), int(coefficient))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(max(1, int(seconds * 1000)))
    if start is not None:
        routing.CloseModelWithParameters(params)
        initial = routing.ReadAssignmentFromRoutes([[vehicles + t for t in order] for order in start], True)
        if initial is None:
            raise RuntimeError("hindsight: the warm start is not a valid plan (a bug)")
        solution = routing.SolveFromAssignmentWithParameters(initial, params)
    else:
        solution = routing.SolveWithParameters(params)
    if solution is None:
        raise RuntimeError("hindsight: OR-Tools found no plan (a bug: release times alone are always feasible)")
    orders = []
    for vehicle in range(vehicles):
        index, order = routing.Start(vehicle), []
        index = solution.Value(routing.NextVar(index))
        while not routing.IsEnd(index):
            order.append(manager.IndexToNode(index) - vehicles)
            index = solution.Value(routing.NextVar(index))
        orders.append(order)
    return orders


def solve_in_windows(model: Model, seconds: float, start: Sequence[Sequence[int]], size: int) -> list[list[int]]:
    """``solve`` over a rolling window of ``size`` tasks (a rolling-horizon decomposition):
    each window is a small routing problem from where and when the vehicles are free, holding
    the tasks left from the last window and the next arrivals; of its plan each vehicle keeps
    the first half of its route, the rest goes on to the next window. Each window is warm-
    started from ``start``'s orders of its tasks and gets its share of ``seconds``. A whole
    shift of several hundred tasks moves too slowly in one model."""
    count = len(model.arrival)
    share = seconds / max(1, math.ceil(2 * count / size) - 1)  # each window keeps about half its tasks
    orders: list[list[int]] = [[] for _ in range(model.vehicles)]
    ready, at = model.ready.copy(), np.arange(model.vehicles)
    position = {task: (v, k) for v, order in enumerate(start) for k, task in enumerate(order)}
    pending: list[int] = []
    following = 0
    while pending or following < count:
        take = max(size - len(pending), 0) if following < count else 0
        window = np.array(sorted(pending + list(range(following, min(following + take, count)))), dtype=np.int64)
        following = min(following + take, count)
        last = following >= count
        rows = np.concatenate([at, model.vehicles + window])
        sub = Model(model.vehicles, model.arrival[window], model.release[window], model.service[window],
                    model.late_after[window], model.late_weight[window], model.empty[np.ix_(rows, window)],
                    model.tail_after[window], ready)
        warm = [[] for _ in range(model.vehicles)]
        for k in sorted(range(len(window)), key=lambda k: position[int(window[k])][1]):
            warm[position[int(window[k])][0]].append(k)
        solved = solve(sub, share, warm)
        pickup = sub.schedule(solved)
        pending = []
        ready = ready.copy()
        for vehicle, order in enumerate(solved):
            kept = order if last else order[:(len(order) + 1) // 2]
            pending += [int(window[k]) for k in order[len(kept):]]
            if kept:
                orders[vehicle] += [int(window[k]) for k in kept]
                ready[vehicle] = pickup[kept[-1]] + sub.service[kept[-1]]
                at[vehicle] = model.vehicles + window[kept[-1]]
    return orders


def assigned_times(record) -> dict[int, float]:
    """When each task was taken in a simulated shift (``ShiftRecord``): with its ``executed_orders``, a plan that
    replays the shift exactly (``PlanRule``)."""
    return {delivery.task.id: delivery.assigned_s for delivery in record.deliveries}


def executed_orders(record) -> list[list[int]]:
    """Each vehicle's tasks in the order it took them in a simulated shift (``ShiftRecord``)."""
    orders: list[list[tuple[float, int]]] = [[] for _ in range(record.vehicles)]
    for delivery in record.deliveries:
        orders[delivery.vehicle].append((delivery.assigned_s, delivery.task.id))
    return [[task for _, task in sorted(order)] for order in orders]


@dataclass(frozen=True)
class HindsightPlan:
    """A hindsight plan: each vehicle's task ids in order, whether the solver's plan beat the best rule's run
    (None without a rule), the rule whose run warm-started the solver, the model's cost of that run's orders
    and of the solver's plan, and the executed plans ``search`` tried (its orders are then the nearest the
    target of all, which may be neither the solver's nor a run's)."""

    orders: list[list[int]]
    solver_kept: bool | None
    start: str | None
    start_cost: int | None
    solved_cost: int
    evaluations: int = 0
    not_before: dict[int, float] = field(default_factory=dict)
    """The earliest moment a vehicle may take each of these tasks (a run's own assignment times, so that its
    orders replay the run exactly; none for the solver's plan)."""
    front: list[dict] = field(default_factory=list)
    """The figures (``replication_metrics``) of the executed plans (candidates' runs, the solver's, the search's)
    that no other beats on both p95 wait and weighted tardiness, lowest p95 first: the choices a study makes
    across its replications (``wh_rl.study.hindsight_choice``)."""


def plan(site: Site, shift: ShiftConfig, tasks: Sequence[Task], starts: Sequence[tuple[ShiftConfig, object]] = (),
         window: int = WINDOW_TASKS, make_online: Callable[[ShiftConfig], object] | None = None) -> HindsightPlan:
    """The hindsight plan of ``tasks`` (ids 0..n-1; see the module): ``starts`` are (its shift, the rule) of each
    online rule whose run is a candidate, the best of them the solver's warm start (none: the solver's own first
    solution); ``window`` tasks a routing problem (0: the whole shift in one); ``make_online`` builds an online
    rule for a shift (``search`` tries the candidates at other weights with it; needed where
    ``shift.hindsight_evaluations`` is positive)."""
    if not starts:
        model = build_model(site, shift, tasks)
        solved = solve(model, shift.hindsight_seconds, None)  # no warm start to roll a window over
        return HindsightPlan(solved, None, None, None, model.cost(solved))
    runs = [run_shift(site, online, list(tasks), rule) for online, rule in starts]
    scores = [_score(record, shift) for record in runs]
    best = int(np.argmin(scores))
    warm, start = runs[best], executed_orders(runs[best])
    model = with_tail(build_model(site, shift, tasks, float(np.mean([d.blocked_s for d in warm.deliveries]))), start)
    solved = solve_in_windows(model, shift.hindsight_seconds, start, window or len(tasks))
    executed = run_shift(site, shift, list(tasks), PlanRule(solved))
    kept = _score(executed, shift) <= scores[best]
    orders, not_before, searched = (solved, {}, []) if kept else (start, assigned_times(warm), [])
    if shift.hindsight_evaluations:
        if make_online is None:
            raise ShiftError("shift.hindsight_evaluations: this caller gave no way to build the online rules")
        orders, not_before, searched = search(site, shift, tasks, [online for online, _ in starts], runs,
                                            (solved, executed), make_online)
    front = pareto_front([replication_metrics(record, shift, site.layout.cell_ft)
                          for record in [*runs, executed, *searched]])
    return HindsightPlan(orders, kept, starts[best][0].rule, model.cost(start), model.cost(solved), len(searched),
                         not_before, front)


def pareto_front(figures: Sequence[dict]) -> list[dict]:
    """The ``figures`` no other beats on both p95 wait and weighted tardiness (None: 0), lowest p95 first (of
    equal ones, the first)."""
    front: list[dict] = []
    for f in sorted(figures, key=goal_figures):  # sorted is stable: of equal figures the first comes first
        if not front or goal_figures(f)[1] < goal_figures(front[-1])[1]:
            front.append(f)
    return front


def goal_figures(figures: dict) -> tuple[float, float]:
    """A replication's p95 wait and weighted tardiness (0 without due times), seconds, from its figures."""
    return float(figures["wait_s_p95"]), float(figures["weighted_tardiness_s"] or 0.0)


def _figures(record: ShiftRecord, shift: ShiftConfig) -> tuple[float, float]:
    """A shift's p95 wait and weighted tardiness (0 without due times), seconds."""
    return goal_figures(replication_metrics(record, shift, 1.0))


def search(site: Site, shift: ShiftConfig, tasks: Sequence[Task], onlines: Sequence[ShiftConfig],
           runs: Sequence[ShiftRecord], solved: tuple[list[list[int]], ShiftRecord],
           make_online: Callable[[ShiftConfig], object]) -> tuple[list[list[int]], dict[int, float], list[ShiftRecord]]:
    """The plan nearest the candidates' ideal point (see the module) found in ``shift.hindsight_evaluations``
    executed plans, from the candidates' ``runs`` (one per shift of ``onlines``) and the solver's plan (its
    orders and executed record): its orders, its tasks' earliest moments (``PlanRule``) and the records of the
    plans it executed. Nearness: the p95 wait past the target's plus ``SCORE_TARDINESS_WEIGHT`` times the weighted
    tardiness past it, then the choice's score."""
    shown = [_figures(record, shift) for record in runs]
    target = (min(p95 for p95, _ in shown), min(late for _, late in shown))

    def distance(figures: tuple[float, float]) -> tuple[float, float]:  # then the choice's score
        return (max(figures[0] - target[0], 0.0) + SCORE_TARDINESS_WEIGHT * max(figures[1] - target[1], 0.0),
                figures[0] + SCORE_TARDINESS_WEIGHT * figures[1])

    def entry(record: ShiftRecord, orders=None, not_before=None) -> tuple:
        orders = executed_orders(record) if orders is None else orders
        return distance(_figures(record, shift)), orders, assigned_times(record) if not_before is None else \
            not_before, record

    seen = [entry(record) for record in runs] + [entry(solved[1], solved[0], {})]
    best = min(seen, key=lambda e: e[0])
    budget, executed = shift.hindsight_evaluations, []
    for online in _variants(onlines):
        if budget == 0 or best[0][0] == 0:
            break
        budget -= 1
        executed.append(entry(run_shift(site, online, list(tasks), make_online(online))))
        best = min(best, executed[-1], key=lambda e: e[0])
    # two chains of repairs, a try each in turn: from the nearest plan, and from the plan of the lowest p95 where
    # it is late past the target (a few late tasks there may cost less to move than a long tail elsewhere)
    quickest = min(seen + executed, key=lambda e: _figures(e[3], shift))
    chains = [best] + ([quickest] if quickest is not best and _figures(quickest[3], shift)[1] > target[1] else [])
    tried = [set() for _ in chains]
    pending = [_repairs(c[3], c[1], shift, target, t) for c, t in zip(chains, tried)]
    while budget and best[0][0] > 0 and any(p is not None for p in pending):
        for i, repairs in enumerate(pending):
            move = None if repairs is None else next(repairs, None)
            if move is None:
                pending[i] = None  # no repair left to try on this chain
                continue
            task, orders = move
            not_before = {t: when for t, when in chains[i][2].items() if t != task}
            budget -= 1
            repaired = entry(run_shift(site, shift, list(tasks), PlanRule(orders, not_before)), orders, not_before)
            executed.append(repaired)
            if repaired[0] < chains[i][0]:
                chains[i] = repaired
                pending[i] = _repairs(repaired[3], orders, shift, target, tried[i])
            best = min(best, repaired, key=lambda e: e[0])
            if budget == 0 or best[0][0] == 0:
                break
    return best[1], best[2], [record for *_, record in executed]


def _variants(onlines: Sequence[ShiftConfig]) -> Iterator[ShiftConfig]:
    """The candidate rules at other weights, in turn: those that weigh urgency at each of ``WEIGHT_FACTORS``
    times their weight, ``rolling_horizon`` at each of ``HORIZON_FACTORS`` times its horizon,
    ``hungarian_urgency`` with each of ``AGE_VARIANTS``."""
    urgent = [o for o in onlines if o.rule in ("hungarian_urgency", "rolling_horizon") and o.urgency_weight_s > 0]
    for factor in WEIGHT_FACTORS:
        yield from (replace(online, urgency_weight_s=_scaled(online.urgency_weight_s, factor)) for online in urgent)
    for factor in HORIZON_FACTORS:
        yield from (replace(online, horizon_s=_scaled(online.horizon_s, factor)) for online in onlines
                    if online.rule == "rolling_horizon" and online.horizon_s > 0)
    for age, factor in AGE_VARIANTS:
        yield from (replace(online, urgency_weight_s=_scaled(online.urgency_weight_s, factor), age_weight=age)
                    for online in urgent if online.rule == "hungarian_urgency")


def _scaled(seconds: float, factor: float) -> float:
    """``seconds`` times ``factor``, within the keys' range."""
    return min(seconds * factor, MAX_WEIGHT_S)


def _repairs(record: ShiftRecord, orders: list[list[int]], shift: ShiftConfig, target: tuple[float, float],
             tried: set[tuple[int, int, int]]) -> Iterator[tuple[int, list[list[int]]]]:
    """(the task, the plan) that move one offending task of ``record`` (the executed ``orders``) to a vehicle free
    sooner:
    the late tasks, worst weighted lateness first, while the weighted tardiness is past the target's; else the
    tasks waiting past the target's p95, longest first. Each (task, vehicle, position) once (``tried``)."""
    deliveries = {d.task.id: d for d in record.deliveries}
    if _figures(record, shift)[1] > target[1]:
        offenders = sorted((d for d in record.deliveries if d.task.due_s is not None and d.done_s > d.task.due_s),
                           key=lambda d: -class_weight(shift, d.task.priority) * (d.done_s - d.task.due_s))
    else:
        offenders = sorted((d for d in record.deliveries if d.pickup_s - d.task.arrival_s > target[0]),
                           key=lambda d: d.task.arrival_s - d.pickup_s)
    for offender in offenders:
        task = offender.task.id
        slots = []  # per vehicle: the first of its tasks taken at or after this task's arrival
        for vehicle, order in enumerate(orders):
            slot = next(((deliveries[t].assigned_s, vehicle, k) for k, t in enumerate(order)
                         if t != task and deliveries[t].assigned_s >= offender.task.arrival_s), None)
            if slot is not None:
                slots.append(slot)
        for _, vehicle, position in sorted(slots)[:REPAIR_SLOTS]:
            if (task, vehicle, position) in tried:
                continue
            tried.add((task, vehicle, position))
            moved = [[t for t in order if t != task] for order in orders]
            moved[vehicle].insert(position - (vehicle == offender.vehicle and orders[vehicle].index(task) < position),
                                  task)
            yield task, moved


def _score(record, shift: ShiftConfig) -> float:
    """What the choice between executed plans minimises: p95 wait plus ``SCORE_TARDINESS_WEIGHT`` times weighted
    tardiness, seconds."""
    p95, late = _figures(record, shift)
    return p95 + SCORE_TARDINESS_WEIGHT * late


class PlanRule:
    """Executes a plan: a free vehicle takes the next task of its order once that task has
    arrived and, where ``not_before`` names it, not before that moment (else it stays free:
    with congestion it heads home and is asked again at the next arrival or release). An online
    rule's ``executed_orders`` with its ``assigned_times`` repeat its run exactly: without the
    times a vehicle the rule kept waiting would take its next task sooner. Answers for every free
    vehicle at once, by vehicle id."""

    batchable, joint, by_vehicle = True, True, True

    def __init__(self, orders: Sequence[Sequence[int]], not_before: dict[int, float] | None = None,
                 front: Sequence[dict] = ()):
        self.orders = [list(order) for order in orders]
        self.next = [0] * len(self.orders)
        self.not_before = not_before or {}
        self.front = list(front)
        """The hindsight plan's front (``HindsightPlan.front``), reported with the replication's figures."""

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=(), *,
               vehicles: Sequence[int]) -> list[Choice | None]:
        open_tasks = {task.id: task for task in tasks}
        choices: list[Choice | None] = []
        for vehicle in vehicles:
            order, k = self.orders[vehicle], self.next[vehicle]
            task = open_tasks.get(order[k]) if k < len(order) else None
            if task is not None and now < self.not_before.get(task.id, now):
                task = None
            if task is not None:
                self.next[vehicle] += 1
            choices.append(None if task is None else Choice(task, frozenset()))
        return choices


def start_shift(shift: ShiftConfig, start) -> ShiftConfig:
    """The shift of the online rule of ``start`` (a ``HindsightStartConfig``): its rule and weights, the shift's
    where it names none."""
    return replace(shift, rule=start.rule,
                   urgency_weight_s=shift.urgency_weight_s if start.urgency_weight_s is None else start.urgency_weight_s,
                   horizon_s=shift.horizon_s if start.horizon_s is None else start.horizon_s)


def hindsight_rule(site: Site, shift: ShiftConfig, tasks: Sequence[Task] | None, starts=(),
                   make_online: Callable[[ShiftConfig], object] | None = None) -> PlanRule:
    """``shift.rule=hindsight`` for one replication's ``tasks``, with the candidate rules ``starts`` and the
    builder of online rules ``make_online`` (``plan``)."""
    if tasks is None:
        raise ShiftError("shift.rule=hindsight plans with the replication's tasks; this caller gave none")
    planned = plan(site, shift, tasks, starts, make_online=make_online)
    return PlanRule(planned.orders, planned.not_before, planned.front)
