"""tools/generalization.py end to end at toy scale."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "generalization.py"
sys.path.insert(0, str(ROOT / "tools"))
import generalization  # noqa: E402


def test_toy_generalization_writes_the_report(tmp_path, run_main):
    common = ["--tasks", "2", "--models", "fcn", "--jobs", "1", "--suite-replications", "1000",
              "--paper-replications", "100", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]
    toy = ["train.replications=60", "env.max_steps=30", "model.channels=[8,8]", "model.kernels=[3,3]",
           "model.strides=[1,1]", "model.dilations=[1,2]", "model.hidden=8"]
    subprocess.run([sys.executable, str(TOOL), *common, "--minutes", "5", *toy], check=True, capture_output=True)
    results = json.loads((tmp_path / "out" / "generalization.json").read_text())
    assert (results["evaluation"]["evaluations"], results["evaluation"]["jobs"]) == (3, 1)
    entry = results["tasks"]["2"]
    assert list(entry["heldout"]) == ["fcn", "shortest_path", "rectilinear", "random"]  # networks, then rules
    assert entry["heldout"]["fcn"]["replications"] == 1000 and entry["heldout"]["fcn"]["blocks"] == 10
    assert entry["heldout"]["shortest_path"]["0"] == {"mean": 100.0, "std": 0.0}
    assert list(entry["paper"]) == ["fcn", "trained on paper", "shortest_path", "rectilinear", "random"]
    assert entry["paper"]["fcn"]["replications"] == 100
    assert len(entry["per_map"]["fcn"]) == 10 and entry["training"]["fcn"]["replications"] >= 60
    assert entry["paper"]["trained on paper"]["replications"] == 100
    markdown = (tmp_path / "out" / "generalization.md").read_text()
    assert "## 2 tasks" in markdown and "| crossdock |" in markdown and "zero-shot on the paper layout" in markdown
    assert "env.max_steps=30" in markdown and "Evaluation: 3 `wh_rl.evaluate` runs in" in markdown
    before = (tmp_path / "out" / "generalization.json").read_text()
    run_main(generalization.main, TOOL, *common, "--minutes", "5", "--report-only", check=True)
    assert (tmp_path / "out" / "generalization.json").read_text() == before
    # a second network whose suite evaluation scored other scenarios is refused
    other = tmp_path / "runs" / "paper_cnn-2tasks"
    shutil.copytree(tmp_path / "runs" / "fcn-2tasks", other)
    suite = json.loads((other / "suite" / "suite.json").read_text())
    suite["maps"]["small"]["random"]["0"]["mean"] += 1.0
    (other / "suite" / "suite.json").write_text(json.dumps(suite))
    out = run_main(generalization.main, TOOL, *common, "--models", "paper_cnn", "fcn", "--report-only")
    assert out.returncode == 1 and "the 2-task suite evaluations of paper_cnn, fcn scored different scenarios" in out.stderr


def test_errors_name_the_argument(tmp_path, run_main):
    out = run_main(generalization.main, TOOL, "--jobs", "0")
    assert out.returncode == 2 and out.stderr.splitlines()[-1].endswith("error: argument --jobs: 0: must be at least 1")
    out = run_main(generalization.main, TOOL, "--models-dir", tmp_path)
    assert out.returncode == 1 and "no " in out.stderr and "paper-<k>tasks.pt for --tasks [2, 3, 4]" in out.stderr


def test_a_report_without_runs_names_the_missing_file(tmp_path):
    out = subprocess.run([sys.executable, str(TOOL), "--tasks", "2", "--models", "fcn", "--report-only",
                          "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr == (f"generalization: {tmp_path / 'runs' / 'fcn-2tasks' / 'suite' / 'suite.json'}: No such file or "
                          "directory: train and evaluate first (without --report-only)\n")
    assert not (tmp_path / "out").exists()
