"""The dqn rule: a trained TaskSelector in the shift. Every check holds for any model (the
shipped models/paper-2tasks.pt is only a network to run): the loop-stopped search selects what
TaskSelector selects, choices are valid open tasks among the offered cells, and batched searches
give the choices made one vehicle at a time."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from wh_rl.config.fleet import ShiftConfig, SimulateConfig
from wh_rl.decision.search import first_reached
from wh_rl.fleet.rules import DqnRule, load_selector
from wh_rl.fleet.simulation import prepare, run
from wh_rl.fleet.tasks import Task
from wh_rl.warehouse.factory import make_env

ROOT = Path(__file__).resolve().parents[2]
MODEL = str(ROOT / "models" / "paper-2tasks.pt")
STATIONS = [[24, 7], [24, 18]]


@pytest.fixture(scope="module")
def plan():
    """The paper layout with the dqn rule (2-task model), checked and loaded once."""
    torch.set_num_threads(1)
    return prepare(SimulateConfig(shift=ShiftConfig(rule="dqn", model=MODEL, stations=STATIONS, vehicles=4,
                                                    hours=0.25, arrivals_per_hour=200, replications=1)))


@pytest.mark.parametrize("task_count", [2, 3])
def test_the_loop_stopped_search_selects_what_task_selector_selects(plan, task_count):
    selector = plan.model
    scenarios = make_env(replace(selector.cfg, task_count=task_count), num_envs=24, seed=11).reset()
    vehicles, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    expected = selector(vehicles, tasks)["selected_task"].tolist()
    assert first_reached(selector, vehicles, tasks) == expected
    assert [first_reached(selector, vehicles[i:i + 1], tasks[i:i + 1])[0] for i in range(6)] == expected[:6]


def tasks_at(plan, cells: list[tuple[int, int]], start_id: int = 0) -> list[Task]:
    width = plan.site.width
    return [Task(start_id + i, float(i), r * width + c, plan.site.stations[0]) for i, (r, c) in enumerate(cells)]


def test_choices_are_open_tasks_at_the_offered_cells(plan):
    rule = DqnRule(plan.site, plan.model)
    assert rule.k == 2
    site = plan.site
    station = site.stations[0]  # (24, 7)
    # five open tasks on four cells: (22, 6) twice; the nearest cells by Manhattan distance are (22, 6), (22, 10)
    open_tasks = tasks_at(plan, [(22, 6), (22, 10), (4, 1), (22, 6), (3, 19)])
    (choice,) = rule.choose([station], open_tasks)
    assert choice.task in open_tasks and choice.task.pickup in {22 * 26 + 6, 22 * 26 + 10}
    assert choice.task.id != 3  # a cell stands for its oldest task
    assert choice.depends == {0, 1, 3}  # the tasks on the offered cells
    assert choice.search in ("found", "failed") and choice.preselected is True
    assert choice.offered_nearest is True  # (22, 6) is also the exact nearest
    # nothing to choose: one open cell, or a vehicle standing on an open pickup cell; no search
    (one,) = rule.choose([station], tasks_at(plan, [(4, 1), (4, 1)]))
    assert (one.task.id, one.search, one.depends) == (0, None, {0, 1})
    (here,) = rule.choose([22 * 26 + 10], open_tasks)
    assert (here.task.id, here.search) == (1, None)


def test_fewer_open_cells_than_k_are_searched_as_they_are(plan, monkeypatch):
    rule = DqnRule(plan.site, plan.model)
    seen = []
    real = first_reached

    def spy(selector, vehicles, tasks):
        seen.append(tuple(tasks.shape))
        return real(selector, vehicles, tasks)

    monkeypatch.setattr("wh_rl.fleet.rules.first_reached", spy)
    open_tasks = tasks_at(plan, [(22, 6), (22, 10), (4, 1)])
    rule.k = 4  # as a 4-task model would: three open cells are offered as three tasks
    choices = rule.choose([plan.site.stations[0], plan.site.stations[1]], open_tasks)
    assert seen == [(2, 3, 2)]  # one batch of two searches
    assert all(c.task in open_tasks and c.preselected is False and c.depends == {0, 1, 2} for c in choices)


def burst_plan(plan, batch: bool):
    """Ten tasks at time 0 and four vehicles, two of them on the same station: they ask together."""
    cells = [(22, 2), (22, 10), (22, 15), (4, 1), (12, 4), (3, 19), (22, 22), (15, 9), (3, 2), (22, 6)]
    later = [replace(task, arrival_s=120.0 + 30 * i) for i, task in enumerate(tasks_at(plan, cells[:4], 10))]
    shift = replace(plan.cfg.shift, batch_decisions=batch, congestion=False)
    site = replace(plan.site, start_cells=(plan.site.stations[0], plan.site.stations[0], plan.site.stations[1],
                                           22 * 26 + 12))
    return replace(plan, cfg=replace(plan.cfg, shift=shift), site=site,
                   tasks=[[replace(t, arrival_s=0.0) for t in tasks_at(plan, cells)] + later])


def test_batched_searches_give_the_one_by_one_choices(plan, monkeypatch):
    asked = []
    real = DqnRule.choose

    def spy(self, cells, tasks, *fleet):
        asked.append(len(cells))
        return real(self, cells, tasks, *fleet)

    monkeypatch.setattr(DqnRule, "choose", spy)
    (batched,), (figures,) = run(burst_plan(plan, batch=True))
    assert max(asked) == 4  # the four vehicles at t=0 were asked at once
    assert sum(asked) > len(batched.decisions)  # some answers were made stale by an earlier claim, and asked again
    asked.clear()
    (single,), _ = run(burst_plan(plan, batch=False))
    assert set(asked) == {1}
    assert single.decisions == batched.decisions and single.deliveries == batched.deliveries
    assert len(batched.deliveries) == 14 and len({d.task for d in batched.decisions}) == 14
    assert 0.0 <= figures["dqn_search_failed_share"] <= 1.0 and figures["dqn_search_share"] > 0


def test_load_selector_checks_the_model_against_the_map(plan):
    assert load_selector(plan.cfg.shift, plan.site).cfg.task_count == 2
