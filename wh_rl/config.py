"""Structured-config schemas (Hydra/OmegaConf dataclasses) and their validation.

The schemas type every key, so Hydra rejects an unknown key or a wrong type
(``task_count=abc``) while composing; ``validate`` then checks ranges and returns
the config as plain dataclasses. Each range error names the key at fault.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

SCHEMA_NAME = "wh_rl_schema"


class ConfigError(ValueError):
    """A configuration value out of range; the message names the key."""


def _require(ok: bool, key: str, value: Any, why: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r}: {why}")


@dataclass
class LayoutConfig:
    """A layout option of ``conf/layout/`` or, with ``path``, a user's own map file."""

    name: str = "paper"
    cell_ft: float = 5.0
    map: Optional[str] = None
    path: Optional[str] = None


@dataclass
class RewardsConfig:
    """One reward event per step (DESIGN.md)."""

    task: float = 1.0
    obstacle: float = -1.0
    revisit: float = -0.05
    step: float = -0.01


@dataclass
class CodesConfig:
    """Observation codes of one grid plane (vehicle over task over visited)."""

    free: int = 0
    obstacle: int = -1
    visited: int = -5
    task: int = 100
    vehicle: int = 33


@dataclass
class EnvConfig:
    num_envs: int = 32
    max_steps: int = 250
    frame_stack: int = 4
    rewards: RewardsConfig = field(default_factory=RewardsConfig)
    codes: CodesConfig = field(default_factory=CodesConfig)

    def __post_init__(self) -> None:
        _require(self.num_envs >= 1, "env.num_envs", self.num_envs, "must be at least 1")
        _require(self.max_steps >= 1, "env.max_steps", self.max_steps, "must be at least 1")
        _require(self.frame_stack >= 1, "env.frame_stack", self.frame_stack, "must be at least 1")


@dataclass
class Config:
    """The whole run. Groups: ``layout``, ``model``, ``experiment`` (presets)."""

    task_count: int = 4
    seed: int = 0
    device: str = "auto"
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    env: EnvConfig = field(default_factory=EnvConfig)

    def __post_init__(self) -> None:
        _require(self.task_count >= 1, "task_count", self.task_count, "must be at least 1")
        _require(self.device in ("auto", "cpu") or self.device.startswith("cuda"), "device", self.device,
                 "must be cpu, cuda, cuda:N or auto")


def register_schemas() -> None:
    """Store the schema under its own name (not inside a group, so that ``glob(*)``
    sweeps over a group never pick it up)."""
    ConfigStore.instance().store(name=SCHEMA_NAME, node=Config)


def validate(cfg: DictConfig | Config) -> Config:
    """Check ranges and return the config as dataclasses (raises ``ConfigError``)."""
    if isinstance(cfg, Config):
        return cfg
    return OmegaConf.to_object(cfg)
