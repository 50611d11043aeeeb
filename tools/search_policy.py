"""Policy search for one shift: ``shift.rule=policy``'s parameters fitted by CMA-ES on training streams, each
tuned baseline's own (``rolling_horizon``: λ and horizon; ``hungarian_urgency``: λ) searched with the same
budget (trials x replications) on the same streams, the best few of each and its start scored on validation
streams, apart from all, which pick what ships; then what ships, with the untuned baselines, on the study's held-out streams.

Streams: training ``--seed + 1000`` (as the study tunes), validation ``--seed + 2000``, held out ``--seed``
(the study's, ``--held-out-replications`` of them: with the study's ``--sweep`` its untuned baselines' jobs are
reused). The objective is ``wh_rl.study.dispatch.objective``: mean p95 wait plus ``--tardiness-weight``
times mean weighted tardiness, the same for every search. The policy searches ``--terms`` (by default the
assignment's own weights, λ, horizon and age, and the ATCS slack pressure); its other terms stay off. Jobs run
on ``--jobs`` local processes or a Dask ``--cluster``, kept under ``--sweep``; the CMA-ES studies live in
``--storage`` (default a journal file in the sweep folder), so a stopped search goes on. Writes ``--out``
(JSON: the budgets, each search's best and validated parameters, the validation figures, the held-out figures
and the policy's paired difference against every baseline) and prints the held-out table.

    tools/run python tools/search_policy.py --jobs 2 --map paper --vehicles 3 --rate 281
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import absolute_path
from wh_rl.common.engine import check_cluster, optuna_storage
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.study.dispatch import (
    BASELINES,
    REFERENCE,
    TRAINING_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    add_point_arguments,
    base_overrides,
    best_baseline,
    figures_of,
    goal_check,
    mean_of,
    paired,
    rows,
    rule_overrides,
)
from wh_rl.study.dispatch import per_replication as kept_figures
from wh_rl.study.policy_search import (
    HUNGARIAN_URGENCY_SPACE,
    POLICY_SPACE,
    ROLLING_HORIZON_SPACE,
    TARDINESS_WEIGHT,
    TERMS,
    policy_space,
    search_rule,
)

ROOT = Path(__file__).resolve().parents[1]
BASELINE_SEARCHES = {"rolling_horizon": ROLLING_HORIZON_SPACE, "hungarian_urgency": HUNGARIAN_URGENCY_SPACE}
UNTUNED = [rule for rule in BASELINES if rule not in BASELINE_SEARCHES]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_point_arguments(parser)
    parser.add_argument("--terms", nargs="+", default=TERMS, choices=list(POLICY_SPACE),
                        help="the policy's parameters searched (the others stay off)")
    parser.add_argument("--tardiness-weight", type=float, default=TARDINESS_WEIGHT,
                        help="seconds of the objective a second of mean weighted tardiness costs (p95's is 1)")
    parser.add_argument("--trials", type=int, default=40, help="trials of each search")
    parser.add_argument("--batch", type=int, default=8, help="trials asked at a time (a CMA-ES generation)")
    parser.add_argument("--replications", type=int, default=6, help="training streams a trial")
    parser.add_argument("--validation-replications", type=int, default=10)
    parser.add_argument("--held-out-replications", type=int, default=30, help="the study's streams (0: none)")
    parser.add_argument("--top", type=int, default=3, help="best trials of each search scored on validation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="local processes")
    parser.add_argument("--cluster", default=None, help="a Dask scheduler's address (tcp://HOST:8786)")
    parser.add_argument("--storage", default=None, help="Optuna storage (default: <sweep>/optuna.journal)")
    parser.add_argument("--study", type=absolute_path, default=ROOT / "docs" / "results" / "shift.json",
                        help="the study's report: at its point on the same held-out streams, hindsight's figures "
                             "give the goal check (no such point: none)")
    parser.add_argument("--sweep", type=absolute_path, default=ROOT / "runs" / "search_policy")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "runs" / "search_policy" / "search.json")
    args = parser.parse_args(argv)
    for flag in ("vehicles", "trials", "batch", "replications", "validation_replications", "top", "jobs"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} {getattr(args, flag)}: must be at least 1")
    if args.tardiness_weight < 0:
        parser.error(f"--tardiness-weight {args.tardiness_weight}: must be at least 0")
    if args.held_out_replications < 0:
        parser.error(f"--held-out-replications {args.held_out_replications}: must be at least 0")
    study_args = SimpleNamespace(tool="search_policy", hours=args.hours, overrides=[], sweep=args.sweep,
                                 jobs=args.jobs, cluster=args.cluster)

    def streams(offset: int, replications: int) -> list[str]:
        return base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed + offset, replications)

    training, validation = streams(TRAINING_SEED_OFFSET, args.replications), \
        streams(VALIDATION_SEED_OFFSET, args.validation_replications)
    space, off = policy_space(args.terms)
    searches, fixed = {"policy": space, **BASELINE_SEARCHES}, {"policy": off}
    try:
        for rule in searches:
            prepare(compose(training + rule_overrides(rule, {})))
        if args.cluster is not None:
            check_cluster(args.cluster)
        storage = optuna_storage(args.storage, args.sweep / "optuna.journal")
    except (UserError, OSError, ValueError) as err:  # OSError: also Hydra's missing config option
        print(f"search_policy: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1
    started = time.monotonic()
    result = {"setup": {"map": args.map, "vehicles": args.vehicles, "rate": args.rate, "hours": args.hours,
                        "terms": args.terms, "tardiness_weight": args.tardiness_weight,
                        "budget": {"trials": args.trials, "replications": args.replications},
                        "validation_replications": args.validation_replications,
                        "held_out_replications": args.held_out_replications, "provenance": provenance()},
              "searches": {}}
    for rule, space in searches.items():
        result["searches"][rule] = search_rule(study_args, rule, space, fixed.get(rule, {}), training, validation,
                                               trials=args.trials, batch=args.batch, top=args.top, storage=storage,
                                               seed=args.seed, tardiness_weight=args.tardiness_weight,
                                               candidates={"start": {}})  # which the best few may leave out
        print(f"search_policy: {rule}: validated objective {result['searches'][rule]['shipped']['validation_objective']:.1f}"
              f" s ({(time.monotonic() - started) / 60:.1f} min)", file=sys.stderr, flush=True)
    point = {"rules": {rule: r["shipped"] for rule, r in result["searches"].items()}}
    result["validation_against"] = {rule: paired(point, "policy", rule) for rule in BASELINE_SEARCHES}
    if args.held_out_replications:
        result["held_out"] = held_out(study_args, streams(0, args.held_out_replications), result["searches"])
        print(held_out_table(result["held_out"]))
        reference = study_point(args)
        if reference is not None:
            rules = {**result["held_out"]["per_replication"], REFERENCE: reference["rules"][REFERENCE]["per_replication"]}
            result["held_out"]["goal"] = goal_check({"rules": {r: {"per_replication": f} for r, f in rules.items()}},
                                                    "policy", reference["load"])
            print(goal_line(result["held_out"]["goal"], reference["load"]))
    result["setup"]["minutes"] = (time.monotonic() - started) / 60
    write_text(args.out, json.dumps(result, indent=1, allow_nan=False) + "\n")
    print(f"search_policy: wrote {shown(args.out)}")
    return 0


def held_out(study_args, streams: list[str], searches: dict) -> dict:
    """What each search ships and every untuned baseline on the held-out streams, the best baseline (the
    study's choice: lowest weighted tardiness, then p95 wait) and the policy's paired difference against each."""
    rules = {rule: rule_overrides(rule, search["shipped"]["params"]) for rule, search in searches.items()}
    rules.update({rule: rule_overrides(rule, {}) for rule in UNTUNED})
    figures = figures_of(study_args, [streams + job for job in rules.values()])
    point = {"rules": {rule: {"per_replication": kept_figures(f)} for rule, f in zip(rules, figures)}}
    return {"per_replication": {rule: r["per_replication"] for rule, r in point["rules"].items()},
            "best_baseline": best_baseline(point),
            "policy_against": {rule: paired(point, "policy", rule) for rule in rules if rule != "policy"}}


def study_point(args) -> dict | None:
    """The point of the study's report (``--study``) at this map, fleet and rate, on the same held-out streams
    (seed, replications, hours), with a hindsight row; None where there is none."""
    if not args.study.is_file():
        return None
    study = json.loads(args.study.read_text())
    setup = study.get("setup", {})
    if (setup.get("seed"), setup.get("replications"), setup.get("hours")) != \
            (args.seed, args.held_out_replications, args.hours):
        return None
    return next((p for p in study.get("points", []) if (p["map"], p["vehicles"]) == (args.map, args.vehicles)
                 and abs(p["rate"] - args.rate) < 1e-6 and REFERENCE in p["rules"]), None)


def goal_line(goal: dict, load: float) -> str:
    figures = "; ".join(f"{name} {goal[key]['mean']:+.2f} ± {goal[key]['half_width']:.2f} "
                        f"({'met' if goal[key]['met'] else 'missed'})"
                        for key, name in (("wait_s_p95", "p95 wait"), ("weighted_tardiness_s", "weighted tardiness")))
    return (f"search_policy: goal at load {load:g} against {goal['best_baseline']} (needs "
            f"{100 * goal['needed']:.1f} % lower p95): {'met' if goal['met'] else 'missed'}; {figures}")


def held_out_table(result: dict) -> str:
    """The held-out figures as a Markdown table: each rule's means and the policy's paired difference."""
    lines = ["| rule | p95 wait s | weighted tardiness s | policy − rule: p95 | weighted tardiness |",
             "|---|---:|---:|---:|---:|"]
    for rule, columns in result["per_replication"].items():
        figures = rows(columns)
        against = result["policy_against"].get(rule)
        diff = " | ".join(f"{against[key]['mean']:+.2f} ± {against[key]['half_width']:.2f}"
                          for key in ("wait_s_p95", "weighted_tardiness_s")) if against else "— | —"
        best = " (best baseline)" if rule == result["best_baseline"] else ""
        lines.append(f"| {rule}{best} | {mean_of(figures, 'wait_s_p95'):.1f} | "
                     f"{mean_of(figures, 'weighted_tardiness_s'):.3f} | {diff} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
