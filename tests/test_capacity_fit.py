"""tools/capacity_fit.py refuses what it cannot fit with one message, before any update."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from wh_rl.paths import config_dir

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import capacity_fit  # noqa: E402


def run(monkeypatch, *args: str) -> None:
    monkeypatch.setattr(sys, "argv", ["capacity_fit.py", *args])
    capacity_fit.main()


@pytest.mark.parametrize("args, message", [
    (["--batch", "0"], "argument --batch: 0: must be at least 1"),
    (["--eval-every", "-1"], "argument --eval-every: -1: must be at least 1"),
    (["--minutes", "0"], "--minutes 0: must be positive"),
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
