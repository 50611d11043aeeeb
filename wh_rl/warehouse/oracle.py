"""Exact shortest paths on the warehouse grid, batched as tensor operations.

Distances are 4-connected path lengths in cells over pathway cells, found by a
breadth-first wavefront that advances every source of the batch at once (one
tensor step per distance ring, never one Python search per environment), or, where
every source shares one map on the CPU, by scipy's breadth-first search in C. On this
unit-cost grid BFS returns the same lengths as A* with the Manhattan heuristic,
which the paper used to score.
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from wh_rl.warehouse.layout import Layout

UNREACHABLE = -1
"""Distance reported for a target that no pathway path reaches (or a source or
target that is not a pathway cell)."""


def _neighbours(mask: torch.Tensor) -> torch.Tensor:
    """Cells 4-adjacent to ``mask`` (``[..., H, W]`` bool)."""
    padded = torch.nn.functional.pad(mask, (1, 1, 1, 1))
    return (
        padded[..., :-2, 1:-1] | padded[..., 2:, 1:-1] | padded[..., 1:-1, :-2] | padded[..., 1:-1, 2:]
    )


def distance_fields(pathway: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
    """Path length from each source to every cell.

    Args:
        pathway: ``[H, W]`` or ``[B, H, W]`` bool, the walkable cells (one map per
            source, or one map shared by all).
        sources: ``[B, 2]`` integer (row, col).

    Returns:
        ``[B, H, W]`` int32: the number of steps, ``UNREACHABLE`` where no path exists.
    """
    batch = sources.shape[0]
    height, width = pathway.shape[-2:]
    rows, cols = sources[:, 0].long(), sources[:, 1].long()
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    flat = (rows.clamp(0, height - 1) * width + cols.clamp(0, width - 1)).unsqueeze(1)
    if pathway.ndim == 2 and sources.device.type == "cpu":
        return _fields_on_one_map(pathway, flat.squeeze(1), inside)
    pathway = pathway.to(sources.device).expand(batch, height, width)
    frontier = torch.zeros(batch, height * width, dtype=torch.bool, device=sources.device)
    frontier.scatter_(1, flat, inside.unsqueeze(1))
    frontier = frontier.view(batch, height, width) & pathway
    dist = torch.full((batch, height, width), UNREACHABLE, dtype=torch.int32, device=sources.device)
    reached = frontier.clone()
    step = 0
    while frontier.any():
        dist.masked_fill_(frontier, step)
        frontier = _neighbours(frontier) & pathway & ~reached
        reached |= frontier
        step += 1
    return dist


def _fields_on_one_map(pathway: torch.Tensor, flat: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
    """``distance_fields`` on one map shared by every source, on the CPU: one breadth-first search a distinct
    source cell in C (``scipy.sparse.csgraph.shortest_path``, unweighted) over the pathway graph, instead of a
    wavefront over the whole batch that takes as many whole-map steps as the longest path (minutes on a
    256x256 site with long racks). The same lengths."""
    from scipy.sparse.csgraph import shortest_path

    height, width = pathway.shape
    walkable = pathway.cpu().numpy()
    graph = pathway_graph(pathway)
    valid = (inside & torch.from_numpy(walkable.reshape(-1))[flat]).numpy()
    dist = np.full((flat.numel(), height * width), UNREACHABLE, dtype=np.int32)
    if valid.any():
        starts, row_of = np.unique(flat.numpy()[valid], return_inverse=True)
        found = shortest_path(graph, method="D", directed=False, unweighted=True, indices=starts)
        lengths = np.where(np.isfinite(found), found, UNREACHABLE).astype(np.int32)
        dist[valid] = lengths[row_of]
    return torch.from_numpy(dist).view(-1, height, width)


def pathway_graph(pathway: torch.Tensor):
    """The pathway grid ``[H, W]`` as a sparse graph over its flat cells, each 4-neighbour step once (search it
    with ``directed=False``), kept for the maps of the last calls (a run's maps are few and fixed)."""
    height, width = pathway.shape
    return _pathway_graph(pathway.cpu().numpy().tobytes(), height, width)


@functools.lru_cache(maxsize=512)
def _pathway_graph(walkable: bytes, height: int, width: int):
    """``pathway_graph`` of a ``[H, W]`` bool array's bytes."""
    from scipy.sparse import coo_matrix

    grid = np.frombuffer(walkable, dtype=bool).reshape(height, width)
    cells = np.arange(height * width).reshape(height, width)
    down, right = grid[:-1] & grid[1:], grid[:, :-1] & grid[:, 1:]
    ends = (np.concatenate([cells[:-1][down], cells[:, :-1][right]]), np.concatenate([cells[1:][down], cells[:, 1:][right]]))
    return coo_matrix((np.ones(ends[0].size), ends), shape=(height * width,) * 2).tocsr()


def shortest_distances(layout: Layout, sources: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Exact path lengths in cells from each source to each of its targets.

    Args:
        layout: the map (its ``pathway`` grid is walked).
        sources: ``[B, 2]`` (row, col).
        targets: ``[B, K, 2]`` (row, col).

    Returns:
        ``[B, K]`` int64 path lengths; ``UNREACHABLE`` (-1) where no path exists.
    """
    return distances_on(layout.pathway, sources, targets)


def distances_on(pathway: torch.Tensor, sources: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """``shortest_distances`` for a bare pathway grid, ``[H, W]`` or one per source."""
    if sources.ndim != 2 or sources.shape[-1] != 2:
        raise ValueError(f"sources must be [B, 2] (row, col), got shape {tuple(sources.shape)}")
    if targets.ndim != 3 or targets.shape[-1] != 2 or targets.shape[0] != sources.shape[0]:
        raise ValueError(
            f"targets must be [B, K, 2] with B={sources.shape[0]}, got shape {tuple(targets.shape)}"
        )
    height, width = pathway.shape[-2:]
    fields = distance_fields(pathway, sources).view(sources.shape[0], -1)
    rows, cols = targets[..., 0].long(), targets[..., 1].long()
    inside = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    flat = rows.clamp(0, height - 1) * width + cols.clamp(0, width - 1)
    found = fields.gather(1, flat).long()
    return torch.where(inside, found, torch.full_like(found, UNREACHABLE))


def closest_mask(distances: torch.Tensor) -> torch.Tensor:
    """``[B, K]`` bool: the tasks at the minimum reachable distance (ties all count)."""
    reachable = distances != UNREACHABLE
    big = torch.iinfo(distances.dtype).max
    best = torch.where(reachable, distances, torch.full_like(distances, big)).min(-1, keepdim=True).values
    return reachable & (distances == best)


_TABLES: dict[int, tuple[Layout, torch.Tensor]] = {}
TABLE_MAX_CELLS = 64 * 64
"""The largest map (4,096 cells) whose all-pairs table the env and the benchmarks build: 32 MiB of int16."""


def distance_table(layout: Layout) -> torch.Tensor:
    """``[H*W, H*W]`` int16 all-pairs path lengths between cells (flat row-major
    indices; ``UNREACHABLE`` off the pathway), computed once per layout so that
    the env can score a replication with one gather. Meant for maps of at most ``TABLE_MAX_CELLS``."""
    cached = _TABLES.get(id(layout))
    if cached is not None and cached[0] is layout:
        return cached[1]
    height, width = layout.height, layout.width
    cells = torch.arange(height * width)
    sources = torch.stack((cells // width, cells % width), 1)
    table = torch.cat([distance_fields(layout.pathway, chunk).flatten(1) for chunk in sources.split(512)])
    table = table.to(torch.int16)
    _TABLES[id(layout)] = (layout, table)
    return table


_SHARED_ROWS: dict[tuple[int, int, bytes], DistanceRows] = {}


class DistanceRows:
    """Exact path lengths between flat cells of ``layout``, one BFS row per source cell, computed
    when first asked for and kept: ``rows[a]`` (``[H*W]`` int32; the grid is undirected, so it is also
    every cell's distance to ``a``) and ``rows[a, b]`` (an int), ``UNREACHABLE`` off the pathway. A shift asks for the rows of the few hundred cells its vehicles and tasks stand on,
    so a 63x161 site pays for those, not for the 10,143 x 10,143 table ``distance_table`` holds."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self._rows: dict[int, np.ndarray] = {}

    @classmethod
    def shared(cls, layout: Layout) -> DistanceRows:
        """The rows of ``layout``'s pathway, one set per process for every layout with the same
        pathway (a study runs hundreds of shifts on one map in each worker: each row is found once)."""
        key = (layout.height, layout.width, layout.pathway.numpy().tobytes())
        found = _SHARED_ROWS.get(key)
        if found is None:
            found = _SHARED_ROWS[key] = cls(layout)
        return found

    def row(self, cell: int):
        cell = int(cell)
        found = self._rows.get(cell)
        if found is None:
            source = torch.tensor([divmod(cell, self.layout.width)])
            found = self._rows[cell] = distance_fields(self.layout.pathway, source).flatten().numpy()
            found.setflags(write=False)  # shared by every site on this map (``shared``)
        return found

    def __getitem__(self, index):
        if isinstance(index, tuple):
            source, target = index
            return int(self.row(source)[int(target)])
        return self.row(index)


BASELINE_RULES = ("shortest_path", "rectilinear", "random")


def baseline_selection(
    rule: str,
    vehicle_position: torch.Tensor,
    task_positions: torch.Tensor,
    task_distances: torch.Tensor,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """``[B]`` task index chosen by a dispatching rule, on the same scenarios as the DQN.

    ``shortest_path``: the exact nearest task (the oracle; 100% within 0 ft by definition).
    ``rectilinear``: the smallest Manhattan distance, ignoring racks (a dispatcher
    without path planning). ``random``: uniform over the open tasks. Ties go to the
    lowest index.
    """
    if rule == "shortest_path":
        return task_distances.argmin(-1)
    if rule == "rectilinear":
        return (task_positions - vehicle_position.unsqueeze(1)).abs().sum(-1).argmin(-1)
    if rule == "random":
        batch, k = task_distances.shape
        return torch.randint(k, (batch,), generator=generator, device=task_distances.device)
    raise ValueError(f"unknown baseline rule {rule!r}; choose one of {', '.join(BASELINE_RULES)}")


def advantage_learning_values(q_star: torch.Tensor, alpha: float) -> torch.Tensor:
    """The fixed point of advantage learning (Bellemare et al., 2016) with coefficient ``alpha``
    for exact action values ``q_star`` ``[B, A]``: the best move keeps V* = max Q*, every other
    move's gap to it grows by 1 / (1 - alpha). With ``alpha`` 0 it is ``q_star`` itself."""
    if alpha == 0:
        return q_star
    best = q_star.max(1, keepdim=True).values
    return best - (best - q_star) / (1 - alpha)
