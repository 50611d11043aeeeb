"""``TaskSelector``'s greedy search, stopped as soon as it is caught in a loop.

The greedy policy reads only the frame stack, and the frame stack holds the whole
search state (vehicle, visited cells, tasks; the step count matters only for the
limit). So once a search sees a frame stack it has seen before, it repeats itself
forever and can only end at the step limit with no task: the answer is already
known. The searches that get trapped pushing into a wall or stepping back and forth
(``tools/greedy_traps.py``) end after a few steps instead of ``env.max_steps``; the
selected tasks are exactly those of ``TaskSelector.__call__``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from wh_rl.decision import TaskSelector

NO_TASK = -1


@torch.no_grad()
def first_reached(selector: TaskSelector, vehicles: torch.Tensor, tasks: torch.Tensor) -> list[int]:
    """The task each search reaches (``vehicles`` ``[B, 2]``, ``tasks`` ``[B, K, 2]``),
    ``NO_TASK`` where none is reached within the selector's step limit."""
    batch, count = tasks.shape[:2]
    env = selector.env(batch, count)
    td = env.reset(TensorDict({"vehicle_position": vehicles, "task_positions": tasks}, batch_size=[batch],
                              device=env.device))
    selected = [NO_TASK] * batch
    running = set(range(batch))
    seen: list[set[bytes]] = [set() for _ in range(batch)]
    while True:
        stacks = td["observation"].cpu().numpy()
        for b in list(running):
            stack = stacks[b].tobytes()
            if stack in seen[b]:
                running.discard(b)  # a loop: no task until the step limit
            seen[b].add(stack)
        if not running:
            return selected
        td = env.step(selector.actor(td))
        done = td["next", "done"].reshape(-1).tolist()
        reached = td["next", "selected_task"].tolist()
        for b in [b for b in running if done[b]]:
            selected[b] = reached[b]
            running.discard(b)
        td = step_mdp(td)
