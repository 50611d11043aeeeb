"""Decision support (the paper's Figure 2): which open task should the vehicle take?

A trained policy searches greedily toward a task in a virtual copy of the warehouse;
the task it reaches first is the one it selects, and the cells it walked are its
path::

    from wh_rl.decision.selector import TaskSelector

    selector = TaskSelector.from_checkpoint("models/paper-4tasks.pt")
    choice = selector([[1, 1], [12, 3]], [[[4, 1], [9, 20], [21, 4], [1, 13]],
                                          [[3, 7], [18, 9], [12, 24], [24, 1]]])
    choice["selected_task"]   # [B] task index, -1 when the search hit no task
    choice["path"]            # [B, L, 2] (row, col) from the start, padded with -1
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch
from tensordict import TensorDict

from wh_rl.config import Config, ConfigError, config_from_saved
from wh_rl.learner.checkpoint import CheckpointError, load_checkpoint, policy_state, save_checkpoint
from wh_rl.learner.models import make_actor
from wh_rl.traces.record import play_steps
from wh_rl.warehouse.env import input_frame, make_env
from wh_rl.warehouse.layout import Layout


def load_actor(checkpoint: dict, cfg: Config, env, weights: str | None = None):
    """The trained policy as a greedy ``QValueActor`` (``wh_rl.learner.checkpoint.policy_state``: a model
    file's network, a training checkpoint's weight average or online network; no loss module is built).
    ``weights`` (``average``, ``online``) picks one of a checkpoint's two; a ``ConfigError`` names what the
    checkpoint lacks, a ``CheckpointError`` (one line) a network that does not fit the map or model."""
    if weights is not None and "actor" in checkpoint:
        raise ConfigError(f"weights={weights}: a model file keeps only the policy it plays; give a training "
                          "run's checkpoint.pt")
    if weights == "average" and "weight_average" not in checkpoint:
        raise ConfigError("weights=average: the checkpoint keeps no weight average (it trained with "
                          "optim.ema_decay=0)")
    actor = make_actor(cfg, env)
    try:
        actor.load_state_dict(policy_state(checkpoint, weights))
    except RuntimeError as err:  # a size mismatch: another map size or network
        first = next((line.strip() for line in str(err).splitlines() if "size mismatch" in line),
                     str(err).splitlines()[0])
        layout = env.base_env.layouts[0]
        raise CheckpointError(f"the checkpoint's network does not fit layout {cfg.layout.name!r} "
                              f"({layout.height}x{layout.width}): {first}") from None
    return actor


def greedy_on_own_map(path: str | Path, num_envs: int, seed: int, precision: str | None = None):
    """``(cfg, env, actor)`` for playing the model or checkpoint at ``path`` on fresh scenarios
    of its own map: its config, ``num_envs`` ``make_env`` envs seeded ``seed`` and its greedy
    actor, on the CPU; ``precision`` (``fp32``, ``bf16``) plays it in another than it trained in."""
    checkpoint = load_checkpoint(path)
    cfg = config_from_saved(checkpoint["config"], source=str(path))
    cfg.device = "cpu"
    cfg = with_fixed_task_count(cfg)
    if precision is not None:
        cfg.model = replace(cfg.model, precision=precision)
    env = make_env(cfg, num_envs=num_envs, seed=seed)
    return cfg, env, load_actor(checkpoint, cfg, env)


def with_fixed_task_count(cfg: Config) -> Config:
    """``cfg`` whose replications all have ``task_count`` tasks, as Table 1 counts them and as a decision
    is handed them, whatever ``env.min_task_count`` it trained with."""
    return replace(cfg, env=replace(cfg.env, min_task_count=None))


def on_other_maps(cfg: Config) -> Config:
    """``cfg`` for playing its policy on a map it was not trained on (``make_env(...,
    layout=...)``): the paper's CNN sees the map padded with walls to its input frame
    (a larger map is a ``LayoutError``), the fully convolutional networks see it as it is; no curriculum."""
    frame = list(input_frame(cfg)) if cfg.model.name == "paper_cnn" else None
    return replace(cfg, env=replace(cfg.env, frame=frame, layout_sampling="fixed", curriculum_frames=0))


def export_model(checkpoint: str | Path, out: str | Path) -> Path:
    """Write the greedy policy of a training checkpoint as a small model file (config,
    online network, training counters and last evaluation; no optimizer or target
    network), readable wherever a checkpoint is (``wh_rl.evaluate``, ``TaskSelector``)."""
    saved = load_checkpoint(checkpoint)
    cfg = config_from_saved(saved["config"], source=str(checkpoint))
    cfg.device = "cpu"
    actor = load_actor(saved, cfg, make_env(cfg, num_envs=1))
    return save_model(out, saved["config"], actor, **{key: saved[key] for key in ("progress", "last_eval") if key in saved})


def save_model(out: str | Path, config: dict, actor, **extra) -> Path:
    """Write the model file format ``load_actor`` reads: ``config`` (a saved ``Config`` dict), the
    greedy ``actor``'s state and ``extra`` entries (``progress``, ``last_eval``), atomically."""
    return save_checkpoint(Path(out), {**extra, "config": config, "actor": actor.state_dict(), "finished": True,
                                       "model_only": True})


class TaskSelector:
    """A trained checkpoint as a batched task-selection call.

    ``layout`` (optional) replaces the checkpoint's map by another ``Layout``: any map
    for ``model=fcn``, one that fits the paper CNN's input frame for ``paper_cnn``
    (``on_other_maps``). One env is built per batch size and task count and kept, so
    repeated calls pay only for the search.
    """

    def __init__(self, checkpoint: dict, *, layout: Layout | None = None, device: str = "cpu", source: str = "checkpoint"):
        cfg = config_from_saved(checkpoint["config"], source=source)
        cfg.device = device
        cfg = with_fixed_task_count(cfg)  # a decision has as many tasks as it is given
        self.cfg = cfg if layout is None else on_other_maps(cfg)
        self.layout = layout
        self._checkpoint = checkpoint
        self._envs: dict[tuple[int, int], object] = {}
        self.actor = None

    @classmethod
    def from_checkpoint(cls, path: str | Path, **kwargs) -> TaskSelector:
        return cls(load_checkpoint(path), source=str(path), **kwargs)

    def env(self, batch: int, task_count: int):
        """The virtual warehouse for ``batch`` decisions among ``task_count`` tasks."""
        key = (batch, task_count)
        if key not in self._envs:
            self._envs[key] = make_env(replace(self.cfg, task_count=task_count), num_envs=batch, seed=0,
                                       layout=self.layout)
            if self.actor is None:
                self.actor = load_actor(self._checkpoint, self.cfg, self._envs[key])
        return self._envs[key]

    @torch.no_grad()
    def __call__(self, vehicle_position, task_positions) -> TensorDict:
        """Select a task for each vehicle: ``vehicle_position`` ``[B, 2]`` (or ``[2]``),
        ``task_positions`` ``[B, K, 2]`` (or ``[K, 2]``), (row, col) pathway cells.

        Returns a TensorDict (batch ``[B]``, or none for unbatched input) with
        ``selected_task`` (-1 when no task was reached within ``env.max_steps``),
        ``steps``, ``path`` ``[B, L, 2]`` (the start, then one cell per step, padded
        with -1 after the search ends) and ``task_distances`` (the exact path length
        to each task, for comparison). Invalid positions raise ``ValueError``.
        """
        vehicle = torch.as_tensor(vehicle_position, dtype=torch.long)
        tasks = torch.as_tensor(task_positions, dtype=torch.long)
        unbatched = vehicle.ndim == 1
        if unbatched:
            vehicle, tasks = vehicle.unsqueeze(0), tasks.unsqueeze(0)
        if vehicle.ndim != 2 or vehicle.shape[-1] != 2 or tasks.ndim != 3 or tasks.shape[-1] != 2 \
                or tasks.shape[0] != vehicle.shape[0]:
            raise ValueError(f"vehicle_position must be [B, 2] and task_positions [B, K, 2], got "
                             f"{tuple(vehicle.shape)} and {tuple(tasks.shape)}")
        batch, task_count = tasks.shape[:2]
        env = self.env(batch, task_count)
        scenarios = TensorDict({"vehicle_position": vehicle, "task_positions": tasks}, batch_size=[batch],
                               device=env.device)
        steps, lengths = play_steps(env, self.actor, scenarios)
        last = steps[torch.arange(batch), lengths - 1]
        walked = torch.cat([steps["vehicle_position"][:, :1], steps["next", "vehicle_position"]], dim=1)
        beyond = torch.arange(walked.shape[1]).unsqueeze(0) > lengths.unsqueeze(1)
        choice = TensorDict({
            "selected_task": last["next", "selected_task"],
            "steps": lengths,
            "path": walked.masked_fill(beyond.unsqueeze(-1), -1),
            "task_distances": steps["task_distances"][:, 0],
        }, batch_size=[batch])
        return choice[0] if unbatched else choice


def select_task(checkpoint: str | Path, vehicle_position, task_positions, **kwargs) -> TensorDict:
    """One-off ``TaskSelector.from_checkpoint(checkpoint, **kwargs)(vehicle_position, task_positions)``."""
    return TaskSelector.from_checkpoint(checkpoint, **kwargs)(vehicle_position, task_positions)
