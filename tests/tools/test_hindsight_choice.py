"""tools/hindsight_choice.py: the choices among executed runs, worked out by hand on a two-replication report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import hindsight_choice  # noqa: E402


def rule(p95: list[float], tardiness: list[float | None]) -> dict:
    return {"params": {}, "per_replication": {"wait_s_p95": p95, "weighted_tardiness_s": tardiness}}


def test_each_choice_is_scored_against_every_online_rule(tmp_path, capsys):
    point = {"map": "paper", "vehicles": 3, "load": 0.5, "rate": 140.5, "rules": {
        "a": rule([10, 30], [0, 2]), "b": rule([30, 10], [None, 0]),  # means (20, 1) and (20, 0)
        "learned": rule([0, 0], [0, 0]),  # not an online rule: never a candidate or a bar
        "hindsight": rule([25, 25], [0, 0])}}  # (25, 0): above both on p95
    report = tmp_path / "shift.json"
    report.write_text(json.dumps({"points": [point]}))
    assert hindsight_choice.main(["--report", str(report), "--weights", "1", "100"]) == 0
    rows = capsys.readouterr().out.splitlines()
    # W=1: a's run on the first replication (10 + 0), b's on the second (10 + 0): (10, 0), below both;
    # W=100 and tardiness first choose the same runs
    assert rows[0] == "| map | vehicles | load | the study's hindsight | score W=1 | score W=100 | tardiness first |"
    assert rows[2:] == ["| paper | 3 | 0.5 | no | yes | yes | yes |", "| points at or below every rule | | | 0 | 1 | 1 | 1 |"]
    chosen = hindsight_choice.choose(hindsight_choice.runs(point)[1], None)
    assert chosen.tolist() == [[10.0, 0.0], [10.0, 0.0]]


def test_a_file_that_is_no_report_is_one_line(tmp_path, capsys):
    bad = tmp_path / "shift.json"
    bad.write_text("{}")
    assert hindsight_choice.main(["--report", str(bad)]) == 2
    assert capsys.readouterr().err.startswith(f"hindsight_choice: error: {bad}: not a study report (KeyError: ")
