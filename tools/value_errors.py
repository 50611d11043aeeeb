"""Where a model's Q-values are wrong: by distance to the nearest task, against the exact values.

Plays greedy searches of each model on fresh scenarios of its own map and, at every state a
search visits (until it selects a task or returns to a frame stack it saw, after which it
repeats itself), compares the model's ``action_value`` over the free moves with the exact
values of the target it was trained for: ``WarehouseEnv.optimal_action_values`` at the
model's ``loss.gamma``, with every gap to the best move widened by advantage learning's
1 / (1 - ``loss.advantage_learning``) (``wh_rl.oracle.advantage_learning_values``). Per band
of distances from the nearest task:

- wrong moves: the greedy move is not on a shortest path to the nearest task;
- best-value error: the model's largest free-move value minus the exact V* (its bias);
- RMS error over the free moves;
- gap kept: the model's margin of the best shortest-path move over the best other free move,
  as a share of the exact margin (over the states that have another free move; 100% is exact,
  a share near 0 means near-ties the argmax decides by noise).

    python tools/value_errors.py models/paper-2tasks.pt models/paper-3tasks.pt models/paper-4tasks.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from wh_rl.cli import at_least_one, checkpoints_or_exit
from wh_rl.config import ConfigError
from wh_rl.decision import greedy_on_own_map
from wh_rl.oracle import advantage_learning_values
from wh_rl.rollouts import LoopDetector, step_limit

DISTANCE_BANDS = ((1, 5), (6, 10), (11, 15), (16, 20), (21, 30), (31, None))  # cells from the nearest task, inclusive


def band_label(low: int, high: int | None) -> str:
    return f"{low}+" if high is None else f"{low}-{high}"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="model files, checkpoints or run directories")
    parser.add_argument("--replications", type=at_least_one, default=1000)
    parser.add_argument("--seed", type=int, default=777)
    parser.add_argument("--precision", choices=("fp32", "bf16"), default=None,
                        help="play in another precision than the model trained in (fp32 is fast on any CPU)")
    args = parser.parse_args()
    checkpoints = checkpoints_or_exit("value_errors", args.runs)
    torch.set_num_threads(1)
    print(f"{args.replications} greedy replications each (seed {args.seed}); every state a search visits, by its "
          f"distance in cells from the nearest task")
    print("| run | γ, α | distance | states | wrong moves | best-value error | RMS error (free moves) | gap kept |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for run, checkpoint in zip(args.runs, checkpoints):
        try:
            cfg, env, actor = greedy_on_own_map(checkpoint, args.replications, args.seed, args.precision)
        except (ConfigError, ValueError) as err:
            sys.exit(f"value_errors: {checkpoint}: {err}")
        gamma, alpha = cfg.loss.gamma, cfg.loss.advantage_learning
        for band, row in value_errors(*visited_states(env, actor, gamma, alpha)).items():
            if row["states"] == 0:
                continue  # no search came this far from a task: no row of nans
            print(f"| {run} | {gamma:g}, {alpha:g} | {band} | {row['states']:,} | {row['wrong moves']:.1%} | "
                  f"{row['best-value error']:+.3f} | {row['rms error']:.3f} | {row['gap kept']:.0%} |", flush=True)


if __name__ == "__main__":
    main()
