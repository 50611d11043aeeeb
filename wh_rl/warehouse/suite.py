"""The maps on which generalisation is measured (``suite=heldout``, ``suite=large``).

Fixed so that every result on them is comparable, and never trained on (``wh_rl.config`` refuses
their generator seeds):

- ``heldout``: eight generated warehouses of ``HELDOUT_SEEDS`` with the generator's default
  parameters (16-32 cells a side, either rack orientation, internal walls), and the hand-made
  maps of ``conf/layout/`` other than the paper's and the large warehouse (``small``, 10x10, and
  ``crossdock``, 20x34). The paper layout is held out too and scored on its own, zero-shot
  (``ZERO_SHOT``), to compare with the policy trained on it.
- ``large``: maps larger than any in training (``experiment=generalize`` trains on 10-40 cells a
  side): generated 48x48 and 64x64 warehouses of ``LARGE_SEEDS`` with docks and diagonal cross
  aisles, and ``conf/layout/warehouse.yaml``, 63x161, the size of the warehouse maps of the public
  multi-agent path-finding benchmarks (generated from the last of those seeds by ``LARGE_WAREHOUSE``).
- ``long``: sites whose racks run the length of the hall: the hand-made ``LONG_RACKS`` (a 40x130 serpentine
  whose rack rows open at alternate ends, and a 12x130 hall split by one 124-cell rack), then generated
  ones of ``LONG_SEEDS`` (``LONG_SITES``: racks the hall's length with cross aisles only at its ends, 64,
  128 and 256 cells a side; serpentines 64 and 128 a side); the way round is up to thousands of cells
  longer than a path through the racks (give ``max_steps=5000`` for searches that long).
"""

from __future__ import annotations

from wh_rl.config import HELDOUT_SEEDS, LARGE_SEEDS, LONG_SEEDS, SUITES, GeneratorConfig
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.maps import load_layout

HANDMADE = ("small", "crossdock")
"""The ``conf/layout/`` maps in the held-out suite."""

LONG_RACKS = ("serpentine", "longrack")
"""The ``conf/layout/`` maps of the long-rack suite."""

ZERO_SHOT = "paper"
"""The layout scored apart from the suite: the paper's, never trained on across layouts."""

LARGE_SITE_KEYS = dict(rack_length=[5, 20], aisle_width=[1, 3], cross_aisle_width=[1, 3], dock_depth=[2, 4],
                       diagonal_aisles=[0, 2])
"""Generator parameters of the large suite's generated maps (the training set's, larger)."""

LARGE_WAREHOUSE = GeneratorConfig(seed=LARGE_SEEDS[2], height=[63, 63], width=[161, 161], orientation="horizontal",
                                  rack_depth=[2, 2], rack_length=[10, 10], aisle_width=[2, 2], cross_aisle_width=[2, 2],
                                  blocked_fraction=0.0, internal_walls=[0, 0], dock_depth=[4, 4])
"""The generator draw of ``conf/layout/warehouse.yaml``: 2-deep racks of 10 cells between 2-cell
aisles and cross aisles, a 4-row dock (``python -m wh_rl.generate`` writes such files)."""


LONG_SITES = (("long", 64), ("long", 128), ("long", 256), ("serpentine", 64), ("serpentine", 128))
"""The generated maps of the long-rack suite, in order (kind, side): ``long`` racks run between the cross
aisles at the hall's two ends, ``serpentine`` racks are open at alternate ends only."""


def _long_site(seed: int, kind: str, side: int) -> Layout:
    """A generated long-rack site: 2-deep racks between 2-cell aisles, 3-cell cross aisles at the ends, no
    pillars or internal walls (either would cut a serpentine's one way through)."""
    cfg = GeneratorConfig(seed=seed, height=[side, side], width=[side, side], orientation="horizontal",
                          rack_depth=[2, 2], rack_length=[side, side], aisle_width=[2, 2], cross_aisle_width=[3, 3],
                          blocked_fraction=0.0, internal_walls=[0, 0], serpentine=kind == "serpentine")
    return generate_layout(cfg, name=f"{kind}-{side}x{side}")


def long_layouts() -> list[Layout]:
    """The long-rack suite's maps: the hand-made ones, then ``LONG_SITES``."""
    generated = [_long_site(seed, kind, side) for seed, (kind, side) in zip(LONG_SEEDS, LONG_SITES)]
    return [load_layout(each) for each in LONG_RACKS] + generated


def heldout_layouts() -> list[Layout]:
    """The held-out suite's maps, in a fixed order: generated seeds first, then the hand-made maps."""
    generated = [generate_layout(GeneratorConfig(seed=seed)) for seed in HELDOUT_SEEDS]
    return generated + [load_layout(name) for name in HANDMADE]


def large_layouts() -> list[Layout]:
    """The large suite's maps: 48x48, 64x64, then the 63x161 warehouse."""
    generated = [generate_layout(GeneratorConfig(seed=seed, height=[side, side], width=[side, side], **LARGE_SITE_KEYS),
                                 name=f"generated-{side}x{side}")
                 for seed, side in zip(LARGE_SEEDS, (48, 64))]
    return generated + [load_layout("warehouse")]


def suite_layouts(name: str) -> list[Layout]:
    """The maps of suite ``name`` (one of ``wh_rl.config.SUITES``)."""
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; the suites are: {', '.join(SUITES)}")
    if name == "long":
        return long_layouts()
    return heldout_layouts() if name == "heldout" else large_layouts()
