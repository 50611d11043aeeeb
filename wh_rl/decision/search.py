"""``TaskSelector``'s greedy search, stopped as soon as it is caught in a loop.

The greedy policy reads only the frame stack, and the frame stack holds the whole
search state, so a search that sees a frame stack again repeats itself until the step
limit with no task (``wh_rl.warehouse.rollouts.play_replications(stop_loops=True)``). The searches
that get trapped pushing into a wall or stepping back and forth (``tools/diagnose.py greedy-traps``)
end after a few steps instead of ``env.max_steps``; the selected tasks are exactly those
of ``TaskSelector.__call__``.
"""

from __future__ import annotations

from tensordict import TensorDict

from wh_rl.decision.selector import TaskSelector
from wh_rl.warehouse.rollouts import play_replications


def first_reached(selector: TaskSelector, vehicles, tasks) -> list[int]:
    """The task each search reaches (``vehicles`` ``[B, 2]``, ``tasks`` ``[B, K, 2]``),
    ``-1`` where none is reached within the selector's step limit."""
    batch, count = tasks.shape[:2]
    env = selector.env(batch, count)
    if selector.walking_network(env) is not None:  # a walk on the move map ends its loops by itself
        return selector(vehicles, tasks, distances=False)["selected_task"].tolist()
    scenarios = TensorDict({"vehicle_position": vehicles, "task_positions": tasks}, batch_size=[batch],
                           device=env.device)
    played = play_replications(env, selector.actor, scenarios, skip_finished=True, stop_loops=True)
    return played["selected_task"].tolist()
