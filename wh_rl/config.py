"""Structured-config schemas (Hydra/OmegaConf dataclasses) and their validation.

The schemas type every key, so Hydra rejects an unknown key or a wrong type
(``task_count=abc``) while composing; ``validate`` then checks ranges and returns
the config as plain dataclasses. Each range error names the key at fault.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from wh_rl.paths import config_dir

SCHEMA_NAME = "wh_rl_schema"
MODEL_NAMES = ("paper_cnn", "fcn", "planner")
PRECISIONS = ("fp32", "bf16", "auto")
"""``model.precision`` (and ``wh_rl.evaluate``'s ``precision``): ``wh_rl.models.resolve_precision``."""
WEIGHTS = ("average", "online")
"""A training checkpoint's two greedy networks where it trained with ``optim.ema_decay``."""
EVALUATE_SCHEMA_NAME = "wh_rl_evaluate_schema"

MAX_SIDE = 256
"""Largest height or width of a map, in cells (``wh_rl.layout``): a 63x161 warehouse, the size of the
public multi-agent path-finding benchmarks' warehouse maps, fits with room to spare."""

HELDOUT_SEEDS = range(1_000_000, 1_000_008)
"""Generator seeds of the held-out suite (``wh_rl.suite``); training refuses them."""
LARGE_SEEDS = range(1_000_008, 1_000_011)
"""Generator seeds of the maps larger than any in training (``suite=large``: 48x48, 64x64 and the
63x161 ``conf/layout/warehouse.yaml``); training refuses them too."""
RESERVED_SEEDS = range(HELDOUT_SEEDS.start, LARGE_SEEDS.stop)
SUITES = ("heldout", "large")
"""``suite=`` of ``wh_rl.evaluate`` (``wh_rl.suite``)."""


RANDOM_MOVE_MASKS = {"uniform": None, "free": "action_mask", "unvisited": "exploration_mask"}
"""``exploration.random_moves`` -> the env's mask key its random actions are drawn from."""


class ConfigError(ValueError):
    """A configuration value out of range; the message names the key."""


def _require(ok: bool, key: str, value: Any, why: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r}: {why}")


def _one_of(choices: tuple[str, ...]) -> str:
    """``("a", "b", "c")`` -> ``"a, b or c"``: the choices as an error message lists them."""
    return f"{', '.join(choices[:-1])} or {choices[-1]}"


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> None:
    _require(value in choices, key, value, f"must be {_one_of(choices)}")


def _device(key: str, value: str) -> None:
    """A torch device name as the configs take it: ``cpu``, ``cuda``, ``cuda:N`` or ``auto``."""
    _require(value in ("auto", "cpu") or value.startswith("cuda"), key, value, "must be cpu, cuda, cuda:N or auto")


def _range(key: str, bounds: list[int], low: int, high: int) -> None:
    _require(len(bounds) == 2 and low <= bounds[0] <= bounds[1] <= high, key, bounds,
             f"must be [min, max] with {low} <= min <= max <= {high}")


@dataclass
class GeneratorConfig:
    """``wh_rl.generate``: seeded warehouses. Ranges are inclusive ``[min, max]`` in cells;
    ``count`` > 1 gives that many maps (seeds ``seed`` .. ``seed + count - 1``), one per
    sub-env or drawn at every reset (``env.layout_sampling``), padded to ``height[1]`` x
    ``width[1]``."""

    seed: int = 0
    height: list[int] = field(default_factory=lambda: [16, 32])
    width: list[int] = field(default_factory=lambda: [16, 32])
    orientation: str = "random"
    rack_depth: list[int] = field(default_factory=lambda: [1, 2])
    rack_length: list[int] = field(default_factory=lambda: [3, 10])
    aisle_width: list[int] = field(default_factory=lambda: [1, 2])
    cross_aisle_width: list[int] = field(default_factory=lambda: [1, 2])
    blocked_fraction: float = 0.03
    internal_walls: list[int] = field(default_factory=lambda: [0, 1])
    dock_depth: list[int] = field(default_factory=lambda: [0, 0])
    diagonal_aisles: list[int] = field(default_factory=lambda: [0, 0])
    count: int = 1

    def __post_init__(self) -> None:
        _range("layout.generator.height", self.height, 7, MAX_SIDE)
        _range("layout.generator.width", self.width, 7, MAX_SIDE)
        _choice("layout.generator.orientation", self.orientation, ("horizontal", "vertical", "random"))
        for key in ("rack_depth", "aisle_width", "cross_aisle_width"):
            _range(f"layout.generator.{key}", getattr(self, key), 1, 16)
        _range("layout.generator.rack_length", self.rack_length, 1, MAX_SIDE)
        _range("layout.generator.internal_walls", self.internal_walls, 0, 8)
        _range("layout.generator.dock_depth", self.dock_depth, 0, 16)
        _range("layout.generator.diagonal_aisles", self.diagonal_aisles, 0, 4)
        _require(self.count >= 1, "layout.generator.count", self.count, "must be at least 1")
        _require(0.0 <= self.blocked_fraction <= 0.3, "layout.generator.blocked_fraction", self.blocked_fraction,
                 "must lie in [0, 0.3]")


@dataclass
class LayoutConfig:
    """A layout option of ``conf/layout/``, a user's own map file (``path``), or a
    generated warehouse (``generator``, as in ``layout=generated``)."""

    name: str = "paper"
    cell_ft: float = 5.0
    map: Optional[str] = None
    path: Optional[str] = None
    generator: Optional[GeneratorConfig] = None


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
    """``layout_sampling`` (several maps): ``fixed`` (sub-env i keeps map i % M) or
    ``random`` (a map drawn at every reset). ``frame`` ``[height, width]`` pads every map
    with walls to that size (default: a generated set's largest allowed size, else the
    map's own): the paper's CNN then takes any map that fits the frame. ``min_task_count``
    (null: always ``task_count``) draws each replication's number of tasks uniformly from
    [``min_task_count``, ``task_count``] (``wh_rl.env.WarehouseEnv``). ``curriculum_frames`` > 0
    (a generated set drawn at random) orders the maps by pathway cells and draws from the smallest tenth at
    first, all of them after that many action steps (``wh_rl.env.curriculum_share``)."""

    num_envs: int = 40
    max_steps: int = 250
    frame_stack: int = 4
    layout_sampling: str = "fixed"
    min_task_count: Optional[int] = None
    curriculum_frames: int = 0
    frame: Optional[list[int]] = None
    rewards: RewardsConfig = field(default_factory=RewardsConfig)
    codes: CodesConfig = field(default_factory=CodesConfig)

    def __post_init__(self) -> None:
        _require(self.num_envs >= 1, "env.num_envs", self.num_envs, "must be at least 1")
        _require(self.max_steps >= 1, "env.max_steps", self.max_steps, "must be at least 1")
        _require(self.frame_stack >= 1, "env.frame_stack", self.frame_stack, "must be at least 1")
        _choice("env.layout_sampling", self.layout_sampling, ("fixed", "random"))
        _require(self.curriculum_frames >= 0, "env.curriculum_frames", self.curriculum_frames, "must be >= 0 (0: off)")
        _require(not self.curriculum_frames or self.layout_sampling == "random", "env.curriculum_frames",
                 self.curriculum_frames, "a curriculum draws maps at every reset (env.layout_sampling=random)")
        _require(self.frame is None or len(self.frame) == 2 and min(self.frame) >= 1, "env.frame", self.frame,
                 "must be [height, width] with both at least 1")


@dataclass
class ModelConfig:
    """The Q-network. ``paper_cnn``: conv layers (channels, kernel, stride), then FC
    ``hidden``, for one input size. ``fcn``: "same"-padded conv layers (channels, kernel,
    ``dilations``; strides 1), a 1x1 conv of ``hidden`` channels and one Q-value map per
    action, read at the vehicle's cell: any map size. ``planner`` (``wh_rl.planner``): an
    encoder of "same"-padded conv layers (channels, kernel; strides and dilations unused)
    giving each cell a gate (the goals are the task cells), ``iterations`` steps of max-propagation (null: until the
    values settle), a head MLP of ``hidden`` units shared by the four moves: any map size,
    always fp32 (``auto`` means fp32 for it); ``gated=false`` (an ablation) gives every cell the
    same learned gate, whatever its code. ``precision`` ``bf16``: every layer
    but the last runs under bfloat16 autocast with channels-last memory (weights stay
    float32); the Q-values come out of a float32 last layer. ``auto``: ``bf16`` where the
    device computes bfloat16 natively, ``fp32`` elsewhere (``wh_rl.models.resolve_precision``)."""

    name: str = "paper_cnn"
    channels: list[int] = field(default_factory=lambda: [32, 64, 64])
    kernels: list[int] = field(default_factory=lambda: [7, 4, 3])
    strides: list[int] = field(default_factory=lambda: [1, 2, 1])
    dilations: list[int] = field(default_factory=lambda: [1, 1, 1])
    hidden: int = 512
    obs_scale: float = 0.1
    precision: str = "fp32"
    iterations: Optional[int] = None
    gated: bool = True

    def __post_init__(self) -> None:
        _choice("model.name", self.name, MODEL_NAMES)
        _choice("model.precision", self.precision, PRECISIONS)
        _require(self.iterations is None or self.iterations >= 1, "model.iterations", self.iterations,
                 "must be at least 1 (or null: until the values settle)")
        _require(self.name != "planner" or self.precision != "bf16", "model.precision", self.precision,
                 "the planner runs in fp32 (its log values are sums of hundreds of gates; bf16 keeps 8 bits of them)")
        _require(self.name != "planner" or all(k % 2 for k in self.kernels), "model.kernels", self.kernels,
                 "the planner's encoder needs odd kernels (its maps keep the input size)")
        _require(len(self.channels) == len(self.kernels) == len(self.strides) == len(self.dilations), "model.channels",
                 self.channels, "model.channels, model.kernels, model.strides and model.dilations need the same length")
        _require(self.name != "fcn" or (set(self.strides) == {1} and all(k % 2 for k in self.kernels)), "model.strides",
                 self.strides, "fcn needs strides of 1 and odd kernels (its maps keep the input size)")
        _require(self.obs_scale > 0, "model.obs_scale", self.obs_scale, "must be positive")


@dataclass
class ExplorationConfig:
    """Epsilon-greedy: eps falls linearly from ``eps_start`` to ``eps_end`` over ``anneal_frames``
    action steps. ``random_moves``: what a random action is drawn from, uniformly: ``uniform``
    all four moves (the paper's), ``free`` the moves that do not run into an obstacle,
    ``unvisited`` the free moves onto unvisited cells where there is one, else the free moves."""

    eps_start: float = 1.0
    eps_end: float = 0.05
    anneal_frames: int = 500_000
    random_moves: str = "uniform"

    def __post_init__(self) -> None:
        _choice("exploration.random_moves", self.random_moves, tuple(RANDOM_MOVE_MASKS))
        for key in ("eps_start", "eps_end"):
            value = getattr(self, key)
            _require(0.0 <= value <= 1.0, f"exploration.{key}", value, "must lie in [0, 1]")
        _require(self.anneal_frames >= 1, "exploration.anneal_frames", self.anneal_frames, "must be at least 1")


@dataclass
class PolicyConfig:
    """``mask_obstacles``: the Q-actor never picks a move into an obstacle (it reads the
    env's ``action_mask``): in acting, in greedy evaluation and in both argmaxes of the
    double-DQN target (TorchRL ``QValueActor(action_mask_key=...)``)."""

    mask_obstacles: bool = False


@dataclass
class LossConfig:
    """Double-DQN target Y = R + gamma * Q(S', argmax_a Q(S', a; online); target); with
    ``n_steps`` = n, R sums n discounted rewards and S' is n steps on (gamma**n).
    ``advantage_learning`` = alpha > 0 subtracts alpha * (V(S) - Q(S, A)) from Y, both by the
    target network (Bellemare et al., 2016): the optimal policy is kept, the action gap widened."""

    gamma: float = 0.99
    loss_function: str = "l2"
    double_dqn: bool = True
    target_update_frames: int = 10_000
    n_steps: int = 1
    advantage_learning: float = 0.0

    def __post_init__(self) -> None:
        _require(self.n_steps >= 1, "loss.n_steps", self.n_steps, "must be at least 1 (1: one-step targets)")
        _require(0.0 <= self.advantage_learning < 1.0, "loss.advantage_learning", self.advantage_learning,
                 "must lie in [0, 1) (0: off)")
        _require(0.0 <= self.gamma <= 1.0, "loss.gamma", self.gamma, "must lie in [0, 1]")
        _choice("loss.loss_function", self.loss_function, ("l2", "l1", "smooth_l1"))
        _require(self.target_update_frames >= 1, "loss.target_update_frames", self.target_update_frames,
                 "must be at least 1")


@dataclass
class OptimConfig:
    """Adam at ``lr``; with ``lr_end`` set, the rate falls linearly from ``lr`` to ``lr_end``
    between ``lr_decay_from`` and all of the run's budget (shares of the budget that ends
    the run first, as the progress bar shows it: minutes, action steps or replications).
    ``fused`` runs each Adam step as one fused kernel: the same update (within float
    rounding) in a fraction of the per-tensor step's time, 1.19 times the updates per
    second of the recipe's loop on this CPU (``docs/benchmarks.md``). With ``ema_decay`` = d
    above 0 the greedy policy (evaluations, checkpoints' played weights, the exported model)
    is an exponential moving average of the online network's weights, w̄ ← d·w̄ + (1 − d)·w
    after every Adam step (``wh_rl.train.make_weight_average``); the online network and its
    target learn as without it."""

    lr: float = 2.5e-4
    lr_end: Optional[float] = None
    lr_decay_from: float = 0.0
    batch_size: int = 128
    updates_per_batch: int = 1
    max_grad_norm: float = 10.0
    fused: bool = True
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        _require(self.lr > 0, "optim.lr", self.lr, "must be positive")
        _require(0 <= self.ema_decay < 1, "optim.ema_decay", self.ema_decay, "must lie in [0, 1) (0: off)")
        _require(self.lr_end is None or 0 <= self.lr_end <= self.lr, "optim.lr_end", self.lr_end,
                 f"must lie in [0, optim.lr={self.lr}] (or null: a constant rate)")
        _require(0 <= self.lr_decay_from < 1, "optim.lr_decay_from", self.lr_decay_from, "must lie in [0, 1)")
        _require(self.batch_size >= 1, "optim.batch_size", self.batch_size, "must be at least 1")
        _require(self.updates_per_batch >= 0, "optim.updates_per_batch", self.updates_per_batch, "must be >= 0")
        _require(self.max_grad_norm > 0, "optim.max_grad_norm", self.max_grad_norm, "must be positive")


@dataclass
class BufferConfig:
    """Uniform replay over ``size`` transitions, updates from ``warmup_frames`` on; each training
    replication that selects no task is stored ``hindsight_goals`` more times, relabelled with a
    task on a cell it reached (``wh_rl.hindsight``; 0: off). ``augment`` turns each sampled
    batch by one of the 8 rotations and reflections of the map, its moves permuted alike
    (``wh_rl.symmetry``)."""

    size: int = 100_000
    warmup_frames: int = 5_000
    hindsight_goals: int = 0
    augment: bool = False

    def __post_init__(self) -> None:
        _require(self.size >= 1, "buffer.size", self.size, "must be at least 1")
        _require(self.warmup_frames >= 0, "buffer.warmup_frames", self.warmup_frames, "must be >= 0")
        _require(self.hindsight_goals >= 0, "buffer.hindsight_goals", self.hindsight_goals, "must be >= 0 (0: off)")


@dataclass
class CollectorConfig:
    """``frames_per_batch`` action steps per collected batch (a multiple of ``env.num_envs``);
    ``num_collectors`` > 0 runs TorchRL's multi-process collection."""

    frames_per_batch: int = 40
    num_collectors: int = 0

    def __post_init__(self) -> None:
        _require(self.frames_per_batch >= 1, "collector.frames_per_batch", self.frames_per_batch, "must be at least 1")
        _require(self.num_collectors >= 0, "collector.num_collectors", self.num_collectors, "must be >= 0")


@dataclass
class TrainConfig:
    """Budget: stop after ``replications`` training replications, or earlier at
    ``max_frames`` action steps or ``max_minutes`` of wall time (a resumed run counts
    the time already spent). ``flush_denormal`` has the CPU treat float32 values below
    1.2e-38 as zero while training (``torch.set_flush_denormal``): Adam's first moments of
    units that stopped receiving gradient decay into that range (28% of the 3136 x 512
    layer's after 25,000 updates), where every operation on them is many times slower."""

    replications: int = 80_000
    max_frames: Optional[int] = None
    max_minutes: Optional[float] = None
    progress: bool = True
    flush_denormal: bool = True
    warm_start_updates: int = 0

    def __post_init__(self) -> None:
        _require(self.replications >= 1, "train.replications", self.replications, "must be at least 1")
        _require(self.max_frames is None or self.max_frames >= 1, "train.max_frames", self.max_frames,
                 "must be at least 1 (or null)")
        _require(self.max_minutes is None or self.max_minutes > 0, "train.max_minutes", self.max_minutes,
                 "must be positive (or null)")
        _require(self.warm_start_updates >= 0, "train.warm_start_updates", self.warm_start_updates,
                 "must be >= 0 (0: no supervised warm start)")


@dataclass
class TraceConfig:
    """Record every ``every``-th training replication (the 0th, k-th, 2k-th, ...) to
    ``<run dir>/traces/train.mcap`` (``train_from_<replications>.mcap`` after a resume);
    0 records none."""

    every: int = 0

    def __post_init__(self) -> None:
        _require(self.every >= 0, "trace.every", self.every, "must be >= 0 (0: no training trace)")


@dataclass
class EvalConfig:
    """Greedy evaluation: ``blocks`` blocks of ``block_size`` replications every
    ``interval_replications`` training replications (0: none during training), and once
    at the end unless ``at_end`` is false."""

    interval_replications: int = 1_000
    blocks: int = 1
    block_size: int = 100
    at_end: bool = True

    def __post_init__(self) -> None:
        _require(self.interval_replications >= 0, "eval.interval_replications", self.interval_replications, "must be >= 0")
        _require(self.blocks >= 1, "eval.blocks", self.blocks, "must be at least 1")
        _require(self.block_size >= 1, "eval.block_size", self.block_size, "must be at least 1")


@dataclass
class LoggerConfig:
    """``backend``: csv (offline, default), tensorboard, wandb or none."""

    backend: str = "csv"
    project: str = "wh_rl"

    def __post_init__(self) -> None:
        _choice("logger.backend", self.backend, ("csv", "tensorboard", "wandb", "none"))


@dataclass
class CheckpointConfig:
    interval_replications: int = 5_000

    def __post_init__(self) -> None:
        _require(self.interval_replications >= 1, "checkpoint.interval_replications", self.interval_replications,
                 "must be at least 1")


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
        _require(self.task_count >= 1, "task_count", self.task_count, "must be at least 1")
        _require(self.env.min_task_count is None or 1 <= self.env.min_task_count <= self.task_count,
                 "env.min_task_count", self.env.min_task_count,
                 f"must lie in [1, task_count={self.task_count}] (or null: always task_count tasks)")
        _require(not (self.trace.every and self.env.min_task_count is not None), "trace.every", self.trace.every,
                 "training traces record a fixed number of tasks (env.min_task_count=null)")
        _device("device", self.device)
        _require(self.collector.frames_per_batch % self.env.num_envs == 0, "collector.frames_per_batch",
                 self.collector.frames_per_batch, f"must be a multiple of env.num_envs={self.env.num_envs}")
        _require(self.loss.target_update_frames % self.collector.frames_per_batch == 0, "loss.target_update_frames",
                 self.loss.target_update_frames,
                 f"must be a multiple of collector.frames_per_batch={self.collector.frames_per_batch} "
                 "(the target is copied between collected batches)")
        _require(not (self.policy.mask_obstacles and self.exploration.random_moves == "uniform"),
                 "exploration.random_moves", self.exploration.random_moves,
                 "policy.mask_obstacles=true needs random moves the mask allows (free or unvisited): a uniform "
                 "move into an obstacle has no Q-value under the mask")
        generator = self.layout.generator
        if generator is not None:
            seeds = range(generator.seed, generator.seed + generator.count)
            apart = seeds.stop <= RESERVED_SEEDS.start or seeds.start >= RESERVED_SEEDS.stop
            _require(apart, "layout.generator.seed", generator.seed,
                     f"seeds {seeds.start}..{seeds.stop - 1} overlap the held-out suites' seeds "
                     f"{RESERVED_SEEDS.start}..{RESERVED_SEEDS.stop - 1} (wh_rl.suite), which no run may train on")
        _require(not (self.trace.every and generator is not None and generator.count > 1), "trace.every",
                 self.trace.every, "training traces record one layout (layout.generator.count=1)")
        _require(not (self.trace.every and self.collector.num_collectors), "trace.every", self.trace.every,
                 "training traces need in-process collection (collector.num_collectors=0): worker "
                 "processes interleave their batches")
        _require(not (self.env.curriculum_frames and self.collector.num_collectors), "env.curriculum_frames",
                 self.env.curriculum_frames, "a curriculum narrows the maps of the in-process training env "
                 "(collector.num_collectors=0)")
        _require(not (self.buffer.hindsight_goals and self.collector.num_collectors), "buffer.hindsight_goals",
                 self.buffer.hindsight_goals, "hindsight relabelling follows each sub-env's replication through "
                 "in-process collection (collector.num_collectors=0): worker processes interleave their batches")


@dataclass
class EvaluateTraceConfig:
    """Record the first ``replications`` evaluation replications (rounded up to a whole
    batch of ``num_envs``) to ``<run dir>/traces/eval.mcap``; 0 records none."""

    replications: int = 0

    def __post_init__(self) -> None:
        _require(self.replications >= 0, "trace.replications", self.replications, "must be >= 0")


@dataclass
class EvaluateConfig:
    """``python -m wh_rl.evaluate``: greedy replications of a checkpoint, Table-1 protocol.

    ``layout`` (a ``conf/layout`` option, e.g. ``layout=crossdock``) scores on another
    map than the checkpoint's; ``suite=heldout`` on each map of the held-out suite
    (``wh_rl.suite``), ``replications`` split evenly over its maps. ``revisit_fallback``
    scores greedy-with-a-fallback instead of the greedy policy: on a return to a frame
    stack the next-best move (``wh_rl.rollouts.next_best_move``); its own row, never the
    greedy figure. ``precision`` (``fp32``, ``bf16``, ``auto``) runs the network in another
    precision than it trained in (None: its own, the figures a report pins): fp32 scores a
    bf16-trained model many times faster on a CPU that emulates bf16; marked in ``eval.json``.
    ``weights`` (``average``, ``online``) plays one of a training checkpoint's two networks where it
    trained with ``optim.ema_decay`` (None: the average it plays); marked in ``eval.json``."""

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

    def __post_init__(self) -> None:
        _require(self.task_count is None or self.task_count >= 1, "task_count", self.task_count, "must be at least 1")
        _require(self.weights in (None, *WEIGHTS), "weights", self.weights,
                 f"must be {_one_of(WEIGHTS)} (or left out: the policy the checkpoint plays)")
        _require(self.precision in (None, *PRECISIONS), "precision", self.precision,
                 f"must be {_one_of(PRECISIONS)} (or left out: the model's own)")
        _require(self.replications >= 1, "replications", self.replications, "must be at least 1")
        _require(self.num_envs >= 1, "num_envs", self.num_envs, "must be at least 1")
        _require(self.replications % self.block_size == 0, "replications", self.replications,
                 f"must be a multiple of block_size={self.block_size}")
        _require(self.suite in (None, *SUITES), "suite", self.suite, f"the suites are: {', '.join(SUITES)}")
        _require(not (self.suite and self.layout), "suite", self.suite, "give a suite or a layout, not both")
        _require(not (self.suite and self.trace.replications), "trace.replications", self.trace.replications,
                 "traces record one layout; drop suite= to trace")
        _require(not (self.revisit_fallback and self.trace.replications), "trace.replications",
                 self.trace.replications, "traces record the greedy policy; drop revisit_fallback=true to trace")


def register_schemas() -> None:
    """Store the schema under its own name (not inside a group, so that ``glob(*)``
    sweeps over a group never pick it up)."""
    ConfigStore.instance().store(name=SCHEMA_NAME, node=Config)
    ConfigStore.instance().store(name=EVALUATE_SCHEMA_NAME, node=EvaluateConfig)


def compose_config(overrides: list[str] = ()) -> Config:
    """The validated config that ``python -m wh_rl.train <overrides>`` would run (for tools and
    tests that compose it outside a Hydra app; raises Hydra's errors or ``ConfigError``)."""
    register_schemas()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return validate(compose("config", overrides=list(overrides)))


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
