"""Fit ``shift.rule=policy``'s learned value of each vehicle's post-decision state for one shift, in rounds, and
choose its weight on validation streams (``wh_rl.study.value_fit``, ``wh_rl.fleet.value``).

Each round: the policy (the positional overrides, with the value kept so far) runs on ``--replications``
training streams (``--seed + 1000``, as the study tunes); TD(λ) with γ^Δt (``--gamma-per-s``, ``--lmbda``) fits V
to each vehicle's post-decision states, warm-started from the last round's V; the policy with V at each
``--weights`` θ runs on ``--validation-replications`` validation streams (``--seed + 2000``, apart from training
and from the study's held-out ``--seed``). A round is kept only if its best θ's validation objective (the
study's: mean p95 wait plus weighted tardiness) is below the best so far, the policy alone (θ = 0) first.
Validation jobs run on ``--jobs`` local processes or a Dask ``--cluster``, kept under ``--sweep``; each round's
model is kept there too, named by what it was fit on, and a rerun reads it back
(``wh_rl.study.value_fit.fit_value``, which ``python -m wh_rl.train_dispatch`` runs after each scenario's
search). Writes ``--model`` (the kept value; none where no round beat the policy alone) and ``--out`` (JSON:
each round's TD losses and validation objective by θ, the kept round and θ, and the paired difference of the
shipped policy against the policy alone on validation and on ``--test-replications`` of the study's held-out
streams, ``--seed``: the same streams as ``tools/compare_dispatch.py`` scores, so that the policy alone there is
the study's tuned rule where the overrides give its weights).

    tools/run python tools/fit_dispatch_value.py --jobs 2 --map paper --vehicles 3 --rate 281 \\
        shift.urgency_weight_s=1097.6 shift.horizon_s=85.8
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import absolute_path
from wh_rl.common.engine import check_cluster
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.study.dispatch import (
    TRAINING_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    add_point_arguments,
    base_overrides,
    figures_of,
    objective,
    paired,
)
from wh_rl.study.dispatch import per_replication as kept_figures
from wh_rl.study.value_fit import fit_value, value_overrides

ROOT = Path(__file__).resolve().parents[1]


def against_alone(alone: list[dict], with_value: list[dict]) -> dict:
    """The paired difference (with the value - alone) of the goal figures, per replication; relative None where 0/0."""
    return paired({"rules": {"alone": {"per_replication": kept_figures(alone)},
                             "with_value": {"per_replication": kept_figures(with_value)}}}, "with_value", "alone")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fit_dispatch_value.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_point_arguments(parser)
    parser.add_argument("--rounds", type=int, default=2, help="rounds of fitting V on the policy's own shifts")
    parser.add_argument("--replications", type=int, default=10, help="training streams a round")
    parser.add_argument("--validation-replications", type=int, default=10)
    parser.add_argument("--test-replications", type=int, default=30, help="held-out streams (the study's) scored")
    parser.add_argument("--weights", type=float, nargs="+", default=[0.03, 0.1, 0.3, 1.0, 3.0],
                        help="the value's weights θ (seconds a unit of V) tried on validation")
    parser.add_argument("--gamma-per-s", type=float, default=0.999, help="the discount a second between decisions")
    parser.add_argument("--lmbda", type=float, default=0.9, help="TD(λ)'s λ")
    parser.add_argument("--fit-rounds", type=int, default=30, help="target refreshes of TD(λ) a round")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="local processes")
    parser.add_argument("--cluster", default=None, help="a Dask scheduler's address (tcp://HOST:8786)")
    parser.add_argument("--sweep", type=absolute_path, default=ROOT / "runs" / "fit_dispatch_value")
    parser.add_argument("--model", type=absolute_path, default=ROOT / "runs" / "fit_dispatch_value" / "value.pt")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "runs" / "fit_dispatch_value" / "fit.json")
    parser.add_argument("overrides", nargs="*", help="the policy: shift.* overrides beside shift.rule=policy")
    args = parser.parse_args(argv)
    for flag in ("vehicles", "rounds", "replications", "validation_replications", "test_replications", "fit_rounds",
                 "jobs"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} {getattr(args, flag)}: must be at least 1")
    if not 0 < args.gamma_per_s <= 1:
        parser.error(f"--gamma-per-s {args.gamma_per_s:g}: must lie in (0, 1]")
    if not 0 <= args.lmbda <= 1:
        parser.error(f"--lmbda {args.lmbda:g}: must lie in [0, 1]")
    if not all(math.isfinite(w) and w > 0 for w in args.weights):
        parser.error(f"--weights {' '.join(f'{w:g}' for w in args.weights)}: give positive seconds a unit of V")
    study_args = SimpleNamespace(tool="fit_dispatch_value", hours=args.hours, overrides=[], sweep=args.sweep,
                                 jobs=args.jobs, cluster=args.cluster)
    policy = ["shift.rule=policy", *args.overrides]
    training = base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed + TRAINING_SEED_OFFSET,
                              args.replications) + policy
    validation = base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed + VALIDATION_SEED_OFFSET,
                                args.validation_replications) + policy
    try:
        prepare(compose(training))
        if args.cluster is not None:
            check_cluster(args.cluster)
    except (UserError, OSError, ValueError) as err:  # OSError: also Hydra's missing config option
        print(f"fit_dispatch_value: {str(err).splitlines()[0]}", file=sys.stderr)
        return 1
    started = time.monotonic()
    fitted = fit_value(study_args, training, validation, objective, rounds=args.rounds, weights=args.weights,
                       gamma_per_s=args.gamma_per_s, lmbda=args.lmbda, fit_rounds=args.fit_rounds, seed=args.seed)
    alone, kept, rounds = fitted["alone"], fitted["kept"], fitted["rounds"]
    if kept["model"] is not None:
        args.model.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(kept["model"], args.model)
    test = base_overrides(study_args, args.map, args.vehicles, args.rate, args.seed, args.test_replications) + policy
    tested = figures_of(study_args, [test, test + value_overrides(kept["model"], kept["weight_s"])])
    result = {"setup": {"map": args.map, "vehicles": args.vehicles, "rate": args.rate, "hours": args.hours,
                        "policy": policy, "replications": args.replications,
                        "validation_replications": args.validation_replications, "weights": args.weights,
                        "gamma_per_s": args.gamma_per_s, "lmbda": args.lmbda, "fit_rounds": args.fit_rounds,
                        "minutes": (time.monotonic() - started) / 60, "provenance": provenance()},
              "alone_objective": objective(alone), "rounds": rounds,
              "kept": {k: kept[k] for k in ("round", "weight_s", "objective")},
              "model": str(shown(args.model)) if kept["model"] is not None else None,
              "validation": against_alone(alone, kept["figures"]),
              "held_out": {"alone_objective": objective(tested[0]), "objective": objective(tested[1]),
                           **against_alone(*tested)}}
    write_text(args.out, json.dumps(result, indent=1, allow_nan=False) + "\n")
    print(f"fit_dispatch_value: wrote {shown(args.out)}" + (f" and {shown(args.model)}" if kept["model"] else
                                                            " (no round beat the policy alone: no model)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
