"""``python -m wh_rl.evaluate``: the paper's Table 1 protocol for a trained checkpoint.

    python -m wh_rl.evaluate checkpoint=<run dir or .pt> [task_count=4] [replications=10000] [seed=0]
                             [trace.replications=N]   # record the first N to traces/eval.mcap

Greedy replications (epsilon = 0) in blocks of 100 on seeded scenarios; the
dispatching baselines (exact shortest path, rectilinear distance, random choice) are
scored on exactly the same scenarios. Writes ``eval.json`` (DQN),
``baselines.json`` and ``table1.md`` to the run directory.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from wh_rl.checkpoint import CheckpointError, load_checkpoint
from wh_rl.decision import load_actor
from wh_rl.config import ConfigError, EvaluateConfig, config_from_saved, register_schemas
from wh_rl.env import make_env
from wh_rl.layout import LayoutError
from wh_rl.metrics import FT_THRESHOLDS, block_report
from wh_rl.oracle import baseline_selection
from wh_rl.paths import config_dir
from wh_rl.rollouts import play_replications
from wh_rl.trace import record_replications

PAPER_TABLE1 = {
    "2": {"0": (89.76, 1.44), "5": (92.89, 1.22), "10": (95.02, 1.07), "15": (96.46, 0.92)},
    "3": {"0": (85.11, 2.17), "5": (89.37, 1.99), "10": (92.29, 1.72), "15": (94.54, 1.38)},
    "4": {"0": (82.82, 2.16), "5": (87.87, 1.87), "10": (91.51, 1.70), "15": (93.95, 1.32)},
}
"""Li et al. (2018), Table 1: mean % (std) over 100-replication blocks."""


def evaluate_checkpoint(run: EvaluateConfig, out_dir: Path | None = None) -> tuple[int, dict]:
    """Score a checkpoint and the baselines on ``run.replications`` seeded scenarios.

    Returns the task count evaluated (``run.task_count`` or the checkpoint's) and
    ``{"dqn": report, "<rule>": report, ...}`` with reports as in
    ``wh_rl.metrics.block_report``. With ``run.trace.replications`` > 0 the first
    batches are recorded to ``<out_dir>/traces/eval.mcap`` (same scenarios, same results).
    """
    checkpoint = load_checkpoint(run.checkpoint)
    cfg = config_from_saved(checkpoint["config"], source=run.checkpoint)
    if run.task_count is not None:
        cfg.task_count = run.task_count
    cfg.device = run.device
    if run.replications % run.num_envs or run.num_envs % run.block_size and run.block_size % run.num_envs:
        raise ConfigError(
            f"replications={run.replications}: must be a multiple of num_envs={run.num_envs}, "
            f"and num_envs a multiple or divisor of block_size={run.block_size}"
        )
    env = make_env(cfg, num_envs=run.num_envs, seed=run.seed)
    cell_ft = env.base_env.cell_ft
    actor = load_actor(checkpoint, cfg, env)
    batches = run.replications // run.num_envs
    traced = min(batches, -(-run.trace.replications // run.num_envs))
    played = []
    if traced:
        path = (out_dir or Path.cwd()) / "traces" / "eval.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        played.append(record_replications(env, actor, path, replications=traced * run.num_envs, config=cfg, epsilon=0.0))
    played = torch.cat(played + [play_replications(env, actor, skip_finished=True) for _ in range(batches - traced)])
    reports = {
        "dqn": block_report(played["selected_task"], played["task_distances"], played["steps"], cell_ft, run.block_size)
    }
    generator = torch.Generator(device=env.device).manual_seed(run.seed)
    for rule in run.baselines:
        chosen = baseline_selection(
            rule, played["vehicle_position"], played["task_positions"], played["task_distances"], generator
        )
        steps = played["task_distances"].gather(1, chosen.unsqueeze(1)).squeeze(1)
        reports[rule] = block_report(chosen, played["task_distances"], steps, cell_ft, run.block_size)
    return cfg.task_count, reports


def table1_markdown(task_count: int, reports: dict) -> str:
    """A Table-1-style comparison: ours, the paper's and the baselines, mean (std)."""
    paper = PAPER_TABLE1.get(str(task_count))
    columns = ["DQN (ours)"] + (["paper"] if paper else []) + [rule for rule in reports if rule != "dqn"]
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


def format_stat(stat: dict) -> str:
    """A Table 1 cell: ``mean (std)`` to two decimals."""
    return f"{stat['mean']:.2f} ({stat['std']:.2f})"


register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="evaluate")
def main(dict_cfg: DictConfig) -> None:
    if OmegaConf.is_missing(dict_cfg, "checkpoint"):
        sys.exit("wh_rl.evaluate: error: checkpoint=<run dir or checkpoint file> is required")
    try:
        run = OmegaConf.to_object(dict_cfg)
        out = Path(HydraConfig.get().runtime.output_dir)
        task_count, reports = evaluate_checkpoint(run, out)
    except (ConfigError, LayoutError, CheckpointError) as err:
        sys.exit(f"wh_rl.evaluate: error: {err}")
    (out / "eval.json").write_text(json.dumps({str(task_count): reports["dqn"]}, indent=2) + "\n")
    baselines = {rule: {str(task_count): report} for rule, report in reports.items() if rule != "dqn"}
    (out / "baselines.json").write_text(json.dumps(baselines, indent=2) + "\n")
    table = table1_markdown(task_count, reports)
    (out / "table1.md").write_text(table)
    print(table)
    print(f"wh_rl.evaluate: wrote eval.json, baselines.json and table1.md to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
