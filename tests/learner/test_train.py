"""python -m wh_rl.train end to end: smoke runs, sweeps, launchers, learning and config errors (resume and
interrupts: test_checkpoint.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from wh_rl.common.build_info import code_commit, cpu_name
from wh_rl.common.paths import config_dir
from wh_rl.config import compose_config
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.train import main as train_main
from wh_rl.warehouse.factory import make_env

QUICK = ["experiment=smoke", "train.progress=false", "train.replications=100", "eval.interval_replications=100"]


def run_train(*args: str, cwd: Path | None = None, check: bool = True, timeout: float = 300):
    proc = subprocess.run(
        [sys.executable, "-m", "wh_rl.train", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}")
    return proc


def read_csv(path: Path) -> list[tuple[int, float]]:
    return [(int(s), float(v)) for s, v in (line.split(",") for line in path.read_text().splitlines())]


def test_smoke_run_writes_metrics_and_checkpoint(tmp_path):
    run_train(*QUICK, f"hydra.run.dir={tmp_path}", cwd=tmp_path.parent)
    summary = json.loads((tmp_path / "train_summary.json").read_text())
    assert summary["progress"]["replications"] >= 100
    assert set(summary["last_eval"]) >= {"0", "5", "10", "15", "no_selection", "mean_steps"}
    assert (summary["commit"], summary["cpu"]) == (code_commit(), cpu_name())  # the code and CPU that trained it
    assert summary["commit"] is not None  # the tests run from a checkout
    checkpoint = load_checkpoint(tmp_path)
    assert checkpoint["finished"] and checkpoint["config"]["experiment"] == "smoke"
    assert checkpoint["progress"] == summary["progress"]
    scalars = tmp_path / "logs" / "scalars"
    for name in ("train/within_0ft", "train/within_15ft", "train/eps", "eval/within_0ft", "eval/no_selection",
                 "eval/frames", "eval/wall_seconds"):
        rows = read_csv(scalars / f"{name}.csv")
        assert rows and all(step >= 100 for step, _ in rows), name
    train_acc = read_csv(scalars / "train/within_0ft.csv")
    assert train_acc[0][0] == 100 and 0.0 <= train_acc[0][1] <= 100.0
    assert [step for step, _ in train_acc] == list(range(100, 100 * len(train_acc) + 1, 100))  # each block at its end
    assert (tmp_path / ".hydra" / "config.yaml").is_file()


def test_learning_rate_decays_over_the_action_step_budget(tmp_path):
    # 3,200 action steps in batches of 32 (smoke): updates from the 500-step warm-up on, at
    # 1e-3 until 1,600 steps, then linearly to 1e-4 at the last batch (3,200 of 3,200).
    run_train(*QUICK, "train.replications=100000", "train.max_frames=3200", "eval.at_end=false",
              "optim.lr_end=1e-4", "optim.lr_decay_from=0.5", f"hydra.run.dir={tmp_path}", cwd=tmp_path.parent)
    checkpoint = load_checkpoint(tmp_path)
    assert checkpoint["progress"]["frames"] == 3200
    assert checkpoint["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-4, rel=1e-9)
    lrs = [lr for _, lr in read_csv(tmp_path / "logs" / "scalars" / "train/lr.csv")]
    assert lrs[0] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert any(1e-4 < lr < 1e-3 for lr in lrs)


def test_multirun_two_jobs(tmp_path):
    run_train("-m", *QUICK, "train.replications=20", "eval.interval_replications=0", "seed=0,1",
              f"hydra.sweep.dir={tmp_path}")
    for job in ("0", "1"):
        assert load_checkpoint(tmp_path / job)["config"]["seed"] == int(job)


def test_a_sweep_job_with_a_users_mistake_does_not_stop_the_others(tmp_path):
    out = run_train("-m", *QUICK, "train.replications=20", "eval.interval_replications=0", "task_count=99,2",
                    f"hydra.sweep.dir={tmp_path}", check=False)
    assert out.returncode == 1
    assert load_checkpoint(tmp_path / "1")["config"]["task_count"] == 2  # the job after the failed one ran
    assert not (tmp_path / "0").exists()  # the refused job left no folder behind
    error = (f"wh_rl.train: error: {config_dir() / 'layout' / 'small.yaml'}: task_count=99 needs more than 99 task "
             "candidates, but layout 'small' has 32")
    lines = [line for line in out.stderr.splitlines() if line and "[torchrl][INFO]" not in line]
    assert lines[0] == error  # when the job failed
    assert lines[1].startswith(f"wh_rl.train: done in {tmp_path / '1'}: ")
    assert lines[2:] == ["wh_rl.train: 1 of 2 sweep jobs failed (#0); each error is above"]  # no HYDRA_FULL_ERROR hint
    assert (tmp_path / "multirun.yaml").is_file()


def test_a_sweep_whose_every_job_failed_leaves_no_sweep_folder(tmp_path):
    sweep = tmp_path / "sweep"
    out = run_train("-m", *QUICK, "task_count=99,98", f"hydra.sweep.dir={sweep}", check=False)
    assert out.returncode == 1 and not sweep.exists() and "Traceback" not in out.stderr
    errors = [f"wh_rl.train: error: {config_dir() / 'layout' / 'small.yaml'}: task_count={k} needs more than {k} task "
              "candidates, but layout 'small' has 32" for k in (99, 98)]
    lines = [line for line in out.stderr.splitlines() if line and "[HYDRA]" not in line]
    assert lines == [*errors, "wh_rl.train: 2 of 2 sweep jobs failed (#0, #1); each error is above"]


@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_launchers(tmp_path, launcher):
    run_train("-m", *QUICK, "train.replications=20", "eval.interval_replications=0", "task_count=2,3",
              f"hydra/launcher={launcher}", f"hydra.sweep.dir={tmp_path}")
    assert sorted(load_checkpoint(tmp_path / job)["config"]["task_count"] for job in ("0", "1")) == [2, 3]


def test_multi_process_collection_is_a_config_switch(tmp_path):
    run_train(*QUICK, "train.replications=20", "eval.at_end=false", "collector.num_collectors=2",
              f"hydra.run.dir={tmp_path}")
    progress = load_checkpoint(tmp_path)["progress"]
    assert progress["replications"] >= 20 and progress["frames"] % 32 == 0 and progress["updates"] > 0




@pytest.mark.parametrize(
    "override, message",
    [
        ("task_count=abc", "task_count=abc"),
        ("task_count=0", "task_count=0: must be at least 1"),
        ("task_count=40", "task_count=40 needs more than 40 task candidates, but layout 'small' has 32"),
        ("optim.lrr=3", "Could not override 'optim.lrr'"),
        ("layout=nowhere", "Could not find 'layout/nowhere'"),
        ("layout.path=/no/such/map.txt", "/no/such/map.txt: layout file not found"),
        ("resume=/no/such/run", "/no/such/run: checkpoint not found"),
        ("env.num_envs=16 collector.frames_per_batch=20", "collector.frames_per_batch=20: must be a multiple"),
        ("device=tpu", "device='tpu': must be cpu, cuda, cuda:N or auto"),
        pytest.param("device=cuda", "device='cuda': no CUDA device is available",
                     marks=pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")),
        ("trace.every=-1", "trace.every=-1: must be >= 0"),
        ("train.max_minutes=0", "train.max_minutes=0.0: must be positive"),
        ("loss.n_steps=0", "loss.n_steps=0: must be at least 1"),
        ("trace.every=5 collector.num_collectors=2", "trace.every=5: training traces need in-process collection"),
        ("buffer.hindsight_goals=-1", "buffer.hindsight_goals=-1: must be >= 0 (0: off)"),
        ("buffer.hindsight_goals=1 collector.num_collectors=2",
         "buffer.hindsight_goals=1: hindsight relabelling follows each sub-env's replication through in-process"),
        ("env.min_task_count=3", "env.min_task_count=3: must lie in [1, task_count=2]"),
        ("env.curriculum_frames=100", "env.curriculum_frames=100: a curriculum draws maps at every reset"),
        ("train.warm_start_updates=-1", "train.warm_start_updates=-1: must be >= 0"),
        ("eval.final_blocks=0", "eval.final_blocks=0: must be null (eval.blocks) or at least 1"),
        ("model=planner model.iterations=0", "model.iterations=0: must be at least 1"),
        ("model=planner model.precision=bf16", "model.precision='bf16': the planner runs in fp32"),
        ("layout=generated layout.generator.dock_depth=[0,20]",
         "layout.generator.dock_depth=[0, 20]: must be [min, max] with 0 <= min <= max <= 16"),
        ("layout=generated layout.generator.diagonal_aisles=[3,1]",
         "layout.generator.diagonal_aisles=[3, 1]: must be [min, max] with 0 <= min <= max <= 4"),
        ("layout=generated layout.generator.seed=1000008",
         "layout.generator.seed=1000008: seeds 1000008..1000008 overlap the held-out suites' seeds"),
    ],
)
def test_config_errors_name_the_key(tmp_path, run_main, override, message):
    """In this process (``run_main``); the command line itself: the next test."""
    run_dir = tmp_path / "outputs" / "run"
    out = run_main(train_main, "wh_rl.train", "experiment=smoke", *override.split(), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert out.returncode == 1
    assert message in out.stderr
    assert "Traceback" not in out.stderr
    assert list(tmp_path.iterdir()) == []  # nothing half-written: not even Hydra's record of the refused run


def test_a_refused_run_keeps_a_folder_that_holds_anything_else(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    out = run_train("experiment=smoke", "task_count=40", f"hydra.run.dir={tmp_path}", check=False)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [f"wh_rl.train: error: {config_dir() / 'layout' / 'small.yaml'}: task_count=40 "
                                               "needs more than 40 task candidates, but layout 'small' has 32"]
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hydra", "notes.txt", "train.log"]


def test_the_last_evaluation_plays_eval_final_blocks(tmp_path):
    """The evaluations during training play ``eval.blocks`` blocks, the last one ``eval.final_blocks``."""
    run_train(*QUICK, "train.replications=100", "eval.final_blocks=3", f"hydra.run.dir={tmp_path}")
    saved = load_checkpoint(tmp_path)
    assert saved["last_eval"]["replications"] == 300 and saved["last_eval"]["blocks"] == 3
    during = (tmp_path / "logs" / "scalars" / "eval" / "within_0ft.csv").read_text().splitlines()
    assert len(during) == 1  # the run's one evaluation is its last (100 replications, the interval)


def test_user_map_file_from_the_command_line(tmp_path):
    layout = tmp_path / "mine.txt"
    layout.write_text("########\n#......#\n#.SS.S.#\n#......#\n########\n")
    run_train(*QUICK, "train.replications=10", "eval.interval_replications=0", f"layout.path={layout}",
              f"hydra.run.dir={tmp_path / 'run'}")
    assert load_checkpoint(tmp_path / "run")["config"]["layout"]["path"] == str(layout)


def test_runs_from_any_working_directory(tmp_path):
    """The config is found through the package, not the working directory."""
    out = run_train("experiment=smoke", "--cfg", "job", cwd=tmp_path)
    assert "experiment: smoke" in out.stdout and "task_count: 2" in out.stdout


def test_learning_beats_random_choice(tmp_path):
    """Within about a minute of CPU, the greedy policy beats random task choice widely.

    Small layout, 2 tasks, the smoke recipe for 60,000 action steps (about 90 s here).
    Numbers seen here are in docs/recipe.md ("The smoke recipe and the learning test").
    """
    from wh_rl.train import train
    from wh_rl.warehouse.metrics import block_report
    from wh_rl.warehouse.oracle import baseline_selection

    overrides = ["experiment=smoke", "train.progress=false", "train.replications=100000", "train.max_frames=60000",
                 "eval.interval_replications=0", "eval.blocks=3", "seed=0"]
    cfg = compose_config(overrides)
    dqn = train(cfg, tmp_path)["last_eval"]
    scenarios = make_env(cfg, num_envs=2000, seed=99).reset()
    chosen = baseline_selection("random", scenarios["vehicle_position"], scenarios["task_positions"],
                                scenarios["task_distances"], torch.Generator().manual_seed(0))
    random_choice = block_report(chosen, scenarios["task_distances"], torch.ones(2000), 5.0)
    assert 50.0 < random_choice["0"]["mean"] < 65.0
    assert dqn["no_selection"] <= 15.0, dqn
    assert dqn["0"]["mean"] >= random_choice["0"]["mean"] + 10.0, (dqn, random_choice)


FLUSH_CHECK = """
import sys, tempfile, torch
from pathlib import Path
from wh_rl.config import compose_config
from wh_rl.train import train
flush, pool_first = sys.argv[1] == "true", sys.argv[2] == "true"
if pool_first:
    torch.full((1 << 20,), 1.0).mul(2.0)  # a parallel op: torch's worker threads start without the flag
overrides = ["experiment=smoke", "train.progress=false", "train.max_frames=64", "eval.at_end=false",
             "logger.backend=none", f"train.flush_denormal={sys.argv[1]}"]
cfg = compose_config(overrides)
with tempfile.TemporaryDirectory() as run_dir:
    train(cfg, Path(run_dir))
print((torch.full((1 << 22,), 1e-40) * 1.0).count_nonzero().item() / (1 << 22))
"""


@pytest.mark.parametrize(
    "flush, pool_first, survives", [("true", "false", 0.0), ("false", "false", 1.0), ("true", "true", 0.0)]
)
def test_training_flushes_denormals_to_zero_in_every_thread_as_configured(flush, pool_first, survives):
    """``train.flush_denormal``: after ``train()`` a parallel op on two threads reads a float32
    below 1.2e-38 as 0 in every chunk (on), also when torch's threads started before training,
    or keeps it (off, torch's default)."""
    proc = subprocess.run([sys.executable, "-c", FLUSH_CHECK, flush, pool_first], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "OMP_NUM_THREADS": "2"})
    assert proc.returncode == 0, proc.stderr
    assert float(proc.stdout.split()[-1]) == survives


@pytest.mark.parametrize("flags, precision", [(frozenset({"avx2"}), "fp32"), (frozenset({"avx2", "amx_bf16"}), "bf16")])
def test_a_run_keeps_the_precision_auto_became_in_its_checkpoint_and_summary(monkeypatch, tmp_path, flags, precision):
    """``model.precision=auto`` is resolved once, on the machine that trains: the checkpoint (and
    so the exported model) and ``train_summary.json`` name the precision that ran."""
    from wh_rl.learner import models
    from wh_rl.learner.checkpoint import load_checkpoint
    from wh_rl.train import train

    monkeypatch.setattr(models, "cpu_flags", lambda: flags)
    cfg = compose_config(["experiment=smoke", "model.precision=auto", "train.progress=false", "train.max_frames=64",
                          "eval.at_end=false", "logger.backend=none"])
    summary = train(cfg, tmp_path)
    assert summary["precision"] == precision
    assert load_checkpoint(tmp_path / "checkpoint.pt")["config"]["model"]["precision"] == precision
    assert cfg.model.precision == "auto"  # the caller's config is left as it was
