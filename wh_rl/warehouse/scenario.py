"""A given scenario (a vehicle's start and its tasks) checked against its map, as the env and the planner's walk
both take it: the vehicle on a pathway cell, the tasks on distinct task candidates, none under the vehicle."""

from __future__ import annotations

import torch


def scenario_cells(pathway: torch.Tensor, candidate: torch.Tensor, width: int, vehicle_rc: torch.Tensor,
                   tasks_rc: torch.Tensor, env_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Check given scenarios, each on its map's flat ``pathway`` and ``candidate`` masks ``[n, H*W]`` (the vehicle
    on a pathway cell, the tasks on distinct candidates, none under the vehicle; a ``ValueError`` names the
    first bad one by ``env_ids``), and return their flat cells: ``[n]`` and ``[n, K]``."""
    height = pathway.shape[1] // width
    size = torch.tensor([height, width], device=vehicle_rc.device)

    def flat(rc: torch.Tensor) -> torch.Tensor:
        return rc[..., 0].clamp(0, height - 1) * width + rc[..., 1].clamp(0, width - 1)

    vehicle, tasks = flat(vehicle_rc), flat(tasks_rc)
    vehicle_ok = ((vehicle_rc >= 0) & (vehicle_rc < size)).all(-1) & pathway.gather(1, vehicle.unsqueeze(1))[:, 0]
    raise_for_first(~vehicle_ok, env_ids, "vehicle_position is not a pathway cell of the layout", vehicle_rc)
    tasks_ok = ((tasks_rc >= 0) & (tasks_rc < size)).all(-1) & candidate.gather(1, tasks)
    raise_for_first(~tasks_ok.all(1), env_ids, "a task is not on a task candidate cell", tasks_rc)
    sorted_tasks = tasks.sort(dim=1).values
    repeated = (sorted_tasks[:, 1:] == sorted_tasks[:, :-1]).any(1)
    raise_for_first(repeated, env_ids, "two tasks share a cell", tasks_rc)
    under = (tasks == vehicle.unsqueeze(1)).any(1)
    raise_for_first(under, env_ids, "a task lies under the vehicle", tasks_rc)
    return vehicle, tasks


def raise_for_first(bad: torch.Tensor, env_ids: torch.Tensor, what: str, positions: torch.Tensor) -> None:
    """A ``ValueError`` naming the first sub-env of ``env_ids`` where ``bad`` holds, ``what`` is wrong and where."""
    if bad.any():
        i = int(bad.nonzero()[0, 0])
        raise ValueError(f"invalid scenario for env {int(env_ids[i])}: {what} ({positions[i].tolist()})")
