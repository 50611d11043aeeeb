"""A layout-general Q-network: learned value propagation over the map (``model=planner``).

The design is the max-propagation network of Nardelli et al. (ICLR 2019, "Value Propagation
Networks", MVProp), a gated successor of the value-iteration network (Tamar et al. 2016), run in
log space:

1. The goal map is the task plane: log value 0 on a task, -inf elsewhere (tasks are the only
   reward the MDP pays). An encoder of 1x1 (or small) convolutions reads each cell's static code
   (walkable, obstacle, task: the newest frame with visited and vehicle cells read as walkable)
   and gives its log gate ``log p = logsigmoid(LOGIT_SCALE * encoder)``: how much of a value
   passes through the cell. This is what the network learns about a map: that racks and walls
   stop values (their gates fall as long as a path through them misleads), and what one step of
   pathway costs.
2. ``K`` iterations of ``u <- max(u, log p + max over the 4 neighbours of u)`` from the goal map:
   MVProp's ``v <- max(v, p * max v)`` for ``v = exp(u)``, in log space so that a value 300
   cells from a task neither underflows float32 nor loses its neighbours' ratios. With ``log p``
   ``-c`` on walkable cells and very low on obstacles, ``u = -c d`` at ``d`` steps from the
   nearest task for every ``d <= K`` and -inf beyond (``tests/learner/test_planner.py``): K is how far a
   value reaches. ``iterations=None`` iterates until the map stops changing (at most H*W
   times), so a larger map gets more iterations of the same weights.
3. A head shared by the four moves reads, for move ``a`` to cell ``n``: ``u(n)`` and ``u`` at the
   vehicle's cell relative to the largest ``u`` of the vehicle's cross (log ratios, clipped at
   ``-RATIO_CLIP``), that largest ``u`` itself (clipped at ``-VALUE_CLIP``: how far the nearest
   task is, which Q* depends on near it), and ``n``'s code (one-hot: free, obstacle or off the
   grid, visited). An MLP turns them into Q(s, a).

Every weight is a local rule, so one model takes any map and any number of tasks (they are
codes on the map). With a 1x1 encoder the network is exactly equivariant under the 8 rotations
and reflections of the map (with the moves permuted alike). The value map depends only on the
map and the tasks, which do not change within a search: without gradients the module keeps the
maps of its last call and reuses them for rows whose static map is the same, while its weights
are the same tensors, unchanged (their storage and version counters), so a search pays for the
propagation once, and a DQN loss's online pass over the next states reuses the maps of its pass
over the states.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
from torch import nn

from wh_rl.config import ModelConfig

NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))
"""(row, col) offsets of the moves 0 up, 1 down, 2 left, 3 right (``wh_rl.warehouse.env.MOVES``)."""
RATIO_CLIP = 10.0
"""The head sees log ratios down to this (a neighbour worse than e^-10 of the best is as bad)."""
VALUE_CLIP = 20.0
"""The head sees the best log value of the cross down to this (far from every task Q* is flat)."""
LOGIT_SCALE = 10.0
"""The encoder's output is multiplied by this before ``logsigmoid``: an obstacle's gate must fall
tens of log units below a pathway cell's, and Adam moves a weight by about the learning rate per
update."""
UNREACHED = -1e4
"""The log value the head reads for a cell no task's value reached within K iterations (-inf)."""


def propagate(goal: torch.Tensor, gate: torch.Tensor, iterations: int | None) -> torch.Tensor:
    """``iterations`` steps of ``u <- max(goal, gate + max over 4 neighbours of u)`` from ``u = goal``
    (log goal and log gate maps ``[N, H, W]``; cells off the map count as -inf). ``None``: until
    ``u`` stops changing (``u`` only grows, so it settles after as many steps as the longest best path),
    found as one shortest-path search (``settled``; ``_Settled`` with gradients).
    With gradients a fixed count runs as ``_Propagate``, whose backward walks the argmax paths back
    instead of autograd's graph of a few hundred small ops per map."""
    grad = torch.is_grad_enabled() and (goal.requires_grad or gate.requires_grad)
    if iterations is None and _shortest_path_maps(goal, gate):
        return _Settled.apply(goal, gate) if grad else settled(goal, gate)[0]
    if grad:
        return _Propagate.apply(goal, gate, iterations)
    return _iterate(goal, gate, iterations)[0]


def _shortest_path_maps(goal: torch.Tensor, gate: torch.Tensor) -> bool:
    """Whether the settled map is a shortest-path search's: a planner's goal map (0 or -inf) and gates <= 0."""
    return not bool(((goal != 0) & (goal != -torch.inf)).any() or (gate > 0).any())


def settled(goal: torch.Tensor, gate: torch.Tensor, predecessors: bool = False) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The map the recurrence of ``propagate`` settles on (``_shortest_path_maps`` only), found by Dijkstra's
    algorithm (``scipy.sparse.csgraph.dijkstra``) instead of iterating: ``-u`` is the shortest path from the
    nearest goal cell where entering cell ``c`` costs ``-gate(c)`` (-inf gates, closed obstacles, are no way
    in), so the fixed point of ``u <- max(goal, gate + max over the neighbours)`` is one multi-source
    shortest-path search, not as many whole-map iterations as the longest best path. The same values as
    ``_iterate`` to float rounding (float64 sums, then float32). With ``predecessors`` also each cell's
    previous cell on its best path, as a flat index into the batch (-1 at goal cells and cells no value
    reaches)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    n, height, width = goal.shape
    ahead, off, columns, starts = _batch_grid(n, height, width)
    # entering a neighbour costs -gate there (an obstacle's -inf gate, or off the map: an infinite cost); a
    # cost of exactly 0 must stay an edge (scipy reads a stored 0 as none)
    cost = np.maximum(np.take(-gate.detach().reshape(n, -1).double().numpy(), ahead, axis=1), np.finfo(np.float64).tiny)
    cost[:, off] = np.inf
    graph = csr_matrix((cost.reshape(-1), columns, starts), shape=(columns.size // 4,) * 2)
    sources = np.flatnonzero(torch.isfinite(goal).reshape(-1).numpy())
    if not sources.size:
        return goal.detach().clone(), torch.full((n * height * width,), -1) if predecessors else None
    found = dijkstra(graph, directed=True, indices=sources, min_only=True, return_predecessors=predecessors)
    distance, before = found[:2] if predecessors else (found, None)
    values = torch.from_numpy(-distance).float().reshape(n, height, width)
    return values, None if before is None else torch.from_numpy(np.maximum(before, -1)).long()


class _Settled(torch.autograd.Function):
    """``settled`` with gradients: each value is one sum ``goal(t) + gate(c1) + ... + gate(c)`` along its best
    path, so the backward follows each cell's predecessors back to its goal cell, adding the cell's share to
    every gate on the way and to the goal at the end (as ``_Propagate`` does along the argmax paths)."""

    @staticmethod
    def forward(ctx, goal, gate):
        values, before = settled(goal, gate, predecessors=True)
        ctx.save_for_backward(before)
        return values

    @staticmethod
    def backward(ctx, grad):
        (before,) = ctx.saved_tensors
        flat = grad.reshape(-1)
        grad_goal, grad_gate = torch.zeros_like(flat), torch.zeros_like(flat)
        cells = flat.nonzero().squeeze(1)
        carried = flat[cells]
        while cells.numel():
            previous = before[cells]
            moved = previous >= 0
            grad_goal.index_put_((cells[~moved],), carried[~moved], accumulate=True)
            grad_gate.index_put_((cells[moved],), carried[moved], accumulate=True)
            cells, carried = previous[moved], carried[moved]
        return grad_goal.view_as(grad), grad_gate.view_as(grad)


@functools.lru_cache(maxsize=4)
def _batch_grid(n: int, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``_grid_neighbours`` and the CSR structure of ``n`` such grids as one graph of disconnected grids: each
    cell's four edges a row (their columns and the rows' starts); only the costs change from call to call."""
    ahead, off = _grid_neighbours(height, width)
    cells = height * width
    columns = (ahead[None] + (np.arange(n) * cells)[:, None, None]).reshape(-1)
    kept = (ahead, off, columns, np.arange(0, 4 * n * cells + 1, 4))
    for array in kept:  # shared by every call: nothing may write to them
        array.setflags(write=False)
    return kept


def _grid_neighbours(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Each flat cell's neighbour up, down, left and right ``[H * W, 4]`` (the cell itself off the map) and
    which of them are off the map."""
    cells = np.arange(height * width).reshape(height, width)
    none = np.full_like(cells, -1)
    ahead = np.stack([np.vstack([none[:1], cells[:-1]]), np.vstack([cells[1:], none[:1]]),
                      np.hstack([none[:, :1], cells[:, :-1]]), np.hstack([cells[:, 1:], none[:, :1]])], -1)
    ahead = ahead.reshape(-1, 4)
    off = ahead < 0
    return np.where(off, np.arange(height * width)[:, None], ahead), off


def _iterate(goal: torch.Tensor, gate: torch.Tensor, iterations: int | None,
             keep_inputs: bool = False) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The recurrence of ``propagate``: the last map and, with ``keep_inputs``, every iteration's input
    (what ``_Propagate.backward`` walks back through)."""
    v, inputs = goal, []
    limit = goal.shape[-1] * goal.shape[-2] if iterations is None else iterations
    for _ in range(limit):
        new = torch.maximum(goal, gate + _neighbours(v)[1])
        if iterations is None and torch.equal(new, v):
            break
        if keep_inputs:
            inputs.append(v)
        v = new
    return v, inputs


def _neighbours(v: torch.Tensor) -> tuple[tuple[torch.Tensor, ...], torch.Tensor]:
    """Each cell's neighbour up, down, left, right (four ``[N, H, W]`` views; -inf off the map) and
    their maximum. Slices of a padded copy and pairwise maxima: on this CPU much faster than
    cross-shaped ``max_pool2d`` calls or an ``amax`` over the four stacked."""
    p = nn.functional.pad(v, (1, 1, 1, 1), value=-torch.inf)
    around = (p[..., :-2, 1:-1], p[..., 2:, 1:-1], p[..., 1:-1, :-2], p[..., 1:-1, 2:])
    return around, torch.maximum(torch.maximum(around[0], around[1]), torch.maximum(around[2], around[3]))


class _Propagate(torch.autograd.Function):
    """``propagate`` with gradients. The output's gradient is nonzero only at the few cells the head
    reads, and each of those values is one sum ``goal(t) + gate(c1) + ... + gate(cn)`` along its
    argmax path, so the backward follows those paths back, iteration by iteration (the neighbour that
    held the largest value in the iteration's input, or the goal where the goal won), and adds each
    cell's share to the goal or the gate: the exact gradient of the unrolled recurrence (ties go to
    the goal, then to one neighbour, where autograd would split them), at the cost of a few gathers
    per iteration instead of a backward pass over the whole map."""

    @staticmethod
    def forward(ctx, goal, gate, iterations):
        v, inputs = _iterate(goal, gate, iterations, keep_inputs=True)
        ctx.save_for_backward(goal, gate, *inputs)
        return v

    @staticmethod
    def backward(ctx, grad):
        goal, gate, *inputs = ctx.saved_tensors
        n, _, width = goal.shape
        goal_flat, gate_flat = goal.reshape(n, -1), gate.reshape(n, -1)
        grad_goal, grad_gate = torch.zeros_like(goal_flat), torch.zeros_like(gate_flat)
        rows, cells = grad.reshape(n, -1).nonzero(as_tuple=True)
        carried = grad.reshape(n, -1)[rows, cells]
        offsets = torch.tensor([dr * (width + 2) + dc for dr, dc in NEIGHBOURS], device=grad.device)
        steps = torch.tensor([dr * width + dc for dr, dc in NEIGHBOURS], device=grad.device)
        for v in reversed(inputs):
            padded = nn.functional.pad(v, (1, 1, 1, 1), value=-torch.inf).reshape(n, -1)
            at = (cells // width + 1) * (width + 2) + cells % width + 1
            best, direction = padded[rows.unsqueeze(1), at.unsqueeze(1) + offsets].max(1)
            g, p = goal_flat[rows, cells], gate_flat[rows, cells]
            moved = g < p + best
            stay = ~moved
            grad_goal.index_put_((rows[stay], cells[stay]), carried[stay], accumulate=True)
            grad_gate.index_put_((rows[moved], cells[moved]), carried[moved], accumulate=True)
            rows, cells, carried = rows[moved], cells[moved] + steps[direction[moved]], carried[moved]
        grad_goal.index_put_((rows, cells), carried, accumulate=True)
        return grad_goal.view_as(goal), grad_gate.view_as(gate), None


class ValuePropagationQ(nn.Module):
    """The planner network (module docstring). ``observation`` ``[..., F, H, W]`` integer codes
    (``wh_rl.warehouse.env``), any ``H`` and ``W``; returns Q-values ``[..., 4]`` at the vehicle's cell."""

    NEIGHBOUR_KINDS = ("free", "obstacle", "visited")
    """The codes a neighbour's one-hot tells apart (a task shows in the value map, log value 0)."""

    def __init__(self, cfg: ModelConfig, codes):
        super().__init__()
        self.codes = codes
        self.iterations = cfg.iterations
        self.gated = cfg.gated
        self.closed_obstacles = cfg.closed_obstacles
        layers: list[nn.Module] = []
        channels = 3  # walkable, obstacle, task
        for out_channels, kernel in zip(cfg.channels, cfg.kernels):
            layers += [nn.Conv2d(channels, out_channels, kernel, padding=kernel // 2), nn.ReLU()]
            channels = out_channels
        last = nn.Conv2d(channels, 1, 1)
        nn.init.normal_(last.weight, std=0.1)
        with torch.no_grad():  # every gate nearly open (log p = -0.05): values first spread through racks too
            last.bias.fill_(3.0 / LOGIT_SCALE)
        self.encoder = nn.Sequential(*layers, last)
        self.head = nn.Sequential(nn.Linear(3 + len(self.NEIGHBOUR_KINDS), cfg.hidden), nn.ReLU(),
                                  nn.Linear(cfg.hidden, 1))
        self._cache: tuple | None = None

    # --------------------------------------------------------------- pieces
    def static_planes(self, frame: torch.Tensor) -> torch.Tensor:
        """``[N, 3, H, W]`` float: walkable (free, visited or the vehicle), obstacle, task."""
        c = self.codes
        walkable = (frame == c.free) | (frame == c.visited) | (frame == c.vehicle)
        return torch.stack((walkable, frame == c.obstacle, frame == c.task), 1).float()

    def goal_and_gate(self, static: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The log goal map (0 on tasks, -inf elsewhere) and the log gate map ``[N, H, W]``."""
        goal = torch.where(static[:, 2] > 0, 0.0, -torch.inf)
        seen = static if self.gated else torch.zeros_like(static)  # ungated: one gate (the bias) for every cell
        gate = nn.functional.logsigmoid(LOGIT_SCALE * self.encoder(seen))[:, 0]
        if self.closed_obstacles:  # no value passes an obstacle: only the ways a vehicle can go
            gate = gate.masked_fill(static[:, 1] > 0, -torch.inf)
        return goal, gate

    def value_map(self, frame: torch.Tensor) -> torch.Tensor:
        """``[N, H, W]`` propagated log values of frames ``[N, H, W]``. The maps of the last call are
        kept (detached) with the weights they came from; without gradients, rows whose static map
        is one of them reuse it (a search's later steps; a loss's next states after its states)."""
        static = self.static_planes(frame)
        keys = _static_keys(static)
        weights = tuple((p.data_ptr(), p._version) for p in self.parameters())
        if torch.is_grad_enabled():
            values = propagate(*self.goal_and_gate(static), self.iterations)
            self._cache = (weights, keys, values.detach())
            return values
        values = torch.empty(frame.shape, dtype=torch.float32, device=frame.device)
        todo = torch.ones(frame.shape[0], dtype=torch.bool, device=frame.device)
        if self._cache is not None and self._cache[0] == weights and self._cache[2].shape[1:] == frame.shape[1:]:
            _, cached_keys, cached_values = self._cache
            match = (keys.unsqueeze(1) == cached_keys.unsqueeze(0)).all(-1)  # [N, M]
            found = match.any(1)
            values[found] = cached_values[match[found].float().argmax(1)]
            todo = ~found
        if todo.any():
            values[todo] = propagate(*self.goal_and_gate(static[todo]), self.iterations)
        self._cache = (weights, keys, values)
        return values

    def neighbour_kinds(self, codes: torch.Tensor) -> torch.Tensor:
        """The one-hot ``NEIGHBOUR_KINDS`` of the cells of ``codes`` ``[...]`` (a move's cell): ``[..., 3]``."""
        return torch.stack([codes == getattr(self.codes, kind) for kind in self.NEIGHBOUR_KINDS], -1).float()

    # -------------------------------------------------------------- forward
    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        batch_shape, (height, width) = observation.shape[:-3], observation.shape[-2:]
        frame = observation[..., -1, :, :].reshape(-1, height, width)
        frame = nn.functional.pad(frame, (1, 1, 1, 1), value=self.codes.obstacle)  # off the grid is an obstacle
        values = self.value_map(frame).flatten(1).clamp_min(UNREACHED)
        padded_w = width + 2
        at = (frame == self.codes.vehicle).flatten(1).float().argmax(1)
        here = (at // padded_w).clamp(1, height) * padded_w + (at % padded_w).clamp(1, width)
        offsets = torch.tensor([dr * padded_w + dc for dr, dc in NEIGHBOURS], device=frame.device)
        cells = here.unsqueeze(1) + offsets  # [N, 4]
        u_next, u_here = values.gather(1, cells), values.gather(1, here.unsqueeze(1))
        features = torch.cat((value_features(u_next, u_here), self.neighbour_kinds(frame.flatten(1).gather(1, cells))), -1)
        return self.head(features).squeeze(-1).reshape(*batch_shape, len(NEIGHBOURS))


def value_features(u_next: torch.Tensor, u_here: torch.Tensor) -> torch.Tensor:
    """The head's value features of each move ``[..., 4, 3]`` from the log values of the cells the moves lead to
    ``[..., 4]`` and of the vehicle's cell ``[..., 1]``: each relative to the best of the cross (clipped at
    ``-RATIO_CLIP``), and that best (clipped at ``-VALUE_CLIP``, scaled to [-1, 0])."""
    best = torch.maximum(u_next.max(-1, keepdim=True).values, u_here)
    return torch.stack(((u_next - best).clamp_min(-RATIO_CLIP), (u_here - best).clamp_min(-RATIO_CLIP).expand_as(u_next),
                        best.clamp_min(-VALUE_CLIP).expand_as(u_next) / VALUE_CLIP), -1)


@torch.no_grad()
def set_value_iteration(net: ValuePropagationQ, step_cost: float = 0.25) -> ValuePropagationQ:
    """Set ``net``'s weights by hand to exact value iteration (a 1x1 encoder): gates of
    ``exp(-step_cost)`` on walkable and task cells and ``exp(-1000)`` on obstacles, so that the log
    value map is ``-step_cost * d`` at ``d`` steps from the nearest task wherever K reaches; and a
    head whose Q-value of a move is its cell's log value relative to the cross's best, so that the
    greedy move steps to a neighbour nearer a task. The reference the trained weights are read
    against, and the tests' exact planner."""
    walk = -math.log(math.expm1(step_cost)) / LOGIT_SCALE  # logsigmoid(LOGIT_SCALE * walk) = -step_cost
    last = net.encoder[-1]
    if len(net.encoder) != 1:
        raise ValueError("set_value_iteration needs a 1x1 encoder of one layer (model.channels=[])")
    last.weight.zero_()
    last.weight[0, :, 0, 0] = torch.tensor([walk, -1000.0 / LOGIT_SCALE, walk])
    last.bias.zero_()
    first, out = net.head[0], net.head[2]
    first.weight.zero_()
    first.bias.zero_()
    first.weight[0, 0] = 1.0  # u(next) - best, >= -RATIO_CLIP
    first.bias[0] = RATIO_CLIP
    out.weight.zero_()
    out.weight[0, 0] = 1.0
    out.bias.zero_()
    return net


def _static_keys(static: torch.Tensor) -> torch.Tensor:
    """Two 64-bit hashes of each row's static planes ``[N, 3, H, W]`` (equal planes, equal keys)."""
    flat = (static[:, 1] + 2 * static[:, 2]).flatten(1).long()
    return flat @ _hash_weights(flat.shape[1], flat.device).T


@functools.lru_cache(maxsize=16)
def _hash_weights(cells: int, device: torch.device) -> torch.Tensor:
    """``[2, cells]`` odd random int64 weights of ``_static_keys``, drawn once per map size (every call of
    a search and of a DQN update hashes its maps)."""
    return (torch.randint(-2**62, 2**62, (2, cells), generator=torch.Generator().manual_seed(0)) | 1).to(device)
