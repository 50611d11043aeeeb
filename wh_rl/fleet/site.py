"""The warehouse as a shift sees it: the map, its stations, the vehicles' start cells
and the exact path length between any two cells.

Cells are flat row-major indices (``row * width + col``) inside the simulation, and a
distance is one lookup in the BFS rows of ``wh_rl.warehouse.oracle.DistanceRows`` (computed per source
cell when first needed, so that a 63x161 site costs only the rows its shift uses).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.traffic import choose_homes, cut_off_cell
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.oracle import DistanceRows


@dataclass(frozen=True, eq=False)
class Site:
    """A validated map with its stations and start cells (flat indices)."""

    layout: Layout
    stations: tuple[int, ...]
    start_cells: tuple[int, ...]
    distance: DistanceRows
    """Exact path lengths in cells between flat cells: ``distance[a, b]``, ``distance[a]`` (-1 off the pathway)."""

    @property
    def width(self) -> int:
        return self.layout.width

    def rc(self, cell: int) -> tuple[int, int]:
        """(row, col) of a flat cell."""
        return divmod(int(cell), self.width)

    def rectilinear(self, a: int, b: int) -> int:
        """Manhattan distance between two flat cells, ignoring racks and walls."""
        (ra, ca), (rb, cb) = divmod(a, self.width), divmod(b, self.width)
        return abs(ra - rb) + abs(ca - cb)


def check_cell(layout: Layout, row: int, col: int, what: str, *, candidate: bool = False) -> int:
    """The flat index of (row, col), or ``ShiftError`` naming ``what`` when it lies
    outside the map, on a wall or rack, or (``candidate``) off the task candidates."""
    where = f"{what} ({row}, {col})"
    if not (0 <= row < layout.height and 0 <= col < layout.width):
        raise ShiftError(f"{where} is outside the {layout.height}x{layout.width} map of layout '{layout.name}'")
    if not bool(layout.pathway[row, col]):
        kind = "a storage rack" if bool(layout.storage[row, col]) else "a wall"
        raise ShiftError(f"{where} is {kind}, not a pathway cell of layout '{layout.name}'")
    if candidate and not bool(layout.task_candidate[row, col]):
        raise ShiftError(f"{where} is not a task candidate of layout '{layout.name}'")
    return row * layout.width + col


def _check_homes(layout: Layout, homes: tuple[int, ...], task_cells: set[int]) -> None:
    """With congestion a start cell is its vehicle's parking place: one vehicle a cell,
    never a task cell or station, and together they must not cut the pathway."""
    candidate = layout.task_candidate.flatten()
    for i, home in enumerate(homes):
        where = f"shift.start_cells[{i}] {divmod(home, layout.width)}"
        if home in homes[:i]:
            raise ShiftError(f"{where} is also vehicle {homes.index(home)}'s start cell; with shift.congestion=true "
                             "a cell holds one vehicle")
        if bool(candidate[home]) or home in task_cells:
            what = "a task candidate" if bool(candidate[home]) else "a station or task cell"
            raise ShiftError(f"{where} is {what}; with shift.congestion=true a vehicle parks at its start cell when "
                             "idle and would block the tasks there")
    lost = cut_off_cell(layout, set(homes))
    if lost is not None:
        raise ShiftError(f"shift.start_cells: vehicles parked at their start cells cut off the pathway cell "
                         f"{divmod(lost, layout.width)} (shift.congestion=true); move them off the aisles' only "
                         "way through, or set shift.congestion=false")


def layout_stations(path: str | None) -> list[list[int]] | None:
    """The ``stations`` list of a YAML map file (``layout.path``), if it has one."""
    if not path or Path(path).suffix not in (".yaml", ".yml") or not Path(path).is_file():
        return None
    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    return doc.get("stations") if isinstance(doc, dict) else None


def build_site(layout: Layout, shift: ShiftConfig, *, layout_path: str | None = None,
               need_stations: bool = True, task_cells: frozenset[int] = frozenset()) -> Site:
    """Validate the stations (``shift.stations``, else the map file's ``stations``) and
    the start cells; ``need_stations`` is false when the tasks bring their own drop-offs
    (``task_cells``: their pickups and drop-offs, where no vehicle may park)."""
    key, stations = "shift.stations", shift.stations
    if stations is None:
        key, stations = f"{layout_path}: stations", layout_stations(layout_path)
    if not stations and need_stations:
        raise ShiftError(f"shift.stations: layout '{layout.name}' has no stations; give at least one drop-off "
                         "cell, e.g. shift.stations=[[row,col]]")
    station_cells = tuple(check_cell(layout, *cell, f"{key}[{i}]") for i, cell in enumerate(stations or []))
    if shift.start_cells is None:
        if not station_cells:
            raise ShiftError("shift.start_cells: give the vehicles' start cells (there are no stations to start at)")
        if shift.congestion:
            starts = tuple(choose_homes(layout, shift.vehicles, station_cells, set(station_cells) | task_cells))
            if len(starts) < shift.vehicles:
                raise ShiftError(
                    f"shift.vehicles={shift.vehicles}: with shift.congestion=true each vehicle parks on a cell of its "
                    f"own, off the task candidates and stations and off every aisle's only way through, and layout "
                    f"'{layout.name}' has room for {len(starts)}; lower shift.vehicles, give shift.start_cells or set "
                    "shift.congestion=false")
        else:
            starts = tuple(station_cells[v % len(station_cells)] for v in range(shift.vehicles))
    else:
        if len(shift.start_cells) < shift.vehicles:
            raise ShiftError(f"shift.start_cells: {len(shift.start_cells)} cells for shift.vehicles={shift.vehicles} "
                             "(give at least one per vehicle)")
        starts = tuple(check_cell(layout, *cell, f"shift.start_cells[{i}]")
                       for i, cell in enumerate(shift.start_cells[:shift.vehicles]))
        if shift.congestion:
            _check_homes(layout, starts, set(station_cells) | task_cells)
    return Site(layout, station_cells, starts, DistanceRows.shared(layout))
