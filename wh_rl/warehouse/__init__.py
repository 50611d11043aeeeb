"""The warehouse: maps (``layout``), the seeded generator, exact shortest paths (``oracle``), the batched search
environment (``env``), the held-out suite, and how replications are played and scored (``rollouts``, ``metrics``)."""

from wh_rl.warehouse.env import ACTIONS, MOVES, WarehouseEnv
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.generator import generate_layout, generate_layouts, write_layout
from wh_rl.warehouse.layout import Layout, LayoutError, parse_layout
from wh_rl.warehouse.maps import layout_from_config, load_layout
from wh_rl.warehouse.metrics import FT_THRESHOLDS, block_report, within_ft
from wh_rl.warehouse.oracle import shortest_distances
from wh_rl.warehouse.rollouts import play_blocks, play_replications, play_steps
from wh_rl.warehouse.scenario import scenario_cells
from wh_rl.warehouse.suite import suite_layouts

__all__ = ["ACTIONS", "MOVES", "WarehouseEnv", "make_env", "generate_layout", "generate_layouts", "write_layout",
           "Layout", "LayoutError", "layout_from_config", "load_layout", "parse_layout", "FT_THRESHOLDS",
           "block_report", "within_ft", "shortest_distances", "play_blocks", "play_replications", "play_steps",
           "scenario_cells", "suite_layouts"]
