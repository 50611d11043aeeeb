"""Shared fixtures: tiny hand-built maps and configs."""

from __future__ import annotations

import pytest

from wh_rl.layout import parse_layout

# A 5x6 map: one rack block, one marked candidate per side.
#   col 012345
#   0   ######
#   1   #..T.#
#   2   #.SS.#
#   3   #T...#
#   4   ######
TINY = "######\n#..T.#\n#.SS.#\n#T...#\n######"


@pytest.fixture
def tiny_layout():
    return parse_layout(TINY, name="tiny")
