"""The fleet shift (wh_rl.fleet.shift, wh_rl.fleet.rules, wh_rl.fleet.simulation, its report wh_rl.fleet.report,
python -m wh_rl.simulate): a scripted shift
worked out by hand, the rules' choices, common random numbers, determinism and bad input."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import pytest

from wh_rl.config import ConfigError, LayoutConfig
from wh_rl.config.fleet import ShiftConfig, ShiftError, SimulateConfig
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.simulation import compose, prepare, run
from wh_rl.fleet.tasks import Task, read_tasks_csv
from wh_rl.simulate import main as simulate_main

ROOT = Path(__file__).resolve().parents[2]
# The scripted shift's map: one rack block between two aisles.
#   col 0123456
#   0   #######
#   1   #T...T#      task candidates: (1,1), (1,5), (3,3)
#   2   #.SSS.#
#   3   #..T..#
#   4   #######
LINE = "#######\n#T...T#\n#.SSS.#\n#..T..#\n#######"
HEADER = "arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col,due_s,priority\n"
# T0 and T1 arrive at once, T2 while both vehicles are busy; T2 is due before it can be delivered.
SCRIPT = HEADER + "0,1,1,3,5,30,0\n0,3,3,3,1,,0\n5,1,5,1,1,20,1\n"
TIMING = dict(congestion=False, vehicles=2, start_cells=[[3, 1], [3, 5]], cell_seconds=1.0, pickup_seconds=2.0, dropoff_seconds=3.0,
              hours=0.005, replications=1)  # an 18 s window


@pytest.fixture
def script(tmp_path) -> tuple[Path, Path]:
    """The map file and the task CSV of the scripted shift."""
    (tmp_path / "line.txt").write_text(LINE + "\n")
    (tmp_path / "tasks.csv").write_text(SCRIPT)
    return tmp_path / "line.txt", tmp_path / "tasks.csv"


def scripted_config(script, **shift) -> SimulateConfig:
    layout, tasks = script
    return SimulateConfig(layout=LayoutConfig(name="file", path=str(layout)),
                          shift=ShiftConfig(tasks=str(tasks), **{**TIMING, **shift}))


def simulate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wh_rl.simulate", *args], capture_output=True, text=True, cwd=ROOT)


@pytest.fixture
def simulate_here(run_main):
    """``simulate`` in this process (``run_main``: no Python start per call), for a run refused before it starts."""
    return lambda *args: run_main(simulate_main, "wh_rl.simulate", *args, cwd=ROOT)


def cli_args(script, out: Path, *extra: str) -> list[str]:
    layout, tasks = script
    return ["layout=file", f"layout.path={layout}", f"shift.tasks={tasks}", "shift.stations=null", "shift.vehicles=2",
            "shift.congestion=false", "shift.start_cells=[[3,1],[3,5]]", "shift.cell_seconds=1", "shift.pickup_seconds=2",
            "shift.dropoff_seconds=3", "shift.hours=0.005", "shift.replications=1", f"hydra.run.dir={out}", *extra]


# By hand (nearest rule, 1 s a cell, 2 s to load, 3 s to unload):
# t=0   V0 at (3,1) and V1 at (3,5) are free; T0 and T1 are open. V0 asks first (lower id): T0 at (1,1) and
#       T1 at (3,3) are both 2 cells away, T0 is the lower id. V1 takes T1, the only one left (2 cells).
#       V0 reaches (1,1) at 2, loads until 4, drives 6 cells to (3,5) until 10, unloads until 13.
#       V1 reaches (3,3) at 2, loads until 4, drives 2 cells to (3,1) until 6, unloads until 9.
# t=5   T2 arrives; nobody is free.
# t=9   V1 is free at (3,1) and takes T2: 6 cells to (1,5) until 15, loads until 17, 4 cells to (1,1) until 21,
#       unloads until 24. V0, free at 13, finds nothing open.
EXPECTED_DELIVERIES = [  # (vehicle, start cell, assigned, empty cells, pickup, loaded cells, done)
    (0, (3, 1), 0.0, 2, 2.0, 6, 13.0),
    (1, (3, 5), 0.0, 2, 2.0, 2, 9.0),
    (1, (3, 1), 9.0, 6, 15.0, 4, 24.0),
]
EXPECTED_METRICS = {
    "tasks": 3.0,
    "empty_travel_cells_per_task": 10 / 3, "empty_travel_ft_per_task": 50 / 3,
    "loaded_travel_cells_per_task": 4.0, "loaded_travel_ft_per_task": 20.0,
    "wait_s_mean": 14 / 3,  # waits 2, 2, 10
    "wait_s_p95": 9.2,  # numpy's linear interpolation: 2 + 0.9 * (10 - 2)
    "tasks_per_hour": 400.0,  # T0 and T1 delivered within the 18 s window of 0.005 h
    "late_share": 0.5, "lateness_s_mean": 2.0,  # T0 on time (13 <= 30), T2 4 s late (24 > 20)
    "weighted_tardiness_s": 8 / 3,  # class weights 1 (T0, class 0) and 2 (T2, class 1): (1*0 + 2*4) / 3
    "blocked_s_per_task": 0.0,  # congestion off
    "utilisation": 31 / 36,  # V0 busy 0-13, V1 0-18 within the window; 2 vehicles x 18 s
    "undelivered_at_end": 1.0, "last_delivery_h": 24 / 3600,
    "nearest_choice_share": 1.0,  # one choice among two tasks (V0's at t=0), an exact-nearest one
}


def assert_figures(figures: dict, expected: dict) -> None:
    assert {k: v for k, v in figures.items() if k != "decision_ms"} == pytest.approx(expected, abs=1e-12)
    assert figures["decision_ms"] > 0


def test_scripted_shift_event_times_and_metrics(script):
    plan = prepare(scripted_config(script))
    (record,), (figures,) = run(plan)
    site = plan.site
    got = [(d.vehicle, site.rc(d.start_cell), d.assigned_s, d.empty_cells, d.pickup_s, d.loaded_cells, d.done_s)
           for d in record.deliveries]
    assert got == EXPECTED_DELIVERIES
    assert [(d.time_s, d.vehicle, d.open_tasks, d.task, d.distance, d.nearest_task) for d in record.decisions] == [
        (0.0, 0, 2, 0, 2, 0), (0.0, 1, 1, 1, 2, 1), (9.0, 1, 1, 2, 6, 2)]
    assert_figures(figures, EXPECTED_METRICS)


def test_scripted_shift_through_the_app(script, tmp_path):
    out = simulate(*cli_args(script, tmp_path / "run"))
    assert out.returncode == 0, out.stderr
    result = json.loads((tmp_path / "run" / "shift.json").read_text())
    assert (result["rule"], result["replications"]) == ("nearest", 1)
    means = {name: stat["mean"] for name, stat in result["metrics"].items()}
    assert_figures(means, EXPECTED_METRICS)
    assert all(stat["std"] == 0.0 for stat in result["metrics"].values())
    assert {"empty_travel_ft_per_task", "loaded_travel_ft_per_task", "wait_s_mean", "wait_s_p95", "tasks_per_hour",
            "late_share", "utilisation", "decision_ms"} <= set(result["metrics"])
    markdown = (tmp_path / "run" / "shift.md").read_text()
    assert "| wait_s_p95 | 9.2 | 0 |" in markdown and "rule nearest" in markdown and markdown in out.stdout


def test_rules_rank_tasks_by_their_own_keys(script):
    """From (1,4): T0 at (3,3) is 3 cells away as the crow flies but 5 around the racks; T1 at (1,1) is 3
    both ways. T0 is older, T1 more urgent."""
    plan = prepare(scripted_config(script))
    tasks = [Task(0, 0.0, 3 * 7 + 3, 3 * 7 + 1, priority=0), Task(1, 1.0, 1 * 7 + 1, 3 * 7 + 1, priority=1)]
    vehicle = 1 * 7 + 4
    chosen = {rule: make_rule(replace(plan.cfg.shift, rule=rule), plan.site, 0).choose([vehicle], tasks)[0].task.id
              for rule in ("nearest", "rectilinear", "fcfs", "priority_nearest")}
    assert chosen == {"nearest": 1, "rectilinear": 0, "fcfs": 0, "priority_nearest": 1}
    urgent_far = [replace(tasks[0], priority=2), tasks[1]]
    assert make_rule(replace(plan.cfg.shift, rule="priority_nearest"), plan.site, 0).choose(
        [vehicle], urgent_far)[0].task.id == 0
    def draws():
        return [make_rule(replace(plan.cfg.shift, rule="random"), plan.site, r).choose([vehicle], tasks)[0].task.id
                for r in range(40)]

    first = draws()
    assert set(first) == {0, 1} and draws() == first  # both drawn; each replication's stream is seeded


def busy_config(**shift) -> SimulateConfig:
    """The paper layout, 3 vehicles, 200 tasks an hour for half an hour: queues form."""
    return SimulateConfig(shift=ShiftConfig(stations=[[24, 7], [24, 18]], vehicles=3, hours=0.5,
                                            arrivals_per_hour=200, priority_shares=[0.7, 0.3],
                                            due_after_s=[900, 300], replications=2, **shift))


def positions(record) -> list[list[int]]:
    """Every vehicle's cell at every tick of a congested shift, from its driven paths (it
    stays on the last cell of a path until the next one begins)."""
    end = max(start + len(cells) for pieces in record.tracks for start, cells in pieces)
    out = []
    for pieces in record.tracks:
        cells = [pieces[0][1][0]] * end
        for start, piece in pieces:
            cells[start:] = piece + [piece[-1]] * (end - start - len(piece))
        out.append(cells[:end])
    return out


def assert_one_vehicle_a_cell_and_no_swaps(record) -> None:
    ticks = list(zip(*positions(record)))
    for t, cells in enumerate(ticks):
        assert len(set(cells)) == len(cells), f"tick {t}: two vehicles share a cell"
    for t, (now, after) in enumerate(zip(ticks, ticks[1:])):
        moves = {(a, b) for a, b in zip(now, after) if a != b}
        assert not any((b, a) in moves for a, b in moves), f"ticks {t}-{t + 1}: two vehicles swap cells"


RULES_OF_RECORD = ["nearest", "rectilinear", "fcfs", "random", "priority_nearest", "hungarian", "hungarian_urgency",
                   "rolling_horizon"]


@pytest.mark.parametrize("congestion", [False, True])
@pytest.mark.parametrize("rule", RULES_OF_RECORD)
def test_every_task_is_delivered_once_by_one_vehicle_at_a_time(rule, congestion):
    plan = prepare(busy_config(rule=rule, congestion=congestion, urgency_weight_s=300.0))
    records, _ = run(plan)
    distance = plan.site.distance
    for record in records:
        assert len(record.tasks) > 50
        assert [d.task.id for d in record.deliveries] == list(range(len(record.tasks)))
        assert sorted(d.task for d in record.decisions) == list(range(len(record.tasks)))  # one claim each
        assert max(d.open_tasks for d in record.decisions) >= 5  # a real queue
        for d in record.deliveries:
            assert d.task.arrival_s <= d.assigned_s <= d.pickup_s < d.done_s
        for vehicle in range(record.vehicles):
            jobs = sorted((d for d in record.deliveries if d.vehicle == vehicle), key=lambda d: d.assigned_s)
            assert all(a.done_s <= b.assigned_s for a, b in zip(jobs, jobs[1:]))
            if not congestion:
                assert all(a.task.dropoff == b.start_cell for a, b in zip(jobs, jobs[1:]))
                assert all(d.blocked_s == 0 for d in jobs) and record.tracks is None
        if congestion:
            assert_one_vehicle_a_cell_and_no_swaps(record)
            cells = positions(record)
            for d in record.deliveries:  # the vehicle is at the pickup and the drop-off when the record says
                tick = round(d.pickup_s)
                assert cells[d.vehicle][tick:tick + 10] == [d.task.pickup] * 10  # loading: 10 s, 1 s a tick
                assert cells[d.vehicle][round(d.done_s) - 10:round(d.done_s)] == [d.task.dropoff] * 10
                alone = distance[d.start_cell, d.task.pickup] + 10 + distance[d.task.pickup, d.task.dropoff] + 10
                assert d.blocked_s == d.done_s - math.ceil(d.assigned_s) - alone >= 0
                assert d.empty_cells >= distance[d.start_cell, d.task.pickup]
            assert sum(d.blocked_s for d in record.deliveries) > 0  # three vehicles on two stations do meet


def test_every_rule_sees_the_same_arrivals():
    plans = {rule: prepare(busy_config(rule=rule)) for rule in ("nearest", "fcfs", "random", "priority_nearest")}
    first = plans["nearest"].tasks
    assert all(plan.tasks == first for plan in plans.values())
    assert prepare(busy_config(rule="dqn", model=str(ROOT / "models" / "paper-2tasks.pt"))).tasks == first
    assert first[0] != first[1]  # replications draw their own arrivals
    records = {rule: run(plan)[0] for rule, plan in plans.items()}
    assert all([r.tasks for r in recs] == first for recs in records.values())
    waits = {rule: [d.pickup_s for d in recs[0].deliveries] for rule, recs in records.items()}
    assert len({tuple(w) for w in waits.values()}) == len(waits)  # ... and serve them differently


def without_timing(figures: list[dict]) -> list[dict]:
    return [{k: v for k, v in f.items() if k != "decision_ms"} for f in figures]


def test_the_same_seed_gives_the_same_numbers():
    for rule in ("nearest", "random"):
        a, b = run(prepare(busy_config(rule=rule)))[1], run(prepare(busy_config(rule=rule)))[1]
        assert without_timing(a) == without_timing(b)
        c = run(prepare(busy_config(rule=rule, seed=1)))[1]
        assert without_timing(c) != without_timing(a)


CSV_FAULTS = {
    "pickup not a task candidate": ("0,1,2,3,1", "tasks.csv: line 2: pickup (1, 2) is not a task candidate"),
    "drop-off on a wall": ("0,1,1,0,3", "tasks.csv: line 2: drop-off (0, 3) is a wall, not a pathway cell"),
    "drop-off on a rack": ("0,1,1,2,2", "tasks.csv: line 2: drop-off (2, 2) is a storage rack"),
    "drop-off off the map": ("0,1,1,9,3", "tasks.csv: line 2: drop-off (9, 3) is outside the 5x7 map"),
    "not a number": ("x,1,1,3,1", "tasks.csv: line 2: arrival_s='x' is not a number"),
}


@pytest.mark.parametrize("fault", CSV_FAULTS)
def test_csv_faults_name_the_file_and_line(fault, script, tmp_path):
    row, message = CSV_FAULTS[fault]
    bad = tmp_path / "tasks.csv"
    bad.write_text("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\n" + row + "\n")
    with pytest.raises(ShiftError, match="^" + re.escape(f"{tmp_path}/{message}")):
        read_tasks_csv(bad, prepare(scripted_config(script)).site.layout)


def test_csv_header_order_and_empty_file(script, tmp_path):
    layout = prepare(scripted_config(script)).site.layout
    cases = {
        "arrival_s,pickup_row,pickup_col,dropoff_row\n0,1,1,3\n": "line 1: the header needs arrival_s,pickup_row,"
                                                                 "pickup_col,dropoff_row,dropoff_col",
        HEADER.replace("priority", "prio") + "0,1,1,3,1,,\n": "line 1: the header needs arrival_s,pickup_row,"
                                                             "pickup_col,dropoff_row,dropoff_col (optional: "
                                                             "due_s,priority); unknown column 'prio'",
        HEADER + "9,1,1,3,1,,\n5,1,5,3,1,,\n": "line 3: arrival_s=5 is before the previous row's 9",
        HEADER + "5,1,1,3,1,4,\n": "line 2: due_s=4 is before its arrival_s=5",
        HEADER + "5,1,1,3,1\n": "line 2: expected one field per header column",
        HEADER: "no tasks (only a header)",
    }
    for i, (text, message) in enumerate(cases.items()):
        (tmp_path / f"{i}.csv").write_text(text)
        with pytest.raises(ShiftError, match=re.escape(f"{tmp_path}/{i}.csv: {message}")):
            read_tasks_csv(tmp_path / f"{i}.csv", layout)


def test_cells_and_keys_are_checked(script):
    with pytest.raises(ShiftError, match=r"^shift.start_cells: 2 cells for shift.vehicles=3 "):
        prepare(scripted_config(script, vehicles=3))
    with pytest.raises(ShiftError, match=r"^shift.start_cells\[1\] \(2, 3\) is a storage rack"):
        prepare(scripted_config(script, start_cells=[[3, 1], [2, 3]]))
    with pytest.raises(ShiftError, match=r"^shift.stations\[0\] \(0, 0\) is a wall, not a pathway cell of layout 'paper'"):
        prepare(SimulateConfig(shift=ShiftConfig(stations=[[0, 0]])))
    with pytest.raises(ShiftError, match="^shift.stations: layout 'paper' has no stations"):
        prepare(SimulateConfig(shift=ShiftConfig()))
    with pytest.raises(ConfigError, match="^shift.rule='fifo': must be dqn, nearest, rectilinear, fcfs, random, priority_nearest, hungarian, hungarian_urgency, rolling_horizon, policy, learned or hindsight$"):
        ShiftConfig(rule="fifo")
    with pytest.raises(ConfigError, match="^shift.rule='dqn': needs shift.model="):
        ShiftConfig(rule="dqn")
    with pytest.raises(ConfigError, match="^shift.device='tpu': must be cpu, cuda, cuda:N or auto$"):
        ShiftConfig(device="tpu")
    with pytest.raises(ConfigError, match=r"^shift.due_after_s=\[60.0\]: must be null or 2 positive values"):
        ShiftConfig(priority_shares=[0.5, 0.5], due_after_s=[60.0])
    with pytest.raises(ShiftError, match="^shift.arrivals_per_hour=0.01: replication 0 drew no task in shift.hours=1"):
        prepare(SimulateConfig(shift=ShiftConfig(stations=[[24, 7]], hours=1, arrivals_per_hour=0.01)))


def test_stations_may_come_from_the_map_file(tmp_path):
    (tmp_path / "site.yaml").write_text("name: site\nstations: [[3, 2]]\nmap: |\n  " + LINE.replace("\n", "\n  ") + "\n")
    cfg = SimulateConfig(layout=LayoutConfig(name="file", path=str(tmp_path / "site.yaml")),
                         shift=ShiftConfig(congestion=False, vehicles=2, hours=0.1, arrivals_per_hour=60, replications=1))
    plan = prepare(cfg)
    assert plan.site.stations == (3 * 7 + 2,) and plan.site.start_cells == (23, 23)
    assert {task.dropoff for task in plan.tasks[0]} == {23}
    with pytest.raises(ShiftError, match=rf"^{tmp_path}/site.yaml: stations\[0\] \(2, 2\) is a storage rack"):
        (tmp_path / "site.yaml").write_text((tmp_path / "site.yaml").read_text().replace("[3, 2]", "[2, 2]"))
        prepare(cfg)


BAD_INPUTS = {  # the bad inputs the issue names: overrides, and the one line that must say what is wrong
    "pickup not a task candidate": (["shift.tasks={dir}/bad.csv"], "{dir}/bad.csv: line 2: pickup (1, 2) is not a "
                                                                   "task candidate of layout 'line'"),
    "drop-off on a wall": (["shift.tasks={dir}/wall.csv"], "{dir}/wall.csv: line 2: drop-off (0, 3) is a wall"),
    "arrivals out of order": (["shift.tasks={dir}/order.csv"], "{dir}/order.csv: line 3: arrival_s=5 is before"),
    "unknown rule": (["shift.rule=fifo"], "shift.rule='fifo': must be dqn, nearest, rectilinear, fcfs, random, priority_nearest, hungarian, hungarian_urgency, rolling_horizon, policy, learned or hindsight"),
    "dqn without a model": (["shift.rule=dqn"], "shift.rule='dqn': needs shift.model=<model file or run directory>"),
    "dqn with a missing model": (["shift.rule=dqn", "shift.model={dir}/none.pt"],
                                 "shift.model={dir}/none.pt: {dir}/none.pt: checkpoint not found"),
    "fewer start cells than vehicles": (["shift.vehicles=3"], "shift.start_cells: 2 cells for shift.vehicles=3"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_input_is_one_line_and_leaves_no_output(case, script, tmp_path, simulate_here):
    overrides, message = BAD_INPUTS[case]
    d = script[1].parent
    (d / "bad.csv").write_text(HEADER + "0,1,2,3,1,,\n")
    (d / "wall.csv").write_text(HEADER + "0,1,1,0,3,,\n")
    (d / "order.csv").write_text(HEADER + "9,1,1,3,1,,\n5,1,5,3,1,,\n")
    run_dir = tmp_path / "run"
    out = simulate_here(*cli_args(script, run_dir, *(o.format(dir=d) for o in overrides)))
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"wh_rl.simulate: error: {message.format(dir=d)}"), out.stderr
    assert not run_dir.exists()  # Hydra's own record of the refused run is gone too


def test_a_sweep_job_with_a_bad_input_does_not_stop_the_others(script, tmp_path):
    sweep = tmp_path / "sweep"
    out = simulate("-m", *cli_args(script, tmp_path / "unused"), "shift.rule=fifo,nearest", f"hydra.sweep.dir={sweep}")
    error = "wh_rl.simulate: error: shift.rule='fifo': must be dqn, nearest, rectilinear, fcfs, random, priority_nearest, hungarian, hungarian_urgency, rolling_horizon, policy, learned or hindsight"
    assert out.returncode == 1
    assert out.stderr.splitlines()[0] == error and out.stderr.count(error) == 1, out.stderr  # when it failed
    assert out.stderr.splitlines()[-1] == "wh_rl.simulate: 1 of 2 sweep jobs failed (#0); each error is above"
    assert not (sweep / "0").exists()  # the failed job left no folder; the sweep's own record stays
    assert (sweep / "multirun.yaml").is_file()
    assert json.loads((sweep / "1" / "shift.json").read_text())["config"]["shift"]["rule"] == "nearest"


def test_dqn_model_whose_map_does_not_fit(tmp_path, simulate_here):
    run_dir = tmp_path / "run"
    out = simulate_here("shift=crossdock", "shift.rule=dqn", f"shift.model={ROOT / 'models' / 'paper-2tasks.pt'}",
                   f"hydra.run.dir={run_dir}")
    assert out.returncode == 1 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert out.stderr.startswith(f"wh_rl.simulate: error: shift.model={ROOT / 'models' / 'paper-2tasks.pt'}: ")
    assert "a 20x34 map does not fit the 26x26 frame" in out.stderr
    assert not run_dir.exists()


def test_a_rule_sweep_puts_the_rules_side_by_side(script, tmp_path):
    out = simulate("-m", *cli_args(script, tmp_path / "unused", "shift.rule=nearest,fcfs",
                                   f"hydra.sweep.dir={tmp_path / 'sweep'}"))
    assert out.returncode == 0, out.stderr
    table = (tmp_path / "sweep" / "shift.md").read_text().splitlines()
    assert table[0] == "| metric | shift.rule=nearest | shift.rule=fcfs |"
    assert "| wait_s_mean | 4.667 ± 0 | 4.667 ± 0 |" in table  # the script leaves fcfs no other choice
    assert [json.loads((tmp_path / "sweep" / n / "shift.json").read_text())["rule"] for n in "01"] == ["nearest", "fcfs"]


def test_threads_of_one_process_compose_their_own_configs_at_once():
    """A Dask worker runs study jobs on several threads of one process, and Hydra's search path is one
    per-process global: each thread still gets the config of its own overrides."""
    with ThreadPoolExecutor(4) as pool:
        fleets = list(pool.map(lambda n: compose(["shift=paper", f"shift.vehicles={n}"]).shift.vehicles,
                               [1 + i % 5 for i in range(16)]))
    assert fleets == [1 + i % 5 for i in range(16)]
