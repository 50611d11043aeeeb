"""tools/hindsight_convergence.py and tools/bench_engine.py at toy scale: their tables, and a bad
shift refused with one line."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

pytest.importorskip("joblib", reason="the study extra (pip install -e .[study]) is not installed")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import bench_engine  # noqa: E402
import hindsight_convergence  # noqa: E402

SHIFT = ["shift=paper", "shift.vehicles=2", "shift.hours=0.1", "shift.arrivals_per_hour=150", "shift.replications=2"]


def test_the_convergence_table_has_the_warm_start_and_every_limit(capsys):
    assert hindsight_convergence.main([*SHIFT, "--seconds", "0.2", "0.5", "--windows", "120", "0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| plan")]
    assert [row.split(" | ")[0] for row in table] == [
        "| rolling_horizon (the warm start)", "| hindsight, 0.2 s, a window of 120 tasks",
        "| hindsight, 0.5 s, a window of 120 tasks", "| hindsight, 0.2 s, the whole shift",
        "| hindsight, 0.5 s, the whole shift"]
    for row in table[1:]:
        ratio, kept = row.split(" | ")[1:3]
        assert float(ratio) <= 1.0 and kept.endswith("/2")  # the solver never ends above its warm start


def test_a_bad_shift_is_one_line(capsys):
    assert hindsight_convergence.main([*SHIFT, "shift.hindsight_seconds=0"]) == 1
    assert capsys.readouterr().err == ("hindsight_convergence: shift.hindsight_seconds=0.0: must be the solver's "
                                       "seconds a replication, in (0, 3600]\n")


def test_the_engine_bench_times_each_worker_count(capsys, monkeypatch):
    monkeypatch.setattr(bench_engine, "batch", lambda jobs: [[*SHIFT, f"shift.seed={i}"] for i in range(jobs)])
    assert bench_engine.main(["--jobs", "2", "--workers", "1", "2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "workers" not in line]
    assert [row.split(" | ")[0] for row in rows] == ["| 1", "| 2"] and rows[0].endswith("| 1.00x |")


def test_no_rule_to_start_from_is_one_line(capsys):
    assert hindsight_convergence.main([*SHIFT, "shift.hindsight_starts=[]"]) == 1
    assert capsys.readouterr().err == "hindsight_convergence: shift.hindsight_starts=[]: give the rule to start from\n"
