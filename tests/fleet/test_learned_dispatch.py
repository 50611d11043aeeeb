"""The learned dispatcher (wh_rl.fleet.learned, wh_rl.fleet.dispatch_env, wh_rl.train_dispatch): its prior is
hungarian_urgency exactly, its TorchRL env is the SimPy shift (the return is minus the shift's cost), training writes a model the rule loads, and the
bad inputs of shift.rule=learned."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from wh_rl.fleet.dispatch_env import DispatchEnv
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.learned import PairValue, load_model, save_model
from wh_rl.fleet.rules import class_weight
from wh_rl.fleet.shift import run_shift
from wh_rl.fleet.simulation import compose, prepare, run
from wh_rl.simulate import main as simulate_main
from wh_rl.train_dispatch import TrainDispatchConfig, make_plans, train

ROOT = Path(__file__).resolve().parents[2]
BUSY = ["shift=paper", "shift.vehicles=6", "shift.arrivals_per_hour=330", "shift.hours=0.3", "shift.replications=1"]


def test_an_untrained_network_decides_as_hungarian_urgency():
    plan = prepare(compose([*BUSY, "shift.rule=hungarian_urgency", "shift.urgency_weight_s=300"]))
    (expected,), _ = run(plan)
    learned = make_rule(replace(plan.cfg.shift, rule="learned"), plan.site, 0, PairValue(prior_weight_s=300.0))
    got = run_shift(plan.site, plan.cfg.shift, plan.tasks[0], learned)
    assert [(d.vehicle, d.assigned_s, d.done_s) for d in got.deliveries] == \
        [(d.vehicle, d.assigned_s, d.done_s) for d in expected.deliveries]
    assert len(expected.deliveries) > 80 and max(d.open_tasks for d in expected.decisions) >= 4


def test_the_env_is_the_shift_and_its_return_is_minus_the_cost():
    plan = prepare(compose(BUSY))
    env = DispatchEnv([plan], max_tasks=4, cost_scale_s=100.0, seed=3, wait_scale_s=300.0, lateness_weight=10.0)
    check_env_specs(env)
    rollout = env.rollout(10_000, break_when_any_done=True)
    assert bool(rollout["next", "done"][-1]) and rollout.shape[0] > 50
    assert bool((rollout["action_mask"].sum(-1) >= 2).all())  # the agent is asked only with a choice
    assert rollout["action_mask"].sum(-1).max() == 4
    deliveries = env.running.deliveries
    assert all(d is not None for d in deliveries)
    cost = sum((d.pickup_s - d.task.arrival_s) ** 2 / 300.0 + 10.0 * class_weight(plan.cfg.shift, d.task.priority) *
               max(0.0, d.done_s - d.task.due_s) for d in deliveries)
    assert float(rollout["next", "reward"].sum()) == pytest.approx(-cost / 100.0, rel=1e-5)


def test_training_writes_a_model_the_rule_loads(tmp_path):
    cfg = TrainDispatchConfig(scenarios=[" ".join(BUSY[:3])], hours=0.2, steps=256, frames_per_batch=32,
                              learning_starts=64, batch_size=32, save_every_steps=128, out=str(tmp_path / "d.pt"),
                              progress=False)
    net = train(cfg, make_plans(cfg))
    shift = replace(prepare(compose(BUSY)).cfg.shift, rule="learned", model=str(tmp_path / "d.pt"))
    loaded = load_model(shift)
    pairs = torch.rand(5, 3, 10)
    assert torch.equal(loaded(pairs), net(pairs))
    assert loaded.numpy()(pairs.numpy()) == pytest.approx(net.advantage(pairs).detach().numpy(), abs=1e-5)
    assert torch.allclose(net(pairs) - net.advantage(pairs), net.state(pairs.mean(-2)), atol=1e-5)  # Q = V + A
    assert torch.load(tmp_path / "d.pt", weights_only=False)["trained_steps"] == 256
    assert any(p.abs().sum() > 0 for p in net.correction[-1].parameters())  # the DQN moved the correction


BAD = {
    "missing": (lambda d: str(d / "none.pt"), "{d}/none.pt: model not found (train one: python -m wh_rl.train_dispatch)"),
    "a task selector": (lambda d: str(ROOT / "models" / "paper-2tasks.pt"), "is not a dispatcher model"),
    "untrained": (lambda d: str(d / "zero.pt"), "is untrained (0 steps)"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_models_are_one_line_and_leave_no_output(case, tmp_path, run_main):
    save_model(tmp_path / "zero.pt", PairValue(), 0, {})
    path, message = BAD[case]
    out = run_main(simulate_main, "wh_rl.simulate", "shift.rule=learned", f"shift.model={path(tmp_path)}",
                   f"hydra.run.dir={tmp_path / 'run'}", cwd=ROOT)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert lines[0].startswith(f"wh_rl.simulate: error: shift.model={path(tmp_path)}: ")
    assert message.format(d=tmp_path) in lines[0] and not (tmp_path / "run").exists()
