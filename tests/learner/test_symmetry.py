"""The 8 symmetries as replay augmentation: a state and its exact Q-values map consistently."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from wh_rl.config import GeneratorConfig, compose_config
from wh_rl.learner.symmetry import COUNT, action_permutation, augment, transform_batch, transform_grid
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import parse_layout


def turned_layout(layout, g):
    chars = torch.tensor([[ord(ch) for ch in row] for row in layout.rows])
    rows = ["".join(chr(int(v)) for v in row) for row in transform_grid(chars, g)]
    return parse_layout("\n".join(rows), name=f"{layout.name}-g{g}")


def turned_positions(positions, g, height, width):
    """(row, col) positions under symmetry g, by moving markers on a grid of the map's size."""
    out = []
    for r, c in positions.reshape(-1, 2).tolist():
        grid = torch.zeros(height, width)
        grid[r, c] = 1
        out.append(transform_grid(grid, g).nonzero()[0].tolist())
    return torch.tensor(out).reshape(positions.shape)


def test_the_permutations_are_those_of_quarter_turns_and_mirrors():
    assert action_permutation(0).tolist() == [0, 1, 2, 3]
    assert action_permutation(1).tolist() == [2, 3, 1, 0]  # a counter-clockwise turn: up -> left, left -> down
    assert action_permutation(2).tolist() == [1, 0, 3, 2]
    assert action_permutation(4).tolist() == [0, 1, 3, 2]  # mirror left-right
    assert sorted(tuple(action_permutation(g).tolist()) for g in range(COUNT)) == sorted(
        {tuple(action_permutation(g).tolist()) for g in range(COUNT)})  # eight distinct permutations


@pytest.mark.parametrize("g", range(COUNT))
def test_a_turned_state_has_the_turned_observation_and_exact_q_values(g):
    layout = generate_layout(GeneratorConfig(seed=21, height=[14, 14], width=[19, 19]))
    cfg = compose_config(["task_count=3", "model=planner"])
    env = make_env(cfg, num_envs=4, seed=5, layout=layout)
    td = env.reset()
    turned = turned_layout(layout, g)
    other = make_env(cfg, num_envs=4, seed=5, layout=turned)
    start = TensorDict({
        "vehicle_position": turned_positions(td["vehicle_position"], g, layout.height, layout.width),
        "task_positions": turned_positions(td["task_positions"], g, layout.height, layout.width),
    }, batch_size=[4])
    td2 = other.reset(start)
    assert torch.equal(td2["task_distances"], td["task_distances"])
    assert torch.equal(td2["observation"], transform_grid(td["observation"], g))
    q, q2 = env.base_env.optimal_action_values(0.95), other.base_env.optimal_action_values(0.95)
    perm = action_permutation(g)
    assert torch.allclose(q2[:, perm], q)
    batch = TensorDict({"observation": td["observation"], "action_mask": td["action_mask"],
                        "action": torch.tensor([0, 1, 2, 3]), "next": {"observation": td["observation"]}}, batch_size=[4])
    moved = transform_batch(batch, g)
    assert torch.equal(moved["observation"], td2["observation"])
    assert torch.equal(moved["action_mask"], td2["action_mask"])
    assert torch.equal(q2.gather(1, moved["action"].unsqueeze(1)), q.gather(1, batch["action"].unsqueeze(1)))
    assert torch.equal(moved["next", "observation"], td2["observation"])


def test_augment_draws_one_symmetry_per_batch_from_its_generator():
    obs = torch.arange(2 * 4 * 3 * 5, dtype=torch.int8).reshape(2, 4, 3, 5)
    batch = TensorDict({"observation": obs, "action": torch.tensor([0, 3])}, batch_size=[2])
    drawn = augment(batch, torch.Generator().manual_seed(3))
    g = int(torch.randint(COUNT, (1,), generator=torch.Generator().manual_seed(3)))
    assert torch.equal(drawn["observation"], transform_grid(obs, g))
    assert torch.equal(drawn["action"], action_permutation(g)[torch.tensor([0, 3])])
    assert torch.equal(batch["observation"], obs)  # the sampled batch itself is left as it was
