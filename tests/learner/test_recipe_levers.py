"""The training levers of the Table 1 recipe, each against its exact behaviour: the move
masks on scripted positions, random moves drawn from them, the mask in both argmaxes of
the double-DQN target, bfloat16 against float32, the progress bar's budget and the
learning-rate decay over it."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from test_env import DOWN, LEFT, RIGHT, UP, scenario, step
from test_models import LinearQ
from torchrl.collectors import Collector
from torchrl.modules import QValueActor

from wh_rl.config import (
    Config,
    ConfigError,
    ExplorationConfig,
    LayoutConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    PolicyConfig,
    TrainConfig,
)
from wh_rl.learner import models
from wh_rl.learner.loss import (
    AdvantageLearning,
    NStepTransitions,
    TrainingDiverged,
    make_loss,
    make_optimizer,
    one_update,
    scheduled_lr,
)
from wh_rl.learner.models import PaperCNN, make_actor, make_exploration_policy
from wh_rl.learner.progress import BudgetBar, Progress
from wh_rl.warehouse.env import WarehouseEnv
from wh_rl.warehouse.factory import make_env


def masks(td) -> tuple[list[bool], list[bool]]:
    return td["action_mask"][0].tolist(), td["exploration_mask"][0].tolist()


def test_move_masks_on_scripted_positions(tiny_layout):
    # col 012345 / row 1 #..T.# / row 2 #.SS.# / row 3 #T...#: the vehicle starts at (3, 3).
    env = WarehouseEnv(tiny_layout, 1, batch_size=1)
    td = env.reset(scenario(env, [3, 3], [[1, 3]]))
    assert masks(td) == ([False, False, True, True], [False, False, True, True])  # rack above, wall below
    td = step(env, td, RIGHT)  # (3, 4): (3, 3) behind is visited, the wall to the right
    assert masks(td) == ([True, False, True, False], [True, False, False, False])
    td = step(env, td, UP)  # (2, 4): left is the rack
    assert masks(td) == ([True, True, False, False], [True, False, False, False])
    td = step(env, td, DOWN)  # back to (3, 4): every free neighbour visited, so exploration may take any
    assert masks(td) == ([True, False, True, False], [True, False, True, False])
    td = step(env, td, UP)  # a bump into nothing: the masks follow the vehicle, not the action
    td = step(env, td, UP)  # (1, 4)
    assert masks(td) == ([False, True, True, False], [False, False, True, False])


def test_masks_of_a_batch_follow_each_sub_env(tiny_layout):
    env = WarehouseEnv(tiny_layout, 1, batch_size=2)
    td = env.reset(scenario(env, [[3, 3], [1, 1]], [[[1, 3]], [[3, 1]]]))
    assert td["action_mask"].tolist() == [[False, False, True, True], [False, True, False, True]]
    td = step(env, td, LEFT, DOWN)
    assert td["exploration_mask"].tolist() == [[False, False, True, False], [False, True, False, False]]


@pytest.mark.parametrize("random_moves, allowed", [("uniform", {0, 1, 2, 3}), ("free", {2, 3}), ("unvisited", {2})])
def test_random_moves_are_drawn_from_the_configured_mask(tiny_layout, random_moves, allowed):
    cfg = Config(task_count=1, exploration=ExplorationConfig(eps_start=1.0, eps_end=1.0, random_moves=random_moves))
    env = WarehouseEnv(tiny_layout, 1, batch_size=400)
    td = env.reset(scenario(env, [[3, 3]] * 400, [[[1, 3]]] * 400))
    td = step(env, td, *[RIGHT] * 400)
    td = step(env, td, *[LEFT] * 400)  # back at (3, 3): (3, 2) unvisited, (3, 4) visited
    td["observation"] = td["observation"].unsqueeze(1).expand(-1, 4, -1, -1)
    policy, _ = make_exploration_policy(cfg, make_env(Config(task_count=1, layout=LayoutConfig(name="small"))),
                                        QValueActor(LinearQ(), in_keys=["observation"],
                                                    spec=env.full_action_spec_unbatched["action"]))
    torch.manual_seed(0)
    drawn = set(policy(td.clone())["action"].tolist())
    assert drawn == allowed  # all 400 draws inside the mask, every allowed move drawn


def test_unknown_random_moves_is_a_config_error():
    with pytest.raises(ConfigError, match="exploration.random_moves='walls': must be uniform, free or unvisited"):
        ExplorationConfig(random_moves="walls")


def test_uniform_random_moves_under_the_obstacle_mask_is_a_config_error():
    # A uniform move into an obstacle would be stored with the mask's Q-value, finfo.min: the loss is inf.
    with pytest.raises(ConfigError, match="exploration.random_moves='uniform': policy.mask_obstacles=true needs"):
        Config(policy=PolicyConfig(mask_obstacles=True), exploration=ExplorationConfig(random_moves="uniform"))
    assert Config(policy=PolicyConfig(mask_obstacles=True), exploration=ExplorationConfig(random_moves="free"))


def masked_loss_batch(next_mask: list[bool]) -> TensorDict:
    one_hot = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    return TensorDict(
        {
            "observation": one_hot,
            "action": torch.tensor([1]),
            "action_mask": torch.tensor([[True, True, True, True]]),
            "next": {
                "observation": one_hot,
                "action_mask": torch.tensor([next_mask]),
                "reward": torch.tensor([[0.25]]),
                "done": torch.tensor([[False]]),
                "terminated": torch.tensor([[False]]),
            },
        },
        batch_size=[1],
    )


def scripted_masked_loss():
    """A masked double-DQN loss (gamma 0.5) whose online and target networks give the first
    observation the Q-values [1, 2, 3, 9] and [5, 6, 70, 8]."""
    cfg = Config(loss=LossConfig(gamma=0.5), policy=PolicyConfig(mask_obstacles=True),
                 exploration=ExplorationConfig(random_moves="free"))
    env = make_env(Config(task_count=2, layout=LayoutConfig(name="small")), num_envs=1)
    actor = QValueActor(LinearQ(), in_keys=["observation"], spec=env.full_action_spec_unbatched["action"],
                        action_mask_key="action_mask")
    loss_module, _ = make_loss(cfg, actor)
    online = torch.tensor([[1.0, 2.0, 3.0, 9.0], [0.0] * 4, [0.0] * 4, [0.0] * 4])
    target = torch.tensor([[5.0, 6.0, 70.0, 8.0], [0.0] * 4, [0.0] * 4, [0.0] * 4])
    loss_module.value_network_params["module", "0", "module", "weight"].data.copy_(online)
    loss_module.target_value_network_params["module", "0", "module", "weight"].data.copy_(target)
    return loss_module


@pytest.mark.parametrize(
    "next_mask, y",
    [
        ([True, True, True, True], 0.25 + 0.5 * 8.0),  # online argmax 3; target's value of it
        ([True, True, True, False], 0.25 + 0.5 * 70.0),  # 3 masked: online argmax 2 (3.0 > 2.0 > 1.0)
        ([True, True, False, False], 0.25 + 0.5 * 6.0),  # 2 and 3 masked: action 1, never the target's max 70
    ],
)
def test_mask_applies_in_both_argmaxes_of_the_double_dqn_target(next_mask, y):
    loss_module = scripted_masked_loss()
    loss = loss_module(masked_loss_batch(next_mask))["loss"]
    assert loss.item() == pytest.approx((2.0 - y) ** 2)  # Q(s, a=1) = 2.0 online


@pytest.mark.parametrize(
    "mask, gap",
    [
        ([True, True, True, True], 70.0 - 6.0),  # target network at S: V = 70 (action 2), Q(S, 1) = 6
        ([True, True, False, True], 8.0 - 6.0),  # 2 masked at S: V = 8
    ],
)
def test_advantage_learning_subtracts_alpha_times_the_target_networks_gap(mask, gap):
    loss_module = scripted_masked_loss()
    batch = masked_loss_batch([True] * 4)
    batch["action_mask"] = torch.tensor([mask])
    corrected = AdvantageLearning(loss_module, alpha=0.25)(batch)
    assert corrected["next", "reward"].item() == pytest.approx(0.25 - 0.25 * gap)
    y = 0.25 - 0.25 * gap + 0.5 * 8.0  # the double-DQN bootstrap as before: online argmax 3, target 8
    assert loss_module(corrected)["loss"].item() == pytest.approx((2.0 - y) ** 2)


def test_advantage_learning_outside_0_1_is_a_config_error():
    with pytest.raises(ConfigError, match=r"loss.advantage_learning=1.0: must lie in \[0, 1\) \(0: off\)"):
        LossConfig(advantage_learning=1.0)


def test_masked_actor_never_picks_a_blocked_move():
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"), policy=PolicyConfig(mask_obstacles=True),
                 exploration=ExplorationConfig(random_moves="free"))
    env = make_env(cfg, num_envs=64, seed=3)
    actor = make_actor(cfg, env)
    torch.manual_seed(0)
    td = env.reset()
    for _ in range(20):
        td = actor(td)
        assert td["action_mask"].gather(1, td["action"].unsqueeze(1)).all()
        td = env.step(td)["next"]
        assert (td["reward"] != cfg.env.rewards.obstacle).all()  # no bumps


def test_n_step_transitions_carry_the_mask_of_their_next_state():
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"))
    cfg.env.num_envs = cfg.collector.frames_per_batch = 8
    env = make_env(cfg, seed=5)
    policy, _ = make_exploration_policy(cfg, env, make_actor(cfg, env))
    collector = Collector(env, policy, frames_per_batch=8, total_frames=8 * 40, auto_register_policy_transforms=False)
    n_step = NStepTransitions(3, 0.99)
    for data in collector:
        out = n_step(data)
        if out is None:
            continue
        # the mask is a function of the state: recompute it from the vehicle cell of the next observation
        vehicle = (out["next", "observation"][:, -1] == cfg.env.codes.vehicle).flatten(1).int().argmax(1)
        walkable = env.base_env.layout.pathway.flatten()
        width = env.base_env.layout.width
        neighbours = vehicle.unsqueeze(1) + torch.tensor([-width, width, -1, 1])
        assert torch.equal(out["next", "action_mask"], walkable[neighbours])
    collector.shutdown()


def test_bf16_q_values_match_fp32_within_0_02():
    """bf16 autocast (weights float32, last layer float32) against float32 on observations of
    the paper layout: Q-values differ by at most 0.02 at initialisation and keep their dtype."""
    torch.manual_seed(0)
    cfg = Config()
    env = make_env(cfg, num_envs=64, seed=1)
    obs = env.reset()["observation"]
    fp32 = PaperCNN(cfg.model, 4, 26, 26, 4, obstacle_code=-1)
    bf16 = PaperCNN(ModelConfig(precision="bf16"), 4, 26, 26, 4, obstacle_code=-1)
    bf16.load_state_dict(fp32.state_dict())  # same weights, same state-dict keys
    exact, rounded = fp32(obs), bf16.to(memory_format=torch.channels_last)(obs)
    assert rounded.dtype == torch.float32
    assert (exact - rounded).abs().max().item() < 0.02
    assert not torch.equal(exact, rounded)  # bf16 did run


@pytest.mark.parametrize("flags, resolved", [
    ({"avx2", "amx_bf16", "amx_tile"}, "bf16"), ({"avx512f", "avx512_bf16"}, "bf16"), ({"avx2", "fma", "avx512f"}, "fp32")])
def test_auto_precision_is_bf16_only_on_a_cpu_that_computes_it_natively(monkeypatch, flags, resolved):
    monkeypatch.setattr(models, "cpu_flags", lambda: frozenset(flags))
    cpu = torch.device("cpu")
    assert [models.resolve_precision(name, cpu) for name in ("auto", "fp32", "bf16")] == [resolved, "fp32", "bf16"]
    cfg = Config(model=ModelConfig(precision="auto"))
    network = make_actor(cfg, make_env(cfg, num_envs=2, seed=0)).module[0].module
    assert network.precision.bf16 == (resolved == "bf16")
    assert network.features[0].weight.is_contiguous(memory_format=torch.channels_last) == (resolved == "bf16")


@pytest.mark.parametrize("supported, resolved", [(True, "bf16"), (False, "fp32")])
def test_auto_precision_on_a_gpu_asks_cuda_whether_it_supports_bf16(monkeypatch, supported, resolved):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda: supported)
    monkeypatch.setattr(models, "cpu_flags", lambda: frozenset({"amx_bf16"}))  # the CPU's flags do not count on a GPU
    assert models.resolve_precision("auto", torch.device("cuda", 0)) == resolved


def test_cpu_flags_are_read_from_cpuinfo_and_empty_without_it(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2 fma\n\nprocessor\t: 1\nflags\t\t: fpu avx2 fma\n")
    assert models.cpu_flags(cpuinfo) == frozenset({"fpu", "avx2", "fma"})
    assert models.cpu_flags(tmp_path / "absent") == frozenset()


def paper_cnn_loss_and_batches(updates: int):
    """The recipe's double-DQN loss on the paper CNN (fp32) and ``updates`` replay-sized
    batches of paper-layout transitions."""
    torch.manual_seed(0)
    cfg = Config()
    cfg.model.precision = "fp32"
    env = make_env(cfg, num_envs=16, seed=3)
    data = env.rollout(8, break_when_any_done=False).reshape(-1)
    batches = [data[torch.randint(data.shape[0], (32,))] for _ in range(updates)]
    return cfg, make_loss(cfg, make_actor(cfg, env))[0], batches


def adam_steps(cfg, loss_module, batches, fused: bool):
    """The online network's parameters after one training update per batch from the same weights."""
    start = {k: v.clone() for k, v in loss_module.state_dict().items()}
    cfg.optim.fused = fused
    optimizer = make_optimizer(cfg, loss_module)
    for batch in batches:
        one_update(cfg, loss_module, optimizer, None, batch.clone())
    after = [p.detach().clone() for p in loss_module.parameters()]
    loss_module.load_state_dict(start)
    return after, optimizer


def test_fused_adam_makes_the_per_tensor_update_within_1e_5():
    """Ten updates of the paper CNN from the same weights: the fused and the per-tensor Adam
    end within 1e-5 of each other in every weight, while each moved every layer by far more."""
    cfg, loss_module, batches = paper_cnn_loss_and_batches(10)
    before = [p.detach().clone() for p in loss_module.parameters()]
    fused, optimizer = adam_steps(cfg, loss_module, batches, fused=True)
    per_tensor, _ = adam_steps(cfg, loss_module, batches, fused=False)
    assert optimizer.param_groups[0]["fused"] is True
    assert max((a - b).abs().max().item() for a, b in zip(fused, per_tensor)) < 1e-5
    assert min((a - b).abs().max().item() for a, b in zip(fused, before)) > 1e-4


def test_a_loss_that_is_not_finite_stops_the_update_before_it_reaches_the_weights():
    cfg, loss_module, batches = paper_cnn_loss_and_batches(2)
    optimizer = make_optimizer(cfg, loss_module)
    one_update(cfg, loss_module, optimizer, None, batches[0])
    weights = [p.detach().clone() for p in loss_module.parameters()]
    moments = [optimizer.state[p]["exp_avg"].clone() for p in loss_module.parameters()]
    batches[1]["next", "reward"][0] = float("inf")
    with pytest.raises(TrainingDiverged, match="^the loss became inf$"):
        one_update(cfg, loss_module, optimizer, None, batches[1])
    assert all(torch.equal(a, p) for a, p in zip(weights, loss_module.parameters()))
    assert all(torch.equal(m, optimizer.state[p]["exp_avg"]) for m, p in zip(moments, loss_module.parameters()))
    assert optimizer.state[next(loss_module.parameters())]["step"].item() == 1.0


@pytest.mark.parametrize("saved, wanted", [(False, True), (True, False)])
def test_a_resumed_optimizer_keeps_its_moments_and_takes_the_configs_fused_flag(saved, wanted):
    cfg, loss_module, batches = paper_cnn_loss_and_batches(2)
    _, optimizer = adam_steps(cfg, loss_module, batches, fused=saved)
    cfg.optim.fused = wanted
    resumed = make_optimizer(cfg, loss_module, optimizer.state_dict())
    assert resumed.param_groups[0]["fused"] is wanted
    for p_old, p_new in zip(optimizer.param_groups[0]["params"], resumed.param_groups[0]["params"]):
        old, new = optimizer.state[p_old], resumed.state[p_new]
        assert new["step"].item() == 2.0
        assert torch.equal(old["exp_avg"], new["exp_avg"]) and torch.equal(old["exp_avg_sq"], new["exp_avg_sq"])
    loss_module(batches[0])["loss"].backward()
    resumed.step()  # the saved state serves the other kernel
    assert resumed.state[resumed.param_groups[0]["params"][0]]["step"].item() == 3.0


def test_unknown_precision_is_a_config_error():
    with pytest.raises(ConfigError, match="model.precision='fp16': must be fp32, bf16 or auto"):
        ModelConfig(precision="fp16")


@pytest.mark.parametrize(
    "progress, shown",
    [
        (Progress(replications=100, frames=5_000, wall_seconds=60.0), "minutes 1.0/30"),
        (Progress(replications=100, frames=250_000, wall_seconds=60.0), "action steps 250,000/300,000"),
        (Progress(replications=79_000, frames=250_000, wall_seconds=60.0), "replications 79,000/80,000"),
    ],
)
def test_progress_bar_follows_the_budget_that_ends_the_run_first(progress, shown):
    cfg = Config(train=TrainConfig(replications=80_000, max_frames=300_000, max_minutes=30))
    bar = BudgetBar(cfg, progress, enabled=False)
    assert bar.description == shown
    bar.close()


def test_progress_bar_shows_no_loss_before_the_first_update_nor_accuracy_before_the_first_evaluation():
    bar = BudgetBar(Config(), Progress(), enabled=False)
    bar.set_postfix(40, 1.0, float("nan"), None)  # warm-up, or a resumed run refilling its buffer
    assert bar.postfix == {"frames": 40, "eps": "1.000", "loss": "-", "acc0": "-"}
    bar.set_postfix(52_000, 0.05, 0.012345, 87.0)
    assert bar.postfix == {"frames": 52_000, "eps": "0.050", "loss": "0.0123", "acc0": "87.0%"}
    bar.close()


@pytest.mark.parametrize(
    "share, lr",
    [(0.0, 1e-3), (0.5, 1e-3), (0.75, 5.5e-4), (1.0, 1e-4), (1.2, 1e-4)],
)
def test_learning_rate_falls_linearly_from_the_decay_start_to_the_budget_end(share, lr):
    cfg = Config(optim=OptimConfig(lr=1e-3, lr_end=1e-4, lr_decay_from=0.5))
    assert scheduled_lr(cfg, share) == pytest.approx(lr, rel=1e-12)


def test_learning_rate_without_an_end_is_constant():
    cfg = Config(optim=OptimConfig(lr=1e-3))
    assert [scheduled_lr(cfg, share) for share in (0.0, 0.9, 1.0)] == [1e-3, 1e-3, 1e-3]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(lr=1e-3, lr_end=2e-3), r"optim.lr_end=0.002: must lie in \[0, optim.lr=0.001\]"),
        (dict(lr=1e-3, lr_end=-1.0), r"optim.lr_end=-1.0: must lie in \[0, optim.lr=0.001\]"),
        (dict(lr_decay_from=1.0), r"optim.lr_decay_from=1.0: must lie in \[0, 1\)"),
    ],
)
def test_bad_learning_rate_schedule_is_a_config_error(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        OptimConfig(**kwargs)


def test_optimal_action_values_on_a_scripted_position(tiny_layout):
    # Vehicle (3, 3), task (1, 3): 4 steps away via (3, 4), (2, 4), (1, 4); 6 via the left side.
    env = WarehouseEnv(tiny_layout, 1, batch_size=1)
    env.reset(scenario(env, [3, 3], [[1, 3]]))
    gamma = 0.9

    def value(d):  # d - 1 step costs, then the task reward
        return sum(-0.01 * gamma**i for i in range(d - 1)) + gamma ** (d - 1) * 1.0

    expected = [-1 + gamma * value(4), -1 + gamma * value(4), -0.01 + gamma * value(5), -0.01 + gamma * value(3)]
    assert env.optimal_action_values(gamma)[0].tolist() == pytest.approx(expected, abs=1e-6)
    assert env.nearest_task_distances()[0].tolist() == [4, 4, 5, 3, 4]  # up, down bump; left, right; here
    td = step(env, scenario(env, [3, 3], [[1, 3]]), RIGHT)
    td = step(env, td, UP)
    td = step(env, td, UP)  # (1, 4), next to the task: moving left reaches it
    q = env.optimal_action_values(1.0)[0].tolist()
    assert env.nearest_task_distances()[0].tolist() == [1, 2, 0, 1, 1]
    assert q == pytest.approx([-1 + value(1), -0.01 + (-0.01 + 1.0), 1.0, -1 + value(1)], abs=1e-6)


def test_the_default_run_is_the_planner_table1_the_recipe_and_experiment_paper_the_literal_reading():
    from wh_rl.config import compose_config

    planner = compose_config(["task_count=4"])
    assert (planner.experiment, planner.model.name, planner.layout.name, planner.task_count) == (
        "planner", "planner", "paper", 4)
    assert (planner.loss.double_dqn, planner.env.frame_stack, planner.env.max_steps) == (True, 4, 250)
    assert (planner.eval.final_blocks, planner.eval.block_size) == (100, 100)  # the Table 1 protocol at the end
    assert (planner.train.max_frames, planner.optim.lr, planner.optim.lr_end) == (90_000, 0.001, 0.0001)
    assert compose_config(["model=fcn"]).model.name == "fcn"  # the model group still overrides
    default = compose_config(["experiment=table1", "task_count=4"])
    paper = compose_config(["experiment=paper"])
    assert (default.experiment, default.model.name, default.model.precision, default.policy.mask_obstacles) == (
        "table1", "paper_cnn", "auto", True)
    assert (default.exploration.random_moves, default.loss.n_steps) == ("unvisited", 3)
    assert (default.train.max_frames, default.train.max_minutes) == (1_300_000, None)  # a budget in action steps
    assert (default.loss.target_update_frames, default.env.max_steps, default.loss.double_dqn) == (10_000, 250, True)
    assert (paper.experiment, paper.model.precision, paper.policy.mask_obstacles) == ("paper", "fp32", False)
    assert (paper.exploration.random_moves, paper.loss.n_steps) == ("uniform", 1)
    assert (paper.train.replications, paper.train.max_frames, paper.train.max_minutes) == (80_000, None, None)
    assert (default.loss.gamma, default.loss.advantage_learning, paper.loss.gamma, paper.loss.advantage_learning) == (
        0.95, 0.9, 0.99, 0.0)
