"""n-step transitions (loss.n_steps, wh_rl.learner.loss.NStepTransitions) against a brute-force computation on collected steps."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy

from wh_rl.config import Config, EnvConfig, LayoutConfig
from wh_rl.learner.loss import NStepTransitions
from wh_rl.warehouse.factory import make_env


@pytest.mark.parametrize("steps_per_batch", [1, 4])
def test_n_step_rewards_next_states_and_terminals(steps_per_batch):
    n, gamma, envs = 3, 0.9, 4
    cfg = Config(task_count=4, layout=LayoutConfig(name="small"), env=EnvConfig(num_envs=envs, max_steps=12))
    env = make_env(cfg, seed=5)
    torch.manual_seed(0)
    collector = Collector(env, RandomPolicy(env.full_action_spec), frames_per_batch=envs * steps_per_batch,
                          total_frames=envs * 240, auto_register_policy_transforms=False)
    n_step = NStepTransitions(n, gamma)
    batches, outputs = [], []
    for data in collector:
        batches.append(data.clone())
        out = n_step(data)
        if out is not None:
            outputs.append(out.reshape(envs, -1))
    collector.shutdown()
    raw = torch.cat(batches, dim=1)  # [B, T] one-step transitions
    got = torch.cat(outputs, dim=1)  # [B, T - n]: the transform lags n steps
    assert got.shape == (envs, raw.shape[1] - n)
    reward, done = raw["next", "reward"].squeeze(-1), raw["next", "done"].squeeze(-1)
    terminated = raw["next", "terminated"].squeeze(-1)
    checked = {"terminal": 0, "cut": 0, "full": 0}
    for b in range(envs):
        for t in range(got.shape[1]):
            k = next((i + 1 for i in range(n) if done[b, t + i]), n)  # window cut at the episode end
            expected = sum(gamma ** i * float(reward[b, t + i]) for i in range(k))
            assert float(got[b, t]["next", "reward"]) == pytest.approx(expected, abs=1e-5)
            assert int(got[b, t]["steps_to_next_obs"]) == k
            assert torch.equal(got[b, t]["next", "observation"], raw[b, t + k - 1]["next", "observation"])
            assert torch.equal(got[b, t]["observation"], raw[b, t]["observation"])
            assert bool(got[b, t]["next", "terminated"]) == bool(terminated[b, t + k - 1])
            checked["terminal" if terminated[b, t + k - 1] else "cut" if k < n else "full"] += 1
    assert checked["terminal"] > 5 and checked["cut"] > 5 and checked["full"] > 100  # truncations cut too
