"""WarehouseEnv with several layouts: each sub-env on its own map, in one batch, no Python loop."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from wh_rl.config import Config, EnvConfig, GeneratorConfig, LayoutConfig
from wh_rl.learner.models import make_actor
from wh_rl.warehouse.env import WarehouseEnv, pad_layout
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.generator import generate_layouts
from wh_rl.warehouse.layout import parse_layout
from wh_rl.warehouse.maps import load_layout

UP, DOWN, LEFT, RIGHT = range(4)
SMALL = load_layout("small")  # 10x10
# 7x12: one long rack row in the middle; column 1 runs from row 1 to row 5
WIDE = parse_layout("\n".join([
    "############",
    "#..........#",
    "#..........#",
    "#..SSSSSS..#",
    "#..........#",
    "#..........#",
    "############",
]), name="wide")


def test_each_sub_env_steps_on_its_own_map():
    env = WarehouseEnv([SMALL, WIDE], task_count=2, batch_size=2)
    assert (env.observation_spec["observation"].shape[-2:]) == (10, 12)  # the common frame
    start = TensorDict({"vehicle_position": torch.tensor([[1, 1], [1, 1]]),
                        "task_positions": torch.tensor([[[4, 1], [7, 1]], [[2, 4], [4, 7]]])}, batch_size=[2])
    td = env.reset(start)
    assert td["layout_index"].tolist() == [0, 1]
    assert td["task_distances"].tolist() == [[3, 6], [4, 9]]  # each on its own map
    obs = td["observation"]
    assert obs[0, 1, 10].item() == -1 and obs[1, 1, 10].item() == 0  # col 10: SMALL's padding wall, WIDE's aisle
    assert obs[1, 8, 3].item() == -1  # WIDE padded below with walls
    rewards, selected = [], []
    for action in (DOWN, DOWN, DOWN, DOWN, DOWN):
        td = env.step(td.set("action", torch.tensor([action, action])))
        rewards.append(td["next", "reward"].squeeze(-1))
        selected.append(td["next", "selected_task"].tolist())
        td = td["next"]
    # SMALL: (2,1) (3,1) then the task at (4,1). WIDE: (2,1) (3,1) (4,1) (5,1), then the bottom wall.
    rewards = torch.stack(rewards)
    assert torch.equal(rewards[:3], torch.tensor([[-0.01, -0.01], [-0.01, -0.01], [1.0, -0.01]]))
    assert torch.equal(rewards[3:, 1], torch.tensor([-0.01, -1.0]))
    assert selected[2] == [0, -1] and selected[4][1] == -1
    assert td["vehicle_position"][1].tolist() == [5, 1]


def test_random_sampling_draws_maps_and_valid_scenarios():
    layouts = [SMALL, WIDE]
    env = WarehouseEnv(layouts, task_count=3, batch_size=64, layout_sampling="random", seed=0)
    seen = torch.zeros(2)
    for _ in range(5):
        td = env.reset()
        maps = td["layout_index"]
        seen += torch.bincount(maps, minlength=2)
        for b in range(64):
            padded = env.layouts[int(maps[b])]
            r, c = td["vehicle_position"][b].tolist()
            assert padded.pathway[r, c]
            assert all(padded.task_candidate[r, c] for r, c in td["task_positions"][b].tolist())
    assert seen.min() > 100  # both maps drawn
    fixed = WarehouseEnv(layouts, task_count=3, batch_size=5)
    assert fixed.reset()["layout_index"].tolist() == [0, 1, 0, 1, 0]


def test_given_layout_index_and_errors():
    env = WarehouseEnv([SMALL, WIDE], task_count=2, batch_size=1)
    start = {"vehicle_position": torch.tensor([[1, 10]]), "task_positions": torch.tensor([[[2, 4], [4, 7]]])}
    td = env.reset(TensorDict({**start, "layout_index": torch.tensor([1])}, batch_size=[1]))
    assert td["layout_index"].tolist() == [1]
    with pytest.raises(ValueError, match="vehicle_position is not a pathway cell"):  # (1, 10) is padding on SMALL
        env.reset(TensorDict(start, batch_size=[1]))
    with pytest.raises(ValueError, match=r"layout_index is not in \[0, 2\)"):
        env.reset(TensorDict({**start, "layout_index": torch.tensor([2])}, batch_size=[1]))
    with pytest.raises(ValueError, match="does not fit the 8x8 frame"):
        pad_layout(SMALL, (8, 8))
    with pytest.raises(ValueError, match="this env has 2 layouts"):
        _ = env.layout


def test_generated_maps_from_config_feed_the_paper_network():
    generator = GeneratorConfig(seed=40, count=3, height=[12, 16], width=[12, 16])
    cfg = Config(task_count=2, layout=LayoutConfig(name="generated", generator=generator),
                 env=EnvConfig(num_envs=8, layout_sampling="random"))
    env = make_env(cfg)
    assert [each.rows[:each.height] for each in env.base_env.layouts] == [
        pad_layout(each, (16, 16)).rows for each in generate_layouts(generator)]
    rollout = env.rollout(30, break_when_any_done=False)
    assert rollout["observation"].shape == (8, 30, 4, 16, 16)
    assert set(rollout["layout_index"].flatten().tolist()) == {0, 1, 2}
    assert make_actor(cfg, env)(rollout[:, 0])["action"].shape == (8,)
