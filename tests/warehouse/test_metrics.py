"""Table-1 scoring: ties, no selection, the ft arithmetic, block statistics; baseline rules."""

from __future__ import annotations

import pytest
import torch

from wh_rl.warehouse.metrics import block_report, regret_cells, within_ft
from wh_rl.warehouse.oracle import baseline_selection


def test_within_ft_arithmetic_ties_and_no_selection():
    distances = torch.tensor([[4, 4, 9], [3, 5, 7], [3, 5, 7], [3, 5, 7], [2, 6, 8]])
    selected = torch.tensor([1, 1, 2, -1, 2])  # a tie, +2 cells, +4 cells, none, +6 cells
    assert regret_cells(selected, distances).tolist() == [0, 2, 4, -1, 6]
    assert within_ft(selected, distances, cell_ft=5.0).tolist() == [
        [True, True, True, True],
        [False, False, True, True],
        [False, False, False, False],
        [False, False, False, False],
        [False, False, False, False],
    ]
    # With 2.5 ft cells, +2 cells is 5 ft and +6 cells is 15 ft.
    assert within_ft(selected, distances, cell_ft=2.5)[[1, 4]].tolist() == [
        [False, True, True, True],
        [False, False, False, True],
    ]


def test_block_report_means_and_sample_std_over_blocks():
    # Two blocks of 4: block 0 has 3 exact selections and 1 none; block 1 has 1 exact and 3 far misses.
    distances = torch.tensor([[1, 9]] * 8)
    selected = torch.tensor([0, 0, 0, -1, 0, 1, 1, 1])
    report = block_report(selected, distances, torch.tensor([1, 1, 1, 250, 1, 9, 9, 9]), 5.0, block_size=4)
    assert report["0"] == {"mean": 50.0, "std": pytest.approx(35.3553, abs=1e-4)}  # 75% and 25%
    assert report["15"]["mean"] == 50.0
    assert report["no_selection"] == 12.5
    assert report["mean_steps"] == pytest.approx(281 / 8)
    assert (report["replications"], report["blocks"]) == (8, 2)


def test_block_report_rejects_partial_blocks():
    with pytest.raises(ValueError, match="150 replications do not split into blocks of 100"):
        block_report(torch.zeros(150, dtype=torch.long), torch.ones(150, 2, dtype=torch.long), torch.ones(150), 5.0)


def test_baseline_rules_on_a_known_case():
    vehicle = torch.tensor([[10, 1]])
    tasks = torch.tensor([[[10, 4], [15, 1]]])  # Manhattan 3 vs 5, but a rack lies between
    distances = torch.tensor([[17, 5]])
    assert baseline_selection("shortest_path", vehicle, tasks, distances).tolist() == [1]
    assert baseline_selection("rectilinear", vehicle, tasks, distances).tolist() == [0]
    picks = baseline_selection("random", vehicle.expand(1000, 2), tasks.expand(1000, 2, 2), distances.expand(1000, 2),
                               torch.Generator().manual_seed(0))
    assert 400 < int((picks == 0).sum()) < 600
    with pytest.raises(ValueError, match="unknown baseline rule 'nearest'"):
        baseline_selection("nearest", vehicle, tasks, distances)
