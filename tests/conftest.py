"""Shared fixtures: tiny hand-built maps and configs."""

from __future__ import annotations

import os

import pytest
import torch

from wh_rl.layout import parse_layout

# A 5x6 map: one rack block, one marked candidate per side.
#   col 012345
#   0   ######
#   1   #..T.#
#   2   #.SS.#
#   3   #T...#
#   4   ######
TINY = "######\n#..T.#\n#.SS.#\n#T...#\n######"

if os.environ.get("PYTEST_XDIST_WORKER"):
    # pytest-xdist runs one worker per core (pyproject.toml): one torch thread each, in this process
    # and in the training and evaluation subprocesses the tests start.
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)


@pytest.fixture
def tiny_layout():
    return parse_layout(TINY, name="tiny")
