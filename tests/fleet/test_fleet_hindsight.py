"""The hindsight reference (wh_rl.fleet.hindsight): a feasible plan executed as planned, the warm
start's orders repeating its rule's run, never worse than any of its candidate rules, the solver against
brute force on a tiny instance, the due margin, and the bad values of its keys."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("ortools", reason="shift.rule=hindsight needs OR-Tools (a dependency of wh_rl)")

from wh_rl.config import ConfigError  # noqa: E402
from wh_rl.config.fleet import HindsightStartConfig, ShiftConfig, ShiftError  # noqa: E402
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
    online = replace(shift, rule="rolling_horizon")
    planned = hindsight.plan(site, shift, tasks, [(online, make_rule(online, site, 0))])
    orders = planned.orders
    assert planned.start == "rolling_horizon"
    assert planned.solved_cost <= planned.start_cost  # the solver starts from the warm start
    assert len(orders) == 3 and sorted(t for order in orders for t in order) == list(range(len(tasks)))
    record = run_shift(site, shift, tasks, hindsight.PlanRule(orders))
    assert hindsight.executed_orders(record) == orders  # each vehicle took its route's tasks in order
    assert all(d.assigned_s >= d.task.arrival_s and d.pickup_s > d.assigned_s for d in record.deliveries)
    assert [d.task.id for d in record.deliveries] == list(range(len(tasks)))  # every task delivered, once


def test_the_warm_starts_orders_repeat_its_rules_run_and_hindsight_is_never_worse(busy_shift):
    """Candidates rolling horizon at the shift's weights, fcfs, and hungarian_urgency at its own weight: the
    reference is at or below each of their runs on the choice's score."""
    site, shift, tasks = busy_shift.site, busy_shift.cfg.shift, busy_shift.tasks[0]
    online = replace(shift, rule="rolling_horizon")
    ruled = run_shift(site, online, tasks, make_rule(online, site, 0))
    replayed = run_shift(site, shift, tasks, hindsight.PlanRule(hindsight.executed_orders(ruled)))
    assert [(d.vehicle, d.assigned_s, d.pickup_s, d.done_s) for d in replayed.deliveries] == \
        [(d.vehicle, d.assigned_s, d.pickup_s, d.done_s) for d in ruled.deliveries]
    starts = [HindsightStartConfig("rolling_horizon"), HindsightStartConfig("fcfs"),
              HindsightStartConfig("hungarian_urgency", urgency_weight_s=300.0)]
    onlines = [hindsight.start_shift(shift, start) for start in starts]
    assert [(o.rule, o.urgency_weight_s, o.horizon_s) for o in onlines] == [
        ("rolling_horizon", 1000.0, 80.0), ("fcfs", 1000.0, 80.0), ("hungarian_urgency", 300.0, 80.0)]
    plan = replace(busy_shift, cfg=replace(busy_shift.cfg, shift=replace(shift, hindsight_starts=starts)))
    (figures,) = run(plan)[1]

    def score(f: dict) -> float:
        return f["wait_s_p95"] + hindsight.SCORE_TARDINESS_WEIGHT * f["weighted_tardiness_s"]
    for online in onlines:
        assert score(figures) <= score(replication_metrics(run_shift(site, online, tasks, make_rule(online, site, 0)),
                                                           online, 5.0))


def test_the_due_margin_plans_each_due_time_early():
    """A task with a due time is late in the model ``hindsight_due_margin_s`` sooner; one without never is."""
    plan = prepare(compose(["shift=paper", "shift.vehicles=2", "shift.hours=0.1", "shift.arrivals_per_hour=100",
                            "shift.replications=1", "shift.due_after_s=[600]", "shift.priority_shares=[1]"]))
    site, shift, tasks = plan.site, plan.cfg.shift, plan.tasks[0]
    tasks = tasks[:2] + [replace(tasks[2], due_s=None)]
    on_time = hindsight.build_model(site, replace(shift, hindsight_due_margin_s=0.0), tasks)
    early = hindsight.build_model(site, replace(shift, hindsight_due_margin_s=60.0), tasks)
    assert (on_time.late_after - early.late_after).tolist() == [600, 600, 0]  # 60 s in ticks of 0.1 s
    assert on_time.late_after[0] == round(10 * (tasks[0].due_s)) - on_time.service[0]
    assert early.late_after[2] == on_time.late_after[2] >= hindsight.NO_BOUND // 2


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
    ("hindsight_starts", [HindsightStartConfig("dqn")], "shift.hindsight_starts[0].rule='dqn': must be an online "
     "rule that needs no model: nearest, rectilinear, fcfs, priority_nearest, hungarian, hungarian_urgency or "
     "rolling_horizon"),
    ("hindsight_starts", [HindsightStartConfig(), HindsightStartConfig(horizon_s=-1.0)],
     "shift.hindsight_starts[1].horizon_s=-1.0: must be null (the shift's) or a number of seconds in [0, 86400]"),
    ("hindsight_due_margin_s", float("nan"), "shift.hindsight_due_margin_s=nan: must be a number of seconds in "
                                             "[0, 3600]"),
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


def test_a_bad_candidate_on_the_command_line_is_one_line(tmp_path, run_main):
    result = run_main(simulate_main, "wh_rl.simulate", "shift.rule=hindsight",
                      "shift.hindsight_starts=[{rule:fcfs},{rule:learned}]", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 1 and not (tmp_path / "shift.json").exists()
    assert result.stderr.strip().splitlines() == [
        "wh_rl.simulate: error: shift.hindsight_starts[1].rule='learned': must be an online rule that needs no model: "
        "nearest, rectilinear, fcfs, priority_nearest, hungarian, hungarian_urgency or rolling_horizon"]
