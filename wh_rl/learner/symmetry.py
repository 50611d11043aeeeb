"""The 8 rotations and reflections of a grid map, with the moves they permute (``buffer.augment``).

A warehouse seen rotated or mirrored is another valid warehouse, and the nearest task is the
nearest task in it: a transition ``(s, a, r, s')`` maps to ``(g s, π_g(a), r, g s')`` for each
of the 8 symmetries ``g`` of the square (``π_g`` permutes the four moves as ``g`` turns them).
Replay batches augmented so teach a network that is not equivariant by construction what one
that is (``wh_rl.learner.planner`` with a 1x1 encoder) knows already.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from wh_rl.warehouse.env import MOVES

COUNT = 8
"""Symmetry ``g``: mirror left-right when ``g >= 4``, then turn ``g % 4`` quarter turns
counter-clockwise (``torch.rot90``). ``g = 0`` is the identity."""

GRID_KEYS = ("observation",)
MASK_KEYS = ("action_mask", "exploration_mask")


def transform_grid(grid: torch.Tensor, g: int) -> torch.Tensor:
    """``grid`` ``[..., H, W]`` under symmetry ``g`` (``[..., W, H]`` after an odd number of turns)."""
    if g >= 4:
        grid = grid.flip(-1)
    return torch.rot90(grid, g % 4, dims=(-2, -1))


def action_permutation(g: int) -> torch.Tensor:
    """``[4]``: move ``a`` becomes move ``perm[a]`` under symmetry ``g`` (found by moving a marker
    on a 3x3 probe and seeing where the symmetry puts it)."""
    perm = []
    for dr, dc in MOVES:
        probe = torch.zeros(3, 3)
        probe[1 + dr, 1 + dc] = 1
        r, c = (int(i) for i in transform_grid(probe, g).nonzero()[0])
        perm.append(MOVES.index((r - 1, c - 1)))
    return torch.tensor(perm)


def transform_batch(batch: TensorDictBase, g: int) -> TensorDictBase:
    """A replay batch (flat ``[N]``) under symmetry ``g``: its observation planes (now and next) turned,
    its action and move masks permuted. Other keys (rewards, flags, counters) are unchanged; positions
    are not kept consistent (the loss never reads them)."""
    perm = action_permutation(g).to(batch.device)
    out = batch.clone(False)
    for prefix in ((), ("next",)):
        for key in GRID_KEYS:
            if prefix + (key,) in batch.keys(True):
                out.set(prefix + (key,), transform_grid(batch.get(prefix + (key,)), g))
        for key in MASK_KEYS:
            if prefix + (key,) in batch.keys(True):
                mask = batch.get(prefix + (key,))
                out.set(prefix + (key,), torch.zeros_like(mask).index_copy_(-1, perm, mask))
    if "action" in batch.keys():
        out.set("action", perm[batch.get("action")])
    return out


def augment(batch: TensorDictBase, generator: torch.Generator | None = None) -> TensorDictBase:
    """``batch`` under one symmetry drawn uniformly from the 8 (one per batch: an odd number of turns
    swaps height and width, so the rows of one batch share it)."""
    g = int(torch.randint(COUNT, (1,), generator=generator))
    return transform_batch(batch, g)
