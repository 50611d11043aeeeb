"""wh_rl.warehouse.maps: where a map comes from, a shipped option by name, a file (plain text or YAML, a map or a
generator's parameters), or a layout config node (path, then generator, then inline map, then name)."""

from __future__ import annotations

import pytest

from wh_rl.config import GeneratorConfig, LayoutConfig
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import LayoutError
from wh_rl.warehouse.maps import FILE_OPTION, available_layouts, layout_from_config, load_layout


def test_shipped_layouts():
    assert {"paper", "small", "crossdock"} <= set(available_layouts())
    small = load_layout("small")
    assert (small.height, small.width) == (10, 10)
    cross = load_layout("crossdock")
    assert cross.height != cross.width and cross.height * cross.width > 26 * 26
    assert cross.num_task_candidates == int(cross.task_candidate.sum())


def test_yaml_and_text_files(tmp_path):
    text = tmp_path / "mine.txt"
    text.write_text("#####\n#.S.#\n#...#\n#####\n")
    layout = load_layout(text)
    assert (layout.name, layout.height, layout.width, layout.cell_ft) == ("mine", 4, 5, 5.0)
    yml = tmp_path / "other.yaml"
    yml.write_text("name: other\ncell_ft: 4\nmap: |\n  #####\n  #.S.#\n  #...#\n  #####\n")
    layout = load_layout(str(yml))
    assert (layout.name, layout.cell_ft) == ("other", 4.0)


def test_missing_file(tmp_path):
    with pytest.raises(LayoutError, match=r"nope\.txt: layout file not found"):
        load_layout(tmp_path / "nope.txt")


def test_unknown_name():
    with pytest.raises(LayoutError, match="unknown layout 'nowhere': choose one of .*paper"):
        load_layout("nowhere")


def test_a_config_node_takes_the_path_then_the_generator_then_the_map_then_the_name(tmp_path):
    (tmp_path / "mine.txt").write_text("#####\n#.S.#\n#...#\n#####\n")
    generator = GeneratorConfig(seed=4, count=1, height=[12, 12], width=[12, 12])
    assert layout_from_config(LayoutConfig(name="paper", path=str(tmp_path / "mine.txt"), generator=generator)).name == "mine"
    generated = layout_from_config(LayoutConfig(name="generated", generator=generator))
    assert generated.rows == generate_layout(generator).rows
    inline = layout_from_config(LayoutConfig(name="inline", map="#####\n#.S.#\n#...#\n#####"))
    assert (inline.name, inline.height, inline.width) == ("inline", 4, 5)
    assert layout_from_config(LayoutConfig(name="small")).rows == load_layout("small").rows
    with pytest.raises(LayoutError, match=f"^layout={FILE_OPTION}: give the map file as layout.path=<file>$"):
        layout_from_config(LayoutConfig(name=FILE_OPTION))


def test_a_yaml_file_of_generator_parameters(tmp_path):
    (tmp_path / "gen.yaml").write_text("generator:\n  seed: 4\n  count: 1\n  height: [12, 12]\n  width: [12, 12]\n")
    expected = generate_layout(GeneratorConfig(seed=4, count=1, height=[12, 12], width=[12, 12]))
    assert load_layout(tmp_path / "gen.yaml").rows == expected.rows
    (tmp_path / "bad.yaml").write_text("generator:\n  seed: 4\n  sides: 3\n")
    with pytest.raises(LayoutError, match=r"bad\.yaml: bad generator parameters"):
        load_layout(tmp_path / "bad.yaml")
