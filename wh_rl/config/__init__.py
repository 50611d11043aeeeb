"""Structured-config schemas (Hydra/OmegaConf dataclasses) and their validation.

The schemas type every key, so Hydra rejects an unknown key or a wrong type
(``task_count=abc``) while composing; ``validate`` then checks ranges and returns
the config as plain dataclasses. Each range error names the key at fault.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Optional

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from wh_rl.common.paths import config_dir
from wh_rl.config.checks import ConfigError, one_of, require, require_device
from wh_rl.config.learner import (
    MODEL_NAMES,
    PRECISIONS,
    RANDOM_MOVE_MASKS,
    WEIGHTS,
    BufferConfig,
    CheckpointConfig,
    CollectorConfig,
    EvalConfig,
    ExplorationConfig,
    LoggerConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    PolicyConfig,
    TraceConfig,
    TrainConfig,
)
from wh_rl.config.traces import LiveConfig
from wh_rl.config.warehouse import (
    HELDOUT_SEEDS,
    LARGE_SEEDS,
    LONG_SEEDS,
    MAX_SIDE,
    RESERVED_SEEDS,
    SUITES,
    CodesConfig,
    EnvConfig,
    GeneratorConfig,
    LayoutConfig,
    RewardsConfig,
)

__all__ = [  # the run's schema, and the areas' schemas it is composed of
    "SCHEMA_NAME", "EVALUATE_SCHEMA_NAME", "Config", "EvaluateConfig", "EvaluateTraceConfig", "register_schemas",
    "compose_config", "config_from_saved", "validate", "ConfigError",
    "MODEL_NAMES", "PRECISIONS", "RANDOM_MOVE_MASKS", "WEIGHTS", "BufferConfig", "CheckpointConfig", "CollectorConfig",
    "EvalConfig", "ExplorationConfig", "LoggerConfig", "LossConfig", "ModelConfig", "OptimConfig", "PolicyConfig",
    "TraceConfig", "TrainConfig", "HELDOUT_SEEDS", "LARGE_SEEDS", "LONG_SEEDS", "MAX_SIDE", "RESERVED_SEEDS", "SUITES", "CodesConfig",
    "EnvConfig", "GeneratorConfig", "LayoutConfig", "RewardsConfig",
]


SCHEMA_NAME = "wh_rl_schema"


EVALUATE_SCHEMA_NAME = "wh_rl_evaluate_schema"


@dataclass
class Config:
    """The whole run. Groups: ``layout``, ``model``, ``experiment`` (presets)."""

    experiment: str = "paper"
    task_count: int = 4
    seed: int = 0
    device: str = "auto"
    resume: Optional[str] = None
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    trace: TraceConfig = field(default_factory=TraceConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)

    def __post_init__(self) -> None:
        require(self.task_count >= 1, "task_count", self.task_count, "must be at least 1")
        require(self.env.min_task_count is None or 1 <= self.env.min_task_count <= self.task_count,
                 "env.min_task_count", self.env.min_task_count,
                 f"must lie in [1, task_count={self.task_count}] (or null: always task_count tasks)")
        require(not (self.trace.every and self.env.min_task_count is not None), "trace.every", self.trace.every,
                 "training traces record a fixed number of tasks (env.min_task_count=null)")
        require_device("device", self.device)
        require(self.collector.frames_per_batch % self.env.num_envs == 0, "collector.frames_per_batch",
                 self.collector.frames_per_batch, f"must be a multiple of env.num_envs={self.env.num_envs}")
        require(self.loss.target_update_frames % self.collector.frames_per_batch == 0, "loss.target_update_frames",
                 self.loss.target_update_frames,
                 f"must be a multiple of collector.frames_per_batch={self.collector.frames_per_batch} "
                 "(the target is copied between collected batches)")
        require(not (self.policy.mask_obstacles and self.exploration.random_moves == "uniform"),
                 "exploration.random_moves", self.exploration.random_moves,
                 "policy.mask_obstacles=true needs random moves the mask allows (free or unvisited): a uniform "
                 "move into an obstacle has no Q-value under the mask")
        generator = self.layout.generator
        if generator is not None:
            seeds = range(generator.seed, generator.seed + generator.count)
            apart = seeds.stop <= RESERVED_SEEDS.start or seeds.start >= RESERVED_SEEDS.stop
            require(apart, "layout.generator.seed", generator.seed,
                     f"seeds {seeds.start}..{seeds.stop - 1} overlap the held-out suites' seeds "
                     f"{RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1} (wh_rl.warehouse.suite), which no run may train on")
        require(not (self.trace.every and generator is not None and generator.count > 1), "trace.every",
                 self.trace.every, "training traces record one layout (layout.generator.count=1)")
        require(not (self.trace.every and self.collector.num_collectors), "trace.every", self.trace.every,
                 "training traces need in-process collection (collector.num_collectors=0): worker "
                 "processes interleave their batches")
        require(not (self.env.curriculum_frames and self.collector.num_collectors), "env.curriculum_frames",
                 self.env.curriculum_frames, "a curriculum narrows the maps of the in-process training env "
                 "(collector.num_collectors=0)")
        require(not (self.buffer.hindsight_goals and self.collector.num_collectors), "buffer.hindsight_goals",
                 self.buffer.hindsight_goals, "hindsight relabelling follows each sub-env's replication through "
                 "in-process collection (collector.num_collectors=0): worker processes interleave their batches")


@dataclass
class EvaluateTraceConfig(LiveConfig):
    """Record the first ``replications`` evaluation replications (rounded up to a whole
    batch of ``num_envs``) to ``<run dir>/traces/eval.mcap``; 0 records none. ``live=true``
    serves them live on ``port`` as they are played (``wh_rl.traces.live``)."""

    replications: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.replications >= 0, "trace.replications", self.replications, "must be >= 0")
        require(not (self.live and self.replications == 0), "trace.live", self.live,
                "serves the replications the trace records: set trace.replications too (e.g. trace.replications=100)")


@dataclass
class EvaluateConfig:
    """``python -m wh_rl.evaluate``: greedy replications of a checkpoint, Table-1 protocol.

    ``layout`` (a ``conf/layout`` option, e.g. ``layout=crossdock``) scores on another
    map than the checkpoint's; ``suite=heldout`` on each map of the held-out suite
    (``wh_rl.warehouse.suite``), ``replications`` split evenly over its maps. ``revisit_fallback``
    scores greedy-with-a-fallback instead of the greedy policy: on a return to a frame
    stack the next-best move (``wh_rl.warehouse.rollouts.next_best_move``); its own row, never the
    greedy figure. ``precision`` (``fp32``, ``bf16``, ``auto``) runs the network in another
    precision than it trained in (None: its own, the figures a report pins): fp32 scores a
    bf16-trained model many times faster on a CPU that emulates bf16; marked in ``eval.json``.
    ``weights`` (``average``, ``online``) plays one of a training checkpoint's two networks where it
    trained with ``optim.ema_decay`` (None: the average it plays); marked in ``eval.json``.
    ``max_steps`` (None: the checkpoint's ``env.max_steps``) lets a search run longer on a site whose
    paths are longer than the training maps'."""

    checkpoint: str = MISSING
    task_count: Optional[int] = None
    replications: int = 10_000
    block_size: int = 100
    num_envs: int = 100
    seed: int = 0
    device: str = "auto"
    baselines: list[str] = field(default_factory=lambda: ["shortest_path", "rectilinear", "random"])
    layout: Optional[LayoutConfig] = None
    suite: Optional[str] = None
    trace: EvaluateTraceConfig = field(default_factory=EvaluateTraceConfig)
    revisit_fallback: bool = False
    precision: Optional[str] = None
    weights: Optional[str] = None
    max_steps: Optional[int] = None

    def __post_init__(self) -> None:
        require(self.max_steps is None or self.max_steps >= 1, "max_steps", self.max_steps,
                "must be at least 1 (or left out: the checkpoint's env.max_steps)")
        require(self.task_count is None or self.task_count >= 1, "task_count", self.task_count, "must be at least 1")
        require(self.weights in (None, *WEIGHTS), "weights", self.weights,
                 f"must be {one_of(WEIGHTS)} (or left out: the policy the checkpoint plays)")
        require(self.precision in (None, *PRECISIONS), "precision", self.precision,
                 f"must be {one_of(PRECISIONS)} (or left out: the model's own)")
        require(self.replications >= 1, "replications", self.replications, "must be at least 1")
        require(self.num_envs >= 1, "num_envs", self.num_envs, "must be at least 1")
        require(self.replications % self.block_size == 0, "replications", self.replications,
                 f"must be a multiple of block_size={self.block_size}")
        require(self.suite in (None, *SUITES), "suite", self.suite, f"the suites are: {', '.join(SUITES)}")
        require(not (self.suite and self.layout), "suite", self.suite, "give a suite or a layout, not both")
        require(not (self.suite and self.trace.replications), "trace.replications", self.trace.replications,
                 "traces record one layout; drop suite= to trace")
        require(not (self.revisit_fallback and self.trace.replications), "trace.replications",
                 self.trace.replications, "traces record the greedy policy; drop revisit_fallback=true to trace")


def register_schemas() -> None:
    """Store the schema under its own name (not inside a group, so that ``glob(*)``
    sweeps over a group never pick it up)."""
    ConfigStore.instance().store(name=SCHEMA_NAME, node=Config)
    ConfigStore.instance().store(name=EVALUATE_SCHEMA_NAME, node=EvaluateConfig)


_COMPOSE_LOCK = threading.Lock()


def compose_in_process(config_name: str, overrides: list[str] = ()) -> DictConfig:
    """``config_name`` composed with ``overrides`` in this process, one thread at a time: Hydra keeps its
    search path in one per-process global, which the threads of a Dask worker share. Inside a Hydra app
    of this project the app's search path serves; otherwise this project's config folder."""
    with _COMPOSE_LOCK:
        if GlobalHydra.instance().is_initialized():
            return compose(config_name, overrides=list(overrides))
        with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
            return compose(config_name, overrides=list(overrides))


def compose_config(overrides: list[str] = ()) -> Config:
    """The validated config that ``python -m wh_rl.train <overrides>`` would run (for tools and
    tests that compose it outside a Hydra app; raises Hydra's errors or ``ConfigError``)."""
    register_schemas()
    return validate(compose_in_process("config", overrides))


def config_from_saved(saved: dict, overrides: list[str] = (), source: str = "checkpoint") -> Config:
    """A ``Config`` rebuilt from its saved dict (a checkpoint's), with dotted overrides on top."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(Config), saved, OmegaConf.from_dotlist(list(overrides)))
    except OmegaConfBaseException as err:
        raise ConfigError(f"{source}: its config does not fit this version of wh_rl ({str(err).splitlines()[0]})") from None
    merged.resume = None
    return validate(merged)


def validate(cfg: DictConfig | Config) -> Config:
    """Check ranges and return the config as dataclasses (raises ``ConfigError``)."""
    if isinstance(cfg, Config):
        return cfg
    return OmegaConf.to_object(cfg)
