"""Episode traces: every step of every replication, recorded into an MCAP file.

A trace opens in Foxglove with no set-up (Foxglove's own schema names, JSON
messages, one frame ``map``, placed in a display frame ``map_center``) and
carries, on its own ``/wh_rl/*`` topics, what ``wh_rl.replay`` needs to list,
check and replay the replications exactly and to load them back into a replay
buffer. The layout, the env's parameters and the
run's config are metadata records, so a trace is self-describing.

Topics (``docs/traces.md`` has the field lists):

* ``/layout`` ``foxglove.Grid``: walls, racks, pathways and task candidates in fixed
  RGBA colours, at each replication's start;
* ``/tf`` ``foxglove.FrameTransform``: ``map`` in ``map_center``, whose origin is the
  map's centre (the Foxglove layout's display frame: its camera is centred on any map
  size), beside each ``/layout``;
* ``/visited`` ``foxglove.Grid``: the visited cells, at the start and after every step;
* ``/scene`` ``foxglove.SceneUpdate``: the vehicle, the open tasks labelled with their
  shortest-path distance, the selected task and the path so far, every step, with
  stable entity ids (a seek shows the newest message per topic, so each is whole);
* ``/log`` ``foxglove.Log``: replication start, selection (success or miss against
  the closest task), no selection;
* ``/wh_rl/replication`` (start and tasks), ``/wh_rl/step`` (position, action, reward,
  return, flags, epsilon, the four Q-values by action name: the Plot panel's topic)
  and ``/wh_rl/outcome`` (the recorded summary).

Geometry: one cell is 1 m. Grid data row 0 is drawn at y = 0, the bottom seen from
above, so grid data rows are map rows flipped (data row ``j`` is map row ``H-1-j``)
and map cell (row ``r``, column ``c``) has its centre at x = c + 0.5,
y = H - 1 - r + 0.5: the map appears as its ASCII text reads.

Time is simulated: replication ``i`` starts where ``i-1`` ended plus one step; its
step ``s`` is logged ``s * STEP_NS`` after its start (integer nanoseconds, from 0).

A trace is written to ``<path>.partial`` and renamed to ``<path>`` when finished;
``TraceWriter`` finishes the file when the run ends, raises, or is interrupted
(Ctrl-C or SIGTERM, held back while a replication is being written). A process
killed outright leaves only the ``.partial`` file, which ``wh_rl.replay`` reports as
an unfinished trace and the next writer of that path overwrites.
"""

from __future__ import annotations

import base64
import json
import os
import signal
import threading
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from mcap.writer import CompressionType, Writer
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import CatFrames, StepCounter
from torchrl.envs.utils import step_mdp

import wh_rl
from wh_rl.config import CodesConfig, Config, EnvConfig, LayoutConfig, RewardsConfig
from wh_rl.env import ACTIONS, make_env
from wh_rl.layout import Layout, parse_layout
from wh_rl.metrics import regret_cells
from wh_rl.rollouts import SUMMARY_KEYS

TRACE_FORMAT_VERSION = 1
STEP_NS = 100_000_000
"""Simulated duration of one action step: 100 ms."""
FRAME_ID = "map"
DISPLAY_FRAME_ID = "map_center"
"""The parent of ``map`` with its origin at the map's centre: the 3D panel's display frame."""
PARTIAL_SUFFIX = ".partial"
PROFILE = "wh_rl"

LAYOUT_TOPIC, VISITED_TOPIC, SCENE_TOPIC, LOG_TOPIC = "/layout", "/visited", "/scene", "/log"
TRANSFORM_TOPIC = "/tf"
REPLICATION_TOPIC, STEP_TOPIC, OUTCOME_TOPIC = "/wh_rl/replication", "/wh_rl/step", "/wh_rl/outcome"

# Metadata record names.
TRACE_RECORD, LAYOUT_RECORD, ENV_RECORD, CONFIG_RECORD, END_RECORD = (
    "wh_rl.trace", "wh_rl.layout", "wh_rl.env", "wh_rl.config", "wh_rl.end")

# ----------------------------------------------------------------------------- schemas
# Foxglove's JSON schemas (those of the npm package @foxglove/schemas, without their
# descriptions), built from their parts. The 3D panel picks a topic up by schema name;
# the schema itself tells Foxglove, e.g., that Grid.data is base64.

_NUMBER, _INTEGER, _STRING, _BOOLEAN = ({"type": t} for t in ("number", "integer", "string", "boolean"))
_UINT = {"type": "integer", "minimum": 0}
_NSEC = {"type": "integer", "minimum": 0, "maximum": 999_999_999}
_BASE64 = {"type": "string", "contentEncoding": "base64"}


def _object(title: str | None, properties: dict, required: list[str] | None = None) -> dict:
    """An object schema; every property is required unless ``required`` says otherwise."""
    schema = {"type": "object", "properties": properties, "required": list(properties) if required is None else required}
    if title:
        schema["title"] = title
    return schema


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def _enum(title: str, *names: str) -> dict:
    return {"title": title, "oneOf": [{"title": name, "const": i} for i, name in enumerate(names)]}


def _components(title: str, names: str) -> dict:
    return _object(title, {name: _NUMBER for name in names})


_TIME = {"type": "object", "title": "time", "properties": {"sec": _UINT, "nsec": _NSEC}}
_DURATION = {"type": "object", "title": "duration", "properties": {"sec": _INTEGER, "nsec": _NSEC}}
_VECTOR3 = _components("foxglove.Vector3", "xyz")
_POINT3 = _components("foxglove.Point3", "xyz")
_COLOR = _components("foxglove.Color", "rgba")
_QUATERNION = _components("foxglove.Quaternion", "xyzw")
_POSE = _object("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})


def _primitive(name: str, properties: dict) -> dict:
    return _array(_object(f"foxglove.{name}", properties))


_SCENE_ENTITY = _object("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": _STRING, "id": _STRING, "lifetime": _DURATION, "frame_locked": _BOOLEAN,
    "metadata": _array(_object("foxglove.KeyValuePair", {"key": _STRING, "value": _STRING})),
    "arrows": _primitive("ArrowPrimitive", {
        "pose": _POSE, "shaft_length": _NUMBER, "shaft_diameter": _NUMBER, "head_length": _NUMBER,
        "head_diameter": _NUMBER, "color": _COLOR}),
    "cubes": _primitive("CubePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}),
    "spheres": _primitive("SpherePrimitive", {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}),
    "cylinders": _primitive("CylinderPrimitive", {
        "pose": _POSE, "size": _VECTOR3, "bottom_scale": _NUMBER, "top_scale": _NUMBER, "color": _COLOR}),
    "lines": _primitive("LinePrimitive", {
        "type": _enum("foxglove.LineType", "LINE_STRIP", "LINE_LOOP", "LINE_LIST"), "pose": _POSE,
        "thickness": _NUMBER, "scale_invariant": _BOOLEAN, "points": _array(_POINT3), "color": _COLOR,
        "colors": _array(_COLOR), "indices": _array(_UINT)}),
    "triangles": _primitive("TriangleListPrimitive", {
        "pose": _POSE, "points": _array(_POINT3), "color": _COLOR, "colors": _array(_COLOR), "indices": _array(_UINT)}),
    "texts": _primitive("TextPrimitive", {
        "pose": _POSE, "billboard": _BOOLEAN, "font_size": _NUMBER, "scale_invariant": _BOOLEAN, "color": _COLOR,
        "text": _STRING}),
    "models": _primitive("ModelPrimitive", {
        "pose": _POSE, "scale": _VECTOR3, "color": _COLOR, "override_color": _BOOLEAN, "url": _STRING,
        "media_type": _STRING, "data": _BASE64}),
})

_CELL = _object("wh_rl.Cell", {"row": _INTEGER, "col": _INTEGER})

SCHEMAS: dict[str, dict] = {
    "foxglove.Grid": _object("foxglove.Grid", {
        "timestamp": _TIME, "frame_id": _STRING, "pose": _POSE, "column_count": _UINT,
        "cell_size": _components("foxglove.Vector2", "xy"), "row_stride": _UINT, "cell_stride": _UINT,
        "fields": _array(_object("foxglove.PackedElementField", {
            "name": _STRING, "offset": _UINT,
            "type": _enum("foxglove.NumericType", "UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32",
                          "FLOAT32", "FLOAT64")})),
        "data": _BASE64}),
    "foxglove.SceneUpdate": _object("foxglove.SceneUpdate", {
        "deletions": _array(_object("foxglove.SceneEntityDeletion", {
            "timestamp": _TIME, "type": _enum("foxglove.SceneEntityDeletionType", "MATCHING_ID", "ALL"),
            "id": _STRING})),
        "entities": _array(_SCENE_ENTITY)}),
    "foxglove.FrameTransform": _object("foxglove.FrameTransform", {
        "timestamp": _TIME, "parent_frame_id": _STRING, "child_frame_id": _STRING, "translation": _VECTOR3,
        "rotation": _QUATERNION}),
    "foxglove.Log": _object("foxglove.Log", {
        "timestamp": _TIME, "level": _enum("foxglove.LogLevel", "UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"),
        "message": _STRING, "name": _STRING, "file": _STRING, "line": _UINT}),
    # Our own: the exact per-step record (in the subset Foxglove parses: no $ref, no
    # arrays of arrays, no type lists; an absent optional field is simply left out).
    "wh_rl.Replication": _object("wh_rl.Replication", {
        "replication": _INTEGER, "start": _CELL,
        "tasks": _array(_object("wh_rl.Task", {"row": _INTEGER, "col": _INTEGER, "distance": _INTEGER}))}),
    "wh_rl.Step": _object("wh_rl.Step", {
        "replication": _INTEGER, "step": _INTEGER, "row": _INTEGER, "col": _INTEGER, "action": _INTEGER,
        "action_name": _STRING, "reward": _NUMBER, "return": _NUMBER, "terminated": _BOOLEAN, "truncated": _BOOLEAN,
        "selected_task": _INTEGER, "epsilon": _NUMBER,
        "q_values": _object("wh_rl.QValues", {name: _NUMBER for name in ACTIONS})},
        required=["replication", "step", "row", "col", "action", "action_name", "reward", "return", "terminated",
                  "truncated", "selected_task"]),
    "wh_rl.Outcome": _object("wh_rl.Outcome", {
        "replication": _INTEGER, "steps": _INTEGER, "selected_task": _INTEGER, "return": _NUMBER,
        "terminated": _BOOLEAN, "truncated": _BOOLEAN, "success": _BOOLEAN, "regret_cells": _INTEGER,
        "regret_ft": _NUMBER},
        required=["replication", "steps", "selected_task", "return", "terminated", "truncated", "success",
                  "regret_cells"]),
}

TOPIC_SCHEMAS = {
    LAYOUT_TOPIC: "foxglove.Grid", TRANSFORM_TOPIC: "foxglove.FrameTransform", VISITED_TOPIC: "foxglove.Grid",
    SCENE_TOPIC: "foxglove.SceneUpdate",
    LOG_TOPIC: "foxglove.Log", REPLICATION_TOPIC: "wh_rl.Replication", STEP_TOPIC: "wh_rl.Step",
    OUTCOME_TOPIC: "wh_rl.Outcome",
}

# ------------------------------------------------------------------------ the env spec


@dataclass(frozen=True)
class TraceSpec:
    """What a trace needs to rebuild its env: the layout and the env's parameters."""

    layout: Layout
    task_count: int
    frame_stack: int
    max_steps: int
    codes: CodesConfig
    rewards: RewardsConfig

    @classmethod
    def from_env(cls, env) -> "TraceSpec":
        """The spec of a ``make_env`` env (its base env and transforms)."""
        base = env.base_env
        frames = [t for t in env.transform if isinstance(t, CatFrames)]
        counters = [t for t in env.transform if isinstance(t, StepCounter)]
        if len(frames) != 1 or len(counters) != 1:
            raise ValueError("recording needs a wh_rl.env.make_env env (one CatFrames and one StepCounter transform)")
        if len(base.layouts) > 1:
            raise ValueError(f"a trace records one layout; this env has {len(base.layouts)}")
        return cls(base.layout, base.task_count, frames[0].N, counters[0].max_steps, base.codes, base.rewards)

    def metadata(self) -> dict[str, dict[str, str]]:
        """The ``wh_rl.layout`` and ``wh_rl.env`` metadata records (MCAP metadata values are strings)."""
        layout = self.layout
        return {
            LAYOUT_RECORD: {"name": layout.name, "map": layout.ascii_map, "cell_ft": repr(layout.cell_ft),
                            "height": str(layout.height), "width": str(layout.width)},
            ENV_RECORD: {"task_count": str(self.task_count), "frame_stack": str(self.frame_stack),
                         "max_steps": str(self.max_steps), "codes": json.dumps(asdict(self.codes)),
                         "rewards": json.dumps(asdict(self.rewards)), "actions": json.dumps(list(ACTIONS))},
        }

    @classmethod
    def from_metadata(cls, records: dict[str, dict[str, str]], source: str) -> "TraceSpec":
        """The inverse of ``metadata``; ``source`` names the file in a bad map's error."""
        layout, env = records[LAYOUT_RECORD], records[ENV_RECORD]
        return cls(
            parse_layout(layout["map"], name=layout["name"], cell_ft=float(layout["cell_ft"]), source=source),
            int(env["task_count"]), int(env["frame_stack"]), int(env["max_steps"]),
            CodesConfig(**json.loads(env["codes"])), RewardsConfig(**json.loads(env["rewards"])),
        )

    def make_env(self, num_envs: int):
        """A ``make_env`` env with this spec (CPU), e.g. to replay recorded actions."""
        cfg = Config(
            task_count=self.task_count,
            device="cpu",
            layout=LayoutConfig(name=self.layout.name, cell_ft=self.layout.cell_ft, map=self.layout.ascii_map),
            env=EnvConfig(max_steps=self.max_steps, frame_stack=self.frame_stack, rewards=self.rewards,
                          codes=self.codes),
        )
        return make_env(cfg, num_envs=num_envs, seed=0)


def config_json(config) -> str:
    """A run's config (a ``Config``, an OmegaConf config or a plain dict) as JSON text."""
    if isinstance(config, DictConfig):
        config = OmegaConf.to_container(config, resolve=True)
    elif not isinstance(config, dict):
        config = OmegaConf.to_container(OmegaConf.structured(config))
    return json.dumps(config, allow_nan=False, sort_keys=True)


# ----------------------------------------------------------------------------- encoding
# Messages are JSON text assembled from fragments made once per trace (per cell) or once
# per replication with json.dumps; per step only lookups, a base64 and a few joins are
# left, which keeps recording within budget (docs/traces.md, "Cost").

_WALL_RGBA, _RACK_RGBA = (64, 64, 64, 255), (150, 100, 50, 255)
_PATHWAY_RGBA, _CANDIDATE_RGBA = (235, 235, 235, 255), (195, 220, 245, 255)
_VISITED_RGBA = bytes((255, 160, 0, 140))
_VEHICLE_COLOR = {"r": 0.85, "g": 0.1, "b": 0.1, "a": 1.0}
_TASK_COLOR = {"r": 0.1, "g": 0.35, "b": 0.9, "a": 1.0}
_SUCCESS_COLOR = {"r": 0.1, "g": 0.75, "b": 0.2, "a": 0.6}
_MISS_COLOR = {"r": 0.95, "g": 0.1, "b": 0.1, "a": 0.6}
_PATH_COLOR = {"r": 1.0, "g": 0.5, "b": 0.0, "a": 1.0}
_TEXT_COLOR = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 1.0}
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_PRIMITIVE_KINDS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
_LOG_INFO, _LOG_WARNING = 2, 3
_JSON_BOOL = ("false", "true")


def _dumps(value) -> str:
    return json.dumps(value, allow_nan=False, separators=(",", ":"))


def _stamp(ns: int) -> str:
    sec, nsec = divmod(ns, 1_000_000_000)
    return '{"sec":%d,"nsec":%d}' % (sec, nsec)


def _pose(x: float, y: float, z: float) -> dict:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": _IDENTITY}


def _centring_transform(layout: Layout, stamp: str) -> str:
    """``map`` placed in ``DISPLAY_FRAME_ID`` so that the map's centre (W/2, H/2) is that
    frame's origin: a camera on the display frame's origin sees any map centred."""
    return ('{"timestamp":%s,"parent_frame_id":"%s","child_frame_id":"%s","translation":%s,"rotation":%s}'
            % (stamp, DISPLAY_FRAME_ID, FRAME_ID, _dumps({"x": -layout.width / 2, "y": -layout.height / 2, "z": 0.0}),
               _dumps({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})))


def _entity(entity_id: str, stamp: str, **primitives: str) -> str:
    """A ``foxglove.SceneEntity`` whose primitive lists are given as JSON list bodies."""
    lists = ",".join(f'"{kind}":[{primitives.get(kind, "")}]' for kind in _PRIMITIVE_KINDS)
    return (f'{{"timestamp":{stamp},"frame_id":"{FRAME_ID}","id":"{entity_id}","lifetime":{{"sec":0,"nsec":0}},'
            f'"frame_locked":false,"metadata":[],{lists}}}')


def _cube(x: float, y: float, z: float, side: float, height: float, color: dict) -> dict:
    return {"pose": _pose(x, y, z), "size": {"x": side, "y": side, "z": height}, "color": color}


def _float32_text(values: np.ndarray, what: str) -> list[str]:
    """Shortest float32 text of each value (exact when read back as float32)."""
    if not np.isfinite(values).all():
        raise ValueError(f"cannot record a non-finite {what}: {values[~np.isfinite(values)][:3].tolist()}")
    return [str(v) for v in values]


class _Encoder:
    """Turns one replication's transitions into timed JSON messages for every topic."""

    def __init__(self, spec: TraceSpec):
        layout = self.layout = spec.layout
        height, width = layout.height, layout.width
        self.width = width
        centres = [(c + 0.5, height - 1 - r + 0.5) for r in range(height) for c in range(width)]
        self.point = [_dumps({"x": x, "y": y, "z": 0.05}) for x, y in centres]
        self.vehicle = [_dumps(_cube(x, y, 0.3, 0.8, 0.6, _VEHICLE_COLOR)) for x, y in centres]
        self.centre = centres
        self.grid_offset = [((height - 1 - r) * width + c) * 4 for r in range(height) for c in range(width)]
        rgba_fields = [{"name": name, "offset": i, "type": 1} for i, name in enumerate(("red", "green", "blue", "alpha"))]
        grid = dict(frame_id=FRAME_ID, pose=_pose(0.0, 0.0, 0.0), column_count=width, cell_size={"x": 1.0, "y": 1.0},
                    row_stride=4 * width, cell_stride=4, fields=rgba_fields)  # type 1: UINT8
        self.layout_tail = _dumps({**grid, "data": base64.b64encode(_layout_rgba(layout)).decode()})[1:]
        visited_head = _dumps({**grid, "pose": _pose(0.0, 0.0, 0.01), "data": ""})
        self.visited_tail = visited_head[1:-2]  # everything after the timestamp, up to the data's opening quote
        self.blank_rgba = bytes(4 * height * width)
        self.line_head = ('{"type":2,"pose":%s,"thickness":0.15,"scale_invariant":false,"points":['  # LINE_LIST
                          % _dumps(_pose(0.0, 0.0, 0.0)))
        self.line_tail = '],"color":%s,"colors":[],"indices":[]}' % _dumps(_PATH_COLOR)

    def messages(self, rep: "_Replication", index: int, t0: int):
        """``(topic, log_time, json_text)`` in time order, replication ``index`` starting at ``t0``."""
        stamp0 = _stamp(t0)
        cells = [r * self.width + c for r, c in rep.positions]
        tasks_entity, outcome_entity = self._task_entities(rep, stamp0)
        no_selection = _entity("selection", stamp0)
        yield LAYOUT_TOPIC, t0, '{"timestamp":%s,%s' % (stamp0, self.layout_tail)
        yield TRANSFORM_TOPIC, t0, _centring_transform(self.layout, stamp0)
        yield REPLICATION_TOPIC, t0, _dumps({
            "replication": index, "start": {"row": rep.positions[0][0], "col": rep.positions[0][1]},
            "tasks": [{"row": r, "col": c, "distance": d} for (r, c), d in zip(rep.tasks, rep.distances)]})
        yield LOG_TOPIC, t0, self._log(stamp0, _LOG_INFO, rep.start_text(index))
        rgba = bytearray(self.blank_rgba)
        edges: set[tuple[int, int]] = set()
        path = ""
        last = len(rep.actions)
        for s in range(last + 1):
            time = t0 + s * STEP_NS
            stamp = _stamp(time)
            cell = cells[s]
            if s:
                yield STEP_TOPIC, time, rep.step_text(index, s)
                edge = (min(cell, cells[s - 1]), max(cell, cells[s - 1]))
                if edge[0] != edge[1] and edge not in edges:
                    edges.add(edge)
                    path += ("," if path else "") + self.point[edge[0]] + "," + self.point[edge[1]]
            offset = self.grid_offset[cell]
            rgba[offset:offset + 4] = _VISITED_RGBA
            visited = base64.b64encode(rgba).decode()
            yield VISITED_TOPIC, time, '{"timestamp":%s,%s%s"}' % (stamp, self.visited_tail, visited)
            line = self.line_head + path + self.line_tail
            entities = (_entity("vehicle", stamp, cubes=self.vehicle[cell]), tasks_entity,
                        outcome_entity if s == last else no_selection, _entity("path", stamp, lines=line))
            yield SCENE_TOPIC, time, '{"deletions":[],"entities":[%s]}' % ",".join(entities)
        end = t0 + last * STEP_NS
        yield OUTCOME_TOPIC, end, _dumps(rep.outcome(index))
        level, text = rep.outcome_text(index)
        yield LOG_TOPIC, end, self._log(_stamp(end), level, text)

    def _task_entities(self, rep: "_Replication", stamp: str) -> tuple[str, str]:
        """The tasks (cubes labelled with their distances) and the final selection highlight."""
        cubes, texts = [], []
        for k, ((r, c), d) in enumerate(zip(rep.tasks, rep.distances)):
            x, y = self.centre[r * self.width + c]
            cubes.append(_dumps(_cube(x, y, 0.15, 0.7, 0.3, _TASK_COLOR)))
            texts.append(_dumps({"pose": _pose(x, y, 1.0), "billboard": True, "font_size": 0.5,
                                 "scale_invariant": False, "color": _TEXT_COLOR,
                                 "text": f"T{k}: {d} cells ({d * self.layout.cell_ft:g} ft)"}))
        tasks = _entity("tasks", stamp, cubes=",".join(cubes), texts=",".join(texts))
        selected = rep.selected_task
        if selected < 0:
            return tasks, _entity("selection", stamp)
        r, c = rep.tasks[selected]
        x, y = self.centre[r * self.width + c]
        color = _SUCCESS_COLOR if rep.success else _MISS_COLOR
        return tasks, _entity("selection", stamp, cubes=_dumps(_cube(x, y, 0.5, 1.0, 1.0, color)))

    @staticmethod
    def _log(stamp: str, level: int, text: str) -> str:
        body = _dumps({"level": level, "message": text, "name": "wh_rl", "file": "", "line": 0})
        return '{"timestamp":%s,%s' % (stamp, body[1:])


def _layout_rgba(layout: Layout) -> bytes:
    """RGBA bytes of the layout grid, data rows bottom-up (map rows flipped)."""
    rgba = np.empty((layout.height, layout.width, 4), dtype=np.uint8)
    rgba[:] = _PATHWAY_RGBA
    rgba[layout.task_candidate.numpy()] = _CANDIDATE_RGBA
    rgba[(layout.obstacle & ~layout.storage).numpy()] = _WALL_RGBA
    rgba[layout.storage.numpy()] = _RACK_RGBA
    return rgba[::-1].tobytes()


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
            raise ValueError(f"transitions lack {missing}: record the output of a wh_rl.env.make_env env")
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
        return ('{"replication":%d,"step":%d,"row":%d,"col":%d,"action":%d,"action_name":"%s","reward":%s,'
                '"return":%s,"terminated":%s,"truncated":%s,"selected_task":%d%s}' % (
                    index, s, row, col, action, ACTIONS[action], self.rewards[i], self.returns[i],
                    _JSON_BOOL[self.terminated[i]], _JSON_BOOL[self.truncated[i]], self.selected[i], self.extra[i]))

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
        """(log level, text) of the replication's end."""
        steps = len(self.actions)
        if self.selected_task < 0:
            return _LOG_WARNING, f"replication {index}: no task selected within {steps} steps"
        head = f"replication {index}: selected T{self.selected_task} after {steps} steps"
        if self.success:
            return _LOG_INFO, f"{head}: success (a closest task)"
        closest = self.distances.index(min(self.distances))
        return _LOG_WARNING, f"{head}: miss, {self.regret_cells * self.cell_ft:g} ft farther than the closest task T{closest}"


def _dumps_epsilon(epsilon: float | None) -> str:
    return "" if epsilon is None else ',"epsilon":' + _dumps(float(epsilon))


def _q_text(q_values: np.ndarray) -> list[str]:
    """The ``q_values`` field of each step; empty where a Q-value is not finite (never NaN in JSON)."""
    template = ',"q_values":{' + ",".join(f'"{name}":%s' for name in ACTIONS) + "}"
    finite = np.isfinite(q_values).all(axis=1)
    return [template % tuple(str(v) for v in row) if ok else "" for row, ok in zip(q_values, finite)]


# ---------------------------------------------------------------------------- signals


class _HeldSignals:
    """Ctrl-C and SIGTERM, held back while a record is being written.

    Installed for a writer's lifetime (main thread only). A signal that arrives while
    ``held()`` is active runs once the block ends, so the file never holds half a
    replication; the previous handler then runs (SIGTERM without one becomes
    ``KeyboardInterrupt``), and the writer's ``finally`` finishes the file.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self._previous: dict = {}
        self._pending: tuple | None = None
        self._holding = False

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
            # None: a handler not set from Python; treat it as the default.
            self._previous = {sig: signal.SIG_DFL if handler is None else handler for sig, handler in previous.items()}

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous = {}

    @contextmanager
    def held(self):
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            pending, self._pending = self._pending, None
            if pending:
                self._dispatch(*pending)

    def _handle(self, signum, frame) -> None:
        if self._holding:
            self._pending = (signum, frame)
        else:
            self._dispatch(signum, frame)

    def _dispatch(self, signum, frame) -> None:
        previous = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt(f"signal {signum}")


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
    ``add_replication`` appends one finished replication's transitions ``[T]``. The
    file is ``<path>.partial`` until ``close`` renames it; leaving the ``with`` block by
    an exception (Ctrl-C and SIGTERM included) still finishes the file and records why
    in the ``wh_rl.end`` metadata record.
    """

    def __init__(self, path: str | os.PathLike, env, *, config=None):
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.spec = TraceSpec.from_env(env)
        self.replications = 0
        self.steps = 0
        self.finished = 0  # replications add_batch saw finish, recorded or not
        self._config = config_json(config) if config is not None else None
        self._encoder = _Encoder(self.spec)
        self._signals = _HeldSignals()
        self._stream = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._clock = 0
        self._pending: dict[int, TensorDictBase] = {}  # sub-env -> its unfinished replication's steps

    def __enter__(self) -> "TraceWriter":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            status = "complete"
        elif issubclass(exc_type, KeyboardInterrupt):
            status = "interrupted"
        else:
            status = f"failed ({exc_type.__name__})"
        self.close(status)

    def open(self) -> None:
        """Create ``<path>.partial`` (replacing any left by a killed run) and write the header."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.partial_path, "wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"wh_rl {wh_rl.__version__}")
        schema_ids = {name: self._writer.register_schema(name, "jsonschema", _dumps(schema).encode())
                      for name, schema in SCHEMAS.items()}
        self._channels = {topic: self._writer.register_channel(topic, "json", schema_ids[name])
                          for topic, name in TOPIC_SCHEMAS.items()}
        self._writer.add_metadata(TRACE_RECORD, {"format_version": str(TRACE_FORMAT_VERSION),
                                                 "step_ns": str(STEP_NS), "frame_id": FRAME_ID})
        for name, record in self.spec.metadata().items():
            self._writer.add_metadata(name, record)
        if self._config is not None:
            self._writer.add_metadata(CONFIG_RECORD, {"json": self._config})
        self._signals.install()

    def add_replication(self, transitions: TensorDictBase, *, epsilon: float | None = None) -> int:
        """Append one finished replication; returns its index in the trace."""
        if self._writer is None:
            raise RuntimeError(f"{self.path}: the trace writer is not open")
        rep = _Replication(transitions, self.spec.layout.cell_ft, epsilon)
        index = self.replications
        channels, add = self._channels, self._writer.add_message
        with self._signals.held():
            for topic, time, text in self._encoder.messages(rep, index, self._clock):
                add(channels[topic], time, text.encode(), time)
        self.replications += 1
        self.steps += len(rep.actions)
        self._clock += (len(rep.actions) + 1) * STEP_NS
        return index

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

    def close(self, status: str = "complete") -> Path:
        """Finish the file and rename it to ``path`` (idempotent)."""
        if self._writer is None:
            return self.path
        writer, stream, self._writer = self._writer, self._stream, None
        try:
            with self._signals.held():
                try:
                    writer.add_metadata(END_RECORD, {"status": status, "replications": str(self.replications),
                                                     "steps": str(self.steps)})
                    writer.finish()
                    stream.flush()
                    os.fsync(stream.fileno())
                finally:
                    stream.close()
                os.replace(self.partial_path, self.path)
        finally:
            self._signals.restore()
        return self.path


# --------------------------------------------------------------------------- recording


@torch.no_grad()
def play_steps(env, policy, scenarios: TensorDictBase | None = None) -> tuple[TensorDict, torch.Tensor]:
    """One replication per sub-env, like ``wh_rl.rollouts.play_replications``, keeping every step.

    Returns ``steps`` ``[B, T]`` (the ``BATCH_KEYS`` of each transition; a sub-env's
    entries after its end are to be ignored) and ``lengths`` ``[B]``: replication ``b``
    is ``steps[b, :lengths[b]]``.
    """
    td = env.reset(scenarios.clone() if scenarios is not None else None)
    batch = env.batch_size[0]
    lengths = torch.zeros(batch, dtype=torch.long, device=env.device)
    finished = torch.zeros(batch, dtype=torch.bool, device=env.device)
    recorded = []
    while not finished.all():
        td = env.step(policy(td))
        recorded.append(td.select(*BATCH_KEYS, strict=False).clone())
        done = td["next", "done"].squeeze(-1) & ~finished
        lengths[done] = len(recorded)
        finished |= done
        td = step_mdp(td)
    return torch.stack(recorded, dim=1).cpu(), lengths.cpu()


def _summary(steps: TensorDict, lengths: torch.Tensor) -> TensorDict:
    """``play_replications``' summary of each replication from its steps."""
    last = steps[torch.arange(lengths.numel()), lengths - 1]
    summary = steps[:, 0].select(*SUMMARY_KEYS)
    summary.update({"selected_task": last["next", "selected_task"], "steps": lengths,
                    "return": last["next", "episode_reward"].squeeze(-1)})
    return summary


def record_replications(
    env,
    policy,
    path: str | os.PathLike,
    *,
    replications: int,
    config=None,
    scenarios: TensorDictBase | None = None,
    epsilon: float | None = None,
) -> TensorDict:
    """Play ``replications`` replications, ``env.batch_size`` at a time, and record them all.

    ``env`` is a ``make_env`` env; ``policy`` a TorchRL module writing ``action`` (and,
    for the DQN actor, ``action_value``); ``scenarios`` (optional) ``vehicle_position``
    ``[N, 2]`` and ``task_positions`` ``[N, K, 2]`` to start from; ``epsilon`` the
    exploration rate to record with each step; ``config`` the run's config for the
    metadata. Returns the same summary as ``wh_rl.rollouts.play_blocks``. An interrupted
    run keeps the replications of the blocks already played.
    """
    batch = env.batch_size[0]
    if replications < 1 or replications % batch:
        raise ValueError(f"replications={replications} is not a positive multiple of the env batch size {batch}")
    if scenarios is not None and scenarios.batch_size[:1] != torch.Size([replications]):
        raise ValueError(f"scenarios must hold {replications} replications, got batch size {tuple(scenarios.batch_size)}")
    summaries = []
    with TraceWriter(path, env, config=config) as trace:
        for first in range(0, replications, batch):
            block = None if scenarios is None else scenarios[first:first + batch]
            steps, lengths = play_steps(env, policy, block)
            trace.add_batch(steps, epsilon=epsilon)
            summaries.append(_summary(steps, lengths))
    return torch.cat(summaries)
