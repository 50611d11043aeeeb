"""The warehouse search environment: a natively batched TorchRL ``EnvBase``.

One sub-environment is one "replication" of the paper: a vehicle on a random
pathway cell searches (virtually) for one of ``task_count`` open tasks; reaching
a task selects it and ends the replication. All state lives in tensors on the
env's device and every step or reset is a handful of batched tensor operations,
with no Python loop over environments.

At about 470 lines this module is over the project's 450: it is one ``EnvBase`` (its specs, reset,
step, the scenario checks and the exact-value helpers that read its state), which share the env's
tensors; the env that training and evaluation use, with TorchRL's transforms around it, is made from
a config by ``wh_rl.warehouse.factory.make_env``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import (
    EnvBase,
)

from wh_rl.config import CodesConfig, RewardsConfig
from wh_rl.warehouse.layout import WALL, Layout, LayoutError, parse_layout
from wh_rl.warehouse.oracle import TABLE_MAX_CELLS, distance_fields, distance_table
from wh_rl.warehouse.scenario import raise_for_first, scenario_cells

ACTIONS = ("up", "down", "left", "right")
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))
"""(row, col) offset of each action: 0 up, 1 down, 2 left, 3 right."""
NO_TASK = -1


class WarehouseEnv(EnvBase):
    """Batched task-search environment on one warehouse layout, or on several.

    Observation ``observation`` ``[B, H, W]``: free, obstacle, visited, task and
    vehicle codes (vehicle over task over visited). Reset outputs carry
    ``vehicle_position`` ``[B, 2]`` and ``task_positions`` ``[B, K, 2]`` (row, col);
    every output carries ``selected_task`` ``[B]`` (``-1`` while none) and
    ``task_distances`` ``[B, K]``: the exact shortest path, in cells, from the
    replication's start to each task (the oracle's answer, for scoring; the
    Q-network reads only ``observation``). ``action_mask`` ``[B, 4]`` marks the
    moves that do not run into an obstacle or off the grid (the vehicle knows its
    map); ``exploration_mask`` ``[B, 4]`` narrows it to moves onto unvisited cells
    where there is one (else it equals ``action_mask``). Policies may read them
    (``policy.mask_obstacles``, ``exploration.random_moves``); the MDP does not.

    Reward, exactly one event per step: reaching a task ``rewards.task`` (the
    replication terminates, that task is selected); moving into an obstacle or off
    the grid ``rewards.obstacle`` (the vehicle stays); moving onto a visited cell
    ``rewards.revisit``; any other step ``rewards.step``. The bare env never
    truncates: ``make_env`` adds the step limit with ``StepCounter``.

    ``reset`` starts a given scenario where its input tensordict holds
    ``vehicle_position`` and ``task_positions`` (checked: vehicle on a pathway
    cell, tasks on distinct candidates, none under the vehicle); otherwise it draws
    the vehicle uniformly over pathway cells and the tasks uniformly over the
    candidates. The automatic partial resets of rollouts and collectors strip
    those keys (TorchRL's ``select_reset_only``), so they always draw afresh.

    ``min_task_count`` (below ``task_count``) draws each replication's number of tasks ``k``
    uniformly from [``min_task_count``, ``task_count``]; ``task_positions`` keeps ``task_count``
    slots, the last ``task_count - k`` repeating the first task.

    With a sequence of layouts, every sub-env has its own map: the maps are padded
    to a common ``frame`` (default: the largest height and width) with wall cells at
    the bottom and right, so positions keep their map coordinates. ``layout_sampling``
    ``"fixed"`` gives sub-env ``i`` map ``i % M`` for good, ``"random"`` draws a map
    at every reset. ``layout_index`` ``[B]`` says which map each sub-env is on; a
    given scenario may set it too. All per-map tables are stacked ``[M, ...]`` and
    indexed by sub-env, with no Python loop over environments.
    """

    batch_locked = True
    _supports_set_state = True

    def __init__(
        self,
        layout: Layout | Sequence[Layout],
        task_count: int,
        *,
        batch_size: int = 1,
        layout_sampling: str = "fixed",
        min_task_count: int | None = None,
        frame: tuple[int, int] | None = None,
        device: str | torch.device = "cpu",
        rewards: RewardsConfig | None = None,
        codes: CodesConfig | None = None,
        seed: int | None = None,
    ):
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size} must be at least 1")
        if min_task_count is not None and not 1 <= min_task_count <= task_count:
            raise ValueError(f"min_task_count={min_task_count} must lie in [1, task_count={task_count}]")
        if layout_sampling not in ("fixed", "random"):
            raise ValueError(f"layout_sampling={layout_sampling!r}: must be 'fixed' or 'random'")
        layouts = (layout,) if isinstance(layout, Layout) else tuple(layout)
        if not layouts:
            raise ValueError("at least one layout is needed")
        for each in layouts:
            each.check_task_count(task_count)
        if len({each.cell_ft for each in layouts}) > 1:
            raise ValueError(f"the layouts' cell_ft differ ({sorted({each.cell_ft for each in layouts})}); "
                             "one env needs one cell size")
        super().__init__(batch_size=torch.Size([batch_size]), device=torch.device(device))
        if frame is None and len(layouts) > 1:
            frame = (max(each.height for each in layouts), max(each.width for each in layouts))
        self.layouts = tuple(pad_layout(each, frame) for each in layouts)
        self.cell_ft = layouts[0].cell_ft
        self.layout_sampling = layout_sampling
        self.sampled_layouts = len(self.layouts)  # random draws come from the first this many (a curriculum's share)
        self.task_count = task_count
        self.min_task_count = task_count if min_task_count is None else min_task_count
        self.rewards = rewards or RewardsConfig()
        self.codes = codes or CodesConfig()
        self._obs_dtype = _smallest_int_dtype(asdict(self.codes).values())
        self._build_static_tensors()
        self._make_specs()
        self._generator = torch.Generator(device=self.device)
        self._generator.seed() if seed is None else self._generator.manual_seed(seed)
        self._allocate_state()

    @property
    def layout(self) -> Layout:
        """The map of a one-layout env."""
        if len(self.layouts) > 1:
            raise ValueError(f"this env has {len(self.layouts)} layouts (see .layouts and layout_index), not one")
        return self.layouts[0]

    # ----------------------------------------------------------------- set-up
    def _build_static_tensors(self) -> None:
        """Per-map tables stacked ``[M, ...]`` (one map: ``M`` = 1)."""
        layouts, dev = self.layouts, self.device
        height, width = layouts[0].height, layouts[0].width
        self._height, self._width = height, width
        base = torch.full((len(layouts), height * width), self.codes.free, dtype=self._obs_dtype)
        base[torch.stack([each.obstacle.flatten() for each in layouts])] = self.codes.obstacle
        self._base_planes = base.to(dev)
        self._pathway_grids = torch.stack([each.pathway for each in layouts]).to(dev)
        self._pathway_flat = self._pathway_grids.flatten(1)
        self._candidate_flat = torch.stack([each.task_candidate.flatten() for each in layouts]).to(dev)
        # One map draws from index lists (the RNG stream every seed has always given).
        self._pathway_cells = layouts[0].pathway.flatten().nonzero().squeeze(1).to(dev)
        self._candidate_cells = layouts[0].task_candidate.flatten().nonzero().squeeze(1).to(dev)
        # Walkability with a one-cell blocked border, so that "off the grid" is a bump.
        walkable = torch.stack([torch.nn.functional.pad(each.pathway, (1, 1, 1, 1), value=False) for each in layouts])
        self._walkable_padded = walkable.flatten(1).to(dev)
        self._moves = torch.tensor(MOVES, dtype=torch.long, device=dev)
        # One small map (the paper's): its all-pairs table, so a reset reads its tasks' rows instead of a BFS.
        small = len(layouts) == 1 and height * width <= TABLE_MAX_CELLS
        self._table = distance_table(layouts[0]).to(dev) if small else None
        self._reward_table = torch.tensor(
            [self.rewards.step, self.rewards.revisit, self.rewards.obstacle, self.rewards.task],
            dtype=torch.float32,
            device=dev,
        )

    def _make_specs(self) -> None:
        batch, height, width, k = self.batch_size[0], self._height, self._width, self.task_count
        dev = self.device
        codes = asdict(self.codes).values()
        self.observation_spec = Composite(
            observation=Bounded(
                low=min(codes), high=max(codes), shape=(batch, height, width), dtype=self._obs_dtype, device=dev
            ),
            vehicle_position=Bounded(
                low=0, high=max(height, width) - 1, shape=(batch, 2), dtype=torch.long, device=dev
            ),
            task_positions=Bounded(
                low=0, high=max(height, width) - 1, shape=(batch, k, 2), dtype=torch.long, device=dev
            ),
            selected_task=Bounded(low=NO_TASK, high=k - 1, shape=(batch,), dtype=torch.long, device=dev),
            task_distances=Bounded(
                low=0, high=height * width, shape=(batch, k), dtype=torch.long, device=dev
            ),
            layout_index=Bounded(low=0, high=len(self.layouts) - 1, shape=(batch,), dtype=torch.long, device=dev),
            action_mask=Binary(n=len(ACTIONS), shape=(batch, len(ACTIONS)), dtype=torch.bool, device=dev),
            exploration_mask=Binary(n=len(ACTIONS), shape=(batch, len(ACTIONS)), dtype=torch.bool, device=dev),
            shape=(batch,),
            device=dev,
        )
        # The scenario keys are also reset inputs (a given start), so TransformedEnv forwards them.
        self.state_spec = Composite(
            vehicle_position=self.observation_spec["vehicle_position"].clone(),
            task_positions=self.observation_spec["task_positions"].clone(),
            layout_index=self.observation_spec["layout_index"].clone(),
            shape=(batch,),
            device=dev,
        )
        self.action_spec = Categorical(len(ACTIONS), shape=(batch,), device=dev)
        self.reward_spec = Unbounded(shape=(batch, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(batch, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(batch, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(batch, 1), dtype=torch.bool, device=dev),
            shape=(batch,),
            device=dev,
        )

    def _allocate_state(self) -> None:
        batch, k, dev = self.batch_size[0], self.task_count, self.device
        cells = self._height * self._width
        self._map = torch.arange(batch, device=dev) % len(self.layouts)  # each sub-env's layout index
        self._vehicle = torch.zeros(batch, dtype=torch.long, device=dev)  # flat cell index
        self._tasks = torch.zeros(batch, k, dtype=torch.long, device=dev)  # flat cell indices
        self._selected = torch.full((batch,), NO_TASK, dtype=torch.long, device=dev)
        self._task_distances = torch.zeros(batch, k, dtype=torch.long, device=dev)
        self._task_fields = torch.zeros(batch, k, cells, dtype=torch.int32, device=dev)  # steps from each task to every cell
        self._visited = torch.zeros(batch, cells, dtype=torch.bool, device=dev)
        self._plane = self._base_planes[self._map].clone()

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._generator.seed()
        else:
            self._generator.manual_seed(int(seed))

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        set_state = kwargs.pop("set_state", False)
        reset_mask = None if tensordict is None else tensordict.get("_reset", None)
        if reset_mask is None:
            env_ids = torch.arange(self.batch_size[0], device=self.device)
        else:
            env_ids = reset_mask.reshape(-1).nonzero().squeeze(1)
        given = tensordict is not None and "vehicle_position" in tensordict.keys() and "task_positions" in tensordict.keys()
        if set_state and not given:
            raise ValueError("reset(set_state=True) needs 'vehicle_position' and 'task_positions' in the input")
        maps = self._reset_maps(tensordict if given else None, env_ids)
        self._map[env_ids] = maps
        if given:
            vehicle, tasks = self._scenario_cells(tensordict, env_ids, maps)
        else:
            vehicle, tasks = self._draw_scenarios(maps)
            if self.min_task_count < self.task_count:
                tasks = self._fewer_tasks(tasks)
        self._vehicle[env_ids] = vehicle
        self._tasks[env_ids] = tasks
        self._selected[env_ids] = NO_TASK
        fields = self._fields_from(maps, tasks)
        self._task_fields[env_ids] = fields
        distances = self._task_distances.clone()
        distances[env_ids] = fields.gather(2, vehicle.view(-1, 1, 1).expand(-1, self.task_count, 1)).squeeze(2).long()
        self._task_distances = distances
        visited = torch.zeros(env_ids.numel(), self._visited.shape[1], dtype=torch.bool, device=self.device)
        visited.scatter_(1, vehicle.unsqueeze(1), True)
        self._visited[env_ids] = visited
        # A fresh plane: the previous one may already sit in a rollout as a "next" observation.
        plane = self._plane.clone()
        plane[env_ids] = self._render(maps, vehicle, tasks, visited)
        self._plane = plane
        done = torch.zeros(self.batch_size[0], 1, dtype=torch.bool, device=self.device)
        return self._output(done=done, terminated=done.clone(), truncated=done.clone())

    def _fields_from(self, maps: torch.Tensor, tasks: torch.Tensor) -> torch.Tensor:
        """``[n, K, H*W]`` exact steps from each of the tasks to every cell (the grid is undirected): rows of
        the all-pairs table of a single small map, else on the CPU one search per map (``distance_fields`` on
        one map), elsewhere one batched BFS wavefront from all the tasks."""
        if self._table is not None:
            return self._table[tasks].int()
        sources, of_map = self._positions(tasks.reshape(-1)), maps.repeat_interleave(self.task_count)
        if self.device.type != "cpu":
            return distance_fields(self._pathway_grids[of_map], sources).view(tasks.shape[0], self.task_count, -1)
        fields = torch.empty((sources.shape[0], *self._pathway_grids.shape[1:]), dtype=torch.int32)
        for index in of_map.unique().tolist():
            rows = of_map == index
            fields[rows] = distance_fields(self._pathway_grids[index], sources[rows])
        return fields.view(tasks.shape[0], self.task_count, -1)

    def _reset_maps(self, given: TensorDictBase | None, env_ids: torch.Tensor) -> torch.Tensor:
        """The layout index of each resetting sub-env: a given scenario's
        ``layout_index`` if it has one, else a random draw (``layout_sampling="random"``)
        or sub-env ``i``'s own map ``i % M``."""
        count = len(self.layouts)
        if given is not None and "layout_index" in given.keys():
            maps = given.get("layout_index").to(self.device).long().reshape(-1)[env_ids]
            raise_for_first((maps < 0) | (maps >= count), env_ids, f"layout_index is not in [0, {count})", maps)
            return maps
        if self.layout_sampling == "random" and count > 1:
            return torch.randint(self.sampled_layouts, (env_ids.numel(),), generator=self._generator, device=self.device)
        return env_ids % count

    def _draw_scenarios(self, maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Vehicle uniform over pathway cells; tasks a uniform random subset of the
        candidates, none under the vehicle (the ``task_count`` smallest of i.i.d.
        uniform scores, with the vehicle's own cell scored out of reach). Several
        maps: the same with scores over all cells, the other maps' cells out of reach."""
        gen, dev, count = self._generator, self.device, maps.numel()
        if len(self.layouts) == 1:
            pick = torch.randint(self._pathway_cells.numel(), (count,), generator=gen, device=dev)
            vehicle = self._pathway_cells[pick]
            scores = torch.rand(count, self._candidate_cells.numel(), generator=gen, device=dev)
            scores.masked_fill_(self._candidate_cells.unsqueeze(0) == vehicle.unsqueeze(1), 2.0)
            order = scores.topk(self.task_count, dim=1, largest=False).indices
            return vehicle, self._candidate_cells[order]
        cells = self._pathway_flat.shape[1]
        vehicle_scores = torch.rand(count, cells, generator=gen, device=dev).masked_fill_(~self._pathway_flat[maps], 2.0)
        vehicle = vehicle_scores.argmin(1)
        scores = torch.rand(count, cells, generator=gen, device=dev).masked_fill_(~self._candidate_flat[maps], 2.0)
        scores.scatter_(1, vehicle.unsqueeze(1), 2.0)
        return vehicle, scores.topk(self.task_count, dim=1, largest=False).indices

    def _fewer_tasks(self, tasks: torch.Tensor) -> torch.Tensor:
        """Each drawn scenario keeps ``k`` of its tasks, ``k`` uniform in [``min_task_count``,
        ``task_count``]; the other slots repeat its first task (same cell, same distance), so the
        batch keeps one shape and a search that reaches that cell selects slot 0."""
        keep = torch.randint(self.min_task_count, self.task_count + 1, (tasks.shape[0], 1), generator=self._generator,
                             device=self.device)
        slots = torch.arange(self.task_count, device=self.device)
        return torch.where(slots < keep, tasks, tasks[:, :1])

    def _scenario_cells(self, tensordict: TensorDictBase, env_ids: torch.Tensor,
                        maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Validate a given scenario (on each sub-env's map) and return it as flat cell indices."""
        vehicle_rc = tensordict.get("vehicle_position").to(self.device).long()[env_ids]
        tasks_rc = tensordict.get("task_positions").to(self.device).long()[env_ids]
        if tasks_rc.shape[-2:] != (self.task_count, 2):
            raise ValueError(
                f"task_positions must be [B, {self.task_count}, 2], got {tuple(tensordict.get('task_positions').shape)}"
            )
        return scenario_cells(self._pathway_flat[maps], self._candidate_flat[maps], self._width, vehicle_rc, tasks_rc,
                              env_ids)

    # ------------------------------------------------------------------- step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(-1).long()
        width = self._width
        row, col = self._vehicle.div(width, rounding_mode="floor"), self._vehicle.remainder(width)
        move = self._moves[action]
        target_row, target_col = row + move[:, 0], col + move[:, 1]
        blocked = ~self._walkable_padded[self._map, (target_row + 1) * (width + 2) + target_col + 1]
        target = torch.where(blocked, self._vehicle, target_row * width + target_col)
        hit = self._tasks == target.unsqueeze(1)
        reached = hit.any(1) & ~blocked
        revisit = self._visited.gather(1, target.unsqueeze(1)).squeeze(1) & ~blocked
        # Event index into the reward table: 0 step, 1 revisit, 2 obstacle, 3 task.
        event = torch.where(reached, 3, torch.where(blocked, 2, revisit.long()))
        reward = self._reward_table[event].unsqueeze(1)
        self._selected = torch.where(reached, hit.long().argmax(1), self._selected)
        self._visited.scatter_(1, target.unsqueeze(1), True)
        plane = self._plane.clone()
        plane.scatter_(1, self._vehicle.unsqueeze(1), self.codes.visited)
        plane.scatter_(1, target.unsqueeze(1), self.codes.vehicle)
        self._plane = plane
        self._vehicle = target
        terminated = reached.unsqueeze(1)
        return self._output(
            reward=reward, done=terminated, terminated=terminated.clone(), truncated=torch.zeros_like(terminated)
        )

    # ---------------------------------------------------------------- helpers
    def _render(self, maps: torch.Tensor, vehicle: torch.Tensor, tasks: torch.Tensor, visited: torch.Tensor) -> torch.Tensor:
        """Observation planes ``[n, H*W]`` for the given state (vehicle over task over visited)."""
        visited_code = torch.tensor(self.codes.visited, dtype=self._obs_dtype, device=self.device)
        plane = torch.where(visited, visited_code, self._base_planes[maps])
        plane.scatter_(1, tasks, self.codes.task)
        plane.scatter_(1, vehicle.unsqueeze(1), self.codes.vehicle)
        return plane

    def _neighbours(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The flat cell of each move from the vehicle's cell and whether it stays on a
        pathway cell (``[B, 4]`` each; a move off the grid is clamped and not free)."""
        width = self._width
        row, col = self._vehicle.div(width, rounding_mode="floor"), self._vehicle.remainder(width)
        target_row, target_col = row.unsqueeze(1) + self._moves[:, 0], col.unsqueeze(1) + self._moves[:, 1]
        free = self._walkable_padded[self._map.unsqueeze(1), (target_row + 1) * (width + 2) + target_col + 1]
        return (target_row * width + target_col).clamp(0, self._visited.shape[1] - 1), free

    def _move_masks(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``action_mask`` (moves that stay on pathway cells) and ``exploration_mask``
        (those onto unvisited cells, where any; else the free moves), ``[B, 4]``."""
        target, free = self._neighbours()
        fresh = free & ~self._visited.gather(1, target)
        return free, torch.where(fresh.any(1, keepdim=True), fresh, free)

    def nearest_task_distances(self) -> torch.Tensor:
        """``[B, 5]`` exact path distance, in cells, from the nearest task after each of the
        four moves (a blocked move stays where it is) and, last, from the vehicle's cell."""
        return self._nearest_after_moves()[0]

    def _nearest_after_moves(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``nearest_task_distances`` and the ``[B, 4]`` free moves it was found from."""
        neighbour, free = self._neighbours()
        cells = torch.cat((torch.where(free, neighbour, self._vehicle.unsqueeze(1)), self._vehicle.unsqueeze(1)), 1)
        nearest = self._task_fields.gather(2, cells.unsqueeze(1).expand(-1, self.task_count, -1))
        return nearest.min(1).values.long(), free

    def optimal_action_values(self, gamma: float) -> torch.Tensor:
        """``[B, 4]`` Q*(s, a) of the current states from the exact distances, with every
        move priced at ``rewards.step`` (the revisit penalty left out): a move onto a task
        is worth ``rewards.task``; onto a cell ``d`` >= 1 steps from the nearest task
        ``rewards.step + gamma * V(d)`` with ``V(d) = rewards.step * (1 + ... + gamma**(d-2))
        + gamma**(d-1) * rewards.task``; a bump ``rewards.obstacle + gamma * V(here)``.
        The regression targets of ``tools/capacity_fit.py`` (the network's ceiling)."""
        nearest, free = self._nearest_after_moves()
        nearest = nearest.double()
        steps_cost = nearest - 1 if gamma == 1 else (1 - gamma ** (nearest - 1)) / (1 - gamma)
        value = self.rewards.step * steps_cost + gamma ** (nearest - 1) * self.rewards.task
        moved = torch.where(nearest[:, :4] == 0, self.rewards.task, self.rewards.step + gamma * value[:, :4])
        return torch.where(free, moved, self.rewards.obstacle + gamma * value[:, 4:]).float()

    def _positions(self, cells: torch.Tensor) -> torch.Tensor:
        """Flat cell indices to (row, col) pairs."""
        return torch.stack((cells.div(self._width, rounding_mode="floor"), cells.remainder(self._width)), dim=-1)

    def _output(self, **entries: torch.Tensor) -> TensorDict:
        batch = self.batch_size[0]
        action_mask, exploration_mask = self._move_masks()
        return TensorDict(
            {
                "observation": self._plane.view(batch, self._height, self._width),
                "action_mask": action_mask,
                "exploration_mask": exploration_mask,
                "vehicle_position": self._positions(self._vehicle),
                "task_positions": self._positions(self._tasks),
                "selected_task": self._selected.clone(),
                "task_distances": self._task_distances,
                "layout_index": self._map.clone(),
                **entries,
            },
            batch_size=self.batch_size,
            device=self.device,
        )


def pad_layout(layout: Layout, frame: tuple[int, int] | None) -> Layout:
    """``layout`` grown to ``frame`` (height, width) with wall cells at the bottom and right."""
    if frame is None:
        return layout
    height, width = frame
    if layout.height > height or layout.width > width:
        raise LayoutError(f"{layout.source}: a {layout.height}x{layout.width} map does not fit the "
                          f"{height}x{width} frame (env.frame, or the network's input size)")
    if (layout.height, layout.width) == (height, width):
        return layout
    rows = [row + WALL * (width - layout.width) for row in layout.rows] + [WALL * width] * (height - layout.height)
    return parse_layout("\n".join(rows), name=layout.name, cell_ft=layout.cell_ft, source=layout.source)


def _smallest_int_dtype(values) -> torch.dtype:
    """int8 when every observation code fits (a quarter of float32's bandwidth), else int16."""
    values = list(values)
    if min(values) >= -128 and max(values) <= 127:
        return torch.int8
    if min(values) >= -(2**15) and max(values) < 2**15:
        return torch.int16
    raise ValueError(f"observation codes {values} do not fit in int16")
