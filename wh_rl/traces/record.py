"""Play replications with a policy and record every step of them into a trace."""

from __future__ import annotations

import os

import torch
from tensordict import TensorDict, TensorDictBase

from wh_rl.traces.writer import BATCH_KEYS, TraceWriter
from wh_rl.warehouse.rollouts import SUMMARY_KEYS, play_steps


def _summary(steps: TensorDict, lengths: torch.Tensor) -> TensorDict:
    """``play_replications``' summary of each replication from its steps."""
    last = steps[torch.arange(lengths.numel()), lengths - 1]
    summary = steps[:, 0].select(*SUMMARY_KEYS)
    summary.update({"selected_task": last["next", "selected_task"], "steps": lengths,
                    "return": last["next", "episode_reward"].squeeze(-1)})
    return summary


def record_replications(
    env,
    policy,
    path: str | os.PathLike,
    *,
    replications: int,
    config=None,
    scenarios: TensorDictBase | None = None,
    epsilon: float | None = None,
    live_port: int | None = None,
) -> TensorDict:
    """Play ``replications`` replications, ``env.batch_size`` at a time, and record them all.

    ``env`` is a ``make_env`` env; ``policy`` a TorchRL module writing ``action`` (and,
    for the DQN actor, ``action_value``); ``scenarios`` (optional) ``vehicle_position``
    ``[N, 2]`` and ``task_positions`` ``[N, K, 2]`` to start from; ``epsilon`` the
    exploration rate to record with each step; ``config`` the run's config for the
    metadata; ``live_port`` serves the trace live as it is recorded. Returns the same summary as ``wh_rl.warehouse.rollouts.play_blocks``. An interrupted
    run keeps the replications of the blocks already played.
    """
    batch = env.batch_size[0]
    if replications < 1 or replications % batch:
        raise ValueError(f"replications={replications} is not a positive multiple of the env batch size {batch}")
    if scenarios is not None and scenarios.batch_size[:1] != torch.Size([replications]):
        raise ValueError(f"scenarios must hold {replications} replications, got batch size {tuple(scenarios.batch_size)}")
    summaries = []
    with TraceWriter(path, env, config=config, live_port=live_port) as trace:
        for first in range(0, replications, batch):
            block = None if scenarios is None else scenarios[first:first + batch]
            steps, lengths = play_steps(env, policy, block, BATCH_KEYS)
            trace.add_batch(steps, epsilon=epsilon)
            summaries.append(_summary(steps, lengths))
    return torch.cat(summaries)
