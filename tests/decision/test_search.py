"""wh_rl.decision.search.first_reached: the tasks TaskSelector's searches select, with each search caught in a
loop stopped where the loop shows (the env path for the paper CNN; the walk for a planner: test_walk.py)."""

from __future__ import annotations

import torch

from wh_rl.decision.search import first_reached
from wh_rl.decision.selector import TaskSelector
from wh_rl.warehouse.rollouts import play_replications


def test_first_reached_is_the_selectors_choice_and_stops_loops_early():
    selector = TaskSelector.from_checkpoint("models/paper-4tasks.pt")
    scenarios = selector.env(100, 4).reset()
    vehicles, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    chosen = selector(vehicles, tasks)["selected_task"]
    assert first_reached(selector, vehicles, tasks) == chosen.tolist()
    played = play_replications(selector.env(100, 4), selector.actor, scenarios.select(*scenarios.keys()),
                               skip_finished=True, stop_loops=True)
    looped = played["return"].isnan()  # stopped at a repeated frame stack, not played to the step limit
    assert looped.any()
    assert torch.equal(played["selected_task"][looped], torch.full((int(looped.sum()),), -1))
