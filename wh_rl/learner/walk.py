"""The planner's decision without the env: one propagation, a move map, and a greedy walk on it.

``model=planner`` (``wh_rl.learner.planner.ValuePropagationQ``) reads the value map of the static map
(walls, pathway, tasks), which a search never changes, and of each move only its cell's value, the
vehicle's cell's value, the best of the cross, and whether the cell is free, an obstacle or already
visited. So every Q-value a search can see is known once the map is propagated: for each cell and
move, one value with the neighbour as on the map and one with it visited (``MoveValues``, worked out
around the cells a walk reaches). A search is then a walk on those values (``walk``): at each step the
greedy move among the moves that stay on the pathway (``policy.mask_obstacles``; else every move, a
bump leaving the vehicle where it is), onto a task or the next cell, marking it visited. It selects exactly the task the env path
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

from wh_rl.learner.planner import NEIGHBOURS, UNREACHED, ValuePropagationQ, propagate, value_features
from wh_rl.warehouse.env import NO_TASK
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.rollouts import step_limit

WALKED = ("vehicle_position", "task_positions", "task_distances", "selected_task", "steps")
"""The rows ``play_walks`` gives (``play_replications``' without ``return``)."""


AHEAD = 5
"""``MoveValues`` works out the cells up to this many rows and columns around a cell a walk first reaches with it:
the walk goes on there, and a few larger head calls cost less than one call a step."""


class MoveValues:
    """Every Q-value the greedy search of ``net`` can see on ``frames`` ``[B, H, W]`` (the env's codes at the start
    of the search), worked out when a walk first stands on a cell: for each of its four moves, one value with the
    move's cell as on the map and one with it visited (a bump into an obstacle the same in both: a visit cannot
    change it). Called with the rows and flat cells (over the map padded by an obstacle ring, ``walk``'s cells) a
    walk stands on, it gives ``(as on the map, visited)`` ``[L, 4]`` each. The value map is propagated once, here;
    the head is run only near the cells a walk reaches (a few hundred, of thousands on a large map)."""

    @torch.inference_mode()  # 8-17 % cheaper than no_grad here (docs/benchmarks.md); training's later calls
    def __init__(self, net: ValuePropagationQ, frames: torch.Tensor):  # never read the planner's cache (tested)
        self.net = net
        frame = torch.nn.functional.pad(frames, (1, 1, 1, 1), value=net.codes.obstacle)
        batch, height, width = frame.shape
        # straight from the static map: a search's frames are new, so value_map's cache of the last maps would
        # only cost the hashing
        values = propagate(*net.goal_and_gate(net.static_planes(frame)), net.iterations)
        self.values = values.flatten(1).clamp_min(UNREACHED)
        self.codes = frame.flatten(1)
        self.offsets = torch.tensor([dr * width + dc for dr, dc in NEIGHBOURS])
        near = np.arange(-AHEAD, AHEAD + 1)
        self.near = (near[:, None] * width + near[None, :]).ravel()  # the square of cells around a cell
        self.standable = ((self.codes != net.codes.obstacle) & (self.codes != net.codes.task)).numpy()
        self.fresh = np.zeros((batch, height * width, 4), dtype=np.float32)
        self.visited = np.zeros_like(self.fresh)
        self.known = np.zeros((batch, height * width), dtype=bool)

    def __call__(self, rows: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        todo = ~self.known[rows, cells]
        if todo.any():  # the cells around too, that a walk stands on: it goes on there in its next steps
            around = (cells[todo, None] + self.near).clip(0, self.known.shape[1] - 1)
            pairs = np.unique(rows[todo, None] * self.known.shape[1] + around)
            rows_, cells_ = np.divmod(pairs, self.known.shape[1])
            wanted = self.standable[rows_, cells_] & ~self.known[rows_, cells_]
            self._work_out(rows_[wanted], cells_[wanted])
        return self.fresh[rows, cells], self.visited[rows, cells]

    @torch.inference_mode()
    def _work_out(self, rows: np.ndarray, cells: np.ndarray) -> None:
        net, r, c = self.net, torch.from_numpy(rows), torch.from_numpy(cells)
        ahead = c.unsqueeze(1) + self.offsets  # a cell a walk stands on is never on the ring
        codes = self.codes[r.unsqueeze(1), ahead]
        measured = value_features(self.values[r.unsqueeze(1), ahead], self.values[r, c].unsqueeze(1))  # [L, 4, 3]
        as_on_map = net.head(torch.cat((measured, net.neighbour_kinds(codes)), -1)).squeeze(-1)
        visited = net.head(torch.cat((measured, torch.tensor([0.0, 0.0, 1.0]).expand_as(measured)), -1)).squeeze(-1)
        visited = torch.where(codes != net.codes.obstacle, visited, as_on_map)
        self.fresh[rows, cells] = as_on_map.numpy()
        self.visited[rows, cells] = visited.numpy()
        self.known[rows, cells] = True


def walk(moves, walkable: np.ndarray, vehicle: np.ndarray,
         tasks: np.ndarray, width: int, max_steps: int, masked: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The greedy searches on the Q-values ``moves(rows, cells)`` gives (``MoveValues``: each move's value as on
    the map and visited, ``[L, 4]`` each) over the flat cells of the map padded by one ring (``width`` its
    width): ``walkable`` ``[B, P]`` the pathway, ``vehicle`` ``[B]`` the start, ``tasks`` ``[B, K]`` the task cells (distinct). Returns the task each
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
        fresh, visited = moves(live, here)
        q = np.where(seen[live[:, None], ahead], visited, fresh)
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
    moves = MoveValues(net, frames.view(batch, height, width))
    padded = width + 2
    walkable = torch.nn.functional.pad(layout.pathway, (1, 1, 1, 1), value=False).flatten().numpy()
    selected, steps, path = walk(moves, np.broadcast_to(walkable, (batch, walkable.size)),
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
