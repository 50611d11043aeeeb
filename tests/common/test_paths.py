"""wh_rl.common.paths: the Hydra configuration is found from a checkout (and the packaging test covers a wheel)."""

from __future__ import annotations

from pathlib import Path

from wh_rl.common.paths import config_dir

ROOT = Path(__file__).resolve().parents[2]


def test_a_checkout_reads_the_top_level_conf():
    assert config_dir() == ROOT / "conf"
    assert {"config.yaml", "evaluate.yaml", "simulate.yaml", "train_dispatch.yaml"} <= {p.name for p in config_dir().iterdir()}
