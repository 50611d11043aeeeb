"""tools/diagnose.py: value errors against the exact values on hand-made states and the states a
scripted search visits; wrong picks counted on hand-made scenarios; the traps of a policy whose
failures are known (always moving down); and the errors the subcommands share."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from test_selector import always_down_checkpoint

from wh_rl.learner.checkpoint import save_checkpoint
from wh_rl.learner.policy import greedy_on_own_map

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import diagnose  # noqa: E402


def test_errors_by_distance_band_on_hand_made_states():
    free = torch.tensor([[True, True, True, False], [True, True, False, False], [False, False, False, True]])
    exact = torch.tensor([[0.8, 0.8, 0.2, -5.0], [0.5, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.6]])
    q = torch.tensor([[0.7, 0.9, 0.5, 100.0], [0.3, 0.4, 9.0, 9.0], [5.0, 5.0, 5.0, 0.2]])
    distance, action = torch.tensor([3, 8, 4]), torch.tensor([1, 1, 3])  # shortest move, a wrong one, the only one
    bands = diagnose.value_errors(q, exact, free, distance, action)
    assert list(bands) == ["1-5", "6-10", "11-15", "16-20", "21-30", "31+"]
    near, middle = bands["1-5"], bands["6-10"]
    assert (near["states"], near["wrong moves"], middle["states"], middle["wrong moves"]) == (2, 0.0, 1, 1.0)
    assert near["best-value error"] == pytest.approx((0.1 - 0.4) / 2)  # blocked moves' values left out
    assert near["rms error"] == pytest.approx(math.sqrt((0.01 + 0.01 + 0.09 + 0.16) / 4))
    assert near["gap kept"] == pytest.approx(0.4 / 0.6)  # the third state has no other free move
    assert middle["best-value error"] == pytest.approx(-0.1) and middle["gap kept"] == pytest.approx(-0.1 / 0.4)
    assert bands["31+"]["states"] == 0 and math.isnan(bands["31+"]["gap kept"])


def test_a_scripted_search_yields_each_state_it_visits_until_a_task_or_a_repeat(tmp_path):
    cfg, env, actor = greedy_on_own_map(save_checkpoint(tmp_path / "down.pt", always_down_checkpoint()), 2, 0)
    # env 0: straight down from (1, 1) to the task at (4, 1), 3 states; env 1: down bumps the wall at (8, 4),
    # the vehicle stays, so the next frame stack repeats the first: 1 state
    scenarios = TensorDict({"vehicle_position": torch.tensor([[1, 1], [8, 4]]),
                            "task_positions": torch.tensor([[[4, 1], [7, 1]], [[6, 1], [7, 1]]])}, batch_size=[2])
    q, exact, free, distance, action = diagnose.visited_states(env, actor, 0.9, 0.0, scenarios)
    assert distance.tolist() == [3, 4, 2, 1] and action.tolist() == [1, 1, 1, 1]
    assert torch.equal(q, torch.tensor([[0.0, 1.0, 0.0, 0.0]]).expand(4, 4))
    assert free[1].tolist() == [True, False, True, True]  # the bump is not free
    assert exact[[0, 2, 3], 1].tolist() == pytest.approx([-0.01 + 0.9 * (-0.01 + 0.9), -0.01 + 0.9, 1.0])
    bands = diagnose.value_errors(q, exact, free, distance, action)
    assert bands["1-5"]["wrong moves"] == pytest.approx(1 / 4)  # the bump


def test_the_value_error_table_has_a_row_for_each_band_a_search_visited(tmp_path, run_main):
    path = save_checkpoint(tmp_path / "down.pt", always_down_checkpoint())
    out = run_main(diagnose.main, "diagnose.py", "value-errors", path, "--replications", "100", check=True).stdout
    rows = [line.split(" | ")[2] for line in out.splitlines()[3:]]
    cfg, env, actor = greedy_on_own_map(path, 100, 777)  # the subcommand's default seed: the same searches
    bands = diagnose.value_errors(*diagnose.visited_states(env, actor, cfg.loss.gamma, cfg.loss.advantage_learning))
    assert rows == [band for band, row in bands.items() if row["states"] > 0] and "31+" not in rows
    assert "nan" not in out


def test_wrong_picks_are_sorted_by_excess_cells_beside_the_rectilinear_rule():
    distances = torch.tensor([[5, 7, 9], [10, 6, 20], [4, 8, 30], [3, 13, 2], [12, 12, 40], [9, 8, 7]])
    selected = torch.tensor([0, 0, 1, 1, 1, -1])  # right, +4, +4, +11, a tie (right), none
    rectilinear = torch.tensor([1, 1, 0, 1, 0, 2])  # wrong, right, right, wrong (its pick), right, right
    counts = diagnose.wrong_picks(selected, distances, rectilinear)
    assert {key: value for key, value in counts.items() if not key.startswith("nearest")} == {
        "replications": 6, "no selection": 1, "wrong": 3, "rectilinear right": 2, "rectilinear task": 1,
        "1": 0, "2-3": 0, "4-9": 2, "10+": 1}
    assert counts["nearest, wrong picks"] == pytest.approx((6 + 4 + 2) / 3)
    assert counts["nearest, all"] == pytest.approx((5 + 6 + 4 + 2 + 12 + 7) / 6)


def test_no_wrong_pick_leaves_their_mean_distance_undefined():
    counts = diagnose.wrong_picks(torch.tensor([1]), torch.tensor([[3, 2]]), torch.tensor([0]))
    assert counts["wrong"] == 0 and counts["1"] == 0 and math.isnan(counts["nearest, wrong picks"])


def test_a_played_model_accounts_for_every_replication(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    counts = diagnose.play_wrong_picks(path, replications=200, seed=5, precision="fp32")
    picked = 200 - counts["no selection"]
    # moving down ends at the one task straight below, if any: the nearest only sometimes
    assert 0 < counts["no selection"] < 200 and 0 < counts["wrong"] < picked
    assert sum(counts[diagnose.bin_label(*b)] for b in diagnose.EXCESS_BINS) == counts["wrong"]


def test_an_always_down_policy_fails_by_pushing_into_one_cell(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    counts = diagnose.traps(path, replications=200, seed=5, window=20)
    # down reaches a task only when one lies straight below; every other search ends pressed
    # against the rack or wall beneath it for the rest of its 250 steps
    assert 0 < counts["failed"] < 200
    assert (counts["one cell"], counts["two cells"], counts["more"]) == (counts["failed"], 0, 0)
    assert counts["bump share"] == 1.0


@pytest.mark.parametrize("command", list(diagnose.SUBCOMMANDS))
def test_a_missing_model_is_named_before_any_is_played(tmp_path, monkeypatch, capsys, command):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    monkeypatch.setattr(sys, "argv", ["diagnose.py", command, str(path), str(tmp_path / "gone")])
    with pytest.raises(SystemExit, match=f"^diagnose {command}: {tmp_path / 'gone'}: checkpoint not found$"):
        diagnose.main()
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("command, option", [("greedy-traps", "--replications"), ("greedy-traps", "--window"),
                                             ("value-errors", "--replications")])
def test_a_count_below_one_is_refused(tmp_path, monkeypatch, capsys, command, option):
    monkeypatch.setattr(sys, "argv", ["diagnose.py", command, str(tmp_path), option, "0"])
    with pytest.raises(SystemExit) as stop:
        diagnose.main()
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"diagnose.py {command}: error: argument {option}: 0: must be at least 1")
