"""shift.trace=true: the scripted shift (tests/fleet/test_simulate.py) in MCAP, read back, checked
against Foxglove's official schemas by the TypeScript reader (tests/js), and its Foxglove layout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_simulate import ROOT, cli_args, script, simulate  # noqa: F401 (script: the fixture)
from test_trace import messages, node, run_node  # noqa: F401 (node: the fixture)

from wh_rl.common.atomic import atomic_output, write_text
from wh_rl.fleet.trace import STATUS_SCHEMA, TOPIC_SCHEMAS
from wh_rl.traces.scene import DISPLAY_FRAME_ID

SHIFT_LAYOUT = ROOT / "conf" / "foxglove" / "wh_rl_shift_layout.json"
HEIGHT = 5  # the scripted map's rows


@pytest.fixture
def trace(script, tmp_path) -> Path:  # noqa: F811 (script: the fixture imported above)
    out = simulate(*cli_args(script, tmp_path / "run", "shift.trace=true", "shift.trace_step_s=1"))
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in (tmp_path / "run" / "traces").iterdir()) == ["shift.mcap"]  # no temp file left
    return tmp_path / "run" / "traces" / "shift.mcap"


def read(path: Path) -> dict[str, list[tuple[int, dict]]]:
    """Each topic's (log time, decoded message), in time order (protobuf by the official decoder)."""
    topics: dict[str, list[tuple[int, dict]]] = {}
    for topic, log_time, message in sorted(messages(path), key=lambda m: m[1]):
        topics.setdefault(topic, []).append((log_time, message))
    return topics


def cell_of(entity: dict, height: int = HEIGHT) -> tuple[int, int]:
    position = entity["cubes"][0]["pose"]["position"]
    return height - 1 - int(position["y"]), int(position["x"])


def test_the_trace_follows_the_scripted_shift(trace):
    topics = read(trace)
    assert set(topics) == set(TOPIC_SCHEMAS)
    assert [t for t, _ in topics["/scene"]] == [s * 1_000_000_000 for s in range(25)]  # every second to the end
    logs = [m["message"] for _, m in topics["/log"]]
    assert logs == [
        "t=0.0 s: V0 at (3, 1), 2 open: nearest chose T0 at (1, 1), 2 cells; exact-path choice T0, 2 cells",
        "t=0.0 s: V1 at (3, 5), 1 open: nearest chose T1 at (3, 3), 2 cells; exact-path choice T1, 2 cells",
        "t=9.0 s: V1 at (3, 1), 1 open: nearest chose T2 at (1, 5), 6 cells; exact-path choice T2, 6 cells",
    ]
    scenes = {t // 1_000_000_000: {e["id"]: e for e in m["entities"]} for t, m in topics["/scene"]}
    assert all(set(scene) == {"vehicle-0", "vehicle-1", "tasks", "stations"} for scene in scenes.values())
    # V0: up from (3,1) to (1,1) by t=2, loads until 4, then down the left aisle toward (3,5)
    assert [cell_of(scenes[t]["vehicle-0"]) for t in (0, 1, 2, 4, 5, 6, 7, 10, 13, 20)] == [
        (3, 1), (2, 1), (1, 1), (1, 1), (2, 1), (3, 1), (3, 2), (3, 5), (3, 5), (3, 5)]
    red = scenes[5]["vehicle-0"]["cubes"][0]["color"]
    assert (red["r"], red["b"]) == (0.85, 0.1) and scenes[1]["vehicle-0"]["cubes"][0]["color"]["b"] == 0.9
    assert scenes[5]["vehicle-0"]["texts"][0]["text"] == "V0 T0" and scenes[20]["vehicle-0"]["texts"][0]["text"] == "V0"
    waiting = {t: [x["text"] for x in scenes[t]["tasks"]["texts"]] for t in (1, 3, 6, 10, 16)}
    assert waiting == {1: ["T0>V0", "T1>V1"], 3: [], 6: ["T2"], 10: ["T2>V1"], 16: []}
    status = {t // 1_000_000_000: m for t, m in topics["/wh_rl/shift"]}
    assert status[6] == {"time_s": 6.0, "open_tasks": 1, "busy_vehicles": 2, "blocked_vehicles": 0,
                         "delivered": 0}
    assert status[13] == {"time_s": 13.0, "open_tasks": 1, "busy_vehicles": 1, "blocked_vehicles": 0,
                          "delivered": 2}
    assert status[24]["delivered"] == 3 and status[24]["busy_vehicles"] == 0
    assert len(topics["/layout"]) == 1
    assert topics["/tf"] == [(0, {"timestamp": {"sec": 0, "nsec": 0}, "parent_frame_id": "map_center",
                                  "child_frame_id": "map", "translation": {"x": -3.5, "y": -2.5, "z": 0.0},
                                  "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})]  # the 7x5 map's centre


def test_typescript_reader_and_official_schemas_accept_every_message(node, trace):  # noqa: F811
    report = run_node(node, "check_trace.mjs", trace)
    assert report["invalid"] == []
    assert report["compression"] == ["zstd"] and report["profile"] == "wh_rl"
    assert {topic: s["name"] for topic, s in report["schemas"].items()} == TOPIC_SCHEMAS
    assert report["schemas"]["/wh_rl/shift"]["stored"] == STATUS_SCHEMA
    assert report["counts"] == {"/layout": 1, "/tf": 1, "/log": 3, "/scene": 25, "/wh_rl/shift": 25}
    assert report["metadata"]["wh_rl.shift"]["decisions"] == "3"


def test_the_foxglove_layout_shows_recorded_topics_and_fields():
    layout = json.loads(SHIFT_LAYOUT.read_text())
    panels = layout["configById"]
    three_d = next(config for pid, config in panels.items() if pid.startswith("3D!"))
    assert {topic: TOPIC_SCHEMAS[topic] for topic in three_d["topics"]} == {
        "/layout": "foxglove.Grid", "/scene": "foxglove.SceneUpdate"}
    assert (three_d["followTf"], three_d["cameraState"]["targetOffset"]) == (DISPLAY_FRAME_ID, [0, 0, 0])
    log = next(config for pid, config in panels.items() if pid.startswith("RosOut!"))
    assert TOPIC_SCHEMAS[log["topicToRender"]] == "foxglove.Log"
    plotted = [p["value"] for pid, config in panels.items() if pid.startswith("Plot!") for p in config["paths"]]
    assert plotted and all(value.split(".", 1)[0] == "/wh_rl/shift" for value in plotted)
    assert all(STATUS_SCHEMA["properties"][value.split(".", 1)[1]]["type"] in ("number", "integer") for value in plotted)
    assert all(pid in json.dumps(layout["layout"]) for pid in panels)


def test_outputs_appear_whole_or_not_at_all(tmp_path):
    target = tmp_path / "shift.json"
    write_text(target, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_output(target) as stream:
            stream.write("half a")
            raise RuntimeError("killed mid-write")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["shift.json"]
    umask = os.umask(0o022)
    try:
        write_text(target, "new\n")
    finally:
        os.umask(umask)
    assert target.read_text() == "new\n" and target.stat().st_mode & 0o777 == 0o644  # as open() makes it


def test_the_shift_is_served_live_after_its_results_are_written(script, tmp_path):  # noqa: F811
    """trace.live=true: shift.json is written first, then replication 0 is served paced (24 simulated
    seconds at 4x: about 6 s), the map sent again every second for a client that joins late."""
    from test_live import advertised, client, free_port, received, subscribe

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "wh_rl.simulate",
                             *cli_args(script, tmp_path / "run", "trace.live=true", f"trace.port={port}",
                                       "trace.speed=4", "shift.trace_step_s=1")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        with client(port) as ws:
            assert (tmp_path / "run" / "shift.json").is_file()  # the results before the live view
            channels = advertised(ws)
            assert {topic: channel["schemaName"] for topic, channel in channels.items()} == TOPIC_SCHEMAS
            subscriptions = subscribe(ws, channels, ["/layout", "/scene", "/wh_rl/shift"])
            got = received(ws, subscriptions, lambda m: sum(topic == "/layout" for topic, *_ in m) >= 2, timeout=60)
    finally:
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert f"serving replication 0 live on ws://localhost:{port}" in err
    scenes = [t for topic, t, _ in got if topic == "/scene"]
    assert scenes == sorted(scenes) and len(scenes) >= 3  # paced, in simulated-time order
    assert not (tmp_path / "run" / "traces").exists()  # live only: no file without shift.trace=true
