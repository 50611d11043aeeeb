"""A simulated shift in MCAP, for Foxglove (``shift.trace=true``).

The conventions of ``wh_rl.traces``: Foxglove's own messages through foxglove-sdk
(``wh_rl.traces.scene``: one frame ``map`` in the display frame ``map_center``, one cell =
1 m), our own records as JSON, integer nanoseconds of simulated time from the shift's
start. Topics:

* ``/layout`` ``foxglove.Grid``: the map, once at time 0;
* ``/tf`` ``foxglove.FrameTransform``: ``map`` in ``map_center`` (the map's centre), once at time 0;
* ``/scene`` ``foxglove.SceneUpdate`` every ``shift.trace_step_s``: each vehicle as
  its own entity ``vehicle-<i>`` (blue when empty, red when loaded, orange and
  labelled ``blocked`` while another vehicle holds it up on a trip: it waits or backs
  off instead of closing in; labelled with its task), the tasks waiting for pickup as entity ``tasks`` (coloured by priority class,
  labelled ``T<id>`` and the claiming vehicle), the stations as entity ``stations``;
* ``/log`` ``foxglove.Log``: one line per dispatch decision, the rule's choice beside
  the exact-path choice (a warning where the rule's is farther);
* ``/wh_rl/shift`` (``wh_rl.ShiftStatus``): open tasks, busy vehicles, blocked
  vehicles and deliveries so far at every scene, for the Plot panel.

With congestion (``shift.congestion=true``) the vehicles are where their reserved
paths put them (``ShiftRecord.tracks``), idle ones on their way home included.

Open it with the layout ``conf/foxglove/wh_rl_shift_layout.json``. The file is
written to ``<path>.partial`` and renamed when finished (``wh_rl.traces.sink``; an interrupted
write is finished too, its status in ``wh_rl.end``). With ``trace.live=true`` the same messages
are served live (``serve_shift``, ``wh_rl.traces.live``), paced at ``trace.speed`` simulated
seconds per wall-clock second, the map sent again every second for a client that joins late.
"""

from __future__ import annotations

import bisect
import time
from pathlib import Path

from foxglove.channels import FrameTransformChannel, GridChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import Color

from wh_rl.config.fleet import SimulateConfig
from wh_rl.fleet.shift import Delivery, ShiftRecord
from wh_rl.fleet.site import Site
from wh_rl.traces.scene import MapGeometry, cube, entity, label, log, scene
from wh_rl.traces.sink import TraceSink, end_status
from wh_rl.traces.spec import (
    CONFIG_RECORD,
    LAYOUT_RECORD,
    TRANSFORM_TOPIC,
    WRITER,
    compact_json,
    config_json,
    layout_record,
    object_schema,
)

SHIFT_RECORD = "wh_rl.shift"
LAYOUT_TOPIC, SCENE_TOPIC, LOG_TOPIC, STATUS_TOPIC = "/layout", "/scene", "/log", "/wh_rl/shift"
_NUMBER, _INTEGER = {"type": "number"}, {"type": "integer"}
STATUS_SCHEMA = object_schema("wh_rl.ShiftStatus", {
    "time_s": _NUMBER, "open_tasks": _INTEGER, "busy_vehicles": _INTEGER, "blocked_vehicles": _INTEGER,
    "delivered": _INTEGER})
CHANNELS = {LAYOUT_TOPIC: GridChannel, TRANSFORM_TOPIC: FrameTransformChannel, SCENE_TOPIC: SceneUpdateChannel,
            LOG_TOPIC: LogChannel, STATUS_TOPIC: STATUS_SCHEMA}
TOPIC_SCHEMAS = {LAYOUT_TOPIC: "foxglove.Grid", TRANSFORM_TOPIC: "foxglove.FrameTransform",
                 SCENE_TOPIC: "foxglove.SceneUpdate", LOG_TOPIC: "foxglove.Log", STATUS_TOPIC: "wh_rl.ShiftStatus"}

_EMPTY_COLOR = Color(r=0.1, g=0.35, b=0.9, a=1.0)
_LOADED_COLOR = Color(r=0.85, g=0.1, b=0.1, a=1.0)
_BLOCKED_COLOR = Color(r=1.0, g=0.55, b=0.0, a=1.0)
_STATION_COLOR = Color(r=0.1, g=0.7, b=0.3, a=0.8)
_PRIORITY_COLORS = (Color(r=0.95, g=0.85, b=0.1, a=1.0), Color(r=1.0, g=0.5, b=0.0, a=1.0),
                    Color(r=0.8, g=0.0, b=0.6, a=1.0))
"""Waiting tasks by priority class 0, 1, 2 (yellow, orange, purple; higher classes take the last)."""


def route(site: Site, start: int, goal: int) -> list[int]:
    """The cells of an exact shortest path from ``start`` to ``goal`` (both included),
    stepping to the first of up, down, left, right that is one cell closer."""
    width, height = site.width, site.layout.height
    to_goal = site.distance[goal]  # the grid is undirected: the goal's row is every cell's distance to it
    path = [start]
    while path[-1] != goal:
        row, col = divmod(path[-1], width)
        steps = [(row + dr) * width + col + dc for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                 if 0 <= row + dr < height and 0 <= col + dc < width]
        path.append(next(cell for cell in steps if to_goal[cell] == to_goal[path[-1]] - 1))
    return path


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


class _Positions:
    """Where each vehicle is at a time, from its deliveries and the shift's timing."""

    def __init__(self, site: Site, cfg: SimulateConfig, record: ShiftRecord):
        self.site, self.shift = site, cfg.shift
        self.jobs: list[list[Delivery]] = [[] for _ in range(record.vehicles)]
        for delivery in sorted(record.deliveries, key=lambda d: d.assigned_s):
            self.jobs[delivery.vehicle].append(delivery)
        self.starts = [[d.assigned_s for d in jobs] for jobs in self.jobs]
        self.home = list(site.start_cells)
        self.tracks = record.tracks
        self.track_starts = [[start for start, _ in pieces] for pieces in record.tracks or ()]
        self._routes: dict[tuple[int, int], list[int]] = {}

    def _route(self, a: int, b: int) -> list[int]:
        if (a, b) not in self._routes:
            self._routes[a, b] = route(self.site, a, b)
        return self._routes[a, b]

    def at(self, vehicle: int, t: float) -> tuple[int, Delivery | None, bool, bool]:
        """(cell, the delivery under way or None, loaded, blocked) of ``vehicle`` at time ``t``."""
        i = bisect.bisect_right(self.starts[vehicle], t) - 1
        job = self.jobs[vehicle][i] if i >= 0 and t < self.jobs[vehicle][i].done_s else None
        if self.tracks is not None:
            return self._tracked(vehicle, t, job)
        if i < 0:
            return self.home[vehicle], None, False, False
        if job is None:
            return self.jobs[vehicle][i].task.dropoff, None, False, False
        if t < job.pickup_s:
            return self._along(self._route(job.start_cell, job.task.pickup), t - job.assigned_s), job, False, False
        loaded = self._route(job.task.pickup, job.task.dropoff)
        return self._along(loaded, t - job.pickup_s - self.shift.pickup_seconds), job, True, False

    def _tracked(self, vehicle: int, t: float, job: Delivery | None) -> tuple[int, Delivery | None, bool, bool]:
        """From the reserved paths: blocked when on a trip, not loading or unloading, and the
        next tick brings it no closer to its pickup (or drop-off): it waits or makes way."""
        tick = int(t / self.shift.cell_seconds + 1e-9)
        cell = self._cell(vehicle, tick)
        if job is None:
            return cell, None, False, False
        loaded = t >= job.pickup_s + self.shift.pickup_seconds
        serving = job.pickup_s <= t < job.pickup_s + self.shift.pickup_seconds or \
            t >= job.done_s - self.shift.dropoff_seconds
        to_goal = self.site.distance[job.task.dropoff if t >= job.pickup_s else job.task.pickup]
        stuck = to_goal[self._cell(vehicle, tick + 1)] >= to_goal[cell]
        return cell, job, loaded, bool(stuck and not serving and tick * self.shift.cell_seconds >= job.assigned_s)

    def _cell(self, vehicle: int, tick: int) -> int:
        pieces = self.tracks[vehicle]
        start, cells = pieces[max(bisect.bisect_right(self.track_starts[vehicle], tick) - 1, 0)]
        return cells[min(max(tick - start, 0), len(cells) - 1)]

    def _along(self, path: list[int], seconds: float) -> int:
        """The cell reached ``seconds`` after setting off along ``path`` (its ends before and after)."""
        return path[min(max(0, int(seconds / self.shift.cell_seconds)), len(path) - 1)]


class _Scenes:
    """``/scene`` and ``/wh_rl/shift`` messages at given times, in increasing order."""

    def __init__(self, site: Site, cfg: SimulateConfig, record: ShiftRecord, geometry: MapGeometry):
        self.site, self.record = site, record
        self.positions = _Positions(site, cfg, record)
        self.centre = geometry.centre
        self.claims = {d.task.id: d for d in record.deliveries}
        self.done = sorted(d.done_s for d in record.deliveries)
        self.stations = [cube(self.centre(cell), 0.02, 0.9, 0.04, _STATION_COLOR) for cell in site.stations]
        self.waiting: list = []  # arrived, not yet picked up
        self.arrived = 0

    def messages(self, t: float):
        ns = _ns(t)
        entities, busy, blocked_count = [], 0, 0
        for v in range(self.record.vehicles):
            cell, job, loaded, blocked = self.positions.at(v, t)
            busy += job is not None
            blocked_count += blocked
            text = f"V{v}" + ("" if job is None else f" T{job.task.id}") + (" blocked" if blocked else "")
            color = _BLOCKED_COLOR if blocked else _LOADED_COLOR if loaded else _EMPTY_COLOR
            entities.append(entity(f"vehicle-{v}", ns, cubes=[cube(self.centre(cell), 0.3, 0.8, 0.6, color)],
                                   texts=[label(self.centre(cell), 1.2, text)]))
        tasks = self.record.tasks
        while self.arrived < len(tasks) and tasks[self.arrived].arrival_s <= t:
            self.waiting.append(tasks[self.arrived])
            self.arrived += 1
        waiting = self.waiting = [task for task in self.waiting if t < self.claims[task.id].pickup_s]
        cubes = [cube(self.centre(task.pickup), 0.15, 0.6, 0.3,
                      _PRIORITY_COLORS[min(task.priority, len(_PRIORITY_COLORS) - 1)]) for task in waiting]
        texts = [label(self.centre(task.pickup), 0.8, f"T{task.id}" + (
            f">V{self.claims[task.id].vehicle}" if self.claims[task.id].assigned_s <= t else "")) for task in waiting]
        entities += [entity("tasks", ns, cubes=cubes, texts=texts), entity("stations", ns, cubes=self.stations)]
        yield SCENE_TOPIC, ns, scene(*entities)
        yield STATUS_TOPIC, ns, compact_json({"time_s": t, "open_tasks": len(waiting), "busy_vehicles": busy,
                                        "blocked_vehicles": blocked_count, "delivered": bisect.bisect_right(self.done, t)})


def _decision_logs(site: Site, cfg: SimulateConfig, record: ShiftRecord):
    for d in record.decisions:
        rule = f"{cfg.shift.rule} chose T{d.task} at {site.rc(record.tasks[d.task].pickup)}, {d.distance} cells"
        search = "" if d.search is None else f" (search {d.search})"
        exact = f"exact-path choice T{d.nearest_task}, {d.nearest_distance} cells"
        text = f"t={d.time_s:.1f} s: V{d.vehicle} at {site.rc(d.cell)}, {d.open_tasks} open: {rule}{search}; {exact}"
        yield LOG_TOPIC, _ns(d.time_s), log(_ns(d.time_s), d.distance > d.nearest_distance, text)


def shift_messages(site: Site, cfg: SimulateConfig, record: ShiftRecord) -> list[tuple[str, int, object]]:
    """Every message of one simulated shift's trace, ``(topic, log_time, message)`` in time order."""
    geometry = MapGeometry(site.layout)
    scenes = _Scenes(site, cfg, record, geometry)
    end = max(d.done_s for d in record.deliveries)
    step = cfg.shift.trace_step_s
    times = [k * step for k in range(int(end // step) + 1)] + ([end] if end % step else [])
    messages = [(LAYOUT_TOPIC, 0, geometry.grid(0, geometry.layout_rgba)),
                (TRANSFORM_TOPIC, 0, geometry.centring_transform(0)), *_decision_logs(site, cfg, record)]
    for t in times:
        messages += scenes.messages(t)
    messages.sort(key=lambda message: message[1])
    return messages


def _records(site: Site, cfg: SimulateConfig, record: ShiftRecord) -> dict[str, dict[str, str]]:
    return {LAYOUT_RECORD: layout_record(site.layout),
            SHIFT_RECORD: {"rule": cfg.shift.rule, "replication": "0", "frame_id": "map",
                           "tasks": str(len(record.tasks)), "decisions": str(len(record.decisions)),
                           "writer": WRITER},
            CONFIG_RECORD: {"json": config_json(cfg)}}


def write_shift_trace(path: Path, site: Site, cfg: SimulateConfig, record: ShiftRecord) -> None:
    """Record one simulated shift (``record``) to ``path``; an interrupted write still finishes the file,
    its status (``interrupted``, ``failed (...)``) in the ``wh_rl.end`` record."""
    sink = TraceSink(path, CHANNELS, _records(site, cfg, record))
    status = "complete"
    try:
        for topic, ns, message in shift_messages(site, cfg, record):
            sink.log(topic, message, ns)
    except BaseException as err:
        status = end_status(type(err))
        raise
    finally:
        sink.close({"status": status})


LIVE_MAP_EVERY_S = 1.0
"""How often (wall-clock seconds) the live view sends the map and its transform again, for a client that
joins late (a live client sees only what is logged after it subscribes)."""


def serve_shift(port: int, site: Site, cfg: SimulateConfig, record: ShiftRecord) -> None:
    """Serve one simulated shift live on ``port``, paced at ``cfg.trace.speed`` simulated seconds a second."""
    sink = TraceSink(None, CHANNELS, {}, live_port=port)
    geometry = MapGeometry(site.layout)
    started, last_map = time.monotonic(), -LIVE_MAP_EVERY_S
    try:
        for topic, ns, message in shift_messages(site, cfg, record):
            time.sleep(max(0.0, ns / 1e9 / cfg.trace.speed - (time.monotonic() - started)))
            if time.monotonic() - last_map >= LIVE_MAP_EVERY_S:
                sink.log(LAYOUT_TOPIC, geometry.grid(ns, geometry.layout_rgba), ns)
                sink.log(TRANSFORM_TOPIC, geometry.centring_transform(ns), ns)
                last_map = time.monotonic()
            sink.log(topic, message, ns)
    finally:
        sink.close()
