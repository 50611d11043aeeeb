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

from wh_rl.config import config_from_saved
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.planner import ValuePropagationQ
from wh_rl.learner.policy import load_actor, on_other_maps, with_fixed_task_count
from wh_rl.learner.walk import search, walking_network
from wh_rl.traces.writer import BATCH_KEYS
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.oracle import shortest_distances
from wh_rl.warehouse.rollouts import play_steps
from wh_rl.warehouse.scenario import scenario_cells


class TaskSelector:
    """A trained checkpoint as a batched task-selection call.

    ``layout`` (optional) replaces the checkpoint's map by another ``Layout``: any map
    for ``model=fcn`` and ``planner``, one that fits the paper CNN's input frame for ``paper_cnn``
    (``on_other_maps``). One env is built per batch size and task count and kept, so
    repeated calls pay only for the search. A ``planner`` on one map walks its move map
    instead of stepping the env (``wh_rl.learner.walk``: the same tasks, steps and paths to a
    task; a search caught in a loop ends where the loop shows, its path there); ``fused=False``
    steps the env as every other network does.
    """

    def __init__(self, checkpoint: dict, *, layout: Layout | None = None, device: str = "cpu", source: str = "checkpoint",
                 fused: bool = True):
        cfg = config_from_saved(checkpoint["config"], source=source)
        cfg.device = device
        cfg = with_fixed_task_count(cfg)  # a decision has as many tasks as it is given
        self.cfg = cfg if layout is None else on_other_maps(cfg)
        self.layout = layout
        self._checkpoint = checkpoint
        self._envs: dict[tuple[int, int], object] = {}
        self.actor = None
        self.fused = fused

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
    def __call__(self, vehicle_position, task_positions, *, distances: bool = True) -> TensorDict:
        """Select a task for each vehicle: ``vehicle_position`` ``[B, 2]`` (or ``[2]``),
        ``task_positions`` ``[B, K, 2]`` (or ``[K, 2]``), (row, col) pathway cells.

        Returns a TensorDict (batch ``[B]``, or none for unbatched input) with
        ``selected_task`` (-1 when no task was reached within ``env.max_steps``),
        ``steps``, ``path`` ``[B, L, 2]`` (the start, then one cell per step, padded
        with -1 after the search ends) and ``task_distances`` (the exact path length
        to each task, for comparison; ``distances=False`` leaves them out of a walk, which
        needs no shortest path). Invalid positions raise ``ValueError``.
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
        network = self.walking_network(env)
        if network is not None:
            choice = self._walk(network, env.base_env.layouts[0], vehicle, tasks, distances)
            return choice[0] if unbatched else choice
        scenarios = TensorDict({"vehicle_position": vehicle, "task_positions": tasks}, batch_size=[batch],
                               device=env.device)
        steps, lengths = play_steps(env, self.actor, scenarios, BATCH_KEYS)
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


    def walking_network(self, env) -> ValuePropagationQ | None:
        """The planner network that ``wh_rl.learner.walk`` searches with, where this selector walks (``fused``, a
        planner, one map); else None."""
        return walking_network(self.actor, env) if self.fused else None

    def _walk(self, network: ValuePropagationQ, layout: Layout, vehicle: torch.Tensor, tasks: torch.Tensor,
              distances: bool) -> TensorDict:
        """``__call__``'s answer by a walk on the move map (checked as the env checks a scenario)."""
        batch = vehicle.shape[0]
        scenario_cells(layout.pathway.flatten().expand(batch, -1), layout.task_candidate.flatten().expand(batch, -1),
                       layout.width, vehicle, tasks, torch.arange(batch))
        selected, steps, path = search(network, layout, vehicle, tasks, self.cfg.env.max_steps,
                                       self.cfg.policy.mask_obstacles)
        length = int((path[..., 0] >= 0).sum(1).max())
        choice = TensorDict({"selected_task": selected, "steps": steps, "path": path[:, :length]}, batch_size=[batch])
        if distances:
            choice["task_distances"] = shortest_distances(layout, vehicle, tasks)
        return choice


def select_task(checkpoint: str | Path, vehicle_position, task_positions, **kwargs) -> TensorDict:
    """One-off ``TaskSelector.from_checkpoint(checkpoint, **kwargs)(vehicle_position, task_positions)``."""
    return TaskSelector.from_checkpoint(checkpoint, **kwargs)(vehicle_position, task_positions)
