"""The hindsight reference (wh_rl.fleet.hindsight): a feasible plan executed as planned, the warm
start's orders repeating its rule's run, the solver against brute force on a tiny instance, and the
bad values of its keys."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("ortools", reason="shift.rule=hindsight needs OR-Tools (a dependency of wh_rl)")

from wh_rl.config import ConfigError  # noqa: E402
from wh_rl.config.fleet import ShiftConfig, ShiftError  # noqa: E402
from wh_rl.fleet import hindsight  # noqa: E402
from wh_rl.fleet.factory import make_rule  # noqa: E402
from wh_rl.fleet.metrics import replication_metrics  # noqa: E402
from wh_rl.fleet.shift import run_shift  # noqa: E402
from wh_rl.fleet.simulation import compose, prepare, run  # noqa: E402
from wh_rl.fleet.tasks import Task  # noqa: E402
from wh_rl.simulate import main as simulate_main  # noqa: E402


@pytest.fixture(scope="module")
def busy_shift():
    """Paper map, 3 vehicles, congestion on, 15 minutes at 250 tasks an hour (near capacity)."""
    cfg = compose(["shift=paper", "shift.vehicles=3", "shift.hours=0.25", "shift.arrivals_per_hour=250",
                   "shift.replications=1", "shift.rule=hindsight", "shift.hindsight_seconds=1",
                   "shift.urgency_weight_s=1000", "shift.horizon_s=80"])
    return prepare(cfg)


def test_the_plan_is_feasible_and_executed_in_each_vehicles_order(busy_shift):
    site, shift, tasks = busy_shift.site, busy_shift.cfg.shift, busy_shift.tasks[0]
    planned = hindsight.plan(site, shift, tasks, make_rule(replace(shift, rule="rolling_horizon"), site, 0))
    orders = planned.orders
    assert planned.solved_cost <= planned.start_cost  # the solver starts from the warm start
    assert len(orders) == 3 and sorted(t for order in orders for t in order) == list(range(len(tasks)))
    record = run_shift(site, shift, tasks, hindsight.PlanRule(orders))
    assert hindsight.executed_orders(record) == orders  # each vehicle took its route's tasks in order
    assert all(d.assigned_s >= d.task.arrival_s and d.pickup_s > d.assigned_s for d in record.deliveries)
    assert [d.task.id for d in record.deliveries] == list(range(len(tasks)))  # every task delivered, once


def test_the_warm_starts_orders_repeat_its_rules_run_and_hindsight_is_never_worse(busy_shift):
    site, shift, tasks = busy_shift.site, busy_shift.cfg.shift, busy_shift.tasks[0]
    online = replace(shift, rule="rolling_horizon")
    ruled = run_shift(site, online, tasks, make_rule(online, site, 0))
    replayed = run_shift(site, shift, tasks, hindsight.PlanRule(hindsight.executed_orders(ruled)))
    assert [(d.vehicle, d.assigned_s, d.pickup_s, d.done_s) for d in replayed.deliveries] == \
        [(d.vehicle, d.assigned_s, d.pickup_s, d.done_s) for d in ruled.deliveries]
    (figures,) = run(busy_shift)[1]
    rule_figures = replication_metrics(ruled, online, 5.0)
    assert figures["wait_s_p95"] + figures["weighted_tardiness_s"] <= \
        rule_figures["wait_s_p95"] + rule_figures["weighted_tardiness_s"]


def test_the_solver_finds_the_brute_force_optimum_of_a_tiny_instance(busy_shift):
    site, shift = busy_shift.site, busy_shift.cfg.shift
    cells = [c for c in range(site.layout.height * site.layout.width) if site.layout.task_candidate.flatten()[c]]
    # five tasks, two vehicles: arrivals close together so that order and vehicle both matter
    tasks = [Task(i, float(arrival), cells[(37 * i + 11) % len(cells)], site.stations[i % 2], i % 3,
                  float(arrival) + (300.0, 120.0, 60.0)[i % 3]) for i, arrival in enumerate((0, 5, 12, 30, 31))]
    two = replace(site, start_cells=site.start_cells[:2])
    model = hindsight.with_tail(hindsight.build_model(two, shift, tasks, 2.0), [[0, 2, 4], [1, 3]])
    best = min(model.cost(orders) for orders in _plans(5, 2))
    solved = hindsight.solve(model, 1.0, None)
    assert sorted(t for order in solved for t in order) == list(range(5))
    assert model.cost(solved) == best
    warm = hindsight.solve(model, 1.0, [[4, 3, 2, 1, 0], []])  # from a poor start too
    assert model.cost(warm) == best
    assert model.cost(hindsight.solve_in_windows(model, 1.0, [[4, 3, 2, 1, 0], []], size=5)) == best  # one window
    windows = hindsight.solve_in_windows(model, 1.0, [[4, 3, 2, 1, 0], []], size=2)  # a rolling window of two
    assert sorted(t for order in windows for t in order) == list(range(5))


def _plans(tasks: int, vehicles: int):
    """Every plan: each permutation of the tasks cut into ``vehicles`` ordered routes."""
    for permutation in itertools.permutations(range(tasks)):
        for cuts in itertools.combinations_with_replacement(range(tasks + 1), vehicles - 1):
            bounds = (0, *cuts, tasks)
            yield [list(permutation[a:b]) for a, b in zip(bounds, bounds[1:])]


def test_the_model_schedule_worked_out_by_hand():
    # one vehicle, two tasks, in ticks: legs from the start 5 and 9, from task 0's drop-off to task 1 3, from
    # task 1's to task 0 7; service 20 each; released at 2 and 12 (arrivals 0 and 10); task 1 late after 15
    model = hindsight.Model(vehicles=1, arrival=_a(0, 10), release=_a(2, 12), service=_a(20, 20),
                            late_after=_a(100, 15), late_weight=_a(10, 30), empty=_a([5, 9], [0, 3], [7, 0]),
                            tail_after=_a(1000, 1000), ready=_a(0))
    assert model.schedule([[0, 1]]).tolist() == [5, 28]  # 0 + 5; free at 25, + 3
    assert model.schedule([[1, 0]]).tolist() == [39, 12]  # released at 12; free at 32, + 7
    assert model.cost([[0, 1]]) == (5 - 0) + (28 - 10) + 30 * (28 - 15)
    assert model.cost([[1, 0]]) == (39 - 0) + (12 - 10)


def _a(*values) -> np.ndarray:
    return np.array(values, dtype=np.int64)


def test_hindsight_needs_the_replications_tasks(busy_shift):
    with pytest.raises(ShiftError, match="shift.rule=hindsight plans with the replication's tasks"):
        make_rule(busy_shift.cfg.shift, busy_shift.site, 0)


@pytest.mark.parametrize("key, value, message", [
    ("hindsight_seconds", 0.0, "shift.hindsight_seconds=0.0: must be the solver's seconds a replication, in (0, 3600]"),
    ("hindsight_seconds", float("inf"), "shift.hindsight_seconds=inf: must be the solver's seconds a replication, "
                                        "in (0, 3600]"),
    ("hindsight_start", "dqn", "shift.hindsight_start='dqn': must be null or an online rule that needs no model: "
                               "nearest, rectilinear, fcfs, priority_nearest, hungarian, hungarian_urgency or "
                               "rolling_horizon"),
])
def test_bad_hindsight_keys_name_the_key(key, value, message):
    with pytest.raises(ConfigError) as raised:
        ShiftConfig(**{key: value})
    assert str(raised.value) == message


def test_a_bad_hindsight_key_is_one_line_on_the_command_line(tmp_path, run_main):
    result = run_main(simulate_main, "wh_rl.simulate", "shift.rule=hindsight", "shift.hindsight_seconds=-1",
                      f"hydra.run.dir={tmp_path}")
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [
        "wh_rl.simulate: error: shift.hindsight_seconds=-1.0: must be the solver's seconds a replication, in (0, 3600]"]
