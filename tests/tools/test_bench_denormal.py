"""tools/bench_denormal.py: the census of denormal Adam moments and its errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import torch

from wh_rl.learner.checkpoint import save_checkpoint

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from bench_denormal import census  # noqa: E402


def floats(*bits: int) -> torch.Tensor:
    """float32 values from their bit patterns: a process that flushes denormals would zero them
    if they were written as Python floats."""
    return torch.tensor(bits, dtype=torch.int64).to(torch.int32).view(torch.float32)


def test_census_counts_the_nonzero_values_below_the_smallest_normal_float(tmp_path):
    # 0x116C2 ~ 1e-40 and 0x80001000 (negative) are denormal; 0x00800000 is the smallest normal float, 0x3F800000 is 1.0.
    state = {
        0: {"exp_avg": floats(0x116C2, 0x80001000 - (1 << 32), 0, 0x00800000, 0x3F800000), "exp_avg_sq": floats(0, 1)},
        1: {"exp_avg": floats(*[0x3F800000] * 6).reshape(2, 3), "exp_avg_sq": floats(*[0x00400000] * 6).reshape(2, 3)},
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
