"""``make_env``: the warehouse env a config describes, wrapped in TorchRL's transforms (frame stacking, the
step limit, the return), and what it reads off the config: the map or maps and the frame they are padded
to, the curriculum's share of the maps, the device."""

from __future__ import annotations

import torch
from torchrl.envs import CatFrames, Compose, RewardSum, StepCounter, TransformedEnv, UnsqueezeTransform

from wh_rl.config import Config, ConfigError
from wh_rl.warehouse.env import WarehouseEnv
from wh_rl.warehouse.generator import generate_layouts
from wh_rl.warehouse.layout import Layout
from wh_rl.warehouse.maps import layout_from_config


def resolve_device(name: str) -> torch.device:
    """``auto`` picks CUDA when present; ``cuda`` without a GPU is a ``ConfigError``, so the
    entry points report it in one line."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r}: no CUDA device is available (use device=cpu or device=auto)")
    return torch.device(name)


def env_layouts(cfg: Config) -> tuple[Layout | list[Layout], tuple[int, int] | None]:
    """The configured map(s) and the frame they are padded to (``configured_frame``); a
    curriculum's maps ordered by their pathway cells, smallest first."""
    generator = cfg.layout.generator
    if generator is not None and generator.count > 1:
        layouts = generate_layouts(generator, cell_ft=cfg.layout.cell_ft, task_count=cfg.task_count)
        if cfg.env.curriculum_frames:
            layouts.sort(key=lambda each: each.num_pathway_cells)
        return layouts, configured_frame(cfg)
    return layout_from_config(cfg.layout), configured_frame(cfg)


CURRICULUM_START = 0.1
"""The share of a curriculum's maps (the smallest) drawn from at the first action step."""


def curriculum_share(cfg: Config, frames: int) -> float:
    """The share of the maps, smallest first, that resets draw from after ``frames`` action steps:
    ``CURRICULUM_START`` at first, rising linearly to all of them at ``env.curriculum_frames``
    (1 throughout without a curriculum)."""
    if not cfg.env.curriculum_frames:
        return 1.0
    return min(1.0, CURRICULUM_START + (1 - CURRICULUM_START) * frames / cfg.env.curriculum_frames)


def configured_frame(cfg: Config) -> tuple[int, int] | None:
    """``env.frame`` when set; for a generated set (``layout.generator.count`` > 1) its
    largest allowed size; otherwise none (a single map keeps its own size)."""
    generator = cfg.layout.generator
    if cfg.env.frame is not None:
        return tuple(cfg.env.frame)
    if generator is not None and generator.count > 1:
        return generator.height[1], generator.width[1]
    return None


def input_frame(cfg: Config) -> tuple[int, int]:
    """The (height, width) of the observations ``cfg`` trains on: its frame, else its map's
    size (without generating a map set)."""
    frame = configured_frame(cfg)
    if frame is not None:
        return frame
    layout = layout_from_config(cfg.layout)
    return layout.height, layout.width


def make_env(cfg: Config, *, num_envs: int | None = None, seed: int | None = None,
             layout: Layout | None = None) -> TransformedEnv:
    """The env used for training and evaluation, wrapped in TorchRL transforms.

    ``layout`` replaces the configured map(s) (padded to ``env.frame`` when set): a
    trained policy scored on a map it never saw.

    ``observation`` becomes ``[B, frame_stack, H, W]`` (oldest frame first, int8
    codes: the network casts and scales them, so replay buffers store a quarter of
    float32's bytes); ``StepCounter`` truncates at ``env.max_steps``; ``RewardSum``
    keeps each replication's return in ``episode_reward``.
    """
    if layout is None:
        layouts, frame = env_layouts(cfg)
    else:
        layouts, frame = layout, None if cfg.env.frame is None else tuple(cfg.env.frame)
    base = WarehouseEnv(
        layouts,
        cfg.task_count,
        batch_size=num_envs or cfg.env.num_envs,
        layout_sampling=cfg.env.layout_sampling,
        min_task_count=cfg.env.min_task_count,
        frame=frame,
        device=resolve_device(cfg.device),
        rewards=cfg.env.rewards,
        codes=cfg.env.codes,
        seed=cfg.seed if seed is None else seed,
    )
    return TransformedEnv(
        base,
        Compose(
            UnsqueezeTransform(-3, in_keys=["observation"]),
            CatFrames(N=cfg.env.frame_stack, dim=-3, in_keys=["observation"]),
            StepCounter(max_steps=cfg.env.max_steps),
            RewardSum(),
        ),
    )
