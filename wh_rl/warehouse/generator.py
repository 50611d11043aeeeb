"""Seeded warehouse generator: rack blocks, aisles, cross aisles, docks, blocked cells, walls.

``layout=generated`` builds a map from ``layout.generator`` (``GeneratorConfig``):
a size drawn from the height/width ranges, an open staging/dock band ``dock_depth``
rows deep along one side, parallel rack rows (``rack_depth`` cells deep,
``rack_length`` cells long between cross aisles; with ``serpentine`` one rack the
hall's length a row, open at alternate ends, so the way between neighbouring aisles runs
round the end of the rack) separated by aisles, horizontal or vertical, ``diagonal_aisles`` staircase cross aisles cut through the racks (two make
a fishbone), then a share of aisle cells blocked (pillars, parked equipment) and
internal walls with a doorway. The dock band and diagonal aisles are drawn only when
their range is above 0, so the maps of older seeds (the held-out suite's) are unchanged. Every map goes through
``wh_rl.warehouse.layout.parse_layout`` (connected, has task candidates); a draw that fails is
redrawn from the next sub-seed, so a seed always gives the same valid map.
``python -m wh_rl.generate`` writes them as files.
"""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import yaml

from wh_rl.config import GeneratorConfig
from wh_rl.warehouse.layout import PATHWAY, STORAGE, WALL, Layout, LayoutError, parse_layout

MAX_ATTEMPTS = 100


def generate_layout(cfg: GeneratorConfig, *, cell_ft: float = 5.0, name: str | None = None,
                    task_count: int = 1) -> Layout:
    """The map of ``cfg.seed`` (deterministic on every platform: Python's ``random``) that can hold
    ``task_count`` tasks (a draw with too few task candidates is redrawn)."""
    name = name or f"generated-{cfg.seed}"
    last_error = None
    for attempt in range(MAX_ATTEMPTS):
        rng = random.Random(f"{cfg.seed}/{attempt}")
        rows = _draw(cfg, rng)
        try:
            layout = parse_layout("\n".join(rows), name=name, cell_ft=cell_ft,
                                  source=f"generated layout (seed {cfg.seed}, attempt {attempt})")
            layout.check_task_count(task_count)
            return layout
        except LayoutError as err:
            last_error = err
    raise LayoutError(f"layout.generator (seed {cfg.seed}): no valid map in {MAX_ATTEMPTS} draws; "
                      f"the last: {last_error}. Lower blocked_fraction or internal_walls, or widen the aisles")


def generate_layouts(cfg: GeneratorConfig, *, cell_ft: float = 5.0, task_count: int = 1) -> list[Layout]:
    """The ``cfg.count`` maps of seeds ``cfg.seed`` .. ``cfg.seed + cfg.count - 1``, each able to
    hold ``task_count`` tasks."""
    return [generate_layout(replace(cfg, seed=cfg.seed + i, count=1), cell_ft=cell_ft, task_count=task_count)
            for i in range(cfg.count)]


def _pick(rng: random.Random, bounds: list[int]) -> int:
    return rng.randint(bounds[0], bounds[1])


def _draw(cfg: GeneratorConfig, rng: random.Random) -> list[str]:
    """One draw: racks run along the rows; a vertical map is drawn transposed."""
    height, width = _pick(rng, cfg.height), _pick(rng, cfg.width)
    vertical = cfg.orientation == "vertical" or (cfg.orientation == "random" and rng.random() < 0.5)
    if vertical:
        height, width = width, height
    grid = [[WALL] * width] + [[WALL] + [PATHWAY] * (width - 2) + [WALL] for _ in range(height - 2)] + [[WALL] * width]
    depth, aisle, cross = _pick(rng, cfg.rack_depth), _pick(rng, cfg.aisle_width), _pick(rng, cfg.cross_aisle_width)
    dock = _pick(rng, cfg.dock_depth) if cfg.dock_depth[1] else 0  # no draw when off: older maps stay as they were
    row, rack_row = 1 + aisle + dock, 0
    while row + depth <= height - 1 - aisle:  # rack rows with an aisle on both sides
        if cfg.serpentine:  # one rack the hall's length, against the wall at one end, open at the other
            spans = [(1 + cross, width - 2 - cross) if rack_row % 2 == 0 else (1, width - 2 - cross)]
        else:
            spans, col = [], 1 + cross
            while col < width - 1 - cross:
                spans.append((col, min(_pick(rng, cfg.rack_length), width - 1 - cross - col)))
                col += spans[-1][1] + cross
        for col, length in spans:
            for r in range(row, row + depth):
                for c in range(col, col + length):
                    grid[r][c] = STORAGE
        row, rack_row = row + depth + aisle, rack_row + 1
    if cfg.diagonal_aisles[1]:
        for _ in range(_pick(rng, cfg.diagonal_aisles)):
            _diagonal_aisle(grid, rng)
    aisles = [(r, c) for r in range(1, height - 1) for c in range(1, width - 1) if grid[r][c] == PATHWAY]
    for r, c in rng.sample(aisles, int(cfg.blocked_fraction * len(aisles))):
        grid[r][c] = WALL
    for _ in range(_pick(rng, cfg.internal_walls)):
        _internal_wall(grid, rng)
    rows = ["".join(line) for line in grid]
    return ["".join(col) for col in zip(*rows)] if vertical else rows


def _diagonal_aisle(grid: list[list[str]], rng: random.Random) -> None:
    """A 4-connected staircase cross aisle from the top to the bottom of the map, leaning right or
    left by one cell every ``slope`` rows (1 or 2), cut through the racks it meets."""
    height, width = len(grid), len(grid[0])
    col, lean, slope = rng.randint(1, width - 2), rng.choice((-1, 1)), rng.randint(1, 2)
    for r in range(1, height - 1):
        nxt = min(max(col + (lean if r % slope == 0 else 0), 1), width - 2)
        for c in range(min(col, nxt), max(col, nxt) + 1):
            if grid[r][c] == STORAGE:
                grid[r][c] = PATHWAY
        col = nxt


def _internal_wall(grid: list[list[str]], rng: random.Random) -> None:
    """A wall across the map, along a column, with a doorway of 1-3 cells."""
    height, width = len(grid), len(grid[0])
    col = rng.randint(2, width - 3)
    door = rng.randint(1, min(3, height - 2))
    start = rng.randint(1, height - 1 - door)
    for r in range(1, height - 1):
        if not start <= r < start + door:
            grid[r][col] = WALL


def write_layout(layout: Layout, path: str | Path) -> Path:
    """Write ``layout`` as a map file in the format of ``conf/layout/`` (YAML)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump({"name": layout.name, "cell_ft": layout.cell_ft, "path": None}, sort_keys=False)
    text += "map: |\n" + "".join(f"  {row}\n" for row in layout.rows)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(f"# {layout.source}\n" + text)
    partial.replace(path)
    return path
