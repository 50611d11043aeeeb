"""tools/compare_dispatch.py end to end at toy scale (two rules, one dqn model, two rates)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("matplotlib", reason="the plot extra (pip install -e .[plot]) is not installed")

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "compare_dispatch.py"
sys.path.insert(0, str(ROOT / "tools"))
import compare_dispatch  # noqa: E402


def test_toy_comparison_writes_tables_plot_and_findings(tmp_path, run_main):
    args = ["--rules", "nearest", "fcfs", "--models", str(ROOT / "models" / "paper-2tasks.pt"), "--vehicles", "2",
            "--rates", "30", "150", "--hours", "0.25", "--replications", "2", "--sweep", str(tmp_path / "sweep"),
            "--out", str(tmp_path / "out")]
    subprocess.run([sys.executable, str(TOOL), *args], check=True, capture_output=True, cwd=ROOT)
    reports = json.loads((tmp_path / "out" / "shift.json").read_text())
    assert [(r["rule"], r["config"]["shift"]["arrivals_per_hour"]) for r in reports] == [
        ("nearest", 30.0), ("nearest", 150.0), ("fcfs", 30.0), ("fcfs", 150.0), ("dqn", 30.0), ("dqn", 150.0)]
    # common random numbers: every rule served the same tasks at each rate
    assert len({(r["config"]["shift"]["arrivals_per_hour"], tuple(p["tasks"] for p in r["per_replication"]))
                for r in reports}) == 2
    markdown = (tmp_path / "out" / "shift.md").read_text()
    assert "## 2 vehicles" in markdown and "## The dqn rule's searches" in markdown
    rows = markdown.splitlines()
    assert [row.split(" | ")[1] for row in rows if row.startswith("| 150 | ")] == ["nearest", "fcfs", "dqn (paper-2tasks)"]
    assert any(row.startswith("| 2 | 150 | dqn (paper-2tasks) |") for row in rows)
    assert "- dqn (paper-2tasks) against nearest (mean wait, paired by replication):" in markdown
    assert "--rules nearest fcfs" in markdown and "--rates 30 150 --hours 0.25 --replications 2" in markdown
    png = (tmp_path / "out" / "shift_wait.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "sweep" / "rules" / "shift.md").is_file()  # the sweep's own side-by-side table
    before = (tmp_path / "out" / "shift.md").read_text()
    run_main(compare_dispatch.main, TOOL, *args, "--report-only", cwd=ROOT, check=True)
    assert (tmp_path / "out" / "shift.md").read_text().split("\n", 3)[3] == before.split("\n", 3)[3]


def test_report_only_without_a_sweep_is_refused(tmp_path):
    out = subprocess.run([sys.executable, str(TOOL), "--report-only", "--sweep", str(tmp_path)], capture_output=True,
                         text=True, cwd=ROOT)
    assert out.returncode == 1 and f"no finished sweep under {tmp_path}" in out.stderr


def test_a_missing_model_and_a_file_for_out_are_refused_before_any_sweep(tmp_path, run_main):
    missing = run_main(compare_dispatch.main, TOOL, "--models", tmp_path / "gone.pt", "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert missing.returncode == 1 and missing.stderr == f"compare_dispatch: --models: {tmp_path / 'gone.pt'}: checkpoint not found\n"
    (tmp_path / "out.md").write_text("a file")
    as_file = run_main(compare_dispatch.main, TOOL, "--out", tmp_path / "out.md", "--sweep", tmp_path / "sweep", cwd=ROOT)
    assert as_file.returncode == 1 and as_file.stderr == (
        f"compare_dispatch: --out {tmp_path / 'out.md'} is a file; it names the folder for shift.md, shift.json and the plot\n")
    assert not (tmp_path / "sweep").exists()


def test_models_are_read_from_the_callers_directory(tmp_path, monkeypatch):
    missing = subprocess.run([sys.executable, str(TOOL), "--models", "gone.pt", "--sweep", str(tmp_path / "sweep")],
                             capture_output=True, text=True, cwd=tmp_path)
    assert missing.returncode == 1 and missing.stderr == f"compare_dispatch: --models: {tmp_path / 'gone.pt'}: checkpoint not found\n"
    monkeypatch.chdir(ROOT / "docs")
    assert compare_dispatch.model_path("../models/paper-2tasks.pt") == "models/paper-2tasks.pt"
    assert compare_dispatch.model_path(str(tmp_path / "m.pt")) == str(tmp_path / "m.pt")


@pytest.mark.parametrize("damaged", ["rules/0/shift.json", "timing.json"])
def test_a_damaged_sweep_output_is_one_message(tmp_path, run_main, damaged):
    (tmp_path / "rules" / "0").mkdir(parents=True)
    (tmp_path / "rules" / "0" / "shift.json").write_text(json.dumps({"rule": "nearest"}))
    (tmp_path / "timing.json").write_text(json.dumps({"minutes": 1.0}))
    (tmp_path / damaged).write_text("{not json")
    out = run_main(compare_dispatch.main, TOOL, "--report-only", "--sweep", tmp_path, "--out", tmp_path / "out", cwd=ROOT)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.startswith(f"compare_dispatch: a sweep output under {tmp_path} is damaged (JSONDecodeError: ")
    assert not (tmp_path / "out").exists()
