"""What feeds the update: the TorchRL ``Collector``, the replay buffer, hindsight relabelling, the curriculum and the training trace."""

from __future__ import annotations

import math
from contextlib import nullcontext
from functools import partial
from pathlib import Path

from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from wh_rl.config import Config
from wh_rl.learner.hindsight import HindsightRelabelling
from wh_rl.learner.loss import make_n_step
from wh_rl.learner.progress import Progress
from wh_rl.traces.writer import TraceWriter
from wh_rl.warehouse.factory import curriculum_share, make_env


def make_collector(cfg: Config, env, policy) -> Collector:
    """TorchRL's Collector over the batched env; ``collector.num_collectors`` > 0 runs
    that many worker processes, each with its own batched env."""
    common = dict(
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=-1,
        device=env.device,
        auto_register_policy_transforms=False,  # a feed-forward Q-network needs no InitTracker
    )
    if cfg.collector.num_collectors == 0:
        return Collector(env, policy, **common)
    factories = [partial(make_env, cfg, seed=cfg.seed + 1 + i) for i in range(cfg.collector.num_collectors)]
    return Collector(factories, policy, num_collectors=cfg.collector.num_collectors, **common)


def make_hindsight(cfg: Config, env) -> HindsightRelabelling | None:
    """``buffer.hindsight_goals`` relabelled copies of each failed training replication, through an
    n-step window of their own (None when 0: off)."""
    if not cfg.buffer.hindsight_goals:
        return None
    return HindsightRelabelling(env, cfg.buffer.hindsight_goals, cfg.env.max_steps, make_n_step(cfg))


def make_replay_buffer(cfg: Config, env) -> TensorDictReplayBuffer:
    """Uniform replay over ``buffer.size`` transitions (int8 observations, as collected)."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.size, device=env.device), batch_size=cfg.optim.batch_size
    )


def make_train_trace(cfg: Config, run_dir: Path, env, progress: Progress):
    """The writer of ``trace.every`` (a null context when 0), served live with ``trace.live``. Opened
    inside the trainer's ``StopRequest``, it holds a signal until the replication being written is
    whole and then hands it on, so Ctrl-C/SIGTERM still stop the loop between batches."""
    if not cfg.trace.every:
        return nullcontext()
    name = f"train_from_{progress.replications}.mcap" if progress.replications else "train.mcap"
    writer = TraceWriter(run_dir / "traces" / name, env, config=cfg,
                         live_port=cfg.trace.port if cfg.trace.live else None)
    writer.finished = progress.replications  # a resumed run goes on counting
    return writer


def set_curriculum(cfg: Config, env, frames: int) -> None:
    """Let the training env's resets draw from the share of its maps (smallest first) that
    ``env.curriculum_frames`` allows after ``frames`` action steps (``wh_rl.warehouse.env.curriculum_share``)."""
    if cfg.env.curriculum_frames:
        base = env.base_env
        base.sampled_layouts = max(1, math.ceil(curriculum_share(cfg, frames) * len(base.layouts)))


def finished_replications(data: TensorDict) -> TensorDict:
    """The replications that ended in a collected batch (flat ``[F]`` data)."""
    done = data["next", "done"].squeeze(-1)
    nxt = data["next"][done]
    return TensorDict(
        {
            "selected_task": nxt["selected_task"],
            "task_distances": nxt["task_distances"],
            "steps": nxt["step_count"].squeeze(-1),
        },
        batch_size=nxt.batch_size,
    )
