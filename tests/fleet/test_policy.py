"""shift.rule=policy (wh_rl.fleet.policy): with every term at zero it decides as rolling_horizon, each
term of its cost worked out by hand, the option to keep a vehicle free, and the bad values of its keys."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from wh_rl.config import ConfigError
from wh_rl.config.fleet import PolicyConfig
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.policy import PolicyRule
from wh_rl.fleet.rules import class_weight, urgency
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.fleet.tasks import Task


@pytest.fixture(scope="module")
def busy():
    """Paper map, 3 vehicles, congestion on, 10 minutes near capacity."""
    return prepare(compose(["shift=paper", "shift.vehicles=3", "shift.hours=0.17", "shift.arrivals_per_hour=260",
                            "shift.replications=1", "shift.rule=policy", "shift.urgency_weight_s=900",
                            "shift.horizon_s=70"]))


def test_with_every_term_at_zero_it_decides_as_rolling_horizon(busy):
    site, shift, tasks = busy.site, busy.cfg.shift, busy.tasks[0]
    ours = run_shift(site, shift, tasks, make_rule(shift, site, 0))
    rolling = run_shift(site, replace(shift, rule="rolling_horizon"), tasks,
                        make_rule(replace(shift, rule="rolling_horizon"), site, 0))
    assert [(d.vehicle, d.assigned_s, d.done_s) for d in ours.deliveries] == \
        [(d.vehicle, d.assigned_s, d.done_s) for d in rolling.deliveries]


def test_each_term_of_the_cost_by_hand(busy):
    site, shift = busy.site, busy.cfg.shift
    policy = PolicyConfig(loaded_weight=0.5, slack_weight_s=100.0, slack_scale_s=60.0, next_weight=2.0)
    rule = PolicyRule(site, replace(shift, policy=policy))
    cells = [c for c in range(site.layout.height * site.layout.width) if site.layout.task_candidate.flatten()[c]]
    vehicle, now = site.start_cells[0], 50.0
    tasks = [Task(0, 0.0, cells[5], site.stations[0], 2, 300.0), Task(1, 40.0, cells[200], site.stations[1], 0, None)]
    cost = rule.costs([vehicle], tasks, now)
    candidates = np.array(cells)
    for j, task in enumerate(tasks):
        reach = site.distance[vehicle, task.pickup] * shift.cell_seconds
        loaded = site.distance[task.pickup, task.dropoff] * shift.cell_seconds
        expected = reach - 900.0 * urgency(shift, task, now) + 0.5 * loaded \
            + 2.0 * float(site.distance[task.dropoff][candidates].mean()) * shift.cell_seconds
        if task.due_s is not None:
            slack = max(task.due_s - now - reach - (shift.pickup_seconds + loaded + shift.dropoff_seconds), 0.0)
            expected -= 100.0 * class_weight(shift, task.priority) * math.exp(-slack / 60.0)
        assert cost[0, j] == pytest.approx(expected, rel=1e-12)


def test_a_vehicle_stays_free_where_every_task_costs_more_than_idling(busy):
    site, shift = busy.site, busy.cfg.shift
    vehicle = site.start_cells[0]
    cells = [c for c in range(site.layout.height * site.layout.width) if site.layout.task_candidate.flatten()[c]]
    far = max(cells, key=lambda c: site.distance[vehicle, c])
    task = Task(0, 0.0, far, site.stations[0])
    travel = site.distance[vehicle, far] * shift.cell_seconds
    cheap_idle = PolicyRule(site, replace(shift, urgency_weight_s=0.0, policy=PolicyConfig(idle_cost_s=travel - 1)))
    dear_idle = PolicyRule(site, replace(shift, urgency_weight_s=0.0, policy=PolicyConfig(idle_cost_s=travel + 1)))
    assert cheap_idle.choose([vehicle], [task], 0.0) == [None]
    assert dear_idle.choose([vehicle], [task], 0.0)[0].task is task


@pytest.mark.parametrize("key, value, message", [
    ("slack_scale_s", 0.0, "shift.policy.slack_scale_s=0.0: must be seconds in (0, 86400]"),
    ("loaded_weight", math.inf, "shift.policy.loaded_weight=inf: must be a weight in [-100, 100]"),
    ("slack_weight_s", -1.0, "shift.policy.slack_weight_s=-1.0: must be a number of seconds in [0, 86400]"),
    ("idle_cost_s", -1.0, "shift.policy.idle_cost_s=-1.0: must be null or seconds in [0, 86400]"),
])
def test_bad_policy_keys_name_the_key(key, value, message):
    with pytest.raises(ConfigError) as raised:
        PolicyConfig(**{key: value})
    assert str(raised.value) == message


def test_a_bad_policy_key_from_the_command_line_names_it():
    with pytest.raises(ConfigError, match=r"^shift.policy.next_weight=500.0: must be a weight in \[-100, 100\]$"):
        compose(["shift.rule=policy", "shift.policy.next_weight=500"])
