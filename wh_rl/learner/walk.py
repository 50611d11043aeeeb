"""The planner's decision without the env: one propagation, a move map, and a greedy walk on it.

``model=planner`` (``wh_rl.learner.planner.ValuePropagationQ``) reads the value map of the static map
(walls, pathway, tasks), which a search never changes, and of each move only its cell's value, the
vehicle's cell's value, the best of the cross, and whether the cell is free, an obstacle or already
visited. So every Q-value a search can see is known once the map is propagated: for each cell and
move, one value with the neighbour as on the map and one with it visited (``move_values``). A
search is then a walk on those tables (``walk``): at each step the greedy move among the moves that
stay on the pathway (``policy.mask_obstacles``; else every move, a bump leaving the vehicle where
it is), onto a task or the next cell, marking it visited. It selects exactly the task the env path
(``TaskSelector`` over the TorchRL env) selects, with no env step at all.

A walk that makes more steps without visiting a new cell than it has visited cells is in a loop: the
moves are a function of the cell alone while the visited cells stay the same, so within that many
steps a cell repeats, and from there it repeats for ever. It ends there with no task, as the env
path would after ``env.max_steps`` steps.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from wh_rl.learner.planner import NEIGHBOURS, UNREACHED, ValuePropagationQ, value_features
from wh_rl.warehouse.env import NO_TASK
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.rollouts import step_limit

WALKED = ("vehicle_position", "task_positions", "task_distances", "selected_task", "steps")
"""The rows ``play_walks`` gives (``play_replications``' without ``return``)."""


@torch.no_grad()
def move_values(net: ValuePropagationQ, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Every Q-value the greedy search of ``net`` can see on ``frames`` ``[B, H, W]`` (the env's codes at the
    start of the search): ``[B, (H + 2) * (W + 2), 4]`` with each move's cell as on the map and with it visited,
    over the map padded by an obstacle ring (the flat cells of ``walk``). Only the moves from the cells a search
    stands on are worked out (-inf elsewhere: the head is most of the cost), a bump into an obstacle once (a
    visit cannot change it)."""
    codes = net.codes
    frame = torch.nn.functional.pad(frames, (1, 1, 1, 1), value=codes.obstacle)
    batch, height, width = frame.shape
    values = net.value_map(frame).flatten(1).clamp_min(UNREACHED)
    cells = height * width
    offsets = torch.tensor([dr * width + dc for dr, dc in NEIGHBOURS], device=frame.device)
    ahead = (torch.arange(cells, device=frame.device).unsqueeze(1) + offsets).clamp(0, cells - 1)  # [P, 4]
    flat = frame.flatten(1)
    walkable = (flat != codes.obstacle) & (flat != codes.task)  # cells a search stands on
    onto = flat[:, ahead] != codes.obstacle  # [B, P, 4]
    rows, bumps = walkable.unsqueeze(-1) & onto, walkable.unsqueeze(-1) & ~onto
    measured = value_features(values[:, ahead], values.unsqueeze(-1))  # [B, P, 4, 3]
    kinds = net.neighbour_kinds(flat[:, ahead])
    tables = []
    for kind in (kinds[rows], torch.tensor([0.0, 0.0, 1.0]).expand(int(rows.sum()), 3)):
        table = torch.full((batch, cells, 4), -torch.inf)
        table[rows] = net.head(torch.cat((measured[rows], kind), -1)).squeeze(-1)
        tables.append(table)
    if bumps.any():  # a bump's value, for a policy that does not mask them (visits do not change it)
        bumped = net.head(torch.cat((measured[bumps], kinds[bumps]), -1)).squeeze(-1)
        for table in tables:
            table[bumps] = bumped
    return tables[0], tables[1]


def walk(fresh: np.ndarray, visited_values: np.ndarray, walkable: np.ndarray, vehicle: np.ndarray,
         tasks: np.ndarray, width: int, max_steps: int, masked: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The greedy searches on ``move_values``' tables (``fresh``, ``visited_values`` ``[B, P, 4]``) over the
    flat cells of the map padded by one ring (``width`` its width): ``walkable`` ``[B, P]`` the pathway,
    ``vehicle`` ``[B]`` the start, ``tasks`` ``[B, K]`` the task cells (distinct). Returns the task each
    search reaches (``NO_TASK``: none within ``max_steps`` steps), its steps (``max_steps`` where it reached
    none) and the cells it walked ``[B, max_steps + 1]`` (the start first, -1 after its end)."""
    batch, cells = walkable.shape
    offsets = np.array([dr * width + dc for dr, dc in NEIGHBOURS])
    task_of = np.full((batch, cells), NO_TASK)
    np.put_along_axis(task_of, tasks, np.arange(tasks.shape[1])[None].repeat(batch, 0), 1)
    seen = np.zeros((batch, cells), dtype=bool)
    seen[np.arange(batch), vehicle] = True
    at = vehicle.copy()
    selected = np.full(batch, NO_TASK)
    steps = np.full(batch, max_steps)
    path = np.full((batch, max_steps + 1), -1)
    path[:, 0] = vehicle
    count = np.ones(batch, dtype=np.int64)  # cells visited
    stale = np.zeros(batch, dtype=np.int64)  # steps since the last new one
    live = np.arange(batch)
    for step in range(1, max_steps + 1):
        if not live.size:
            break
        here = at[live]
        ahead = here[:, None] + offsets
        open_ = walkable[live[:, None], ahead]
        q = np.where(seen[live[:, None], ahead], visited_values[live, here], fresh[live, here])
        if masked:
            q = np.where(open_, q, -np.inf)
        move = q.argmax(1)
        target = np.where(open_[np.arange(live.size), move], ahead[np.arange(live.size), move], here)  # a bump stays
        new = ~seen[live, target]
        seen[live, target] = True
        at[live] = target
        path[live, step] = target
        count[live] += new
        stale[live] = np.where(new, 0, stale[live] + 1)
        reached = task_of[live, target]
        hit = reached >= 0
        selected[live[hit]] = reached[hit]
        steps[live[hit]] = step
        live = live[~hit & (stale[live] <= count[live])]
    return selected, steps, path


def search(net: ValuePropagationQ, layout: Layout, vehicle: torch.Tensor, tasks: torch.Tensor, max_steps: int,
           masked: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The greedy searches of ``net`` on ``layout`` from ``vehicle`` ``[B, 2]`` to ``tasks`` ``[B, K, 2]`` (checked
    scenarios, (row, col)): the selected task ``[B]`` (``NO_TASK``: none), the steps ``[B]`` and the path
    ``[B, max_steps + 1, 2]`` (-1 after its end), as ``TaskSelector``'s env path gives them."""
    codes = net.codes
    height, width = layout.height, layout.width
    batch = vehicle.shape[0]
    frames = torch.where(layout.obstacle, codes.obstacle, codes.free).flatten().repeat(batch, 1)
    flat_tasks = tasks[..., 0] * width + tasks[..., 1]
    frames.scatter_(1, flat_tasks, codes.task)
    frames.scatter_(1, (vehicle[:, 0] * width + vehicle[:, 1]).unsqueeze(1), codes.vehicle)
    fresh, visited = move_values(net, frames.view(batch, height, width))
    padded = width + 2
    walkable = torch.nn.functional.pad(layout.pathway, (1, 1, 1, 1), value=False).flatten().numpy()
    selected, steps, path = walk(fresh.numpy(), visited.numpy(), np.broadcast_to(walkable, (batch, walkable.size)),
                                 ((vehicle[:, 0] + 1) * padded + vehicle[:, 1] + 1).numpy(),
                                 ((tasks[..., 0] + 1) * padded + tasks[..., 1] + 1).numpy(), padded, max_steps, masked)
    path = torch.from_numpy(path)
    cells = torch.stack((path // padded - 1, path % padded - 1), -1)
    return torch.from_numpy(selected), torch.from_numpy(steps), cells.masked_fill(path.unsqueeze(-1) < 0, -1)


def walking_network(actor, env) -> ValuePropagationQ | None:
    """The planner network inside ``actor`` where its searches on ``env`` (a ``make_env`` env) may be walks: a
    planner on one map; else None (the env path)."""
    network = next((m for m in actor.modules() if isinstance(m, ValuePropagationQ)), None)
    return network if network is not None and len(env.base_env.layouts) == 1 else None


def play_walks(env, network: ValuePropagationQ, masked: bool) -> TensorDict:
    """``play_replications(env, actor, skip_finished=True, stop_loops=True)``'s rows for the walks of ``network``
    from a fresh reset of ``env``: the start (``vehicle_position``, ``task_positions``, ``task_distances``),
    ``selected_task`` and ``steps`` (no ``return``: nothing is played in the env)."""
    start = env.reset().select("vehicle_position", "task_positions", "task_distances")
    selected, steps, _ = search(network, env.base_env.layout, start["vehicle_position"], start["task_positions"],
                                step_limit(env), masked)
    start.update({"selected_task": selected.to(env.device), "steps": steps.to(env.device)})
    return start
