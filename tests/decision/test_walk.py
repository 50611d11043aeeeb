"""wh_rl.learner.walk: the planner's walk on its move map selects the task the env path selects, on
``WH_RL_WALK_SCENARIOS`` scenarios (default 1,000; docs/benchmarks.md gives the 10,000 run) on each of three map
sizes, with the same steps and paths; a loop ends with no task; bad scenarios raise as in the env
(wh_rl.warehouse.scenario); the fleet's first_reached, wh_rl.evaluate and the training evaluations walk too."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from wh_rl.config.warehouse import GeneratorConfig
from wh_rl.decision.search import first_reached
from wh_rl.decision.selector import TaskSelector
from wh_rl.learner.walk import NO_TASK, walk
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.rollouts import play_replications

MODEL = "models/general.pt"
SCENARIOS = int(os.environ.get("WH_RL_WALK_SCENARIOS", "1000"))
"""Scenarios a map: the env path costs about a minute per 10,000 on the paper map on this host's core."""


def layouts():
    """Three sizes: the 10x10 small map, the paper's 26x26, a generated 48x48 (a seed outside the held-out ones)."""
    return {"small": load_layout("small"), "paper": load_layout("paper"),
            "generated": generate_layout(GeneratorConfig(seed=90_001, height=[48, 48], width=[48, 48],
                                                         rack_length=[3, 20], aisle_width=[1, 3]))}


@pytest.mark.parametrize("name", ["small", "paper", "generated"])
def test_the_walk_selects_the_env_paths_task(name):
    layout = layouts()[name]
    walking = TaskSelector.from_checkpoint(MODEL, layout=layout)
    stepping = TaskSelector.from_checkpoint(MODEL, layout=layout, fused=False)
    env = stepping.env(SCENARIOS, 4)
    scenarios = env.reset().select("vehicle_position", "task_positions")
    played = play_replications(env, stepping.actor, scenarios, skip_finished=True, stop_loops=True)
    walked = walking(scenarios["vehicle_position"], scenarios["task_positions"], distances=False)
    assert torch.equal(walked["selected_task"], played["selected_task"])
    assert torch.equal(walked["steps"], played["steps"])
    assert (walked["selected_task"] >= 0).float().mean() > 0.95  # the property is about real searches
    assert first_reached(walking, scenarios["vehicle_position"], scenarios["task_positions"]) == \
        played["selected_task"].tolist()


def test_the_walks_paths_and_distances_are_the_env_paths():
    layout = load_layout("paper")
    walking = TaskSelector.from_checkpoint(MODEL, layout=layout)
    stepping = TaskSelector.from_checkpoint(MODEL, layout=layout, fused=False)
    scenarios = stepping.env(200, 3).reset()
    vehicle, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    walked, stepped = walking(vehicle, tasks), stepping(vehicle, tasks)
    assert walked["path"].shape == stepped["path"].shape and torch.equal(walked["path"], stepped["path"])
    assert torch.equal(walked["task_distances"], stepped["task_distances"])
    one = walking(vehicle[0], tasks[0])  # unbatched: no batch dimension, as the env path
    assert one.batch_size == torch.Size([]) and int(one["selected_task"]) == int(stepped["selected_task"][0])


def test_the_walks_inference_tensors_leave_training_and_later_decisions_alone():
    """The walk works under inference_mode and propagates its frames itself: the planner's cache of its last value
    maps (what training's and the env path's calls reuse) is left as it was, and a training step after a walk
    still gets gradients."""
    layout = load_layout("paper")
    walking = TaskSelector.from_checkpoint(MODEL, layout=layout)
    env = walking.env(8, 4)
    scenarios = env.reset()
    network = walking.walking_network(env)
    observation = scenarios["observation"]
    with torch.no_grad():
        before = network(observation)
    cached = network._cache
    walking(scenarios["vehicle_position"], scenarios["task_positions"], distances=False)
    assert network._cache is cached
    with torch.no_grad():
        assert torch.equal(network(observation), before)
    network(observation).sum().backward()
    grads = [p.grad for p in network.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads) and any(g.abs().sum() > 0 for g in grads)


def test_a_walk_caught_in_a_loop_ends_with_no_task():
    """A 1x4 corridor (padded: width 6), the vehicle on cell 1, the task on cell 4; the tables send it right from
    1 and left from 2, whatever is visited: 1, 2, 1, 2, ... After its 3rd step without a new cell (2 visited)
    it stops: no task, ``max_steps`` steps, the path ends there."""
    width, cells = 6, 18
    walkable = np.zeros((1, cells), dtype=bool)
    walkable[0, 7:11] = True  # row 1 of the padded map, cols 1..4
    table = np.full((1, cells, 4), -np.inf)
    table[0, 8] = [0, 0, 0, 1]  # right from (0, 0)
    table[0, 9] = [0, 0, 1, 0]  # left from (0, 1)

    def moves(rows, cells):  # the same table as on the map and visited
        return table[rows, cells], table[rows, cells]

    selected, steps, path = walk(moves, walkable, np.array([8]), np.array([[10]]), width, max_steps=50)
    assert selected.tolist() == [NO_TASK] and steps.tolist() == [50]
    assert path[0, :5].tolist() == [8, 9, 8, 9, 8] and (path[0, 5:] == -1).all()
    table[0, 9] = [0, 0, 0, 1]  # right from (0, 1) too: onto the task at (0, 2) in two steps
    selected, steps, path = walk(moves, walkable, np.array([8]), np.array([[10]]), width, max_steps=50)
    assert selected.tolist() == [0] and steps.tolist() == [2] and path[0, :3].tolist() == [8, 9, 10]


def test_a_bad_scenario_raises_as_in_the_env():
    walking = TaskSelector.from_checkpoint(MODEL, layout=load_layout("paper"))
    with pytest.raises(ValueError, match=r"invalid scenario for env 0: vehicle_position is not a pathway cell"):
        walking([0, 0], [[4, 1], [9, 20]])
    with pytest.raises(ValueError, match=r"invalid scenario for env 0: two tasks share a cell"):
        walking([1, 1], [[4, 1], [4, 1]])


def test_wh_rl_evaluate_and_the_training_evaluation_walk_to_the_env_paths_figures(monkeypatch):
    from wh_rl import train as training
    from wh_rl.config import EvaluateConfig
    from wh_rl.learner import evaluation

    run = EvaluateConfig(checkpoint=MODEL, task_count=4, replications=300, num_envs=100)
    checkpoint, cfg = evaluation.policy_config(run)
    walked = evaluation.evaluate_on(checkpoint, cfg, run, load_layout("paper"), 300)
    monkeypatch.setattr(evaluation, "walking_network", lambda actor, env: None)
    stepped = evaluation.evaluate_on(checkpoint, cfg, run, load_layout("paper"), 300)
    assert walked[1] == stepped[1]  # every rule's report, the DQN's first
    assert torch.equal(walked[0]["played"]["selected_task"], stepped[0]["played"]["selected_task"])
    assert "return" not in walked[0]["played"].keys()
    selector = TaskSelector.from_checkpoint(MODEL, layout=load_layout("paper"))
    env = selector.env(100, 4)
    reports = []
    for walks in (True, False):
        if not walks:
            monkeypatch.setattr(training, "walking_network", lambda actor, env: None)
        env.base_env.set_seed(5)
        reports.append(training.evaluate_greedy(selector.cfg, env, selector.actor, 5.0, 2))
    assert reports[0] == reports[1] and reports[0]["replications"] == 200
