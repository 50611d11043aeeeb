"""tools/capacity_fit.py refuses what it cannot fit with one message, before any update."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from wh_rl.common.paths import config_dir
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.policy import greedy_on_own_map
from wh_rl.warehouse.oracle import advantage_learning_values

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import capacity_fit  # noqa: E402


def run(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["capacity_fit.py", *args])
    capacity_fit.main()


@pytest.mark.parametrize("args, message", [
    (["--batch", "0"], "argument --batch: 0: must be at least 1"),
    (["--eval-every", "-1"], "argument --eval-every: -1: must be at least 1"),
    (["--minutes", "0"], "--minutes 0: must be positive"),
    (["--eval-replications", "50"], "--eval-replications 50: must be a multiple of 100 (blocks of 100)"),
])
def test_counts_it_cannot_fit_are_usage_errors(monkeypatch, capsys, args, message):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, *args)
    assert stop.value.code == 2 and capsys.readouterr().err.splitlines()[-1] == f"capacity_fit.py: error: {message}"


@pytest.mark.parametrize("override, message", [
    ("optim.nosuch=1", "capacity_fit: Could not override 'optim.nosuch'."),
    ("layout=nowhere", "capacity_fit: In 'config': Could not find 'layout/nowhere'"),
    ("task_count=999", f"capacity_fit: {config_dir() / 'layout' / 'paper.yaml'}: task_count=999 needs more than 999 "
                       "task candidates, but layout 'paper' has 240"),
])
def test_bad_overrides_are_one_message(monkeypatch, override, message):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, override)
    assert str(stop.value.code) == message


def test_advantage_learning_targets_keep_the_best_move_and_scale_every_gap():
    q_star = torch.tensor([[0.5, 0.25, -0.5, 0.5], [-0.25, 0.0, -1.0, -0.5]])
    assert advantage_learning_values(q_star, 0.0) is q_star
    assert torch.equal(advantage_learning_values(q_star, 0.75),  # gaps times 4
                       torch.tensor([[0.5, -0.5, -3.5, 0.5], [-1.0, 0.0, -4.0, -2.0]]))


def test_the_loss_covers_all_free_or_taken_moves_as_asked():
    q = torch.tensor([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0]])
    targets = torch.tensor([[1.0, 0.0, 3.0, 10.0], [1.0, 3.0, 0.0, 0.0]])
    td = TensorDict({"action_mask": torch.tensor([[True, True, True, False], [True, False, False, False]]),
                     "action": torch.tensor([3, 1])}, batch_size=[2])
    losses = {moves: capacity_fit.fit_loss(q, targets, capacity_fit.moves_in_loss(td, moves)).item()
              for moves in ("all", "free", "taken")}
    assert losses == {"all": (4 + 36 + 1 + 9) / 8, "free": (0 + 4 + 0 + 1) / 4, "taken": (36 + 9) / 2}


@pytest.mark.parametrize("alpha", ["1", "-0.1", "1.5"])
def test_an_advantage_learning_coefficient_outside_0_1_is_a_usage_error(monkeypatch, capsys, alpha):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, "--advantage-learning", alpha)
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"capacity_fit.py: error: argument --advantage-learning: {alpha}: must be in [0, 1)")


def test_optimal_walks_and_dqn_walks_are_one_choice(monkeypatch, capsys):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, "--optimal", "0.9", "--dqn-walks")
    assert stop.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        "capacity_fit.py: error: argument --dqn-walks: not allowed with argument --optimal")


def test_the_saved_fit_is_a_model_file_with_the_fits_gamma_and_alpha(monkeypatch, tmp_path, capsys):
    path = tmp_path / "fit.pt"
    run(monkeypatch, "--minutes", "0.02", "--eval-replications", "100", "--gamma", "0.9", "--advantage-learning",
        "0.5", "--loss-moves", "taken", "--dqn-walks", "--save", str(path), "layout=small", "task_count=2")
    cfg, _, actor = greedy_on_own_map(path, 1, 0)
    saved = load_checkpoint(path)
    assert (cfg.layout.name, cfg.task_count, cfg.loss.gamma, cfg.loss.advantage_learning) == ("small", 2, 0.9, 0.5)
    assert saved["progress"]["updates"] == int(capsys.readouterr().out.splitlines()[-1].split("|")[1].replace(",", ""))
    assert all(torch.equal(a, b) for a, b in zip(actor.state_dict().values(), saved["actor"].values()))
