"""wh_rl.decision: the Figure 2 decision-support call on a rigged network with a known search."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from wh_rl.config import Config, LayoutConfig
from wh_rl.decision.selector import TaskSelector, select_task
from wh_rl.learner.checkpoint import save_checkpoint
from wh_rl.learner.loss import make_loss
from wh_rl.learner.models import make_actor
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import LayoutError, parse_layout
from wh_rl.warehouse.maps import load_layout

DOWN = 1


def always_down_checkpoint() -> dict:
    """A checkpoint whose greedy policy always moves down (Q = bias, down highest)."""
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"))
    actor = make_actor(cfg, make_env(cfg, num_envs=1))
    head = actor.module[0].module.head[-1]  # QValueActor -> network -> last Linear
    with torch.no_grad():
        head.weight.zero_()
        head.bias.copy_(torch.tensor([0.0, 1.0, 0.0, 0.0]))
    loss_module, _ = make_loss(cfg, actor)
    return {"config": OmegaConf.to_container(OmegaConf.structured(cfg)), "loss_module": loss_module.state_dict()}


def test_batched_selection_returns_the_searched_path():
    selector = TaskSelector(always_down_checkpoint())
    # env 0: straight down column 1 reaches task 0 at (4, 1) in 3 steps (task 1 at (7, 1) is farther);
    # env 1: down from the bottom aisle bumps the wall until the 250-step limit, no selection.
    choice = selector([[1, 1], [8, 4]], [[[4, 1], [7, 1]], [[6, 1], [7, 1]]])
    assert choice.batch_size == torch.Size([2])
    assert choice["selected_task"].tolist() == [0, -1]
    assert choice["steps"].tolist() == [3, 250]
    assert choice["task_distances"].tolist() == [[3, 6], [5, 4]]
    assert choice["path"].shape == (2, 251, 2)
    assert choice["path"][0, :4].tolist() == [[1, 1], [2, 1], [3, 1], [4, 1]]
    assert (choice["path"][0, 4:] == -1).all()
    assert (choice["path"][1] == torch.tensor([8, 4])).all()


def test_unbatched_call_and_one_off_function(tmp_path):
    checkpoint = always_down_checkpoint()
    choice = TaskSelector(checkpoint)([5, 8], [[2, 8], [7, 8]])  # (7, 8) is 2 cells below
    assert choice.batch_size == torch.Size([])
    assert int(choice["selected_task"]) == 1 and choice["path"].tolist() == [[5, 8], [6, 8], [7, 8]]
    path = save_checkpoint(tmp_path / "checkpoint.pt", checkpoint)
    assert select_task(path, [5, 8], [[2, 8], [7, 8]])["path"].tolist() == [[5, 8], [6, 8], [7, 8]]
    # three tasks with the same two-task checkpoint: the network does not depend on K
    assert TaskSelector(checkpoint)([1, 1], [[8, 3], [4, 1], [2, 8]])["selected_task"].item() == 1


def test_another_map_of_the_same_size_and_errors():
    checkpoint = always_down_checkpoint()
    mirrored = parse_layout("\n".join(load_layout("small").rows[::-1]), name="mirrored")  # racks upside down
    selector = TaskSelector(checkpoint, layout=mirrored)
    assert selector.env(1, 2).base_env.layout.rows == mirrored.rows
    # (4, 2) is an aisle cell of the mirrored map but a rack of the original
    assert selector([4, 1], [[6, 1], [7, 1]])["path"][:3].tolist() == [[4, 1], [5, 1], [6, 1]]
    with pytest.raises(ValueError, match=r"invalid scenario for env 0: vehicle_position is not a pathway cell"):
        TaskSelector(checkpoint)([4, 2], [[4, 1], [7, 1]])
    assert selector([4, 2], [[6, 1], [7, 1]])["steps"].item() == 250  # accepted; down bumps a rack
    with pytest.raises(ValueError, match=r"vehicle_position must be \[B, 2\] and task_positions \[B, K, 2\]"):
        TaskSelector(checkpoint)([[1, 1]], [[4, 1], [7, 1]])
    with pytest.raises(LayoutError, match=r"paper.yaml: a 26x26 map does not fit the 10x10 frame"):
        TaskSelector(checkpoint, layout=load_layout("paper"))([1, 1], [[4, 2], [7, 2]])
    smaller = parse_layout("#####\n#...#\n#.S.#\n#...#\n#####", name="five")  # padded with walls to 10x10
    choice = TaskSelector(checkpoint, layout=smaller)([1, 1], [[2, 1], [2, 3]])
    assert (choice["selected_task"].item(), choice["path"][:2].tolist()) == (0, [[1, 1], [2, 1]])


def test_exported_model_is_small_and_selects_like_the_checkpoint(tmp_path):
    from wh_rl.learner.policy import export_model

    checkpoint = always_down_checkpoint()
    source = save_checkpoint(tmp_path / "run" / "checkpoint.pt", {**checkpoint, "optimizer": {"big": torch.zeros(10**6)}})
    model = export_model(tmp_path / "run", tmp_path / "model.pt")
    assert model.stat().st_size < source.stat().st_size / 2
    scenario = ([[1, 1], [5, 8]], [[[4, 1], [7, 1]], [[2, 8], [7, 8]]])
    assert select_task(model, *scenario)["path"].tolist() == select_task(source, *scenario)["path"].tolist()
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "wh_rl.train", f"resume={model}", f"hydra.run.dir={tmp_path / 'r'}"],
                         capture_output=True, text=True)
    assert out.returncode == 1 and f"{model}: a model file (no optimizer or replay state)" in out.stderr
    assert "Traceback" not in out.stderr
