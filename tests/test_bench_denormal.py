"""tools/bench_denormal.py: the census of denormal Adam moments and its errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import torch

from wh_rl.checkpoint import save_checkpoint

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from bench_denormal import census  # noqa: E402


def test_census_counts_the_nonzero_values_below_the_smallest_normal_float(tmp_path):
    tiny = torch.finfo(torch.float32).tiny  # 1.18e-38
    state = {
        0: {"exp_avg": torch.tensor([1e-40, -1e-39, 0.0, tiny, 1.0]), "exp_avg_sq": torch.tensor([0.0, 1e-45])},
        1: {"exp_avg": torch.ones(2, 3), "exp_avg_sq": torch.full((2, 3), tiny / 2)},
    }
    path = save_checkpoint(tmp_path / "checkpoint.pt", {"optimizer": {"state": state}})
    assert census(tmp_path) == [(0, "exp_avg", (5,), 2), (0, "exp_avg_sq", (2,), 1),
                                (1, "exp_avg", (2, 3), 0), (1, "exp_avg_sq", (2, 3), 6)]
    assert census(path) == census(tmp_path)


def test_a_missing_checkpoint_is_one_line_naming_it(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "bench_denormal.py"), "--checkpoint", str(tmp_path / "nope")],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"bench_denormal: {tmp_path / 'nope'}: checkpoint not found"
