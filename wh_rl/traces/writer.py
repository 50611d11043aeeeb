"""Episode traces: every step of every replication, recorded into an MCAP file and/or served live.

A trace opens in Foxglove with no set-up: Foxglove's own messages (written through foxglove-sdk's
typed messages and schemas, ``wh_rl.traces.scene``), one frame ``map`` placed in a display frame
``map_center``. On its own ``/wh_rl/*`` JSON topics it carries what ``wh_rl.replay`` needs to list,
check and replay the replications exactly and to load them back into a replay buffer: those records
are the source of truth. The layout, the env's parameters and the run's config are metadata records
(``wh_rl.traces.spec``), so a trace is self-describing.

Topics (``docs/traces.md`` has the field lists):

* ``/layout`` ``foxglove.Grid``: walls, racks, pathways and task candidates in fixed RGBA colours,
  at each replication's start;
* ``/tf`` ``foxglove.FrameTransform``: ``map`` in ``map_center`` (the map's centre), beside each ``/layout``;
* ``/visited`` ``foxglove.Grid``: the visited cells, at the start and after every step;
* ``/scene`` ``foxglove.SceneUpdate``: the vehicle, the open tasks labelled with their shortest-path
  distance, the selected task and the path so far, every step, with stable entity ids;
* ``/log`` ``foxglove.Log``: replication start, selection (success or miss against the closest task),
  no selection;
* ``/wh_rl/replication`` (start and tasks), ``/wh_rl/step`` (position, action, reward, return, flags,
  epsilon, the four Q-values by action name: the Plot panel's topic), ``/wh_rl/outcome`` (the recorded
  summary) and, from training, ``/wh_rl/training`` (the training curve).

Time is simulated: replication ``i`` starts where ``i-1`` ended plus one step; its step ``s`` is
logged ``s * STEP_NS`` after its start (integer nanoseconds, from 0).

A trace is written to ``<path>.partial`` and renamed to ``<path>`` when finished; ``TraceWriter``
finishes the file when the run ends, raises, or is interrupted (Ctrl-C or SIGTERM, held back while a
replication is being written). A process killed outright leaves only the ``.partial`` file, which
``wh_rl.replay`` reports as an unfinished trace and the next writer of that path overwrites.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from foxglove.messages import Color
from tensordict import TensorDictBase

from wh_rl.traces.scene import FRAME_ID, MapGeometry, cube, entity, label, log, path_lines, scene
from wh_rl.traces.signals import _HeldSignals
from wh_rl.traces.sink import TraceSink, end_status
from wh_rl.traces.spec import (
    CHANNELS,
    CONFIG_RECORD,
    LAYOUT_TOPIC,
    LOG_TOPIC,
    OUTCOME_TOPIC,
    REPLICATION_TOPIC,
    SCENE_TOPIC,
    STEP_NS,
    STEP_TOPIC,
    TRACE_FORMAT_VERSION,
    TRACE_RECORD,
    TRAINING_TOPIC,
    TRANSFORM_TOPIC,
    VISITED_TOPIC,
    WRITER,
    TraceSpec,
    compact_json,
    config_json,
)
from wh_rl.warehouse.env import ACTIONS
from wh_rl.warehouse.metrics import FT_THRESHOLDS, regret_cells

# ----------------------------------------------------------------------------- encoding

_VISITED_RGBA = bytes((255, 160, 0, 140))
_VEHICLE_COLOR = Color(r=0.85, g=0.1, b=0.1, a=1.0)
_TASK_COLOR = Color(r=0.1, g=0.35, b=0.9, a=1.0)
_SUCCESS_COLOR = Color(r=0.1, g=0.75, b=0.2, a=0.6)
_MISS_COLOR = Color(r=0.95, g=0.1, b=0.1, a=0.6)
_PATH_COLOR = Color(r=1.0, g=0.5, b=0.0, a=1.0)
_JSON_BOOL = ("false", "true")


def _float32_text(values: np.ndarray, what: str) -> list[str]:
    """Shortest float32 text of each value (exact when read back as float32)."""
    if not np.isfinite(values).all():
        raise ValueError(f"cannot record a non-finite {what}: {values[~np.isfinite(values)][:3].tolist()}")
    return [str(v) for v in values]


class _Encoder:
    """Turns one replication's transitions into timed messages for every topic: Foxglove's typed
    messages, and our own records as JSON text."""

    def __init__(self, spec: TraceSpec):
        self.map = MapGeometry(spec.layout)
        self.cell_ft = spec.layout.cell_ft
        self.blank_rgba = bytes(4 * spec.layout.height * spec.layout.width)
        self._vehicles: dict = {}

    def messages(self, rep: _Replication, index: int, t0: int):
        """``(topic, log_time, message)`` in time order, replication ``index`` starting at ``t0``."""
        geometry, width = self.map, self.map.width
        cells = [r * width + c for r, c in rep.positions]
        yield LAYOUT_TOPIC, t0, geometry.grid(t0, geometry.layout_rgba)
        yield TRANSFORM_TOPIC, t0, geometry.centring_transform(t0)
        yield REPLICATION_TOPIC, t0, compact_json({
            "replication": index, "start": {"row": rep.positions[0][0], "col": rep.positions[0][1]},
            "tasks": [{"row": r, "col": c, "distance": d} for (r, c), d in zip(rep.tasks, rep.distances)]})
        yield LOG_TOPIC, t0, log(t0, False, rep.start_text(index))
        rgba = bytearray(self.blank_rgba)
        edges: set[tuple[int, int]] = set()
        points = []
        last = len(rep.actions)
        tasks, unselected, selected = self._tasks(rep, t0), entity("selection", t0), self._selection(rep, t0)
        for s in range(last + 1):
            time = t0 + s * STEP_NS
            cell = cells[s]
            if s:
                yield STEP_TOPIC, time, rep.step_text(index, s)
                edge = (min(cell, cells[s - 1]), max(cell, cells[s - 1]))
                if edge[0] != edge[1] and edge not in edges:
                    edges.add(edge)
                    points += [geometry.floor_point(edge[0]), geometry.floor_point(edge[1])]
            offset = geometry.grid_offset(cell)
            rgba[offset:offset + 4] = _VISITED_RGBA
            yield VISITED_TOPIC, time, geometry.grid(time, bytes(rgba), z=0.01)
            yield SCENE_TOPIC, time, scene(
                entity("vehicle", time, cubes=[self._vehicle(cell)]), tasks, selected if s == last else unselected,
                entity("path", time, lines=[path_lines(points, _PATH_COLOR)]))
        end = t0 + last * STEP_NS
        yield OUTCOME_TOPIC, end, compact_json(rep.outcome(index))
        warning, text = rep.outcome_text(index)
        yield LOG_TOPIC, end, log(end, warning, text)

    def _tasks(self, rep: _Replication, ns: int):
        """The tasks: cubes labelled with their distances."""
        centres = [self.map.centre(r * self.map.width + c) for r, c in rep.tasks]
        return entity("tasks", ns, cubes=[cube(centre, 0.15, 0.7, 0.3, _TASK_COLOR) for centre in centres],
                      texts=[label(centre, 1.0, f"T{k}: {d} cells ({d * self.cell_ft:g} ft)")
                             for k, (centre, d) in enumerate(zip(centres, rep.distances))])

    def _vehicle(self, cell: int):
        """The vehicle's cube on ``cell``, made once per cell."""
        vehicle = self._vehicles.get(cell)
        if vehicle is None:
            vehicle = self._vehicles[cell] = cube(self.map.centre(cell), 0.3, 0.8, 0.6, _VEHICLE_COLOR)
        return vehicle

    def _selection(self, rep: _Replication, ns: int):
        """The selected task's highlight (green: a closest task, red: a miss), shown at the last step."""
        if rep.selected_task < 0:
            return entity("selection", ns)
        r, c = rep.tasks[rep.selected_task]
        color = _SUCCESS_COLOR if rep.success else _MISS_COLOR
        return entity("selection", ns, cubes=[cube(self.map.centre(r * self.map.width + c), 0.5, 1.0, 1.0, color)])


# ------------------------------------------------------------------- one replication

REQUIRED_KEYS = (
    "vehicle_position", "task_positions", "task_distances", "action",
    ("next", "vehicle_position"), ("next", "reward"), ("next", "terminated"), ("next", "truncated"),
    ("next", "selected_task"), ("next", "episode_reward"),
)
"""Keys a replication's transitions must carry (a ``make_env`` rollout or Collector batch has them)."""


Q_KEY = "action_value"
"""Optional: the DQN actor's Q-values ``[T, 4]``, recorded by action name."""


BATCH_KEYS = (*REQUIRED_KEYS, Q_KEY, "step_count", ("next", "done"))
"""What ``add_batch`` keeps of a batch (and ``play_steps`` of each step)."""


class _Replication:
    """One finished replication's transitions as plain Python values, ready to encode."""

    def __init__(self, transitions: TensorDictBase, cell_ft: float, epsilon: float | None):
        td = transitions.cpu()
        present = set(td.keys(include_nested=True))
        missing = [key for key in REQUIRED_KEYS if key not in present]
        if missing:
            raise ValueError(f"transitions lack {missing}: record the output of a wh_rl.warehouse.factory.make_env env")
        if td.ndim != 1 or td.numel() == 0:
            raise ValueError(f"one replication's transitions must be [T] with T >= 1, "
                             f"got batch size {tuple(td.shape)}")
        self.terminated = td["next", "terminated"].reshape(-1).tolist()
        self.truncated = td["next", "truncated"].reshape(-1).tolist()
        ended = [a or b for a, b in zip(self.terminated, self.truncated)]
        if not ended[-1] or any(ended[:-1]):
            raise ValueError("transitions must be exactly one replication: done at the last step and only there")
        self.positions = [tuple(td["vehicle_position"][0].tolist())]
        self.positions += [tuple(p) for p in td["next", "vehicle_position"].tolist()]
        self.tasks = [tuple(p) for p in td["task_positions"][0].tolist()]
        self.distances = td["task_distances"][0].tolist()
        self.actions = td["action"].reshape(-1).tolist()
        self.rewards = _float32_text(td["next", "reward"].reshape(-1).numpy(), "reward")
        self.returns = _float32_text(td["next", "episode_reward"].reshape(-1).numpy(), "return")
        self.selected = td["next", "selected_task"].reshape(-1).tolist()
        self.extra = [_dumps_epsilon(epsilon)] * len(self.actions)
        if Q_KEY in present:
            self.extra = [e + q for e, q in zip(self.extra, _q_text(td[Q_KEY].numpy()))]
        self.selected_task = self.selected[-1]
        self.regret_cells = int(regret_cells(torch.tensor([self.selected_task]), torch.tensor([self.distances]))[0])
        self.success = self.selected_task >= 0 and self.regret_cells == 0
        self.cell_ft = cell_ft

    def step_text(self, index: int, s: int) -> str:
        """The ``/wh_rl/step`` message of step ``s`` (1-based: the state after ``s`` actions)."""
        i = s - 1
        row, col = self.positions[s]
        action = self.actions[i]
        return (f'{{"replication":{index:d},"step":{s:d},"row":{row:d},"col":{col:d},"action":{action:d},'
                f'"action_name":"{ACTIONS[action]}","reward":{self.rewards[i]},"return":{self.returns[i]},'
                f'"terminated":{_JSON_BOOL[self.terminated[i]]},"truncated":{_JSON_BOOL[self.truncated[i]]},'
                f'"selected_task":{self.selected[i]:d}{self.extra[i]}}}')

    def outcome(self, index: int) -> dict:
        """The recorded summary (``/wh_rl/outcome``); ``regret_ft`` only where a task was selected."""
        outcome = {"replication": index, "steps": len(self.actions), "selected_task": self.selected_task,
                   "return": float(self.returns[-1]), "terminated": self.terminated[-1],
                   "truncated": self.truncated[-1], "success": self.success, "regret_cells": self.regret_cells}
        if self.selected_task >= 0:
            outcome["regret_ft"] = self.regret_cells * self.cell_ft
        return outcome

    def start_text(self, index: int) -> str:
        tasks = ", ".join(f"T{k} at {tuple(p)}: {d} cells ({d * self.cell_ft:g} ft)"
                          for k, (p, d) in enumerate(zip(self.tasks, self.distances)))
        return f"replication {index}: vehicle at {self.positions[0]}; {tasks}"

    def outcome_text(self, index: int) -> tuple[int, str]:
        """(a warning?, text) of the replication's end."""
        steps = len(self.actions)
        if self.selected_task < 0:
            return True, f"replication {index}: no task selected within {steps} steps"
        head = f"replication {index}: selected T{self.selected_task} after {steps} steps"
        if self.success:
            return False, f"{head}: success (a closest task)"
        closest = self.distances.index(min(self.distances))
        return True, f"{head}: miss, {self.regret_cells * self.cell_ft:g} ft farther than the closest task T{closest}"


def _dumps_epsilon(epsilon: float | None) -> str:
    return "" if epsilon is None else ',"epsilon":' + compact_json(float(epsilon))


def _q_text(q_values: np.ndarray) -> list[str]:
    """The ``q_values`` field of each step; empty where a Q-value is not finite (never NaN in JSON)."""
    template = ',"q_values":{' + ",".join(f'"{name}":%s' for name in ACTIONS) + "}"
    finite = np.isfinite(q_values).all(axis=1)
    return [template % tuple(str(v) for v in row) if ok else "" for row, ok in zip(q_values, finite)]


# ----------------------------------------------------------------------------- writer


class TraceWriter:
    """Writes replications of a ``make_env`` env into one MCAP trace.

    Use as a context manager (or call ``open``/``close``)::

        with TraceWriter("train.mcap", env, config=cfg) as trace:
            for data in collector:
                trace.add_batch(data, epsilon=float(egreedy.eps))   # [B, T]
                ...

    ``add_batch`` takes batches ``[B, T]`` (sub-env, time) with the keys of a
    ``make_env`` rollout or Collector batch (``REQUIRED_KEYS`` and ``step_count``;
    ``action_value`` is recorded when present) and appends the replications they finish;
    ``add_replication`` appends one finished replication's transitions ``[T]``;
    ``add_training`` one point of the training curve. ``path`` None writes no file (a
    live view only); ``live_port`` serves the trace live (``wh_rl.traces.live``). The
    file is ``<path>.partial`` until ``close`` renames it; leaving the ``with`` block by
    an exception (Ctrl-C and SIGTERM included) still finishes the file and records why
    in the ``wh_rl.end`` metadata record.
    """

    def __init__(self, path: str | os.PathLike | None, env, *, config=None, live_port: int | None = None):
        self.path = None if path is None else Path(path)
        self.spec = TraceSpec.from_env(env)
        self.live_port = live_port
        self.replications = 0
        self.steps = 0
        self.finished = 0  # replications add_batch saw finish, recorded or not
        self._config = config_json(config) if config is not None else None
        self._encoder = _Encoder(self.spec)
        self._signals = _HeldSignals()
        self._sink: TraceSink | None = None
        self._clock = 0
        self._pending: dict[int, TensorDictBase] = {}  # sub-env -> its unfinished replication's steps

    def __enter__(self) -> TraceWriter:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(end_status(exc_type))

    def open(self) -> None:
        """Create ``<path>.partial`` (replacing any left by a killed run) with the metadata records, and
        start the live view."""
        records = {TRACE_RECORD: {"format_version": str(TRACE_FORMAT_VERSION), "step_ns": str(STEP_NS),
                                  "frame_id": FRAME_ID, "writer": WRITER},
                   **self.spec.metadata(), **({} if self._config is None else {CONFIG_RECORD: {"json": self._config}})}
        self._sink = TraceSink(self.path, CHANNELS, records, live_port=self.live_port)
        self._signals.install()

    def add_replication(self, transitions: TensorDictBase, *, epsilon: float | None = None) -> int:
        """Append one finished replication; returns its index in the trace."""
        if self._sink is None:
            raise RuntimeError(f"{self.path}: the trace writer is not open")
        rep = _Replication(transitions, self.spec.layout.cell_ft, epsilon)
        index = self.replications
        with self._signals.held():
            for topic, time, message in self._encoder.messages(rep, index, self._clock):
                self._sink.log(topic, message, time)
        self.replications += 1
        self.steps += len(rep.actions)
        self._clock += (len(rep.actions) + 1) * STEP_NS
        return index

    def add_training(self, kind: str, replications: int, frames: int, report: dict | None = None,
                     epsilon: float | None = None) -> None:
        """One point of the training curve on ``/wh_rl/training`` (``kind``: ``eval`` or ``train``), at the
        trace's clock: a ``block_report``'s figures after ``replications`` replications, ``frames`` steps."""
        if self._sink is None:
            raise RuntimeError(f"{self.path}: the trace writer is not open")
        record = {"kind": kind, "replications": replications, "frames": frames}
        if epsilon is not None:
            record["epsilon"] = float(epsilon)
        if report is not None:
            record.update({f"within_{ft}ft": report[str(ft)]["mean"] for ft in FT_THRESHOLDS})
            record.update(no_selection=report["no_selection"], mean_steps=report["mean_steps"])
        with self._signals.held():
            self._sink.log(TRAINING_TOPIC, compact_json(record), self._clock)

    def add_batch(self, data: TensorDictBase, *, epsilon: float | None = None, every: int = 1) -> int:
        """Append the replications a batch ``[B, T]`` finishes, sub-env by sub-env; returns how many.

        With ``every`` = k only every k-th finished replication is recorded: those whose
        count in ``finished`` (0-based, sub-env by sub-env within a batch; set it to go on
        counting from a resumed run) is a multiple of k. A replication still running at
        the batch's end waits for the next batch (and is left out if none comes); one
        begun before the writer's first batch (its first step has ``step_count`` > 0) is
        left out, and so are a sub-env's steps after its replication ended without a reset.
        """
        if every < 1:
            raise ValueError(f"every must be at least 1, got {every}")
        if data.ndim != 2:
            raise ValueError(f"a batch must be [B, T] (sub-env, time), got batch size {tuple(data.shape)}")
        if "step_count" not in data.keys():
            raise ValueError("a batch needs 'step_count' (make_env's StepCounter) to find where replications begin")
        data = data.select(*BATCH_KEYS, strict=False)
        added = 0
        for b in range(data.shape[0]):
            steps = data[b] if b not in self._pending else torch.cat([self._pending.pop(b), data[b]])
            begins = (steps["step_count"].reshape(-1) == 0).tolist()
            ends = steps["next", "done"].reshape(-1).tolist()
            first = None
            for t, (begin, end) in enumerate(zip(begins, ends)):
                first = t if begin else first
                if end and first is not None:
                    if self.finished % every == 0:
                        self.add_replication(steps[first:t + 1], epsilon=epsilon)
                        added += 1
                    self.finished += 1
                    first = None
            if first is not None:
                self._pending[b] = steps[first:]
        return added


    def close(self, status: str = "complete") -> Path | None:
        """Finish the file and rename it to ``path``; stop the live view (idempotent)."""
        if self._sink is None:
            return self.path
        sink, self._sink = self._sink, None
        try:
            with self._signals.held():
                sink.close({"status": status, "replications": str(self.replications), "steps": str(self.steps)})
        finally:
            self._signals.restore()
        return self.path
