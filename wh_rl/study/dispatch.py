"""The dispatch study (``tools/compare_dispatch.py``): its jobs (a ``wh_rl.simulate`` config each, kept in the
sweep folder the moment it finishes), the capacities, the tuning of the baselines' weights (Optuna studies in a
storage), the overrides of each scored point and of its hindsight reference, and the statistics (means, 95 %
t intervals, paired differences). ``args`` is the tool's parsed command line; the report is
``wh_rl.study.dispatch_report``."""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from wh_rl.common.atomic import write_text
from wh_rl.common.engine import run_jobs
from wh_rl.fleet.simulation import compose, prepare, run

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
VALIDATION_SEED_OFFSET = 2000
"""Streams ``seed + 1000`` train (tuning, searches, fits), ``seed + 2000`` validate (what ships), ``seed`` is held out."""
GOAL_LOAD, GOAL_GAIN, TARDINESS_FLOOR_S, CONFIDENCE = 0.95, 0.10, 1.0, 0.95
"""The learned dispatcher's goal (issue 49): at loads of 0.95 and more its p95 wait below the best baseline's, the
interval excluding zero, by ``GOAL_GAIN`` or half the best baseline's gap to hindsight, whichever is smaller, and
its weighted tardiness not higher (the interval's upper end at most 0, or both means under ``TARDINESS_FLOOR_S``);
at lower loads no worse on either figure. Paired ``CONFIDENCE`` intervals, Bonferroni over the baselines."""
SUSTAINED_SHARE = 0.9
"""A rule sustains a rate when its fleet delivers at least this share of the window's arrivals within the window."""


JOBS = {"count": 0, "reused": 0, "started": time.monotonic()}
"""This run's jobs, and how many of them an earlier run had finished."""


MODEL_KEYS = ("shift.model=", "shift.policy.value_model=")
"""The overrides that name a model file, whose content is part of a job's key."""


def job_key(overrides: list[str]) -> str:
    """A job's name in the sweep: its overrides and the content of the model file it names, or of the default
    one ``shift.rule=learned`` reads without ``shift.model`` (a retrained model is a new job)."""
    from types import SimpleNamespace

    from wh_rl.fleet.learned import model_path

    parts = sorted(overrides)
    files = [Path(o.split("=", 1)[1]) for o in overrides if o.startswith(MODEL_KEYS)]
    if "shift.rule=learned" in overrides and not any(o.startswith(MODEL_KEYS[0]) for o in overrides):
        files.append(model_path(SimpleNamespace(model=None)))
    parts += [hashlib.sha256(path.read_bytes()).hexdigest() for path in files if path.is_file()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def simulate(overrides: list[str]) -> list[dict]:
    """Every replication's figures of the shift the overrides describe (``conf/simulate.yaml``)."""
    cfg = compose(overrides)
    return run(prepare(cfg))[1]


def figures_of(args, jobs: list[list[str]]) -> list[list[dict]]:
    """Each job's figures: from ``sweep/jobs`` where it ran before, else run on the engine
    (``--jobs`` processes or ``--cluster``; a job asked for twice in one batch runs once), each
    kept as soon as it finishes, with a progress line naming ``args.tool``."""
    paths = [args.sweep / "jobs" / f"{job_key(overrides)}.json" for overrides in jobs]
    todo: dict[Path, list[str]] = {}
    for path, overrides in zip(paths, jobs):
        JOBS["count"] += 1
        if path.is_file():
            JOBS["reused"] += 1
        else:
            todo.setdefault(path, overrides)
    pending, fresh = list(todo.items()), {}
    for n, (k, figures) in enumerate(run_jobs(simulate, [o for _, o in pending], args.jobs, args.cluster), 1):
        path, overrides = pending[k]
        write_text(path, json.dumps({"overrides": overrides, "figures": figures}, allow_nan=False) + "\n")
        fresh[path] = figures
        print(f"{args.tool}: {n}/{len(pending)} jobs of this batch done "
              f"({(time.monotonic() - JOBS['started']) / 60:.1f} min)", file=sys.stderr, flush=True)
    return [fresh[path] if path in fresh else json.loads(path.read_text())["figures"] for path in paths]


def add_point_arguments(parser) -> None:
    """The one-point tools' shift: ``--map``, ``--vehicles``, ``--rate`` (arrivals an hour) and ``--hours``
    (``base_overrides`` reads them), at the paper map with 3 vehicles at load 1.0 unless given."""
    parser.add_argument("--map", default="paper", help="a shift option (conf/shift/)")
    parser.add_argument("--vehicles", type=int, default=3)
    parser.add_argument("--rate", type=float, default=281.0, help="arrivals an hour")
    parser.add_argument("--hours", type=float, default=1.0)


def base_overrides(args, shift: str, vehicles: int, rate: float, seed: int, replications: int) -> list[str]:
    return [f"shift={shift}", f"shift.vehicles={vehicles}", f"shift.arrivals_per_hour={rate:.6g}",
            f"shift.hours={args.hours}", f"shift.replications={replications}", f"shift.seed={seed}", *args.overrides]


def point_overrides(args, point: dict) -> list[str]:
    """A scored point's shift: its map, fleet and rate on the held-out streams."""
    return base_overrides(args, point["map"], point["vehicles"], point["rate"], args.seed, args.replications)


def hindsight_overrides(args, point: dict) -> list[str]:
    """The hindsight job of a scored point: its candidates are the baselines no other baseline beats on both
    mean p95 wait and mean weighted tardiness (``front``), each with its tuned weights; the search's
    evaluations only where asked for (so the jobs kept without one are reused)."""
    search = [f"shift.hindsight_evaluations={args.hindsight_evaluations}"] if args.hindsight_evaluations else []
    starts = {rule: point["weights"].get(rule, {}) for rule in front(point)}
    return [*reference_overrides(starts, args.hindsight_seconds), *search]


def reference_overrides(starts: dict[str, dict], seconds: float) -> list[str]:
    """``shift.rule=hindsight`` with the candidate rules ``starts`` (a rule to its weights) and ``seconds`` of
    the solver a replication (shared by the study and the imitation's expert, ``wh_rl.study.imitation``)."""
    listed = ",".join("{" + ",".join([f"rule:{rule}"] + [f"{key}:{value:.6g}" for key, value in weights.items()]) + "}"
                      for rule, weights in starts.items())
    return [f"shift.rule={REFERENCE}", f"shift.hindsight_starts=[{listed}]", f"shift.hindsight_seconds={seconds:g}"]


def front(point: dict) -> list[str]:
    """The baselines of a point that no other baseline beats on both figures (means; weighted tardiness to the
    microsecond), the best baseline first: the candidates a hindsight plan chooses among per replication."""
    figures = {r: point["rules"][r]["per_replication"] for r in point["rules"] if r in BASELINES}
    means = {r: (round(float(np.mean(f["weighted_tardiness_s"])), 6), float(np.mean(f["wait_s_p95"])))
             for r, f in figures.items()}
    best = best_baseline(point)
    beaten = {rule for rule in means for other in means
              if means[other] != means[rule] and all(o <= r for o, r in zip(means[other], means[rule]))}
    return [best] + sorted(rule for rule in means if rule not in beaten and rule != best)


def rule_overrides(rule: str, params: dict, dispatch_model: str | None = None) -> list[str]:
    model = [f"shift.model={dispatch_model}"] if rule == "learned" and dispatch_model else []
    return [f"shift.rule={rule}", *model, *(f"shift.{key}={value:.6g}" for key, value in params.items())]


def mean_of(figures: list[dict], name: str) -> float:
    values = [f[name] for f in figures if f.get(name) is not None]
    return float(np.mean(values)) if values else 0.0


def objective(figures: list[dict], tardiness_weight: float = 1.0) -> float:
    """What tuning minimises: mean p95 wait plus ``tardiness_weight`` times mean weighted tardiness, seconds
    (the study tunes its baselines at 1; policy search declares its own weight)."""
    return tardiness_weight * mean_of(figures, "weighted_tardiness_s") + mean_of(figures, "wait_s_p95")


def capacities(args) -> dict[tuple[str, int], float]:
    """``nearest``'s throughput at ``--overload`` arrivals an hour, per map and fleet."""
    keys = [(shift, v) for shift, fleets in args.fleets_by_map.items() for v in fleets]
    jobs = [base_overrides(args, shift, v, args.overload, args.seed + TRAINING_SEED_OFFSET, args.capacity_replications)
            + rule_overrides("nearest", {}) for shift, v in keys]
    return {key: mean_of(figures, "tasks_per_hour") for key, figures in zip(keys, figures_of(args, jobs))}


def tune(args, targets: list[tuple[str, int, float, float]]) -> dict[tuple[str, int, float], dict[str, dict]]:
    """``tune_shifts`` of each (map, fleet, load, rate) on the training streams (``--tune-replications``)."""
    return tune_shifts(args, {(shift, vehicles, load): base_overrides(args, shift, vehicles, rate,
                                                                      args.seed + TRAINING_SEED_OFFSET,
                                                                      args.tune_replications)
                              for shift, vehicles, load, rate in targets})


def tune_shifts(args, shifts: dict) -> dict:
    """Optuna TPE per (shift, tuned rule) for ``args.tune_trials`` trials: the weights with the lowest
    ``objective`` on that shift (``shifts``: a key to its overrides, the training streams'); returns per key each
    tuned rule's weights. The studies advance together, one trial each a round, so that a round's jobs run side
    by side; each study lives in ``args.storage`` under a name that holds its setup, so a resumed run (or another
    driver on the same storage) goes on with it. Shared by the study and ``python -m wh_rl.train_dispatch``."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    studies = {}
    for key, base in shifts.items():
        for rule, space in TUNED.items():
            name = "compare_dispatch:" + job_key(base + [f"tuned={rule}", f"tune_seed={args.seed}"])
            study = optuna.create_study(study_name=name, storage=args.storage, load_if_exists=True,
                                        sampler=optuna.samplers.TPESampler(seed=args.seed))
            if not study.trials:
                study.enqueue_trial({k: 0.0 if k == "urgency_weight_s" else high / 2 for k, (_, high) in space.items()})
            studies[key, rule] = (study, base, space)

    def done(study) -> int:
        return sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)

    while True:
        asked = []
        for (_, rule), (study, base, space) in studies.items():
            if done(study) < args.tune_trials:
                trial = study.ask()
                params = {k: round(trial.suggest_float(k, low, high), 1) for k, (low, high) in space.items()}
                asked.append((study, trial, base + rule_overrides(rule, params)))
        if not asked:
            break
        for (study, trial, _), figures in zip(asked, figures_of(args, [job for _, _, job in asked])):
            study.tell(trial, objective(figures))
    best: dict = {}
    for (key, rule), (study, _, _) in studies.items():
        best.setdefault(key, {})[rule] = {k: round(v, 1) for k, v in study.best_params.items()}
    return best


def interval(values: list[float], level: float = CONFIDENCE) -> tuple[float, float]:
    """Mean and the half-width of its ``level`` t interval."""
    from scipy import stats

    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return float(values.mean()), 0.0
    quantile = stats.t.ppf(1 - (1 - level) / 2, values.size - 1)
    return float(values.mean()), float(quantile * values.std(ddof=1) / math.sqrt(values.size))


def per_replication(figures: list[dict]) -> dict[str, list]:
    return {name: [f.get(name) for f in figures] for name in KEPT}


def rows(columns: dict[str, list]) -> list[dict]:
    """``per_replication``'s columns as one figures dict a replication."""
    return [dict(zip(columns, values)) for values in zip(*columns.values())]


def sustained(point_rules: dict, hours: float) -> dict[str, bool]:
    """Whether each rule's fleet delivered ``SUSTAINED_SHARE`` of the arrivals within the window (on average)."""
    return {rule: float(np.mean([done * hours / max(n, 1) for done, n in zip(r["per_replication"]["tasks_per_hour"],
                                                                             r["per_replication"]["tasks"])]))
            >= SUSTAINED_SHARE for rule, r in point_rules.items()}


def compare(point: dict, rule: str, best: str, name: str, level: float = CONFIDENCE) -> tuple[float, float, float]:
    """(mean of rule - best, its ``level`` half-width, relative to best's mean), paired by replication."""
    a = point["rules"][rule]["per_replication"][name]
    b = point["rules"][best]["per_replication"][name]
    diffs = [x - y for x, y in zip(a, b) if x is not None and y is not None]
    mu, half = interval(diffs, level)
    base = float(np.mean([y for y in b if y is not None]))
    return mu, half, (mu / base if base else float("nan"))


def paired(point: dict, rule: str, against: str) -> dict:
    """``compare`` of ``rule`` against ``against`` on the goal figures (p95 wait, weighted tardiness, mean wait), each
    as mean, half_width and relative (None where 0/0), for a JSON report."""
    return {key: dict(zip(("mean", "half_width", "relative"), (None if v != v else v for v in compare(
        point, rule, against, key)))) for key in ("wait_s_p95", "weighted_tardiness_s", "wait_s_mean")}


def goal_check(point: dict, rule: str, load: float) -> dict:
    """``GOAL_LOAD``'s goal for ``rule`` at one point (``point["rules"]``: the baselines' and ``rule``'s
    per-replication figures on the same streams, and hindsight's where it was run) against the best baseline:
    the share of p95 wait it must gain (``needed``), each figure's paired difference (mean, half-width at the
    Bonferroni level over the point's baselines, relative) and whether it is met."""
    baselines = [r for r in point["rules"] if r in BASELINES]
    level = 1 - (1 - CONFIDENCE) / len(baselines)
    best = best_baseline(point)
    means = {key: (mean_of(rows(point["rules"][rule]["per_replication"]), key),
                   mean_of(rows(point["rules"][best]["per_replication"]), key))
             for key in ("wait_s_p95", "weighted_tardiness_s")}
    p95 = compare(point, rule, best, "wait_s_p95", level)
    late = compare(point, rule, best, "weighted_tardiness_s", level)
    both_small = max(means["weighted_tardiness_s"]) < TARDINESS_FLOOR_S
    gap = None
    if load >= GOAL_LOAD:
        if REFERENCE in point["rules"]:
            hindsight = mean_of(rows(point["rules"][REFERENCE]["per_replication"]), "wait_s_p95")
            gap = (means["wait_s_p95"][1] - hindsight) / means["wait_s_p95"][1]
        needed = GOAL_GAIN if gap is None else max(min(GOAL_GAIN, gap / 2), 0.0)
        p95_met = p95[0] + p95[1] < 0 and -p95[2] >= needed
        late_met = late[0] + late[1] <= 0 or both_small
    else:
        needed = 0.0
        p95_met = p95[0] - p95[1] <= 0
        late_met = late[0] - late[1] <= 0 or both_small
    return {"best_baseline": best, "level": level, "hindsight_gap": gap, "needed": needed,
            "wait_s_p95": _checked(p95, p95_met), "weighted_tardiness_s": _checked(late, late_met),
            "met": p95_met and late_met}


def _checked(difference: tuple[float, float, float], met: bool) -> dict:
    return {**dict(zip(("mean", "half_width", "relative"), (None if v != v else v for v in difference))), "met": met}


def best_baseline(point: dict) -> str:
    figures = {r: point["rules"][r]["per_replication"] for r in point["rules"] if r in BASELINES}
    return min(figures, key=lambda r: (round(float(np.mean(figures[r]["weighted_tardiness_s"])), 6),
                                       float(np.mean(figures[r]["wait_s_p95"])), r))


def group(points: list[dict]) -> dict[tuple[str, int], list[dict]]:
    groups: dict[tuple[str, int], list[dict]] = {}
    for point in points:
        groups.setdefault((point["map"], point["vehicles"]), []).append(point)
    return groups


ABLATION = {"cost_only": "cost only", "policy_search": "+ policy search", "imitation": "+ imitation",
            "values": "+ values"}
"""The learned dispatcher's stages, each adding one part: the policy's assignment cost at the search's start
(rolling horizon at λ 1000 s, horizon 80 s, its other terms off), with the parameters policy search fit for
the point's scenario (validated beside its start and the tuned baselines' weights), refit by imitating the
hindsight plans (where validation kept the fit; elsewhere the search's), and with the learned value its model
weighs (where validation kept one; elsewhere the same decisions as the stage before)."""


def ablation(args, points: list[dict]) -> None:
    """Each scored point's ablation of ``learned`` (``point["ablation"]``: per stage of ``ABLATION`` its
    parameters and per-replication figures on the point's held-out streams). A stage that decides as the model
    does (its parameters, no value) is the point's ``learned`` row; stages of the same parameters share a job."""
    from wh_rl.fleet.learned import scenario_of
    from wh_rl.study.policy_search import POLICY_SPACE, clipped, middle

    start = clipped(middle(POLICY_SPACE))
    jobs, stages = [], []
    for point in points:
        plan = prepare(compose(point_overrides(args, point) + rule_overrides("learned", {}, args.dispatch_model)))
        scenario = scenario_of(plan.cfg.shift, plan.site, plan.model)
        learned = point["rules"]["learned"]["per_replication"]
        value = scenario.get("value")
        point["ablation"] = {"values": {"params": {"value_weight_s": value["weight_s"] if value else 0.0},
                                        "per_replication": learned}}
        searched = scenario.get("search_params", scenario["params"])  # a model trained before imitation
        for stage, params in (("cost_only", start), ("policy_search", searched), ("imitation", scenario["params"])):
            if params == scenario["params"] and value is None:  # learned decides as policy with these (tested)
                point["ablation"][stage] = {"params": params, "per_replication": learned}
                continue
            jobs.append(point_overrides(args, point) + rule_overrides("policy", params))
            stages.append((point, stage, params))
    for (point, stage, params), figures in zip(stages, figures_of(args, jobs)):
        point["ablation"][stage] = {"params": params, "per_replication": per_replication(figures)}
    for point in points:
        point["ablation"] = {stage: point["ablation"][stage] for stage in ABLATION}
