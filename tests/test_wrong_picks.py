"""tools/wrong_picks.py: wrong picks counted on hand-made scenarios, and its errors."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch
from test_decision import always_down_checkpoint

from wh_rl.checkpoint import save_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import wrong_picks  # noqa: E402


def test_wrong_picks_are_sorted_by_excess_cells_beside_the_rectilinear_rule():
    distances = torch.tensor([[5, 7, 9], [10, 6, 20], [4, 8, 30], [3, 13, 2], [12, 12, 40], [9, 8, 7]])
    selected = torch.tensor([0, 0, 1, 1, 1, -1])  # right, +4, +4, +11, a tie (right), none
    rectilinear = torch.tensor([1, 1, 0, 1, 0, 2])  # wrong, right, right, wrong (its pick), right, right
    counts = wrong_picks.wrong_picks(selected, distances, rectilinear)
    assert {key: value for key, value in counts.items() if not key.startswith("nearest")} == {
        "replications": 6, "no selection": 1, "wrong": 3, "rectilinear right": 2, "rectilinear task": 1,
        "1": 0, "2-3": 0, "4-9": 2, "10+": 1}
    assert counts["nearest, wrong picks"] == pytest.approx((6 + 4 + 2) / 3)
    assert counts["nearest, all"] == pytest.approx((5 + 6 + 4 + 2 + 12 + 7) / 6)


def test_no_wrong_pick_leaves_their_mean_distance_undefined():
    counts = wrong_picks.wrong_picks(torch.tensor([1]), torch.tensor([[3, 2]]), torch.tensor([0]))
    assert counts["wrong"] == 0 and counts["1"] == 0 and math.isnan(counts["nearest, wrong picks"])


def test_a_played_model_accounts_for_every_replication(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    counts = wrong_picks.play(path, replications=200, seed=5, precision="fp32")
    picked = 200 - counts["no selection"]
    # moving down ends at the one task straight below, if any: the nearest only sometimes
    assert 0 < counts["no selection"] < 200 and 0 < counts["wrong"] < picked
    assert sum(counts[wrong_picks.bin_label(*b)] for b in wrong_picks.EXCESS_BINS) == counts["wrong"]


def test_a_missing_model_is_named_before_any_is_played(tmp_path, monkeypatch, capsys):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    monkeypatch.setattr(sys, "argv", ["wrong_picks.py", str(path), str(tmp_path / "gone")])
    with pytest.raises(SystemExit, match=f"^wrong_picks: {tmp_path / 'gone'}: checkpoint not found$"):
        wrong_picks.main()
    assert capsys.readouterr().out == ""
