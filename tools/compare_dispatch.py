"""Dispatching rules against each other over congested shifts, with statistics that hold.

1. **Capacity**: for every map and fleet size, ``nearest`` at an arrival rate far past
   what the fleet can carry (``--overload``); its throughput is the fleet's capacity
   (where throughput saturates against the fleet size).
2. **Points**: each fleet at ``--loads`` times its capacity.
3. **Tuning** (Optuna's TPE sampler, each study kept in ``--storage``): the weights of ``hungarian_urgency``
   (``urgency_weight_s``) and ``rolling_horizon`` (and its ``horizon_s``), per map,
   fleet and load from ``--tune-from`` up (a lower load takes the lowest tuned load's),
   minimising the mean of weighted tardiness plus p95
   wait (the two goal figures, both seconds) over ``--tune-replications`` *training*
   arrival streams (``shift.seed`` =
   ``--seed + 1000``), never the streams they are scored on.
4. **Scoring**: every rule at every point over ``--replications`` held-out streams
   (``shift.seed`` = ``--seed``), the same arrivals for every rule (common random
   numbers); per rule the mean and its 95 % t interval, and against the best baseline
   at that point (the lowest mean weighted tardiness, then p95 wait) the paired difference replication
   by replication with its 95 % interval.
5. **Hindsight** (``shift.rule=hindsight``, ``wh_rl.fleet.hindsight``): at every point a plan
   made knowing every arrival, warm-started from that point's best baseline with its weights,
   executed in the same congested shift. A reference, not an online rule: each rule's gap to it
   (paired, per replication) is the room a dispatcher has there.

Jobs (one ``wh_rl.simulate`` config each) run on ``--jobs`` local processes or, with
``--cluster``, on a Dask cluster's workers (``wh_rl.common.engine``: joblib); the Optuna studies
live in ``--storage`` (default a journal file in the sweep folder; an RDB URL lets drivers on
several machines share them). See ``docs/dispatch.md`` for a run over several machines.

Writes ``<out>/shift.md``, ``<out>/shift.json`` (the setup once, then per point and rule
its weights and the per-replication figures the statistics use) and ``<out>/shift_wait.png``
(mean and p95 wait against the arrival rate, per rule, a column per map and fleet).
Every finished job is kept under ``--sweep`` and reused, so an interrupted run resumes.

    tools/run python tools/compare_dispatch.py --jobs 2           # the committed docs/results/shift.md
    tools/run python tools/compare_dispatch.py --cluster tcp://SCHEDULER:8786 --storage postgresql://...
    tools/run python tools/compare_dispatch.py --maps paper --fleets 3 --loads 0.5 0.9 --replications 4 \\
        --tune-trials 3 --tune-replications 2 --hours 0.25 --out /tmp/cmp --sweep /tmp/cmp/sweep
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from wh_rl.common.atomic import atomic_output, write_text
from wh_rl.common.cli import absolute_path
from wh_rl.common.engine import check_cluster, optuna_storage, run_jobs
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.fleet.report import format_value
from wh_rl.fleet.simulation import compose, prepare, run

ROOT = Path(__file__).resolve().parents[1]

BASELINES = ["nearest", "fcfs", "priority_nearest", "hungarian", "hungarian_urgency", "rolling_horizon"]
TUNED = {"hungarian_urgency": {"urgency_weight_s": (0.0, 2000.0)},
         "rolling_horizon": {"urgency_weight_s": (0.0, 2000.0), "horizon_s": (0.0, 120.0)}}
"""The weights each rule is tuned over, and their ranges."""
REFERENCE = "hindsight"
"""The full-information reference: scored beside the rules, never a baseline."""
GAPS = [("wait_s_p95", "p95 wait s"), ("weighted_tardiness_s", "weighted tardiness s"), ("wait_s_mean", "mean wait s"),
        ("tasks_per_hour", "done/h")]
"""The figures of each rule's gap to hindsight."""
KEPT = ("tasks", "wait_s_mean", "wait_s_p95", "weighted_tardiness_s", "blocked_s_per_task", "tasks_per_hour",
        "utilisation", "decision_ms", "nearest_choice_share")
"""The per-replication figures kept in shift.json."""
COLUMNS = [("wait_s_mean", "wait s"), ("wait_s_p95", "wait p95 s"), ("weighted_tardiness_s", "weighted tardiness s"),
           ("blocked_s_per_task", "blocked s/task"), ("tasks_per_hour", "done/h"), ("utilisation", "utilisation"),
           ("decision_ms", "ms/decision")]
TRAINING_SEED_OFFSET = 1000
GOAL_UTILISATION, GOAL_GAIN = 0.85, 0.10
"""The issue's goal: where utilisation is at least 0.85, 10 % lower weighted tardiness and p95 wait."""
SUSTAINED_SHARE = 0.9
"""A rule sustains a rate when its fleet delivers at least this share of the window's arrivals within the window."""


JOBS = {"count": 0, "reused": 0, "started": time.monotonic()}
"""This run's jobs, and how many of them an earlier run had finished."""


def job_key(overrides: list[str]) -> str:
    """A job's name in the sweep: its overrides and the content of the model file it names
    (a retrained model is a new job)."""
    parts = sorted(overrides)
    for override in overrides:
        if override.startswith("shift.model=") and Path(override.split("=", 1)[1]).is_file():
            parts.append(hashlib.sha256(Path(override.split("=", 1)[1]).read_bytes()).hexdigest())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def simulate(overrides: list[str]) -> list[dict]:
    """Every replication's figures of the shift the overrides describe (``conf/simulate.yaml``)."""
    cfg = compose(overrides)
    return run(prepare(cfg))[1]


def figures_of(args, jobs: list[list[str]]) -> list[list[dict]]:
    """Each job's figures: from ``sweep/jobs`` where it ran before, else run on the engine
    (``--jobs`` processes or ``--cluster``), each kept as soon as it finishes."""
    paths = [args.sweep / "jobs" / f"{job_key(overrides)}.json" for overrides in jobs]
    results: list[list[dict] | None] = [None] * len(jobs)
    missing = []
    for i, path in enumerate(paths):
        JOBS["count"] += 1
        if path.is_file():
            JOBS["reused"] += 1
            results[i] = json.loads(path.read_text())["figures"]
        elif jobs[i] not in [jobs[j] for j in missing]:
            missing.append(i)
    for n, (k, figures) in enumerate(run_jobs(simulate, [jobs[i] for i in missing], args.jobs, args.cluster), 1):
        write_text(paths[missing[k]], json.dumps({"overrides": jobs[missing[k]], "figures": figures},
                                                  allow_nan=False) + "\n")
        results[missing[k]] = figures
        print(f"compare_dispatch: {n}/{len(missing)} jobs of this batch done "
              f"({(time.monotonic() - JOBS['started']) / 60:.1f} min)", file=sys.stderr, flush=True)
    for i, path in enumerate(paths):  # a job asked for twice in one batch ran once
        if results[i] is None:
            results[i] = json.loads(path.read_text())["figures"]
    return results


def base_overrides(args, shift: str, vehicles: int, rate: float, seed: int, replications: int) -> list[str]:
    return [f"shift={shift}", f"shift.vehicles={vehicles}", f"shift.arrivals_per_hour={rate:.6g}",
            f"shift.hours={args.hours}", f"shift.replications={replications}", f"shift.seed={seed}", *args.overrides]


def point_overrides(args, point: dict) -> list[str]:
    """A scored point's shift: its map, fleet and rate on the held-out streams."""
    return base_overrides(args, point["map"], point["vehicles"], point["rate"], args.seed, args.replications)


def hindsight_overrides(args, point: dict) -> list[str]:
    """The hindsight job of a scored point: warm-started from its best baseline, with that rule's weights."""
    best = best_baseline(point)
    return rule_overrides(REFERENCE, point["weights"].get(best, {})) + [
        f"shift.hindsight_start={best}", f"shift.hindsight_seconds={args.hindsight_seconds:g}"]


def rule_overrides(rule: str, params: dict, dispatch_model: str | None = None) -> list[str]:
    model = [f"shift.model={dispatch_model}"] if rule == "learned" and dispatch_model else []
    return [f"shift.rule={rule}", *model, *(f"shift.{key}={value:.6g}" for key, value in params.items())]


def mean_of(figures: list[dict], name: str) -> float:
    values = [f[name] for f in figures if f.get(name) is not None]
    return float(np.mean(values)) if values else 0.0


def objective(figures: list[dict]) -> float:
    """What tuning minimises: mean weighted tardiness plus mean p95 wait, seconds."""
    return mean_of(figures, "weighted_tardiness_s") + mean_of(figures, "wait_s_p95")


def capacities(args) -> dict[tuple[str, int], float]:
    """``nearest``'s throughput at ``--overload`` arrivals an hour, per map and fleet."""
    keys = [(shift, v) for shift, fleets in args.fleets_by_map.items() for v in fleets]
    jobs = [base_overrides(args, shift, v, args.overload, args.seed + TRAINING_SEED_OFFSET, args.capacity_replications)
            + rule_overrides("nearest", {}) for shift, v in keys]
    return {key: mean_of(figures, "tasks_per_hour") for key, figures in zip(keys, figures_of(args, jobs))}


def tune(args, targets: list[tuple[str, int, float, float]]) -> dict[tuple[str, int, float], dict[str, dict]]:
    """Optuna TPE per (map, fleet, load, tuned rule): the weights with the lowest ``objective``
    on training streams. The studies advance together, one trial each a round, so that a
    round's jobs run side by side; each study lives in ``--storage`` under a name that holds
    its setup, so a resumed run (or another driver on the same storage) goes on with it."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    studies = {}
    for shift, vehicles, load, rate in targets:
        base = base_overrides(args, shift, vehicles, rate, args.seed + TRAINING_SEED_OFFSET, args.tune_replications)
        for rule, space in TUNED.items():
            name = "compare_dispatch:" + job_key(base + [f"tuned={rule}", f"tune_seed={args.seed}"])
            study = optuna.create_study(study_name=name, storage=args.storage, load_if_exists=True,
                                        sampler=optuna.samplers.TPESampler(seed=args.seed))
            if not study.trials:
                study.enqueue_trial({key: 0.0 if key == "urgency_weight_s" else high / 2
                                     for key, (_, high) in space.items()})
            studies[shift, vehicles, load, rule] = (study, base, space)

    def done(study) -> int:
        return sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)

    while True:
        asked = []
        for key, (study, base, space) in studies.items():
            if done(study) < args.tune_trials:
                trial = study.ask()
                params = {k: round(trial.suggest_float(k, low, high), 1) for k, (low, high) in space.items()}
                asked.append((study, trial, base + rule_overrides(key[3], params)))
        if not asked:
            break
        for (study, trial, _), figures in zip(asked, figures_of(args, [job for _, _, job in asked])):
            study.tell(trial, objective(figures))
    best: dict[tuple[str, int, float], dict[str, dict]] = {}
    for (shift, vehicles, load, rule), (study, _, _) in studies.items():
        best.setdefault((shift, vehicles, load), {})[rule] = {k: round(v, 1) for k, v in study.best_params.items()}
    return best


def interval(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % t interval."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return float(values.mean()), 0.0
    return float(values.mean()), float(stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size))


def per_replication(figures: list[dict]) -> dict[str, list]:
    return {name: [f.get(name) for f in figures] for name in KEPT}


def sustained(point_rules: dict, hours: float) -> dict[str, bool]:
    """Whether each rule's fleet delivered ``SUSTAINED_SHARE`` of the arrivals within the window (on average)."""
    return {rule: float(np.mean([done * hours / max(n, 1) for done, n in zip(r["per_replication"]["tasks_per_hour"],
                                                                             r["per_replication"]["tasks"])]))
            >= SUSTAINED_SHARE for rule, r in point_rules.items()}


def compare(point: dict, rule: str, best: str, name: str) -> tuple[float, float, float]:
    """(mean of rule - best, its 95 % half-width, relative to best's mean), paired by replication."""
    a = point["rules"][rule]["per_replication"][name]
    b = point["rules"][best]["per_replication"][name]
    diffs = [x - y for x, y in zip(a, b) if x is not None and y is not None]
    mu, half = interval(diffs)
    base = float(np.mean([y for y in b if y is not None]))
    return mu, half, (mu / base if base else float("nan"))


def best_baseline(point: dict) -> str:
    figures = {r: point["rules"][r]["per_replication"] for r in point["rules"] if r in BASELINES}
    return min(figures, key=lambda r: (round(float(np.mean(figures[r]["weighted_tardiness_s"])), 6),
                                       float(np.mean(figures[r]["wait_s_p95"])), r))


def stat(point: dict, rule: str, name: str) -> str:
    values = [v for v in point["rules"][rule]["per_replication"][name] if v is not None]
    if not values:
        return "n/a"
    mu, half = interval(values)
    return f"{format_value(mu)} ± {format_value(half)}"


def difference_text(mu: float, half: float, relative: float) -> str:
    """``mean ± half-width``, the change relative to the baseline where its mean is a second or
    more (a share of next to nothing says nothing), and whether the interval excludes zero."""
    verdict = "lower" if mu + half < 0 else "higher" if mu - half > 0 else "no difference"
    shown_rel = not math.isnan(relative) and abs(mu / relative if relative else 0.0) >= 1.0
    rel = f", {100 * relative:+.1f} %" if shown_rel else ""
    return f"{format_value(mu)} ± {format_value(half)}{rel} ({verdict})"


def markdown(result: dict) -> str:
    setup = result["setup"]
    lines = ["# Dispatching rules over congested shifts", "",
             f"Regenerate with `tools/run python tools/compare_dispatch.py {setup['arguments']}`; this run took "
             f"{setup['minutes']:.1f} min with {setup['jobs']} process(es), reusing the {setup['reused']} of its "
             f"{setup['job_count']} jobs already kept under the sweep folder. {setup['provenance']}.", "",
             f"Setup: congestion on (`wh_rl.fleet.traffic`: one vehicle a cell, trips planned around each other, "
             f"idle vehicles parked at homes off the aisles), the `shift` options {', '.join(setup['maps'])} "
             f"(`conf/shift/`), Poisson arrivals for {setup['hours']:g} h then every task delivered, priority classes, "
             f"due times and loading times as those files say. {setup['replications']} replications a point on "
             f"held-out streams (seed {setup['seed']}), the same arrivals for every rule; the weights tuned on training "
             f"streams (seed {setup['seed'] + TRAINING_SEED_OFFSET}). ± is the 95 % t interval of the mean; "
             "\"against the best baseline\" is the paired difference (same arrivals) and its 95 % interval.", "",
             "## Capacity", "", "`nearest` at an arrival rate no fleet can carry: deliveries an hour.", "",
             "| map | vehicles | capacity tasks/h |", "|---|---:|---:|"]
    lines += [f"| {c['map']} | {c['vehicles']} | {format_value(c['tasks_per_hour'])} |" for c in result["capacity"]]
    lines += ["", "## Tuned weights", "", "| map | vehicles | load | rule | weights |", "|---|---:|---:|---|---|"]
    lines += [f"| {t['map']} | {t['vehicles']} | {t['load']:g} | {rule} | "
              + ", ".join(f"{k}={v:g}" for k, v in params.items()) + " |"
              for t in result["tuned"] for rule, params in t["rules"].items()]
    lines += ["", "## Findings", ""]
    for point in result["points"]:
        best = best_baseline(point)
        where = f"{point['map']}, {point['vehicles']} vehicles, {format_value(point['rate'])}/h (load {point['load']:g})"
        lines.append(f"- {where}: best baseline {best} (weighted tardiness {stat(point, best, 'weighted_tardiness_s')} s, "
                     f"p95 wait {stat(point, best, 'wait_s_p95')} s, utilisation {stat(point, best, 'utilisation')}).")
        for rule in point["rules"]:
            if rule in BASELINES:
                continue
            parts = [f"{name} {difference_text(*compare(point, rule, best, key))}"
                     for key, name in (("weighted_tardiness_s", "weighted tardiness"), ("wait_s_p95", "p95 wait"))]
            lines.append(f"  - {rule} against {best}: " + "; ".join(parts) + ".")
    lines += room(result)
    lines += goals(result)
    lines += ["", "## Sustained arrival rates", "",
              f"The highest rate at which the fleet delivered at least {100 * SUSTAINED_SHARE:.0f} % of the window's "
              "arrivals within the window (of the rates run).", "", "| map | vehicles | rule | sustained tasks/h |",
              "|---|---:|---|---:|"]
    for (shift, vehicles), points in group(result["points"]).items():
        for rule in points[0]["rules"]:
            rates = [p["rate"] for p in points if sustained(p["rules"], setup["hours"])[rule]]
            lines.append(f"| {shift} | {vehicles} | {rule} | {format_value(max(rates)) if rates else 'none'} |")
    lines += ["", "![mean and p95 wait against the arrival rate](shift_wait.png)", ""]
    for point in result["points"]:
        lines += [f"## {point['map']}, {point['vehicles']} vehicles, {format_value(point['rate'])} arrivals/h "
                  f"(load {point['load']:g})", "", "| rule | " + " | ".join(h for _, h in COLUMNS) + " |",
                  "|---" + "|---:" * len(COLUMNS) + "|"]
        lines += [f"| {rule} | " + " | ".join(stat(point, rule, key) for key, _ in COLUMNS) + " |"
                  for rule in point["rules"]]
        lines.append("")
    return "\n".join(lines)


def room(result: dict) -> list[str]:
    """Each point's hindsight check (at or below every online rule's mean p95 wait and weighted
    tardiness) and every rule's gap to hindsight: the paired difference rule - hindsight, its
    95 % interval and its share of the rule's mean."""
    points = [p for p in result["points"] if REFERENCE in p["rules"]]
    if not points:
        return []
    lines = ["", "## Room: the gap to hindsight", "",
             f"`{REFERENCE}` is a plan made knowing every arrival of the replication (OR-Tools routing, "
             f"{result['setup'].get('hindsight_seconds', 0):g} s a replication, warm-started from the point's best "
             "baseline; `wh_rl.fleet.hindsight`), executed in the same congested shift. It is a reference, not an "
             "online rule: no dispatcher knows the future. A rule's gap is its mean minus hindsight's, paired by "
             "replication (± the 95 % interval; the share is of the rule's mean).", "",
             "| map | vehicles | load | best baseline | hindsight at or below every rule | "
             + " | ".join(f"best's gap: {h}" for _, h in GAPS) + " |", "|---|---:|---:|---|---|" + "---:|" * len(GAPS)]
    for point in points:
        best = best_baseline(point)
        means = {rule: {key: float(np.mean([v for v in r["per_replication"][key] if v is not None] or [0.0]))
                        for key in ("wait_s_p95", "weighted_tardiness_s")} for rule, r in point["rules"].items()}
        above = [f"{rule} ({key.split('_s')[0].replace('_', ' ')})" for rule in means if rule != REFERENCE
                 for key in means[rule] if means[REFERENCE][key] > means[rule][key] + 1e-9]
        lines.append(f"| {point['map']} | {point['vehicles']} | {point['load']:g} | {best} | "
                     + ("yes" if not above else "no: above " + ", ".join(above)) + " | "
                     + " | ".join(gap_text(point, best, key) for key, _ in GAPS) + " |")
    for point in points:
        lines += ["", f"### {point['map']}, {point['vehicles']} vehicles, load {point['load']:g}: every rule's gap", "",
                  "| rule | " + " | ".join(h for _, h in GAPS) + " |", "|---" + "|---:" * len(GAPS) + "|"]
        lines += [f"| {rule} | " + " | ".join(gap_text(point, rule, key) for key, _ in GAPS) + " |"
                  for rule in point["rules"] if rule != REFERENCE]
    return lines


def gap_text(point: dict, rule: str, key: str) -> str:
    """``rule``'s paired gap to hindsight on ``key``: ``mean ± half-width (share of rule's mean)``."""
    mu, half, _ = compare(point, rule, REFERENCE, key)
    base = float(np.mean([v for v in point["rules"][rule]["per_replication"][key] if v is not None] or [0.0]))
    share = f" ({100 * mu / base:+.1f} %)" if abs(base) >= 1.0 else ""
    return f"{format_value(mu)} ± {format_value(half)}{share}"


def goals(result: dict, rule: str = "learned") -> list[str]:
    """The issue's goals for ``rule``: at every point where the best baseline's utilisation is
    at least ``GOAL_UTILISATION``, weighted tardiness and p95 wait ``GOAL_GAIN`` lower with the
    paired interval excluding zero; and a sustained rate at least the best baseline's."""
    points = [p for p in result["points"] if rule in p["rules"]]
    if not points:
        return []
    lines = ["", f"## Goals ({rule})", ""]
    for point in points:
        best = best_baseline(point)
        busy = interval(point["rules"][best]["per_replication"]["utilisation"])[0]
        if busy < GOAL_UTILISATION:
            continue
        verdicts = []
        for key, name in (("weighted_tardiness_s", "weighted tardiness"), ("wait_s_p95", "p95 wait")):
            mu, half, relative = compare(point, rule, best, key)
            if math.isnan(relative) and mu == 0:
                verdicts.append(f"{name}: no task late under either rule (nothing to reduce)")
                continue
            met = mu + half < 0 and relative <= -GOAL_GAIN
            verdicts.append(f"{name} {'met' if met else 'missed'} ({difference_text(mu, half, relative)})")
        lines.append(f"- {point['map']}, {point['vehicles']} vehicles, {format_value(point['rate'])}/h, utilisation "
                     f"{busy:.2f}, against {best}: " + "; ".join(verdicts) + ".")
    for (shift, vehicles), group_points in group(points).items():
        rates = {r: max([p["rate"] for p in group_points if sustained(p["rules"], result["setup"]["hours"])[r]],
                        default=0.0) for r in group_points[0]["rules"]}
        top = max(v for r, v in rates.items() if r in BASELINES)
        lines.append(f"- {shift}, {vehicles} vehicles: {rule} sustains {format_value(rates[rule])}/h, the best baseline "
                     f"{format_value(top)}/h ({'met' if rates[rule] >= top else 'missed'}).")
    return lines


def group(points: list[dict]) -> dict[tuple[str, int], list[dict]]:
    groups: dict[tuple[str, int], list[dict]] = {}
    for point in points:
        groups.setdefault((point["map"], point["vehicles"]), []).append(point)
    return groups


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group(result["points"])
    figure, axes = plt.subplots(2, len(groups), figsize=(4.8 * len(groups), 7.5), squeeze=False)
    for column, ((shift, vehicles), points) in enumerate(groups.items()):
        for row, (name, label) in enumerate((("wait_s_mean", "mean wait (s)"), ("wait_s_p95", "p95 wait (s)"))):
            ax = axes[row][column]
            for rule in points[0]["rules"]:
                ax.plot([p["rate"] for p in points], [interval(p["rules"][rule]["per_replication"][name])[0]
                                                      for p in points], marker="o", label=rule)
            ax.set(title=f"{shift}, {vehicles} vehicles", xlabel="arrivals per hour", ylabel=label, yscale="log")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    with atomic_output(path, "wb") as stream:
        figure.savefig(stream, format="png", dpi=100)


def parse(argv):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--maps", nargs="+", default=["paper", "warehouse"], help="shift options (conf/shift/)")
    parser.add_argument("--fleets", nargs="+", type=int, default=[3, 10, 20], help="fleet sizes on the first map")
    parser.add_argument("--other-fleets", nargs="+", type=int, default=[10], help="fleet sizes on the other maps")
    parser.add_argument("--loads", nargs="+", type=float, default=[0.5, 0.85, 0.95, 1.0], help="arrivals / capacity")
    parser.add_argument("--other-loads", nargs="+", type=float, default=[0.85, 0.95, 1.0],
                        help="loads on the other maps")
    parser.add_argument("--rules", nargs="+", default=[*BASELINES, "learned", REFERENCE],
                        help=f"rules scored ({REFERENCE}: the full-information reference, warm-started from each "
                             "point's best baseline)")
    parser.add_argument("--hindsight-seconds", type=float, default=5.0,
                        help="the hindsight solver's time a replication (shift.hindsight_seconds)")
    parser.add_argument("--dispatch-model", type=lambda p: str(absolute_path(p)), default=None,
                        help="the learned rule's model (default: shift.model's, models/dispatch.pt)")
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--replications", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overload", type=float, default=2000.0, help="arrivals/h for the capacity runs")
    parser.add_argument("--capacity-replications", type=int, default=3)
    parser.add_argument("--tune-from", type=float, default=0.85,
                        help="tune the weights at every load from this one up (lower loads take the lowest's)")
    parser.add_argument("--tune-trials", type=int, default=8)
    parser.add_argument("--tune-replications", type=int, default=5)
    parser.add_argument("--skip", nargs="*", default=[], help="points left out, as map:vehicles:load")
    parser.add_argument("--jobs", type=int, default=1, help="local processes (at most two on this project's machines)")
    parser.add_argument("--cluster", default=None,
                        help="a Dask scheduler's address (tcp://HOST:8786): run the jobs on its workers instead")
    parser.add_argument("--storage", default=None,
                        help="the Optuna storage of the tuning studies: an RDB URL (sqlite:///..., postgresql://...) "
                             "or a journal file path (default: <sweep>/optuna.journal)")
    parser.add_argument("--sweep", type=absolute_path, default=ROOT / "runs" / "compare_dispatch")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "docs" / "results")
    parser.add_argument("overrides", nargs="*", help="more wh_rl.simulate overrides for every job")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: give at least one process")
    if not (math.isfinite(args.hindsight_seconds) and 0 < args.hindsight_seconds <= 3600):
        parser.error(f"--hindsight-seconds {args.hindsight_seconds:g}: give the solver's seconds a replication, "
                     "in (0, 3600]")
    args.fleets_by_map = {shift: args.fleets if i == 0 else args.other_fleets for i, shift in enumerate(args.maps)}
    args.loads_by_map = {shift: args.loads if i == 0 else args.other_loads for i, shift in enumerate(args.maps)}
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    if not set(args.rules) & set(BASELINES):
        print(f"compare_dispatch: --rules {' '.join(args.rules)}: name at least one baseline to compare with "
              f"({', '.join(BASELINES)})", file=sys.stderr)
        return 1
    if args.out.exists() and not args.out.is_dir():
        print(f"compare_dispatch: --out {args.out} is a file; it names the folder for shift.md, shift.json and the plot",
              file=sys.stderr)
        return 1
    try:  # every input checked once before hours of work
        for shift in args.maps:
            for rule in args.rules:
                prepare(compose(base_overrides(args, shift, max(args.fleets_by_map[shift]), 60.0, args.seed, 1)
                                + rule_overrides(rule, {}, args.dispatch_model)))
    except UserError as err:
        print(f"compare_dispatch: {err}", file=sys.stderr)
        return 1
    try:
        if args.cluster is not None:
            check_cluster(args.cluster)
        args.storage = optuna_storage(args.storage, args.sweep / "optuna.journal")
    except (OSError, ValueError) as err:
        print(f"compare_dispatch: {err}", file=sys.stderr)
        return 1
    started = time.monotonic()
    JOBS.update(count=0, reused=0, started=started)
    capacity = capacities(args)
    print(f"compare_dispatch: capacities {capacity}", file=sys.stderr, flush=True)
    points = [{"map": shift, "vehicles": vehicles, "load": load, "rate": round(load * capacity[shift, vehicles], 1)}
              for shift in args.maps for vehicles in args.fleets_by_map[shift] for load in args.loads_by_map[shift]
              if f"{shift}:{vehicles}:{load:g}" not in args.skip]
    tune_at = {}  # (map, fleet, load) -> the load whose tuned weights it takes
    for shift, vehicles in {(p["map"], p["vehicles"]) for p in points}:
        loads = [p["load"] for p in points if (p["map"], p["vehicles"]) == (shift, vehicles)]
        tune_loads = [load for load in loads if load >= args.tune_from] or [max(loads)]
        for load in loads:
            tune_at[shift, vehicles, load] = min(tune_loads, key=lambda tuned_at: (abs(tuned_at - load), tuned_at))
    by_load = tune(args, sorted({(s, v, load, load * capacity[s, v]) for (s, v, _), load in tune_at.items()}))
    tuned = [{"map": s, "vehicles": v, "load": load, "rules": weights} for (s, v, load), weights in by_load.items()]
    online = [rule for rule in args.rules if rule != REFERENCE]
    jobs = []
    for point in points:
        point["weights"] = by_load[point["map"], point["vehicles"], tune_at[point["map"], point["vehicles"], point["load"]]]
        jobs += [point_overrides(args, point) + rule_overrides(rule, point["weights"].get(rule, {}), args.dispatch_model)
                 for rule in online]
    scored = iter(figures_of(args, jobs))
    for point in points:
        point["rules"] = {rule: {"params": point["weights"].get(rule, {}), "per_replication": per_replication(next(scored))}
                          for rule in online}
    if REFERENCE in args.rules:
        jobs = [point_overrides(args, point) + hindsight_overrides(args, point) for point in points]
        for point, figures in zip(points, figures_of(args, jobs)):
            best = best_baseline(point)
            point["rules"][REFERENCE] = {"params": {"start": best, **point["weights"].get(best, {}),
                                                    "seconds": args.hindsight_seconds},
                                         "per_replication": per_replication(figures)}
    for point in points:
        del point["weights"]
    arguments = " ".join(sys.argv[1:] if argv is None else map(str, argv))
    setup = {"arguments": arguments, "maps": args.maps, "hours": args.hours, "replications": args.replications,
             "seed": args.seed, "jobs": args.jobs, "cluster": args.cluster is not None,
             "hindsight_seconds": args.hindsight_seconds, "minutes": (time.monotonic() - started) / 60,
             "job_count": JOBS["count"], "reused": JOBS["reused"],
             "provenance": provenance(), "overrides": args.overrides}
    result = {"setup": setup,
              "capacity": [{"map": s, "vehicles": v, "tasks_per_hour": c} for (s, v), c in capacity.items()],
              "tuned": tuned, "points": points}
    write_text(args.out / "shift.json", json.dumps(result, indent=1, allow_nan=False) + "\n")
    write_text(args.out / "shift.md", markdown(result))
    plot(result, args.out / "shift_wait.png")
    print(f"compare_dispatch: wrote shift.md, shift.json and shift_wait.png to {shown(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
