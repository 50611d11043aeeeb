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


def test_stop_loops_gives_the_full_play_outcome_in_fewer_steps():
    torch.manual_seed(0)
    actor = make_actor(CFG, make_env(CFG, num_envs=1))  # untrained greedy: most searches loop
    calls = []

    def counting(td):
        calls.append(td.shape[0])
        return actor(td)

    stopped = rollouts.play_replications(make_env(CFG, num_envs=64, seed=5), counting, skip_finished=True,
                                         stop_loops=True)
    full = rollouts.play_replications(make_env(CFG, num_envs=64, seed=5), actor, skip_finished=True)
    assert torch.equal(stopped["selected_task"], full["selected_task"])
    assert torch.equal(stopped["steps"], full["steps"])
    cut = torch.isnan(stopped["return"])
    assert 0 < int(cut.sum()) and bool((full["selected_task"][cut] == -1).all())  # only searches that reach nothing
    assert torch.equal(stopped["return"][~cut], full["return"][~cut])
    assert len(calls) < int(full["steps"].max())  # the loops ended before the step limit


def test_loop_detector_flags_exactly_the_repeated_rows():
    frames = torch.tensor([[[1, 0], [0, 0]], [[0, 1], [0, 0]]], dtype=torch.int8)  # two rows, 2x2 "stacks"
    detector = rollouts.LoopDetector(frames)
    assert detector.repeated(frames).tolist() == [False, False]
    moved = frames.clone()
    moved[1] = torch.tensor([[0, 0], [1, 0]])
    assert detector.repeated(moved).tolist() == [True, False]  # row 0 is back where it was, row 1 is new
    assert detector.repeated(frames).tolist() == [True, True]
