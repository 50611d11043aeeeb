"""The paper's CNN, the double-DQN target and the target-copy interval."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from wh_rl.config import Config, LayoutConfig
from wh_rl.learner.loss import make_loss
from wh_rl.learner.models import PaperCNN, make_actor, min_input_side
from wh_rl.warehouse.factory import make_env


def shapes(network: PaperCNN, x: torch.Tensor) -> list[tuple[int, ...]]:
    out = []
    for layer in list(network.features) + list(network.head):
        x = layer(x)
        if not isinstance(layer, nn.ReLU):
            out.append(tuple(x.shape[1:]))
    return out


def test_paper_cnn_layer_shapes_for_26x26():
    cfg = Config()
    network = PaperCNN(cfg.model, 4, 26, 26, 4, obstacle_code=-1)
    x = torch.zeros(2, 4, 26, 26)
    assert shapes(network, x) == [(32, 20, 20), (64, 9, 9), (64, 7, 7), (3136,), (512,), (4,)]
    assert network.flat_features == 3136
    assert sum(p.numel() for p in network.parameters()) == 1_684_260


def test_small_maps_are_padded_with_the_obstacle_code():
    cfg = Config()
    assert min_input_side(cfg.model.kernels, cfg.model.strides) == 14
    network = PaperCNN(cfg.model, 4, 10, 10, 4, obstacle_code=-1)
    assert (network.pad_rows, network.pad_cols) == (4, 4)
    assert network(torch.zeros(3, 4, 10, 10, dtype=torch.int8)).shape == (3, 4)
    wide = PaperCNN(cfg.model, 4, 20, 34, 4, obstacle_code=-1)
    assert wide.flat_features == 64 * 4 * 11  # 20x34 -> 14x28 -> 6x13 -> 4x11
    assert wide(torch.zeros(1, 4, 20, 34)).shape == (1, 4)


def test_observation_is_cast_and_scaled():
    cfg = Config()
    network = PaperCNN(cfg.model, 4, 26, 26, 4, obstacle_code=-1)
    codes = torch.randint(-5, 100, (2, 4, 26, 26), dtype=torch.int8)
    direct = network.head(network.features(codes.float() * cfg.model.obs_scale))
    assert torch.allclose(network(codes), direct)


class LinearQ(nn.Module):
    """Q(s, a) = s @ W: lets the test set online and target values by hand."""

    def __init__(self):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(4, 4))

    def forward(self, observation):
        return observation.float().flatten(1)[:, :4] @ self.weight


def test_double_dqn_target_uses_online_argmax_and_target_value():
    from torchrl.modules import QValueActor

    cfg = Config()
    cfg.loss.gamma = 0.5
    env = make_env(Config(task_count=2, layout=LayoutConfig(name="small")), num_envs=1)
    actor = QValueActor(LinearQ(), in_keys=["observation"], spec=env.full_action_spec_unbatched["action"])
    loss_module, _ = make_loss(cfg, actor)
    online = torch.tensor([[1.0, 2.0, 3.0, 9.0], [0.0] * 4, [0.0] * 4, [0.0] * 4])  # argmax at s' is action 3
    target = torch.tensor([[5.0, 6.0, 70.0, 8.0], [0.0] * 4, [0.0] * 4, [0.0] * 4])  # max would be action 2
    loss_module.value_network_params["module", "0", "module", "weight"].data.copy_(online)
    loss_module.target_value_network_params["module", "0", "module", "weight"].data.copy_(target)
    one_hot = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    batch = TensorDict(
        {
            "observation": one_hot,
            "action": torch.tensor([1]),
            "next": {
                "observation": one_hot,
                "reward": torch.tensor([[0.25]]),
                "done": torch.tensor([[False]]),
                "terminated": torch.tensor([[False]]),
            },
        },
        batch_size=[1],
    )
    loss = loss_module(batch)["loss"]
    y = 0.25 + 0.5 * 8.0  # target net's value of the online argmax (action 3), not its own max 70
    assert loss.item() == pytest.approx((2.0 - y) ** 2)
    batch["next", "terminated"] = batch["next", "done"] = torch.tensor([[True]])
    assert loss_module(batch)["loss"].item() == pytest.approx((2.0 - 0.25) ** 2)


@pytest.mark.parametrize("frames_per_batch", [16, 40])
def test_target_copied_every_10000_action_steps(frames_per_batch):
    cfg = Config(task_count=2, layout=LayoutConfig(name="small"))
    cfg.env.num_envs = cfg.collector.frames_per_batch = frames_per_batch
    env = make_env(cfg, num_envs=1)
    loss_module, updater = make_loss(cfg, make_actor(cfg, env))
    online = loss_module.value_network_params.flatten_keys()
    target = loss_module.target_value_network_params.flatten_keys()
    copies = []
    for batch in range(1, 30_000 // frames_per_batch + 1):
        for value in online.values():
            value.data.add_(1.0)  # an "optimizer step": online drifts away from the target
        updater.step()
        if all(torch.equal(online[k], target[k]) for k in online.keys()):
            copies.append(batch * frames_per_batch)
    assert copies == [10_000, 20_000, 30_000]


def test_fully_convolutional_q_runs_on_any_map_size_and_reads_the_vehicle_cell():
    from wh_rl.config import Config, LayoutConfig, ModelConfig
    from wh_rl.learner.models import FullyConvolutionalQ, make_q_network
    from wh_rl.warehouse.factory import make_env

    fcn = ModelConfig(name="fcn", channels=[8, 8], kernels=[3, 3], strides=[1, 1], dilations=[1, 2], hidden=16)
    torch.manual_seed(0)
    networks = {}
    for name in ("small", "paper"):
        cfg = Config(task_count=2, layout=LayoutConfig(name=name), model=fcn)
        env = make_env(cfg, num_envs=3, seed=1)
        net = networks.setdefault("fcn", make_q_network(cfg, env))  # one network, two map sizes
        assert isinstance(net, FullyConvolutionalQ)
        obs = env.reset()["observation"]
        q = net(obs)
        assert q.shape == (3, 4)
        # the Q-values are the Q-value maps at the vehicle's cell of the newest frame
        x = torch.nn.functional.pad(obs.float() * 0.1, (1, 1, 1, 1), value=-0.1)
        q_maps = net.head(net.features(x))
        cell = (obs[:, -1] == 33).flatten(1).int().argmax(1)  # the vehicle's flat index
        rows, cols = cell // obs.shape[-1], cell % obs.shape[-1]
        assert torch.allclose(q, q_maps[torch.arange(3), :, rows, cols], atol=1e-6)
    assert sum(p.numel() for p in networks["fcn"].parameters()) < 5_000


def test_model_config_errors_name_the_key():
    from wh_rl.config import ConfigError, ModelConfig

    with pytest.raises(ConfigError, match="model.name='resnet': must be paper_cnn, fcn or planner"):
        ModelConfig(name="resnet")
    with pytest.raises(ConfigError, match="model.strides=\\[1, 2, 1\\]: fcn needs strides of 1 and odd kernels"):
        ModelConfig(name="fcn", kernels=[3, 3, 3])
