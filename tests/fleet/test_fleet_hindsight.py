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
from wh_rl.config.fleet import MAX_WEIGHT_S, HindsightStartConfig, ShiftConfig, ShiftError  # noqa: E402
from wh_rl.fleet import hindsight  # noqa: E402
from wh_rl.fleet.factory import make_rule  # noqa: E402
from wh_rl.fleet.metrics import replication_metrics  # noqa: E402
from wh_rl.fleet.rules import class_weight  # noqa: E402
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


@pytest.fixture(scope="module")
def late_shift():
    """``busy_shift`` with tight due times (600, 300 and 120 s by class): rolling horizon has the lowest p95 wait
    (307 s), hungarian_urgency at 300 s the lowest weighted tardiness (0 s against 7.7)."""
    cfg = compose(["shift=paper", "shift.vehicles=3", "shift.hours=0.25", "shift.arrivals_per_hour=250",
                   "shift.replications=1", "shift.rule=hindsight", "shift.hindsight_seconds=1",
                   "shift.urgency_weight_s=1000", "shift.horizon_s=80", "shift.due_after_s=[600,300,120]"])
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


def test_hindsight_is_never_worse_than_its_candidates_runs_on_the_choices_score(busy_shift):
    """Candidates rolling horizon at the shift's weights, fcfs, and hungarian_urgency at its own weight: the
    reference is at or below each of their runs on the choice's score."""
    site, shift, tasks = busy_shift.site, busy_shift.cfg.shift, busy_shift.tasks[0]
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


def _figures(record, shift) -> tuple[float, float]:
    figures = replication_metrics(record, shift, 1.0)
    return figures["wait_s_p95"], figures["weighted_tardiness_s"]


def _distance(figures, target) -> float:
    """The search's nearness to its target (p95 past it plus 100 x weighted tardiness past it)."""
    return max(figures[0] - target[0], 0) + hindsight.SCORE_TARDINESS_WEIGHT * max(figures[1] - target[1], 0)


def test_the_search_ends_no_farther_from_the_candidates_ideal_point_within_its_budget(late_shift):
    """Rolling horizon and hungarian_urgency each best on one figure; the solver's plan stood in for by fcfs's run
    (no OR-Tools: deterministic). The search's plan is feasible, executes within its budget, and is no farther
    from (lowest p95, lowest weighted tardiness) of the two than either; one candidate alone is its own target."""
    site, shift, tasks = late_shift.site, replace(late_shift.cfg.shift, hindsight_evaluations=6), late_shift.tasks[0]
    onlines = [replace(shift, rule="rolling_horizon"), replace(shift, rule="hungarian_urgency", urgency_weight_s=300.0)]
    records = [run_shift(site, o, tasks, make_rule(o, site, 0)) for o in onlines + [replace(shift, rule="fcfs")]]
    solved = (hindsight.executed_orders(records[2]), records[2])
    shown = [_figures(r, shift) for r in records[:2]]
    target = (min(p for p, _ in shown), min(t for _, t in shown))
    assert shown[0] != target and shown[1] != target  # each best on one figure only
    orders, not_before, tried = hindsight.search(site, shift, tasks, onlines, records[:2], solved,
                                                 lambda o: make_rule(o, site, 0))
    assert sorted(t for order in orders for t in order) == list(range(len(tasks))) and 0 < len(tried) <= 6
    found = _figures(run_shift(site, shift, tasks, hindsight.PlanRule(orders, not_before)), shift)
    assert _distance(found, target) <= min(_distance(f, target) for f in shown + [_figures(records[2], shift)])
    assert found in [_figures(r, shift) for r in records + tried]  # the plan is one of those it executed
    alone = hindsight.search(site, shift, tasks, onlines[:1], records[:1], solved, lambda o: make_rule(o, site, 0))
    assert alone == (hindsight.executed_orders(records[0]), hindsight.assigned_times(records[0]), [])  # at its target


def test_the_search_tries_the_candidates_at_other_weights_horizons_and_with_an_age_term(late_shift):
    shift = late_shift.cfg.shift
    onlines = [replace(shift, rule="rolling_horizon"), replace(shift, rule="fcfs"),
               replace(shift, rule="hungarian_urgency", urgency_weight_s=300.0)]
    tried = [(o.rule, o.urgency_weight_s, o.horizon_s, o.age_weight) for o in hindsight._variants(onlines)]
    assert tried == [("rolling_horizon", 500.0, 80.0, 0.0), ("hungarian_urgency", 150.0, 80.0, 0.0),
                     ("rolling_horizon", 1500.0, 80.0, 0.0), ("hungarian_urgency", 450.0, 80.0, 0.0),
                     ("rolling_horizon", 2000.0, 80.0, 0.0), ("hungarian_urgency", 600.0, 80.0, 0.0),
                     ("rolling_horizon", 3000.0, 80.0, 0.0), ("hungarian_urgency", 900.0, 80.0, 0.0),
                     ("rolling_horizon", 1000.0, 40.0, 0.0), ("rolling_horizon", 1000.0, 60.0, 0.0),
                     ("rolling_horizon", 1000.0, 120.0, 0.0),
                     ("hungarian_urgency", 300.0, 80.0, 1.0), ("hungarian_urgency", 300.0, 80.0, 3.0),
                     ("hungarian_urgency", 900.0, 80.0, 6.0), ("hungarian_urgency", 1500.0, 80.0, 10.0)]
    top = replace(shift, rule="rolling_horizon", urgency_weight_s=80_000.0, horizon_s=80_000.0)
    assert max(max(o.urgency_weight_s, o.horizon_s) for o in hindsight._variants([top])) == MAX_WEIGHT_S  # in range


def test_the_search_also_repairs_the_late_tasks_of_the_plan_with_the_lowest_p95(late_shift):
    """After the runs at other weights (``_variants``), the first two repairs: one of the nearest plan's, one
    moving the worst late task of the plan with the lowest p95 wait (late past the target)."""
    shift = late_shift.cfg.shift
    onlines = [replace(shift, rule="rolling_horizon"), replace(shift, rule="hungarian_urgency", urgency_weight_s=300.0)]
    variants = len(list(hindsight._variants(onlines)))
    assert variants == 15
    site, tasks, shift = late_shift.site, late_shift.tasks[0], replace(shift, hindsight_evaluations=variants + 2)
    records = [run_shift(site, o, tasks, make_rule(o, site, 0)) for o in onlines + [replace(shift, rule="fcfs")]]
    shown = [_figures(r, shift) for r in records[:2]]
    target = (min(p for p, _ in shown), min(t for _, t in shown))
    *_, tried = hindsight.search(site, shift, tasks, onlines, records[:2], (hindsight.executed_orders(records[2]),
                                                                           records[2]), lambda o: make_rule(o, site, 0))
    assert len(tried) == variants + 2
    quickest = min(records + tried[:variants], key=lambda r: _figures(r, shift))
    assert _figures(quickest, shift)[1] > target[1]
    assert _distance(_figures(quickest, shift), target) > min(_distance(_figures(r, shift), target)
                                                             for r in records + tried[:variants])
    _, moved = next(hindsight._repairs(quickest, hindsight.executed_orders(quickest), shift, target, set()))
    assert moved in [hindsight.executed_orders(r) for r in tried[variants:]]


def test_the_front_keeps_the_figures_no_other_beats_on_both_lowest_p95_first():
    def figures(p95, late):
        return {"wait_s_p95": p95, "weighted_tardiness_s": late}
    tried = [figures(300.0, 2.0), figures(250.0, 5.0), figures(310.0, 0.0), figures(250.0, 5.0),
             figures(260.0, 5.0), figures(320.0, None), figures(300.0, 1.0)]
    assert hindsight.pareto_front(tried) == [figures(250.0, 5.0), figures(300.0, 1.0), figures(310.0, 0.0)]
    assert hindsight.pareto_front(tried)[0] is tried[1]  # of equal figures the first
    assert hindsight.pareto_front([]) == []


def test_a_hindsight_replication_reports_its_front_and_is_on_it(late_shift):
    """``wh_rl.simulate`` with ``shift.rule=hindsight`` gives each replication's figures the front of the plans it
    executed (candidates' runs, the solver's, the search's): none beats another on both, each candidate's run is on
    it or beaten, and the replication's own figures are on it."""
    shift = replace(late_shift.cfg.shift, hindsight_evaluations=4,
                    hindsight_starts=[HindsightStartConfig("rolling_horizon"),
                                      HindsightStartConfig("hungarian_urgency", urgency_weight_s=300.0)])
    (figures,) = run(replace(late_shift, cfg=replace(late_shift.cfg, shift=shift)))[1]
    front = figures["front"]
    points = [(f["wait_s_p95"], f["weighted_tardiness_s"] or 0.0) for f in front]
    assert points == sorted(points) and all(a[1] > b[1] for a, b in zip(points, points[1:]))
    assert (figures["wait_s_p95"], figures["weighted_tardiness_s"]) in points
    site, tasks = late_shift.site, late_shift.tasks[0]
    for start in shift.hindsight_starts:
        online = hindsight.start_shift(shift, start)
        run_figures = _figures(run_shift(site, online, tasks, make_rule(online, site, 0)), shift)
        assert any(p <= run_figures[0] and t <= run_figures[1] for p, t in points)
    assert all(set(f) == set(figures) - {"front"} for f in front)  # every figure of a replication


def test_a_repair_moves_the_worst_late_task_to_the_vehicle_free_soonest_after_its_arrival(late_shift):
    site, shift, tasks = late_shift.site, late_shift.cfg.shift, late_shift.tasks[0]
    online = replace(shift, rule="rolling_horizon")
    record = run_shift(site, online, tasks, make_rule(online, site, 0))
    orders = hindsight.executed_orders(record)
    late = [d for d in record.deliveries if d.task.due_s is not None and d.done_s > d.task.due_s]
    worst = max(late, key=lambda d: class_weight(shift, d.task.priority) * (d.done_s - d.task.due_s))
    taken = {d.task.id: d.assigned_s for d in record.deliveries}
    first_after = {v: next(t for t in order if t != worst.task.id and taken[t] >= worst.task.arrival_s)
                   for v, order in enumerate(orders)
                   if any(t != worst.task.id and taken[t] >= worst.task.arrival_s for t in order)}
    soonest = min(first_after, key=lambda v: taken[first_after[v]])
    task, moved = next(hindsight._repairs(record, orders, shift, (0.0, 0.0), set()))
    assert task == worst.task.id
    assert moved[soonest][moved[soonest].index(worst.task.id) + 1] == first_after[soonest]  # just before it
    assert [[t for t in order if t != worst.task.id] for order in moved] == \
        [[t for t in order if t != worst.task.id] for order in orders]  # the rest as they were


def test_a_runs_orders_with_its_assignment_times_repeat_it_exactly():
    """Paper map, 10 vehicles, 500 tasks an hour: rolling horizon keeps vehicles waiting for soon-free ones, so its
    orders alone replay it differently; with the moments it took each task they repeat it tick for tick."""
    plan = prepare(compose(["shift=paper", "shift.vehicles=10", "shift.hours=0.25", "shift.arrivals_per_hour=500",
                            "shift.replications=1", "shift.rule=rolling_horizon", "shift.urgency_weight_s=875.2",
                            "shift.horizon_s=107"]))
    site, shift, tasks = plan.site, plan.cfg.shift, plan.tasks[0]
    ruled = run_shift(site, shift, tasks, make_rule(shift, site, 0))

    def timeline(record):
        return [(d.vehicle, d.assigned_s, d.pickup_s, d.done_s) for d in record.deliveries]
    orders = hindsight.executed_orders(ruled)
    assert timeline(run_shift(site, shift, tasks, hindsight.PlanRule(orders))) != timeline(ruled)
    assert timeline(run_shift(site, shift, tasks, hindsight.PlanRule(orders, hindsight.assigned_times(ruled)))) == \
        timeline(ruled)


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
    ("hindsight_evaluations", -1, "shift.hindsight_evaluations=-1: must be the executed plans a replication, "
                                  "in [0, 1000]"),
])
def test_bad_hindsight_keys_name_the_key(key, value, message):
    with pytest.raises(ConfigError) as raised:
        ShiftConfig(**{key: value})
    assert str(raised.value) == message


def test_a_search_needs_candidates():
    with pytest.raises(ConfigError) as raised:
        ShiftConfig(hindsight_evaluations=4, hindsight_starts=[])
    assert str(raised.value) == ("shift.hindsight_evaluations=4: searches toward the candidates' figures: give "
                                 "shift.hindsight_starts")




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
