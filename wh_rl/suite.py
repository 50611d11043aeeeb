"""The held-out maps on which generalisation is measured (``suite=heldout``).

Fixed so that every result on it is comparable: eight generated warehouses of
``HELDOUT_SEEDS`` with the generator's default parameters (16-32 cells a side, either
rack orientation, internal walls), which training refuses to use (``wh_rl.config``),
and the hand-made maps of ``conf/layout/`` other than the paper's (``small``, 10x10,
and ``crossdock``, 20x34). The paper layout is held out too and scored on its own,
zero-shot (``ZERO_SHOT``), to compare with the policy trained on it.
"""

from __future__ import annotations

from wh_rl.config import HELDOUT_SEEDS, GeneratorConfig
from wh_rl.generate import generate_layout
from wh_rl.layout import Layout, load_layout

HANDMADE = ("small", "crossdock")
"""The ``conf/layout/`` maps in the suite."""

ZERO_SHOT = "paper"
"""The layout scored apart from the suite: the paper's, never trained on across layouts."""


def heldout_layouts() -> list[Layout]:
    """The suite's maps, in a fixed order: generated seeds first, then the hand-made maps."""
    generated = [generate_layout(GeneratorConfig(seed=seed)) for seed in HELDOUT_SEEDS]
    return generated + [load_layout(name) for name in HANDMADE]
