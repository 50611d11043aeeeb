"""wh_rl.fleet.factory: the rule each shift.rule names, built for a replication (the learned dispatcher and the
hindsight plan included), and the hindsight reference warm-started from the rules shift.hindsight_starts names."""

from __future__ import annotations

from dataclasses import replace

import pytest

from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.hindsight import PlanRule
from wh_rl.fleet.learned import site_key
from wh_rl.fleet.policy import PolicyRule
from wh_rl.fleet.rules import AssignmentRule, KeyRule, RandomRule
from wh_rl.fleet.simulation import compose, prepare


@pytest.fixture(scope="module")
def plan():
    return prepare(compose(["shift=paper", "shift.vehicles=2", "shift.hours=0.05", "shift.arrivals_per_hour=120",
                            "shift.replications=1", "shift.hindsight_seconds=0.2"]))


@pytest.mark.parametrize("rule, kind", [("nearest", KeyRule), ("rectilinear", KeyRule), ("fcfs", KeyRule),
                                        ("priority_nearest", KeyRule), ("random", RandomRule),
                                        ("hungarian", AssignmentRule), ("hungarian_urgency", AssignmentRule),
                                        ("rolling_horizon", AssignmentRule), ("policy", PolicyRule)])
def test_each_online_rule(plan, rule, kind):
    made = make_rule(replace(plan.cfg.shift, rule=rule, age_weight=2.0), plan.site, 0)
    assert type(made) is kind
    if rule in ("hungarian", "hungarian_urgency", "rolling_horizon"):  # the assignments' own weights
        assert made.urgency_weight_s == (0.0 if rule == "hungarian" else plan.cfg.shift.urgency_weight_s)
        assert made.horizon_s == (plan.cfg.shift.horizon_s if rule == "rolling_horizon" else None)
    if isinstance(made, AssignmentRule):
        assert made.age_weight == (0.0 if rule == "hungarian" else 2.0)  # hungarian: travel alone


def test_the_learned_and_the_hindsight_rules(plan):
    shift = plan.cfg.shift
    model = {"path": "d.pt", "scenarios": [{"site": site_key(plan.site.layout), "map": "paper", "vehicles": 2,
                                            "rate": 100.0, "params": {"urgency_weight_s": 700.0, "horizon_s": 30.0}}]}
    learned = make_rule(replace(shift, rule="learned"), plan.site, 0, model)
    assert type(learned) is PolicyRule and (learned.urgency_weight_s, learned.horizon_s) == (700.0, 30.0)
    hindsight = make_rule(replace(shift, rule="hindsight"), plan.site, 0, tasks=plan.tasks[0])
    assert type(hindsight) is PlanRule
    assert sorted(t for order in hindsight.orders for t in order) == list(range(len(plan.tasks[0])))
