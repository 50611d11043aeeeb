"""tools/search_policy.py at toy scale: the three searches with the same budget, the validated choice, the
held-out table against every baseline, a resumed search that runs nothing again, and bad values refused with one line."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("cmaes", reason="the study extra (pip install -e .[study]) is not installed")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import search_policy  # noqa: E402

TOY = ["--map", "paper", "--vehicles", "2", "--rate", "150", "--hours", "0.1", "--trials", "4", "--batch", "2",
       "--replications", "2", "--validation-replications", "2", "--held-out-replications", "2", "--top", "2"]


def test_toy_search(tmp_path, capsys):
    study = tmp_path / "shift.json"  # the study's report at this point on the same held-out streams: hindsight's row
    hindsight = {"wait_s_p95": [1.0, 1.0], "weighted_tardiness_s": [0.0, 0.0]}
    study.write_text(json.dumps({"setup": {"seed": 0, "replications": 2, "hours": 0.1}, "points": [
        {"map": "paper", "vehicles": 2, "rate": 150.0, "load": 1.0, "rules": {"hindsight": {"per_replication": hindsight}}}]}))
    args = [*TOY, "--sweep", str(tmp_path / "sweep"), "--out", str(tmp_path / "search.json"), "--study", str(study)]
    assert search_policy.main(args) == 0
    result = json.loads((tmp_path / "search.json").read_text())
    assert result["setup"]["budget"] == {"trials": 4, "replications": 2}
    assert set(result["searches"]) == {"policy", "rolling_horizon", "hungarian_urgency"}
    assert set(result["searches"]["rolling_horizon"]["shipped"]["params"]) == {"urgency_weight_s", "horizon_s"}
    assert set(result["searches"]["hungarian_urgency"]["shipped"]["params"]) == {"urgency_weight_s"}
    policy = result["searches"]["policy"]["shipped"]["params"]
    assert set(policy) == set(search_policy.POLICY_SPACE)  # every term: the unsearched ones off
    assert {key: policy[key] for key in ("policy.loaded_weight", "policy.slack_weight_s", "policy.next_weight",
                                         "policy.traffic_weight_s")} == dict.fromkeys(
        ("policy.loaded_weight", "policy.slack_weight_s", "policy.next_weight", "policy.traffic_weight_s"), 0.0)
    assert policy["age_weight"] >= 0  # searched around 0, clipped
    for search in result["searches"].values():
        assert len(search["shipped"]["per_replication"]["tasks"]) == 2  # the validation streams
        assert [v["source"] for v in search["validated"]] == ["search"] * 2 + ["start"]  # --top 2, then the start
    assert result["searches"]["rolling_horizon"]["validated"][-1]["params"] == \
        {"urgency_weight_s": 1000.0, "horizon_s": 80.0}  # the middle of its ranges, where its search began
    assert set(result["validation_against"]) == {"rolling_horizon", "hungarian_urgency"}
    held = result["held_out"]
    assert set(held["per_replication"]) == {"policy", "rolling_horizon", "hungarian_urgency", "nearest", "fcfs",
                                            "priority_nearest", "hungarian"}
    assert all(len(f["tasks"]) == 2 for f in held["per_replication"].values())  # --held-out-replications
    assert held["best_baseline"] in held["policy_against"] and "policy" not in held["policy_against"]
    assert set(held["policy_against"]["fcfs"]) == {"wait_s_p95", "weighted_tardiness_s", "wait_s_mean"}
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| rule | p95 wait s") and len([r for r in table if r.startswith("| ")]) == 1 + 7
    goal = held["goal"]  # hindsight 1 s: the gap is nearly all of the best baseline's p95, so 10 % is needed
    assert goal["best_baseline"] == held["best_baseline"] and goal["needed"] == 0.1
    assert set(goal) >= {"wait_s_p95", "weighted_tardiness_s", "met", "level"}
    assert f"search_policy: goal at load 1 against {goal['best_baseline']} (needs 10.0 % lower p95): " in "\n".join(table)
    jobs = sorted((tmp_path / "sweep" / "jobs").iterdir())
    stamps = [p.stat().st_mtime_ns for p in jobs]
    elsewhere = [*args[:-1], str(tmp_path / "none.json")]  # no study report: no goal check
    assert search_policy.main(elsewhere) == 0  # the studies go on from the storage: nothing runs again
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "sweep" / "jobs").iterdir())] == stamps
    assert "goal" not in json.loads((tmp_path / "search.json").read_text())["held_out"]


def test_bad_values_are_one_line(tmp_path, run_main):
    zero = run_main(search_policy.main, "search_policy.py", *TOY, "--trials", "0", "--sweep", tmp_path / "sweep")
    assert zero.returncode == 2 and zero.stderr.splitlines()[-1] == \
        "search_policy.py: error: --trials 0: must be at least 1"
    weight = run_main(search_policy.main, "search_policy.py", *TOY, "--tardiness-weight", "-2", "--sweep", tmp_path / "w")
    assert weight.returncode == 2 and weight.stderr.splitlines()[-1] == \
        "search_policy.py: error: --tardiness-weight -2.0: must be at least 0"
    term = run_main(search_policy.main, "search_policy.py", *TOY, "--terms", "policy.nosuch", "--sweep", tmp_path / "s")
    assert term.returncode == 2 and "--terms: invalid choice: 'policy.nosuch'" in term.stderr.splitlines()[-1]
    unknown = run_main(search_policy.main, "search_policy.py", "--map", "nosuchmap", "--sweep", tmp_path / "sweep")
    assert unknown.returncode == 1 and unknown.stderr.startswith("search_policy: ")
    assert len(unknown.stderr.splitlines()) == 1 and not (tmp_path / "sweep").exists()
