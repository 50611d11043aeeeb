"""Fitting ``shift.rule=policy``'s learned value (``wh_rl.fleet.value``) on the shift's own figures, in rounds
(``tools/fit_dispatch_value.py``): the policy's executed shifts on training streams give each vehicle's
post-decision states, TD(λ) with γ^Δt fits V to them, and validation streams (apart from training and from the
study's held-out ones) choose the weight θ of V in the assignment, or none. A round refits V on the shifts of the
policy with the last kept value; it is kept only if its validation objective is lower."""

from __future__ import annotations

from wh_rl.fleet.simulation import compose, prepare
from wh_rl.fleet.value import Transitions, transitions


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
