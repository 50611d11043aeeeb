"""The map format (wh_rl.warehouse.layout): parsing, the task candidates, and one test per validation error."""

from __future__ import annotations

import pytest
import torch

from wh_rl.warehouse.layout import MAX_SIDE, LayoutError, parse_layout
from wh_rl.warehouse.maps import load_layout


def test_paper_layout_counts():
    layout = load_layout("paper")
    assert (layout.name, layout.height, layout.width, layout.cell_ft) == ("paper", 26, 26, 5.0)
    assert layout.num_pathway_cells == 360
    assert layout.num_task_candidates == 240
    assert int(layout.storage.sum()) == 216
    assert bool(layout.obstacle[0].all() and layout.obstacle[:, 0].all())
    assert layout.obstacle.dtype == torch.bool and layout.obstacle.shape == (26, 26)


def test_paper14_is_a_cut_of_the_paper_layout_the_paper_network_takes_unpadded():
    """Rows 0-9 and 22-25 of the paper's map (its top cross aisle, the racks' first six rows, its
    bottom cross aisle), first 13 columns, closed by a wall column."""
    from wh_rl.config import ModelConfig
    from wh_rl.learner.models import min_input_side

    cut, paper = load_layout("paper14"), load_layout("paper")
    rows = [*range(10), *range(22, 26)]
    assert (cut.height, cut.width, cut.num_pathway_cells, cut.num_task_candidates) == (14, 14, 108, 48)
    assert torch.equal(cut.obstacle[:, :13], paper.obstacle[rows, :13]) and bool(cut.obstacle[:, 13].all())
    assert torch.equal(cut.task_candidate[:, :12], paper.task_candidate[rows, :12])
    model = ModelConfig()
    assert min_input_side(model.kernels, model.strides) == 14


def test_candidates_default_to_pathway_next_to_storage():
    layout = parse_layout("#####\n#...#\n#.S.#\n#...#\n#####", name="ring")
    expected = torch.zeros(5, 5, dtype=torch.bool)
    expected[1, 2] = expected[2, 1] = expected[2, 3] = expected[3, 2] = True
    assert torch.equal(layout.task_candidate, expected)
    assert layout.num_pathway_cells == 8


def test_marked_candidates_replace_the_default(tiny_layout):
    expected = torch.zeros(5, 6, dtype=torch.bool)
    expected[1, 3] = expected[3, 1] = True
    assert torch.equal(tiny_layout.task_candidate, expected)
    assert tiny_layout.pathway[1, 3] and tiny_layout.pathway[3, 1]


def _error(tmp_path, content: str, suffix=".txt") -> str:
    path = tmp_path / f"bad{suffix}"
    path.write_text(content)
    with pytest.raises(LayoutError) as info:
        load_layout(path)
    message = str(info.value)
    assert str(path) in message
    return message


def test_ragged_rows(tmp_path):
    assert "row 2 has 4 cells but row 0 has 5" in _error(tmp_path, "#####\n#.S.#\n#..#\n#####")


def test_unknown_character(tmp_path):
    assert "unknown character 'x' at row 1, column 2" in _error(tmp_path, "#####\n#.x.#\n#.S.#\n#####")


def test_no_pathway(tmp_path):
    assert "no pathway cell" in _error(tmp_path, "###\n#S#\n###")


def test_no_task_candidate(tmp_path):
    assert "no task candidate" in _error(tmp_path, "#####\n#...#\n#####")


def test_disconnected(tmp_path):
    message = _error(tmp_path, "#######\n#.S#..#\n#..#.S#\n#######")
    assert "row 1, column 4 cannot reach the pathway cell at row 1, column 1" in message
    assert "3 cells are cut off" in message


def test_empty_file(tmp_path):
    assert "empty" in _error(tmp_path, "  \n\n")


def test_too_large(tmp_path):
    side = MAX_SIDE + 1
    rows = ["#" * side] + ["#" + "S" + "." * (side - 3) + "#"] * (side - 2) + ["#" * side]
    assert f"{side}x{side} cells; at most {MAX_SIDE}x{MAX_SIDE}" in _error(tmp_path, "\n".join(rows))


def test_yaml_without_map(tmp_path):
    assert "needs a 'map' string" in _error(tmp_path, "name: x\n", suffix=".yaml")


def test_bad_cell_ft(tmp_path):
    assert "cell_ft=0.0 must be positive" in _error(tmp_path, "name: x\ncell_ft: 0\nmap: '#.S#'\n", ".yaml")


def test_too_few_candidates_for_task_count(tiny_layout):
    tiny_layout.check_task_count(1)
    with pytest.raises(LayoutError, match="task_count=2 needs more than 2 task candidates, but layout 'tiny' has 2"):
        tiny_layout.check_task_count(2)
    with pytest.raises(LayoutError, match="task_count=0 must be at least 1"):
        tiny_layout.check_task_count(0)
