"""tools/bench_simulate.py refuses a model it cannot load with one message, before timing anything."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import bench_simulate  # noqa: E402


def test_a_missing_model_is_one_message(monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "argv", ["bench_simulate.py", "--model", str(tmp_path / "gone.pt")])
    with pytest.raises(SystemExit) as stop:
        bench_simulate.main()
    assert str(stop.value.code) == f"bench_simulate: shift.model={tmp_path / 'gone.pt'}: {tmp_path / 'gone.pt'}: checkpoint not found"
