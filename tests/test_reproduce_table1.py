"""tools/reproduce_table1.py end to end at toy scale, and the shipped models against their committed JSON."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "reproduce_table1.py"


def test_toy_reproduction_writes_the_report(tmp_path):
    common = ["--tasks", "2", "--replications", "200", "--check-replications", "100", "--runs", str(tmp_path / "runs"),
              "--models", str(tmp_path / "models"), "--out", str(tmp_path / "out")]
    subprocess.run([sys.executable, str(TOOL), *common, "--minutes", "5", "layout=small", "train.replications=120",
                    "eval.interval_replications=50"],
                   check=True, capture_output=True, text=True)
    table = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert list(table) == ["2"] and table["2"]["replications"] == 200 and table["2"]["blocks"] == 2
    check = json.loads((tmp_path / "out" / "table1_check.json").read_text())
    assert (check["replications"], check["seed"], list(check["eval"])) == (100, 0, ["2"])
    assert sorted(check["baselines"]) == ["random", "rectilinear", "shortest_path"]
    assert check["baselines"]["shortest_path"]["2"]["0"] == {"mean": 100.0, "std": 0.0}
    markdown = (tmp_path / "out" / "table1.md").read_text()
    assert "| 0 ft | " in markdown and "89.76 (1.44)" in markdown and "| 2 | " in markdown
    assert "--tasks 2 --seed 0 --minutes 5.0 layout=small train.replications=120 eval.interval_replications=50" in markdown
    assert (tmp_path / "out" / "curves_2tasks.png").read_bytes()[:4] == b"\x89PNG"
    model = tmp_path / "models" / "paper-2tasks.pt"
    assert model.is_file() and model.stat().st_size < (tmp_path / "runs" / "2tasks" / "checkpoint.pt").stat().st_size
    before = (tmp_path / "out" / "table1.json").read_text()
    subprocess.run([sys.executable, str(TOOL), *common, "--report-only"], check=True, capture_output=True)
    assert (tmp_path / "out" / "table1.json").read_text() == before


def test_rejects_task_counts_the_paper_does_not_have(tmp_path):
    out = subprocess.run([sys.executable, str(TOOL), "--tasks", "5", "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 1 and "--tasks [5]: the paper's Table 1 has 2, 3 and 4 tasks only" in out.stderr
