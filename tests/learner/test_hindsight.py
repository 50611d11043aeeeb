"""Hindsight relabelling (buffer.hindsight_goals) against a brute-force re-render: every relabelled
copy of a failed replication equals what the env plays from the same start and moves with the
relabelled task set, key by key."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy

from wh_rl.config import Config, EnvConfig, LayoutConfig
from wh_rl.learner.hindsight import HindsightRelabelling, first_visits
from wh_rl.learner.loss import NStepTransitions
from wh_rl.warehouse.factory import make_env

ENVS, MAX_STEPS = 4, 14
ENV_KEYS = ["observation", "action_mask", "exploration_mask", "vehicle_position", "task_positions", "selected_task",
            "task_distances", "layout_index", "step_count", "episode_reward", "action"]
NEXT_KEYS = [*ENV_KEYS[:-1], "reward", "done", "terminated", "truncated"]


def small_config() -> Config:
    return Config(task_count=2, layout=LayoutConfig(name="small"), env=EnvConfig(num_envs=ENVS, max_steps=MAX_STEPS))


def collect(cfg: Config, batches: int, steps_per_batch: int):
    """Random-move batches [B, T] from the training env, as the Collector gives them."""
    env = make_env(cfg, seed=3)
    torch.manual_seed(0)
    collector = Collector(env, RandomPolicy(env.full_action_spec), frames_per_batch=ENVS * steps_per_batch,
                          total_frames=ENVS * steps_per_batch * batches, auto_register_policy_transforms=False)
    data = [d.clone() for d in collector]
    collector.shutdown()
    return env, data


def replay(cfg: Config, copy: TensorDict) -> TensorDict:
    """The copy's start, relabelled tasks and moves played again by a fresh env."""
    env = make_env(cfg, num_envs=1, seed=0)
    start = env.reset(TensorDict({"vehicle_position": copy["vehicle_position"][:1],
                                  "task_positions": copy["task_positions"][:1]}, batch_size=[1]))
    actions = iter(copy["action"])

    def scripted(td):
        td["action"] = next(actions).reshape(1)
        return td

    return env.rollout(copy.shape[0], scripted, auto_reset=False, tensordict=start, break_when_any_done=False)[0]


@pytest.mark.parametrize("steps_per_batch", [1, 3])
def test_relabelled_copies_equal_a_re_render_of_their_scenario(steps_per_batch):
    cfg = small_config()
    env, batches = collect(cfg, 150 // steps_per_batch, steps_per_batch)
    torch.manual_seed(1)
    hindsight = HindsightRelabelling(env, goals=2, max_steps=MAX_STEPS)
    copies = [out for out in map(hindsight, batches) if out is not None]
    raw = torch.cat(batches, 1)
    failures = int((raw["next", "done"].squeeze(-1) & (raw["next", "selected_task"] < 0)).sum())
    assert failures > 10
    relabelled = torch.cat(copies)
    ends = relabelled["next", "done"].squeeze(-1).nonzero().squeeze(1)
    starts = torch.cat((torch.zeros(1, dtype=torch.long), ends[:-1] + 1))
    assert ends[-1] == relabelled.shape[0] - 1 and ends.numel() > failures  # up to 2 copies of each
    for first, last in zip(starts.tolist(), ends.tolist()):
        copy = relabelled[first:last + 1]
        played = replay(cfg, copy)
        assert played.shape == copy.shape
        for key in ENV_KEYS:
            assert torch.equal(copy[key], played[key]), key
        for key in NEXT_KEYS:
            assert torch.equal(copy["next", key], played["next", key]), ("next", key)
        assert bool(played["next", "terminated"][-1]) and int(played["next", "selected_task"][-1]) >= 0
        assert float(copy["next", "reward"][-1]) == 1.0


def test_goals_are_first_visits_of_task_candidates():
    """Scripted path on the small map from (1, 1): right, right, left (back), down (a rack: bump),
    right. Task candidates are the pathway cells beside a rack."""
    cfg = small_config()
    env = make_env(cfg, num_envs=1, seed=0)
    start = env.reset(TensorDict({"vehicle_position": torch.tensor([[1, 1]]),
                                  "task_positions": torch.tensor([[[8, 2], [8, 7]]])}, batch_size=[1]))
    moves = iter([3, 3, 2, 1, 3])
    played = env.rollout(5, lambda td: td.set("action", torch.tensor([next(moves)])), auto_reset=False,
                         tensordict=start)[0]
    assert played["next", "vehicle_position"].tolist() == [[1, 2], [1, 3], [1, 2], [1, 2], [1, 3]]
    candidate = env.base_env.layout.task_candidate
    assert (candidate[1, 2].item(), candidate[1, 3].item()) == (True, True)
    assert first_visits(played, candidate).tolist() == [0, 1]


def test_n_step_windows_of_the_copies_end_at_their_goal():
    """Through their own n-step window the copies are the n-step transitions of their re-render."""
    cfg, n, gamma = small_config(), 3, 0.9
    env, batches = collect(cfg, 60, 1)
    plain = HindsightRelabelling(env, goals=1, max_steps=MAX_STEPS)
    windowed = HindsightRelabelling(env, goals=1, max_steps=MAX_STEPS, transitions=NStepTransitions(n, gamma))
    torch.manual_seed(1)  # the same goal draws for both
    one_step = torch.cat([out for out in map(plain, batches) if out is not None])
    torch.manual_seed(1)
    got = torch.cat([out for out in map(windowed, batches) if out is not None])
    expected = NStepTransitions(n, gamma)(one_step.unsqueeze(0))
    assert got.shape[0] == expected.shape[0] == one_step.shape[0] - n  # the window lags n steps behind
    for key in ("observation", ("next", "observation"), ("next", "reward"), ("next", "terminated"), "steps_to_next_obs"):
        assert torch.equal(got[key], expected[key]), key
    assert int(got["next", "terminated"].sum()) > 20  # windows that end on a relabelled goal


@pytest.mark.parametrize("n_steps", [1, 3])
def test_training_stores_the_copies_beside_the_collected_transitions(monkeypatch, tmp_path, n_steps):
    """``buffer.hindsight_goals``: the replay buffer holds every collected transition and, on top,
    every relabelled one the training loop was handed (none when 0)."""
    from wh_rl import train as training
    from wh_rl.config import compose_config

    buffers, relabelled = [], []
    make_buffer, make_hindsight = training.make_replay_buffer, training.make_hindsight
    monkeypatch.setattr(training, "make_replay_buffer", lambda cfg, env: buffers.append(make_buffer(cfg, env)) or buffers[-1])

    def spying(cfg, env):
        hindsight = make_hindsight(cfg, env)
        if hindsight is None:
            return None

        def call(data):
            out = hindsight(data)
            relabelled.append(0 if out is None else out.shape[0])
            return out
        return call

    monkeypatch.setattr(training, "make_hindsight", spying)
    stored = {}
    for goals in (0, 2):  # warm-up past the budget: no updates, a fast run
        cfg = compose_config(["experiment=smoke", "train.progress=false", "train.max_frames=1600", "eval.at_end=false",
                              "logger.backend=none", "env.max_steps=12", "buffer.warmup_frames=100000",
                              f"loss.n_steps={n_steps}", f"buffer.hindsight_goals={goals}"])
        training.train(cfg, tmp_path / str(goals))
        stored[goals] = len(buffers[-1])
    assert stored[0] == 1600 - (n_steps * 32 if n_steps > 1 else 0)  # the n-step window lags n batches of 32
    assert sum(relabelled) > 300 and stored[2] == stored[0] + sum(relabelled)
