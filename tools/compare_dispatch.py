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
   made knowing every arrival, executed in the same congested shift, per replication the best of
   it and the runs of that point's front baselines (those no other beats on both figures), each
   with its weights, the best of which warm-starts the solver, then up to ``--hindsight-evaluations``
   more executed plans a replication toward those baselines' lowest p95 wait and lowest weighted
   tardiness at once. The study's row then takes one executed plan a replication (of the job's
   front and every baseline's run on that stream) chosen across the point's replications at
   once, its mean p95 wait and weighted tardiness at most ``t`` times the lowest of any baseline's,
   ``t`` least (``wh_rl.study.hindsight_choice``). A reference, not an online rule, and made of the
   baselines' runs, not the learned dispatcher's: each rule's gap to it (paired, per replication) is
   the room a dispatcher has there (a learned dispatcher may go below it: it is not a bound).
6. **Ablation** (where ``learned`` is scored): at every point the learned dispatcher's stages on the same
   streams (``wh_rl.study.dispatch.ABLATION``): the policy's cost at the search's start, with the searched
   parameters, and with the learned value; each stage against the one before, paired.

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
import json
import math
import sys
import time
from pathlib import Path

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import absolute_path
from wh_rl.common.engine import check_cluster, optuna_storage
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.config.fleet import MAX_HINDSIGHT_EVALUATIONS
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.study.dispatch import (
    BASELINES,
    JOBS,
    KEPT,
    REFERENCE,
    ablation,
    base_overrides,
    capacities,
    figures_of,
    front,
    hindsight_overrides,
    per_replication,
    point_overrides,
    rows,
    rule_overrides,
    tune,
)
from wh_rl.study.dispatch_report import markdown, plot
from wh_rl.study.hindsight_choice import hindsight_row

ROOT = Path(__file__).resolve().parents[1]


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
    parser.add_argument("--hindsight-evaluations", type=int, default=24,
                        help="executed plans a replication the hindsight search may try beyond its candidates "
                             "(shift.hindsight_evaluations; 0: none)")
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
    args.tool = "compare_dispatch"
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: give at least one process")
    if not (math.isfinite(args.hindsight_seconds) and 0 < args.hindsight_seconds <= 3600):
        parser.error(f"--hindsight-seconds {args.hindsight_seconds:g}: give the solver's seconds a replication, "
                     "in (0, 3600]")
    if not 0 <= args.hindsight_evaluations <= MAX_HINDSIGHT_EVALUATIONS:
        parser.error(f"--hindsight-evaluations {args.hindsight_evaluations}: give the executed plans a replication, "
                     f"in [0, {MAX_HINDSIGHT_EVALUATIONS}]")
    args.fleets_by_map = {shift: args.fleets if i == 0 else args.other_fleets for i, shift in enumerate(args.maps)}
    args.loads_by_map = {shift: args.loads if i == 0 else args.other_loads for i, shift in enumerate(args.maps)}
    return args


def learned_budget(dispatch_model: str | None) -> dict:
    """What the learned rule's model was trained with (``wh_rl.train_dispatch``'s keys that set its budget and
    objective), for the report beside the baselines' tuning budget."""
    from types import SimpleNamespace

    from wh_rl.fleet.learned import load_model

    model = load_model(SimpleNamespace(model=dispatch_model))
    config = model.get("config", {})
    return {"model": str(shown(Path(model["path"]))), "scenarios": len(model["scenarios"]),
            **{key: config[key] for key in LEARNED_BUDGET if key in config}}


LEARNED_BUDGET = ("trials", "replications", "validation_replications", "top", "across_loads", "tardiness_weight",
                  "terms", "baseline_trials", "baseline_replications", "imitation_epochs", "hindsight_seconds",
                  "value_rounds", "value_weights", "value_validation_replications")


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
    except (UserError, OSError) as err:  # OSError: Hydra's missing config option (an unknown --maps name)
        print(f"compare_dispatch: {str(err).splitlines()[0]}", file=sys.stderr)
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
    if "learned" in online:
        ablation(args, points)
    if REFERENCE in args.rules:
        jobs = [point_overrides(args, point) + hindsight_overrides(args, point) for point in points]
        for point, figures in zip(points, figures_of(args, jobs)):
            starts = {rule: point["weights"].get(rule, {}) for rule in front(point)}
            # the baselines' runs only: the reference the learned dispatcher is judged against is not made of its runs
            runs = {rule: rows(point["rules"][rule]["per_replication"]) for rule in online if rule in BASELINES}
            row = hindsight_row(figures, runs, KEPT)
            point["rules"][REFERENCE] = {"params": {"starts": starts, "seconds": args.hindsight_seconds,
                                                    "evaluations": args.hindsight_evaluations,
                                                    "chosen": row["chosen"], "t": row["t"],
                                                    "front_plans": row["front_plans"]},
                                         "per_replication": row["per_replication"]}
    for point in points:
        del point["weights"]
    arguments = " ".join(sys.argv[1:] if argv is None else map(str, argv))
    setup = {"arguments": arguments, "maps": args.maps, "hours": args.hours, "replications": args.replications,
             "seed": args.seed, "jobs": args.jobs, "cluster": args.cluster is not None,
             "hindsight_seconds": args.hindsight_seconds, "hindsight_evaluations": args.hindsight_evaluations,
             "minutes": (time.monotonic() - started) / 60,
             "job_count": JOBS["count"], "reused": JOBS["reused"],
             "provenance": provenance(), "overrides": args.overrides,
             "tuning": {"sampler": "TPE", "trials": args.tune_trials, "replications": args.tune_replications}}
    if "learned" in online:
        setup["learned"] = learned_budget(args.dispatch_model)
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
