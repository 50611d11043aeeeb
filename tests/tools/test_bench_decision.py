"""tools/bench_decision.py refuses what it cannot time with one message, before timing anything."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from test_selector import always_down_checkpoint

from wh_rl.learner.checkpoint import save_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import bench_decision  # noqa: E402


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    return save_checkpoint(tmp_path / "checkpoint.pt", always_down_checkpoint())


def run(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["bench_decision.py", *args])
    bench_decision.main()


@pytest.mark.parametrize("args, message", [
    (["--batch", "0"], "argument --batch: 0: must be at least 1"),
    (["--decisions", "-5"], "argument --decisions: -5: must be at least 1"),
    (["--batch", "30"], "--decisions 500 is not a multiple of --batch 30"),
])
def test_counts_it_cannot_time_are_usage_errors(monkeypatch, capsys, checkpoint, args, message):
    with pytest.raises(SystemExit) as stop:
        run(monkeypatch, "--checkpoint", str(checkpoint), *args)
    assert stop.value.code == 2 and capsys.readouterr().err.splitlines()[-1] == f"bench_decision.py: error: {message}"


def test_a_missing_checkpoint_and_too_many_tasks_are_named(monkeypatch, tmp_path, checkpoint):
    with pytest.raises(SystemExit, match=f"^bench_decision: {tmp_path / 'gone'}: checkpoint not found$"):
        run(monkeypatch, "--checkpoint", str(tmp_path / "gone"))
    with pytest.raises(SystemExit, match=r"^bench_decision: .*small\.yaml: task_count=999 needs more than 999 task candidates"):
        run(monkeypatch, "--checkpoint", str(checkpoint), "--task-count", "999")
