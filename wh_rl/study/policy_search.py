"""Policy search: a rule's parameters fitted by CMA-ES (Optuna's ``CmaEsSampler``) on the shift's own
figures, trials asked a batch at a time so that a batch's shifts run side by side on the engine.

The objective is ``wh_rl.study.dispatch.objective``: the mean over the training streams of p95 wait plus
weighted tardiness (both seconds, the two goal figures), the same streams for every trial (common random
numbers). The study lives in an Optuna storage, so a search that is stopped goes on where it was, and
drivers on several machines that share an RDB storage share the search.
"""

from __future__ import annotations

from collections.abc import Callable

POLICY_SPACE = {
    "urgency_weight_s": (0.0, 2000.0),
    "horizon_s": (0.0, 120.0),
    "age_weight": (0.0, 10.0),
    "policy.loaded_weight": (-1.0, 1.0),
    "policy.slack_weight_s": (0.0, 2000.0),
    "policy.slack_scale_s": (30.0, 1800.0),
    "policy.next_weight": (-1.0, 1.0),
    "policy.traffic_weight_s": (0.0, 300.0),
}
"""``shift.rule=policy``'s parameters (``shift.<key>``) and the ranges searched."""
ROLLING_HORIZON_SPACE = {key: POLICY_SPACE[key] for key in ("urgency_weight_s", "horizon_s")}
"""The baseline's own parameters, searched with the same budget."""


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
