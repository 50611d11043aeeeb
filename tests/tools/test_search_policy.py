"""tools/search_policy.py at toy scale: both searches with the same budget, the validated choice, the
paired comparison, a resumed search that runs nothing again, and bad values refused with one line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("cmaes", reason="the study extra (pip install -e .[study]) is not installed")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import search_policy  # noqa: E402

TOY = ["--map", "paper", "--vehicles", "2", "--rate", "150", "--hours", "0.1", "--trials", "4", "--batch", "2",
       "--replications", "2", "--validation-replications", "2", "--top", "2"]


def test_toy_search(tmp_path, capsys):
    args = [*TOY, "--sweep", str(tmp_path / "sweep"), "--out", str(tmp_path / "search.json")]
    assert search_policy.main(args) == 0
    result = json.loads((tmp_path / "search.json").read_text())
    assert result["setup"]["budget"] == {"trials": 4, "replications": 2}
    assert set(result["searches"]) == {"policy", "rolling_horizon"}
    assert set(result["searches"]["rolling_horizon"]["shipped"]["params"]) == {"urgency_weight_s", "horizon_s"}
    assert len(result["searches"]["policy"]["shipped"]["params"]) == len(search_policy.POLICY_SPACE)
    for search in result["searches"].values():
        assert len(search["shipped"]["per_replication"]["tasks"]) == 2  # the validation streams
    assert set(result["policy_against_rolling_horizon"]) == {"wait_s_p95", "weighted_tardiness_s", "wait_s_mean"}
    jobs = sorted((tmp_path / "sweep" / "jobs").iterdir())
    stamps = [p.stat().st_mtime_ns for p in jobs]
    assert search_policy.main(args) == 0  # the studies go on from the storage: nothing runs again
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "sweep" / "jobs").iterdir())] == stamps


def test_bad_values_are_one_line(tmp_path, run_main):
    zero = run_main(search_policy.main, "search_policy.py", *TOY, "--trials", "0", "--sweep", tmp_path / "sweep")
    assert zero.returncode == 2 and zero.stderr.splitlines()[-1] == \
        "search_policy.py: error: --trials 0: must be at least 1"
    unknown = run_main(search_policy.main, "search_policy.py", "--map", "nosuchmap", "--sweep", tmp_path / "sweep")
    assert unknown.returncode == 1 and unknown.stderr.startswith("search_policy: ")
    assert len(unknown.stderr.splitlines()) == 1 and not (tmp_path / "sweep").exists()
