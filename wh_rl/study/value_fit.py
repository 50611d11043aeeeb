"""Fitting ``shift.rule=policy``'s learned value (``wh_rl.fleet.value``) on the shift's own figures, in rounds
(``fit_value``, run by ``python -m wh_rl.train_dispatch`` after each scenario's policy search and by
``tools/fit_dispatch_value.py`` for one shift): the policy's executed shifts on training streams give each
vehicle's post-decision states, TD(λ) with γ^Δt fits V to them, and validation streams (apart from training and
from the study's held-out ones) choose the weight θ of V in the assignment, or none. A round refits V
(warm-started) on the shifts of the policy with the last kept value; it is kept only if its validation
objective is lower, the paired interval excluding zero."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import torch

from wh_rl.fleet.simulation import compose, prepare
from wh_rl.fleet.value import Transitions, feature_names, fit, network_of, save_value, transitions


def shift_transitions(overrides: list[str]) -> Transitions:
    """Every replication's post-decision states of the shift the overrides describe (a job for the engine)."""
    from wh_rl.fleet.factory import make_rule
    from wh_rl.fleet.shift import run_shift

    plan = prepare(compose(overrides))
    shift = plan.cfg.shift
    return Transitions.concatenate([
        transitions(run_shift(plan.site, shift, list(tasks), make_rule(shift, plan.site, r, plan.model, tasks)),
                    plan.site, shift) for r, tasks in enumerate(plan.tasks)])


def value_overrides(model: str | None, weight_s: float) -> list[str]:
    """The policy's overrides that weigh the value ``model`` by ``weight_s`` (none at 0)."""
    if not weight_s:
        return []
    return [f"shift.policy.value_model={model}", f"shift.policy.value_weight_s={weight_s:g}"]


def fit_value(engine_args, training: list[str], validation: list[str], objective: Callable[[list[dict]], float], *,
              rounds: int, weights: list[float], gamma_per_s: float, lmbda: float, fit_rounds: int, seed: int,
              tardiness_bound_s: float | None = None) -> dict:
    """``rounds`` rounds of V for the policy of ``training`` and ``validation`` (overrides of the shift and the
    policy, on their streams): each fits V by TD(λ) (``fit_rounds`` target refreshes) to the post-decision states
    of the policy with the value kept so far on the training streams, then scores the policy with the new V at
    each weight on the validation streams (``engine_args``: ``wh_rl.study.dispatch.figures_of``'s); the round is
    kept if its best weight's ``objective`` is below the best so far (the policy alone first) with the paired
    interval excluding zero (``policy_search.clearly_lower``), of the weights whose mean weighted tardiness is at
    most ``tardiness_bound_s`` where given (``policy_search.within``). Each round's
    model is kept in the sweep, named by what it was fit on and how: a rerun reads it instead of fitting again. Returns
    ``alone`` (the policy alone's validation figures), ``kept`` (round, model path, weight_s, objective, figures;
    round None: no value) and ``rounds`` (states, TD losses, validation objective and weighted tardiness by
    weight, kept)."""
    from wh_rl.study.dispatch import figures_of, job_key, mean_of
    from wh_rl.study.policy_search import clearly_lower, within

    names = feature_names(len(prepare(compose(training)).cfg.shift.priority_shares))
    (alone,) = figures_of(engine_args, [validation])
    kept = {"round": None, "model": None, "weight_s": 0.0, "objective": objective(alone), "figures": alone}
    started, history, net = time.monotonic(), [], None
    for round_ in range(rounds):
        fitted_on = training + value_overrides(kept["model"], kept["weight_s"])
        key = job_key(fitted_on + [f"td:{gamma_per_s:g}:{lmbda:g}:{fit_rounds}:{seed}:{round_}"])
        path = engine_args.sweep / f"value_{key}.pt"  # this fit's own: sweeps may be shared
        if path.is_file():  # fitted before (same policy, streams, kept value and fit): go on from it
            payload = torch.load(path, map_location="cpu", weights_only=False)
            net, info = network_of(payload), payload["info"]
        else:
            data = shift_transitions(fitted_on)
            net, losses = fit(data, gamma_per_s, lmbda, fit_rounds, seed=seed + round_, net=net)
            info = {"round": round_, "states": len(data.cost), "td_loss": losses}
            save_value(path, net, names, gamma_per_s, info)
        scored = figures_of(engine_args, [validation + value_overrides(str(path), w) for w in weights])
        by_weight = {f"{w:g}": objective(f) for w, f in zip(weights, scored)}
        tardiness = [mean_of(f, "weighted_tardiness_s") for f in scored]
        best = within([{"validation_objective": objective(f), "validation_tardiness_s": t}
                       for f, t in zip(scored, tardiness)], tardiness_bound_s)
        previous = kept["objective"]
        better = clearly_lower(objective, scored[best], kept["figures"], tardiness_bound_s)
        if better:
            kept = {"round": round_, "model": str(path), "weight_s": weights[best], "objective": objective(scored[best]),
                    "figures": scored[best]}
        history.append({"states": info["states"], "td_loss": info["td_loss"], "validation_objective_by_weight": by_weight,
                        "validation_tardiness_by_weight": dict(zip(by_weight, tardiness)), "kept": better})
        print(f"{engine_args.tool}: value round {round_ + 1}/{rounds}: {info['states']} states, TD loss "
              f"{info['td_loss'][0]:.4g} -> {info['td_loss'][-1]:.4g}; validation objective {objective(scored[best]):.1f} s "
              f"at θ {weights[best]:g} against {previous:.1f} s so far ({'kept' if better else 'not kept'}; "
              f"{(time.monotonic() - started) / 60:.1f} min)", file=sys.stderr, flush=True)
    return {"alone": alone, "kept": kept, "rounds": history}
