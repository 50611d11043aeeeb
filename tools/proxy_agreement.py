"""How well a screening ablation (a proxy: a smaller layout, a shorter budget) ranked the recipe's
levers against the full ablation (issue 11, lead 6).

Both inputs are ``ablation.json`` files of ``tools/ablate_recipe.py``. A lever's effect is what
turning it off costs: the recipe's greedy within-0-ft figure minus the lever's run's. The table
gives both effects and their ranks (1: the lever whose loss hurts most), then Spearman's rank
correlation (average ranks for ties) and the share of lever pairs the proxy orders as the full
ablation does (pairs tied in either left out). Levers scored in only one file, and levers whose
row is the recipe's own run in either (a no-op on that host), are named and left out.

    python tools/proxy_agreement.py docs/results/proxy14/ablation.json docs/results/ablation.json
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

from wh_rl.common.cli import read_json

RECIPE = "none (the recipe)"  # tools/ablate_recipe.py's row of the recipe's own run


def load_effects(path: Path) -> tuple[dict[str, float], list[str]]:
    """Per lever, the within-0-ft points lost with it off; and the levers that are the recipe's run."""
    table = read_json(path, "proxy_agreement")
    if not isinstance(table, dict) or not isinstance(table.get(RECIPE), dict):
        sys.exit(f"proxy_agreement: {path} has no '{RECIPE}' row: not an ablation.json of tools/ablate_recipe.py")
    try:
        recipe = table[RECIPE]["0"]["mean"]
        rows = {lever: row for lever, row in table.items() if lever != RECIPE and isinstance(row, dict)}
        effects = {lever: recipe - row["0"]["mean"] for lever, row in rows.items()}
    except (KeyError, TypeError) as err:
        sys.exit(f"proxy_agreement: {path}: a row lacks its within-0-ft mean ({err})")
    return effects, [lever for lever, row in rows.items() if row.get("same_run_as_the_recipe")]


def average_ranks(values: list[float]) -> np.ndarray:
    """Rank 1 for the largest value; tied values share the mean of their ranks."""
    values = np.asarray(values, dtype=float)
    order = np.argsort(-values, kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    for value in np.unique(values):
        tied = values == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rank correlation: Pearson's over average ranks (NaN when either side is all ties)."""
    ra, rb = average_ranks(a), average_ranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def pairs_alike(a: list[float], b: list[float]) -> tuple[int, int]:
    """Lever pairs ordered the same way by both, out of the pairs untied in both."""
    alike = counted = 0
    for i, j in itertools.combinations(range(len(a)), 2):
        da, db = np.sign(a[i] - a[j]), np.sign(b[i] - b[j])
        if da and db:
            counted += 1
            alike += int(da == db)
    return alike, counted


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("proxy", type=Path, help="the screening run's ablation.json")
    parser.add_argument("full", type=Path, help="the full ablation's ablation.json")
    args = parser.parse_args()
    proxy, proxy_same = load_effects(args.proxy)
    full, full_same = load_effects(args.full)
    excluded = set(proxy_same) | set(full_same)
    levers = [lever for lever in full if lever in proxy and lever not in excluded]
    for lever in sorted(excluded & (set(proxy) | set(full))):
        print(f"proxy_agreement: {lever} is the recipe's own run in one file (no change on that host): left out",
              file=sys.stderr)
    for lever in sorted((set(proxy) ^ set(full)) - excluded):
        print(f"proxy_agreement: {lever} is scored in {args.proxy if lever in proxy else args.full} only: left out",
              file=sys.stderr)
    if len(levers) < 2:
        sys.exit(f"proxy_agreement: {len(levers)} lever(s) scored in both files; a ranking needs two")
    p, f = [proxy[lever] for lever in levers], [full[lever] for lever in levers]
    rank_p, rank_f = average_ranks(p), average_ranks(f)
    print("| lever off | proxy: points lost within 0 ft | proxy rank | full: points lost | full rank |")
    print("|---|---:|---:|---:|---:|")
    for i in np.argsort(rank_f, kind="stable"):
        print(f"| {levers[i]} | {p[i]:+.2f} | {rank_p[i]:g} | {f[i]:+.2f} | {rank_f[i]:g} |")
    alike, counted = pairs_alike(p, f)
    print(f"\nSpearman's rank correlation over {len(levers)} levers: {spearman(p, f):.2f}; "
          f"pairs ordered alike: {alike} of {counted}")


if __name__ == "__main__":
    main()
