"""``python -m wh_rl.train_dispatch``: train the learned dispatcher (``shift.rule=learned``) by policy search on
the shift's own figures: for each scenario (a map, a fleet, an arrival rate) ``shift.rule=policy``'s parameters
fit by CMA-ES on training streams (every scenario's search first), the best few scored on validation streams
beside the search's start, the tuned baselines' weights (``rolling_horizon``'s and ``hungarian_urgency``'s, tuned
as the study tunes them) and, with ``across_loads``, the training-best parameters of the same map and fleet's
other scenarios, the best of those kept, so that what ships validates at least as well as every tuned baseline
(``wh_rl.study.policy_search.search`` and ``validate``, as ``tools/search_policy.py`` searches); then the
policy's linear weights refit by imitating the hindsight plans of the training streams
(``wh_rl.study.imitation.imitate``); then
``value_rounds`` rounds of a learned value of each vehicle's post-decision state fit by TD(λ) with γ^Δt on that
policy's own training shifts, its weight in the assignment chosen on the first ``value_validation_replications``
validation streams
(``wh_rl.study.value_fit.fit_value``); written to ``models/dispatch.pt`` (``wh_rl.fleet.learned``). "Best" on validation is the lowest objective among those whose
mean weighted tardiness is within the tuned baselines' lowest (or under the goal's 1 s floor;
``policy_search.tardiness_bound``): the goal asks for no more tardiness than the best baseline, so neither the
choice of parameters nor imitation nor a value round ships a lower objective bought with more lateness; and
imitation and a value round ship only where they are clearly lower (``policy_search.clearly_lower``: the paired
95 % interval excluding zero).

    python -m wh_rl.train_dispatch                                   # conf/train_dispatch.yaml -> models/dispatch.pt
    python -m wh_rl.train_dispatch jobs=2 trials=16 out=/tmp/d.pt    # a shorter search on two processes
    python -m wh_rl.train_dispatch value_rounds=0                    # policy search alone

One parameter set per scenario; a shift takes its map and fleet's scenario nearest its rate; ``merge=true``
keeps the scenarios ``out`` holds for other maps, fleets or rates. The objective is mean p95 wait plus
``tardiness_weight`` times mean weighted tardiness. Streams: training
``seed + 1000``, validation ``seed + 2000`` (the study's held-out ``seed`` never). The model file is rewritten
whole (atomically) after each scenario, and every shift a search runs is kept under ``sweep`` with the CMA-ES
studies (``storage``, default a journal there) and each value round's fit, so a killed run leaves the
scenarios it finished and a rerun goes on where it stopped; a progress line follows each batch of shifts and each scenario.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from types import SimpleNamespace
from typing import Optional

import hydra
import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

from wh_rl.common.cli import fail
from wh_rl.common.engine import optuna_storage
from wh_rl.common.errors import UserError
from wh_rl.common.paths import config_dir
from wh_rl.common.provenance import provenance
from wh_rl.config.checks import require
from wh_rl.fleet.learned import MODEL_KIND, read_model_file, save_model, site_key
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.study.dispatch import (
    TRAINING_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    objective,
    rows,
    rule_overrides,
    tune_shifts,
)
from wh_rl.study.imitation import LINEAR, imitate
from wh_rl.study.policy_search import (
    POLICY_SPACE,
    TARDINESS_WEIGHT,
    TERMS,
    clearly_lower,
    policy_space,
    search,
    validate,
)
from wh_rl.study.value_fit import fit_value

SCHEMA_NAME = "wh_rl_train_dispatch_schema"


@dataclass
class TrainDispatchConfig:
    """Every key of ``conf/train_dispatch.yaml``, typed and range-checked."""

    scenarios: list[str] = field(default_factory=lambda: ["shift=paper shift.vehicles=10 shift.arrivals_per_hour=512.7"])
    hours: float = 1.0
    terms: list[str] = field(default_factory=lambda: list(TERMS))
    tardiness_weight: float = TARDINESS_WEIGHT
    trials: int = 40
    batch: int = 8
    replications: int = 6
    validation_replications: int = 30
    top: int = 3
    across_loads: bool = True
    baseline_trials: int = 8
    baseline_replications: int = 5
    imitation_epochs: int = 20
    imitation_noise_s: float = 10.0
    imitation_lr: float = 0.05
    hindsight_seconds: float = 5.0
    value_rounds: int = 2
    value_validation_replications: int = 10
    value_weights: list[float] = field(default_factory=lambda: [0.03, 0.1, 0.3, 1.0, 3.0])
    gamma_per_s: float = 0.999
    lmbda: float = 0.9
    fit_rounds: int = 30
    seed: int = 0
    jobs: int = 1
    sweep: str = "runs/train_dispatch"
    storage: Optional[str] = None
    out: str = "models/dispatch.pt"
    merge: bool = False

    def __post_init__(self) -> None:
        require(bool(self.scenarios), "scenarios", self.scenarios, "must list at least one line of overrides")
        require(self.hours > 0, "hours", self.hours, "must be positive")
        require(self.tardiness_weight >= 0, "tardiness_weight", self.tardiness_weight, "must be at least 0")
        require(bool(self.terms) and set(self.terms) <= set(POLICY_SPACE) and len(set(self.terms)) == len(self.terms),
                "terms", self.terms, f"must be distinct keys of {', '.join(POLICY_SPACE)}")
        for key in ("trials", "batch", "replications", "validation_replications", "top", "value_validation_replications",
                    "fit_rounds", "jobs"):
            require(getattr(self, key) >= 1, key, getattr(self, key), "must be at least 1")
        require(self.baseline_trials >= 0, "baseline_trials", self.baseline_trials,
                "must be at least 0 (0: no tuned baselines among the validated)")
        require(self.baseline_replications >= 1, "baseline_replications", self.baseline_replications,
                "must be at least 1")
        require(self.imitation_epochs >= 0, "imitation_epochs", self.imitation_epochs,
                "must be at least 0 (0: no imitation)")
        for key in ("imitation_noise_s", "imitation_lr", "hindsight_seconds"):
            require(math.isfinite(getattr(self, key)) and getattr(self, key) > 0, key, getattr(self, key),
                    "must be a positive number")
        require(self.value_rounds >= 0, "value_rounds", self.value_rounds, "must be at least 0 (0: no learned value)")
        require(bool(self.value_weights) and all(math.isfinite(w) and w > 0 for w in self.value_weights),
                "value_weights", self.value_weights, "must list positive seconds a unit of the value")
        require(0 < self.gamma_per_s <= 1, "gamma_per_s", self.gamma_per_s, "must lie in (0, 1]")
        require(0 <= self.lmbda <= 1, "lmbda", self.lmbda, "must lie in [0, 1]")


ConfigStore.instance().store(name=SCHEMA_NAME, node=TrainDispatchConfig)


def streams(cfg: TrainDispatchConfig, line: str, offset: int, replications: int) -> list[str]:
    """A scenario's shift on the streams ``seed + offset``: its overrides as ``tools/search_policy.py`` writes
    them (so both share their jobs and studies)."""
    return [*line.split(), f"shift.hours={cfg.hours}", f"shift.replications={replications}",
            f"shift.seed={cfg.seed + offset}"]


def check_scenarios(cfg: TrainDispatchConfig) -> list:
    """Each scenario's checked shift (raises what ``wh_rl.fleet.simulation.prepare`` raises, naming the line)."""
    plans = []
    for line in cfg.scenarios:
        try:
            plans.append(prepare(compose(streams(cfg, line, TRAINING_SEED_OFFSET, 1) + rule_overrides("policy", {}))))
        except (UserError, OSError) as err:  # OSError: also Hydra's unknown config option
            raise UserError(f"scenarios: {line!r}: {str(err).splitlines()[0]}") from None
    return plans


def kept_scenarios(cfg: TrainDispatchConfig, plans: list) -> list[dict]:
    """With ``merge``, the scenarios ``out`` already holds for other maps, fleets or rates than ``plans``' (none
    where there is no such file yet); ``UserError`` naming ``out`` for a file that is not a dispatcher model."""
    path = Path(cfg.out)
    if not cfg.merge or not path.exists():
        return []
    payload = read_model_file(path, f"out={cfg.out}", MODEL_KIND, "", f"out={cfg.out}: not a dispatcher model; "
                              "merge=true adds scenarios to one written by python -m wh_rl.train_dispatch")
    trained = {(site_key(p.site.layout), p.cfg.shift.vehicles, p.cfg.shift.arrivals_per_hour) for p in plans}
    return [s for s in payload["scenarios"] if (s["site"], s["vehicles"], s["rate"]) not in trained]


def tuned_baselines(cfg: TrainDispatchConfig, engine, storage) -> dict[str, dict[str, dict]]:
    """Each scenario's tuned baselines (``rolling_horizon``: λ and horizon; ``hungarian_urgency``: λ) by the study's
    tuner (``wh_rl.study.dispatch.tune_shifts``: TPE, ``baseline_trials`` trials of ``baseline_replications``
    training streams; the studies in ``storage``); none with ``baseline_trials=0``."""
    if not cfg.baseline_trials:
        return {}
    args = SimpleNamespace(**vars(engine), storage=storage, seed=cfg.seed, tune_trials=cfg.baseline_trials)
    print(f"wh_rl.train_dispatch: tuning the baselines of {len(cfg.scenarios)} scenarios", file=sys.stderr, flush=True)
    return tune_shifts(args, {line: streams(cfg, line, TRAINING_SEED_OFFSET, cfg.baseline_replications)
                              for line in cfg.scenarios})


def candidates(tuned: dict[str, dict]) -> dict[str, dict]:
    """What validation scores beside the search's best trials: the search's start (its first trial, which the
    best few by training objective may leave out), and the tuned baselines' weights as ``shift.rule=policy``'s
    parameters (its other terms off): ``rolling_horizon``'s as they are, ``hungarian_urgency``'s with horizon 0
    (only the vehicles free now are rows)."""
    return {"start": {}, **{rule: {"horizon_s": 0.0, **weights} if rule == "hungarian_urgency" else dict(weights)
                            for rule, weights in tuned.items()}}


def other_loads(plans: list, searches: list[dict]) -> list[dict[str, dict]]:
    """Each scenario's other loads: the training-best parameters of every other scenario of its map and fleet,
    named ``search at <rate>/h``. Validated beside the scenario's own, they let one parameter set serve several
    loads where it validates best (a search on 6 training streams is noisy, and a neighbouring load's search
    may have found what this one's missed)."""
    fleets = [(site_key(plan.site.layout), plan.cfg.shift.vehicles) for plan in plans]
    return [{f"search at {plans[j].cfg.shift.arrivals_per_hour:g}/h": searches[j]["training_best"]["params"]
             for j in range(len(plans)) if j != i and fleets[j] == fleets[i]} for i in range(len(plans))]


def train(cfg: TrainDispatchConfig, plans: list, storage, kept: list[dict] = ()) -> list[dict]:
    """Every scenario's search (its CMA-ES studies in the Optuna ``storage``), then each one's validated choice
    (with ``across_loads``, among its map and fleet's other loads' searched parameters too), imitation and value
    rounds, the model file rewritten after each (with the ``kept`` scenarios first); returns the trained
    scenarios' entries."""
    engine = SimpleNamespace(tool="wh_rl.train_dispatch", sweep=Path(cfg.sweep).resolve(), jobs=cfg.jobs, cluster=None)
    space, fixed = policy_space(cfg.terms)
    weighed = partial(objective, tardiness_weight=cfg.tardiness_weight)
    started, entries, searches = time.monotonic(), [], []
    tuned = tuned_baselines(cfg, engine, storage)
    imitated_keys = [key for key in cfg.terms if key in LINEAR]  # the searched weights imitation can fit
    for n, line in enumerate(cfg.scenarios, 1):
        searches.append(search(engine, "policy", space, fixed, streams(cfg, line, TRAINING_SEED_OFFSET, cfg.replications),
                               trials=cfg.trials, batch=cfg.batch, top=cfg.top, storage=storage, seed=cfg.seed,
                               tardiness_weight=cfg.tardiness_weight))
        print(f"wh_rl.train_dispatch: search {n}/{len(plans)} ({line}): training objective "
              f"{searches[-1]['training_best']['objective']:.1f} s, {(time.monotonic() - started) / 60:.1f} min",
              file=sys.stderr, flush=True)
    shared = other_loads(plans, searches) if cfg.across_loads else [{} for _ in plans]
    for n, (line, plan, searched, others) in enumerate(zip(cfg.scenarios, plans, searches, shared), 1):
        shift = plan.cfg.shift
        training = streams(cfg, line, TRAINING_SEED_OFFSET, cfg.replications)
        validation = streams(cfg, line, VALIDATION_SEED_OFFSET, cfg.validation_replications)
        found = validate(engine, "policy", space, fixed, searched["best"], validation,
                         candidates={**candidates(tuned.get(line, {})), **others}, tardiness_weight=cfg.tardiness_weight)
        params = found["shipped"]["params"]
        entry = {"site": site_key(plan.site.layout), "map": plan.site.layout.name, "vehicles": shift.vehicles,
                 "rate": shift.arrivals_per_hour, "scenario": line, "params": params, "search_params": params,
                 "source": found["shipped"]["source"], "baselines": tuned.get(line, {}),
                 "validated": found["validated"], "tardiness_bound_s": found["tardiness_bound_s"],
                 "policy_validation_objective": found["shipped"]["validation_objective"],
                 "training_objective": searched["training_best"]["objective"], "imitation": None, "value": None,
                 "value_rounds": [], "validation_objective": found["shipped"]["validation_objective"]}
        if cfg.imitation_epochs and imitated_keys:
            imitated = imitate(engine, training, validation, weighed, params=params, keys=imitated_keys, ranges=POLICY_SPACE,
                               baselines=tuned.get(line, {}), hindsight_seconds=cfg.hindsight_seconds,
                               epochs=cfg.imitation_epochs, noise_s=cfg.imitation_noise_s, lr=cfg.imitation_lr,
                               seed=cfg.seed)
            figures = imitated.pop("validation_figures")
            better = clearly_lower(weighed, figures, rows(found["shipped"]["per_replication"]), found["tardiness_bound_s"])
            entry["imitation"] = {**imitated, "kept": better}
            if better:
                params = imitated["params"]
                entry.update(params=params, source="imitation", policy_validation_objective=imitated["validation_objective"],
                             validation_objective=imitated["validation_objective"])
        if cfg.value_rounds:
            policy = rule_overrides("policy", params)
            value_validation = streams(cfg, line, VALIDATION_SEED_OFFSET, cfg.value_validation_replications)
            fitted = fit_value(engine, training + policy, value_validation + policy, weighed, rounds=cfg.value_rounds,
                               weights=cfg.value_weights, gamma_per_s=cfg.gamma_per_s, lmbda=cfg.lmbda,
                               fit_rounds=cfg.fit_rounds, seed=cfg.seed, tardiness_bound_s=found["tardiness_bound_s"])
            chosen = fitted["kept"]
            if chosen["model"] is not None:  # its objective is on the value's streams (the policy's own there first)
                entry["value"] = {"weight_s": chosen["weight_s"], "round": chosen["round"],
                                  "model": torch.load(chosen["model"], map_location="cpu", weights_only=False)}
                entry["validation_objective"] = chosen["objective"]
            entry["value_rounds"] = fitted["rounds"]
        entries.append(entry)
        save_model(cfg.out, [*kept, *entries], {**asdict(cfg), "provenance": provenance()})
        value = entry["value"]
        print(f"wh_rl.train_dispatch: scenario {n}/{len(plans)} ({line}): validated objective "
              f"{entry['policy_validation_objective']:.1f} s (policy, {entry['source']}'s parameters), "
              + (f"with the value at θ {value['weight_s']:g} {entry['validation_objective']:.1f} s on its "
                 f"{cfg.value_validation_replications} streams" if value else "no value kept") + f", {(time.monotonic() - started) / 60:.1f} min",
              file=sys.stderr, flush=True)
    return entries


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train_dispatch")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = OmegaConf.to_object(dict_cfg)
        plans = check_scenarios(cfg)
        kept = kept_scenarios(cfg, plans)
        storage = optuna_storage(cfg.storage, Path(cfg.sweep) / "optuna.journal", key="storage=")
    except (UserError, ValueError) as err:  # ValueError: a bad storage
        fail(f"wh_rl.train_dispatch: error: {err}")
    Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
    train(cfg, plans, storage, kept)
    print(f"wh_rl.train_dispatch: wrote {cfg.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
