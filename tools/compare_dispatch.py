"""Dispatching rules x fleet sizes x arrival rates over a shift: a Hydra multirun, then a report.

1. ``python -m wh_rl.simulate -m shift.rule=<rules> shift.vehicles=<fleets>
   shift.arrivals_per_hour=<rates> ...`` into ``<sweep>/rules`` (``shift=paper``: the paper
   layout with two stations on its bottom aisle), and the ``dqn`` rule once per model
   (``--models``) into ``<sweep>/dqn``; every job draws the same arrivals for its
   replications (common random numbers), whatever the rule;
2. ``<out>/shift.md`` (tables, the findings), ``<out>/shift.json`` (every job's report)
   and ``<out>/shift_wait.png`` (mean waiting time against the arrival rate, a line per
   rule, a panel per fleet size).

    python tools/compare_dispatch.py                        # the committed docs/results/shift.md
    python tools/compare_dispatch.py --rates 60 120 --vehicles 3 --hours 1 --replications 2
    python tools/compare_dispatch.py --report-only          # rebuild the report from the sweep
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from provenance import provenance, shown  # noqa: E402

from wh_rl.atomic import atomic_output, write_text  # noqa: E402
from wh_rl.checkpoint import CheckpointError, resolve_checkpoint  # noqa: E402
from wh_rl.cli import absolute_path  # noqa: E402
from wh_rl.shift_report import collect, format_value  # noqa: E402

CLASSIC = ["nearest", "rectilinear", "fcfs", "random", "priority_nearest"]
COLUMNS = [("wait_s_mean", "wait s"), ("wait_s_p95", "wait p95 s"), ("empty_travel_ft_per_task", "empty ft/task"),
           ("loaded_travel_ft_per_task", "loaded ft/task"), ("tasks_per_hour", "done/h"), ("late_share", "late"),
           ("lateness_s_mean", "lateness s"), ("utilisation", "utilisation"),
           ("nearest_choice_share", "exact-nearest choices"), ("decision_ms", "ms/choice")]
DQN_COLUMNS = [("dqn_search_share", "choices searched"), ("dqn_search_failed_share", "searches reaching no task"),
               ("dqn_offered_nearest_share", "offered cells held an exact nearest"),
               ("dqn_preselected_share", "open cells > K")]


def label(report: dict) -> str:
    """``dqn (paper-4tasks)`` for the dqn rule, else the rule."""
    model = report["config"]["shift"]["model"]
    return f"dqn ({Path(model).stem})" if report["rule"] == "dqn" else report["rule"]


def sweep(args, name: str, rule_overrides: list[str]) -> list[str]:
    """The command of one multirun into ``<sweep>/<name>``."""
    return [sys.executable, "-m", "wh_rl.simulate", "-m", *rule_overrides,
            "shift.vehicles=" + ",".join(map(str, args.vehicles)),
            "shift.arrivals_per_hour=" + ",".join(map(str, args.rates)),
            f"shift.hours={args.hours}", f"shift.replications={args.replications}", f"shift.seed={args.seed}",
            f"hydra.sweep.dir={args.sweep / name}", *args.overrides]


def stat(report: dict, name: str) -> str:
    value = report["metrics"].get(name)
    return "n/a" if value is None or value["mean"] is None else \
        f"{format_value(value['mean'])} ± {format_value(value['std'])}"


def mean(report: dict, name: str) -> float | None:
    value = report["metrics"].get(name)
    return None if value is None else value["mean"]


def grid(reports: list[dict]) -> dict[tuple[int, float], dict[str, dict]]:
    """``{(vehicles, rate): {label: report}}``."""
    cells: dict[tuple[int, float], dict[str, dict]] = {}
    for report in reports:
        shift = report["config"]["shift"]
        cells.setdefault((shift["vehicles"], shift["arrivals_per_hour"]), {})[label(report)] = report
    return dict(sorted(cells.items()))


def paired(a: dict, b: dict, name: str) -> tuple[float, float]:
    """Mean and std over replications of ``a``'s figure minus ``b``'s, replication by replication
    (the same arrivals: common random numbers)."""
    diffs = [x[name] - y[name] for x, y in zip(a["per_replication"], b["per_replication"])]
    mu = sum(diffs) / len(diffs)
    return mu, (sum((d - mu) ** 2 for d in diffs) / (len(diffs) - 1)) ** 0.5 if len(diffs) > 1 else 0.0


def share_range(reports: list[dict], name: str) -> str | None:
    """``a–b%``: the lowest and highest mean of a share over ``reports`` (None where none has it)."""
    values = [mean(report, name) for report in reports if mean(report, name) is not None]
    if not values:
        return None
    low, high = f"{100 * min(values):.0f}", f"{100 * max(values):.0f}"
    return f"{low}%" if low == high else f"{low}–{high}%"


def against_nearest(name: str, cells: dict) -> str:
    """One line: where rule ``name``'s mean wait is higher, lower or the same as nearest's, paired by
    replication, with the largest gap; its exact-nearest choices; for dqn, its failed searches."""
    points = []  # (vehicles, rate, wait difference, its std)
    for (vehicles, rate), by_rule in cells.items():
        if name in by_rule and "nearest" in by_rule:
            points.append((vehicles, rate, *paired(by_rule[name], by_rule["nearest"], "wait_s_mean")))
    parts = []
    for word, group in (("longer (it loses)", [p for p in points if p[2] > 1e-9]),
                        ("shorter (it wins)", [p for p in points if p[2] < -1e-9])):
        if group:
            v, r, mu, sd = max(group, key=lambda p: abs(p[2]))
            low, high = f"{min(p[2] for p in group):+.3g}", f"{max(p[2] for p in group):+.3g}"
            by = low if low == high else f"{low} to {high}"
            parts.append(f"{word} at {len(group)} of {len(points)} points, by {by} s "
                         f"(most at {v} vehicles and {r:g}/h: {mu:+.3g} ± {sd:.3g} s)")
    same = [f"{v} vehicles and {r:g}/h" for v, r, mu, _ in points if abs(mu) <= 1e-9]
    if same:
        parts.append(f"the same at {len(same)} ({', '.join(same)})")
    reports = [by_rule[name] for by_rule in cells.values() if name in by_rule]
    line = f"- {name} against nearest (mean wait, paired by replication): " + "; ".join(parts) + "."
    chose = share_range(reports, "nearest_choice_share")
    if chose:
        line += f" It chose an exact-nearest task in {chose} of its choices among two or more tasks."
    failed = share_range(reports, "dqn_search_failed_share")
    if failed:
        line += (f" {failed} of its searches reached no task (it then takes the Manhattan-nearest offered cell); "
                 f"the offered cells held an exact-nearest task in {share_range(reports, 'dqn_offered_nearest_share')} "
                 "of its searches.")
    return line


def findings(cells: dict) -> list[str]:
    """The plain statements: where the rules cannot differ, which rule waits least at each other
    point, and every rule against the exact-path rule ``nearest``."""
    lines, alike = [], []
    for (vehicles, rate), by_rule in cells.items():
        waits = {name: mean(report, "wait_s_mean") for name, report in by_rule.items()}
        best = min(waits, key=waits.get)
        if max(waits.values()) - waits[best] < 1e-9:
            alike.append(f"{vehicles} vehicles and {rate:g}/h ({format_value(waits[best])} s)")
            continue
        lines.append(f"- {vehicles} vehicles, {rate:g} arrivals/h: the lowest mean wait is {best}'s "
                     f"({format_value(waits[best])} s); " + ", ".join(
                         f"{name} {format_value(wait)} s" for name, wait in waits.items() if name != best) + ".")
    if alike:
        lines.insert(0, f"- Every rule waits the same at {', '.join(alike)}: there a free vehicle (almost) never "
                        "has two open tasks to choose from.")
    lines += [against_nearest(name, cells)
              for name in dict.fromkeys(n for by_rule in cells.values() for n in by_rule if n != "nearest")]
    return lines


def markdown(reports: list[dict], minutes: float) -> str:
    cells = grid(reports)
    shift = reports[0]["config"]["shift"]
    models = sorted({r["config"]["shift"]["model"] for r in reports if r["rule"] == "dqn"})
    rules = list(dict.fromkeys(r["rule"] for r in reports if r["rule"] != "dqn"))
    command = (f"--rules {' '.join(rules)} --models {' '.join(models) or '(none)'} "
               f"--vehicles {' '.join(str(v) for v in sorted({v for v, _ in cells}))} "
               f"--rates {' '.join(f'{r:g}' for r in sorted({r for _, r in cells}))} "
               f"--hours {shift['hours']:g} --replications {reports[0]['replications']} --seed {shift['seed']}")
    lines = [
        "# Dispatching rules over a warehouse shift",
        "",
        f"Regenerate with `tools/run python tools/compare_dispatch.py` (the defaults: `{command}`); the sweep "
        f"took {minutes:.1f} min. {provenance()}; shared with another developer's training runs, one process.",
        "",
        f"Setup: `shift=paper` (the paper layout, stations at {shift['stations']}, vehicles starting at the "
        f"stations in turn), {shift['cell_seconds']:g} s a cell, {shift['pickup_seconds']:g} s to load and "
        f"{shift['dropoff_seconds']:g} s to unload, priority classes {shift['priority_shares']} due "
        f"{shift['due_after_s']} s after arrival; Poisson arrivals for {shift['hours']:g} h, then the shift runs "
        f"until every task is delivered; {reports[0]['replications']} replications a point, the same arrivals for every "
        "rule (common random numbers); mean ± std over replications. Vehicles do not block each other. "
        "A free vehicle chooses among the open tasks (vehicle-initiated dispatching); `dqn` searches toward the K "
        "open pickup cells nearest by Manhattan distance (K: the model's task count) and falls back to the "
        "Manhattan-nearest of them when its search reaches no task (`wh_rl.dispatch.DqnRule`). The models are "
        "those of `models/`, whatever they are when this is run. \"Against nearest\" compares each replication's "
        "mean wait with nearest's on the same arrivals: mean ± std of the differences.",
        "",
        "## Findings",
        "",
        *findings(cells),
        "",
        "![mean waiting time against the arrival rate](shift_wait.png)",
        "",
    ]
    for vehicles in sorted({v for v, _ in cells}):
        lines += [f"## {vehicles} vehicles", "", "| arrivals/h | rule | " + " | ".join(h for _, h in COLUMNS) + " |",
                  "|---:|---" + "|---:" * len(COLUMNS) + "|"]
        for (v, rate), by_rule in cells.items():
            if v == vehicles:
                lines += [f"| {rate:g} | {name} | " + " | ".join(stat(report, key) for key, _ in COLUMNS) + " |"
                          for name, report in by_rule.items()]
        lines.append("")
    lines += ["## The dqn rule's searches", "",
              "Shares of its choices and searches; a choice among one open pickup cell, or at a vehicle standing "
              "on one, needs no search.", "",
              "| vehicles | arrivals/h | rule | " + " | ".join(h for _, h in DQN_COLUMNS) + " |",
              "|---:|---:|---" + "|---:" * len(DQN_COLUMNS) + "|"]
    for (vehicles, rate), by_rule in cells.items():
        lines += [f"| {vehicles} | {rate:g} | {name} | " + " | ".join(stat(report, key) for key, _ in DQN_COLUMNS) + " |"
                  for name, report in by_rule.items() if name.startswith("dqn")]
    return "\n".join(lines) + "\n"


def plot(reports: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = grid(reports)
    fleets = sorted({v for v, _ in cells})
    figure, axes = plt.subplots(1, len(fleets), figsize=(5.5 * len(fleets), 4.2), squeeze=False)
    for ax, vehicles in zip(axes[0], fleets):
        names = list(dict.fromkeys(name for (v, _), by_rule in cells.items() if v == vehicles for name in by_rule))
        for name in names:
            points = [(rate, by_rule[name]["metrics"]["wait_s_mean"]) for (v, rate), by_rule in cells.items()
                      if v == vehicles and name in by_rule]
            ax.errorbar([r for r, _ in points], [s["mean"] for _, s in points], yerr=[s["std"] for _, s in points],
                        marker="o", capsize=3, label=name)
        ax.set(title=f"{vehicles} vehicles", xlabel="arrivals per hour", ylabel="mean wait to pickup (s)", yscale="log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    figure.tight_layout()
    with atomic_output(path, "wb") as stream:
        figure.savefig(stream, format="png", dpi=110)


def model_path(text: str) -> str:
    """A ``--models`` path as the caller means it (from their working directory), written as the
    sweep's jobs read it from the repository's root: relative to the root when inside it, so the
    report names it ``models/...``."""
    return str(shown(absolute_path(text)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rules", nargs="+", default=CLASSIC, choices=CLASSIC)
    parser.add_argument("--models", nargs="*", type=model_path, default=["models/paper-2tasks.pt", "models/paper-4tasks.pt"],
                        help="one dqn rule per model (none: no dqn); paths from the working directory")
    parser.add_argument("--vehicles", nargs="+", type=int, default=[3, 6])
    parser.add_argument("--rates", nargs="+", type=float, default=[60, 120, 180, 240])
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--replications", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sweep", type=absolute_path, default=ROOT / "runs" / "compare_dispatch")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "docs" / "results")
    parser.add_argument("--report-only", action="store_true", help="rebuild the report from the sweep's outputs")
    parser.add_argument("overrides", nargs="*", help="more wh_rl.simulate overrides, e.g. shift.cell_seconds=1.5")
    args = parser.parse_args(argv)
    timing = args.sweep / "timing.json"
    if args.out.exists() and not args.out.is_dir():
        print(f"compare_dispatch: --out {args.out} is a file; it names the folder for shift.md, shift.json and the plot",
              file=sys.stderr)
        return 1
    try:
        for model in [] if args.report_only else args.models:
            resolve_checkpoint(ROOT / model)
    except CheckpointError as err:
        print(f"compare_dispatch: --models: {err}", file=sys.stderr)
        return 1
    if not args.report_only:
        started = time.monotonic()
        commands = [sweep(args, "rules", ["shift.rule=" + ",".join(args.rules)])]
        if args.models:
            commands.append(sweep(args, "dqn", ["shift.rule=dqn", "shift.model=" + ",".join(args.models)]))
        for command in commands:
            if subprocess.call(command, cwd=ROOT) != 0:
                print(f"compare_dispatch: failed: {' '.join(command)}", file=sys.stderr)
                return 1
        write_text(timing, json.dumps({"minutes": (time.monotonic() - started) / 60}) + "\n")
    try:
        reports = collect(args.sweep / "rules") + collect(args.sweep / "dqn")
        minutes = json.loads(timing.read_text())["minutes"] if timing.is_file() else None
    except (ValueError, KeyError, TypeError) as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        print(f"compare_dispatch: a sweep output under {args.sweep} is damaged ({type(err).__name__}: {err}); "
              "run the sweep again without --report-only", file=sys.stderr)
        return 1
    if not reports or minutes is None:
        print(f"compare_dispatch: no finished sweep under {args.sweep}", file=sys.stderr)
        return 1
    write_text(args.out / "shift.json", json.dumps(reports, indent=1, allow_nan=False) + "\n")
    write_text(args.out / "shift.md", markdown(reports, minutes))
    plot(reports, args.out / "shift_wait.png")
    print(f"compare_dispatch: wrote shift.md, shift.json and shift_wait.png to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
