"""Hindsight relabelling of failed searches (``buffer.hindsight_goals``; issue 11, lead 3).

A training replication that reached no task before its step limit teaches only penalties. It is
stored again as if a task had stood on a cell it did reach: one of its tasks (a random slot) moves
to a task candidate the vehicle entered for the first time at some step, and the copy ends there
with the task's reward. On this grid the copy is exactly what the env would have produced from
the same start and moves with that task set, so no step is re-simulated: each stored frame
changes in two cells (the moved task's old cell becomes free; the new one shows the task until
the vehicle stands on it), and the last step's reward, done and terminated flags and selection
change (a goal reached on the step limit's last step is truncated as well, as ``StepCounter`` marks it).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from wh_rl.warehouse.oracle import distances_on

OBSERVATION_KEYS = ("observation", ("next", "observation"))
TASK_KEYS = ("task_positions", ("next", "task_positions"))
DISTANCE_KEYS = ("task_distances", ("next", "task_distances"))


def relabel(episode: TensorDict, goal_step: int, slot: int, start_distance: int, env) -> TensorDict:
    """The first ``goal_step + 1`` transitions of a failed replication ``episode`` ([T], flat), with
    task ``slot`` moved to the cell the vehicle first entered at step ``goal_step``, and
    ``start_distance`` (start to that cell, in cells) as its ``task_distances`` entry. ``env``:
    the ``WarehouseEnv`` that played it (its codes and task reward)."""
    codes = env.codes
    out = episode[: goal_step + 1].clone()
    old_row, old_col = episode["task_positions"][0, slot].tolist()
    goal = episode["next", "vehicle_position"][goal_step]
    row, col = goal.tolist()
    for key in OBSERVATION_KEYS:
        frames = out[key]  # [T, F, H, W]: the old cell was the task all along, the new one free until entered
        frames[..., old_row, old_col] = codes.free
        cell = frames[..., row, col]
        frames[..., row, col] = torch.where(cell == codes.vehicle, cell, torch.full_like(cell, codes.task))
    for key in TASK_KEYS:
        out[key][:, slot] = goal
    for key in DISTANCE_KEYS:
        out[key][:, slot] = start_distance
    out["next", "episode_reward"][-1] = out["episode_reward"][-1] + env.rewards.task  # as RewardSum adds it
    out["next", "reward"][-1] = env.rewards.task
    out["next", "done"][-1] = out["next", "terminated"][-1] = True  # truncated as it was: the step limit's
    out["next", "selected_task"][-1] = slot
    return out


def first_visits(episode: TensorDict, candidate: torch.Tensor) -> torch.Tensor:
    """The steps of ``episode`` ([T]) at which the vehicle entered a task candidate cell
    (``candidate`` [H, W]) it had not stood on before (the start counts as visited)."""
    cells = episode["next", "vehicle_position"]
    path = torch.cat((episode["vehicle_position"][:1], cells))  # the start, then where each step led
    seen_before = (path.unsqueeze(0) == path.unsqueeze(1)).all(-1).tril(-1).any(1)[1:]
    return (~seen_before & candidate[cells[:, 0], cells[:, 1]]).nonzero().squeeze(1)


class HindsightRelabelling:
    """Follows each sub-env's replication through the Collector's batches ``[B, T]``; when one
    ends with no task selected, returns ``goals`` relabelled copies (``relabel``; distinct goal
    cells drawn uniformly from its first visits of task candidates, each with a uniformly drawn
    task slot; torch's global generator, which checkpoints keep) as flat transitions, through
    their own n-step window (``transitions``: an ``NStepTransitions``, or None for one-step)."""

    def __init__(self, env, goals: int, max_steps: int, transitions=None):
        self.base = env.base_env
        self.goals, self.max_steps, self.transitions = goals, max_steps, transitions
        self.lanes: TensorDict | None = None  # [B, max_steps]: each sub-env's replication so far
        self.length = torch.zeros(self.base.batch_size[0], dtype=torch.long)

    def __call__(self, data: TensorDict) -> TensorDict | None:
        if self.lanes is None:
            self.lanes = data[:, :1].expand(data.shape[0], self.max_steps).clone()
        every = torch.arange(data.shape[0])
        copies = []
        for t in range(data.shape[1]):
            step = data[:, t]
            self.lanes[every, self.length] = step
            self.length += 1
            ended = step["next", "done"].squeeze(-1)
            failed = ended & (step["next", "selected_task"] < 0)
            for lane in failed.nonzero().squeeze(1).tolist():
                copies += self.relabelled(self.lanes[lane, : self.length[lane]])
            self.length[ended] = 0
        if not copies:
            return None
        relabelled = torch.cat(copies)
        if self.transitions is None:
            return relabelled
        return self.transitions(relabelled.unsqueeze(0))  # one lane of whole replications, done between them

    def relabelled(self, episode: TensorDict) -> list[TensorDict]:
        """Up to ``goals`` relabelled copies of one failed replication."""
        layout = self.base.layouts[int(episode["layout_index"][0])]
        steps = first_visits(episode, layout.task_candidate)
        if steps.numel() == 0:
            return []
        steps = steps[torch.randperm(steps.numel())[: self.goals]]
        slots = torch.randint(self.base.task_count, (steps.numel(),))
        goals = episode["next", "vehicle_position"][steps]
        start = episode["vehicle_position"][0].expand(steps.numel(), 2)
        distances = distances_on(layout.pathway, start, goals.unsqueeze(1)).squeeze(1)
        return [relabel(episode, int(s), int(k), int(d), self.base) for s, k, d in zip(steps, slots, distances)]
