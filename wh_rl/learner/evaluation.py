"""The paper's Table 1 protocol for one checkpoint: greedy replications on seeded scenarios, the
dispatching baselines on the same scenarios, and the Table-1 markdown (``python -m wh_rl.evaluate``)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import torch
from tensordict import TensorDict

from wh_rl.config import Config, ConfigError, EvaluateConfig, config_from_saved
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.policy import load_actor, on_other_maps, with_fixed_task_count
from wh_rl.learner.walk import WALKED, play_walks, walking_network
from wh_rl.traces.record import record_replications
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.maps import layout_from_config
from wh_rl.warehouse.metrics import FT_THRESHOLDS, block_report
from wh_rl.warehouse.oracle import baseline_selection
from wh_rl.warehouse.rollouts import play_replications
from wh_rl.warehouse.suite import suite_layouts

PAPER_TABLE1 = {
    "2": {"0": (89.76, 1.44), "5": (92.89, 1.22), "10": (95.02, 1.07), "15": (96.46, 0.92)},
    "3": {"0": (85.11, 2.17), "5": (89.37, 1.99), "10": (92.29, 1.72), "15": (94.54, 1.38)},
    "4": {"0": (82.82, 2.16), "5": (87.87, 1.87), "10": (91.51, 1.70), "15": (93.95, 1.32)},
}
"""Li et al. (2018), Table 1: mean % (std) over 100-replication blocks."""


def evaluate_checkpoint(run: EvaluateConfig, out_dir: Path | None = None) -> tuple[int, dict]:
    """Score a checkpoint and the baselines on ``run.replications`` seeded scenarios,
    on the checkpoint's map or on ``run.layout``.

    Returns the task count evaluated (``run.task_count`` or the checkpoint's) and
    ``{"dqn": report, "<rule>": report, ...}`` with reports as in
    ``wh_rl.warehouse.metrics.block_report``. With ``run.trace.replications`` > 0 the first
    batches are recorded to ``<out_dir>/traces/eval.mcap`` (same scenarios, same results).
    """
    checkpoint, cfg = policy_config(run)
    layout = None if run.layout is None else layout_from_config(run.layout)
    trace_path = (out_dir or Path.cwd()) / "traces" / "eval.mcap"
    played, cell_ft = _play(checkpoint, cfg, run, layout, run.replications, trace_path)
    return cfg.task_count, _score(played, _select(played, run), cell_ft, run.block_size)


def evaluate_suite(run: EvaluateConfig) -> tuple[int, dict, dict]:
    """Score a checkpoint on each map of ``run.suite`` (``wh_rl.warehouse.suite``), an equal share
    of ``run.replications`` on each, the baselines on the same scenarios.

    Returns the task count, the reports pooled over the suite's blocks and
    ``{map name: reports}``.
    """
    layouts = suite_layouts(run.suite)
    share = run.replications // len(layouts)
    if run.replications % len(layouts) or share % run.block_size:
        raise ConfigError(f"replications={run.replications}: suite={run.suite} has {len(layouts)} maps; give a "
                          f"multiple of {len(layouts) * run.block_size} (whole blocks of {run.block_size} on each map)")
    if len({layout.cell_ft for layout in layouts}) > 1:
        raise ConfigError(f"suite={run.suite}: its maps' cell sizes differ, so their distances cannot be pooled")
    checkpoint, cfg = policy_config(run)
    cell_ft = layouts[0].cell_ft
    played, selections, per_map = [], [], {}
    for i, layout in enumerate(layouts, 1):  # a map at a time, with a line each (minutes for a large suite)
        rows, reports = evaluate_on(checkpoint, cfg, run, layout, share)
        played.append(rows["played"])
        selections.append(rows["selections"])
        per_map[layout.name] = reports
        print(f"wh_rl.evaluate: {layout.name} ({i}/{len(layouts)}): "
              f"{per_map[layout.name]['dqn']['0']['mean']:.2f}% within 0 ft", file=sys.stderr, flush=True)
    pooled = _score(torch.cat(played), torch.cat(selections), cell_ft, run.block_size)
    return cfg.task_count, pooled, per_map


def evaluate_on(checkpoint: dict, cfg: Config, run: EvaluateConfig, layout: Layout,
                replications: int) -> tuple[dict, dict]:
    """``replications`` greedy replications of a loaded checkpoint (``policy_config``) on ``layout``
    and the baselines on the same scenarios: ``({"played", "selections"}, reports)``."""
    played = _play(checkpoint, cfg, run, layout, replications)[0]
    selections = _select(played, run)
    return {"played": played, "selections": selections}, _score(played, selections, layout.cell_ft, run.block_size)


def policy_config(run: EvaluateConfig):
    """The checkpoint and its config, with the evaluation's task count, device and precision."""
    checkpoint = load_checkpoint(run.checkpoint)
    cfg = config_from_saved(checkpoint["config"], source=run.checkpoint)
    if run.task_count is not None:
        cfg.task_count = run.task_count
    cfg = with_fixed_task_count(cfg)
    cfg.device = run.device
    if run.max_steps is not None:
        cfg.env = replace(cfg.env, max_steps=run.max_steps)
    if run.precision is not None:  # auto is resolved where the network is built (wh_rl.learner.models.make_q_network)
        cfg.model = replace(cfg.model, precision=run.precision)
    if run.num_envs % run.block_size and run.block_size % run.num_envs:
        raise ConfigError(f"num_envs={run.num_envs}: must be a multiple or divisor of block_size={run.block_size}")
    return checkpoint, cfg


def _play(checkpoint: dict, cfg: Config, run: EvaluateConfig, layout: Layout | None, replications: int,
          trace_path: Path | None = None) -> tuple[TensorDict, float]:
    """Greedy replications of the checkpoint's policy, on ``layout`` when given
    (``wh_rl.learner.policy.on_other_maps``); a planner on one map walks its move map
    (``wh_rl.learner.walk``) where no trace records the replications. Returns the rows and the cell size."""
    if layout is not None:
        cfg = on_other_maps(cfg)
    if replications % run.num_envs:
        raise ConfigError(f"replications={replications}{' on each map' if run.suite else ''}: "
                          f"must be a multiple of num_envs={run.num_envs}")
    env = make_env(cfg, num_envs=run.num_envs, seed=run.seed, layout=layout)
    actor = load_actor(checkpoint, cfg, env, run.weights)
    batches = replications // run.num_envs
    traced = min(batches, -(-run.trace.replications // run.num_envs))
    played = []
    if traced:
        trace_path.parent.mkdir(parents=True, exist_ok=True)
        played.append(record_replications(env, actor, trace_path, replications=traced * run.num_envs, config=cfg,
                                          epsilon=0.0, live_port=run.trace.port if run.trace.live else None))
    network = None if run.revisit_fallback else walking_network(actor, env)
    if network is not None:  # a planner walks its move map: the same selections as the env's searches
        played = [rows.select(*WALKED) for rows in played]
        played += [play_walks(env, network, cfg.policy.mask_obstacles) for _ in range(batches - traced)]
    else:
        played += [play_replications(env, actor, skip_finished=True, stop_loops=not run.revisit_fallback,
                                     revisit_fallback=run.revisit_fallback) for _ in range(batches - traced)]
    return torch.cat(played), env.base_env.cell_ft


def _select(played: TensorDict, run: EvaluateConfig) -> TensorDict:
    """Each row's selected task and search steps: the DQN's (as played) and each baseline
    rule's on the same scenarios (the random rule seeded by ``run.seed``)."""
    selections = {"dqn": TensorDict({"task": played["selected_task"], "steps": played["steps"]}, played.batch_size)}
    generator = torch.Generator(device=played.device).manual_seed(run.seed)
    for rule in run.baselines:
        chosen = baseline_selection(
            rule, played["vehicle_position"], played["task_positions"], played["task_distances"], generator
        )
        steps = played["task_distances"].gather(1, chosen.unsqueeze(1)).squeeze(1)
        selections[rule] = TensorDict({"task": chosen, "steps": steps}, played.batch_size)
    return TensorDict(selections, played.batch_size)


def _score(played: TensorDict, selections: TensorDict, cell_ft: float, block_size: int) -> dict:
    """Table-1 reports of every selection in ``selections`` (``_select``)."""
    return {key: block_report(selections[key, "task"], played["task_distances"], selections[key, "steps"], cell_ft,
                              block_size) for key in selections.keys()}


def table1_markdown(task_count: int, reports: dict, *, with_paper: bool = True, ours: str = "DQN (ours)") -> str:
    """A Table-1-style comparison: ours (column ``ours``), the paper's (``with_paper``,
    its layout only) and the baselines, mean (std)."""
    paper = PAPER_TABLE1.get(str(task_count)) if with_paper else None
    columns = [ours] + (["paper"] if paper else []) + [rule for rule in reports if rule != "dqn"]
    lines = [f"| within ({task_count} tasks) | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for ft in FT_THRESHOLDS:
        cells = [format_stat(reports["dqn"][str(ft)])]
        if paper:
            cells.append(f"{paper[str(ft)][0]:.2f} ({paper[str(ft)][1]:.2f})")
        cells += [format_stat(reports[rule][str(ft)]) for rule in columns[len(cells):]]
        lines.append(f"| {ft} ft | " + " | ".join(cells) + " |")
    lines.append(f"| no selection | {reports['dqn']['no_selection']:.2f}% |" + " |" * (len(columns) - 1))
    lines.append(f"| mean search steps | {reports['dqn']['mean_steps']:.2f} |" + " |" * (len(columns) - 1))
    return "\n".join(lines) + "\n"


def per_map_markdown(per_map: dict) -> str:
    """Within 0 ft on each map of a suite: the DQN beside each baseline, and its no-selection share."""
    rules = [rule for rule in next(iter(per_map.values())) if rule != "dqn"]
    lines = ["| map (within 0 ft) | DQN | " + " | ".join(rules) + " | DQN no selection |",
             "|---" + "|---:" * (len(rules) + 2) + "|"]
    for name, reports in per_map.items():
        cells = [f"{reports[key]['0']['mean']:.2f}" for key in ["dqn", *rules]]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {reports['dqn']['no_selection']:.2f}% |")
    return "\n".join(lines) + "\n"


def format_stat(stat: dict) -> str:
    """A Table 1 cell: ``mean (std)`` to two decimals."""
    return f"{stat['mean']:.2f} ({stat['std']:.2f})"
