"""wh_rl.warehouse.rollouts: whole replications, network work only for the replications still searching."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from wh_rl.config import Config, LayoutConfig
from wh_rl.learner.models import make_actor
from wh_rl.warehouse import rollouts
from wh_rl.warehouse.factory import make_env

CFG = Config(task_count=2, layout=LayoutConfig(name="small"))


def test_finished_replications_cost_no_forward_and_change_nothing():
    actor = always_down_actor()  # ends early where a task lies straight below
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
    assert detector.visits(frames).tolist() == [0, 0]
    moved = frames.clone()
    moved[1] = torch.tensor([[0, 0], [1, 0]])
    assert detector.visits(moved).tolist() == [1, 0]  # row 0 is back where it was, row 1 is new
    assert detector.visits(frames).tolist() == [2, 1]


def test_next_best_move_ranks_the_allowed_moves_and_cycles():
    rows = 5
    td = TensorDict({
        "action_value": torch.tensor([[1.0, 3.0, 2.0, 9.0]]).expand(rows, 4),
        "action_mask": torch.tensor([[True, True, True, False]]).expand(rows, 4),  # move 3 leaves the pathway
        "action": torch.full((rows,), 1),  # the masked greedy move
        "revisits": torch.tensor([0, 1, 2, 3, 4]),
    }, [rows])
    assert rollouts.next_best_move(td).tolist() == [1, 2, 0, 1, 2]  # best, second, third, then round again


def always_down_actor():
    """The Q-network actor with constant action values: down 1, the other moves 0."""
    actor = make_actor(CFG, make_env(CFG, num_envs=1))
    head = actor.module[0].module.head[-1]
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.tensor([0.0, 1.0, 0.0, 0.0]))
    return actor


def brute_force_fallback(actor, scenario, max_steps: int) -> tuple[int, int]:
    """One replication with the revisit fallback played move by move, visits counted in a
    dict of the observations' bytes and moves ranked by Python's sort: (task, steps)."""
    env = make_env(CFG, num_envs=1)
    td = env.reset(scenario.clone())
    visits: dict[bytes, int] = {}
    for step in range(1, max_steps + 1):
        key = td["observation"].numpy().tobytes()
        revisits = visits.get(key, 0)
        visits[key] = revisits + 1
        td = actor(td)
        move = int(td["action"])
        if revisits:
            values = td["action_value"][0].tolist()
            allowed = [a for a in range(4) if bool(td["action_mask"][0, a])]
            ranked = sorted(allowed, key=lambda a: -values[a])  # stable: ties keep the move order
            move = ranked[revisits % len(allowed)]
        td = env.step(td.set("action", torch.tensor([move])))
        if bool(td["next", "done"]):
            return int(td["next", "selected_task"]), step
        td = step_mdp(td)
    raise AssertionError("the env ends every replication by its step limit")


def test_revisit_fallback_matches_a_move_by_move_replay_and_leaves_loops():
    actor = always_down_actor()
    env = make_env(CFG, num_envs=16, seed=3)
    played = rollouts.play_replications(env, actor, skip_finished=True, revisit_fallback=True)
    scenarios = played.select("vehicle_position", "task_positions")
    limit = rollouts.step_limit(env)
    for i in range(16):
        assert brute_force_fallback(actor, scenarios[i:i + 1], limit) == (int(played["selected_task"][i]),
                                                                          int(played["steps"][i])), i
    greedy = rollouts.play_replications(make_env(CFG, num_envs=16, seed=3), actor, skip_finished=True, stop_loops=True)
    assert int((greedy["selected_task"] >= 0).sum()) < int((played["selected_task"] >= 0).sum())
    reached = greedy["selected_task"] >= 0  # a search that never revisits plays as greedy
    assert torch.equal(played["selected_task"][reached], greedy["selected_task"][reached])


def test_revisit_fallback_and_stop_loops_exclude_each_other():
    with pytest.raises(ValueError, match="stop_loops and revisit_fallback exclude each other"):
        rollouts.play_replications(make_env(CFG, num_envs=2), always_down_actor(), stop_loops=True,
                                   revisit_fallback=True)
