"""The dispatching rule a shift config names (``shift.rule``), for one replication: the online rules of
``wh_rl.fleet.rules``, the learned dispatcher (``wh_rl.fleet.learned``) and the hindsight reference
(``wh_rl.fleet.hindsight``), which this module alone knows all of."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.hindsight import hindsight_rule, start_shift
from wh_rl.fleet.learned import learned_shift, learned_value, load_model
from wh_rl.fleet.policy import PolicyRule
from wh_rl.fleet.rules import RULE_STREAM, AssignmentRule, DqnRule, KeyRule, RandomRule, load_selector
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task


def make_rule(shift: ShiftConfig, site: Site, replication: int, model=None, tasks: Sequence[Task] | None = None):
    """The rule ``shift.rule`` for one replication (``model``: the loaded ``dqn`` selector or
    ``learned`` model file's payload; loaded here when None; ``tasks``: the replication's, which only
    ``hindsight`` reads, planning with them all)."""
    distance = site.distance
    if shift.rule == "nearest":
        return KeyRule(lambda cell, task: (distance[cell, task.pickup], task.arrival_s, task.id))
    if shift.rule == "rectilinear":
        return KeyRule(lambda cell, task: (site.rectilinear(cell, task.pickup), task.arrival_s, task.id))
    if shift.rule == "fcfs":
        return KeyRule(lambda cell, task: (task.arrival_s, task.id))
    if shift.rule == "priority_nearest":
        return KeyRule(lambda cell, task: (-task.priority, distance[cell, task.pickup], task.arrival_s, task.id))
    if shift.rule in ("hungarian", "hungarian_urgency", "rolling_horizon"):
        plain = shift.rule == "hungarian"  # travel alone
        return AssignmentRule(site, shift, 0.0 if plain else shift.urgency_weight_s,
                              shift.horizon_s if shift.rule == "rolling_horizon" else None, 0.0 if plain else shift.age_weight)
    if shift.rule == "policy":
        return PolicyRule(site, shift)
    if shift.rule == "random":
        return RandomRule(np.random.default_rng([shift.seed, replication, RULE_STREAM]))
    if shift.rule == "dqn":
        return DqnRule(site, model if model is not None else load_selector(shift, site))
    if shift.rule == "learned":
        model = model if model is not None else load_model(shift)
        return PolicyRule(site, learned_shift(shift, site, model), learned_value(shift, site, model))
    if shift.rule == "hindsight":
        onlines = [start_shift(shift, start) for start in shift.hindsight_starts]
        return hindsight_rule(site, shift, tasks, [(online, make_rule(online, site, replication)) for online in onlines],
                              lambda online: make_rule(online, site, replication))
    raise ShiftError(f"shift.rule={shift.rule!r}: unknown rule")
