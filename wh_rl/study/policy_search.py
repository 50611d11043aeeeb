"""Policy search: a rule's parameters fitted by CMA-ES (Optuna's ``CmaEsSampler``) on the shift's own
figures, trials asked a batch at a time so that a batch's shifts run side by side on the engine.

The objective is ``wh_rl.study.dispatch.objective``: the mean over the training streams of p95 wait plus a
declared ``tardiness_weight`` times the mean weighted tardiness (both seconds, the two goal figures), the same
streams for every trial (common random numbers). The study lives in an Optuna storage, so a search that is
stopped goes on where it was, and drivers on several machines that share an RDB storage share the search.
``search`` is one rule's search and ``validate`` its choice on validation streams (``search_rule``: both, for
``tools/search_policy.py``); ``python -m wh_rl.train_dispatch`` runs every scenario's search before validating
any, so that each scenario's choice can weigh the other loads' searched parameters too. Both share the same
study names and jobs, so either goes on with the other's work.
"""

from __future__ import annotations

from collections.abc import Callable

POLICY_SPACE = {
    "urgency_weight_s": (0.0, 2000.0),
    "horizon_s": (0.0, 160.0),
    "age_weight": (-10.0, 10.0),
    "policy.loaded_weight": (-1.0, 1.0),
    "policy.slack_weight_s": (-2000.0, 2000.0),
    "policy.slack_scale_s": (60.0, 540.0),
    "policy.next_weight": (-1.0, 1.0),
    "policy.traffic_weight_s": (-300.0, 300.0),
}
"""``shift.rule=policy``'s parameters (``shift.<key>``) and the ranges searched. Each range's middle is where a
search starts (Optuna's CMA-ES puts its first mean there): rolling horizon at λ 1000 s, horizon 80 s, and
every other term off. A weight that must not be negative is searched over a range centred on 0 and
``clipped`` to it, so that "off" is the middle, not an end a search cannot start from."""
TERMS = ["urgency_weight_s", "horizon_s", "age_weight", "policy.slack_weight_s"]
"""The policy's terms searched by default (the assignment's own weights and the ATCS slack pressure, at its
middle scale); the others stay off."""
TARDINESS_WEIGHT = 10.0
"""The objective's default weight of a second of weighted tardiness against a second of p95 wait: the goal
asks for no more tardiness than the best baseline, so the search prices it well above a second of p95."""
FLOORED = ("age_weight", "policy.slack_weight_s", "policy.traffic_weight_s")
"""The keys whose negative values mean 0 (the term off)."""
ROLLING_HORIZON_SPACE = {key: POLICY_SPACE[key] for key in ("urgency_weight_s", "horizon_s")}
HUNGARIAN_URGENCY_SPACE = {"urgency_weight_s": POLICY_SPACE["urgency_weight_s"]}
"""The baselines' own parameters, searched with the same budget."""


def clipped(params: dict[str, float]) -> dict[str, float]:
    """A trial's parameters as the rule reads them: ``FLOORED`` keys' negative values as 0."""
    return {key: max(value, 0.0) if key in FLOORED else value for key, value in params.items()}


def policy_space(terms: list[str]) -> tuple[dict[str, tuple[float, float]], dict[str, float]]:
    """The policy's search over ``terms``: their ranges, and the other parameters at their middle (off)."""
    return ({key: POLICY_SPACE[key] for key in terms},
            clipped(middle({key: bounds for key, bounds in POLICY_SPACE.items() if key not in terms})))


def middle(space: dict[str, tuple[float, float]]) -> dict[str, float]:
    """Each range's middle: a search's first trial and the value of a parameter left out of it."""
    return {key: (low + high) / 2 for key, (low, high) in space.items()}


def cma_search(evaluate: Callable[[list[dict]], list[float]], space: dict[str, tuple[float, float]], trials: int,
               batch: int, *, storage=None, name: str = "policy_search", seed: int = 0,
               start: dict[str, float] | None = None):
    """Minimise ``evaluate`` over ``space`` with CMA-ES until the study has ``trials`` complete trials,
    ``batch`` asked at a time (``evaluate`` gets their parameters and returns their values, in order);
    ``start``, where given, is the first trial (a new study's; CMA-ES's first mean is the middle of each
    range: Optuna 4.9 deprecated its ``x0``). Returns the Optuna study (``best_params``, ``best_value``,
    ``trials``)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    study = optuna.create_study(study_name=name, storage=storage, load_if_exists=True, sampler=sampler)
    if start is not None and not study.trials:
        study.enqueue_trial(start)

    def done() -> int:
        return sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)

    while (left := trials - done()) > 0:
        asked = [study.ask() for _ in range(min(batch, left))]
        params = [{key: trial.suggest_float(key, low, high) for key, (low, high) in space.items()} for trial in asked]
        for trial, value in zip(asked, evaluate(params)):
            study.tell(trial, value)
    return study


def rule_params(space: dict[str, tuple[float, float]], fixed: dict[str, float], trial_params: dict,
                over: dict | None = None) -> dict:
    """A trial's parameters as the rule reads them (``clipped``, the ``fixed`` others, ``over`` replacing some)
    and as the jobs ran them (``rule_overrides``' 6 significant digits), so that what ships decides exactly as the
    jobs that chose it."""
    return {key: float(f"{value:.6g}") for key, value in {**clipped(trial_params), **fixed, **(over or {})}.items()}


def search(engine_args, rule: str, space: dict[str, tuple[float, float]], fixed: dict[str, float],
           training: list[str], *, trials: int, batch: int, top: int, storage, seed: int,
           tardiness_weight: float = 1.0) -> dict:
    """``rule``'s parameters over ``space`` (the others ``fixed``) by ``cma_search`` on the ``training`` shift
    (overrides; every trial the same streams). The objective weighs weighted tardiness by ``tardiness_weight`` (a
    search at another weight is another Optuna study). ``engine_args``: ``wh_rl.study.dispatch.figures_of``'s
    (tool, sweep, jobs, cluster). Returns ``training_best`` (params, objective) and ``best`` (the ``top`` trials'
    parameters by training objective, as ``rule_params`` reads them)."""
    from functools import partial

    from wh_rl.study.dispatch import figures_of, job_key, rule_overrides
    from wh_rl.study.dispatch import objective as weighed

    objective = partial(weighed, tardiness_weight=tardiness_weight)

    def evaluate(params: list[dict]) -> list[float]:
        return [objective(f) for f in figures_of(engine_args, [training + rule_overrides(rule, rule_params(space, fixed, p))
                                                               for p in params])]

    weight = [] if tardiness_weight == 1.0 else [f"tardiness_weight:{tardiness_weight:g}"]
    name = f"search_policy:{rule}:" + job_key(training + [f"{k}:{lo:g}:{hi:g}" for k, (lo, hi) in space.items()]
                                              + weight)
    study = cma_search(evaluate, space, trials, batch, storage=storage, name=name, seed=seed, start=middle(space))
    best = sorted((t for t in study.trials if t.value is not None), key=lambda t: t.value)[:top]
    return {"training_best": {"params": rule_params(space, fixed, study.best_params), "objective": study.best_value},
            "best": [rule_params(space, fixed, t.params) for t in best]}


def validate(engine_args, rule: str, space: dict[str, tuple[float, float]], fixed: dict[str, float], best: list[dict],
             validation: list[str], *, candidates: dict[str, dict] | None = None, tardiness_weight: float = 1.0) -> dict:
    """A search's ``best`` trials (``search``'s) and the ``candidates`` (a name to parameters over the search's
    start: a tuned baseline's weights, say) on the ``validation`` shift; of those whose weighted tardiness is
    within the tuned baselines' (the candidates named by a rule of ``wh_rl.study.dispatch.TUNED``;
    ``tardiness_bound``) the lowest objective ships, so what ships validates at least as well as every one tried.
    Returns ``validated`` (per one tried: its source, "search" or the candidate's name, params, validation
    objective and weighted tardiness), ``tardiness_bound_s`` and ``shipped`` (the one chosen, with its
    per-replication figures)."""
    from functools import partial

    from wh_rl.study.dispatch import TUNED, figures_of, mean_of, per_replication, rule_overrides
    from wh_rl.study.dispatch import objective as weighed

    objective = partial(weighed, tardiness_weight=tardiness_weight)
    tried = [("search", params) for params in best]
    tried += [(source, rule_params(space, fixed, middle(space), params)) for source, params in (candidates or {}).items()]
    scored = figures_of(engine_args, [validation + rule_overrides(rule, params) for _, params in tried])
    validated = [{"source": source, "params": params, "validation_objective": objective(figures),
                  "validation_tardiness_s": mean_of(figures, "weighted_tardiness_s")}
                 for (source, params), figures in zip(tried, scored)]
    bound = tardiness_bound([v for v in validated if v["source"] in TUNED])
    chosen = within(validated, bound)
    return {"validated": validated, "tardiness_bound_s": bound,
            "shipped": {**validated[chosen], "per_replication": per_replication(scored[chosen])}}


def search_rule(engine_args, rule: str, space: dict[str, tuple[float, float]], fixed: dict[str, float],
                training: list[str], validation: list[str], *, trials: int, batch: int, top: int, storage,
                seed: int, tardiness_weight: float = 1.0, candidates: dict[str, dict] | None = None) -> dict:
    """``search``, then ``validate`` of its best ``top`` trials beside the ``candidates``. Returns both one's keys."""
    found = search(engine_args, rule, space, fixed, training, trials=trials, batch=batch, top=top, storage=storage,
                   seed=seed, tardiness_weight=tardiness_weight)
    return {**found, **validate(engine_args, rule, space, fixed, found["best"], validation, candidates=candidates,
                                tardiness_weight=tardiness_weight)}


def tardiness_bound(candidates: list[dict]) -> float | None:
    """The most mean weighted tardiness (seconds) a stage may have on validation to ship: the goal's "not higher
    than the best baseline", so the lowest of the ``candidates``' (the tuned baselines' ``validated`` entries), or
    the goal's floor (``TARDINESS_FLOOR_S``: both under it is no worse) where that is higher; None (no bound)
    without candidates."""
    from wh_rl.study.dispatch import TARDINESS_FLOOR_S

    if not candidates:
        return None
    return max(min(v["validation_tardiness_s"] for v in candidates), TARDINESS_FLOOR_S)


def clearly_lower(objective: Callable[[list[dict]], float], figures: list[dict], against: list[dict],
                  bound: float | None = None) -> bool:
    """Whether ``figures``' objective is below ``against``'s on the same streams with the paired 95 % t interval of
    the per-replication difference excluding zero, and their mean weighted tardiness within ``tardiness_bound``'s
    ``bound`` (``late_within``): what an optional stage (imitation, a value round) must show on validation to be
    kept, so that it is not kept for a difference the streams' noise makes nor for one bought with lateness."""
    from wh_rl.study.dispatch import interval, mean_of

    mean, half = interval([objective([a]) - objective([b]) for a, b in zip(figures, against, strict=True)])
    return mean + half < 0 and late_within(mean_of(figures, "weighted_tardiness_s"), bound)


def late_within(tardiness_s: float, bound: float | None) -> bool:
    """Whether a mean weighted tardiness is within ``tardiness_bound``'s ``bound`` (always, without one)."""
    return bound is None or tardiness_s <= bound


def within(validated: list[dict], bound: float | None) -> int:
    """The index of the lowest ``validation_objective`` among the entries whose ``validation_tardiness_s`` is at
    most ``bound`` (ties: the first); with no bound, or none within it, the lowest of all."""
    allowed = [i for i, v in enumerate(validated) if late_within(v["validation_tardiness_s"], bound)]
    return min(allowed or range(len(validated)), key=lambda i: validated[i]["validation_objective"])
