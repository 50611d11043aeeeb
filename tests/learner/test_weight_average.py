"""``optim.ema_decay``: the greedy policy as an exponential moving average of the online network's weights."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from torch import nn

from wh_rl.config import Config, ConfigError, OptimConfig
from wh_rl.evaluate import main as evaluate_main
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.loss import make_weight_average
from wh_rl.learner.policy import export_model
from wh_rl.train import main as train_main


def test_the_average_copies_the_first_update_then_moves_a_tenth_of_the_way_each_update():
    online = nn.Linear(2, 1, bias=False)
    average = make_weight_average(Config(optim=OptimConfig(ema_decay=0.9)), online)
    expected = None
    for weights in ([1.0, -2.0], [3.0, 0.0], [-1.0, 4.0]):
        with torch.no_grad():
            online.weight.copy_(torch.tensor([weights]))
        average.update_parameters(online)
        new = torch.tensor([weights])
        expected = new if expected is None else 0.9 * expected + 0.1 * new
        torch.testing.assert_close(average.module.weight, expected, rtol=0, atol=1e-6)
    torch.testing.assert_close(average.module.weight, torch.tensor([[0.9 * 1.2 - 0.1, 0.9 * -1.8 + 0.4]]), rtol=0,
                               atol=1e-6)
    assert online.weight.tolist() == [[-1.0, 4.0]]  # the online network is not touched


def test_no_average_without_a_decay():
    assert make_weight_average(Config(), nn.Linear(2, 1)) is None


@pytest.mark.parametrize("decay", [1.0, -0.1])
def test_ema_decay_outside_0_1_is_a_config_error(decay):
    with pytest.raises(ConfigError, match=rf"optim.ema_decay={decay}: must lie in \[0, 1\) \(0: off\)"):
        OptimConfig(ema_decay=decay)


def same_weights(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[key], b[key]) for key in a)


@pytest.fixture(scope="module")
def averaged_run(tmp_path_factory):
    """A smoke run with ``optim.ema_decay=0.9``: 1,600 action steps in batches of 32 (32 envs) and
    replications of at most 25 steps, 2 updates a batch from the 960-step warm-up (the 30th batch) on:
    42 updates; a greedy evaluation every 20 replications, the first before the warm-up ends (all
    32 envs have ended a replication by their 25th step)."""
    run_dir = tmp_path_factory.mktemp("averaged")
    train = pytest.MonkeyPatch()
    train.setattr("sys.argv", ["wh_rl.train", "experiment=smoke", "train.progress=false", "train.replications=100000",
                               "train.max_frames=1600", "env.max_steps=25", "buffer.warmup_frames=960",
                               "eval.interval_replications=20", "optim.ema_decay=0.9",
                               f"hydra.run.dir={run_dir}"])
    try:
        train_main()
    finally:
        train.undo()
    return run_dir


def read_scalars(run_dir, name: str) -> list[tuple[int, float]]:
    lines = (run_dir / "logs" / "scalars" / f"{name}.csv").read_text().splitlines()
    return [(int(step), float(value)) for step, value in (line.split(",") for line in lines)]


def test_training_averages_after_every_adam_step_and_keeps_both_networks(averaged_run):
    saved = load_checkpoint(averaged_run)
    assert saved["progress"]["updates"] == 2 * (50 - 29)
    assert saved["weight_average"]["updates"] == saved["progress"]["updates"]
    online = {key.removeprefix("value_network_params."): value for key, value in saved["loss_module"].items()
              if key.startswith("value_network_params.")}
    average = saved["weight_average"]["actor"]
    assert average.keys() == online.keys()  # the actor's own state: what load_actor and a model file hold
    assert not any(torch.equal(average[key], value) for key, value in online.items())


def test_the_online_network_is_evaluated_on_the_averages_scenarios(averaged_run):
    first_update = read_scalars(averaged_run, "train/loss")[0][0]
    rows = {name: {metric: read_scalars(averaged_run, f"{name}/{metric}") for metric in
                   ("within_0ft", "within_15ft", "no_selection", "mean_steps")} for name in ("eval", "eval_online")}
    assert [step for step, _ in rows["eval"]["mean_steps"]] == [step for step, _ in rows["eval_online"]["mean_steps"]]
    before = [i for i, (step, _) in enumerate(rows["eval"]["mean_steps"]) if step < first_update]
    assert before  # evaluations before the first update, when both networks are the initial one
    for i in before:
        assert {m: rows["eval"][m][i] for m in rows["eval"]} == {m: rows["eval_online"][m][i] for m in rows["eval"]}


def test_evaluate_plays_the_average_unless_told_the_online_network(averaged_run, tmp_path, run_main):
    figures = {}
    for weights in (None, "average", "online"):
        out = tmp_path / str(weights)
        args = ["wh_rl.evaluate", f"checkpoint={averaged_run}", "replications=200", f"hydra.run.dir={out}"]
        run_main(evaluate_main, *args, *([f"weights={weights}"] if weights else []), check=True)
        figures[weights] = json.loads((out / "eval.json").read_text())["2"]
    assert "weights" not in figures[None] and figures["online"]["weights"] == "online"
    assert figures[None] == {key: value for key, value in figures["average"].items() if key != "weights"}
    assert "DQN (ours), online weights" in (tmp_path / "online" / "table1.md").read_text()
    # the exported model is the average
    model = load_checkpoint(export_model(averaged_run, tmp_path / "model.pt"))
    assert same_weights(model["actor"], load_checkpoint(averaged_run)["weight_average"]["actor"])


def test_a_resume_continues_the_saved_average(averaged_run, tmp_path, run_main):
    run_dir = shutil.copytree(averaged_run, tmp_path / "run")  # a resume writes into the run it resumes
    saved = load_checkpoint(run_dir)["weight_average"]
    # no updates after the resume (optim.updates_per_batch=0): the average must stay the saved one
    run_main(train_main, "wh_rl.train", f"resume={run_dir}", "train.max_frames=1920", "optim.updates_per_batch=0",
             f"hydra.run.dir={tmp_path / 'resumed'}", check=True)
    resumed = load_checkpoint(run_dir)
    assert resumed["progress"]["frames"] == 1920 and resumed["progress"]["updates"] == 42
    assert resumed["weight_average"]["updates"] == 42 and same_weights(resumed["weight_average"]["actor"], saved["actor"])


@pytest.mark.parametrize("weights, make, message", [
    ("average", "no_average", "weights=average: the checkpoint keeps no weight average (it trained with "
                              "optim.ema_decay=0)"),
    ("online", "model_file", "weights=online: a model file keeps only the policy it plays; give a training "
                             "run's checkpoint.pt"),
    ("best", "checkpoint", "weights='best': must be average or online (or left out: the policy the checkpoint "
                           "plays)"),
])
def test_weights_a_checkpoint_does_not_have_is_one_clear_error(averaged_run, tmp_path, run_main, weights, make,
                                                               message):
    path = tmp_path / "given.pt"
    if make == "model_file":
        export_model(averaged_run, path)
    else:
        saved = load_checkpoint(averaged_run)
        if make == "no_average":
            del saved["weight_average"]
        torch.save(saved, path)
    out = run_main(evaluate_main, "wh_rl.evaluate", f"checkpoint={path}", "replications=100", f"weights={weights}",
                   f"hydra.run.dir={tmp_path / 'eval'}")
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1] == f"wh_rl.evaluate: error: {message}"
