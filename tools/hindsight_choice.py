"""What choosing among executed runs alone can do for the hindsight reference.

``shift.rule=hindsight`` is the best of the solver's executed plan and its candidate rules' runs by one score
per replication (``wh_rl.fleet.hindsight``). This asks whether a *choice* could reach the study's goal (at or
below every online rule on both mean p95 wait and mean weighted tardiness) where the plans themselves fall
short: per replication it chooses among the study's hindsight plan and the runs of **every** online rule at
the point (more candidates than the study gives the reference), by p95 wait + W x weighted tardiness for each
``--weights`` W, and by tardiness first (the lowest of the runs on that replication, then the lowest p95), and
says at how many points each choice is at or below every rule. It reads the per-replication figures of a
study's report, nothing is simulated:

    python tools/hindsight_choice.py                       # docs/results/shift.json
    python tools/hindsight_choice.py --report out/shift.json --weights 1 100 10000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE, NOT_ONLINE = "hindsight", ("hindsight", "learned")
FIGURES = ("wait_s_p95", "weighted_tardiness_s")


def runs(point: dict) -> tuple[np.ndarray, np.ndarray]:
    """The hindsight plan's figures ``[R, 2]`` and every online rule's ``[rules, R, 2]`` (tardiness None: 0)."""
    def figures(rule: str) -> np.ndarray:
        kept = point["rules"][rule]["per_replication"]
        return np.array([[value or 0.0 for value in kept[name]] for name in FIGURES]).T

    online = [rule for rule in point["rules"] if rule not in NOT_ONLINE]
    return figures(REFERENCE), np.stack([figures(rule) for rule in online])


def choose(candidates: np.ndarray, weight: float | None) -> np.ndarray:
    """Per replication the candidate ``[C, R, 2]`` of the lowest p95 + ``weight`` x tardiness (None: the
    lowest tardiness first, then the lowest p95): ``[R, 2]``."""
    if weight is None:
        lowest = candidates[:, :, 1].min(0)
        score = np.where(candidates[:, :, 1] <= lowest + 1e-9, candidates[:, :, 0], np.inf)
    else:
        score = candidates[:, :, 0] + weight * candidates[:, :, 1]
    return candidates[score.argmin(0), np.arange(candidates.shape[1])]


def at_or_below(chosen: np.ndarray, online: np.ndarray) -> bool:
    """Whether the chosen mean figures are at or below every rule's, both of them."""
    return bool((chosen.mean(0) <= online.mean(1) + 1e-9).all())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--report", type=Path, default=ROOT / "docs" / "results" / "shift.json")
    parser.add_argument("--weights", type=float, nargs="+", default=[1.0, 100.0, 10000.0])
    args = parser.parse_args(argv)
    try:
        points = json.loads(args.report.read_text())["points"]
    except (OSError, ValueError, KeyError) as err:
        print(f"hindsight_choice: error: {args.report}: not a study report ({type(err).__name__}: {err})",
              file=sys.stderr)
        return 2
    choices = [*args.weights, None]
    names = [f"score W={weight:g}" for weight in args.weights] + ["tardiness first"]
    print("| map | vehicles | load | the study's hindsight | " + " | ".join(names) + " |")
    print("|---|---:|---:|---|" + "---|" * len(names))
    counts = np.zeros(len(choices) + 1, dtype=int)
    for point in points:
        if REFERENCE not in point["rules"]:
            continue
        plan, online = runs(point)
        candidates = np.concatenate([plan[None], online])
        reached = [at_or_below(plan, online)] + [at_or_below(choose(candidates, w), online) for w in choices]
        counts += reached
        print(f"| {point['map']} | {point['vehicles']} | {point['load']:g} | "
              + " | ".join("yes" if ok else "no" for ok in reached) + " |")
    print("| points at or below every rule | | | " + " | ".join(str(c) for c in counts) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
