"""Imitation of the hindsight plans (wh_rl.study.imitation): the Fenchel–Young fit through linear_sum_assignment
recovers the weights that made an expert's choices, and recording a plan changes none of its decisions and records
exactly the policy's cost terms."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.policy import PolicyRule
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.study.imitation import LINEAR, Decisions, Recorder, agreement, expert_overrides, fit

pytest.importorskip("ortools", reason="the study extra (pip install -e .[study]) is not installed")

SPACE = {"urgency_weight_s": (0.0, 2000.0), "age_weight": (-10.0, 10.0)}


def expert(weights: dict[str, float], decisions: int = 300, seed: int = 0) -> Decisions:
    """Random decisions (2 rows, 6 tasks) whose choices are the assignment under ``weights``."""
    rng = np.random.default_rng(seed)
    w = np.array([weights.get(key, 0.0) for key in LINEAR])
    made = Decisions([], [], [])
    for _ in range(decisions):
        reach = rng.uniform(0, 60, (2, 6))
        terms = np.zeros((2, 6, len(LINEAR)))
        terms[..., 0] = -rng.uniform(0, 1, 6)  # urgency: the same for both rows
        terms[..., 1] = -rng.uniform(0, 30, 6)  # seconds waited
        rows, columns = linear_sum_assignment(reach + terms @ w)
        made.reach.append(reach)
        made.terms.append(terms)
        made.chosen.append(columns[np.argsort(rows)])
    return made


def test_the_fit_recovers_the_weights_that_made_the_experts_choices():
    decisions = expert({"urgency_weight_s": 40.0, "age_weight": 1.5})
    start = {"urgency_weight_s": 0.0, "age_weight": 0.0, "horizon_s": 80.0}
    params, history = fit(decisions, start, ["urgency_weight_s", "age_weight"], SPACE, epochs=40, noise_s=1.0,
                          lr=0.01, seed=0)
    assert history[0]["agreement"] < 0.6 and history[0]["loss"] is None and len(history) == 41
    (kept,) = [h for h in history if h["kept"]]  # the epoch that agrees best with the held-out decisions
    assert kept["held_out_agreement"] == max(h["held_out_agreement"] for h in history) >= 0.95
    assert [params["urgency_weight_s"], params["age_weight"]] == kept["weights"]
    assert params["horizon_s"] == 80.0  # what is not fit stays as it was
    assert params["age_weight"] == pytest.approx(1.5, rel=0.1)
    assert params["urgency_weight_s"] == pytest.approx(40.0, rel=0.1)


def test_a_fit_that_imitates_held_out_plans_no_better_than_its_start_returns_the_start():
    decisions = expert({"age_weight": 2.0}, decisions=100)
    start = {"urgency_weight_s": 0.0, "age_weight": 2.0}  # the expert's own: agrees with every row
    params, history = fit(decisions, start, ["urgency_weight_s", "age_weight"], SPACE, epochs=3, noise_s=1.0, lr=0.5,
                          seed=0)
    assert history[0]["held_out_agreement"] == 1.0 and history[0]["kept"] and params == start


def test_with_no_decision_to_fit_the_fit_is_the_start_and_no_epoch_runs():
    start = {"urgency_weight_s": 300.0, "age_weight": 1.0}
    params, history = fit(Decisions([], [], []), start, ["urgency_weight_s", "age_weight"], SPACE, epochs=3,
                          noise_s=1.0, lr=0.5, seed=0)
    assert params == start
    assert history == [{"epoch": 0, "loss": None, "agreement": 0.0, "held_out_agreement": 0.0,
                        "weights": [300.0, 1.0], "kept": True}]  # no NaN loss of an empty epoch


def test_a_floored_weight_stays_at_zero_or_more():
    decisions = expert({"age_weight": 0.0, "urgency_weight_s": 0.0}, decisions=50)
    params, _ = fit(decisions, {"age_weight": 0.0, "urgency_weight_s": 0.0}, ["age_weight"], SPACE, epochs=5,
                    noise_s=1.0, lr=0.5, seed=0)
    assert params["age_weight"] >= 0.0


def test_agreement_is_the_share_of_rows_the_assignment_takes_as_the_plan():
    decisions = expert({"age_weight": 2.0}, decisions=20)
    assert agreement(decisions, np.array([0.0, 2.0, 0, 0, 0, 0])) == 1.0
    flipped = Decisions(decisions.reach, decisions.terms, [(c + 1) % 6 for c in decisions.chosen])
    assert agreement(flipped, np.array([0.0, 2.0, 0, 0, 0, 0])) == 0.0


BUSY = ["shift=paper", "shift.vehicles=4", "shift.arrivals_per_hour=240", "shift.hours=0.2", "shift.replications=1",
        "shift.seed=1000"]


def test_recording_a_plan_changes_none_of_its_decisions_and_records_the_policys_terms():
    plan = prepare(compose(BUSY + expert_overrides({"rolling_horizon": {"urgency_weight_s": 900.0, "horizon_s": 60.0}},
                                                   0.5, 300.0)))
    shift, tasks = plan.cfg.shift, plan.tasks[0]
    rule = make_rule(shift, plan.site, 0, None, tasks)
    alone = run_shift(plan.site, shift, list(tasks), rule)
    decisions = Decisions([], [], [])
    policy = PolicyRule(plan.site, replace(shift, rule="policy"))
    rule.next = [0] * len(rule.orders)  # executed again from the start
    recorded = run_shift(plan.site, shift, list(tasks), Recorder(rule, policy, decisions))
    assert [(d.vehicle, d.task.id, d.assigned_s) for d in recorded.deliveries] == \
        [(d.vehicle, d.task.id, d.assigned_s) for d in alone.deliveries]
    assert len(decisions.chosen) > 10
    for reach, terms, chosen in zip(decisions.reach, decisions.terms, decisions.chosen):
        assert terms.shape == (*reach.shape, len(LINEAR)) and reach.shape[1] > len(chosen) == reach.shape[0]
        assert len(set(chosen.tolist())) == len(chosen)
    # the terms are the policy's cost: reach + Σ weight x term, for any weights
    weights = {"urgency_weight_s": 700.0, "age_weight": 0.5, "policy.loaded_weight": 0.2, "policy.slack_weight_s": 300.0,
               "policy.next_weight": -0.3, "policy.traffic_weight_s": 0.0}
    weighed = PolicyRule(plan.site, replace(shift, rule="policy", urgency_weight_s=700.0, age_weight=0.5,
                                            policy=replace(shift.policy, loaded_weight=0.2, slack_weight_s=300.0,
                                                           next_weight=-0.3)))
    open_tasks = list(tasks[:7])
    reach, terms = weighed.terms([plan.site.start_cells[0], plan.site.start_cells[1]], open_tasks, 120.0)
    assert np.allclose(reach + sum(weights[k] * terms[k] for k in LINEAR),
                       weighed.costs([plan.site.start_cells[0], plan.site.start_cells[1]], open_tasks, 120.0),
                       rtol=0, atol=1e-9)
