"""A TorchRL environment over the SimPy shift itself, for training the learned dispatcher.

A step is one free vehicle's choice (the one free longest) among up to ``max_tasks``
open tasks: half the nearest by exact path and half the most urgent, so that far urgent
work is on offer. Observation ``pairs`` ``[K, F]`` (``wh_rl.fleet.learned.FEATURES``)
and ``action_mask`` ``[K]``; action one-hot ``[K]``. Choices with one open task, and
every event in between, run inside the step. The reward is minus the cost of the tasks
delivered during the step (those delivered before the first choice count in the first
step), so an episode's return is minus the shift's total (a shift ends when every task is
delivered). A task costs ``(wait_s**2 / wait_scale_s + lateness_weight * class weight *
lateness_s) / cost_scale_s``: quadratic in its wait, so that one long wait (what the p95
measures) weighs more than many short ones, and its weighted lateness on top (a linear
cost of waiting would reward serving the nearest first and starving the far tasks).
Nothing here is a copy of the shift: it is ``wh_rl.fleet.shift.start_shift`` stepped by SimPy
until the dispatcher asks the agent (its rule answers None, keeping the vehicle free,
and the answer is given when the dispatcher asks again at the same moment).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

from wh_rl.fleet.learned import FEATURES, pair_features
from wh_rl.fleet.rules import Choice, class_weight
from wh_rl.fleet.shift import start_shift
from wh_rl.fleet.tasks import draw_tasks

MAX_DRAWS = 20


class AgentRule:
    """The rule the environment's agent plays: it asks (sets ``pending``) and answers with ``answer``."""

    batchable, joint = True, True

    def __init__(self, plan, max_tasks: int):
        self.site, self.shift, self.max_tasks = plan.site, plan.cfg.shift, max_tasks
        self.vehicles = len(plan.site.start_cells)
        self.traffic = None
        self.pending: np.ndarray | None = None
        self.asked_cell: int | None = None
        self.candidates: list = []
        self.answer = None

    def choose(self, cells, tasks, now: float = 0.0, busy=()) -> list[Choice | None]:
        rest = [None] * (len(cells) - 1)
        if self.answer is not None:
            task, self.answer = self.answer, None
            if cells[0] == self.asked_cell and task in tasks:
                return [Choice(task, frozenset()), *rest]
        if len(tasks) == 1:
            return [Choice(tasks[0], frozenset()), *rest]
        features = pair_features(self.site, self.shift, cells, tasks, now, busy, self.vehicles, self.traffic)[0]
        nearest = np.argsort(features[:, 0], kind="stable")
        pressing = np.argsort(-features[:, 5], kind="stable")
        chosen: list[int] = []
        for i in (j for pair in zip(nearest, pressing) for j in pair):
            if int(i) not in chosen:
                chosen.append(int(i))
            if len(chosen) == self.max_tasks:
                break
        self.pending = features[chosen]
        self.candidates = [tasks[i] for i in chosen]
        self.asked_cell = cells[0]
        return [None, *rest]


class DispatchEnv(EnvBase):
    """One episode = one shift of a plan drawn from ``plans`` (``wh_rl.fleet.simulation.Plan``), on
    a fresh arrival stream drawn from the env's seed."""

    def __init__(self, plans: list, max_tasks: int = 8, cost_scale_s: float = 100.0, seed: int = 0,
                 wait_scale_s: float = 300.0, lateness_weight: float = 10.0):
        super().__init__(batch_size=torch.Size([]))
        self.plans, self.max_tasks, self.cost_scale_s = plans, max_tasks, cost_scale_s
        self.wait_scale_s, self.lateness_weight = wait_scale_s, lateness_weight
        self.observation_spec = Composite(
            pairs=Unbounded(shape=(max_tasks, len(FEATURES)), dtype=torch.float32),
            action_mask=Categorical(2, shape=(max_tasks,), dtype=torch.bool))
        self.action_spec = OneHot(max_tasks)
        self.reward_spec = Unbounded(shape=(1,))
        self._set_seed(seed)

    def _set_seed(self, seed: int | None):
        self.rng = np.random.default_rng(seed)
        return seed

    def _observation(self) -> dict:
        pairs = torch.zeros(self.max_tasks, len(FEATURES))
        mask = torch.zeros(self.max_tasks, dtype=torch.bool)
        if self.agent.pending is not None:
            count = len(self.agent.pending)
            pairs[:count] = torch.from_numpy(self.agent.pending)
            mask[:count] = True
        else:
            mask[0] = True  # the end: an observation no value is read from, kept finite
        return {"pairs": pairs, "action_mask": mask}

    def _advance(self) -> float:
        """Run the shift until the agent is asked again or every task is delivered; minus
        the cost of the tasks delivered meanwhile."""
        self.agent.pending = None
        env = self.running.env
        while self.agent.pending is None and env.peek() != float("inf"):
            env.step()
        cost = 0.0
        for task_id in [i for i in self.unpaid if self.running.deliveries[i] is not None]:
            d = self.running.deliveries[task_id]
            late = 0.0 if d.task.due_s is None else max(0.0, d.done_s - d.task.due_s)
            cost += self.task_cost(d.pickup_s - d.task.arrival_s, class_weight(self.shift, d.task.priority) * late)
            self.unpaid.discard(task_id)
        return -cost / self.cost_scale_s

    def task_cost(self, wait_s: float, weighted_lateness_s: float) -> float:
        return wait_s ** 2 / self.wait_scale_s + self.lateness_weight * weighted_lateness_s

    def _reset(self, tensordict=None, **kwargs):
        for _ in range(MAX_DRAWS):  # a shift in which no free vehicle ever has a choice teaches nothing: draw again
            plan = self.plans[int(self.rng.integers(len(self.plans)))]
            self.shift = plan.cfg.shift
            tasks = draw_tasks(plan.site, replace(self.shift, seed=int(self.rng.integers(2**31))), 0)
            self.agent = AgentRule(plan, self.max_tasks)
            self.running = start_shift(plan.site, self.shift, tasks, self.agent)
            self.unpaid = set(range(len(tasks)))
            self.carried = self._advance()  # tasks delivered before the first choice: paid with the first step
            if self.agent.pending is not None:
                done = torch.tensor([False])
                return TensorDict({**self._observation(), "done": done, "terminated": done.clone()}, batch_size=[])
        raise ValueError(f"DispatchEnv: {MAX_DRAWS} shifts in a row offered no free vehicle a choice of two or more "
                         "tasks; raise the scenarios' arrival rates or lower their fleets")

    def _step(self, tensordict):
        index = int(tensordict["action"].long().argmax())
        self.agent.answer = self.agent.candidates[min(index, len(self.agent.candidates) - 1)]
        self.running.dispatcher._wake()
        reward, self.carried = self._advance() + self.carried, 0.0
        done = torch.tensor([self.agent.pending is None])
        return TensorDict({**self._observation(), "reward": torch.tensor([reward], dtype=torch.float32),
                           "done": done, "terminated": done.clone()}, batch_size=[])
