"""Episode traces: recording (wh_rl.traces.record, wh_rl.traces.writer, wh_rl.traces.scene, wh_rl.traces.spec),
reading back (wh_rl.traces.reader) and replay (wh_rl.replay).

Foxglove's topics are protobuf (foxglove-sdk); ``messages`` decodes them with the official
Python decoder (mcap-protobuf-support) into the JSON shape Foxglove's JSON schemas describe.
The Foxglove checks run Node helpers in tests/js (the official @foxglove/schemas, ajv,
protobufjs and the TypeScript reader @mcap/core); npm installs them on first use. They skip
where node or npm is missing, and fail instead when WH_RL_REQUIRE_NPM=1 (CI).

tests/data/small_trace.mcap is a version-1 trace (the Foxglove topics in JSON, written before
foxglove-sdk), kept as shipped so that every reading test proves old traces still read.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from google.protobuf.message import Message
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.utils import step_mdp
from torchrl.objectives import DQNLoss

import wh_rl
import wh_rl.traces.writer as wh_trace
from wh_rl.config import Config, EnvConfig, LayoutConfig
from wh_rl.learner.models import make_actor
from wh_rl.replay import main
from wh_rl.traces.reader import TraceError, check_trace, load_replay_buffer, read_trace, show
from wh_rl.traces.record import record_replications
from wh_rl.traces.scene import DISPLAY_FRAME_ID
from wh_rl.traces.spec import SCHEMAS, STEP_NS, TOPIC_SCHEMAS, TRACE_FORMAT_VERSION, TraceSpec
from wh_rl.traces.writer import BATCH_KEYS, TraceWriter
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.rollouts import play_replications, play_steps

ROOT = Path(__file__).resolve().parents[2]
JS_DIR = ROOT / "tests" / "js"
SMALL_TRACE = ROOT / "tests" / "data" / "small_trace.mcap"
FOXGLOVE_LAYOUT = ROOT / "conf" / "foxglove" / "wh_rl_layout.json"

CFG = Config(task_count=2, layout=LayoutConfig(name="small"), env=EnvConfig(max_steps=12), device="cpu")
UP, DOWN, LEFT, RIGHT = range(4)
# Three scenarios on the small map and the actions each one plays:
# 0 bumps into the wall, revisits its start and reaches the closest task T0 (success);
# 1 walks to the farther task T1, 4 cells (20 ft) longer than T0 (a miss);
# 2 bumps and turns back and forth until the 12-step limit (no selection).
SCENARIOS = TensorDict({
    "vehicle_position": torch.tensor([[8, 4], [5, 1], [1, 8]]),
    "task_positions": torch.tensor([[[8, 2], [1, 6]], [[4, 1], [5, 6]], [[3, 8], [6, 1]]]),
}, batch_size=[3])
PLANS = [[DOWN, UP, DOWN, LEFT, LEFT], [RIGHT] * 5, [UP, LEFT, RIGHT] * 4]
TRAINER_KEYS = {
    "observation", "action", "vehicle_position", "task_positions", "task_distances", "selected_task", "step_count",
    "episode_reward", "done", "terminated", "truncated",
    *(("next", key) for key in ("observation", "vehicle_position", "task_positions", "task_distances", "selected_task",
                                "step_count", "episode_reward", "reward", "done", "terminated", "truncated")),
}
"""The keys a Collector batch of a make_env env holds, besides the policy's outputs."""


class PlannedActions(nn.Module):
    """Replaces each sub-env's greedy action by its plan's action at that step (as ε = 1 would)."""

    def __init__(self, plans: list[list[int]]):
        super().__init__()
        longest = max(map(len, plans))
        self.register_buffer("plans", torch.tensor([plan + [UP] * (longest - len(plan)) for plan in plans]))

    def forward(self, step_count: torch.Tensor) -> torch.Tensor:
        return self.plans.gather(1, step_count.clamp(max=self.plans.shape[1] - 1)).squeeze(1)


def planned_policy(env) -> TensorDictSequential:
    """The paper CNN's Q-values (random weights, seed 0) with the planned actions."""
    torch.manual_seed(0)
    actor = make_actor(CFG, env)
    return TensorDictSequential(actor, TensorDictModule(PlannedActions(PLANS), in_keys=["step_count"], out_keys=["action"]))


def small_env():
    return make_env(CFG, num_envs=3, seed=0)


def record_small_trace(path: Path) -> TensorDict:
    """The recipe of tests/data/small_trace.mcap."""
    env = small_env()
    return record_replications(env, planned_policy(env), path, replications=3, config=CFG, scenarios=SCENARIOS,
                               epsilon=1.0)


def env_transitions() -> list[TensorDict]:
    """Each scenario's transitions straight from the env (frame stacks included), by replication."""
    env = small_env()
    policy = planned_policy(env)
    td = env.reset(SCENARIOS.clone())
    steps = []
    with torch.no_grad():
        for _ in range(CFG.env.max_steps):
            td = env.step(policy(td))
            steps.append(td.clone())
            td = step_mdp(td)
    stacked = torch.stack(steps, dim=1)
    return [stacked[b, :len(plan)] for b, plan in enumerate(PLANS)]


def as_json(message: Message):
    """A decoded protobuf message in the shape of Foxglove's JSON schemas: every field (defaults
    included), enums as numbers, bytes as base64, times as {"sec", "nsec"}."""
    if message.DESCRIPTOR.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
        return {"sec": message.seconds, "nsec": message.nanos}
    value = {}
    for field in message.DESCRIPTOR.fields:
        item = getattr(message, field.name)
        convert = (as_json if field.message_type is not None else
                   (lambda b: base64.b64encode(b).decode()) if field.type == field.TYPE_BYTES else
                   int if field.enum_type is not None else (lambda x: x))
        value[field.name] = [convert(x) for x in item] if field.is_repeated else convert(item)
    return value


def messages(path: Path) -> list[tuple[str, int, dict]]:
    """Every message as (topic, log time, decoded): JSON with NaN and Infinity refused, protobuf
    with the official decoder."""
    def refuse(constant):
        raise ValueError(f"{constant} in a message")

    decoders, decoded = DecoderFactory(), []
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream, validate_crcs=True).iter_messages():
            if channel.message_encoding == "json":
                decoded.append((channel.topic, message.log_time, json.loads(message.data, parse_constant=refuse)))
            else:
                decode = decoders.decoder_for(channel.message_encoding, schema)
                decoded.append((channel.topic, message.log_time, as_json(decode(message.data))))
    return decoded


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: the machine is shared and tiny batches only lose from threading."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def small_trace(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("trace") / "small.mcap"
    record_small_trace(path)
    return path


# ------------------------------------------------------------------------ recording


def test_round_trip_positions_actions_rewards_selections(small_trace):
    trace = read_trace(small_trace)
    assert [rep.index for rep in trace.replications] == [0, 1, 2]
    for rep, truth, scenario in zip(trace.replications, env_transitions(), SCENARIOS):
        assert rep.start == tuple(scenario["vehicle_position"].tolist())
        assert rep.tasks == [tuple(p) for p in scenario["task_positions"].tolist()]
        assert rep.distances == truth["task_distances"][0].tolist()
        assert list(zip(rep.steps["row"], rep.steps["col"])) == [tuple(p) for p in truth["next", "vehicle_position"].tolist()]
        assert rep.steps["action"] == truth["action"].tolist() == PLANS[rep.index]
        assert torch.equal(torch.tensor(rep.steps["reward"], dtype=torch.float32), truth["next", "reward"].squeeze(-1))
        assert torch.equal(torch.tensor(rep.steps["return"], dtype=torch.float32),
                           truth["next", "episode_reward"].squeeze(-1))
        assert rep.steps["selected_task"] == truth["next", "selected_task"].tolist()
    assert [rep.distances for rep in trace.replications] == [[2, 9], [1, 5], [2, 12]]
    assert [rep.steps["reward"] for rep in trace.replications][0] == [-1.0, -0.01, -0.05, -0.01, 1.0]
    assert [rep.steps["reward"] for rep in trace.replications][2] == [-1.0, -0.01, -0.05] + [-1.0, -0.05, -0.05] * 3
    outcomes = [rep.outcome for rep in trace.replications]
    assert outcomes == [
        {"replication": 0, "steps": 5, "selected_task": 0, "return": -0.06999993, "terminated": True, "truncated": False,
         "success": True, "regret_cells": 0, "regret_ft": 0.0},
        {"replication": 1, "steps": 5, "selected_task": 1, "return": 0.96, "terminated": True, "truncated": False,
         "success": False, "regret_cells": 4, "regret_ft": 20.0},
        {"replication": 2, "steps": 12, "selected_task": -1, "return": -4.36, "terminated": False, "truncated": True,
         "success": False, "regret_cells": -1},
    ]


def test_record_returns_play_replications_summary(tmp_path):
    recorded = record_small_trace(tmp_path / "t.mcap")
    env = small_env()
    played = play_replications(env, planned_policy(env), SCENARIOS)
    assert set(recorded.keys()) == set(played.keys())
    for key in played.keys():
        assert torch.equal(recorded[key], played[key]), key
    assert recorded["steps"].tolist() == [5, 5, 12] and recorded["selected_task"].tolist() == [0, 1, -1]


def test_simulated_time_is_integer_and_sequential(small_trace):
    starts = [t for topic, t, _ in messages(small_trace) if topic == "/wh_rl/replication"]
    assert starts == [0, 6 * STEP_NS, 12 * STEP_NS]  # 5 steps + 1, then 5 + 1
    steps = [(m["replication"], m["step"], t) for topic, t, m in messages(small_trace) if topic == "/wh_rl/step"]
    assert all(t == starts[rep] + step * STEP_NS for rep, step, t in steps)
    ends = [(m["replication"], t) for topic, t, m in messages(small_trace) if topic == "/wh_rl/outcome"]
    assert ends == [(0, 5 * STEP_NS), (1, 11 * STEP_NS), (2, 24 * STEP_NS)]


def test_messages_are_strict_json_with_q_values_and_epsilon(small_trace):
    steps = [m for topic, _, m in messages(small_trace) if topic == "/wh_rl/step"]
    assert len(steps) == 22
    assert all(m["epsilon"] == 1.0 and set(m["q_values"]) == {"up", "down", "left", "right"} for m in steps)
    assert [m["action_name"] for m in steps[:5]] == ["down", "up", "down", "left", "left"]
    env = small_env()
    policy = planned_policy(env)
    with torch.no_grad():
        td = policy(env.reset(SCENARIOS.clone()))
    first = [m for m in steps if m["step"] == 1]
    for m, q in zip(first, td["action_value"]):
        assert torch.equal(torch.tensor([m["q_values"][a] for a in ("up", "down", "left", "right")]), q)


class NaNQValues(nn.Module):
    """Q-values that are NaN at odd steps, as a diverged network might give."""

    def forward(self, step_count: torch.Tensor) -> torch.Tensor:
        q = torch.zeros(step_count.shape[0], 4)
        q[(step_count.squeeze(1) % 2) == 1] = float("nan")
        return q


def test_no_nan_ever_written_and_optional_fields_left_out(tmp_path):
    env = small_env()
    planned = TensorDictModule(PlannedActions(PLANS), in_keys=["step_count"], out_keys=["action"])
    with_nan = TensorDictSequential(TensorDictModule(NaNQValues(), in_keys=["step_count"], out_keys=["action_value"]),
                                    planned)
    record_replications(env, with_nan, tmp_path / "nan.mcap", replications=3, scenarios=SCENARIOS)
    steps = [m for topic, _, m in messages(tmp_path / "nan.mcap") if topic == "/wh_rl/step"]
    # step s was decided at step_count s - 1: NaN for even s, so only odd steps carry Q-values
    assert [m["step"] for m in steps if "q_values" in m] == [1, 3, 5, 1, 3, 5, 1, 3, 5, 7, 9, 11]
    assert not any("epsilon" in m for m in steps)
    record_replications(small_env(), planned, tmp_path / "random.mcap", replications=3, scenarios=SCENARIOS)
    steps = [m for topic, _, m in messages(tmp_path / "random.mcap") if topic == "/wh_rl/step"]
    assert len(steps) == 22 and not any("q_values" in m for m in steps)


def test_mcap_is_chunked_indexed_zstd_and_crc_checked(small_trace, tmp_path):
    with open(small_trace, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        counts = {channel.topic: summary.statistics.channel_message_counts[channel.id]
                  for channel in summary.channels.values()}
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count == 90
    assert counts == {"/layout": 3, "/tf": 3, "/visited": 25, "/scene": 25, "/log": 6, "/wh_rl/replication": 3,
                      "/wh_rl/step": 22, "/wh_rl/outcome": 3}
    # every topic but the training curve (a channel with no message is not written)
    assert {summary.schemas[c.schema_id].name for c in summary.channels.values()} == set(TOPIC_SCHEMAS.values()) - {
        "wh_rl.Training"}
    foxglove = {c.topic for c in summary.channels.values() if summary.schemas[c.schema_id].name.startswith("foxglove.")}
    assert foxglove == {"/layout", "/tf", "/visited", "/scene", "/log"}  # foxglove-sdk's typed messages
    assert {(c.message_encoding, summary.schemas[c.schema_id].encoding) for c in summary.channels.values()
            if c.topic in foxglove} == {("protobuf", "protobuf")}
    assert {(c.message_encoding, summary.schemas[c.schema_id].encoding) for c in summary.channels.values()
            if c.topic not in foxglove} == {("json", "jsonschema")}
    assert summary.chunk_indexes and all(chunk.compression == "zstd" and chunk.message_index_offsets
                                         for chunk in summary.chunk_indexes)
    # A chunk whose stored CRC is wrong is refused, by the reader and by read_trace.
    damaged = tmp_path / "damaged.mcap"
    data = bytearray(small_trace.read_bytes())
    crc_at = summary.chunk_indexes[0].chunk_start_offset + 1 + 8 + 8 + 8 + 8  # opcode, length, times, size
    data[crc_at] ^= 0xFF
    damaged.write_bytes(bytes(data))
    with open(damaged, "rb") as stream, pytest.raises(CRCValidationError, match="crc validation failed in Chunk"):
        list(make_reader(stream, validate_crcs=True).iter_messages())
    with pytest.raises(TraceError, match=r"damaged MCAP file \(CRCValidationError: crc validation failed in Chunk"):
        read_trace(damaged)


def test_metadata_makes_the_trace_self_describing(small_trace):
    with open(small_trace, "rb") as stream:
        records = {r.name: dict(r.metadata) for r in make_reader(stream).iter_metadata()}
    assert TRACE_FORMAT_VERSION == 2
    assert records["wh_rl.trace"] == {"format_version": "2", "step_ns": "100000000", "frame_id": "map",
                                      "writer": f"wh_rl {wh_rl.__version__}"}
    layout = small_env().base_env.layout
    assert records["wh_rl.layout"] == {"name": "small", "map": layout.ascii_map, "cell_ft": "5.0", "height": "10",
                                       "width": "10"}
    assert records["wh_rl.env"] == {
        "task_count": "2", "frame_stack": "4", "max_steps": "12", "actions": '["up", "down", "left", "right"]',
        "codes": '{"free": 0, "obstacle": -1, "visited": -5, "task": 100, "vehicle": 33}',
        "rewards": '{"task": 1.0, "obstacle": -1.0, "revisit": -0.05, "step": -0.01}'}
    config = json.loads(records["wh_rl.config"]["json"])
    assert config["task_count"] == 2 and config["layout"]["name"] == "small" and config["env"]["max_steps"] == 12
    assert records["wh_rl.end"] == {"status": "complete", "replications": "3", "steps": "22"}
    spec = TraceSpec.from_metadata(records, source="test")
    assert spec.layout.rows == layout.rows and spec.layout.cell_ft == 5.0
    assert (spec.task_count, spec.frame_stack, spec.max_steps) == (2, 4, 12)
    assert spec == TraceSpec(spec.layout, 2, 4, 12, CFG.env.codes, CFG.env.rewards)


def test_writer_refuses_what_is_not_one_replication(tmp_path):
    steps, lengths = play_steps(small_env(), planned_policy(small_env()), SCENARIOS, BATCH_KEYS)
    with TraceWriter(tmp_path / "t.mcap", small_env()) as trace:
        with pytest.raises(ValueError, match=r"transitions lack \[\('next', 'reward'\)\]"):
            trace.add_replication(steps[0, :5].exclude(("next", "reward")))
        with pytest.raises(ValueError, match=r"must be \[T\] with T >= 1, got batch size \(3, 5\)"):
            trace.add_replication(steps[:, :5])
        for unfinished_or_two in (steps[0, :4], torch.cat([steps[0, :5], steps[1, :5]])):
            with pytest.raises(ValueError, match="exactly one replication: done at the last step and only there"):
                trace.add_replication(unfinished_or_two)
        with pytest.raises(ValueError, match=r"a batch must be \[B, T\] \(sub-env, time\), got batch size \(5,\)"):
            trace.add_batch(steps[0, :5])
        with pytest.raises(ValueError, match="a batch needs 'step_count'"):
            trace.add_batch(steps.exclude("step_count"))
        assert trace.add_replication(steps[1, :5]) == 0
    assert [rep.outcome["selected_task"] for rep in read_trace(tmp_path / "t.mcap").replications] == [1]
    with pytest.raises(ValueError, match="replications=4 is not a positive multiple of the env batch size 3"):
        record_replications(small_env(), planned_policy(small_env()), tmp_path / "u.mcap", replications=4)


def test_writer_takes_collector_batches(tmp_path):
    """The training-loop use: replications that span batches are joined, one begun before the
    writer's first batch is left out, and each replays exactly from its recorded start."""
    env = make_env(CFG, num_envs=2, seed=1)
    torch.manual_seed(0)
    collector = Collector(env, make_actor(CFG, env), frames_per_batch=2 * 5, total_frames=2 * 5 * 8,
                          auto_register_policy_transforms=False)
    batches = [data.clone() for data in collector]
    collector.shutdown()
    assert [tuple(b.shape) for b in batches] == [(2, 5)] * 8
    with TraceWriter(tmp_path / "train.mcap", env, config=CFG) as trace:
        added = [trace.add_batch(data, epsilon=0.25) for data in batches[1:]]  # joins the run at step 5
    # the replications that begin (step_count 0) at step 5 or later and end within the 40 steps
    full = torch.cat(batches, dim=1)
    finished = []  # (batch it ends in, sub-env, first step, last step)
    for b in range(2):
        begins = (full[b]["step_count"].squeeze(-1) == 0).nonzero().squeeze(-1).tolist()
        ends = full[b]["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist()
        finished += [(last // 5, b, first, last) for first in begins
                     for last in [min((e for e in ends if e >= first), default=None)] if last is not None]
    expected = sorted(f for f in finished if f[2] >= 5)
    assert any(first < 5 <= last for _, _, first, last in finished)  # one is cut by the writer's start
    assert any(first // 5 != last // 5 for _, _, first, last in expected)  # some span two batches
    assert added == [sum(1 for batch, *_ in expected if batch == k) for k in range(1, 8)]
    recorded = read_trace(tmp_path / "train.mcap")
    assert [(rep.start, rep.length) for rep in recorded.replications] == [
        (tuple(full[b, first]["vehicle_position"].tolist()), last - first + 1) for _, b, first, last in expected]
    assert check_trace(recorded) == []
    assert {m["epsilon"] for topic, _, m in messages(tmp_path / "train.mcap") if topic == "/wh_rl/step"} == {0.25}
    # every=3 (trace.every in training): the 0th, 3rd, 6th, ... of the same replications
    with TraceWriter(tmp_path / "every3.mcap", env, config=CFG) as trace:
        added = [trace.add_batch(data, every=3) for data in batches[1:]]
    assert trace.finished == len(expected) and sum(added) == len(expected[::3]) > 1
    assert [(rep.start, rep.length) for rep in read_trace(tmp_path / "every3.mcap").replications] == [
        (tuple(full[b, first]["vehicle_position"].tolist()), last - first + 1) for _, b, first, last in expected[::3]]
    with TraceWriter(tmp_path / "bad.mcap", env) as trace, pytest.raises(ValueError, match="every must be at least 1"):
        trace.add_batch(batches[1], every=0)


# ---------------------------------------------------------------- Foxglove layout


def test_grids_and_markers_share_one_geometry(small_trace):
    layout = small_env().base_env.layout
    height, width = layout.height, layout.width
    trace = read_trace(small_trace)
    by_time: dict[int, dict[str, dict]] = {}
    for topic, t, m in messages(small_trace):
        by_time.setdefault(t, {})[topic] = m
    grids = [(t, topic, m) for t, ms in by_time.items() for topic, m in ms.items() if topic in ("/layout", "/visited")]
    assert len(grids) == 3 + 25
    for _, _, grid in grids:
        data = base64.b64decode(grid["data"], validate=True)
        assert grid["frame_id"] == "map" and grid["column_count"] == width and grid["cell_stride"] == 4
        assert grid["row_stride"] == grid["cell_stride"] * grid["column_count"]
        assert len(data) == grid["row_stride"] * height
        assert grid["cell_size"] == {"x": 1.0, "y": 1.0}
        assert [(f["name"], f["offset"], f["type"]) for f in grid["fields"]] == [
            ("red", 0, 1), ("green", 1, 1), ("blue", 2, 1), ("alpha", 3, 1)]

    def cell(grid: dict, x: int, y: int) -> tuple:
        data = base64.b64decode(grid["data"])
        at = y * grid["row_stride"] + x * grid["cell_stride"]
        return tuple(data[at:at + 4])

    layout_grid = by_time[0]["/layout"]
    transforms = [(t, m) for t, ms in by_time.items() for topic, m in ms.items() if topic == "/tf"]
    starts = [t for t, ms in by_time.items() if "/layout" in ms]
    assert [t for t, _ in transforms] == starts == [0, 6 * STEP_NS, 12 * STEP_NS]  # one beside each /layout
    for t, transform in transforms:  # map_center's origin is the map's centre: (W/2, H/2) in map
        assert transform == {"timestamp": by_time[t]["/layout"]["timestamp"], "parent_frame_id": DISPLAY_FRAME_ID,
                             "child_frame_id": "map", "translation": {"x": -width / 2, "y": -height / 2, "z": 0.0},
                             "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    colours = {"#": (64, 64, 64, 255), "S": (150, 100, 50, 255), ".": (235, 235, 235, 255),
               "T": (195, 220, 245, 255)}
    for r, row in enumerate(layout.rows):  # data row y is map row H-1-y
        for c, char in enumerate(row):
            kind = "T" if layout.task_candidate[r, c] else char
            assert cell(layout_grid, c, height - 1 - r) == colours[kind], (r, c)
    assert cell(layout_grid, 1, 4) == colours["."] and cell(layout_grid, 2, 5) == colours["S"]  # map rows 5 and 4
    for rep in trace.replications:
        start = {0: 0, 1: 6, 2: 12}[rep.index] * STEP_NS
        for s in range(rep.length + 1):
            at = by_time[start + s * STEP_NS]
            visited = {(x, y) for x in range(width) for y in range(height) if cell(at["/visited"], x, y)[3]}
            path = {rep.position(t) for t in range(s + 1)}
            assert visited == {(c, height - 1 - r) for r, c in path}
            entities = {e["id"]: e for e in at["/scene"]["entities"]}
            assert list(entities) == ["vehicle", "tasks", "selection", "path"]
            assert all(e["frame_id"] == "map" for e in entities.values())
            r, c = rep.position(s)
            centre = entities["vehicle"]["cubes"][0]["pose"]["position"]
            assert (centre["x"], centre["y"]) == (c + 0.5, height - 1 - r + 0.5)
            assert (int(centre["x"]), int(centre["y"])) in visited
            edges = {frozenset((rep.position(t - 1), rep.position(t))) for t in range(1, s + 1)
                     if rep.position(t - 1) != rep.position(t)}
            assert len(entities["path"]["lines"][0]["points"]) == 2 * len(edges)
    final = {e["id"]: e for e in by_time[5 * STEP_NS]["/scene"]["entities"]}
    assert [t["text"] for t in final["tasks"]["texts"]] == ["T0: 2 cells (10 ft)", "T1: 9 cells (45 ft)"]
    highlight = final["selection"]["cubes"][0]
    assert highlight["pose"]["position"]["x"] == 2.5 and highlight["pose"]["position"]["y"] == 1.5  # T0, map (8, 2)
    assert highlight["color"]["g"] > highlight["color"]["r"]  # green: success
    missed = {e["id"]: e for e in by_time[11 * STEP_NS]["/scene"]["entities"]}["selection"]["cubes"][0]["color"]
    assert missed["r"] > missed["g"]  # red: a miss
    logs = [m["message"] for topic, _, m in messages(small_trace) if topic == "/log"]
    assert logs == [
        "replication 0: vehicle at (8, 4); T0 at (8, 2): 2 cells (10 ft), T1 at (1, 6): 9 cells (45 ft)",
        "replication 0: selected T0 after 5 steps: success (a closest task)",
        "replication 1: vehicle at (5, 1); T0 at (4, 1): 1 cells (5 ft), T1 at (5, 6): 5 cells (25 ft)",
        "replication 1: selected T1 after 5 steps: miss, 20 ft farther than the closest task T0",
        "replication 2: vehicle at (1, 8); T0 at (3, 8): 2 cells (10 ft), T1 at (6, 1): 12 cells (60 ft)",
        "replication 2: no task selected within 12 steps",
    ]


def test_own_schemas_stay_in_the_subset_foxglove_parses():
    def walk(node, path):
        if isinstance(node, dict):
            assert "$ref" not in node, path
            assert not isinstance(node.get("type"), list), path
            if node.get("type") == "array":
                assert node["items"].get("type") != "array", path
            for key, value in node.items():
                walk(value, f"{path}.{key}")
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, f"{path}[{i}]")

    for name, schema in SCHEMAS.items():
        walk(schema, name)
        assert schema["title"] == name


def test_foxglove_layout_file_uses_recorded_topics_and_fields():
    layout = json.loads(FOXGLOVE_LAYOUT.read_text())
    panels = layout["configById"]
    three_d = next(config for pid, config in panels.items() if pid.startswith("3D!"))
    assert {topic: TOPIC_SCHEMAS[topic] for topic in three_d["topics"]} == {
        "/layout": "foxglove.Grid", "/visited": "foxglove.Grid", "/scene": "foxglove.SceneUpdate"}
    assert (three_d["followTf"], three_d["cameraState"]["targetOffset"]) == (DISPLAY_FRAME_ID, [0, 0, 0])
    assert all(settings["visible"] for settings in three_d["topics"].values())
    log = next(config for pid, config in panels.items() if pid.startswith("RosOut!"))
    assert TOPIC_SCHEMAS[log["topicToRender"]] == "foxglove.Log"
    plotted = [p["value"] for pid, config in panels.items() if pid.startswith("Plot!") for p in config["paths"]]
    assert {"/wh_rl/step.reward", "/wh_rl/step.q_values.up", "/wh_rl/step.q_values.right"} <= set(plotted)
    for value in plotted:
        topic, *fields = value.split(".")
        node = SCHEMAS[TOPIC_SCHEMAS[topic]]
        for name in fields:
            node = node["properties"][name]
        assert node["type"] == "number" or node["type"] == "integer", value
    referenced = json.dumps(layout["layout"])
    assert all(pid in referenced for pid in panels)


# ------------------------------------------------------------ Node: schemas, reader


def require_node() -> str:
    """The node executable, or skip (fail when WH_RL_REQUIRE_NPM=1) where node or npm is missing."""
    missing = [tool for tool in ("node", "npm") if shutil.which(tool) is None]
    if missing:
        reason = f"{' and '.join(missing)} not found: the Foxglove schema and TypeScript MCAP reader checks need Node.js and npm"
        if os.environ.get("WH_RL_REQUIRE_NPM") == "1":
            pytest.fail(f"{reason} (WH_RL_REQUIRE_NPM=1)")
        pytest.skip(reason)
    return shutil.which("node")


@pytest.fixture(scope="session")
def node() -> str:
    """node, with the helpers' npm packages installed into tests/js/node_modules on first use."""
    node = require_node()
    dependencies = json.loads((JS_DIR / "package.json").read_text())["dependencies"]
    if not all((JS_DIR / "node_modules" / name / "package.json").is_file() for name in dependencies):
        result = subprocess.run([shutil.which("npm"), "install", "--no-audit", "--no-fund"], cwd=JS_DIR,
                                capture_output=True, text=True, timeout=600)
        if result.returncode != 0:
            pytest.fail(f"npm install in {JS_DIR} failed:\n{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    return node


def run_node(node: str, script: str, *args) -> dict:
    result = subprocess.run([node, str(JS_DIR / script), *map(str, args)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.parametrize("required", ["1", "0"])
def test_missing_node_skips_or_fails_when_required(monkeypatch, required):
    monkeypatch.setattr(shutil, "which", lambda tool: None if tool == "npm" else "/usr/bin/node")
    monkeypatch.setenv("WH_RL_REQUIRE_NPM", required)
    outcome = pytest.fail.Exception if required == "1" else pytest.skip.Exception
    with pytest.raises(outcome, match="npm not found"):
        require_node()


def test_typescript_reader_and_official_schemas_accept_every_message(node, small_trace):
    report = run_node(node, "check_trace.mjs", small_trace)
    assert report["invalid"] == []
    assert report["profile"] == "wh_rl" and report["compression"] == ["zstd"] and report["chunks"] >= 1
    digests = {}
    for topic, t, raw in raw_messages(small_trace):
        digests.setdefault(topic, hashlib.sha256()).update(f"{t}\n".encode() + raw + b"\n")
    assert report["digests"] == {topic: digest.hexdigest() for topic, digest in digests.items()}
    assert report["messages"] == 90 and report["statisticsMessageCount"] == "90"
    recorded = {topic: name for topic, name in TOPIC_SCHEMAS.items() if topic != "/wh_rl/training"}
    assert {topic: (s["name"], s["official"]) for topic, s in report["schemas"].items()} == {
        topic: (name, name.startswith("foxglove.")) for topic, name in recorded.items()}
    for topic, schema in report["schemas"].items():
        if schema["official"]:  # foxglove-sdk's protobuf schema has exactly the official message's fields
            assert (schema["encoding"], schema["messageEncoding"]) == ("protobuf", "protobuf"), topic
            assert sorted(schema["stored"]["protobufFields"]) == sorted(schema["officialFields"]), topic
        else:
            assert schema["stored"] == SCHEMAS[recorded[topic]], topic
    assert report["metadata"]["wh_rl.end"] == {"status": "complete", "replications": "3", "steps": "22"}


def test_typescript_reader_reads_the_version_1_trace(node):
    """The shipped version-1 trace (Foxglove's topics as JSON) still validates as it did."""
    report = run_node(node, "check_trace.mjs", SMALL_TRACE)
    assert report["invalid"] == [] and report["messages"] == 90
    assert {s["encoding"] for s in report["schemas"].values()} == {"jsonschema"}


def raw_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as stream:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(stream).iter_messages(log_time_order=True)]


def test_schema_check_reports_an_invalid_message(node, tmp_path):
    """The ajv check is not vacuous: a Grid without data and a Log with a wrong level are reported
    (checked against the official schemas, whatever schema the file stores)."""
    path = tmp_path / "bad.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start()
        grid = writer.register_channel("/g", "json", writer.register_schema(
            "foxglove.Grid", "jsonschema", b'{"type":"object"}'))
        log = writer.register_channel("/l", "json", writer.register_schema(
            "foxglove.Log", "jsonschema", b'{"type":"object"}'))
        writer.add_message(grid, 0, b'{"timestamp":{"sec":0,"nsec":0},"frame_id":"map"}', 0)
        writer.add_message(log, 1, b'{"timestamp":{"sec":0,"nsec":1},"level":9,"message":"x","name":"n",'
                                   b'"file":"","line":0}', 1)
        writer.finish()
    invalid = run_node(node, "check_trace.mjs", path)["invalid"]
    assert [(i["topic"], i["logTime"]) for i in invalid] == [("/g", "0"), ("/l", "1")]
    assert {e["params"].get("missingProperty") for e in invalid[0]["errors"]} >= {"data", "pose", "fields"}


# ------------------------------------------------------------------ replay buffer


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_replay_buffer_holds_the_trainers_transitions(small_trace):
    buffer = load_replay_buffer(small_trace, batch_size=8)
    assert len(buffer) == 22
    stored = buffer[:]
    truth = torch.cat(env_transitions())
    assert set(stored.keys(include_nested=True, leaves_only=True)) >= TRAINER_KEYS
    for key in TRAINER_KEYS:
        assert stored[key].dtype == truth[key].dtype and torch.equal(stored[key], truth[key]), key
    assert stored["observation"].shape == (22, 4, 10, 10) and stored["observation"].dtype == torch.int8
    assert stored["next", "reward"].shape == (22, 1) and stored["next", "done"].dtype == torch.bool
    # oldest frame first: at the first step every frame is the start; the newest shows the bump
    first = stored[0]
    assert torch.equal(first["observation"][0], first["observation"][3])
    assert int(first["observation"][3, 8, 4]) == 33 and int(first["observation"][3, 8, 2]) == 100
    assert int(stored[2]["observation"][3, 7, 4]) == 33 and int(stored[2]["observation"][3, 8, 4]) == -5
    env = small_env()
    loss = DQNLoss(make_actor(CFG, env), delay_value=True, double_dqn=True)
    assert torch.isfinite(loss(buffer.sample())["loss"])


def test_replay_buffer_from_a_folder_skips_unfinished_files(small_trace, tmp_path):
    for name in ("a.mcap", "b.mcap"):
        shutil.copy(small_trace, tmp_path / name)
    (tmp_path / "c.mcap.partial").write_bytes(small_trace.read_bytes()[:1000])
    with pytest.warns(UserWarning, match=r"c\.mcap\.partial: skipped: unfinished trace"):
        buffer = load_replay_buffer(tmp_path)
    assert len(buffer) == 44
    assert torch.equal(buffer[:22]["action"], buffer[22:]["action"])


# ------------------------------------------------------------ interrupts, kill -9


def test_sigterm_mid_replication_is_held_then_the_file_is_finished(tmp_path, monkeypatch):
    steps, lengths = play_steps(small_env(), planned_policy(small_env()), SCENARIOS, BATCH_KEYS)
    original = wh_trace._Encoder.messages

    def signalled(self, rep, index, t0):
        for n, message in enumerate(original(self, rep, index, t0)):
            if n == 7:
                os.kill(os.getpid(), signal.SIGTERM)
            yield message

    monkeypatch.setattr(wh_trace._Encoder, "messages", signalled)
    before = signal.getsignal(signal.SIGTERM)
    path = tmp_path / "t.mcap"
    with pytest.raises(KeyboardInterrupt):
        with TraceWriter(path, small_env()) as trace:
            trace.add_replication(steps[0, :5])
            trace.add_replication(steps[1, :5])  # never reached: the signal ends the run after replication 0
    assert signal.getsignal(signal.SIGTERM) == before
    assert not path.with_name("t.mcap.partial").exists()
    recorded = read_trace(path)
    assert recorded.status == "interrupted"
    assert [(rep.length, rep.outcome is not None) for rep in recorded.replications] == [(5, True)]
    assert check_trace(recorded) == []


def test_an_exception_still_finishes_the_file(tmp_path):
    path = tmp_path / "t.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        with TraceWriter(path, small_env()):
            raise RuntimeError("boom")
    recorded = read_trace(path)
    assert recorded.status == "failed (RuntimeError)" and recorded.replications == []


KILLED_WRITER = """
import sys, time, torch
from wh_rl.config import Config, EnvConfig, LayoutConfig
from wh_rl.warehouse.factory import make_env
from wh_rl.traces.writer import BATCH_KEYS, TraceWriter
from wh_rl.warehouse.rollouts import play_steps
cfg = Config(task_count=2, layout=LayoutConfig(name="small"), env=EnvConfig(max_steps=12), device="cpu")
env = make_env(cfg, num_envs=1, seed=0)
with TraceWriter(sys.argv[1], env) as trace:
    steps, lengths = play_steps(env, lambda td: td.set("action", torch.zeros(1, dtype=torch.long)), keys=BATCH_KEYS)
    trace.add_replication(steps[0, :int(lengths[0])])
    print("written", flush=True)
    time.sleep(120)
"""


def test_killed_writer_leaves_a_partial_file_that_is_reported_and_replaced(tmp_path, capsys):
    path = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "written"
    finally:
        proc.kill()  # SIGKILL: no finally runs
        proc.wait(timeout=30)
    partial = tmp_path / "run.mcap.partial"
    assert proc.returncode == -signal.SIGKILL and partial.is_file() and not path.exists()
    assert main([str(path)]) == 2
    assert capsys.readouterr().err == (
        f"wh_rl.replay: error: {path}: no such trace file; run.mcap.partial is an unfinished trace "
        "(its writer was killed before finishing)\n")
    assert main([str(partial)]) == 2
    assert capsys.readouterr().err == (
        f"wh_rl.replay: error: {partial}: unfinished trace: the file ends without the MCAP footer "
        "(its writer was killed before finishing); record it again\n")
    record_small_trace(path)  # the next run writes the same path
    assert not partial.exists()
    assert [rep.length for rep in read_trace(path).replications] == [5, 5, 12]


# ------------------------------------------------------------------- replay CLI


SHIPPED_LISTING = f"""\
{SMALL_TRACE}: wh_rl trace v1 (complete), layout small 10x10 (5 ft cells), 2 tasks, 3 replications, 22 steps
  rep steps  start     tasks (position: distance)               selected outcome  regret
    0     5  (8, 4)    T0 (8, 2): 10 ft, T1 (1, 6): 45 ft       T0       success  0 ft
    1     5  (5, 1)    T0 (4, 1): 5 ft, T1 (5, 6): 25 ft        T1       miss     20 ft
    2    12  (1, 8)    T0 (3, 8): 10 ft, T1 (6, 1): 60 ft       -        none     -
within 0 ft 33.3%, 5 ft 33.3%, 10 ft 33.3%, 15 ft 33.3%; no selection 33.3%
"""


def test_shipped_trace_is_small_and_follows_the_recipe(small_trace):
    assert SMALL_TRACE.stat().st_size < 32_000
    shipped, fresh = read_trace(SMALL_TRACE), read_trace(small_trace)
    assert [(r.start, r.tasks, r.distances, r.steps, r.outcome) for r in shipped.replications] == [
        (r.start, r.tasks, r.distances, r.steps, r.outcome) for r in fresh.replications]


def test_cli_lists_the_shipped_trace(capsys):
    assert main([str(SMALL_TRACE)]) == 0
    assert capsys.readouterr().out == SHIPPED_LISTING


def test_cli_check_passes_on_the_shipped_trace_and_flags_tampering(capsys, tmp_path, monkeypatch):
    assert main([str(SMALL_TRACE), "--check"]) == 0
    assert capsys.readouterr().out == SHIPPED_LISTING + f"check: {SMALL_TRACE}: all 3 replications replay exactly\n"
    steps, lengths = play_steps(small_env(), planned_policy(small_env()), SCENARIOS, BATCH_KEYS)
    tampered = steps[0, :5].clone()
    tampered["next", "reward"][1] = -0.5
    original = wh_trace._Replication.outcome
    monkeypatch.setattr(wh_trace._Replication, "outcome", lambda self, index: (
        {**original(self, index), "steps": 6} if index == 1 else original(self, index)))
    path = tmp_path / "tampered.mcap"
    with TraceWriter(path, small_env()) as trace:
        trace.add_replication(tampered)
        trace.add_replication(steps[1, :5])
        trace.add_replication(steps[2, :12])
    assert main([str(path), "--check"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[-3:] == [
        "check: replication 0: step 2: recorded reward -0.5, replayed -0.01",
        "check: replication 1: recorded outcome steps=6, recomputed 5",
        f"check: {path}: 2 mismatches",
    ]


def test_cli_shows_a_replication(capsys):
    assert main([str(SMALL_TRACE), "--show", "0", "--no-animate"]) == 0
    assert capsys.readouterr().out == (
        "replication 0  step 5/5  action left   reward +1  return -0.07\n"
        "##########\n"
        "#.....1..#\n"
        "#.SS..SS.#\n"
        "#.SS..SS.#\n"
        "#.SS..SS.#\n"
        "#........#\n"
        "#.SS..SS.#\n"
        "#.SS+.SS.#\n"
        "#.@++....#\n"
        "##########\n"
        "selected T0: success\n")
    out = io.StringIO()
    show(read_trace(SMALL_TRACE), 1, fps=1000, animate=True, out=out)
    frames = out.getvalue().split("\x1b[H\x1b[2J")[1:]
    assert len(frames) == 6 and frames[0].startswith("replication 1  step 0/5  start\n")
    assert frames[-1].endswith("selected T1: miss by 20 ft\n")


def write_mcap(path: Path, metadata: dict[str, dict[str, str]]) -> None:
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for name, record in metadata.items():
            writer.add_metadata(name, record)
        writer.finish()


def test_cli_errors_are_one_line_naming_the_file(tmp_path, capsys):
    (tmp_path / "notes.mcap").write_text("not a trace\n")
    (tmp_path / "cut.mcap").write_bytes(SMALL_TRACE.read_bytes()[:5000])
    write_mcap(tmp_path / "future.mcap", {"wh_rl.trace": {"format_version": "99"}})
    write_mcap(tmp_path / "other.mcap", {})
    cases = {
        tmp_path / "missing.mcap": "no such trace file",
        tmp_path / "notes.mcap": "not an MCAP file",
        tmp_path / "cut.mcap": "unfinished trace: the file ends without the MCAP footer (its writer was killed "
                               "before finishing); record it again",
        tmp_path / "future.mcap": "incompatible trace format version 99 (this wh_rl reads versions 1 and 2)",
        tmp_path / "other.mcap": "not a wh_rl trace (no 'wh_rl.trace' metadata record)",
    }
    for path, why in cases.items():
        assert main([str(path)]) == 2, path
        captured = capsys.readouterr()
        assert captured.err == f"wh_rl.replay: error: {path}: {why}\n" and captured.out == ""
    assert main([str(SMALL_TRACE), "--show", "7"]) == 2
    assert capsys.readouterr().err == f"wh_rl.replay: error: {SMALL_TRACE}: no replication 7 (the trace holds 0..2)\n"


def test_a_damaged_compressed_chunk_is_one_line_naming_the_file(tmp_path, capsys):
    """Bytes flipped inside every chunk's zstd data: the decompressor's error, not a traceback."""
    data = bytearray(SMALL_TRACE.read_bytes())
    with open(SMALL_TRACE, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert chunks and all(chunk.compression == "zstd" for chunk in chunks)
    for chunk in chunks:
        middle = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2
        data[middle:middle + 16] = bytes(byte ^ 0xFF for byte in data[middle:middle + 16])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    for flags in ([], ["--check"], ["--show", "0"]):
        assert main([str(damaged), *flags]) == 2
        captured = capsys.readouterr()
        assert captured.err.startswith(f"wh_rl.replay: error: {damaged}: damaged MCAP file (")
        assert captured.err.count("\n") == 1 and captured.out == ""


def test_a_config_record_that_is_not_json_is_one_line_naming_the_file(tmp_path, capsys):
    writer = TraceWriter(tmp_path / "bad_config.mcap", small_env(), config=CFG)
    writer._config = "{not json"  # what a damaged or hand-edited config record holds
    with writer:
        pass
    assert main([str(tmp_path / "bad_config.mcap")]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(f"wh_rl.replay: error: {tmp_path / 'bad_config.mcap'}: damaged MCAP file (JSONDecodeError: ")
    assert captured.err.count("\n") == 1 and captured.out == ""


def test_cli_on_a_folder(tmp_path, capsys):
    for name in ("a.mcap", "b.mcap"):
        shutil.copy(SMALL_TRACE, tmp_path / name)
    (tmp_path / "c.mcap.partial").write_bytes(b"")
    assert main([str(tmp_path), "--check"]) == 0
    captured = capsys.readouterr()
    assert captured.err == (f"note: skipping {tmp_path / 'c.mcap.partial'}: unfinished trace "
                            "(its writer was killed before finishing)\n")
    listing_a = SHIPPED_LISTING.replace(str(SMALL_TRACE), str(tmp_path / "a.mcap"))
    assert captured.out == (listing_a + f"check: {tmp_path / 'a.mcap'}: all 3 replications replay exactly\n"
                            + listing_a.replace("a.mcap", "b.mcap")
                            + f"check: {tmp_path / 'b.mcap'}: all 3 replications replay exactly\n")
    assert main([str(tmp_path), "--show", "0"]) == 2
    assert capsys.readouterr().err.endswith(
        f"wh_rl.replay: error: {tmp_path}: --show needs one trace file, not a folder of 2\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(empty)]) == 2
    assert capsys.readouterr().err == f"wh_rl.replay: error: {empty}: no .mcap traces in this folder\n"


def test_module_entry_point(tmp_path):
    run = subprocess.run([sys.executable, "-m", "wh_rl.replay", str(SMALL_TRACE), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stdout == SHIPPED_LISTING + f"check: {SMALL_TRACE}: all 3 replications replay exactly\n"
    run = subprocess.run([sys.executable, "-m", "wh_rl.replay", str(tmp_path / "nothing.mcap")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr == f"wh_rl.replay: error: {tmp_path / 'nothing.mcap'}: no such trace file\n"

