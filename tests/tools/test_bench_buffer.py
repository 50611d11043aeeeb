"""tools/bench_buffer.py: the replay-buffer dump's size on the small layout, against the frame stacks it holds."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

from bench_buffer import dump_bytes  # noqa: E402


def test_a_transition_takes_at_least_its_two_int8_frame_stacks():
    dumped, size = dump_bytes(["experiment=smoke"], 320)
    assert size == 20_000  # experiment=smoke's buffer.size, reported for the scaling
    stacks = 2 * 4 * 10 * 10  # observation and next observation: 4 frames of the 10x10 map, int8
    assert stacks * 320 < dumped < 4 * stacks * 320
