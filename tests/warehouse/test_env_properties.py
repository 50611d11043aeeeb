"""Property tests (hypothesis) over random maps and random actions."""

from __future__ import annotations

import torch
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from wh_rl.config import RewardsConfig
from wh_rl.warehouse.env import MOVES, WarehouseEnv
from wh_rl.warehouse.layout import LayoutError, parse_layout

# Distinct reward values, so that each reward names exactly one event.
REWARDS = RewardsConfig(task=1.0, obstacle=-1.0, revisit=-0.05, step=-0.01)


@st.composite
def maps(draw):
    height = draw(st.integers(3, 9))
    width = draw(st.integers(3, 9))
    cells = draw(st.lists(st.sampled_from("..S#"), min_size=height * width, max_size=height * width))
    rows = ["".join(cells[r * width : (r + 1) * width]) for r in range(height)]
    try:
        layout = parse_layout("\n".join(rows), name="random")
    except LayoutError:
        assume(False)
    assume(layout.num_task_candidates >= 2)
    return layout


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(layout=maps(), seed=st.integers(0, 2**16), actions=st.lists(st.integers(0, 3), min_size=1, max_size=40))
def test_invariants_over_random_maps_and_actions(layout, seed, actions):
    batch = 4
    env = WarehouseEnv(layout, 1, batch_size=batch, rewards=REWARDS, seed=seed)
    td = env.reset()
    generator = torch.Generator().manual_seed(seed)
    visited = env._visited.clone()
    for first in actions:
        action = torch.randint(0, 4, (batch,), generator=generator)
        action[0] = first
        position = td["vehicle_position"]
        tasks = td["task_positions"]
        td["action"] = action
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        new = nxt["vehicle_position"]
        # The vehicle never stands on an obstacle or off the grid.
        assert layout.pathway[new[:, 0], new[:, 1]].all()
        # Exactly one reward event, and the one the move implies.
        target = position + torch.tensor(MOVES)[action]
        inside = ((target >= 0) & (target < torch.tensor([layout.height, layout.width]))).all(1)
        clamped = torch.stack((target[:, 0].clamp(0, layout.height - 1), target[:, 1].clamp(0, layout.width - 1)), 1)
        blocked = ~inside | ~layout.pathway[clamped[:, 0], clamped[:, 1]]
        on_task = (tasks == clamped.unsqueeze(1)).all(-1).any(1) & ~blocked
        revisit = visited[torch.arange(batch), clamped[:, 0] * layout.width + clamped[:, 1]] & ~blocked
        expected = torch.where(
            on_task,
            REWARDS.task,
            torch.where(blocked, REWARDS.obstacle, torch.where(revisit, REWARDS.revisit, REWARDS.step)),
        )
        assert torch.equal(nxt["reward"].squeeze(1), expected)
        assert torch.equal(new, torch.where(blocked.unsqueeze(1), position, target))
        assert torch.equal(nxt["terminated"].squeeze(1), on_task)
        # Visited cells only grow within a replication; a reset starts from the start cell alone.
        now = env._visited
        done = nxt["done"].squeeze(1)
        assert (now[~done] >= visited[~done]).all()
        assert (now[done].sum(1) == 1).all()
        cells = new[:, 0] * layout.width + new[:, 1]
        under_vehicle = torch.nn.functional.one_hot(cells, layout.height * layout.width).bool()
        shown_visited = nxt["observation"].flatten(1) == -5
        assert torch.equal(shown_visited[~done], (now & ~under_vehicle)[~done])
        visited = now.clone()
