"""Where trained models go wrong, over fresh greedy searches on their own map (seeded): one
subcommand a diagnostic, all taking the same models and options.

- ``value-errors``: a model's Q-values against the exact values, by distance to the nearest task;
- ``wrong-picks``: the searches that ended at a task other than the nearest, beside the rectilinear rule;
- ``greedy-traps``: the searches that selected nothing, by the cells they kept visiting.

    python tools/diagnose.py value-errors models/paper-2tasks.pt models/paper-3tasks.pt models/paper-4tasks.pt
    python tools/diagnose.py wrong-picks models/paper-2tasks.pt models/paper-3tasks.pt models/paper-4tasks.pt
    python tools/diagnose.py greedy-traps runs/generalization/fcn-4tasks runs/table1/4tasks

``python tools/diagnose.py <subcommand> --help`` says what each one measures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from wh_rl.common.cli import at_least_one
from wh_rl.learner.checkpoint import CheckpointError, checkpoints_or_exit
from wh_rl.learner.policy import greedy_on_own_map
from wh_rl.warehouse.metrics import regret_cells
from wh_rl.warehouse.oracle import advantage_learning_values, baseline_selection
from wh_rl.warehouse.rollouts import LoopDetector, play_replications, step_limit

VALUE_ERRORS = """Where a model's Q-values are wrong: by distance to the nearest task, against the exact values.

At every state a greedy search visits (until it selects a task or returns to a frame stack it
saw, after which it repeats itself), compares the model's ``action_value`` over the free moves
with the exact values of the target it was trained for: ``WarehouseEnv.optimal_action_values``
at the model's ``loss.gamma``, with every gap to the best move widened by advantage learning's
1 / (1 - ``loss.advantage_learning``) (``wh_rl.warehouse.oracle.advantage_learning_values``). Per
band of distances from the nearest task:

- wrong moves: the greedy move is not on a shortest path to the nearest task;
- best-value error: the model's largest free-move value minus the exact V* (its bias);
- RMS error over the free moves;
- gap kept: the model's margin of the best shortest-path move over the best other free move,
  as a share of the exact margin (over the states that have another free move; 100% is exact,
  a share near 0 means near-ties the argmax decides by noise)."""

WRONG_PICKS = """Where the greedy policy picks the wrong task: by how much, and does the rectilinear rule?

Sorts the searches that ended at a task other than the nearest by their excess path (cells
beyond the nearest task's), beside the rectilinear rule's choice on the same scenarios.
Failures that are near-ties between far-away tasks call for finer values at long range;
failures where the rectilinear rule is right call for seeing the racks."""

GREEDY_TRAPS = """Why greedy searches select nothing: the cells a failed search keeps visiting.

A greedy policy on a stacked observation that stops changing repeats its action for good.
Sorts the searches that reached no task within ``env.max_steps`` by the distinct cells of
their last ``--window`` steps: 1 (pushing into a rack or wall for good), 2 (stepping back and
forth), or more (wandering)."""

DISTANCE_BANDS = ((1, 5), (6, 10), (11, 15), (16, 20), (21, 30), (31, None))  # cells from the nearest task, inclusive
EXCESS_BINS = ((1, 1), (2, 3), (4, 9), (10, None))  # cells beyond the nearest task, inclusive


def band_label(low: int, high: int | None) -> str:
    return f"{low}+" if high is None else f"{low}-{high}"


def bin_label(low: int, high: int | None) -> str:
    return f"{low}" if low == high else f"{low}+" if high is None else f"{low}-{high}"


def value_errors(q: torch.Tensor, exact: torch.Tensor, free: torch.Tensor, distance: torch.Tensor,
                 action: torch.Tensor) -> dict:
    """Per distance band, the errors of model values ``q`` ``[N, 4]`` against ``exact`` ``[N, 4]``
    over the ``free`` ``[N, 4]`` moves of ``N`` states ``distance`` ``[N]`` cells from the nearest
    task, where the greedy policy took ``action`` ``[N]`` (a bump, unmasked, is a wrong move)."""
    q, exact = q.double().masked_fill(~free, -torch.inf), exact.double().masked_fill(~free, -torch.inf)
    best = exact.max(1, keepdim=True).values
    shortest = free & torch.isclose(exact, best, rtol=0, atol=1e-9)
    other = free & ~shortest
    wrong = ~shortest.gather(1, action.long().unsqueeze(1)).squeeze(1)
    best_error = q.max(1).values - best.squeeze(1)
    squared = torch.where(free, (q - exact).square(), 0.0)
    has_other = other.any(1)
    model_gap = q.masked_fill(~shortest, -torch.inf).max(1).values - q.masked_fill(~other, -torch.inf).max(1).values
    exact_gap = best.squeeze(1) - exact.masked_fill(~other, -torch.inf).max(1).values
    bands = {}
    for low, high in DISTANCE_BANDS:
        rows = (distance >= low) if high is None else (distance >= low) & (distance <= high)
        gapped = rows & has_other
        bands[band_label(low, high)] = {
            "states": int(rows.sum()),
            "wrong moves": float(wrong[rows].double().mean()) if rows.any() else float("nan"),
            "best-value error": float(best_error[rows].mean()) if rows.any() else float("nan"),
            "rms error": float((squared[rows].sum() / free[rows].sum()).sqrt()) if rows.any() else float("nan"),
            "gap kept": float(model_gap[gapped].sum() / exact_gap[gapped].sum()) if gapped.any() else float("nan"),
        }
    return bands


@torch.no_grad()
def visited_states(env, actor, gamma: float, alpha: float, scenarios=None) -> tuple[torch.Tensor, ...]:
    """``(q, exact, free, distance, action)`` over every state the greedy searches of ``env`` visit,
    one replication per sub-env (from ``scenarios`` where given, as ``play_replications``
    takes them), each to its end or its first repeated frame stack."""
    td = env.reset(scenarios)
    searching = torch.ones(env.batch_size[0], dtype=torch.bool)
    loops = LoopDetector(td["observation"])
    rows = []
    for _ in range(step_limit(env)):
        searching &= loops.visits(td["observation"]) == 0
        if not searching.any():
            break
        td = actor(td)
        exact = advantage_learning_values(env.base_env.optimal_action_values(gamma), alpha)
        here = env.base_env.nearest_task_distances()[:, 4]
        columns = (td["action_value"].float(), exact, td["action_mask"], here, td["action"])
        rows.append([column[searching] for column in columns])
        td = env.step(td)
        searching &= ~td["next", "done"].squeeze(-1)
        td = step_mdp(td)
    return tuple(torch.cat(column) for column in zip(*rows))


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
def play_wrong_picks(run: Path, replications: int, seed: int, precision: str | None) -> dict:
    """``wrong_picks`` of ``replications`` greedy searches of the model at ``run``."""
    _, env, actor = greedy_on_own_map(run, replications, seed, precision)
    played = play_replications(env, actor, skip_finished=True, stop_loops=True)
    rectilinear = baseline_selection("rectilinear", played["vehicle_position"], played["task_positions"],
                                     played["task_distances"])
    return wrong_picks(played["selected_task"], played["task_distances"], rectilinear)


@torch.no_grad()
def traps(run: Path, replications: int, seed: int, window: int, precision: str | None = None) -> dict:
    """Counts of failed greedy searches by distinct cells in their last ``window`` steps."""
    cfg, env, actor = greedy_on_own_map(run, replications, seed, precision)
    steps = env.rollout(cfg.env.max_steps, policy=actor, break_when_any_done=False)
    ended_early = steps["next", "done"].squeeze(-1)[:, :-1].any(1)
    failed = ~ended_early & (steps["next", "selected_task"][:, -1] < 0)
    cells = steps["next", "vehicle_position"][failed][:, -window:]
    distinct = [len({tuple(cell) for cell in row.tolist()}) for row in cells]
    bumps = steps["next", "reward"][failed][:, -window:] <= cfg.env.rewards.obstacle
    return {"failed": int(failed.sum()), "one cell": distinct.count(1), "two cells": distinct.count(2),
            "more": sum(d > 2 for d in distinct), "bump share": float(bumps.float().mean()) if distinct else 0.0}


def value_error_table(args) -> list[str]:
    return [f"{args.replications} greedy replications each (seed {args.seed}); every state a search visits, by its "
            "distance in cells from the nearest task",
            "| run | γ, α | distance | states | wrong moves | best-value error | RMS error (free moves) | gap kept |",
            "|---|---|---|---:|---:|---:|---:|---:|"]


def value_error_rows(run: Path, checkpoint: Path, args) -> list[str]:
    cfg, env, actor = greedy_on_own_map(checkpoint, args.replications, args.seed, args.precision)
    gamma, alpha = cfg.loss.gamma, cfg.loss.advantage_learning
    bands = value_errors(*visited_states(env, actor, gamma, alpha))
    return [f"| {run} | {gamma:g}, {alpha:g} | {band} | {row['states']:,} | {row['wrong moves']:.1%} | "
            f"{row['best-value error']:+.3f} | {row['rms error']:.3f} | {row['gap kept']:.0%} |"
            for band, row in bands.items() if row["states"]]  # no row of nans for a band no search reached


def wrong_pick_table(args) -> list[str]:
    bins = [bin_label(low, high) for low, high in EXCESS_BINS]
    return [f"{args.replications} greedy replications each (seed {args.seed}); wrong = a task farther than the nearest; "
            "excess in cells beyond the nearest task's path",
            f"| run | wrong | no selection | rectilinear right | rectilinear's pick | "
            f"{' | '.join(f'excess {b}' for b in bins)} | nearest task, wrong picks (cells) | all (cells) |",
            "|---|" + "---:|" * (6 + len(bins))]


def wrong_pick_rows(run: Path, checkpoint: Path, args) -> list[str]:
    counts = play_wrong_picks(checkpoint, args.replications, args.seed, args.precision)
    bins = " | ".join(str(counts[bin_label(low, high)]) for low, high in EXCESS_BINS)
    return [f"| {run} | {counts['wrong']} | {counts['no selection']} | {counts['rectilinear right']} | "
            f"{counts['rectilinear task']} | {bins} | {counts['nearest, wrong picks']:.1f} | {counts['nearest, all']:.1f} |"]


def trap_table(args) -> list[str]:
    return [f"{args.replications} greedy replications each (seed {args.seed}); failed = no task within env.max_steps; "
            f"cells visited in the last {args.window} steps",
            "| run | failed | one cell | two cells | more | share of bumps |", "|---|---:|---:|---:|---:|---:|"]


def trap_rows(run: Path, checkpoint: Path, args) -> list[str]:
    counts = traps(checkpoint, args.replications, args.seed, args.window, args.precision)
    return [f"| {run} | {counts['failed']} | {counts['one cell']} | {counts['two cells']} | {counts['more']} | "
            f"{counts['bump share']:.2f} |"]


SUBCOMMANDS = {  # name: description, default replications and seed, the table's head and a run's rows
    "value-errors": (VALUE_ERRORS, 1000, 777, value_error_table, value_error_rows),
    "wrong-picks": (WRONG_PICKS, 2000, 777, wrong_pick_table, wrong_pick_rows),
    "greedy-traps": (GREEDY_TRAPS, 100, 123, trap_table, trap_rows),
}


def parser() -> argparse.ArgumentParser:
    """The subcommands, each with the shared arguments at its own default counts and seed."""
    top = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    subcommands = top.add_subparsers(dest="command", required=True, metavar="subcommand")
    for name, (description, replications, seed, table, rows) in SUBCOMMANDS.items():
        sub = subcommands.add_parser(name, help=description.splitlines()[0], description=description,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
        sub.add_argument("runs", type=Path, nargs="+", help="model files, checkpoints or run directories")
        sub.add_argument("--replications", type=at_least_one, default=replications)
        sub.add_argument("--seed", type=int, default=seed)
        sub.add_argument("--precision", choices=("fp32", "bf16"), default=None,
                         help="play in another precision than the model trained in (fp32 is fast on any CPU)")
        sub.set_defaults(table=table, rows=rows)
    subcommands.choices["greedy-traps"].add_argument("--window", type=at_least_one, default=20, help="last steps looked at")
    return top


def main() -> None:
    args = parser().parse_args()
    tool = f"diagnose {args.command}"
    checkpoints = checkpoints_or_exit(tool, args.runs)  # every model found before the first is played
    torch.set_num_threads(1)
    print("\n".join(args.table(args)))
    for run, checkpoint in zip(args.runs, checkpoints):
        try:
            rows = args.rows(run, checkpoint, args)
        except CheckpointError as err:  # its message names the file
            sys.exit(f"{tool}: {err}")
        except ValueError as err:  # a config or map that does not fit this version: ConfigError, LayoutError
            sys.exit(f"{tool}: {checkpoint}: {err}")
        print("\n".join(rows), flush=True)


if __name__ == "__main__":
    main()
