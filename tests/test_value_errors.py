"""tools/value_errors.py: errors against the exact values on hand-made states, the states a
scripted search visits, and its errors."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from test_decision import always_down_checkpoint

from wh_rl.checkpoint import save_checkpoint
from wh_rl.decision import greedy_on_own_map

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import value_errors  # noqa: E402


def test_errors_by_distance_band_on_hand_made_states():
    free = torch.tensor([[True, True, True, False], [True, True, False, False], [False, False, False, True]])
    exact = torch.tensor([[0.8, 0.8, 0.2, -5.0], [0.5, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.6]])
    q = torch.tensor([[0.7, 0.9, 0.5, 100.0], [0.3, 0.4, 9.0, 9.0], [5.0, 5.0, 5.0, 0.2]])
    distance, action = torch.tensor([3, 8, 4]), torch.tensor([1, 1, 3])  # shortest move, a wrong one, the only one
    bands = value_errors.value_errors(q, exact, free, distance, action)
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
    q, exact, free, distance, action = value_errors.visited_states(env, actor, 0.9, 0.0, scenarios)
    assert distance.tolist() == [3, 4, 2, 1] and action.tolist() == [1, 1, 1, 1]
    assert torch.equal(q, torch.tensor([[0.0, 1.0, 0.0, 0.0]]).expand(4, 4))
    assert free[1].tolist() == [True, False, True, True]  # the bump is not free
    assert exact[[0, 2, 3], 1].tolist() == pytest.approx([-0.01 + 0.9 * (-0.01 + 0.9), -0.01 + 0.9, 1.0])
    bands = value_errors.value_errors(q, exact, free, distance, action)
    assert bands["1-5"]["wrong moves"] == pytest.approx(1 / 4)  # the bump


def test_a_missing_model_is_named_before_any_is_played(tmp_path, monkeypatch, capsys):
    path = save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())
    monkeypatch.setattr(sys, "argv", ["value_errors.py", str(path), str(tmp_path / "gone")])
    with pytest.raises(SystemExit, match=f"^value_errors: {tmp_path / 'gone'}: checkpoint not found$"):
        value_errors.main()
    assert capsys.readouterr().out == ""


def test_the_table_has_a_row_for_each_band_a_search_visited(tmp_path, run_main):
    path = save_checkpoint(tmp_path / "down.pt", always_down_checkpoint())
    out = run_main(value_errors.main, "value_errors.py", path, "--replications", "100", check=True).stdout
    rows = [line.split(" | ")[2] for line in out.splitlines()[3:]]
    cfg, env, actor = greedy_on_own_map(path, 100, 777)  # the tool's default seed: the same searches
    bands = value_errors.value_errors(*value_errors.visited_states(env, actor, cfg.loss.gamma, cfg.loss.advantage_learning))
    assert rows == [band for band, row in bands.items() if row["states"] > 0] and "31+" not in rows
    assert "nan" not in out
