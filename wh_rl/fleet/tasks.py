"""A shift's tasks: drawn as a seeded Poisson stream, or read from a user's CSV file.

The draw for replication ``r`` depends only on ``shift.seed`` and ``r`` (its own
random stream), never on the rule, so every rule sees the same arrivals (common
random numbers).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.site import Site, check_cell
from wh_rl.warehouse.layout import Layout

COLUMNS = ("arrival_s", "pickup_row", "pickup_col", "dropoff_row", "dropoff_col")
OPTIONAL_COLUMNS = ("due_s", "priority")
ARRIVAL_STREAM = 0
"""The index of the arrivals' random stream (``np.random.default_rng([seed, r, stream])``)."""


@dataclass(frozen=True, slots=True)
class Task:
    """One transport: pick up at ``pickup``, deliver to ``dropoff`` (flat cells).
    ``priority``: higher is more urgent; ``due_s``: None when the task has no due time."""

    id: int
    arrival_s: float
    pickup: int
    dropoff: int
    priority: int = 0
    due_s: float | None = None


def draw_tasks(site: Site, shift: ShiftConfig, replication: int) -> list[Task]:
    """Replication ``replication``'s Poisson arrivals over ``shift.hours`` (a Poisson
    count, then uniform times: the same process as exponential gaps), in arrival order."""
    rng = np.random.default_rng([shift.seed, replication, ARRIVAL_STREAM])
    horizon = shift.hours * 3600.0
    count = int(rng.poisson(shift.arrivals_per_hour * shift.hours))
    arrivals = np.sort(rng.uniform(0.0, horizon, count))
    candidates = site.layout.task_candidate.flatten().nonzero().flatten().numpy()
    pickups = rng.choice(candidates, count)
    dropoffs = rng.choice(np.asarray(site.stations), count)
    shares = np.asarray(shift.priority_shares, dtype=float)
    priorities = rng.choice(len(shares), count, p=shares / shares.sum())
    due_after = shift.due_after_s
    return [Task(i, float(arrivals[i]), int(pickups[i]), int(dropoffs[i]), int(priorities[i]),
                 None if due_after is None else float(arrivals[i]) + float(due_after[priorities[i]]))
            for i in range(count)]


def read_tasks_csv(path: str | Path, layout: Layout) -> list[Task]:
    """The tasks of a CSV file with the header ``arrival_s,pickup_row,pickup_col,
    dropoff_row,dropoff_col`` and optional ``due_s,priority`` (blank: none, 0), rows in
    arrival order. Every fault raises ``ShiftError`` naming the file and the line."""
    path = Path(path)
    if not path.is_file():
        raise ShiftError(f"{path}: task file not found (shift.tasks)")
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.DictReader(stream)
        header = [name.strip() for name in reader.fieldnames or []]
        missing = [name for name in COLUMNS if name not in header]
        unknown = [name for name in header if name not in COLUMNS + OPTIONAL_COLUMNS]
        if missing or unknown:
            fault = f"missing {', '.join(missing)}" if missing else f"unknown column {unknown[0]!r}"
            raise ShiftError(f"{path}: line 1: the header needs {','.join(COLUMNS)} (optional: "
                             f"{','.join(OPTIONAL_COLUMNS)}); {fault}")
        reader.fieldnames = header
        tasks: list[Task] = []
        for row in reader:
            tasks.append(_task(row, len(tasks), f"{path}: line {reader.line_num}", layout,
                               tasks[-1].arrival_s if tasks else 0.0))
    if not tasks:
        raise ShiftError(f"{path}: no tasks (only a header)")
    return tasks


def _task(row: dict, index: int, where: str, layout: Layout, previous_s: float) -> Task:
    """One CSV row as a ``Task`` (``where``: file and line, for the errors)."""
    if None in row or None in row.values():
        raise ShiftError(f"{where}: expected one field per header column")
    values = {key: value.strip() for key, value in row.items()}

    def number(key: str, integer: bool = False):
        text = values.get(key, "")
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise ShiftError(f"{where}: {key}={text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(value) or value < 0:
            raise ShiftError(f"{where}: {key}={text!r} must be a finite number >= 0")
        return value

    arrival = number("arrival_s")
    if arrival < previous_s:
        raise ShiftError(f"{where}: arrival_s={arrival:g} is before the previous row's {previous_s:g} "
                         "(rows must be in arrival order)")
    pickup = check_cell(layout, number("pickup_row", True), number("pickup_col", True), f"{where}: pickup",
                        candidate=True)
    dropoff = check_cell(layout, number("dropoff_row", True), number("dropoff_col", True), f"{where}: drop-off")
    due = number("due_s") if values.get("due_s") else None
    if due is not None and due < arrival:
        raise ShiftError(f"{where}: due_s={due:g} is before its arrival_s={arrival:g}")
    priority = number("priority", True) if values.get("priority") else 0
    return Task(index, arrival, pickup, dropoff, priority, due)
