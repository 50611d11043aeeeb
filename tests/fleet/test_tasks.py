"""wh_rl.fleet.tasks: the seeded Poisson stream (its own random stream per replication, worked out by hand)
and the task CSV (parsed exactly; each fault one ShiftError naming the file and the line)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from wh_rl.config import LayoutConfig
from wh_rl.config.fleet import ShiftConfig, ShiftError, SimulateConfig
from wh_rl.fleet.simulation import prepare
from wh_rl.fleet.tasks import ARRIVAL_STREAM, Task, draw_tasks, read_tasks_csv


@pytest.fixture(scope="module")
def site():
    cfg = SimulateConfig(layout=LayoutConfig(name="small"), shift=ShiftConfig(
        stations=[[8, 4], [1, 5]], vehicles=2, hours=0.5, arrivals_per_hour=120, replications=1,
        priority_shares=[0.75, 0.25], due_after_s=[600, 120]))
    return prepare(cfg).site


def test_the_stream_is_a_poisson_count_of_sorted_uniform_arrivals(site):
    shift = ShiftConfig(stations=[[8, 4], [1, 5]], hours=0.5, arrivals_per_hour=120, seed=7,
                        priority_shares=[0.75, 0.25], due_after_s=[600, 120])
    tasks = draw_tasks(site, shift, 3)
    rng = np.random.default_rng([7, 3, ARRIVAL_STREAM])  # the same draws, in the same order, by hand
    count = int(rng.poisson(60.0))
    arrivals = np.sort(rng.uniform(0.0, 1800.0, count))
    candidates = site.layout.task_candidate.flatten().nonzero().flatten().numpy()
    pickups, dropoffs = rng.choice(candidates, count), rng.choice(np.asarray(site.stations), count)
    priorities = rng.choice(2, count, p=[0.75, 0.25])
    assert tasks == [Task(i, float(arrivals[i]), int(pickups[i]), int(dropoffs[i]), int(priorities[i]),
                          float(arrivals[i]) + (600.0, 120.0)[priorities[i]]) for i in range(count)]
    assert [t.id for t in tasks] == list(range(count)) and all(0 <= t.arrival_s < 1800 for t in tasks)
    assert draw_tasks(site, shift, 3) == tasks  # a replication's stream depends on (seed, replication) alone
    assert draw_tasks(site, shift, 4) != tasks and draw_tasks(site, replace(shift, seed=8), 3) != tasks
    assert all(t.due_s is None for t in draw_tasks(site, replace(shift, due_after_s=None), 3))


def test_a_task_file_is_read_exactly(tmp_path, site):
    path = tmp_path / "tasks.csv"
    path.write_text("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col,due_s,priority\n"
                    "0,2,1,8,4,,\n"
                    "12.5,3,8,1,5,300,2\n")
    width = site.layout.width
    assert read_tasks_csv(path, site.layout) == [Task(0, 0.0, 2 * width + 1, 8 * width + 4, 0, None),
                                                 Task(1, 12.5, 3 * width + 8, 1 * width + 5, 2, 300.0)]


@pytest.mark.parametrize("text, fault", [
    ("arrival_s,pickup_row,pickup_col,dropoff_row\n", "line 1: the header needs arrival_s,pickup_row,pickup_col,"
                                                       "dropoff_row,dropoff_col (optional: due_s,priority); missing "
                                                       "dropoff_col"),
    ("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\n", "no tasks (only a header)"),
    ("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\nsoon,2,1,8,4\n", "line 2: arrival_s='soon' is not a "
                                                                                "number"),
    ("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\n5,2,1,8,4\n1,2,1,8,4\n",
     "line 3: arrival_s=1 is before the previous row's 5 (rows must be in arrival order)"),
    ("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col,due_s\n5,2,1,8,4,2\n",
     "line 2: due_s=2 is before its arrival_s=5"),
    ("arrival_s,pickup_row,pickup_col,dropoff_row,dropoff_col\n5,2,1\n", "line 2: expected one field per header "
                                                                        "column"),
])
def test_a_bad_task_file_names_the_file_and_the_line(tmp_path, site, text, fault):
    path = tmp_path / "tasks.csv"
    path.write_text(text)
    with pytest.raises(ShiftError) as raised:
        read_tasks_csv(path, site.layout)
    assert str(raised.value) == f"{path}: {fault}"
    with pytest.raises(ShiftError, match="task file not found"):
        read_tasks_csv(tmp_path / "none.csv", site.layout)
