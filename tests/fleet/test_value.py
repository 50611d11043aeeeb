"""The learned value of a vehicle's post-decision state (wh_rl.fleet.value): TD(λ) with γ^Δt against returns
worked out by hand, the transitions of an executed shift (each vehicle credited with its own tasks), a fit that
learns a known value, the value term of shift.rule=policy (weight 0 decides as before; worked out by hand), and
the bad values and files of its keys."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from wh_rl.config import ConfigError
from wh_rl.config.fleet import PolicyConfig, ShiftError
from wh_rl.fleet import value
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.policy import PolicyRule
from wh_rl.fleet.rules import class_weight
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import compose, prepare
from wh_rl.fleet.tasks import Task


@pytest.fixture(scope="module")
def busy():
    """Paper map, 3 vehicles, congestion on, 10 minutes near capacity."""
    return prepare(compose(["shift=paper", "shift.vehicles=3", "shift.hours=0.17", "shift.arrivals_per_hour=260",
                            "shift.replications=1", "shift.rule=policy", "shift.urgency_weight_s=900",
                            "shift.horizon_s=70"]))


def test_td_lambda_with_gamma_to_the_seconds_between_decisions_by_hand():
    # vehicle A: three states, 10 s and 20 s apart; vehicle B: two states 5 s apart; each run ends with done
    data = value.Transitions(np.zeros((5, 1)), np.array([1.0, 2.0, 0.0, 3.0, 0.0]),
                             np.array([10.0, 20.0, 0.0, 5.0, 0.0]), np.array([False, False, True, False, True]))
    values = torch.tensor([0.5, 1.0, 1.5, 2.0, 2.5], dtype=torch.float64)
    g, lam = 0.99, 0.5
    a2 = 0.0  # past done: nothing more of this vehicle's
    a1 = 2.0 + g ** 20 * ((1 - lam) * 1.5 + lam * a2)
    a0 = 1.0 + g ** 10 * ((1 - lam) * 1.0 + lam * a1)
    b0 = 3.0 + g ** 5 * ((1 - lam) * 2.5 + lam * 0.0)  # B's next state's value, never A's
    assert value.lambda_returns(values, data, g, lam).tolist() == pytest.approx([a0, a1, a2, b0, 0.0], abs=1e-12)
    # λ = 1: the discounted sum of the vehicle's own costs
    assert value.lambda_returns(values, data, g, 1.0).tolist() == pytest.approx(
        [1.0 + g ** 10 * 2.0, 2.0, 0.0, 3.0, 0.0], abs=1e-12)


def test_an_executed_shifts_transitions_credit_each_vehicle_with_its_own_next_task(busy):
    site, shift, tasks = busy.site, busy.cfg.shift, busy.tasks[0]
    online = replace(shift, rule="rolling_horizon")
    record = run_shift(site, online, tasks, make_rule(online, site, 0))
    data = value.transitions(record, site, shift)
    names = value.feature_names(3)
    assert data.features.shape == (len(record.deliveries), len(names)) and int(data.done.sum()) == 3
    first = sorted((d for d in record.deliveries if d.vehicle == 0), key=lambda d: d.assigned_s)
    n = len(first)
    nxt = first[1]
    late = 0.0 if nxt.task.due_s is None else class_weight(shift, nxt.task.priority) * max(0, nxt.done_s - nxt.task.due_s)
    assert data.cost[0] == pytest.approx(((nxt.pickup_s - nxt.task.arrival_s) ** 2 / 300 + 10 * late) / 1000)
    assert data.dt[:n].tolist() == pytest.approx([b.assigned_s - a.assigned_s for a, b in zip(first, first[1:])] + [0])
    assert data.done[:n].tolist() == [False] * (n - 1) + [True] and data.cost[n - 1] == 0.0
    row = dict(zip(names, data.features[0]))
    at = first[0].assigned_s
    waiting = [d for d in record.deliveries if d.task.arrival_s <= at < d.assigned_s]
    assert row["free_in"] == pytest.approx((first[0].done_s - at) / 300)
    assert [row[f"open_class{c}"] for c in range(3)] == pytest.approx(
        [sum(d.task.priority == c for d in waiting) / 3 for c in range(3)])
    assert row["shift_time"] == pytest.approx(at / (shift.hours * 3600))
    assert row["row"] == pytest.approx((first[0].task.dropoff // site.layout.width) / site.layout.height)


def test_the_fit_learns_a_known_value():
    """Two-state runs: a state whose feature is its next cost c, then a done state: V(first) = c, V(done) = 0."""
    rng = np.random.default_rng(0)
    c = rng.uniform(0, 1, 400)
    features = np.stack([np.concatenate([c, np.zeros_like(c)]), np.concatenate([np.zeros_like(c), np.ones_like(c)])], 1)
    order = np.stack([np.arange(400), 400 + np.arange(400)], 1).flatten()  # each first state, then its done state
    data = value.Transitions(features[order], np.stack([c, np.zeros_like(c)], 1).flatten(),
                             np.tile([30.0, 0.0], 400), np.tile([False, True], 400))
    net, losses = value.fit(data, 0.999, 0.8, rounds=40, seed=0)
    with torch.no_grad():
        fitted = net(torch.as_tensor(data.features, dtype=torch.float32)).squeeze(-1).numpy()
    assert np.abs(fitted[::2] - c).max() < 0.05 and np.abs(fitted[1::2]).max() < 0.05
    assert losses[-1] < losses[0] / 10


def _model(tmp_path, shift, scale: float) -> str:
    """A value model whose V is ``scale`` times (the drop-off's row share + free_in / 300 s), one linear unit
    through the ReLUs."""
    names = value.feature_names(len(shift.priority_shares))
    net = value.value_network(len(names))
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for m in linears:
            m.weight.zero_()
            m.bias.zero_()
        linears[0].weight[0, names.index("row")] = 1.0
        linears[0].weight[0, names.index("free_in")] = 1.0
        linears[1].weight[0, 0] = 1.0
        linears[2].weight[0, 0] = scale
    path = tmp_path / f"value{scale:g}.pt"
    value.save_value(path, net, names, 0.999, {})
    return str(path)


def test_the_value_term_by_hand_and_weight_zero_decides_as_before(busy, tmp_path):
    site, shift, tasks = busy.site, busy.cfg.shift, busy.tasks[0]
    model = _model(tmp_path, shift, 2.0)
    rule = PolicyRule(site, replace(shift, policy=PolicyConfig(value_weight_s=50.0, value_model=model)))
    plain = PolicyRule(site, shift)
    cells = [c for c in range(site.layout.height * site.layout.width) if site.layout.task_candidate.flatten()[c]]
    vehicle, now = site.start_cells[0], 50.0
    two = [Task(0, 0.0, cells[5], site.stations[0], 2, 300.0), Task(1, 40.0, cells[200], site.stations[1], 0, None)]
    for j, task in enumerate(two):
        reach = site.distance[vehicle, task.pickup] * shift.cell_seconds
        free_in = reach + shift.pickup_seconds + site.distance[task.pickup, task.dropoff] + shift.dropoff_seconds
        row = (task.dropoff // site.layout.width) / site.layout.height
        assert rule.costs([vehicle], two, now)[0, j] - plain.costs([vehicle], two, now)[0, j] == \
            pytest.approx(50.0 * 2.0 * (row + free_in / 300), rel=1e-9)  # V reads free_in; no discount to it
    unread = replace(shift, policy=PolicyConfig(value_weight_s=0.0, value_model=str(tmp_path / "missing.pt")))
    ours = run_shift(site, unread, tasks, make_rule(unread, site, 0))
    before = run_shift(site, shift, tasks, make_rule(shift, site, 0))
    assert [(d.vehicle, d.assigned_s) for d in ours.deliveries] == [(d.vehicle, d.assigned_s) for d in before.deliveries]


@pytest.mark.parametrize("values, message", [
    ({"value_weight_s": -1.0}, "shift.policy.value_weight_s=-1.0: must be a number of seconds in [0, 86400]"),
    ({"value_weight_s": 10.0}, "shift.policy.value_weight_s=10.0: weighs a learned value: give "
                               "shift.policy.value_model=<a file of tools/fit_dispatch_value.py>"),
])
def test_bad_value_keys_name_the_key(values, message):
    with pytest.raises(ConfigError) as raised:
        PolicyConfig(**values)
    assert str(raised.value) == message


def test_a_missing_or_foreign_value_model_is_one_error_naming_the_key(busy, tmp_path):
    site, shift = busy.site, busy.cfg.shift
    missing = str(tmp_path / "none.pt")
    with pytest.raises(ShiftError, match=rf"^shift.policy.value_model={missing}: model not found"):
        PolicyRule(site, replace(shift, policy=PolicyConfig(value_weight_s=1.0, value_model=missing)))
    foreign = tmp_path / "foreign.pt"
    torch.save({"kind": "wh_rl.dispatch"}, foreign)
    with pytest.raises(ShiftError, match=r": not a dispatch value model"):
        PolicyRule(site, replace(shift, policy=PolicyConfig(value_weight_s=1.0, value_model=str(foreign))))
    two_classes = replace(shift, priority_shares=[0.5, 0.5], due_after_s=None, priority_weights=None)
    with pytest.raises(ShiftError, match=r"reads the features .* this shift's are"):
        PolicyRule(site, replace(two_classes, policy=PolicyConfig(value_weight_s=1.0,
                                                                  value_model=_model(tmp_path, shift, 1.0))))
