"""Warehouse maps: parse the ASCII legend, validate, and expose boolean grids.

Legend (one character a cell): ``#`` wall, ``S`` storage rack, ``.`` pathway,
``T`` pathway cell marked as a task candidate. A map without any ``T`` takes as
task candidates the pathway cells 4-adjacent to a storage cell.

Where a map comes from (a group option, a file, a generator, a config node) is
``wh_rl.warehouse.maps``; this module is the format itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from wh_rl.common.errors import UserError
from wh_rl.config import MAX_SIDE

WALL, STORAGE, PATHWAY, TASK = "#", "S", ".", "T"
LEGEND = {WALL, STORAGE, PATHWAY, TASK}
DEFAULT_CELL_FT = 5.0


class LayoutError(UserError, ValueError):
    """A map that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True, eq=False)
class Layout:
    """A validated warehouse map.

    ``obstacle``, ``pathway``, ``task_candidate`` and ``storage`` are boolean
    ``[height, width]`` tensors (CPU); rows run top to bottom, columns left to right.
    """

    name: str
    source: str
    rows: tuple[str, ...]
    cell_ft: float
    obstacle: torch.Tensor
    storage: torch.Tensor
    pathway: torch.Tensor
    task_candidate: torch.Tensor

    @property
    def height(self) -> int:
        return len(self.rows)

    @property
    def width(self) -> int:
        return len(self.rows[0])

    @property
    def num_task_candidates(self) -> int:
        return int(self.task_candidate.sum())

    @property
    def num_pathway_cells(self) -> int:
        return int(self.pathway.sum())

    @property
    def ascii_map(self) -> str:
        return "\n".join(self.rows)

    def check_task_count(self, task_count: int) -> None:
        """Raise ``LayoutError`` unless ``task_count`` tasks can always be placed.

        The vehicle may start on a candidate, which then cannot hold a task, so
        the map needs strictly more candidates than tasks.
        """
        if task_count < 1:
            raise LayoutError(f"{self.source}: task_count={task_count} must be at least 1")
        if self.num_task_candidates <= task_count:
            raise LayoutError(
                f"{self.source}: task_count={task_count} needs more than {task_count} task "
                f"candidates, but layout '{self.name}' has {self.num_task_candidates}"
            )

    def __repr__(self) -> str:
        return (
            f"Layout(name={self.name!r}, {self.height}x{self.width}, "
            f"pathway={self.num_pathway_cells}, task_candidates={self.num_task_candidates}, "
            f"cell_ft={self.cell_ft})"
        )


def parse_layout(
    ascii_map: str,
    *,
    name: str,
    cell_ft: float = DEFAULT_CELL_FT,
    source: str | None = None,
) -> Layout:
    """Validate an ASCII map and build its ``Layout``.

    Raises ``LayoutError`` for an empty map, ragged rows, unknown characters, a
    map larger than ``MAX_SIDE``, no pathway cell, no task candidate, a
    non-positive ``cell_ft`` or pathway cells that cannot all reach each other.
    """
    source = source or f"layout '{name}'"
    rows = [line.rstrip("\r") for line in ascii_map.strip("\n").split("\n")]
    rows = [row.rstrip() for row in rows]
    if not any(rows):
        raise LayoutError(f"{source}: the map is empty")
    width = len(rows[0])
    for r, row in enumerate(rows):
        if len(row) != width:
            raise LayoutError(
                f"{source}: row {r} has {len(row)} cells but row 0 has {width} (ragged map)"
            )
        for c, ch in enumerate(row):
            if ch not in LEGEND:
                raise LayoutError(
                    f"{source}: unknown character {ch!r} at row {r}, column {c} "
                    f"(legend: '#' wall, 'S' storage, '.' pathway, 'T' task candidate)"
                )
    if len(rows) > MAX_SIDE or width > MAX_SIDE:
        raise LayoutError(
            f"{source}: the map is {len(rows)}x{width} cells; at most {MAX_SIDE}x{MAX_SIDE} is supported"
        )
    try:
        cell_ft = float(cell_ft)
    except (TypeError, ValueError):
        raise LayoutError(f"{source}: cell_ft={cell_ft!r} is not a number") from None
    if not cell_ft > 0:
        raise LayoutError(f"{source}: cell_ft={cell_ft} must be positive")

    chars = torch.tensor([[ord(ch) for ch in row] for row in rows], dtype=torch.int32)
    wall = chars == ord(WALL)
    storage = chars == ord(STORAGE)
    marked = chars == ord(TASK)
    pathway = (chars == ord(PATHWAY)) | marked
    if not pathway.any():
        raise LayoutError(f"{source}: the map has no pathway cell ('.' or 'T')")
    task_candidate = marked if marked.any() else pathway & _adjacent_to(storage)
    if not task_candidate.any():
        raise LayoutError(
            f"{source}: the map has no task candidate (no 'T' and no pathway cell next to storage 'S')"
        )
    _check_connected(pathway, source)
    return Layout(
        name=name,
        source=source,
        rows=tuple(rows),
        cell_ft=cell_ft,
        obstacle=wall | storage,
        storage=storage,
        pathway=pathway,
        task_candidate=task_candidate,
    )


def _adjacent_to(mask: torch.Tensor) -> torch.Tensor:
    """Cells 4-adjacent to any cell of ``mask``."""
    padded = torch.nn.functional.pad(mask, (1, 1, 1, 1))
    return padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]


def _check_connected(pathway: torch.Tensor, source: str) -> None:
    """Every pathway cell must reach every other (so every start reaches every task)."""
    reached = torch.zeros_like(pathway)
    first = pathway.flatten().nonzero()[0, 0]
    reached.view(-1)[first] = True
    while True:
        grown = (reached | _adjacent_to(reached)) & pathway
        if torch.equal(grown, reached):
            break
        reached = grown
    cut_off = pathway & ~reached
    if cut_off.any():
        r, c = (int(v) for v in cut_off.nonzero()[0])
        r0, c0 = divmod(int(first), pathway.shape[1])
        raise LayoutError(
            f"{source}: pathway cell at row {r}, column {c} cannot reach the pathway cell at "
            f"row {r0}, column {c0} ({int(cut_off.sum())} cells are cut off: the map is disconnected)"
        )
