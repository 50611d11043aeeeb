"""Q-networks and the policies built on them (TorchRL ``QValueActor`` + ``EGreedyModule``)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import EGreedyModule, QValueActor

from wh_rl.config import Config, ModelConfig


def conv_output_side(side: int, kernels, strides) -> int:
    """Spatial size after a stack of unpadded convolutions."""
    for kernel, stride in zip(kernels, strides):
        side = (side - kernel) // stride + 1
    return side


def min_input_side(kernels, strides) -> int:
    """Smallest input side for which every convolution still has a 1-cell output."""
    side = 1
    for kernel, stride in zip(reversed(kernels), reversed(strides)):
        side = (side - 1) * stride + kernel
    return side


class PaperCNN(nn.Module):
    """The paper's network (Li et al. 2018, Figure 4).

    For a 4x26x26 input: conv 32@7x7/1 -> 20x20, conv 64@4x4/2 -> 9x9, conv
    64@3x3/1 -> 7x7, flatten 3136, FC 512, one Q-value per action; ReLU between
    layers. Observations arrive as integer codes and are cast and multiplied by
    ``obs_scale`` here (the replay buffer keeps int8). A map smaller than the
    convolutions need (``min_input_side``) is padded with the obstacle code, so
    the same architecture serves any layout size.
    """

    def __init__(self, cfg: ModelConfig, in_channels: int, height: int, width: int, num_actions: int, obstacle_code: int):
        super().__init__()
        self.obs_scale = cfg.obs_scale
        self.obstacle_value = obstacle_code * cfg.obs_scale
        side = min_input_side(cfg.kernels, cfg.strides)
        self.pad_rows, self.pad_cols = max(0, side - height), max(0, side - width)
        layers: list[nn.Module] = []
        channels = in_channels
        for out_channels, kernel, stride in zip(cfg.channels, cfg.kernels, cfg.strides):
            layers += [nn.Conv2d(channels, out_channels, kernel, stride), nn.ReLU()]
            channels = out_channels
        rows = conv_output_side(height + self.pad_rows, cfg.kernels, cfg.strides)
        cols = conv_output_side(width + self.pad_cols, cfg.kernels, cfg.strides)
        self.features = nn.Sequential(*layers, nn.Flatten())
        self.flat_features = channels * rows * cols
        self.head = nn.Sequential(nn.Linear(self.flat_features, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, num_actions))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        x = observation.to(torch.float32) * self.obs_scale
        if self.pad_rows or self.pad_cols:
            x = nn.functional.pad(x, (0, self.pad_cols, 0, self.pad_rows), value=self.obstacle_value)
        return self.head(self.features(x))


def make_q_network(cfg: Config, env) -> nn.Module:
    """The configured Q-network for ``env``'s stacked observation."""
    frames, height, width = env.observation_spec["observation"].shape[-3:]
    if cfg.model.name != "paper_cnn":
        raise ValueError(f"model.name={cfg.model.name!r}: unknown network (available: paper_cnn)")
    return PaperCNN(cfg.model, frames, height, width, env.action_spec.space.n, cfg.env.codes.obstacle)


def make_actor(cfg: Config, env) -> QValueActor:
    """Greedy policy: ``observation`` -> ``action_value`` -> argmax ``action``."""
    network = make_q_network(cfg, env).to(env.device)
    return QValueActor(network, in_keys=["observation"], spec=env.full_action_spec_unbatched["action"])


def make_exploration_policy(cfg: Config, env, actor: QValueActor) -> tuple[TensorDictSequential, EGreedyModule]:
    """The actor followed by epsilon-greedy exploration (linear decay over ``anneal_frames``)."""
    greedy = EGreedyModule(
        spec=env.full_action_spec_unbatched["action"],
        eps_init=cfg.exploration.eps_start,
        eps_end=cfg.exploration.eps_end,
        annealing_num_steps=cfg.exploration.anneal_frames,
    )
    return TensorDictSequential(actor, greedy), greedy
