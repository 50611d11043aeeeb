"""Where the greedy policy picks the wrong task: by how much, and does the rectilinear rule?

Plays ``--replications`` greedy replications of each model (or training run) on fresh
scenarios of its own map (seeded), and sorts the searches that ended at a task other
than the nearest by their excess path (cells beyond the nearest task's), beside the
rectilinear rule's choice on the same scenarios. Failures that are near-ties between
far-away tasks call for finer values at long range; failures where the rectilinear
rule is right call for seeing the racks.

    python tools/wrong_picks.py models/paper-2tasks.pt models/paper-3tasks.pt models/paper-4tasks.pt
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
from wh_rl.metrics import regret_cells
from wh_rl.oracle import baseline_selection
from wh_rl.rollouts import play_replications

EXCESS_BINS = ((1, 1), (2, 3), (4, 9), (10, None))  # cells beyond the nearest task, inclusive


def bin_label(low: int, high: int | None) -> str:
    return f"{low}" if low == high else f"{low}+" if high is None else f"{low}-{high}"


def wrong_picks(selected: torch.Tensor, task_distances: torch.Tensor, rectilinear: torch.Tensor) -> dict:
    """Counts of the wrong picks among ``[B]`` selections (``-1``: none) against the exact
    ``[B, K]`` path distances, with ``rectilinear`` ``[B]`` the rule's choices."""
    nearest = task_distances.min(1).values
    excess = regret_cells(selected, task_distances)  # -1 where nothing was selected
    wrong = excess > 0
    rectilinear_right = regret_cells(rectilinear, task_distances) == 0
    counts = {"replications": len(selected), "no selection": int((selected < 0).sum()), "wrong": int(wrong.sum()),
              "rectilinear right": int((wrong & rectilinear_right).sum()),
              "rectilinear task": int((wrong & (selected == rectilinear)).sum())}
    for low, high in EXCESS_BINS:
        in_bin = (excess >= low) if high is None else (excess >= low) & (excess <= high)
        counts[bin_label(low, high)] = int((wrong & in_bin).sum())
    counts["nearest, wrong picks"] = float(nearest[wrong].float().mean()) if wrong.any() else float("nan")
    counts["nearest, all"] = float(nearest.float().mean())
    return counts


@torch.no_grad()
def play(run: Path, replications: int, seed: int, precision: str | None) -> dict:
    """``wrong_picks`` of ``replications`` greedy searches of the model at ``run``."""
    _, env, actor = greedy_on_own_map(resolve_checkpoint(run), replications, seed, precision)
    played = play_replications(env, actor, skip_finished=True, stop_loops=True)
    rectilinear = baseline_selection("rectilinear", played["vehicle_position"], played["task_positions"],
                                     played["task_distances"])
    return wrong_picks(played["selected_task"], played["task_distances"], rectilinear)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="model files, checkpoints or run directories")
    parser.add_argument("--replications", type=at_least_one, default=2000)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--precision", choices=("fp32", "bf16"), default=None,
                        help="play in another precision than the model trained in (fp32 is fast on any CPU)")
    args = parser.parse_args()
    checkpoints = checkpoints_or_exit("wrong_picks", args.runs)
    torch.set_num_threads(1)
    bins = [bin_label(low, high) for low, high in EXCESS_BINS]
    print(f"{args.replications} greedy replications each (seed {args.seed}); wrong = a task farther than the nearest; "
          f"excess in cells beyond the nearest task's path")
    print(f"| run | wrong | no selection | rectilinear right | rectilinear's pick | "
          f"{' | '.join(f'excess {b}' for b in bins)} | nearest task, wrong picks (cells) | all (cells) |")
    print("|---|" + "---:|" * (6 + len(bins)))
    for run, checkpoint in zip(args.runs, checkpoints):
        try:
            counts = play(checkpoint, args.replications, args.seed, args.precision)
        except (CheckpointError, ConfigError) as err:
            sys.exit(f"wrong_picks: {err}")
        print(f"| {run} | {counts['wrong']} | {counts['no selection']} | {counts['rectilinear right']} | "
              f"{counts['rectilinear task']} | {' | '.join(str(counts[b]) for b in bins)} | "
              f"{counts['nearest, wrong picks']:.1f} | {counts['nearest, all']:.1f} |")


if __name__ == "__main__":
    main()
