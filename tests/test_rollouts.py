"""wh_rl.rollouts: whole replications, network work only for the replications still searching."""

from __future__ import annotations

import torch

from wh_rl import rollouts
from wh_rl.config import Config, LayoutConfig
from wh_rl.env import make_env
from wh_rl.models import make_actor

CFG = Config(task_count=2, layout=LayoutConfig(name="small"))


def test_finished_replications_cost_no_forward_and_change_nothing():
    actor = make_actor(CFG, make_env(CFG, num_envs=1))
    head = actor.module[0].module.head[-1]  # always "down": ends early where a task lies straight below
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.tensor([0.0, 1.0, 0.0, 0.0]))
    seen = []

    def counting(td):
        seen.append(td.shape[0])
        return actor(td)

    played = rollouts.play_replications(make_env(CFG, num_envs=16, seed=3), counting, skip_finished=True)
    assert seen[0] == 16 and seen == sorted(seen, reverse=True) and seen[-1] < 16  # shrinks as searches end
    assert len(seen) == int(played["steps"].max())
    reference = rollouts.play_replications(make_env(CFG, num_envs=16, seed=3), actor)  # every row, every step
    for key in ("selected_task", "steps", "return", "vehicle_position", "task_positions"):
        assert torch.equal(played[key], reference[key]), key
