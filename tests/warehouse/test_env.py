"""The batched warehouse env: scripted episodes on tiny maps, partial resets, seeding, specs."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from wh_rl.config import Config, LayoutConfig, RewardsConfig
from wh_rl.warehouse.env import WarehouseEnv
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import parse_layout
from wh_rl.warehouse.maps import available_layouts, load_layout

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def scenario(env, vehicle, tasks):
    batch = env.batch_size[0]
    return TensorDict(
        {
            "vehicle_position": torch.tensor(vehicle).reshape(batch, 2),
            "task_positions": torch.tensor(tasks).reshape(batch, env.task_count, 2),
        },
        batch_size=env.batch_size,
    )


def step(env, td, *actions):
    td["action"] = torch.tensor(actions)
    return env.step(td)["next"]


def test_scripted_episode_rewards_codes_and_selection(tiny_layout):
    env = WarehouseEnv(tiny_layout, 1, batch_size=1)
    td = env.reset(scenario(env, [3, 3], [[1, 3]]))
    assert td["observation"][0].tolist() == [
        [-1, -1, -1, -1, -1, -1],
        [-1, 0, 0, 100, 0, -1],
        [-1, 0, -1, -1, 0, -1],
        [-1, 0, 0, 33, 0, -1],
        [-1, -1, -1, -1, -1, -1],
    ]
    assert td["selected_task"].tolist() == [-1]
    script = [
        (UP, -1.0, (3, 3)),  # into the rack: bump, stay
        (RIGHT, -0.01, (3, 4)),
        (LEFT, -0.05, (3, 3)),  # back onto a visited cell
        (DOWN, -1.0, (3, 3)),  # into the wall
        (LEFT, -0.01, (3, 2)),
        (LEFT, -0.01, (3, 1)),  # a candidate cell without a task is a plain step
        (UP, -0.01, (2, 1)),
        (UP, -0.01, (1, 1)),
        (RIGHT, -0.01, (1, 2)),
    ]
    for action, reward, position in script:
        td = step(env, td, action)
        assert td["reward"].item() == pytest.approx(reward)
        assert td["vehicle_position"][0].tolist() == list(position)
        assert not td["done"].item() and td["selected_task"].item() == -1
    assert td["observation"][0].tolist() == [
        [-1, -1, -1, -1, -1, -1],
        [-1, -5, 33, 100, 0, -1],
        [-1, -5, -1, -1, 0, -1],
        [-1, -5, -5, -5, -5, -1],
        [-1, -1, -1, -1, -1, -1],
    ]
    td = step(env, td, RIGHT)
    assert td["reward"].item() == 1.0
    assert td["terminated"].item() and td["done"].item() and not td["truncated"].item()
    assert td["selected_task"].item() == 0
    assert td["observation"][0, 1].tolist() == [-1, -5, -5, 33, 0, -1]  # vehicle over task


def test_off_the_grid_is_a_bump():
    layout = parse_layout("..\n.S", name="open")
    env = WarehouseEnv(layout, 1, batch_size=4)
    td = env.reset(scenario(env, [[0, 0]] * 4, [[[0, 1]], [[0, 1]], [[1, 0]], [[1, 0]]]))
    td = step(env, td, UP, LEFT, UP, DOWN)
    assert td["reward"].squeeze(1).tolist() == [-1.0, -1.0, -1.0, 1.0]
    assert td["vehicle_position"].tolist() == [[0, 0], [0, 0], [0, 0], [1, 0]]
    assert td["selected_task"].tolist() == [-1, -1, -1, 0]


def test_selected_index_among_several_tasks():
    layout = load_layout("small")
    env = WarehouseEnv(layout, 3, batch_size=1)
    td = env.reset(scenario(env, [1, 4], [[[1, 2], [2, 4], [3, 4]]]))
    td = step(env, td, DOWN)
    assert (td["reward"].item(), td["selected_task"].item()) == (1.0, 1)


def test_reward_values_are_parameters(tiny_layout):
    rewards = RewardsConfig(task=10.0, obstacle=-3.0, revisit=-0.5, step=-0.25)
    env = WarehouseEnv(tiny_layout, 1, batch_size=1, rewards=rewards)
    td = env.reset(scenario(env, [3, 3], [[1, 3]]))
    for action, want in [(UP, -3.0), (RIGHT, -0.25), (LEFT, -0.5), (RIGHT, -0.5), (UP, -0.25), (UP, -0.25), (LEFT, 10.0)]:
        td = step(env, td, action)
        assert td["reward"].item() == want


def test_invalid_scenarios_are_rejected(tiny_layout):
    env = WarehouseEnv(tiny_layout, 1, batch_size=2)
    cases = {
        "vehicle_position is not a pathway cell": ([[3, 3], [2, 2]], [[[1, 3]], [[1, 3]]]),
        "a task is not on a task candidate cell": ([[3, 3], [3, 3]], [[[1, 3]], [[1, 1]]]),
        "a task lies under the vehicle": ([[3, 3], [1, 3]], [[[1, 3]], [[1, 3]]]),
    }
    for message, (vehicle, tasks) in cases.items():
        with pytest.raises(ValueError, match=f"invalid scenario for env 1: {message}"):
            env.reset(scenario(env, vehicle, tasks))
    two = WarehouseEnv(load_layout("small"), 2, batch_size=1)
    with pytest.raises(ValueError, match="invalid scenario for env 0: two tasks share a cell"):
        two.reset(scenario(two, [1, 4], [[[1, 2], [1, 2]]]))
    with pytest.raises(ValueError, match=r"task_positions must be \[B, 2, 2\]"):
        two.reset(scenario(env, [[1, 4], [1, 4]], [[[1, 1]], [[1, 1]]])[:1])


def test_random_resets_place_tasks_on_distinct_candidates_away_from_the_vehicle():
    layout = load_layout("small")
    env = WarehouseEnv(layout, 4, batch_size=20_000, seed=3)
    td = env.reset()
    vehicle, tasks = td["vehicle_position"], td["task_positions"]
    assert layout.pathway[vehicle[:, 0], vehicle[:, 1]].all()
    assert layout.task_candidate[tasks[..., 0], tasks[..., 1]].all()
    flat = tasks[..., 0] * layout.width + tasks[..., 1]
    assert (flat.sort(1).values.diff(dim=1) > 0).all()
    assert not (tasks == vehicle.unsqueeze(1)).all(-1).any()
    # Uniform over the 44 pathway cells and over the 32 candidates (counts within 15% of the mean).
    starts = torch.bincount(vehicle[:, 0] * layout.width + vehicle[:, 1], minlength=100)[layout.pathway.flatten()]
    assert starts.min() > 0.85 * 20_000 / 44 and starts.max() < 1.15 * 20_000 / 44
    placed = torch.bincount(flat.flatten(), minlength=100)[layout.task_candidate.flatten()]
    assert placed.min() > 0.85 * 80_000 / 32 and placed.max() < 1.15 * 80_000 / 32


def test_partial_reset_touches_only_flagged_envs(tiny_layout):
    env = WarehouseEnv(tiny_layout, 1, batch_size=3, seed=0)
    td = env.reset(scenario(env, [[3, 3]] * 3, [[[1, 3]]] * 3))
    td = step(env, td, RIGHT, RIGHT, RIGHT)
    before = td.clone()
    td["_reset"] = torch.tensor([[False], [True], [False]])
    after = env.reset(td)
    for key in ("observation", "vehicle_position", "task_positions", "selected_task"):
        assert torch.equal(after[key][[0, 2]], before[key][[0, 2]]), key
    assert (after["observation"][1] == -5).sum() == 0  # env 1 starts afresh: only its start is visited
    td = step(env, after, LEFT, LEFT, LEFT)
    assert td["reward"].squeeze(1)[[0, 2]].tolist() == pytest.approx([-0.05, -0.05])


def test_partial_resets_inside_a_rollout():
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"))
    env = make_env(cfg, num_envs=16, seed=1)
    rollout = env.rollout(300, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    assert done.any(1).all()
    # After a done step the next step starts a fresh replication: step count 0, a fresh start.
    b, t = done[:, :-1].nonzero()[0].tolist()
    assert rollout["step_count"][b, t + 1].item() == 0
    assert rollout["selected_task"][b, t + 1].item() == -1
    assert (rollout["observation"][b, t + 1, -1] == -5).sum() == 0


def _tiny_cfg(**env):
    cfg = Config(task_count=1, layout=LayoutConfig(name="tiny", map=TINY))
    for key, value in env.items():
        setattr(cfg.env, key, value)
    return cfg


def test_truncation_after_max_steps():
    env = make_env(_tiny_cfg(), num_envs=1)
    td = env.reset(scenario(env.base_env, [3, 3], [[1, 3]]))
    for i in range(1, 251):
        td["action"] = torch.tensor([UP])  # bump forever
        out = env.step(td)
        td = out["next"]
        assert td["truncated"].item() == (i == 250) and td["done"].item() == (i == 250)
        assert not td["terminated"].item()
    assert td["step_count"].item() == 250
    assert td["episode_reward"].item() == pytest.approx(-250.0)


def test_frame_stack_is_oldest_first():
    env = make_env(_tiny_cfg(), num_envs=1)
    bare = WarehouseEnv(load_layout_tiny(), 1, batch_size=1)
    start = scenario(bare, [3, 3], [[1, 3]])
    td, ref = env.reset(start.clone()), bare.reset(start.clone())
    frames = [ref["observation"][0]]
    assert td["observation"].shape == (1, 4, 5, 6) and td["observation"].dtype == torch.int8
    assert all(torch.equal(td["observation"][0, i], frames[0]) for i in range(4))
    for action in (RIGHT, LEFT, LEFT):
        td, ref = step(env, td, action), step(bare, ref, action)
        frames.append(ref["observation"][0])
    assert torch.equal(td["observation"][0], torch.stack(frames))


def load_layout_tiny():
    return parse_layout(TINY, name="tiny")


def _rollout(seed: int):
    env = make_env(Config(task_count=3, layout=LayoutConfig(name="small")), num_envs=8, seed=seed)
    actions = torch.randint(0, 4, (200, 8), generator=torch.Generator().manual_seed(0))
    td = env.reset()
    trace = []
    for a in actions:
        td["action"] = a
        out, td = env.step_and_maybe_reset(td)
        trace.append(out["next"].select("observation", "reward", "done", "task_positions"))
    return torch.stack(trace)


def test_seeded_determinism():
    first, again, other = _rollout(5), _rollout(5), _rollout(6)
    assert (first == again).all()
    assert not torch.equal(first["task_positions"], other["task_positions"])


@pytest.mark.parametrize("name", available_layouts())
@pytest.mark.parametrize("batch", [1, 64])
def test_check_env_specs(name, batch):
    layout = load_layout(name)
    check_env_specs(WarehouseEnv(layout, 2, batch_size=batch, seed=0))
    check_env_specs(make_env(Config(task_count=2, layout=LayoutConfig(name=name)), num_envs=batch))


def test_bad_arguments():
    with pytest.raises(ValueError, match="task_count=33 needs more than 33 task candidates"):
        WarehouseEnv(load_layout("small"), 33)
    with pytest.raises(ValueError, match="batch_size=0 must be at least 1"):
        WarehouseEnv(load_layout("small"), 2, batch_size=0)
