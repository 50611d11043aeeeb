"""Exact shortest paths: hand-made answers and a brute-force BFS on random maps."""

from __future__ import annotations

from collections import deque

import torch

from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.oracle import UNREACHABLE, closest_mask, distance_fields, distances_on, shortest_distances


def brute_force(pathway: torch.Tensor, source, target) -> int:
    height, width = pathway.shape
    if not (pathway[source] and pathway[target]):
        return UNREACHABLE
    seen = {source: 0}
    queue = deque([source])
    while queue:
        r, c = queue.popleft()
        if (r, c) == target:
            return seen[(r, c)]
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < height and 0 <= nc < width and pathway[nr, nc] and (nr, nc) not in seen:
                seen[(nr, nc)] = seen[(r, c)] + 1
                queue.append((nr, nc))
    return UNREACHABLE


def test_paper_layout_known_distances():
    layout = load_layout("paper")
    sources = torch.tensor([[1, 1], [10, 1], [10, 4], [3, 2]])
    targets = torch.tensor(
        [
            [[1, 24], [24, 24], [1, 1]],  # along the top aisle; the far corner; itself
            [[10, 4], [10, 24], [22, 2]],  # over a rack: up around row 3 or down around row 22
            [[10, 5], [10, 8], [3, 3]],  # the same aisle; the next aisle; above the rack
            [[22, 2], [22, 3], [0, 0]],  # past the rack column; a wall cell
        ]
    )
    # Racks fill columns 2-3, 6-7, ... on rows 4-21; crossing one means going round row 3 or 22.
    expected = torch.tensor(
        [
            [23, 23 + 23, 0],
            [7 + 3 + 7, 7 + 23 + 7, 12 + 1],  # (10,1): up to row 3, across, back down
            [1, 7 + 4 + 7, 7 + 1],
            [1 + 19 + 1, 1 + 19 + 2, UNREACHABLE],  # (3,2): left to column 1, down, right
        ]
    )
    assert torch.equal(shortest_distances(layout, sources, targets), expected)


def test_random_maps_match_brute_force():
    gen = torch.Generator().manual_seed(1234)
    cases = 0
    for _ in range(40):
        height, width = (int(v) for v in torch.randint(3, 12, (2,), generator=gen))
        pathway = torch.rand(height, width, generator=gen) > 0.3
        batch, k = 8, 3
        sources = torch.stack(
            (torch.randint(0, height, (batch,), generator=gen), torch.randint(0, width, (batch,), generator=gen)), 1
        )
        targets = torch.stack(
            (
                torch.randint(0, height, (batch, k), generator=gen),
                torch.randint(0, width, (batch, k), generator=gen),
            ),
            -1,
        )
        got = distances_on(pathway, sources, targets)
        # one map shared by every source is searched by scipy, one map a source by the wavefront: the same
        fields = distance_fields(pathway, sources)
        assert fields.dtype == torch.int32 and torch.equal(fields, distance_fields(pathway.expand(batch, -1, -1), sources))
        for b in range(batch):
            for j in range(k):
                want = brute_force(pathway, tuple(sources[b].tolist()), tuple(targets[b, j].tolist()))
                assert int(got[b, j]) == want, (pathway, sources[b], targets[b, j])
                cases += 1
    assert cases == 960


def test_one_map_per_source():
    open_map = torch.ones(3, 3, dtype=torch.bool)
    wall = open_map.clone()
    wall[1, :2] = False  # (0,0) -> (2,0) must go round through column 2
    pathways = torch.stack((open_map, wall))
    sources = torch.tensor([[0, 0], [0, 0]])
    targets = torch.tensor([[[2, 0]], [[2, 0]]])
    assert distances_on(pathways, sources, targets).tolist() == [[2], [6]]


def test_out_of_grid_is_unreachable():
    pathway = torch.ones(3, 3, dtype=torch.bool)
    got = distances_on(pathway, torch.tensor([[0, 0], [5, 0]]), torch.tensor([[[0, 3]], [[0, 0]]]))
    assert got.tolist() == [[UNREACHABLE], [UNREACHABLE]]


def test_closest_mask_counts_ties():
    distances = torch.tensor([[3, 1, 1, 4], [2, UNREACHABLE, 5, 7], [UNREACHABLE, 9, 9, 9]])
    assert closest_mask(distances).tolist() == [
        [False, True, True, False],
        [True, False, False, False],
        [False, True, True, True],
    ]
