"""A 63x161 warehouse (``layout=warehouse``): the oracle, the env and the trace stay exact there."""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import torch

from wh_rl.config import compose_config
from wh_rl.decision.selector import TaskSelector
from wh_rl.traces.reader import check_trace, read_trace
from wh_rl.traces.record import record_replications
from wh_rl.warehouse.env import MOVES
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.oracle import UNREACHABLE, shortest_distances

WAREHOUSE = load_layout("warehouse")


def brute_force(layout, source) -> dict[tuple[int, int], int]:
    """Python BFS over the pathway cells from ``source``: {cell: steps}."""
    pathway = layout.pathway.tolist()
    seen = {tuple(source): 0}
    queue = deque([tuple(source)])
    while queue:
        r, c = queue.popleft()
        for dr, dc in MOVES:
            nr, nc = r + dr, c + dc
            if 0 <= nr < layout.height and 0 <= nc < layout.width and pathway[nr][nc] and (nr, nc) not in seen:
                seen[(nr, nc)] = seen[(r, c)] + 1
                queue.append((nr, nc))
    return seen


def test_the_warehouse_is_63_by_161_with_its_pathways_connected():
    assert (WAREHOUSE.height, WAREHOUSE.width) == (63, 161)
    assert WAREHOUSE.num_pathway_cells == 6319 and WAREHOUSE.num_task_candidates == 4056


def test_the_oracle_matches_a_brute_force_bfs_on_the_warehouse():
    generator = torch.Generator().manual_seed(0)
    cells = WAREHOUSE.pathway.nonzero()
    sources = cells[torch.randint(len(cells), (6,), generator=generator)]
    targets = torch.cat([cells[torch.randint(len(cells), (6, 40), generator=generator)],
                         torch.tensor([[[0, 0]]]).expand(6, 1, 2)], 1)  # and a wall cell: unreachable
    found = shortest_distances(WAREHOUSE, sources, targets)
    for i, source in enumerate(sources.tolist()):
        exact = brute_force(WAREHOUSE, source)
        assert found[i].tolist() == [exact.get(tuple(t), UNREACHABLE) for t in targets[i].tolist()]
    assert int(found.max()) > 150  # paths far longer than any map of the training set holds


def test_the_env_scores_and_steps_exactly_on_the_warehouse():
    cfg = compose_config(["task_count=4", "layout=warehouse"])
    env = make_env(cfg, num_envs=5, seed=3)
    td = env.reset()
    base = env.base_env
    for i in range(5):  # from the replication's start to each task
        exact = brute_force(WAREHOUSE, td["vehicle_position"][i].tolist())
        assert td["task_distances"][i].tolist() == [exact[tuple(t)] for t in td["task_positions"][i].tolist()]
    for step in range(6):
        nearest = base.nearest_task_distances()
        for i in range(5):
            here = td["vehicle_position"][i].tolist()
            tasks = [tuple(t) for t in td["task_positions"][i].tolist()]
            fields = [brute_force(WAREHOUSE, t) for t in tasks]
            assert nearest[i, 4] == min(f[tuple(here)] for f in fields)
        td = env.step(td.set("action", torch.randint(4, (5,), generator=torch.Generator().manual_seed(step))))["next"]
        assert td["observation"].shape == (5, 4, 63, 161)


def test_the_exact_planner_selects_and_traces_on_the_warehouse(tmp_path, exact_planner_model):
    selector = TaskSelector.from_checkpoint(exact_planner_model, layout=WAREHOUSE)
    candidates = WAREHOUSE.task_candidate.nonzero()
    vehicle = torch.tensor([[5, 3], [60, 150]])
    tasks = torch.stack([candidates[[0, -1, len(candidates) // 2]], candidates[[7, -300, 2000]]])
    choice = selector(vehicle, tasks)
    assert torch.equal(choice["selected_task"], choice["task_distances"].argmin(1))
    assert torch.equal(choice["steps"], choice["task_distances"].min(1).values)
    cfg = replace(selector.cfg, task_count=3)
    env = make_env(cfg, num_envs=2, seed=0, layout=WAREHOUSE)
    path = tmp_path / "warehouse.mcap"
    played = record_replications(env, selector.actor, path, replications=2, config=cfg, epsilon=0.0)
    assert torch.equal(played["selected_task"] >= 0, torch.ones(2, dtype=torch.bool))
    trace = read_trace(path)
    assert check_trace(trace) == []


def test_the_planner_trains_on_the_warehouse(tmp_path):
    from wh_rl.config import compose_config as compose
    from wh_rl.train import train

    cfg = compose(["experiment=generalize", "layout=warehouse", "layout.generator=null", "env.frame=null",
                   "env.num_envs=8", "collector.frames_per_batch=8", "loss.target_update_frames=800",
                   "optim.batch_size=8", "buffer.warmup_frames=80", "train.max_frames=96", "train.progress=false",
                   "eval.at_end=false",
                   "eval.interval_replications=0", "logger.backend=none"])
    summary = train(cfg, tmp_path)
    assert summary["progress"]["frames"] == 96 and summary["progress"]["updates"] == 6  # 2 a batch from 80 steps on
    assert (tmp_path / "checkpoint.pt").is_file()


def test_the_large_suite_is_fixed_and_the_warehouse_file_is_its_generator_draw():
    from wh_rl.warehouse.generator import generate_layout
    from wh_rl.warehouse.suite import LARGE_WAREHOUSE, large_layouts, suite_layouts

    layouts = large_layouts()
    assert [(each.name, each.height, each.width) for each in layouts] == [
        ("generated-48x48", 48, 48), ("generated-64x64", 64, 64), ("warehouse", 63, 161)]
    assert generate_layout(LARGE_WAREHOUSE).rows == WAREHOUSE.rows
    assert [each.name for each in suite_layouts("large")] == [each.name for each in layouts]
