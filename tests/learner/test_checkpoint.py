"""python -m wh_rl.train's checkpoints (wh_rl.learner.checkpoint): resume after a kill, the saved replay buffer,
the policy read from a checkpoint, interrupts that save and finish the trace, the wall-time budget and a NaN loss."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from test_train import QUICK, read_csv, run_train
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from wh_rl.config import compose_config
from wh_rl.learner.checkpoint import CheckpointError, load_buffer, load_checkpoint, policy_state, save_buffer
from wh_rl.learner.loss import make_loss
from wh_rl.learner.models import make_actor
from wh_rl.learner.policy import load_actor
from wh_rl.traces.reader import check_trace, read_trace
from wh_rl.warehouse.factory import make_env


@pytest.fixture
def start_training(tmp_path):
    """Start a long smoke run in the background; it is killed after the test whatever happens."""
    started: list[subprocess.Popen] = []

    def start(*extra: str) -> subprocess.Popen:
        proc = subprocess.Popen(
            [sys.executable, "-m", "wh_rl.train", *QUICK, "train.replications=100000",
             "checkpoint.interval_replications=20", "eval.interval_replications=0", f"hydra.run.dir={tmp_path}", *extra],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()



def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.2)


def test_resume_after_kill_continues_from_saved_counters(tmp_path, start_training):
    proc = start_training()
    _wait_for(tmp_path / "checkpoint.pt", proc)
    time.sleep(1.0)
    proc.kill()
    proc.wait()
    saved = load_checkpoint(tmp_path)  # readable: written atomically
    assert not saved["finished"] and saved["progress"]["replications"] >= 20
    budget = saved["progress"]["replications"] + 30
    out = run_train(f"resume={tmp_path}", f"train.replications={budget}", "train.progress=false",
                    f"hydra.run.dir={tmp_path / 'resumed'}")
    assert f"resuming {tmp_path / 'checkpoint.pt'} at {saved['progress']['replications']} replications" in out.stderr
    final = load_checkpoint(tmp_path)
    assert final["finished"] and final["progress"]["replications"] >= budget
    assert final["progress"]["frames"] > saved["progress"]["frames"]
    assert final["progress"]["updates"] > saved["progress"]["updates"]


def test_a_resumed_run_keeps_to_its_own_directory(tmp_path):
    run_dir = tmp_path / "run"
    run_train(*QUICK, "train.max_frames=640", "eval.at_end=false", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    (run_dir / "train.log").write_text("the first part's log\n")
    files = sorted(p.relative_to(run_dir) for p in run_dir.rglob("*"))
    run_train(f"resume={run_dir}", "train.max_frames=960", "train.progress=false", cwd=tmp_path)  # Hydra's default dir
    assert sorted(tmp_path.iterdir()) == [run_dir]  # no outputs/<date>/<time>/ beside it
    assert load_checkpoint(run_dir)["progress"]["frames"] == 960
    assert sorted(p.relative_to(run_dir) for p in run_dir.rglob("*")) == files  # the same files, grown
    assert (run_dir / "train.log").read_text().startswith("the first part's log\n")
    # a folder of the user's that holds anything else stays
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep\n")
    run_train(f"resume={run_dir}", "train.max_frames=1280", "train.progress=false", f"hydra.run.dir={mine}", cwd=tmp_path)
    assert sorted(p.name for p in mine.iterdir()) == [".hydra", "notes.txt", "train.log"]


def test_resume_refills_the_replay_buffer_before_updating(tmp_path):
    # smoke: 32 action steps a batch, 2 updates a batch from the 500-step warm-up (the 16th batch) on
    run_train(*QUICK, "train.replications=100000", "train.max_frames=1600", "eval.at_end=false",
              f"hydra.run.dir={tmp_path}")
    assert load_checkpoint(tmp_path)["progress"]["updates"] == 2 * (50 - 15)
    resumed = run_train(f"resume={tmp_path}", "train.max_frames=1920", "train.progress=false",
                        f"hydra.run.dir={tmp_path / 'resumed'}")
    assert "the replay buffer is not restored (checkpoint.buffer=false): 500 new transitions before the next update" in resumed.stderr
    assert load_checkpoint(tmp_path)["progress"]["updates"] == 70  # 10 batches, 320 transitions: still refilling
    scalars = tmp_path / "logs" / "scalars" / "train"
    assert len(read_csv(scalars / "loss.csv")) == len(read_csv(scalars / "lr.csv")) == 35  # one row a batch that updated
    # a buffer smaller than the warm-up refills to its size: 400 transitions, full at the 13th batch
    again = run_train(f"resume={tmp_path}", "train.max_frames=2560", "buffer.size=400", "train.progress=false",
                      f"hydra.run.dir={tmp_path / 'resumed_again'}")
    assert "the replay buffer is not restored (checkpoint.buffer=false): 400 new transitions before the next update" in again.stderr
    assert load_checkpoint(tmp_path)["progress"]["updates"] == 70 + 2 * (20 - 12)
    losses = [loss for _, loss in read_csv(scalars / "loss.csv")]
    assert len(losses) == 35 + 8 and all(loss == loss for loss in losses)  # no NaN row from a refill


def _saved_buffer(folder: Path) -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(20_000), batch_size=64)
    buffer.loads(folder)
    return buffer


def test_resume_restores_the_saved_replay_buffer_and_goes_on_from_it(tmp_path):
    # smoke as above, with checkpoint.buffer=true: the final checkpoint dumps the 1,600 transitions beside it
    run_train(*QUICK, "train.replications=100000", "train.max_frames=1600", "eval.at_end=false",
              "checkpoint.buffer=true", f"hydra.run.dir={tmp_path}")
    saved = _saved_buffer(tmp_path / "replay_buffer")
    assert len(saved) == 1600 and saved.writer._cursor == 1600
    snapshot = saved.storage[:1600].clone()
    resumed = run_train(f"resume={tmp_path}", "train.max_frames=1920", "train.progress=false",
                        f"hydra.run.dir={tmp_path / 'resumed'}")
    assert "wh_rl.train: restored the replay buffer (1,600 transitions)" in resumed.stderr
    assert load_checkpoint(tmp_path)["progress"]["updates"] == 70 + 2 * 10  # no refill: every batch updates
    after = _saved_buffer(tmp_path / "replay_buffer")
    assert len(after) == 1920
    assert (after.storage[:1600] == snapshot).all()  # the same data, with the resumed batches after it
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("replay_buffer")) == ["replay_buffer"]


def test_a_buffer_from_another_moment_than_its_checkpoint_is_refused(tmp_path):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=2)
    buffer.extend(TensorDict({"x": torch.arange(4.0)}, [4]))
    save_buffer(buffer, tmp_path, frames=4)
    fresh = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=2)
    assert load_buffer(fresh, tmp_path, frames=8) == (f"{tmp_path / 'replay_buffer'}: holds the buffer at 4 action "
                                                      "steps, the checkpoint is at 8")
    assert len(fresh) == 0
    assert load_buffer(fresh, tmp_path / "none", frames=4) == f"{tmp_path / 'none' / 'replay_buffer'}: no saved replay buffer"
    assert load_buffer(fresh, tmp_path, frames=4) is None and fresh.storage[:4]["x"].tolist() == [0.0, 1.0, 2.0, 3.0]
    # killed between save_buffer's two renames: the previous dump is the checkpoint's
    (tmp_path / "replay_buffer").rename(tmp_path / "replay_buffer.previous")
    again = TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=2)
    assert load_buffer(again, tmp_path, frames=4) is None and len(again) == 4
    (tmp_path / "replay_buffer.previous" / "wh_rl_frames.json").write_text("{")
    assert load_buffer(again, tmp_path, frames=4).startswith(
        f"{tmp_path / 'replay_buffer.previous' / 'wh_rl_frames.json'}: unreadable (JSONDecodeError: ")


def test_the_policy_is_read_from_a_checkpoint_without_the_loss():
    cfg = compose_config(["experiment=smoke", "device=cpu"])
    env = make_env(cfg, num_envs=2)
    trained = make_actor(cfg, env)
    loss_module, _ = make_loss(cfg, trained)
    with torch.no_grad():
        for param in trained.parameters():
            param.normal_()
    state = policy_state({"loss_module": loss_module.state_dict()})
    assert state.keys() == trained.state_dict().keys()
    assert all(torch.equal(state[key], value) for key, value in trained.state_dict().items())


def test_a_network_that_does_not_fit_the_map_is_one_checkpoint_error():
    cfg = compose_config(["experiment=smoke", "device=cpu"])
    actor = make_actor(cfg, make_env(cfg, num_envs=1))
    paper = compose_config(["experiment=table1", "device=cpu"])
    with pytest.raises(CheckpointError) as err:
        load_actor({"actor": actor.state_dict()}, paper, make_env(paper, num_envs=1))
    message = str(err.value)
    assert message.startswith("the checkpoint's network does not fit layout 'paper' (26x26): size mismatch for ")
    assert "\n" not in message


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_ctrl_c_save_a_checkpoint_and_finish_the_trace(tmp_path, start_training, signum):
    proc = start_training("trace.every=3")
    _wait_for(tmp_path / "checkpoint.pt", proc)
    first = load_checkpoint(tmp_path)["progress"]
    time.sleep(2.0)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert f"interrupted; saved {tmp_path / 'checkpoint.pt'}" in stderr
    saved = load_checkpoint(tmp_path)
    assert not saved["finished"] and saved["progress"]["frames"] > first["frames"]
    trace = read_trace(tmp_path / "traces" / "train.mcap")  # finished, not left as .partial
    assert trace.status == "interrupted" and check_trace(trace) == []
    assert len(trace.replications) == -(-saved["progress"]["replications"] // 3)


def test_training_trace_records_every_kth_replication_and_resume_adds_a_file(tmp_path):
    run_train(*QUICK, "train.replications=40", "eval.at_end=false", "trace.every=4", f"hydra.run.dir={tmp_path}")
    first = load_checkpoint(tmp_path)["progress"]["replications"]
    trace = read_trace(tmp_path / "traces" / "train.mcap")
    assert trace.status == "complete" and trace.config["trace"]["every"] == 4 and check_trace(trace) == []
    assert len(trace.replications) == -(-first // 4)
    eps = [m["epsilon"] for m in _step_messages(trace.path)]
    assert eps == sorted(eps, reverse=True) and 0.9 < eps[-1] <= eps[0] <= 1.0  # annealing from 1 over 40,000 steps
    run_train(f"resume={tmp_path}", f"train.replications={first + 20}", "train.progress=false",
              f"hydra.run.dir={tmp_path / 'resumed'}")
    total = load_checkpoint(tmp_path)["progress"]["replications"]
    resumed = read_trace(tmp_path / "traces" / f"train_from_{first}.mcap")
    assert len(resumed.replications) == -(-total // 4) - -(-first // 4)  # the count goes on
    assert read_trace(tmp_path / "traces" / "train.mcap").replications == trace.replications  # left alone


def _step_messages(path: Path) -> list[dict]:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return [json.loads(message.data) for _, channel, message in make_reader(stream).iter_messages()
                if channel.topic == "/wh_rl/step"]


def test_wall_time_budget_stops_the_run(tmp_path):
    run_train(*QUICK, "train.replications=10000000", "train.max_minutes=0.15", "eval.interval_replications=0",
              f"hydra.run.dir={tmp_path}")
    saved = load_checkpoint(tmp_path)
    assert saved["finished"] and 9.0 <= saved["progress"]["wall_seconds"] < 60.0
    assert saved["progress"]["replications"] < 10000000


def test_nan_loss_stops_with_a_message(tmp_path):
    out = run_train(*QUICK, "env.rewards.task=inf", f"hydra.run.dir={tmp_path}", check=False)
    assert out.returncode == 1
    assert "wh_rl.train: the loss became" in out.stderr and "at frame" in out.stderr
    assert "stopped. The last good checkpoint is" in out.stderr
    assert "Traceback" not in out.stderr
