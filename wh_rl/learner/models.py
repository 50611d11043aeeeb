"""Q-networks and the policies built on them (TorchRL ``QValueActor`` + ``EGreedyModule``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.modules import EGreedyModule, QValueActor

from wh_rl.common.build_info import cpuinfo_value
from wh_rl.config import RANDOM_MOVE_MASKS, Config, ModelConfig
from wh_rl.learner.planner import ValuePropagationQ

CPU_BF16_FLAGS = frozenset({"amx_bf16", "avx512_bf16"})
"""CPU features (``/proc/cpuinfo`` flags) that compute bfloat16 natively. Without them torch
emulates bf16 autocast: on this project's AVX2 host (AMD EPYC) a recipe update took 9 times as
long in bf16 as in fp32 (``tools/bench_train.py``, docs/benchmarks.md)."""


def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The CPU's feature flags from Linux's ``/proc/cpuinfo`` (none elsewhere)."""
    return frozenset((cpuinfo_value("flags", cpuinfo) or "").split())


def resolve_precision(name: str, device: torch.device) -> str:
    """``model.precision`` on ``device``: ``auto`` is ``bf16`` where bfloat16 is native (a CUDA
    GPU that supports it; a CPU with AMX-BF16 or AVX512-BF16), ``fp32`` elsewhere."""
    if name != "auto":
        return name
    native = torch.cuda.is_bf16_supported() if device.type == "cuda" else bool(CPU_BF16_FLAGS & cpu_flags())
    return "bf16" if native else "fp32"


def with_resolved_precision(cfg: Config, device: torch.device | str) -> Config:
    """``cfg`` as it trains on ``device``: ``model.precision=auto`` replaced by what it means there
    (``resolve_precision``), as kept in checkpoints and compared between runs."""
    if cfg.model.name == "planner":
        return replace(cfg, model=replace(cfg.model, precision="fp32"))
    return replace(cfg, model=replace(cfg.model, precision=resolve_precision(cfg.model.precision, torch.device(device))))


class Precision:
    """``model.precision`` for a network of ``features`` then ``head``: ``bf16`` runs every
    layer but the head's last under bfloat16 autocast on channels-last input (about twice the
    updates per second on a CPU with AMX-BF16) and the last layer in float32, so that Q-values near 1 are not rounded to bfloat16's 8-bit mantissa
    (about 0.004, close to the 0.01 that separates actions)."""

    def __init__(self, name: str):
        self.bf16 = name == "bf16"

    def __call__(self, network: nn.Module, x: torch.Tensor) -> torch.Tensor:
        if not self.bf16:
            return network.head(network.features(x))
        with torch.autocast(x.device.type, dtype=torch.bfloat16):
            hidden = network.head[:-1](network.features(x.contiguous(memory_format=torch.channels_last)))
        return network.head[-1](hidden.float())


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
        spans = [dilation * (kernel - 1) + 1 for kernel, dilation in zip(cfg.kernels, cfg.dilations)]
        side = min_input_side(spans, cfg.strides)
        self.pad_rows, self.pad_cols = max(0, side - height), max(0, side - width)
        layers: list[nn.Module] = []
        channels = in_channels
        for out_channels, kernel, stride, dilation in zip(cfg.channels, cfg.kernels, cfg.strides, cfg.dilations):
            layers += [nn.Conv2d(channels, out_channels, kernel, stride, dilation=dilation), nn.ReLU()]
            channels = out_channels
        rows = conv_output_side(height + self.pad_rows, spans, cfg.strides)
        cols = conv_output_side(width + self.pad_cols, spans, cfg.strides)
        self.features = nn.Sequential(*layers, nn.Flatten())
        self.flat_features = channels * rows * cols
        self.head = nn.Sequential(nn.Linear(self.flat_features, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, num_actions))
        self.precision = Precision(cfg.precision)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        x = observation.to(torch.float32) * self.obs_scale
        if self.pad_rows or self.pad_cols:
            x = nn.functional.pad(x, (0, self.pad_cols, 0, self.pad_rows), value=self.obstacle_value)
        return self.precision(self, x)


class FullyConvolutionalQ(nn.Module):
    """A Q-network for any map size: "same"-padded (dilated) convolutions keep the
    map's size, a 1x1 head gives one Q-value map per action, and the Q-values are read
    at the vehicle's cell of the newest frame. The input is padded with the obstacle
    code, so the map's edge looks like a wall to every layer."""

    def __init__(self, cfg: ModelConfig, in_channels: int, num_actions: int, obstacle_code: int, vehicle_code: int):
        super().__init__()
        self.obs_scale = cfg.obs_scale
        self.obstacle_value = obstacle_code * cfg.obs_scale
        self.vehicle_code = vehicle_code
        self.first_pad = cfg.dilations[0] * (cfg.kernels[0] // 2)
        layers: list[nn.Module] = []
        channels = in_channels
        for i, (out_channels, kernel, dilation) in enumerate(zip(cfg.channels, cfg.kernels, cfg.dilations)):
            padding = 0 if i == 0 else dilation * (kernel // 2)  # the first layer's input is padded by hand
            layers += [nn.Conv2d(channels, out_channels, kernel, dilation=dilation, padding=padding), nn.ReLU()]
            channels = out_channels
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Conv2d(channels, cfg.hidden, 1), nn.ReLU(), nn.Conv2d(cfg.hidden, num_actions, 1))
        self.precision = Precision(cfg.precision)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        x = observation.to(torch.float32) * self.obs_scale
        x = nn.functional.pad(x, (self.first_pad,) * 4, value=self.obstacle_value)
        q_maps = self.precision(self, x)  # [..., A, H, W]
        at_vehicle = (observation[..., -1, :, :] == self.vehicle_code).unsqueeze(-3)
        return (q_maps * at_vehicle).sum((-2, -1))


def make_q_network(cfg: Config, env) -> nn.Module:
    """The configured Q-network for ``env``'s stacked observation, in the precision
    ``model.precision`` resolves to on ``env.device``."""
    frames, height, width = env.observation_spec["observation"].shape[-3:]
    actions, codes = env.action_spec.space.n, cfg.env.codes
    model = with_resolved_precision(cfg, env.device).model
    if model.name == "planner":
        return ValuePropagationQ(model, codes)
    if model.name == "fcn":
        return FullyConvolutionalQ(model, frames, actions, codes.obstacle, codes.vehicle)
    return PaperCNN(model, frames, height, width, actions, codes.obstacle)


def make_actor(cfg: Config, env) -> QValueActor:
    """Greedy policy: ``observation`` -> ``action_value`` -> argmax ``action`` (over the
    moves of ``action_mask`` with ``policy.mask_obstacles``)."""
    network = make_q_network(cfg, env).to(env.device)
    if isinstance(network, (PaperCNN, FullyConvolutionalQ)) and network.precision.bf16:
        network = network.to(memory_format=torch.channels_last)
    return QValueActor(network, in_keys=["observation"], spec=env.full_action_spec_unbatched["action"],
                       action_mask_key="action_mask" if cfg.policy.mask_obstacles else None)


def make_exploration_policy(cfg: Config, env, actor: QValueActor) -> tuple[TensorDictSequential, EGreedyModule]:
    """The actor followed by epsilon-greedy exploration (linear decay over ``anneal_frames``;
    random actions drawn from the env mask that ``exploration.random_moves`` names)."""
    greedy = EGreedyModule(
        spec=env.full_action_spec_unbatched["action"],
        eps_init=cfg.exploration.eps_start,
        eps_end=cfg.exploration.eps_end,
        annealing_num_steps=cfg.exploration.anneal_frames,
        action_mask_key=RANDOM_MOVE_MASKS[cfg.exploration.random_moves],
    )
    return TensorDictSequential(actor, greedy), greedy
