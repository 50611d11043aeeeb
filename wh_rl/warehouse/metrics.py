"""Scoring replications the paper's way (Table 1).

A replication counts "within X ft" when it selected a task and
``(d(selected) - d(closest)) * cell_ft <= X``; one that selected nothing counts at
no X. Percentages are computed per block of replications and reported as the mean
and the (sample, n-1) standard deviation over blocks.
"""

from __future__ import annotations

import torch

FT_THRESHOLDS = (0, 5, 10, 15)
NO_SELECTION = -1


def regret_cells(selected: torch.Tensor, task_distances: torch.Tensor) -> torch.Tensor:
    """``d(selected) - d(closest)`` in cells, ``-1`` where nothing was selected."""
    closest = task_distances.min(-1).values
    chosen = task_distances.gather(-1, selected.clamp(min=0).unsqueeze(-1)).squeeze(-1)
    return torch.where(selected >= 0, chosen - closest, torch.full_like(chosen, -1))


def within_ft(selected: torch.Tensor, task_distances: torch.Tensor, cell_ft: float, thresholds=FT_THRESHOLDS) -> torch.Tensor:
    """``[N, len(thresholds)]`` bool: the replication's selection is within X ft of the closest."""
    regret_ft = regret_cells(selected, task_distances).to(torch.float64) * cell_ft
    limits = torch.tensor(thresholds, dtype=torch.float64, device=selected.device)
    return (selected >= 0).unsqueeze(-1) & (regret_ft.unsqueeze(-1) <= limits + 1e-9)


def block_report(
    selected: torch.Tensor,
    task_distances: torch.Tensor,
    steps: torch.Tensor,
    cell_ft: float,
    block_size: int = 100,
) -> dict:
    """Table-1 figures for N replications in N / block_size blocks (N must divide evenly).

    Returns ``{"<ft>": {"mean": %, "std": %}, ..., "no_selection": %, "mean_steps": n,
    "replications": N, "blocks": n_blocks}``. ``std`` is 0.0 for a single block.
    """
    count = selected.shape[0]
    if count == 0 or count % block_size:
        raise ValueError(f"{count} replications do not split into blocks of {block_size}")
    blocks = count // block_size
    within = within_ft(selected, task_distances, cell_ft).double().view(blocks, block_size, -1).mean(1) * 100
    report: dict = {}
    for j, ft in enumerate(FT_THRESHOLDS):
        column = within[:, j]
        report[str(ft)] = {
            "mean": round(float(column.mean()), 4),
            "std": round(float(column.std()) if blocks > 1 else 0.0, 4),
        }
    report["no_selection"] = round(float((selected < 0).double().mean() * 100), 4)
    report["mean_steps"] = round(float(steps.double().mean()), 4)
    report["replications"] = count
    report["blocks"] = blocks
    return report
