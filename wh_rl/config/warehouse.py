"""Schemas of the warehouse: the map (``layout``), its generator, and the search environment (``env``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from wh_rl.config.checks import require, require_choice, require_range

MAX_SIDE = 256
"""Largest height or width of a map, in cells (``wh_rl.warehouse.layout``): a 63x161 warehouse, the size of the
public multi-agent path-finding benchmarks' warehouse maps, fits with room to spare."""


HELDOUT_SEEDS = range(1_000_000, 1_000_008)
"""Generator seeds of the held-out suite (``wh_rl.warehouse.suite``); training refuses them."""


LARGE_SEEDS = range(1_000_008, 1_000_011)
"""Generator seeds of the maps larger than any in training (``suite=large``: 48x48, 64x64 and the
63x161 ``conf/layout/warehouse.yaml``); training refuses them too."""


LONG_SEEDS = range(1_000_011, 1_000_016)
"""Generator seeds of the generated long-rack sites (``suite=long``: racks the hall's length at 64, 128 and
256 cells a side, serpentines at 64 and 128); training refuses them too."""


RESERVED_SEEDS = range(HELDOUT_SEEDS.start, LONG_SEEDS.stop)


SUITES = ("heldout", "large", "long")
"""``suite=`` of ``wh_rl.evaluate`` (``wh_rl.warehouse.suite``)."""


@dataclass
class GeneratorConfig:
    """``wh_rl.generate``: seeded warehouses. Ranges are inclusive ``[min, max]`` in cells;
    ``serpentine``: each rack row the hall's length, open at alternate ends (``rack_length`` unused).
    ``count`` > 1 gives that many maps (seeds ``seed`` .. ``seed + count - 1``), one per
    sub-env or drawn at every reset (``env.layout_sampling``), padded to ``height[1]`` x
    ``width[1]``."""

    seed: int = 0
    height: list[int] = field(default_factory=lambda: [16, 32])
    width: list[int] = field(default_factory=lambda: [16, 32])
    orientation: str = "random"
    rack_depth: list[int] = field(default_factory=lambda: [1, 2])
    rack_length: list[int] = field(default_factory=lambda: [3, 10])
    aisle_width: list[int] = field(default_factory=lambda: [1, 2])
    cross_aisle_width: list[int] = field(default_factory=lambda: [1, 2])
    blocked_fraction: float = 0.03
    internal_walls: list[int] = field(default_factory=lambda: [0, 1])
    dock_depth: list[int] = field(default_factory=lambda: [0, 0])
    diagonal_aisles: list[int] = field(default_factory=lambda: [0, 0])
    serpentine: bool = False
    count: int = 1

    def __post_init__(self) -> None:
        require_range("layout.generator.height", self.height, 7, MAX_SIDE)
        require_range("layout.generator.width", self.width, 7, MAX_SIDE)
        require_choice("layout.generator.orientation", self.orientation, ("horizontal", "vertical", "random"))
        for key in ("rack_depth", "aisle_width", "cross_aisle_width"):
            require_range(f"layout.generator.{key}", getattr(self, key), 1, 16)
        require_range("layout.generator.rack_length", self.rack_length, 1, MAX_SIDE)
        require_range("layout.generator.internal_walls", self.internal_walls, 0, 8)
        require_range("layout.generator.dock_depth", self.dock_depth, 0, 16)
        require_range("layout.generator.diagonal_aisles", self.diagonal_aisles, 0, 4)
        require(isinstance(self.serpentine, bool), "layout.generator.serpentine", self.serpentine, "must be true or false")
        require(self.count >= 1, "layout.generator.count", self.count, "must be at least 1")
        require(0.0 <= self.blocked_fraction <= 0.3, "layout.generator.blocked_fraction", self.blocked_fraction,
                 "must lie in [0, 0.3]")


@dataclass
class LayoutConfig:
    """A layout option of ``conf/layout/``, a user's own map file (``path``), or a
    generated warehouse (``generator``, as in ``layout=generated``)."""

    name: str = "paper"
    cell_ft: float = 5.0
    map: Optional[str] = None
    path: Optional[str] = None
    generator: Optional[GeneratorConfig] = None


@dataclass
class RewardsConfig:
    """One reward event per step (DESIGN.md)."""

    task: float = 1.0
    obstacle: float = -1.0
    revisit: float = -0.05
    step: float = -0.01


@dataclass
class CodesConfig:
    """Observation codes of one grid plane (vehicle over task over visited)."""

    free: int = 0
    obstacle: int = -1
    visited: int = -5
    task: int = 100
    vehicle: int = 33


@dataclass
class EnvConfig:
    """``layout_sampling`` (several maps): ``fixed`` (sub-env i keeps map i % M) or
    ``random`` (a map drawn at every reset). ``frame`` ``[height, width]`` pads every map
    with walls to that size (default: a generated set's largest allowed size, else the
    map's own): the paper's CNN then takes any map that fits the frame. ``min_task_count``
    (null: always ``task_count``) draws each replication's number of tasks uniformly from
    [``min_task_count``, ``task_count``] (``wh_rl.warehouse.env.WarehouseEnv``). ``curriculum_frames`` > 0
    (a generated set drawn at random) orders the maps by pathway cells and draws from the smallest tenth at
    first, all of them after that many action steps (``wh_rl.warehouse.env.curriculum_share``)."""

    num_envs: int = 40
    max_steps: int = 250
    frame_stack: int = 4
    layout_sampling: str = "fixed"
    min_task_count: Optional[int] = None
    curriculum_frames: int = 0
    frame: Optional[list[int]] = None
    rewards: RewardsConfig = field(default_factory=RewardsConfig)
    codes: CodesConfig = field(default_factory=CodesConfig)

    def __post_init__(self) -> None:
        require(self.num_envs >= 1, "env.num_envs", self.num_envs, "must be at least 1")
        require(self.max_steps >= 1, "env.max_steps", self.max_steps, "must be at least 1")
        require(self.frame_stack >= 1, "env.frame_stack", self.frame_stack, "must be at least 1")
        require_choice("env.layout_sampling", self.layout_sampling, ("fixed", "random"))
        require(self.curriculum_frames >= 0, "env.curriculum_frames", self.curriculum_frames, "must be >= 0 (0: off)")
        require(not self.curriculum_frames or self.layout_sampling == "random", "env.curriculum_frames",
                 self.curriculum_frames, "a curriculum draws maps at every reset (env.layout_sampling=random)")
        require(self.frame is None or len(self.frame) == 2 and min(self.frame) >= 1, "env.frame", self.frame,
                 "must be [height, width] with both at least 1")
