"""Decision latency: the trained DQN's greedy search against exact shortest paths.

The paper argues its search is cheaper than A*-type path planning. Each method
answers the same question for the same scenarios (which task is closest?):

- ``dqn walk``: ``wh_rl.decision.selector.TaskSelector`` for a ``planner`` (``wh_rl.learner.walk``: one
  propagation, a greedy walk on the move map; ``distances=False``, no shortest path worked out);
- ``dqn env steps``: the same ``TaskSelector`` with ``fused=False`` (greedy Q-network steps in the
  virtual warehouse until a task is reached; a batch runs until its longest search ends), as every
  other network decides;
- ``bfs (ours)``: ``wh_rl.warehouse.oracle.shortest_distances`` (exact distances to every task; on one
  map on the CPU scipy's breadth-first search from each vehicle, the whole field, elsewhere a batched
  wavefront of tensor ops);
- ``a* per task``: a textbook A* (Manhattan heuristic, ``heapq``) from the vehicle to
  each task in turn, one scenario at a time: what a dispatcher with a path planner runs;
- ``scipy csgraph bfs``: ``scipy.sparse.csgraph.shortest_path`` (unweighted, so a breadth-first search in
  C) from the vehicle over the pathway graph (built once per layout), then the tasks' entries;
- ``networkx bfs``: ``networkx.single_source_shortest_path_length`` from the vehicle over the same
  graph, then the tasks' entries (networkx is pure Python);
- ``table lookup``: a precomputed all-pairs table (``wh_rl.warehouse.oracle.distance_table``;
  its one-off build time is printed separately; not built above ``TABLE_MAX_CELLS`` cells,
  where it would hold hundreds of MB).

With ``--variants`` the network's rows are timed again under ``torch.inference_mode()`` (instead of the
selector's ``no_grad``) and with the network's modules through ``torch.compile`` (``dynamic=True``: the walk's
head sees a different row count each call; the warm-up call compiles). "batched" answers ``--batch`` decisions
per call, "unbatched" one per call. Times are per
decision, CPU, ``torch.get_num_threads()`` threads.

    python tools/bench_decision.py --checkpoint models/paper-4tasks.pt
    python tools/bench_decision.py --checkpoint models/general.pt --layout warehouse --task-count 4
    python tools/bench_decision.py --checkpoint outputs/.../checkpoint.pt --batch 1000 --decisions 2000
"""

from __future__ import annotations

import argparse
import heapq
import platform
import sys
import time
from dataclasses import replace

import networkx
import numpy as np
import torch

from wh_rl.common.cli import at_least_one
from wh_rl.common.errors import UserError
from wh_rl.decision.selector import TaskSelector
from wh_rl.learner.planner import ValuePropagationQ
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import parse_layout
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.oracle import TABLE_MAX_CELLS, distance_table, pathway_graph, shortest_distances


def astar(pathway: list[list[bool]], start: tuple[int, int], goal: tuple[int, int]) -> int:
    """Path length from ``start`` to ``goal`` over pathway cells (A*, Manhattan heuristic)."""
    height, width = len(pathway), len(pathway[0])
    frontier = [(abs(start[0] - goal[0]) + abs(start[1] - goal[1]), 0, start)]
    best = {start: 0}
    while frontier:
        _, cost, (row, col) = heapq.heappop(frontier)
        if (row, col) == goal:
            return cost
        if cost > best[(row, col)]:
            continue
        for r, c in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
            if 0 <= r < height and 0 <= c < width and pathway[r][c] and cost + 1 < best.get((r, c), 1 << 30):
                best[(r, c)] = cost + 1
                heapq.heappush(frontier, (cost + 1 + abs(r - goal[0]) + abs(c - goal[1]), cost + 1, (r, c)))
    return -1


def csgraph_nearest(graph, width: int, vehicles: torch.Tensor, tasks: torch.Tensor) -> np.ndarray:
    """Each decision's nearest task (the lowest index among ties) by scipy's breadth-first distances."""
    from scipy.sparse.csgraph import shortest_path

    sources = (vehicles[..., 0] * width + vehicles[..., 1]).reshape(-1).numpy()
    targets = (tasks[..., 0] * width + tasks[..., 1]).reshape(len(sources), -1).numpy()
    distances = shortest_path(graph, method="D", directed=False, unweighted=True, indices=sources)
    return np.take_along_axis(distances, targets, axis=1).argmin(1)


def _compile_networks(actor) -> None:
    """Put the Q-network of ``actor`` through ``torch.compile``: a planner's encoder and head (the walk calls
    them, not the network's forward), any other network whole."""
    planner = next((m for m in actor.modules() if isinstance(m, ValuePropagationQ)), None)
    if planner is not None:
        planner.encoder = torch.compile(planner.encoder, dynamic=True)
        planner.head = torch.compile(planner.head, dynamic=True)
        return
    holder = actor.module[0]
    holder.module = torch.compile(holder.module, dynamic=True)


def per_decision(fn, calls: int, decisions_per_call: int) -> float:
    """Milliseconds per decision, best of two passes (after one warm-up call)."""
    fn(0)
    best = float("inf")
    for _ in range(2):
        start = time.perf_counter()
        for i in range(calls):
            fn(i)
        best = min(best, time.perf_counter() - start)
    return 1e3 * best / (calls * decisions_per_call)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True, help="a trained run directory or checkpoint file")
    parser.add_argument("--task-count", type=at_least_one, default=None, help="tasks per decision (default: the checkpoint's)")
    parser.add_argument("--batch", type=at_least_one, default=100, help="decisions per batched call")
    parser.add_argument("--decisions", type=at_least_one, default=500, help="scenarios timed per method (a multiple of --batch)")
    parser.add_argument("--unbatched", type=at_least_one, default=100, help="scenarios timed one at a time")
    parser.add_argument("--layout", default=None, help="a map name or file to decide on (default: the checkpoint's own)")
    parser.add_argument("--variants", action="store_true",
                        help="also time the network under torch.inference_mode() and through torch.compile")
    args = parser.parse_args()
    if args.decisions % args.batch:
        parser.error(f"--decisions {args.decisions} is not a multiple of --batch {args.batch}")
    try:
        other = None if args.layout is None else load_layout(args.layout)
        selector = TaskSelector.from_checkpoint(args.checkpoint, layout=other)
        stepping = TaskSelector.from_checkpoint(args.checkpoint, layout=other, fused=False)
        task_count = args.task_count or selector.cfg.task_count
        layout = selector.env(1, task_count).base_env.layout
    except UserError as err:
        sys.exit(f"bench_decision: {err}")
    scenarios = make_env(replace(selector.cfg, task_count=task_count), num_envs=args.decisions, seed=12345,
                         layout=other).reset()
    vehicles, tasks = scenarios["vehicle_position"], scenarios["task_positions"]
    batches = [(vehicles[i:i + args.batch], tasks[i:i + args.batch]) for i in range(0, args.decisions, args.batch)]
    pathway = layout.pathway.tolist()
    fresh = parse_layout("\n".join(layout.rows), name=layout.name)  # not in distance_table's cache
    build = time.perf_counter()
    table = distance_table(fresh) if layout.height * layout.width <= TABLE_MAX_CELLS else None
    build_ms = 1e3 * (time.perf_counter() - build)

    graph = pathway_graph(layout.pathway)
    nx_graph = networkx.from_scipy_sparse_array(graph)

    def flat(positions: torch.Tensor) -> torch.Tensor:
        return positions[..., 0] * layout.width + positions[..., 1]

    def networkx_nearest(i: int) -> int:
        lengths = networkx.single_source_shortest_path_length(nx_graph, int(flat(vehicles[i])))
        return min(range(task_count), key=lambda k: lengths.get(int(flat(tasks[i, k])), 1 << 30))

    def network_rows(name: str, decide, inference_too: bool = False) -> list:
        """The row of a network's decisions ``decide(vehicles, tasks)``, and with ``inference_too`` the same row
        under ``torch.inference_mode()``."""
        def batched(i):
            return decide(*batches[i])

        def unbatched(i):
            return decide(vehicles[i], tasks[i])

        def inference(fn):
            def run(i):
                with torch.inference_mode():
                    return fn(i)
            return run

        rows = [(name, batched, unbatched)]
        return rows + [(f"{name}, inference_mode", inference(batched), inference(unbatched))] if inference_too else rows

    if args.variants:
        compiled_walk = TaskSelector.from_checkpoint(args.checkpoint, layout=other)
        compiled_steps = TaskSelector.from_checkpoint(args.checkpoint, layout=other, fused=False)
        for compiled in (compiled_walk, compiled_steps):
            compiled(vehicles[:1], tasks[:1])  # builds its actor
            _compile_networks(compiled.actor)

    choice = stepping(vehicles, tasks)
    found = int((choice["selected_task"] >= 0).sum())
    walks = selector.walking_network(selector.env(args.batch, task_count)) is not None
    rows = []
    networks = (network_rows("dqn walk", lambda v, t: selector(v, t, distances=False), args.variants)
                + network_rows("dqn env steps", stepping, args.variants))
    if args.variants:
        networks += (network_rows("dqn walk, torch.compile", lambda v, t: compiled_walk(v, t, distances=False))
                     + network_rows("dqn env steps, torch.compile", compiled_steps))
    for name, batched, unbatched in [
        *networks,
        ("bfs (ours)",
         lambda i: shortest_distances(layout, *batches[i]).argmin(1),
         lambda i: shortest_distances(layout, vehicles[i:i + 1], tasks[i:i + 1]).argmin(1)),
        ("scipy csgraph bfs",
         lambda i: csgraph_nearest(graph, layout.width, *batches[i]),
         lambda i: csgraph_nearest(graph, layout.width, vehicles[i:i + 1], tasks[i:i + 1])),
        ("networkx bfs",
         None,
         networkx_nearest),
        ("a* per task",
         None,
         lambda i: min(range(task_count), key=lambda k: astar(pathway, tuple(vehicles[i].tolist()),
                                                               tuple(tasks[i, k].tolist())))),
        ("table lookup",
         lambda i: table[flat(batches[i][0]).unsqueeze(1), flat(batches[i][1])].argmin(1),
         lambda i: table[flat(vehicles[i]), flat(tasks[i])].argmin()),
    ]:
        if (name == "table lookup" and table is None) or (name.startswith("dqn walk") and not walks):
            continue
        ms_batched = per_decision(batched, len(batches), args.batch) if batched else None
        ms_single = per_decision(unbatched, args.unbatched, 1)
        rows.append((name, ms_batched, ms_single))

    dqn_batched, dqn_single = rows[0][1], rows[0][2]
    print(f"layout {layout.name} {layout.height}x{layout.width}, {task_count} tasks, batch {args.batch}, "
          f"{args.decisions} scenarios ({args.unbatched} unbatched), torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    print(f"dqn search (env steps): mean {float(choice['steps'].float().mean()):.1f} steps, a task reached in "
          f"{found}/{args.decisions}; " + (f"table build (once per layout): {build_ms:.0f} ms" if table is not None
                                           else f"no table (over {TABLE_MAX_CELLS:,} cells)"))
    print(f"| method | ms/decision batched ({args.batch}) | vs dqn | ms/decision unbatched | vs dqn |")
    print("|---|---:|---:|---:|---:|")
    for name, ms_batched, ms_single in rows:
        cell = f"{ms_batched:.4f} | {ms_batched / dqn_batched:.3g}x" if ms_batched is not None else "- | -"
        print(f"| {name} | {cell} | {ms_single:.4f} | {ms_single / dqn_single:.3g}x |")


if __name__ == "__main__":
    main()
