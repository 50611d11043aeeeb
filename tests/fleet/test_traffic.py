"""Vehicles that block each other (wh_rl.fleet.traffic) and the assignment rules
(wh_rl.fleet.rules.AssignmentRule): a head-on meeting in a one-cell aisle worked out by
hand, a saturated map, the homes, Hungarian against brute force, the rolling horizon,
and the bad inputs of a congested shift."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_simulate import assert_one_vehicle_a_cell_and_no_swaps, positions
from test_simulate_trace import cell_of, read

from wh_rl.config import ConfigError, LayoutConfig
from wh_rl.config.fleet import ShiftConfig, ShiftError, SimulateConfig
from wh_rl.fleet import traffic as shift_traffic
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.rules import AssignmentRule, urgency
from wh_rl.fleet.simulation import prepare, run
from wh_rl.fleet.tasks import Task
from wh_rl.fleet.trace import write_shift_trace
from wh_rl.fleet.traffic import choose_homes, cut_off_cell
from wh_rl.simulate import main as simulate_main
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.oracle import DistanceRows

ROOT = Path(__file__).resolve().parents[2]
# Two rooms joined by a one-cell aisle (row 2, columns 3-7):
#   col 0123456789A
#   0   ###########
#   1   #..#####..#
#   2   #T.......T#
#   3   #..#####..#
#   4   ###########
CORRIDOR = "###########\n#..#####..#\n#T.......T#\n#..#####..#\n###########"
# T0 waits in the left room for the right one, T1 in the right room for the left one.
CROSSING = "arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\n0,2,1,1,9\n0,2,9,1,1\n"


@pytest.fixture
def corridor(tmp_path) -> SimulateConfig:
    (tmp_path / "corridor.txt").write_text(CORRIDOR + "\n")
    (tmp_path / "tasks.csv").write_text(CROSSING)
    return SimulateConfig(layout=LayoutConfig(name="file", path=str(tmp_path / "corridor.txt")),
                          shift=ShiftConfig(tasks=str(tmp_path / "tasks.csv"), vehicles=2, start_cells=[[3, 8], [3, 2]],
                                            pickup_seconds=2, dropoff_seconds=2, hours=0.01, replications=1))


# By hand (nearest rule, 1 s a cell, 2 s to load and to unload): V0 starts in the right room at (3,8), V1 in
# the left at (3,2); each takes the task in its own room (2 cells), loads at 2-4 and must cross the aisle.
# Without congestion both drive the 9 cells through each other and are done at 15. With it V0 (planned first)
# drives as it would alone, done at 15: through the aisle at 6-10, (2,2) at 11, (1,2) at 12. V1 waits on its
# pickup (2,1) after loading until V0 has left (2,2), enters it at 12 and follows the same 9 cells: done at 22,
# 7 s later than alone. (Had V1 set off at 4 it would have met V0 inside the aisle, with no way past.)
HEAD_ON = {False: [(1, 0.0, 2, 2.0, 9, 15.0, 0.0), (0, 0.0, 2, 2.0, 9, 15.0, 0.0)],
           True: [(1, 0.0, 2, 2.0, 9, 22.0, 7.0), (0, 0.0, 2, 2.0, 9, 15.0, 0.0)]}


@pytest.mark.parametrize("congestion", [False, True])
def test_head_on_in_a_one_cell_aisle(corridor, congestion):
    plan = prepare(replace(corridor, shift=replace(corridor.shift, congestion=congestion)))
    (record,), (figures,) = run(plan)
    got = [(d.vehicle, d.assigned_s, d.empty_cells, d.pickup_s, d.loaded_cells, d.done_s, d.blocked_s)
           for d in record.deliveries]
    assert got == HEAD_ON[congestion]
    assert figures["blocked_s_per_task"] == (3.5 if congestion else 0.0)
    if congestion:
        assert_one_vehicle_a_cell_and_no_swaps(record)
        cells = positions(record)
        assert [plan.site.rc(cell) for cell in cells[0][6:13]] == [(2, 7), (2, 6), (2, 5), (2, 4), (2, 3), (2, 2),
                                                                   (1, 2)]
        assert [plan.site.rc(cell) for cell in cells[1][2:14]] == [(2, 1)] * 10 + [(2, 2), (2, 3)]
        assert cells[0][-1] == plan.site.start_cells[0] and cells[1][-1] == plan.site.start_cells[1]  # home again


def test_the_trace_shows_the_vehicle_that_makes_way(corridor, tmp_path):
    cfg = replace(corridor, shift=replace(corridor.shift, trace_step_s=1.0))
    plan = prepare(cfg)
    (record,), _ = run(plan)
    write_shift_trace(tmp_path / "shift.mcap", plan.site, cfg, record)
    topics = read(tmp_path / "shift.mcap")
    scenes = {t // 1_000_000_000: {e["id"]: e for e in m["entities"]} for t, m in topics["/scene"]}
    cells = positions(record)
    for t, scene in scenes.items():  # every vehicle where its reserved path has it
        for v in (0, 1):
            assert cell_of(scene[f"vehicle-{v}"], height=5) == plan.site.rc(cells[v][min(t, len(cells[v]) - 1)])
    labels = {t: scene["vehicle-1"]["texts"][0]["text"] for t, scene in scenes.items()}
    blocked = [t for t, text in labels.items() if text.endswith("blocked")]
    # V1, loaded at 4, waits on its pickup for V0 to come through the aisle until it sets off at 11-12
    assert blocked == [4, 5, 6, 7, 8, 9, 10] and labels[4] == "V1 T0 blocked" and labels[11] == "V1 T0"
    assert labels[3] == "V1 T0"  # loading is not being blocked
    assert scenes[7]["vehicle-1"]["cubes"][0]["color"]["g"] == 0.55
    assert not any(scene["vehicle-0"]["texts"][0]["text"].endswith("blocked") for scene in scenes.values())
    status = {t // 1_000_000_000: m["blocked_vehicles"] for t, m in topics["/wh_rl/shift"]}
    assert [t for t, n in status.items() if n] == blocked


@pytest.mark.parametrize("rule", ["nearest", "fcfs", "hungarian", "rolling_horizon"])
def test_a_saturated_small_map_finishes_every_task(rule):
    """The 10x10 map holds four parked vehicles; 900 tasks an hour is more than they can carry."""
    cfg = SimulateConfig(layout=LayoutConfig(name="small"), shift=ShiftConfig(
        rule=rule, stations=[[8, 4], [1, 5]], vehicles=4, hours=0.25, arrivals_per_hour=900, pickup_seconds=5,
        dropoff_seconds=5, replications=1, priority_shares=[0.5, 0.5], due_after_s=[600, 120], urgency_weight_s=60))
    plan = prepare(cfg)
    (record,), (figures,) = run(plan)
    assert len(record.tasks) == 231 and all(d is not None for d in record.deliveries)
    assert figures["utilisation"] > 0.99 and figures["undelivered_at_end"] > 80  # saturated: the queue grows
    assert figures["blocked_s_per_task"] > 0
    assert_one_vehicle_a_cell_and_no_swaps(record)


def test_homes_leave_the_pathway_whole():
    layout = load_layout("paper")
    stations = (24 * 26 + 7, 24 * 26 + 18)
    homes = choose_homes(layout, 40, stations, set(stations))
    assert len(homes) == 40 and len(set(homes)) == 40
    assert cut_off_cell(layout, set(homes)) is None
    candidate = layout.task_candidate.flatten()
    assert not any(bool(candidate[h]) for h in homes) and not set(homes) & set(stations)
    assert [divmod(h, 26) for h in homes[:4]] == [(24, 6), (24, 8), (24, 17), (24, 19)]  # along the wall, by the stations
    small = load_layout("small")
    assert len(choose_homes(small, 10, (8 * 10 + 4,), {8 * 10 + 4})) == 4  # the corners; more would cut an aisle off
    assert cut_off_cell(small, {1 * 10 + 1, 5 * 10 + 1}) == 2 * 10 + 1  # column 1's candidates lose their way out


def assignment_cost(costs: np.ndarray, pairs) -> float:
    return float(sum(costs[i, j] for i, j in pairs))


def test_hungarian_matches_brute_force_on_small_instances():
    plan = prepare(SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], rule="hungarian", replications=1,
                                                    hours=0.1)))
    rule = make_rule(plan.cfg.shift, plan.site, 0)
    rng = np.random.default_rng(0)
    candidates = plan.site.layout.task_candidate.flatten().nonzero().flatten().numpy()
    pathway = plan.site.layout.pathway.flatten().nonzero().flatten().numpy()
    for _ in range(30):
        vehicles, count = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        cells = [int(c) for c in rng.choice(pathway, vehicles)]
        tasks = [Task(i, 0.0, int(p), plan.site.stations[0]) for i, p in enumerate(rng.choice(candidates, count, False))]
        choices = rule.choose(cells, tasks, 0.0)
        costs = np.array([[plan.site.distance[c, t.pickup] for t in tasks] for c in cells], dtype=float)
        pairs = [(i, tasks.index(choice.task)) for i, choice in enumerate(choices) if choice is not None]
        assert len(pairs) == min(vehicles, count) and len({j for _, j in pairs}) == len(pairs)
        best = min(assignment_cost(costs, zip(rows, cols))
                   for rows in itertools.permutations(range(vehicles), min(vehicles, count))
                   for cols in itertools.permutations(range(count), min(vehicles, count)))
        assert assignment_cost(costs, pairs) == best


def test_urgency_and_the_rolling_horizon():
    plan = prepare(SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], replications=1, hours=0.1,
                                                    priority_shares=[0.5, 0.5], due_after_s=[1000, 100])))
    shift, site = plan.cfg.shift, plan.site
    near, far = 22 * 26 + 6, 22 * 26 + 14  # candidates 1 and 7 cells from (22, 7)
    vehicle = 22 * 26 + 7
    calm = Task(0, 0.0, near, site.stations[0], priority=0, due_s=1000.0)
    pressing = Task(1, 0.0, far, site.stations[0], priority=1, due_s=100.0)
    assert urgency(shift, calm, 50.0) == pytest.approx(0.05) and urgency(shift, pressing, 50.0) == pytest.approx(1.0)
    assert urgency(shift, Task(2, 0.0, near, site.stations[0]), 50.0) == 0.0  # no due time
    rules = {weight: AssignmentRule(site, shift, weight, None) for weight in (0.0, 10.0)}
    assert rules[0.0].choose([vehicle], [calm, pressing], 50.0)[0].task is calm  # nearer
    assert rules[10.0].choose([vehicle], [calm, pressing], 50.0)[0].task is pressing  # 7 - 10*1 < 1 - 10*0.05
    rolling = AssignmentRule(site, shift, 0.0, 30.0)
    beside = [(near, 60.0)]  # a busy vehicle whose drop-off is the near pickup, free 10 s from now
    assert rolling.costs([vehicle], [calm, pressing], 50.0, beside).tolist() == [[1.0, 7.0], [10.0, 18.0]]
    (choice,) = rolling.choose([vehicle], [calm, pressing], 50.0, beside)
    assert choice.task is pressing  # calm is left for the vehicle about to be free beside it: 7 + 10 < 1 + 18
    assert rolling.choose([vehicle], [calm], 50.0, [(near, 90.0)])[0].task is calm  # 40 s away: past the horizon


def test_the_age_term_takes_the_older_task_at_its_weight():
    """``age_weight``: a second of wait takes that many seconds off a task's cost. The tasks 1 and 7 cells away,
    the far one 10 s older: a weight past 0.6 (6 s of travel over 10 s of age) takes the far one."""
    plan = prepare(SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], replications=1, hours=0.1)))
    shift, site = plan.cfg.shift, plan.site
    near, far, vehicle = 22 * 26 + 6, 22 * 26 + 14, 22 * 26 + 7
    young, old = Task(0, 10.0, near, site.stations[0]), Task(1, 0.0, far, site.stations[0])
    costs = {w: AssignmentRule(site, shift, 0.0, None, w).costs([vehicle], [young, old], 50.0).tolist()
             for w in (0.0, 0.5, 1.0)}
    assert costs == {0.0: [[1.0, 7.0]], 0.5: [[-19.0, -18.0]], 1.0: [[-39.0, -43.0]]}
    assert [AssignmentRule(site, shift, 0.0, None, w).choose([vehicle], [young, old], 50.0)[0].task
            for w in (0.0, 0.5, 1.0)] == [young, young, old]  # 10 s of age outweighs 6 s of travel only past 0.6


CONGESTION_ERRORS = {  # overrides on the paper shift, and the one line each must print
    "more vehicles than homes": (["shift.vehicles=500"], "shift.vehicles=500: with shift.congestion=true each vehicle "
                                                        "parks on a cell of its own"),
    "a start cell twice": (["shift.vehicles=2", "shift.start_cells=[[24,5],[24,5]]"],
                           "shift.start_cells[1] (24, 5) is also vehicle 0's start cell"),
    "a start cell on a task candidate": (["shift.vehicles=1", "shift.start_cells=[[22,2]]"],
                                         "shift.start_cells[0] (22, 2) is a task candidate"),
    "start cells that cut an aisle": (["shift.vehicles=2", "shift.start_cells=[[3,1],[22,1]]"],
                                      "shift.start_cells: vehicles parked at their start cells cut off the pathway "
                                      "cell (4, 1)"),
    "a weight out of range": (["shift.urgency_weight_s=-5"], "shift.urgency_weight_s=-5.0: must be a number of "
                                                            "seconds in [0, 86400]"),
    "a horizon out of range": (["shift.horizon_s=1e9"], "shift.horizon_s=1000000000.0: must be a number of seconds"),
    "an age weight out of range": (["shift.age_weight=-1"], "shift.age_weight=-1.0: must be seconds of cost a second "
                                                             "of wait, in [0, 100]"),
}


@pytest.mark.parametrize("case", CONGESTION_ERRORS)
def test_congestion_bad_input_is_one_line_and_leaves_no_output(case, tmp_path, run_main):
    overrides, message = CONGESTION_ERRORS[case]
    out = run_main(simulate_main, "wh_rl.simulate", *overrides, f"hydra.run.dir={tmp_path / 'run'}", cwd=ROOT)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"wh_rl.simulate: error: {message}"), out.stderr
    assert not (tmp_path / "run").exists()


def test_config_keys_of_the_assignment_rules(tmp_path):
    with pytest.raises(ConfigError, match=r"^shift.priority_weights=\[1.0\]: must be null or 2 positive values"):
        ShiftConfig(priority_shares=[0.5, 0.5], priority_weights=[1.0])
    (tmp_path / "tasks.csv").write_text("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col,due_s,priority\n"
                                        "0,2,1,8,4,60,3\n")
    with pytest.raises(ShiftError, match=f"^{tmp_path}/tasks.csv: task 0 has priority 3, but shift.priority_weights "
                                         "gives 2 classes"):
        prepare(SimulateConfig(layout=LayoutConfig(name="small"), shift=ShiftConfig(
            tasks=str(tmp_path / "tasks.csv"), vehicles=1, start_cells=[[1, 1]], priority_shares=[0.5, 0.5],
            priority_weights=[1.0, 3.0])))


def test_a_vehicle_that_cannot_plan_on_its_way_home_plans_from_home(monkeypatch):
    """With no expansions allowed on the way home every such plan falls back to the reserved drive
    home and a plan from there: still one vehicle a cell, every task delivered, and slower."""
    cfg = SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], vehicles=4, hours=0.3, arrivals_per_hour=300,
                                           replications=1))
    plan = prepare(cfg)
    (direct,), (fast,) = run(plan)
    monkeypatch.setattr(shift_traffic, "EN_ROUTE_BUDGET", 0)
    (record,), (slow,) = run(plan)
    assert all(d is not None for d in record.deliveries)
    assert_one_vehicle_a_cell_and_no_swaps(record)
    cells = positions(record)
    home = plan.site.start_cells
    went_home = [home[d.vehicle] in cells[d.vehicle][math.ceil(d.assigned_s):round(d.pickup_s) + 1]
                 for d in record.deliveries]
    assert all(went_home)  # every trip called home first
    cells = positions(direct)
    assert not all(home[d.vehicle] in cells[d.vehicle][math.ceil(d.assigned_s):round(d.pickup_s) + 1]
                   for d in direct.deliveries)
    assert slow["blocked_s_per_task"] > fast["blocked_s_per_task"]


def test_forgetting_the_past_reservations_changes_no_plan(monkeypatch):
    """The reservations before the current tick are swept every ``FORGET_EVERY`` ticks; sweeping every tick and
    never give the same trips, tick for tick, and the same figures."""
    cfg = SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], vehicles=6, hours=0.3, arrivals_per_hour=400,
                                           replications=1, rule="policy"))
    plan = prepare(cfg)
    runs = []
    for every in (1, 10 ** 9):
        monkeypatch.setattr(shift_traffic, "FORGET_EVERY", every)
        (record,), (figures,) = run(plan)
        runs.append((positions(record), {k: v for k, v in figures.items() if k != "decision_ms"}))
    assert runs[0] == runs[1]
    assert runs[0][1]["blocked_s_per_task"] > 0  # the vehicles did meet


def test_reserved_near_counts_the_reservations_ahead_within_the_radius():
    """Row 1 of the small map, cells (1, 1)..(1, 8): a path reserved along it from tick 10, one cell a tick; at
    tick 12 the next 60 ticks hold (1, 4)..(1, 8) once each and (1, 8) 55 more times (it stays there)."""
    layout = load_layout("small")
    traffic = shift_traffic.Traffic(layout, (11, 88), DistanceRows.shared(layout), 1, 1)
    traffic._reserve(0, 10, [11, 12, 13, 14, 15, 16, 17, 18] + [18] * 60)
    near = traffic.reserved_near([14, 18, 88], tick=12, look_ahead=60, radius=2)
    # (1, 4): (1, 4) (1, 5) (1, 6) within 2 steps, once each; (1, 8): (1, 6) (1, 7) and (1, 8) 56 times
    assert near.tolist() == [3 / 60, 58 / 60, 0.0]
    assert traffic.reserved_near([14], tick=200).tolist() == [0.0]  # nothing ahead any more
