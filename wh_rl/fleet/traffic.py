"""Vehicles that block each other (``shift.congestion=true``): cooperative A* over a
reservation table (Silver, "Cooperative Pathfinding", AIIDE 2005).

Time runs in ticks of ``shift.cell_seconds`` (a vehicle moves one cell a tick or waits);
loading and unloading take ``ceil(seconds / cell_seconds)`` ticks. A cell holds one
vehicle a tick, and two vehicles never swap cells between two ticks. When a vehicle is
given a task it plans its whole trip at once as a path in space and time (to the
pickup, loading, to the drop-off, unloading, back to its home cell), around every path
already reserved, and reserves it: vehicles planned earlier have the right of way.
The heuristic is the exact path length that ignores the other vehicles
(``wh_rl.warehouse.oracle.DistanceRows``), the "true distance" heuristic of the paper. The search
runs over safe intervals (SIPP, Phillips and Likhachev 2011) instead of single ticks:
the same optimal plans, and a vehicle queueing at a station costs a state, not a state a
tick (4-5x fewer expansions at 10 vehicles on the paper map).

Each vehicle has a home (its start cell), where it parks when it has nothing to do;
a home is its owner's alone at all times. Homes are never task cells or stations, and
the pathway without them stays connected (``check_homes``, ``choose_homes``).

Why nothing deadlocks: every reservation but a home ends. A vehicle at home can wait
there until every other reserved path has ended and then drive where it must (the
pathway without the homes is connected), so a plan from home always exists (the last
safe interval of every cell runs forever, and the search is complete). A vehicle given its next task on the way home plans from where it is,
and if that fails within ``EN_ROUTE_BUDGET`` expansions it plans from its home, once
its reserved path has brought it there.
"""

from __future__ import annotations

import bisect
import heapq
import math
from dataclasses import dataclass

import numpy as np

from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.oracle import DistanceRows

LOOK_AHEAD_TICKS = 60
"""How far ahead ``Traffic.reserved_near`` counts the reservations near a cell: a minute at 1 s a cell."""
EN_ROUTE_BUDGET = 20_000
"""A* expansions a plan from a vehicle on its way home may take before it plans from its home instead."""

FORGET_EVERY = 256
"""How many ticks pass between two sweeps of the reservations already in the past (``Traffic._forget``)."""

_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))
_FOREVER = 1 << 62


def ticks(seconds: float, cell_seconds: float) -> int:
    """The first whole tick at or after ``seconds`` (a float's rounding below a tick forgiven)."""
    return math.ceil(seconds / cell_seconds - 1e-9)


def _neighbours(layout: Layout) -> list[tuple[int, ...]]:
    """The pathway cells next to each flat cell (empty off the pathway)."""
    pathway = layout.pathway.numpy()
    height, width = pathway.shape
    out: list[tuple[int, ...]] = []
    for row in range(height):
        for col in range(width):
            out.append(tuple((row + dr) * width + col + dc for dr, dc in _MOVES
                             if pathway[row, col] and 0 <= row + dr < height and 0 <= col + dc < width
                             and pathway[row + dr, col + dc]))
    return out


def cut_off_cell(layout: Layout, homes: set[int]) -> int | None:
    """A pathway cell outside ``homes`` that the others cannot reach once vehicles park on
    ``homes``, or a home with no such cell beside it; None when the pathway stays whole."""
    neighbours = _neighbours(layout)
    rest = [cell for cell in range(len(neighbours)) if neighbours[cell] and cell not in homes]
    if not rest:
        return min(homes) if homes else None
    seen, stack = {rest[0]}, [rest[0]]
    while stack:
        for nxt in neighbours[stack.pop()]:
            if nxt not in homes and nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    lost = [cell for cell in rest if cell not in seen]
    lost += [home for home in sorted(homes) if not any(n not in homes for n in neighbours[home])]
    return lost[0] if lost else None


def choose_homes(layout: Layout, count: int, near: tuple[int, ...], avoid: set[int]) -> list[int]:
    """``count`` home cells, none in ``avoid`` (task cells, stations) nor a task candidate,
    each parking a vehicle without cutting the pathway: a cell is taken when its free
    neighbours stay linked inside its 3x3 window (any path through it can go round it),
    or else when the whole pathway stays linked without it (``cut_off_cell``), and never
    when it would leave a home beside it with no free neighbour.
    Cells with fewer than four pathway neighbours (along a wall, out of the aisles' middle)
    first, then the nearest to ``near`` (the stations). Fewer when the map has no room."""
    neighbours = _neighbours(layout)
    width = layout.width
    candidate = layout.task_candidate.flatten().numpy()
    rows = DistanceRows.shared(layout)
    to_station = np.min(np.stack([rows[cell] for cell in near]), axis=0)
    order = sorted((cell for cell in range(len(neighbours)) if neighbours[cell] and cell not in avoid
                    and not candidate[cell]), key=lambda cell: (len(neighbours[cell]) == 4, int(to_station[cell]), cell))
    homes: set[int] = set()
    chosen: list[int] = []
    for cell in order:
        if len(chosen) == count:
            break
        free = [n for n in neighbours[cell] if n not in homes]
        boxed_in = any(all(m in homes or m == cell for m in neighbours[n]) for n in neighbours[cell] if n in homes)
        if free and not boxed_in and (_linked_around(cell, free, neighbours, homes, width)
                     or cut_off_cell(layout, homes | {cell}) is None):
            homes.add(cell)
            chosen.append(cell)
    return chosen


def _linked_around(cell: int, free: list[int], neighbours, homes: set[int], width: int) -> bool:
    """Whether ``free`` (the cell's neighbours without a home) reach each other through
    free pathway cells of the 3x3 window round ``cell``, not through it."""
    row, col = divmod(cell, width)
    window = {n for r in (row - 1, row, row + 1) for n in range(r * width + col - 1, r * width + col + 2)
              if divmod(n, width)[0] == r}
    seen, stack = {free[0]}, [free[0]]
    while stack:
        for nxt in neighbours[stack.pop()]:
            if nxt in window and nxt != cell and nxt not in homes and nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return all(n in seen for n in free)


@dataclass(frozen=True, slots=True)
class Trip:
    """A planned trip in ticks: it sets off at ``start_tick``, reaches the pickup at
    ``pickup_tick``, finishes unloading at ``done_tick``; the cells it moves empty and
    loaded, and ``blocked_ticks``: how much longer it takes than it would alone."""

    start_tick: int
    pickup_tick: int
    done_tick: int
    empty_cells: int
    loaded_cells: int
    blocked_ticks: int


class Traffic:
    """The fleet's reserved paths, and the planner that adds one (see the module)."""

    def __init__(self, layout: Layout, homes: tuple[int, ...], distance: DistanceRows, load_ticks: int,
                 unload_ticks: int):
        self.neighbours = _neighbours(layout)
        self.homes = homes
        self.owner = {home: vehicle for vehicle, home in enumerate(homes)}
        self.distance = distance
        self.load_ticks, self.unload_ticks = load_ticks, unload_ticks
        self.cells = len(self.neighbours)
        self.table: dict[int, int] = {}  # tick * cells + cell -> the vehicle holding it
        self.reserved: dict[int, list[int]] = {}  # cell -> the ticks it is reserved, sorted
        self.forgotten = 0
        """Reservations before this tick are dropped (``_forget``): no plan starts before it."""
        self.paths: list[tuple[int, list[int]]] = [(0, [home]) for home in homes]
        """Each vehicle's reserved path: (its first tick, a cell per tick); it stays on the last cell (its home)."""
        self.tracks: list[list[tuple[int, list[int]]]] = [[path] for path in self.paths]
        """Every path each vehicle drove, each cut where the next begins (for the trace and the tests)."""
        self.expansions = 0

    def reserved_near(self, cells, tick: int, look_ahead: int = LOOK_AHEAD_TICKS, radius: int = 2) -> np.ndarray:
        """Per cell of ``cells``: the reservations of the ticks after ``tick`` (up to ``look_ahead`` of them)
        on cells within ``radius`` steps of it, per tick of look-ahead: the traffic already on its way there."""
        held = {cell: count for cell, ticks in self.reserved.items()
                if (count := bisect.bisect_right(ticks, tick + look_ahead) - bisect.bisect_right(ticks, tick))}
        if not held:
            return np.zeros(len(cells))
        where, count = np.fromiter(held, dtype=np.int64), np.fromiter(held.values(), dtype=np.int64)
        return np.array([count[self.distance[c][where] <= radius].sum() for c in cells]) / look_ahead

    def position(self, vehicle: int, tick: int) -> int:
        start, cells = self.paths[vehicle]
        return cells[min(max(tick - start, 0), len(cells) - 1)]

    def plan(self, vehicle: int, now_s: float, cell_seconds: float, pickup: int, dropoff: int) -> Trip:
        """Plan, reserve and return ``vehicle``'s trip to ``pickup`` and ``dropoff``, setting
        off at the first tick from ``now_s``."""
        start_tick = ticks(now_s, cell_seconds)
        self._forget(start_tick)
        cell = self.position(vehicle, start_tick)
        old_start, old_cells = self.paths[vehicle]
        self._release(vehicle)
        home = self.homes[vehicle]
        at_home = cell == home
        found = self._search(vehicle, cell, start_tick, pickup, dropoff, None if at_home else EN_ROUTE_BUDGET)
        if found is None:  # drive home as reserved, and plan from there
            arrive = old_start + len(old_cells) - 1
            prefix = old_cells[start_tick - old_start:]
            self._reserve(vehicle, start_tick, prefix)
            found = self._search(vehicle, home, arrive, pickup, dropoff, None)
            self._release(vehicle)
            if found is None:
                raise RuntimeError(f"vehicle {vehicle}: no plan from its home (a bug: a plan from home always exists)")
            cells, pickup_at, done_at = found
            wait = len(prefix) - 1
            found = prefix[:-1] + cells, pickup_at + wait, done_at + wait
        cells, pickup_at, done_at = found
        self._reserve(vehicle, start_tick, cells)
        self.tracks[vehicle][-1] = (old_start, old_cells[:start_tick - old_start + 1])
        self.tracks[vehicle].append((start_tick, cells))
        pickup_tick, done_tick = start_tick + pickup_at, start_tick + done_at
        alone = int(self.distance[cell, pickup]) + self.load_ticks + int(self.distance[pickup, dropoff]) + \
            self.unload_ticks
        moves = [a != b for a, b in zip(cells, cells[1:])]
        return Trip(start_tick, pickup_tick, done_tick, sum(moves[:pickup_at]),
                    sum(moves[pickup_at + self.load_ticks:done_at - self.unload_ticks]), done_at - alone)

    def _forget(self, tick: int) -> None:
        """Drop the reservations before ``tick`` (every ``FORGET_EVERY`` ticks): plans start at the current
        tick or later and never look back, so the past only slows the search's interval lookups."""
        if tick - self.forgotten < FORGET_EVERY:
            return
        self.forgotten, first = tick, tick * self.cells
        self.table = {key: vehicle for key, vehicle in self.table.items() if key >= first}
        for held in self.reserved.values():
            del held[:bisect.bisect_left(held, tick)]

    def _release(self, vehicle: int) -> None:
        start, cells = self.paths[vehicle]
        for k, cell in enumerate(cells):
            key = (start + k) * self.cells + cell
            if self.table.get(key) == vehicle:
                del self.table[key]
                held = self.reserved[cell]
                del held[bisect.bisect_left(held, start + k)]

    def _reserve(self, vehicle: int, start: int, cells: list[int]) -> None:
        for k, cell in enumerate(cells):
            self.table[(start + k) * self.cells + cell] = vehicle
            bisect.insort(self.reserved.setdefault(cell, []), start + k)
        self.paths[vehicle] = (start, cells)

    def _search(self, vehicle: int, cell: int, start: int, pickup: int, dropoff: int, budget: int | None):
        """Safe-interval path planning (SIPP; Phillips and Likhachev, ICRA 2011) over
        (cell, safe interval, leg): leg 0 to the pickup, 1 to the drop-off, 2 home. A safe
        interval is a run of ticks in which no other vehicle holds the cell; the earliest
        arrival in it is all that matters (waiting is free within it), so a vehicle that
        waits long costs one state, not one a tick. Returns (a cell per tick from ``start``
        to home, the pickup tick and the done tick, both counted from ``start``), or None
        (``budget`` expansions spent)."""
        table, owner, neighbours, reserved, width = self.table, self.owner, self.neighbours, self.reserved, self.cells
        home = self.homes[vehicle]
        rows = [self.distance[goal].tolist() for goal in (pickup, dropoff, home)]
        services = (self.load_ticks, self.unload_ticks)
        tails = (services[0] + rows[1][pickup] + services[1] + rows[2][dropoff], services[1] + rows[2][dropoff], 0)
        togo = [[left + tail for left in row] for row, tail in zip(rows, tails)]  # per leg: ticks to home alone
        goals = (pickup, dropoff, home)
        empty: list[int] = []
        # A state (cell, safe interval, leg) is one int ordered as the tuple, so ties in the heap break as they would
        # on the tuple; heap entries carry its parts.
        first_index = bisect.bisect_right(reserved.get(cell, empty), start)
        first = (cell << 34) | (first_index << 2)
        arrival = {first: start}
        parent: dict[int, int | None] = {first: None}
        heap = [(start + togo[0][cell], -start, first, cell, first_index, 0)]
        closed: set[int] = set()
        expanded = 0
        pop, push = heapq.heappop, heapq.heappush
        while heap:
            _, minus_t, key, at, index, leg = pop(heap)
            if key in closed:
                continue
            closed.add(key)
            t = -minus_t
            expanded += 1
            if budget is not None and expanded > budget:
                break
            if leg == 2 and at == home:
                self.expansions += expanded
                return self._unwind(key, parent, arrival, start)
            ticks = reserved.get(at, empty)
            last = ticks[index] - 1 if index < len(ticks) else _FOREVER  # it may stay here until then
            successors = []
            if leg < 2 and at == goals[leg] and t + services[leg] <= last:
                successors.append((at, index, leg + 1, t + services[leg]))
            step, stay = t + 1, last + 1  # the next tick; the last tick it can arrive next door
            for nxt in neighbours[at]:
                if owner.get(nxt, vehicle) != vehicle:
                    continue  # another vehicle's home
                ahead = reserved.get(nxt)
                if not ahead:  # free for ever from now: one interval, entered at the next tick
                    successors.append((nxt, 0, leg, step))
                    continue
                held = len(ahead)
                i = bisect.bisect_right(ahead, step)  # the interval of nxt that holds (or follows) the next tick
                arrive = ahead[i - 1] + 1 if i and ahead[i - 1] == step else step
                while arrive <= stay:  # else it cannot stay here that long
                    limit = ahead[i] - 1 if i < held else _FOREVER
                    if limit > stay:
                        limit = stay
                    while arrive <= limit and (oncoming := table.get((arrive - 1) * width + nxt)) is not None and \
                            table.get(arrive * width + at) == oncoming:
                        arrive += 1  # the vehicle there would come the other way: a swap
                    if arrive <= limit:
                        successors.append((nxt, i, leg, arrive))
                    if i >= held:
                        break
                    arrive = ahead[i] + 1
                    i += 1
            for c, i, leg_of, when in successors:
                successor = (c << 34) | (i << 2) | leg_of
                if successor not in closed and when < arrival.get(successor, _FOREVER):
                    arrival[successor] = when
                    parent[successor] = key
                    push(heap, (when + togo[leg_of][c], -when, successor, c, i, leg_of))
        self.expansions += expanded
        return None

    def _unwind(self, key, parent, arrival, start: int) -> tuple[list[int], int, int]:
        """The cells tick by tick along the states that led to ``key`` (it waits at each cell
        until it moves on), and the ticks it reached the pickup and finished unloading."""
        states = []
        while key is not None:
            states.append((key >> 34, arrival[key], key & 3))
            key = parent[key]
        states.reverse()
        cells: list[int] = []
        reached = {}  # leg -> the tick (from start) it reached its goal
        for (at, t, leg), (_, t_next, leg_next) in zip(states, states[1:]):
            cells.extend([at] * (t_next - t))
            if leg_next != leg:
                reached[leg] = t - start
        cells.append(states[-1][0])
        return cells, reached[0], reached[1] + self.unload_ticks
