"""The live view (``trace.live=true``): a WebSocket client sees the advertised channels and receives what
the trace holds, as the Foxglove app would (subprotocol ``foxglove.sdk.v1``)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import pytest
from test_trace import SCENARIOS, planned_policy, small_env
from websockets.sync.client import connect

from wh_rl.traces.live import LiveError
from wh_rl.traces.spec import TOPIC_SCHEMAS
from wh_rl.traces.writer import BATCH_KEYS, TraceWriter
from wh_rl.warehouse.rollouts import play_steps

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: subscription id (u32), log time (u64), payload


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def client(port: int, timeout: float = 60.0):
    """Connect as the Foxglove app does, retrying while the server is not up yet."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def advertised(ws) -> dict[str, dict]:
    """serverInfo, then the advertised channels by topic."""
    info = json.loads(ws.recv(timeout=10))
    assert info["op"] == "serverInfo" and info["name"] == "wh_rl"
    channels = {}
    while not channels:
        message = json.loads(ws.recv(timeout=10))
        if message["op"] == "advertise":
            channels = {channel["topic"]: channel for channel in message["channels"]}
    return channels


def subscribe(ws, channels: dict[str, dict], topics: list[str]) -> dict[int, str]:
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[topic]["id"]} for i, topic in enumerate(topics)]}))
    return dict(enumerate(topics))


def received(ws, subscriptions: dict[int, str], until, timeout: float = 60.0) -> list[tuple[str, int, bytes]]:
    """(topic, log time, payload) of message data frames until ``until(messages)`` holds."""
    messages, deadline = [], time.monotonic() + timeout
    while not until(messages):
        frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
            sub = int.from_bytes(frame[1:5], "little")
            messages.append((subscriptions[sub], int.from_bytes(frame[5:13], "little"), frame[13:]))
    return messages


def test_a_client_sees_the_channels_and_receives_the_replications(tmp_path):
    port = free_port()
    env = small_env()
    steps, lengths = play_steps(env, planned_policy(env), SCENARIOS, BATCH_KEYS)
    with TraceWriter(tmp_path / "live.mcap", env, live_port=port) as trace:
        with client(port) as ws:
            channels = advertised(ws)
            assert {topic: channel["schemaName"] for topic, channel in channels.items()} == TOPIC_SCHEMAS
            assert {channels[t]["encoding"] for t in ("/layout", "/visited", "/scene", "/log", "/tf")} == {"protobuf"}
            assert {channels[t]["encoding"] for t in ("/wh_rl/step", "/wh_rl/replication")} == {"json"}
            subscriptions = subscribe(ws, channels, ["/wh_rl/step", "/scene", "/wh_rl/training"])
            time.sleep(0.5)  # the subscription reaches the server before the messages are logged
            trace.add_batch(steps)
            trace.add_training("eval", 3, 22, None)
            got = received(ws, subscriptions, lambda m: sum(topic == "/wh_rl/training" for topic, *_ in m) == 1)
    step_messages = [json.loads(payload) for topic, _, payload in got if topic == "/wh_rl/step"]
    assert [(m["replication"], m["step"]) for m in step_messages][:6] == [(0, 1), (0, 2), (0, 3), (0, 4), (0, 5), (1, 1)]
    assert len(step_messages) == int(lengths.sum()) == 22
    assert sum(topic == "/scene" for topic, *_ in got) == 22 + 3  # the start and every step
    assert json.loads(got[-1][2]) == {"kind": "eval", "replications": 3, "frames": 22}
    assert (tmp_path / "live.mcap").is_file()  # the file is written beside the live view


def test_a_busy_port_is_one_line_and_leaves_no_file(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LiveError) as err:
            TraceWriter(tmp_path / "t.mcap", small_env(), live_port=port).open()
    assert str(err.value) == (f"trace.port={port}: port {port} is in use (another live view or server?); "
                              f"pick a free one, e.g. trace.port={port + 1}")
    assert list(tmp_path.iterdir()) == []


def run_train(*args: str, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "wh_rl.train", "experiment=smoke", "train.progress=false", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def test_training_serves_its_search_and_its_curve_live(tmp_path):
    port = free_port()
    proc = run_train("trace.live=true", "trace.every=1", f"trace.port={port}", "train.replications=400",
                     "eval.interval_replications=100", "eval.at_end=false", f"hydra.run.dir={tmp_path}")
    try:
        with client(port) as ws:
            channels = advertised(ws)
            subscriptions = subscribe(ws, channels, ["/wh_rl/training", "/wh_rl/step"])
            got = received(ws, subscriptions, lambda m: any(
                topic == "/wh_rl/training" and json.loads(p)["kind"] == "eval" for topic, _, p in m), timeout=240)
    finally:
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    curve = [json.loads(p) for topic, _, p in got if topic == "/wh_rl/training"]
    assert {"train", "eval"} <= {point["kind"] for point in curve}
    evaluated = next(point for point in curve if point["kind"] == "eval")
    assert evaluated["replications"] >= 100 and 0.0 <= evaluated["within_0ft"] <= 100.0
    assert any(topic == "/wh_rl/step" for topic, *_ in got)
    assert (tmp_path / "traces" / "train.mcap").is_file()


@pytest.mark.parametrize("args, message", [
    (["trace.live=true"], "trace.live=True: serves the replications the trace records: set trace.every too "
                          "(e.g. trace.every=10)"),
    (["trace.live=true", "trace.every=1", "trace.port=0"], "trace.port=0: must be a TCP port in [1, 65535]"),
])
def test_live_config_errors_are_one_line(tmp_path, args, message):
    proc = run_train(*args, f"hydra.run.dir={tmp_path}")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and err.strip().splitlines() == [f"wh_rl.train: error: {message}"]


def test_simulate_refuses_a_busy_port_before_simulating(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = subprocess.run([sys.executable, "-m", "wh_rl.simulate", "trace.live=true",
                              f"trace.port={port}", f"hydra.run.dir={tmp_path}"], capture_output=True, text=True,
                             timeout=120)
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        f"wh_rl.simulate: error: trace.port={port}: port {port} is in use (another live view or server?); "
        f"pick a free one, e.g. trace.port={port + 1}"]
