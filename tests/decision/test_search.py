"""wh_rl.decision.search.first_reached: the tasks TaskSelector's searches select, with each search caught in a
loop stopped where the loop shows (the env path for the paper CNN; the walk for a planner: test_walk.py)."""

from __future__ import annotations

import torch
from test_selector import always_down_checkpoint

from wh_rl.decision.search import first_reached
from wh_rl.decision.selector import TaskSelector
from wh_rl.warehouse.rollouts import play_replications


def test_first_reached_is_the_selectors_choice():
    selector = TaskSelector.from_checkpoint("models/paper-4tasks.pt")
    scenarios = selector.env(100, 4).reset()
    vehicles, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    assert first_reached(selector, vehicles, tasks) == selector(vehicles, tasks)["selected_task"].tolist()


def test_a_search_caught_in_a_loop_stops_at_once_with_no_task():
    """Always down (test_selector's rigged network): from (1, 1) it reaches the task at (4, 1); from the bottom
    aisle it bumps the wall, its frame stack repeats, and the search stops there."""
    selector = TaskSelector(always_down_checkpoint())
    vehicles, tasks = torch.tensor([[1, 1], [8, 4]]), torch.tensor([[[4, 1], [7, 1]], [[6, 1], [7, 1]]])
    assert first_reached(selector, vehicles, tasks) == [0, -1]
    played = play_replications(selector.env(2, 2), selector.actor, selector.env(2, 2).reset().update(
        {"vehicle_position": vehicles, "task_positions": tasks}), skip_finished=True, stop_loops=True)
    assert played["selected_task"].tolist() == [0, -1] and played["steps"].tolist() == [3, 250]
    assert played["return"].isnan().tolist() == [False, True]  # stopped, not played to the step limit
