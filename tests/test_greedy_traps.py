"""tools/greedy_traps.py on a policy whose failures are known: always moving down."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from test_decision import always_down_checkpoint

from wh_rl.checkpoint import save_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import greedy_traps  # noqa: E402
from greedy_traps import traps  # noqa: E402


def test_an_always_down_policy_fails_by_pushing_into_one_cell(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    counts = traps(path, replications=200, seed=5, window=20)
    # down reaches a task only when one lies straight below; every other search ends pressed
    # against the rack or wall beneath it for the rest of its 250 steps
    assert 0 < counts["failed"] < 200
    assert (counts["one cell"], counts["two cells"], counts["more"]) == (counts["failed"], 0, 0)
    assert counts["bump share"] == 1.0


def test_a_missing_checkpoint_is_named_before_any_run_is_played(tmp_path, monkeypatch, capsys):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    monkeypatch.setattr(sys, "argv", ["greedy_traps.py", str(path), str(tmp_path / "gone")])
    with pytest.raises(SystemExit, match=f"^greedy_traps: {tmp_path / 'gone'}: checkpoint not found$"):
        greedy_traps.main()
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("option", ["--replications", "--window"])
def test_a_count_below_one_is_refused(tmp_path, monkeypatch, capsys, option):
    monkeypatch.setattr(sys, "argv", ["greedy_traps.py", str(tmp_path), option, "0"])
    with pytest.raises(SystemExit) as stop:
        greedy_traps.main()
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == f"greedy_traps.py: error: argument {option}: 0: must be at least 1"
