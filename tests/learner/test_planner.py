"""The layout-general planner (``model=planner``): shapes on any map, value iteration by hand,
closed obstacles, what K means, its exact gradient, its symmetry, and its value-map cache."""

from __future__ import annotations

import math

import pytest
import torch

from wh_rl.config import CodesConfig, GeneratorConfig, ModelConfig, compose_config
from wh_rl.learner.models import make_actor
from wh_rl.learner.planner import (
    LOGIT_SCALE,
    ValuePropagationQ,
    _iterate,
    _neighbours,
    _Propagate,
    propagate,
    set_value_iteration,
    settled,
)
from wh_rl.learner.symmetry import COUNT, action_permutation, transform_grid
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.generator import generate_layout
from wh_rl.warehouse.layout import parse_layout
from wh_rl.warehouse.oracle import UNREACHABLE, distances_on

CODES = CodesConfig()


def planner(iterations=None) -> ValuePropagationQ:
    return ValuePropagationQ(ModelConfig(name="planner", channels=[], kernels=[], strides=[], dilations=[],
                                         hidden=16, iterations=iterations), CODES)


def frames_of(env, td) -> torch.Tensor:
    """The newest frame of a make_env observation, padded as the planner pads it."""
    return torch.nn.functional.pad(td["observation"][:, -1], (1, 1, 1, 1), value=CODES.obstacle)


def nearest_task_distance(env) -> torch.Tensor:
    """``[B, H, W]``: BFS steps from every cell to its nearest task (UNREACHABLE off the pathway)."""
    base = env.base_env
    fields = base._task_fields.view(base.batch_size[0], base.task_count, base._height, base._width)
    fields = torch.where(fields == UNREACHABLE, torch.iinfo(torch.int32).max, fields)
    nearest = fields.min(1).values
    return torch.where(nearest == torch.iinfo(torch.int32).max, UNREACHABLE, nearest)


@pytest.mark.parametrize("layout", ["small", "paper"])
def test_q_values_are_one_per_move_on_maps_of_any_size(layout):
    cfg = compose_config(["model=planner", f"layout={layout}"])
    env = make_env(cfg, num_envs=3, seed=0)
    out = make_actor(cfg, env)(env.reset())
    assert out["action_value"].shape == (3, 4)
    assert out["action"].shape == (3,)


def test_q_values_on_a_wide_map_and_with_extra_batch_dims():
    layout = generate_layout(GeneratorConfig(seed=5, height=[40, 40], width=[100, 100], orientation="horizontal"))
    cfg = compose_config(["model=planner"])
    env = make_env(cfg, num_envs=2, seed=0, layout=layout)
    td = env.reset()
    net = planner()
    assert td["observation"].shape == (2, 4, 40, 100)
    assert net(td["observation"]).shape == (2, 4)
    assert net(td["observation"].unsqueeze(0).expand(3, -1, -1, -1, -1)).shape == (3, 2, 4)


@pytest.mark.parametrize("iterations", [None, 1, 7, 20])
def test_hand_set_weights_give_bfs_distances_exactly_as_far_as_k_reaches(iterations):
    layout = generate_layout(GeneratorConfig(seed=3, height=[24, 24], width=[30, 30]))
    cfg = compose_config(["model=planner", "task_count=3"])
    env = make_env(cfg, num_envs=6, seed=1, layout=layout)
    td = env.reset()
    net = planner(iterations)
    set_value_iteration(net, step_cost=0.25)
    with torch.no_grad():
        values = net.value_map(frames_of(env, td))[:, 1:-1, 1:-1]
    distance = nearest_task_distance(env)
    reach = distance.max().item() if iterations is None else iterations
    covered = (distance != UNREACHABLE) & (distance <= reach)
    assert torch.equal(torch.round(-values[covered] / 0.25).long(), distance[covered].long())
    beyond = (distance != UNREACHABLE) & (distance > reach)
    assert bool(beyond.any()) == (iterations is not None and iterations < distance.max())
    assert torch.all(values[beyond] < -900)  # no usable value: none, or one through an obstacle
    assert torch.all(values[layout.obstacle.expand_as(values)] < -900)  # obstacles hold no usable value


@pytest.mark.parametrize("closed", [True, False])
def test_closed_obstacles_let_no_path_through_a_rack_beat_a_detour(closed):
    """A rack row of 20 cells between two aisles, open at one end only; a task at the rack's closed end in the
    top aisle. With a weak obstacle gate (log -2 a cell, walking -0.25), a value through the rack (one cell)
    beats the 42-cell detour round its open end unless the obstacles are closed: then the value map is
    -0.25 x the BFS distance on every pathway cell."""
    layout = parse_layout("\n".join(["#" * 24, "#" + "." * 22 + "#", "#" + "S" * 20 + "..#", "#" + "." * 22 + "#",
                                      "#" * 24]), name="rack")
    net = ValuePropagationQ(ModelConfig(name="planner", channels=[], kernels=[], strides=[], dilations=[], hidden=16,
                                        closed_obstacles=closed), CODES)
    set_value_iteration(net, step_cost=0.25)
    with torch.no_grad():
        net.encoder[-1].weight[0, 1, 0, 0] = -math.log(math.expm1(2.0)) / LOGIT_SCALE  # log gate -2 on obstacles
        frame = torch.where(layout.obstacle, CODES.obstacle, CODES.free)
        frame[1, 1] = CODES.task
        values = net.value_map(torch.nn.functional.pad(frame, (1, 1, 1, 1), value=CODES.obstacle)[None])[0, 1:-1, 1:-1]
    below = values[3, 1].item()  # the bottom aisle's cell under the task: 2 steps through the rack, 42 round it
    distance = distances_on(layout.pathway, torch.tensor([[1, 1]]), torch.tensor([[[3, 1]]]))[0, 0].item()
    assert distance == 42
    if closed:
        assert below == pytest.approx(-0.25 * 42) and bool((values[layout.obstacle] == -torch.inf).all())
    else:
        assert below == pytest.approx(-0.25 - 2.0)  # through the rack: a rack cell's gate and its own step


def test_until_settled_runs_as_many_iterations_as_the_longest_path_needs():
    goal = torch.full((1, 1, 12), -torch.inf)
    goal[0, 0, 0] = 0.0
    gate = torch.full((1, 1, 12), -1.0)
    settled = propagate(goal, gate, None)
    assert torch.equal(settled, -torch.arange(12.0).view(1, 1, 12))
    assert torch.equal(propagate(goal, gate, 11), settled)
    assert propagate(goal, gate, 10)[0, 0, 11] == -torch.inf


def test_the_settled_map_is_one_shortest_path_search_with_the_recurrences_values():
    generator = torch.Generator().manual_seed(3)
    goal = torch.full((3, 9, 14), -torch.inf)
    goal.view(3, -1)[torch.arange(3).repeat_interleave(2), torch.randint(0, 126, (6,), generator=generator)] = 0.0
    gate = -0.05 - torch.rand((3, 9, 14), generator=generator)
    gate[torch.rand((3, 9, 14), generator=generator) < 0.25] = -torch.inf  # closed obstacles
    gate[0, 4, :] = 0.0  # a gate that lets everything through is still a way
    iterated = _iterate(goal, gate, None)[0]
    found, before = settled(goal, gate, predecessors=True)
    assert torch.equal(torch.isfinite(found), torch.isfinite(iterated))
    assert torch.allclose(found[torch.isfinite(found)], iterated[torch.isfinite(iterated)], rtol=0, atol=1e-5)
    assert torch.equal(found, propagate(goal, gate, None))
    # each reached cell's predecessor is a neighbour one gate better; goal cells and unreached ones have none
    flat, previous = found.reshape(-1), before
    moved = previous >= 0
    assert torch.equal(~moved, (flat == 0) | (flat == -torch.inf))
    assert torch.allclose(flat[moved], flat[previous[moved]] + gate.reshape(-1)[moved], atol=1e-5)
    assert torch.equal(settled(torch.full((1, 3, 3), -torch.inf), gate[:1, :3, :3])[0], torch.full((1, 3, 3), -torch.inf))
    other = goal.masked_fill(goal == 0, -2.0)  # not a planner's goal map: iterated
    assert torch.equal(propagate(other, gate, None), _iterate(other, gate, None)[0])
    # its gradient is the recurrence's (the argmax paths are the shortest paths; random gates leave no ties,
    # the open row of map 0 many: maps 1 and 2 only)
    weights = torch.rand(found.shape, generator=generator) * torch.isfinite(found)
    weights[0] = 0.0
    grads = []
    for run in (lambda g: propagate(goal, g, None), lambda g: _Propagate.apply(goal, g, None)):
        leaf = gate.clone().requires_grad_()
        (run(leaf).clamp_min(-1e4) * weights).sum().backward()
        grads.append(leaf.grad)
    assert torch.allclose(grads[0], grads[1], atol=1e-6) and grads[0].abs().sum() > 0


def reference_propagate(goal, gate, iterations):
    v = goal
    for _ in range(iterations):
        v = torch.maximum(goal, gate + _neighbours(v)[1])
    return v


@pytest.mark.parametrize("iterations", [2, 6, None])
def test_gradient_follows_the_argmax_paths_as_autograd_does(iterations):
    generator = torch.Generator().manual_seed(0)
    goal = torch.randn(3, 7, 9, generator=generator, dtype=torch.float64) * 3
    gate = -torch.rand(3, 7, 9, generator=generator, dtype=torch.float64)
    weights = torch.randn(3, 7, 9, generator=generator, dtype=torch.float64) \
        * (torch.rand(3, 7, 9, generator=generator) < 0.1)
    ours = [goal.clone().requires_grad_(), gate.clone().requires_grad_()]
    autograd = [goal.clone().requires_grad_(), gate.clone().requires_grad_()]
    (propagate(*ours, iterations) * weights).sum().backward()
    (reference_propagate(*autograd, iterations or 63) * weights).sum().backward()
    assert torch.allclose(ours[0].grad, autograd[0].grad)
    assert torch.allclose(ours[1].grad, autograd[1].grad)
    assert ours[1].grad.abs().sum() > 0


def test_planner_is_equivariant_under_the_eight_symmetries():
    torch.manual_seed(0)
    layout = generate_layout(GeneratorConfig(seed=11, height=[18, 18], width=[18, 18]))
    cfg = compose_config(["model=planner", "task_count=2"])
    env = make_env(cfg, num_envs=5, seed=2, layout=layout)
    td = env.reset()
    for _ in range(3):  # a few steps, so that visited cells show
        td = env.step(td.set("action", torch.randint(4, (5,))))["next"]
    net = planner()
    with torch.no_grad():
        net.head[0].weight.normal_()
        q = net(td["observation"])
        for g in range(COUNT):
            turned = net(transform_grid(td["observation"], g))
            assert torch.allclose(turned[:, action_permutation(g)], q, atol=1e-5), g


def test_the_value_cache_is_reused_within_a_search_and_dropped_when_the_weights_change(monkeypatch):
    import wh_rl.learner.planner as module

    calls = []
    real = module.propagate
    monkeypatch.setattr(module, "propagate", lambda *args: calls.append(args[0].shape[0]) or real(*args))
    cfg = compose_config(["model=planner", "layout=small", "task_count=2"])
    env = make_env(cfg, num_envs=4, seed=0)
    td = env.reset()
    net = planner()
    with torch.no_grad():
        net(td["observation"])
        td = env.step(td.set("action", torch.zeros(4, dtype=torch.long)))["next"]
        reused = net(td["observation"][[2, 0]])  # the vehicle moved; the same maps and tasks, reordered
        assert calls == [4]
        net.encoder[-1].bias += 0.1
        changed = net(td["observation"])
        assert calls == [4, 4]
    with torch.enable_grad():
        fresh = net(td["observation"])
    assert torch.allclose(changed, fresh.detach())
    assert reused.shape == (2, 4)


def test_model_keys_are_checked():
    with pytest.raises(ValueError, match=r"model.iterations=0: must be at least 1"):
        ModelConfig(name="planner", iterations=0)
    with pytest.raises(ValueError, match=r"model.precision='bf16': the planner runs in fp32"):
        ModelConfig(name="planner", precision="bf16", channels=[], kernels=[], strides=[], dilations=[])
    with pytest.raises(ValueError, match=r"model.kernels=\[2\]: the planner's encoder needs odd kernels"):
        ModelConfig(name="planner", channels=[4], kernels=[2], strides=[1], dilations=[1])
