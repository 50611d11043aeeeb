"""Read traces back: list, check, replay, load into a replay buffer (``python -m wh_rl.replay``).

Replaying a trace means playing its recorded starts and actions again on an env
rebuilt from the trace's own metadata (layout, codes, rewards, frame stack, step
limit): the env renders the observations, so ``load_replay_buffer`` returns exactly
the transitions the trainer stores, and ``check_trace`` compares every recorded position,
reward, flag and summary with the replayed ones. Only the ``/wh_rl/*`` JSON records and the
metadata are read, so traces of format versions 1 (Foxglove's topics in JSON) and 2
(foxglove-sdk's protobuf) read alike. Files that cannot be used (missing, not MCAP,
unfinished, another trace format version) raise ``TraceError`` with one line naming the file.
"""

from __future__ import annotations

import json
import struct
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import MCAP0_MAGIC
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import step_mdp
from zstandard import ZstdError

from wh_rl.common.errors import UserError
from wh_rl.traces.spec import (
    CONFIG_RECORD,
    END_RECORD,
    OUTCOME_TOPIC,
    PARTIAL_SUFFIX,
    READABLE_FORMAT_VERSIONS,
    REPLICATION_TOPIC,
    STEP_TOPIC,
    TRACE_RECORD,
    TraceSpec,
)
from wh_rl.warehouse.env import ACTIONS
from wh_rl.warehouse.layout import LayoutError
from wh_rl.warehouse.metrics import FT_THRESHOLDS, regret_cells, within_ft

STEP_FIELDS = ("step", "row", "col", "action", "reward", "return", "terminated", "truncated", "selected_task")
"""The columns of a recorded replication's steps (fields of ``/wh_rl/step``)."""


class TraceError(UserError, ValueError):
    """A trace that cannot be read; the message names the file and what is wrong."""


@dataclass
class RecordedReplication:
    """One replication as recorded: its start, tasks, steps (columns) and summary."""

    index: int
    start: tuple[int, int]
    tasks: list[tuple[int, int]]
    distances: list[int]
    steps: dict[str, list] = field(default_factory=lambda: {name: [] for name in STEP_FIELDS})
    outcome: dict | None = None

    @property
    def length(self) -> int:
        return len(self.steps["step"])

    def position(self, s: int) -> tuple[int, int]:
        """The vehicle after ``s`` steps (0: the start)."""
        return self.start if s == 0 else (self.steps["row"][s - 1], self.steps["col"][s - 1])


@dataclass
class Trace:
    """A trace file read back: its env spec, end status, run config and replications."""

    path: Path
    spec: TraceSpec
    status: str
    config: dict | None
    replications: list[RecordedReplication]
    format_version: int = 2


def find_traces(path: str | Path) -> tuple[list[Path], list[Path]]:
    """``(traces, unfinished)``: the file itself, or a folder's ``*.mcap`` files and the
    ``*.mcap.partial`` files that killed writers left there."""
    path = Path(path)
    if path.is_dir():
        traces = sorted(path.glob("*.mcap"))
        unfinished = sorted(path.glob(f"*.mcap{PARTIAL_SUFFIX}"))
        if not traces:
            raise TraceError(f"{path}: no .mcap traces in this folder")
        return traces, unfinished
    return [path], []


def read_trace(path: str | Path) -> Trace:
    """Read a finished trace (CRCs checked)."""
    path = Path(path)
    if not path.is_file():
        partial = path.with_name(path.name + PARTIAL_SUFFIX)
        hint = (f"; {partial.name} is an unfinished trace (its writer was killed before finishing)"
                if partial.is_file() else "")
        raise TraceError(f"{path}: no such trace file{hint}")
    with open(path, "rb") as stream:
        _check_finished(path, stream)
        try:
            reader = make_reader(stream, validate_crcs=True)
            reader.get_summary()
            records = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
            spec = _spec(path, records)
            replications = _replications(path, reader)
            config = records.get(CONFIG_RECORD)
            config = json.loads(config["json"]) if config else None
        except TraceError:
            raise
        except (McapError, ZstdError, ValueError, KeyError, TypeError, struct.error) as err:
            raise TraceError(f"{path}: damaged MCAP file ({type(err).__name__}: {err})") from None
    return Trace(path, spec, records.get(END_RECORD, {}).get("status", "unknown"), config, replications,
                 int(records[TRACE_RECORD]["format_version"]))


def _check_finished(path: Path, stream) -> None:
    """An MCAP file starts and ends with the magic bytes; a killed writer's file (named
    ``*.partial`` by ``TraceWriter``, possibly still empty) lacks the end."""
    unfinished = TraceError(f"{path}: unfinished trace: the file ends without the MCAP footer "
                            "(its writer was killed before finishing); record it again")
    if path.name.endswith(PARTIAL_SUFFIX):
        raise unfinished
    if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        raise TraceError(f"{path}: not an MCAP file")
    size = stream.seek(0, 2)
    stream.seek(max(size - len(MCAP0_MAGIC), 0))
    if size < 2 * len(MCAP0_MAGIC) or stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
        raise unfinished
    stream.seek(0)


def _spec(path: Path, records: dict[str, dict[str, str]]) -> TraceSpec:
    if TRACE_RECORD not in records:
        raise TraceError(f"{path}: not a wh_rl trace (no '{TRACE_RECORD}' metadata record)")
    version = records[TRACE_RECORD].get("format_version")
    if version not in [str(v) for v in READABLE_FORMAT_VERSIONS]:
        readable = " and ".join(str(v) for v in READABLE_FORMAT_VERSIONS)
        raise TraceError(f"{path}: incompatible trace format version {version} (this wh_rl reads versions {readable})")
    try:
        return TraceSpec.from_metadata(records, source=f"{path} (layout metadata)")
    except LayoutError as err:
        raise TraceError(str(err)) from None
    except (KeyError, ValueError, TypeError) as err:
        raise TraceError(f"{path}: bad wh_rl metadata ({type(err).__name__}: {err})") from None


def _replications(path: Path, reader) -> list[RecordedReplication]:
    replications: dict[int, RecordedReplication] = {}
    topics = [REPLICATION_TOPIC, STEP_TOPIC, OUTCOME_TOPIC]
    for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
        record = json.loads(message.data)
        index = record["replication"]
        if channel.topic == REPLICATION_TOPIC:
            replications[index] = RecordedReplication(
                index, (record["start"]["row"], record["start"]["col"]),
                [(t["row"], t["col"]) for t in record["tasks"]], [t["distance"] for t in record["tasks"]])
            continue
        if index not in replications:
            raise TraceError(f"{path}: {channel.topic} message of replication {index} before its start")
        if channel.topic == STEP_TOPIC:
            columns = replications[index].steps
            for name in STEP_FIELDS:
                columns[name].append(record[name])
        else:
            replications[index].outcome = record
    return [replications[i] for i in sorted(replications)]


@torch.no_grad()
def replay_transitions(trace: Trace, chunk: int = 256) -> TensorDict:
    """Every recorded transition, replayed: ``[N]`` in replication then step order.

    The keys are those of the trainer's replay buffer (``make_env`` outputs:
    ``observation`` ``[frame_stack, H, W]``, ``action``, ``("next", "reward")`` ...).
    """
    reps = trace.replications
    if not reps:
        raise TraceError(f"{trace.path}: the trace holds no replication")
    env = trace.spec.make_env(min(chunk, len(reps)))
    batch = env.batch_size[0]
    parts = []
    for first in range(0, len(reps), batch):
        group = reps[first:first + batch]
        padded = group + [group[0]] * (batch - len(group))  # the env's batch is fixed; extras are dropped
        lengths = torch.tensor([rep.length for rep in padded])
        lengths[len(group):] = 0
        actions = torch.zeros(batch, int(lengths.max()), dtype=torch.long)
        for b, rep in enumerate(group):
            actions[b, :rep.length] = torch.tensor(rep.steps["action"], dtype=torch.long)
        td = env.reset(TensorDict({
            "vehicle_position": torch.tensor([rep.start for rep in padded]),
            "task_positions": torch.tensor([rep.tasks for rep in padded]),
        }, batch_size=[batch]))
        steps, owners = [], []
        for t in range(actions.shape[1]):
            td["action"] = actions[:, t]
            td = env.step(td)
            valid = lengths > t
            steps.append(td[valid])
            owners.append(valid.nonzero().squeeze(1) * actions.shape[1] + t)
            td = step_mdp(td)
        order = torch.cat(owners).argsort()
        parts.append(torch.cat(steps)[order])
    return torch.cat(parts)


def load_replay_buffer(path: str | Path, *, batch_size: int | None = None, device: str | torch.device = "cpu",
                       ) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` holding every transition of a trace file or folder.

    Each trace is replayed and checked first (``check_trace``): a trace that does not
    replay exactly raises ``TraceError``. Unfinished ``.partial`` files of a folder are
    skipped with a warning.
    """
    files, unfinished = find_traces(path)
    for partial in unfinished:
        warnings.warn(f"{partial}: skipped: unfinished trace (its writer was killed before finishing)", stacklevel=2)
    parts = []
    for file in files:
        trace = read_trace(file)
        transitions = replay_transitions(trace)
        problems = check_trace(trace, transitions)
        if problems:
            raise TraceError(f"{file}: does not replay exactly ({problems[0]}; "
                             f"python -m wh_rl.replay {file} --check lists all)")
        parts.append(transitions)
    shapes = {tuple(part["observation"].shape[1:]) for part in parts}
    if len(shapes) > 1:
        raise TraceError(f"{path}: traces with different observation shapes {sorted(shapes)} cannot share a buffer")
    data = torch.cat(parts)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(data.shape[0], device=device), batch_size=batch_size)
    buffer.extend(data)
    return buffer


def check_trace(trace: Trace, transitions: TensorDict | None = None) -> list[str]:
    """Compare each replication's recorded steps and summary with its replay; one line per mismatch."""
    if transitions is None:
        transitions = replay_transitions(trace)
    problems = []
    offset = 0
    cell_ft = trace.spec.layout.cell_ft
    for rep in trace.replications:
        replayed = transitions[offset:offset + rep.length]
        offset += rep.length
        problems += [f"replication {rep.index}: {p}" for p in _compare(rep, replayed, cell_ft)]
    return problems


def _compare(rep: RecordedReplication, replayed: TensorDict, cell_ft: float) -> list[str]:
    steps = rep.steps
    if steps["step"] != list(range(1, rep.length + 1)):
        return [f"steps are not numbered 1..{rep.length}"]
    if replayed["task_distances"][0].tolist() != rep.distances:
        return [f"recorded task distances {rep.distances}, replayed {replayed['task_distances'][0].tolist()}"]
    nxt = replayed["next"]
    columns = {
        "position": (torch.tensor(list(zip(steps["row"], steps["col"]))), nxt["vehicle_position"]),
        "reward": (torch.tensor(steps["reward"], dtype=torch.float32), nxt["reward"].squeeze(-1)),
        "return": (torch.tensor(steps["return"], dtype=torch.float32), nxt["episode_reward"].squeeze(-1)),
        "terminated": (torch.tensor(steps["terminated"]), nxt["terminated"].squeeze(-1)),
        "truncated": (torch.tensor(steps["truncated"]), nxt["truncated"].squeeze(-1)),
        "selected_task": (torch.tensor(steps["selected_task"]), nxt["selected_task"]),
    }
    for name, (recorded, actual) in columns.items():
        differs = (recorded != actual).reshape(rep.length, -1).any(-1)
        if differs.any():
            s = int(differs.nonzero()[0, 0])
            return [f"step {s + 1}: recorded {name} {_value(recorded[s])}, replayed {_value(actual[s])}"]
    done = nxt["done"].squeeze(-1)
    if not done[-1] or done[:-1].any():
        return [f"the replay does not end at the recorded last step {rep.length}"]
    return _compare_outcome(rep, replayed, cell_ft)


def _compare_outcome(rep: RecordedReplication, replayed: TensorDict, cell_ft: float) -> list[str]:
    if rep.outcome is None:
        return ["no recorded outcome"]
    last = replayed["next"][-1]
    selected = int(last["selected_task"])
    regret = int(regret_cells(last["selected_task"].unsqueeze(0), replayed["task_distances"][:1])[0])
    recomputed = {
        "steps": rep.length, "selected_task": selected,
        "return": float(last["episode_reward"]), "terminated": bool(last["terminated"]),
        "truncated": bool(last["truncated"]), "success": selected >= 0 and regret == 0, "regret_cells": regret,
    }
    if selected >= 0:
        recomputed["regret_ft"] = regret * cell_ft
    recorded = {key: value for key, value in rep.outcome.items() if key != "replication"}
    if "return" in recorded:  # recorded as float32 text: compare as float32
        recorded["return"] = float(torch.tensor(recorded["return"], dtype=torch.float32))
    return [f"recorded outcome {key}={recorded.get(key)}, recomputed {value}"
            for key, value in recomputed.items() if recorded.get(key) != value] + \
           [f"recorded outcome has unexpected field {key}" for key in recorded.keys() - recomputed.keys()]


def _value(tensor: torch.Tensor):
    """A recorded or replayed value as it reads in a message (float32 to 7 digits)."""
    value = tensor.tolist()
    if isinstance(value, list):
        return tuple(value)
    return f"{value:.7g}" if isinstance(value, float) else value


def describe(trace: Trace) -> str:
    """The file's header line, a table of its replications and the accuracy figures."""
    spec, layout, reps = trace.spec, trace.spec.layout, trace.replications
    total = sum(rep.length for rep in reps)
    lines = [f"{trace.path}: wh_rl trace v{trace.format_version} ({trace.status}), layout {layout.name} "
             f"{layout.height}x{layout.width} ({layout.cell_ft:g} ft cells), {spec.task_count} tasks, "
             f"{len(reps)} replications, {total} steps",
             f"{'rep':>5} {'steps':>5}  {'start':<9} {'tasks (position: distance)':<40} {'selected':<8} "
             f"{'outcome':<8} regret"]
    for rep in reps:
        tasks = ", ".join(f"T{k} {p}: {d * layout.cell_ft:g} ft" for k, (p, d) in enumerate(zip(rep.tasks, rep.distances)))
        outcome = rep.outcome or {}
        selected = outcome.get("selected_task", -1)
        verdict = "?" if not outcome else "none" if selected < 0 else "success" if outcome["success"] else "miss"
        regret = f"{outcome['regret_ft']:g} ft" if "regret_ft" in outcome else "-"
        lines.append(f"{rep.index:>5} {rep.length:>5}  {str(rep.start):<9} {tasks:<40} "
                     f"{f'T{selected}' if selected >= 0 else '-':<8} {verdict:<8} {regret}")
    scored = [rep for rep in reps if rep.outcome]
    if scored:
        within = within_ft(torch.tensor([rep.outcome["selected_task"] for rep in scored]),
                           torch.tensor([rep.distances for rep in scored]), layout.cell_ft).double().mean(0) * 100
        figures = ", ".join(f"{ft} ft {value:.1f}%" for ft, value in zip(FT_THRESHOLDS, within.tolist()))
        none = sum(rep.outcome["selected_task"] < 0 for rep in scored) / len(scored) * 100
        lines.append(f"within {figures}; no selection {none:.1f}%")
    return "\n".join(lines)


def render(trace: Trace, rep: RecordedReplication, s: int) -> str:
    """Replication ``rep`` after ``s`` steps as text: ``@`` vehicle, digits tasks, ``+`` visited,
    ``#`` wall, ``S`` rack, ``.`` pathway."""
    layout = trace.spec.layout
    grid = [["S" if layout.storage[r, c] else "#" if layout.obstacle[r, c] else "." for c in range(layout.width)]
            for r in range(layout.height)]
    for t in range(s + 1):
        r, c = rep.position(t)
        grid[r][c] = "+"
    for k, (r, c) in enumerate(rep.tasks):
        grid[r][c] = str(k % 10)
    r, c = rep.position(s)
    grid[r][c] = "@"
    if s == 0:
        status = "start"
    else:
        steps = rep.steps
        status = (f"action {ACTIONS[steps['action'][s - 1]]:<5}  reward {steps['reward'][s - 1]:+g}  "
                  f"return {steps['return'][s - 1]:+.2f}")
    header = f"replication {rep.index}  step {s}/{rep.length}  {status}"
    return "\n".join([header, *("".join(row) for row in grid)])


def show(trace: Trace, index: int, *, fps: float, animate: bool, out=None) -> None:
    """Replay one replication on ``out`` (stdout): every frame at ``fps``, or only the final frame."""
    out = out or sys.stdout
    reps = {rep.index: rep for rep in trace.replications}
    if index not in reps:
        raise TraceError(f"{trace.path}: no replication {index} (the trace holds 0..{len(reps) - 1})")
    rep = reps[index]
    frames = range(rep.length + 1) if animate else [rep.length]
    for s in frames:
        if animate:
            out.write("\x1b[H\x1b[2J")
        out.write(render(trace, rep, s) + "\n")
        out.flush()
        if animate and s < rep.length:
            time.sleep(1.0 / fps)
    outcome = rep.outcome or {}
    if outcome.get("selected_task", -1) < 0:
        out.write(f"no task selected within {rep.length} steps\n")
    else:
        verdict = "success" if outcome["success"] else f"miss by {outcome['regret_ft']:g} ft"
        out.write(f"selected T{outcome['selected_task']}: {verdict}\n")
