"""Policy search for one shift: ``shift.rule=policy``'s parameters fitted by CMA-ES on training streams,
``rolling_horizon``'s own two searched with the same budget (trials x replications) on the same streams,
and the best few of each scored on validation streams, apart from both, which pick what ships.

Streams: training ``--seed + 1000`` (as the study tunes), validation ``--seed + 2000``, never the study's
held-out ``--seed``. The objective is the study's (``wh_rl.study.dispatch.objective``: mean p95 wait plus
weighted tardiness). Jobs run on ``--jobs`` local processes or a Dask ``--cluster``, kept under ``--sweep``;
the CMA-ES studies live in ``--storage`` (default a journal file in the sweep folder), so a stopped search
goes on. Writes ``--out`` (JSON: the budgets, each search's best and validated parameters, the validation
figures and the paired difference against the tuned baseline).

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
    TRAINING_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    add_point_arguments,
    base_overrides,
    figures_of,
    job_key,
    objective,
    paired,
)
from wh_rl.study.dispatch import per_replication as kept_figures
from wh_rl.study.policy_search import POLICY_SPACE, ROLLING_HORIZON_SPACE, cma_search

ROOT = Path(__file__).resolve().parents[1]
SEARCHES = {"policy": POLICY_SPACE, "rolling_horizon": ROLLING_HORIZON_SPACE}
START = {"urgency_weight_s": 1000.0, "horizon_s": 80.0, "age_weight": 0.0, "policy.loaded_weight": 0.0,
         "policy.slack_weight_s": 0.0, "policy.slack_scale_s": 300.0, "policy.next_weight": 0.0,
         "policy.traffic_weight_s": 0.0}
"""Where both searches start: rolling horizon at the study's usual weights, the policy's own terms off."""


def overrides(rule: str, params: dict) -> list[str]:
    return [f"shift.rule={rule}", *(f"shift.{key}={value:.6g}" for key, value in params.items())]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_point_arguments(parser)
    parser.add_argument("--trials", type=int, default=40, help="trials of each search")
    parser.add_argument("--batch", type=int, default=8, help="trials asked at a time (a CMA-ES generation)")
    parser.add_argument("--replications", type=int, default=6, help="training streams a trial")
    parser.add_argument("--validation-replications", type=int, default=10)
    parser.add_argument("--top", type=int, default=3, help="best trials of each search scored on validation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="local processes")
    parser.add_argument("--cluster", default=None, help="a Dask scheduler's address (tcp://HOST:8786)")
    parser.add_argument("--storage", default=None, help="Optuna storage (default: <sweep>/optuna.journal)")
    parser.add_argument("--sweep", type=absolute_path, default=ROOT / "runs" / "search_policy")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "runs" / "search_policy" / "search.json")
    args = parser.parse_args(argv)
    for flag in ("vehicles", "trials", "batch", "replications", "validation_replications", "top", "jobs"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} {getattr(args, flag)}: must be at least 1")
    study_args = SimpleNamespace(tool="search_policy", hours=args.hours, overrides=[], sweep=args.sweep,
                                 jobs=args.jobs, cluster=args.cluster)
    training = base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed + TRAINING_SEED_OFFSET,
                              args.replications)
    validation = base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed + VALIDATION_SEED_OFFSET,
                                args.validation_replications)
    try:
        for rule in SEARCHES:
            prepare(compose(training + overrides(rule, {})))
        if args.cluster is not None:
            check_cluster(args.cluster)
        storage = optuna_storage(args.storage, args.sweep / "optuna.journal")
    except (UserError, OSError, ValueError) as err:  # OSError: also Hydra's missing config option
        print(f"search_policy: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1
    started = time.monotonic()
    result = {"setup": {"map": args.map, "vehicles": args.vehicles, "rate": args.rate, "hours": args.hours,
                        "budget": {"trials": args.trials, "replications": args.replications},
                        "validation_replications": args.validation_replications, "provenance": provenance()},
              "searches": {}}
    for rule, space in SEARCHES.items():
        def evaluate(params: list[dict], rule=rule) -> list[float]:
            return [objective(f) for f in figures_of(study_args, [training + overrides(rule, p) for p in params])]

        name = f"search_policy:{rule}:" + job_key(training)
        study = cma_search(evaluate, space, args.trials, args.batch, storage=storage, name=name, seed=args.seed,
                           start={key: START[key] for key in space})
        best = sorted((t for t in study.trials if t.value is not None), key=lambda t: t.value)[:args.top]
        scored = figures_of(study_args, [validation + overrides(rule, t.params) for t in best])
        chosen = min(range(len(best)), key=lambda i: objective(scored[i]))
        result["searches"][rule] = {"training_best": {"params": study.best_params, "objective": study.best_value},
                                    "shipped": {"params": best[chosen].params, "validation_objective":
                                                objective(scored[chosen]),
                                                "per_replication": kept_figures(scored[chosen])}}
        print(f"search_policy: {rule}: validated objective {objective(scored[chosen]):.1f} s "
              f"({(time.monotonic() - started) / 60:.1f} min)", file=sys.stderr, flush=True)
    point = {"rules": {rule: r["shipped"] for rule, r in result["searches"].items()}}
    result["policy_against_rolling_horizon"] = paired(point, "policy", "rolling_horizon")  # on the validation streams
    result["setup"]["minutes"] = (time.monotonic() - started) / 60
    write_text(args.out, json.dumps(result, indent=1, allow_nan=False) + "\n")
    print(f"search_policy: wrote {shown(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
