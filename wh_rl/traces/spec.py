"""What a trace is made of: its topics and metadata records, and the env it was recorded on (``TraceSpec``).

Shared by the writer, the reader and the fleet's trace. Format version 2 writes Foxglove's own messages
(Grid, SceneUpdate, FrameTransform, Log) through foxglove-sdk, protobuf-encoded; version 1 wrote them as
JSON. Both carry the same ``/wh_rl/*`` JSON records and metadata, which is all ``wh_rl.replay`` reads.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from foxglove.channels import FrameTransformChannel, GridChannel, LogChannel, SceneUpdateChannel
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import CatFrames, StepCounter

import wh_rl
from wh_rl.config import CodesConfig, Config, EnvConfig, LayoutConfig, RewardsConfig
from wh_rl.warehouse.env import ACTIONS
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import Layout, parse_layout
from wh_rl.warehouse.metrics import FT_THRESHOLDS

TRACE_FORMAT_VERSION = 2
READABLE_FORMAT_VERSIONS = (1, 2)
"""Version 1: the Foxglove topics in JSON (before foxglove-sdk); the ``/wh_rl/*`` records are the same."""
STEP_NS = 100_000_000
"""Simulated duration of one action step: 100 ms."""
PARTIAL_SUFFIX = ".partial"
PROFILE = "wh_rl"
WRITER = f"wh_rl {wh_rl.__version__}"
"""The ``writer`` field of a trace's own metadata record (``wh_rl.trace``, ``wh_rl.shift``)."""

LAYOUT_TOPIC, VISITED_TOPIC, SCENE_TOPIC, LOG_TOPIC = "/layout", "/visited", "/scene", "/log"
TRANSFORM_TOPIC = "/tf"
REPLICATION_TOPIC, STEP_TOPIC, OUTCOME_TOPIC = "/wh_rl/replication", "/wh_rl/step", "/wh_rl/outcome"
TRAINING_TOPIC = "/wh_rl/training"
"""The training curve (greedy evaluations and training blocks), for the Plot panel."""

# Metadata record names.
TRACE_RECORD, LAYOUT_RECORD, ENV_RECORD, CONFIG_RECORD, END_RECORD = (
    "wh_rl.trace", "wh_rl.layout", "wh_rl.env", "wh_rl.config", "wh_rl.end")


# ----------------------------------------------------------------- our own records' schemas
# JSON schemas in the subset Foxglove parses: no $ref, no arrays of arrays, no type lists; an absent
# optional field is simply left out. Foxglove's own messages use the SDK's schemas.

_NUMBER, _INTEGER, _STRING, _BOOLEAN = ({"type": t} for t in ("number", "integer", "string", "boolean"))


def object_schema(title: str, properties: dict, required: list[str] | None = None) -> dict:
    return {"type": "object", "title": title, "properties": properties,
            "required": list(properties) if required is None else required}


def array_schema(items: dict) -> dict:
    return {"type": "array", "items": items}


_CELL = object_schema("wh_rl.Cell", {"row": _INTEGER, "col": _INTEGER})

SCHEMAS: dict[str, dict] = {
    "wh_rl.Replication": object_schema("wh_rl.Replication", {
        "replication": _INTEGER, "start": _CELL,
        "tasks": array_schema(object_schema("wh_rl.Task", {"row": _INTEGER, "col": _INTEGER, "distance": _INTEGER}))}),
    "wh_rl.Step": object_schema("wh_rl.Step", {
        "replication": _INTEGER, "step": _INTEGER, "row": _INTEGER, "col": _INTEGER, "action": _INTEGER,
        "action_name": _STRING, "reward": _NUMBER, "return": _NUMBER, "terminated": _BOOLEAN, "truncated": _BOOLEAN,
        "selected_task": _INTEGER, "epsilon": _NUMBER,
        "q_values": object_schema("wh_rl.QValues", {name: _NUMBER for name in ACTIONS})},
        required=["replication", "step", "row", "col", "action", "action_name", "reward", "return", "terminated",
                  "truncated", "selected_task"]),
    "wh_rl.Outcome": object_schema("wh_rl.Outcome", {
        "replication": _INTEGER, "steps": _INTEGER, "selected_task": _INTEGER, "return": _NUMBER,
        "terminated": _BOOLEAN, "truncated": _BOOLEAN, "success": _BOOLEAN, "regret_cells": _INTEGER,
        "regret_ft": _NUMBER},
        required=["replication", "steps", "selected_task", "return", "terminated", "truncated", "success",
                  "regret_cells"]),
    "wh_rl.Training": object_schema("wh_rl.Training", {
        "kind": _STRING, "replications": _INTEGER, "frames": _INTEGER, "epsilon": _NUMBER,
        **{f"within_{ft}ft": _NUMBER for ft in FT_THRESHOLDS},
        "no_selection": _NUMBER, "mean_steps": _NUMBER}, required=["kind", "replications", "frames"]),
}

FOXGLOVE_CHANNELS = {LAYOUT_TOPIC: GridChannel, TRANSFORM_TOPIC: FrameTransformChannel, VISITED_TOPIC: GridChannel,
                     SCENE_TOPIC: SceneUpdateChannel, LOG_TOPIC: LogChannel}
OWN_TOPICS = {REPLICATION_TOPIC: "wh_rl.Replication", STEP_TOPIC: "wh_rl.Step", OUTCOME_TOPIC: "wh_rl.Outcome",
              TRAINING_TOPIC: "wh_rl.Training"}
TOPIC_SCHEMAS = {LAYOUT_TOPIC: "foxglove.Grid", TRANSFORM_TOPIC: "foxglove.FrameTransform", VISITED_TOPIC: "foxglove.Grid",
                 SCENE_TOPIC: "foxglove.SceneUpdate", LOG_TOPIC: "foxglove.Log", **OWN_TOPICS}
"""Each topic's schema name (Foxglove's panels pick a topic up by it)."""
CHANNELS = {**FOXGLOVE_CHANNELS, **{topic: SCHEMAS[name] for topic, name in OWN_TOPICS.items()}}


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
    def from_env(cls, env) -> TraceSpec:
        """The spec of a ``make_env`` env (its base env and transforms)."""
        base = env.base_env
        frames = [t for t in env.transform if isinstance(t, CatFrames)]
        counters = [t for t in env.transform if isinstance(t, StepCounter)]
        if len(frames) != 1 or len(counters) != 1:
            raise ValueError("recording needs a wh_rl.warehouse.factory.make_env env (one CatFrames and one StepCounter "
                             "transform)")
        if len(base.layouts) > 1:
            raise ValueError(f"a trace records one layout; this env has {len(base.layouts)}")
        return cls(base.layout, base.task_count, frames[0].N, counters[0].max_steps, base.codes, base.rewards)

    def metadata(self) -> dict[str, dict[str, str]]:
        """The ``wh_rl.layout`` and ``wh_rl.env`` metadata records (MCAP metadata values are strings)."""
        return {
            LAYOUT_RECORD: layout_record(self.layout),
            ENV_RECORD: {"task_count": str(self.task_count), "frame_stack": str(self.frame_stack),
                         "max_steps": str(self.max_steps), "codes": json.dumps(asdict(self.codes)),
                         "rewards": json.dumps(asdict(self.rewards)), "actions": json.dumps(list(ACTIONS))},
        }

    @classmethod
    def from_metadata(cls, records: dict[str, dict[str, str]], source: str) -> TraceSpec:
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


def layout_record(layout: Layout) -> dict[str, str]:
    """The ``wh_rl.layout`` metadata record: the map as text, so a trace is self-describing."""
    return {"name": layout.name, "map": layout.ascii_map, "cell_ft": repr(layout.cell_ft),
            "height": str(layout.height), "width": str(layout.width)}


def compact_json(value) -> str:
    """JSON text of one of our own records: compact, NaN and Infinity refused (they break the viewer)."""
    return json.dumps(value, allow_nan=False, separators=(",", ":"))


def config_json(config) -> str:
    """A run's config (a ``Config``, an OmegaConf config or a plain dict) as JSON text."""
    if isinstance(config, DictConfig):
        config = OmegaConf.to_container(config, resolve=True)
    elif not isinstance(config, dict):
        config = OmegaConf.to_container(OmegaConf.structured(config))
    return json.dumps(config, allow_nan=False, sort_keys=True)
