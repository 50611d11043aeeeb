"""wh_rl.generate and wh_rl.warehouse.generator: seeded warehouse maps, valid for any seed, written as map files."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from wh_rl.config import Config, ConfigError, GeneratorConfig, LayoutConfig
from wh_rl.generate import main
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.generator import generate_layout, write_layout
from wh_rl.warehouse.layout import parse_layout
from wh_rl.warehouse.maps import load_layout


def test_same_seed_same_map_other_seed_other_map():
    first, again = generate_layout(GeneratorConfig(seed=3)), generate_layout(GeneratorConfig(seed=3))
    assert first.rows == again.rows and first.name == "generated-3"
    assert generate_layout(GeneratorConfig(seed=4)).rows != first.rows


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**9), orientation=st.sampled_from(["horizontal", "vertical", "random"]),
       depth=st.sampled_from([[1, 1], [2, 2], [1, 3]]), blocked=st.floats(0.0, 0.1))
def test_every_map_is_valid_and_within_its_ranges(seed, orientation, depth, blocked):
    cfg = GeneratorConfig(seed=seed, orientation=orientation, rack_depth=depth, blocked_fraction=blocked,
                          height=[10, 32], width=[10, 40])
    layout = generate_layout(cfg)
    reparsed = parse_layout(layout.ascii_map, name="again")  # the same validation as a file map
    assert torch.equal(reparsed.pathway, layout.pathway) and layout.num_task_candidates > 4
    sides = sorted((layout.height, layout.width))
    if orientation == "horizontal":
        assert 10 <= layout.height <= 32 and 10 <= layout.width <= 40
    assert 10 <= sides[0] and sides[1] <= 40
    assert all(row[0] == row[-1] == "#" for row in layout.rows) and set(layout.rows[0]) == {"#"}


def test_orientation_sets_the_rack_direction():
    # racks run along the rows (horizontal) or the columns (vertical): count rack runs per line
    def runs(rows):
        return sum(row.count(".S") for row in rows)

    cfg = dict(seed=1, rack_length=[8, 8], blocked_fraction=0.0, internal_walls=[0, 0], height=[20, 20], width=[20, 20])
    horizontal = generate_layout(GeneratorConfig(orientation="horizontal", **cfg)).rows
    vertical = generate_layout(GeneratorConfig(orientation="vertical", **cfg)).rows
    assert vertical == tuple("".join(col) for col in zip(*horizontal))  # the same draw, transposed
    assert runs(horizontal) < runs(vertical)


def test_a_serpentine_opens_its_rack_rows_at_alternate_ends():
    cfg = GeneratorConfig(seed=5, height=[11, 11], width=[12, 12], orientation="horizontal", rack_depth=[1, 1],
                          aisle_width=[1, 1], cross_aisle_width=[1, 1], blocked_fraction=0.0, internal_walls=[0, 0],
                          serpentine=True)
    open_left, open_right = "#." + "S" * 9 + "#", "#" + "S" * 9 + ".#"
    aisle = "#" + "." * 10 + "#"
    assert generate_layout(cfg).rows == ("#" * 12, aisle, open_left, aisle, open_right, aisle, open_left, aisle,
                                         open_right, aisle, "#" * 12)
    assert generate_layout(GeneratorConfig(**{**vars(cfg), "serpentine": False})).rows[2].count(".S") >= 1


def test_written_map_file_loads_back(tmp_path):
    layout = generate_layout(GeneratorConfig(seed=11))
    path = write_layout(layout, tmp_path / "maps" / "g11.yaml")
    loaded = load_layout(path)
    assert loaded.rows == layout.rows and loaded.name == "generated-11" and loaded.cell_ft == 5.0
    assert not list(tmp_path.glob("maps/*.partial"))


def test_cli_writes_one_file_per_seed(tmp_path, capsys):
    assert main(["--seed", "5", "--count", "3", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["generated-5.yaml", "generated-6.yaml", "generated-7.yaml"]
    assert "Layout(name='generated-6'" in capsys.readouterr().out


@pytest.mark.parametrize("count, message", [("0", "argument --count: 0: must be at least 1"),
                                            ("-2", "argument --count: -2: must be at least 1"),
                                            ("two", "argument --count: 'two' is not a whole number")])
def test_cli_refuses_a_count_below_one_and_writes_nothing(tmp_path, capsys, count, message):
    with pytest.raises(SystemExit) as stop:
        main(["--count", count, "--out", str(tmp_path / "maps")])
    assert stop.value.code == 2 and capsys.readouterr().err.splitlines()[-1] == f"python -m wh_rl.generate: error: {message}"
    assert not (tmp_path / "maps").exists()


def test_layout_generated_config_builds_the_env():
    cfg = Config(task_count=4, layout=LayoutConfig(name="generated", generator=GeneratorConfig(seed=9)))
    env = make_env(cfg, num_envs=2)
    assert env.base_env.layout.rows == generate_layout(GeneratorConfig(seed=9)).rows
    assert env.reset()["observation"].shape[-2:] == (env.base_env.layout.height, env.base_env.layout.width)


@pytest.mark.parametrize("override, message", [
    (dict(height=[40, 20]), "layout.generator.height=[40, 20]: must be [min, max] with 7 <= min <= max <= 256"),
    (dict(width=[5, 10]), "layout.generator.width=[5, 10]: must be [min, max]"),
    (dict(orientation="diagonal"), "layout.generator.orientation='diagonal': must be horizontal, vertical or random"),
    (dict(blocked_fraction=0.9), "layout.generator.blocked_fraction=0.9: must lie in [0, 0.3]"),
    (dict(serpentine="yes"), "layout.generator.serpentine='yes': must be true or false"),
])
def test_bad_parameters_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        GeneratorConfig(**override)


def test_train_and_errors_from_the_command_line(tmp_path, run_main):
    import subprocess
    import sys

    from wh_rl.learner.checkpoint import load_checkpoint
    from wh_rl.train import main as train_main

    common = ["experiment=smoke", "layout=generated", "train.progress=false"]
    subprocess.run([sys.executable, "-m", "wh_rl.train", *common, "layout.generator.seed=2", "layout.generator.height=[12,14]",
                    "layout.generator.width=[12,14]", "train.replications=10", "eval.at_end=false",
                    f"hydra.run.dir={tmp_path / 'ok'}"], check=True, capture_output=True)
    assert load_checkpoint(tmp_path / "ok")["config"]["layout"]["generator"]["seed"] == 2
    bad = run_main(train_main, "wh_rl.train", *common, "layout.generator.orientation=diag", f"hydra.run.dir={tmp_path / 'bad'}")
    assert bad.returncode == 1 and "layout.generator.orientation='diag'" in bad.stderr and "Traceback" not in bad.stderr
