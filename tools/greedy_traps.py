"""Why greedy searches select nothing: the cells a failed search keeps visiting.

A greedy policy on a stacked observation that stops changing repeats its action for
good. This plays ``--replications`` greedy replications of each checkpoint on its own
training maps (seeded) and sorts those that reached no task within ``env.max_steps`` by
the distinct cells of their last ``--window`` steps: 1 (pushing into a rack or wall
for good), 2 (stepping back and forth), or more (wandering).

    python tools/greedy_traps.py runs/generalization/fcn-4tasks runs/table1/4tasks
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from wh_rl.checkpoint import CheckpointError, resolve_checkpoint
from wh_rl.cli import at_least_one, checkpoints_or_exit
from wh_rl.config import ConfigError
from wh_rl.decision import greedy_on_own_map


@torch.no_grad()
def traps(run: Path, replications: int, seed: int, window: int) -> dict:
    """Counts of failed greedy searches by distinct cells in their last ``window`` steps."""
    cfg, env, actor = greedy_on_own_map(resolve_checkpoint(run), replications, seed)
    steps = env.rollout(cfg.env.max_steps, policy=actor, break_when_any_done=False)
    ended_early = steps["next", "done"].squeeze(-1)[:, :-1].any(1)
    failed = ~ended_early & (steps["next", "selected_task"][:, -1] < 0)
    cells = steps["next", "vehicle_position"][failed][:, -window:]
    distinct = [len({tuple(cell) for cell in row.tolist()}) for row in cells]
    bumps = steps["next", "reward"][failed][:, -window:] <= cfg.env.rewards.obstacle
    return {"failed": int(failed.sum()), "one cell": distinct.count(1), "two cells": distinct.count(2),
            "more": sum(d > 2 for d in distinct), "bump share": float(bumps.float().mean()) if distinct else 0.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run directories or checkpoint files")
    parser.add_argument("--replications", type=at_least_one, default=100)
    parser.add_argument("--seed", type=int, default=123)
    parser.add_argument("--window", type=at_least_one, default=20, help="last steps looked at")
    args = parser.parse_args()
    checkpoints = checkpoints_or_exit("greedy_traps", args.runs)
    torch.set_num_threads(1)
    print(f"{args.replications} greedy replications each (seed {args.seed}); failed = no task within env.max_steps; "
          f"cells visited in the last {args.window} steps")
    print("| run | failed | one cell | two cells | more | share of bumps |\n|---|---:|---:|---:|---:|---:|")
    for run, checkpoint in zip(args.runs, checkpoints):
        try:
            counts = traps(checkpoint, args.replications, args.seed, args.window)
        except (CheckpointError, ConfigError) as err:
            sys.exit(f"greedy_traps: {err}")
        print(f"| {run} | {counts['failed']} | {counts['one cell']} | {counts['two cells']} | {counts['more']} | "
              f"{counts['bump share']:.2f} |")


if __name__ == "__main__":
    main()
