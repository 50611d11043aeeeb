"""Schemas of the learner: the network (``model``), exploration, policy, loss, optimiser, buffer, collector, loop, evaluation, trace, logger and checkpoints."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from wh_rl.config.checks import require, require_choice
from wh_rl.config.traces import LiveConfig

MODEL_NAMES = ("paper_cnn", "fcn", "planner")


PRECISIONS = ("fp32", "bf16", "auto")
"""``model.precision`` (and ``wh_rl.evaluate``'s ``precision``): ``wh_rl.learner.models.resolve_precision``."""


WEIGHTS = ("average", "online")
"""A training checkpoint's two greedy networks where it trained with ``optim.ema_decay``."""


RANDOM_MOVE_MASKS = {"uniform": None, "free": "action_mask", "unvisited": "exploration_mask"}
"""``exploration.random_moves`` -> the env's mask key its random actions are drawn from."""


@dataclass
class ModelConfig:
    """The Q-network. ``paper_cnn``: conv layers (channels, kernel, stride), then FC
    ``hidden``, for one input size. ``fcn``: "same"-padded conv layers (channels, kernel,
    ``dilations``; strides 1), a 1x1 conv of ``hidden`` channels and one Q-value map per
    action, read at the vehicle's cell: any map size. ``planner`` (``wh_rl.learner.planner``): an
    encoder of "same"-padded conv layers (channels, kernel; strides and dilations unused)
    giving each cell a gate (the goals are the task cells), ``iterations`` steps of max-propagation (null: until the
    values settle), a head MLP of ``hidden`` units shared by the four moves: any map size,
    always fp32 (``auto`` means fp32 for it); ``closed_obstacles`` (default) shuts the gate of every
    obstacle cell (log gate -inf), so values reach a cell only along pathway cells, the way a vehicle can
    go, and no path through racks or walls outweighs a detour of any length; ``gated=false`` (an ablation)
    gives every cell the same learned gate, whatever its code. ``precision`` ``bf16``: every layer
    but the last runs under bfloat16 autocast with channels-last memory (weights stay
    float32); the Q-values come out of a float32 last layer. ``auto``: ``bf16`` where the
    device computes bfloat16 natively, ``fp32`` elsewhere (``wh_rl.learner.models.resolve_precision``)."""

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
    closed_obstacles: bool = True

    def __post_init__(self) -> None:
        require_choice("model.name", self.name, MODEL_NAMES)
        require_choice("model.precision", self.precision, PRECISIONS)
        require(self.iterations is None or self.iterations >= 1, "model.iterations", self.iterations,
                 "must be at least 1 (or null: until the values settle)")
        require(self.name != "planner" or self.precision != "bf16", "model.precision", self.precision,
                 "the planner runs in fp32 (its log values are sums of hundreds of gates; bf16 keeps 8 bits of them)")
        require(self.name != "planner" or all(k % 2 for k in self.kernels), "model.kernels", self.kernels,
                 "the planner's encoder needs odd kernels (its maps keep the input size)")
        require(len(self.channels) == len(self.kernels) == len(self.strides) == len(self.dilations), "model.channels",
                 self.channels, "model.channels, model.kernels, model.strides and model.dilations need the same length")
        require(self.name != "fcn" or (set(self.strides) == {1} and all(k % 2 for k in self.kernels)), "model.strides",
                 self.strides, "fcn needs strides of 1 and odd kernels (its maps keep the input size)")
        require(self.obs_scale > 0, "model.obs_scale", self.obs_scale, "must be positive")
        require(self.hidden >= 1, "model.hidden", self.hidden, "must be at least 1")
        require(all(c >= 1 for c in self.channels) and all(k >= 1 for k in self.kernels), "model.channels",
                self.channels, "every layer needs at least one channel and a kernel of at least 1")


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
        require_choice("exploration.random_moves", self.random_moves, tuple(RANDOM_MOVE_MASKS))
        for key in ("eps_start", "eps_end"):
            value = getattr(self, key)
            require(0.0 <= value <= 1.0, f"exploration.{key}", value, "must lie in [0, 1]")
        require(self.anneal_frames >= 1, "exploration.anneal_frames", self.anneal_frames, "must be at least 1")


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
        require(self.n_steps >= 1, "loss.n_steps", self.n_steps, "must be at least 1 (1: one-step targets)")
        require(0.0 <= self.advantage_learning < 1.0, "loss.advantage_learning", self.advantage_learning,
                 "must lie in [0, 1) (0: off)")
        require(0.0 <= self.gamma <= 1.0, "loss.gamma", self.gamma, "must lie in [0, 1]")
        require_choice("loss.loss_function", self.loss_function, ("l2", "l1", "smooth_l1"))
        require(self.target_update_frames >= 1, "loss.target_update_frames", self.target_update_frames,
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
    after every Adam step (``wh_rl.learner.loss.make_weight_average``); the online network and its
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
        require(self.lr > 0, "optim.lr", self.lr, "must be positive")
        require(0 <= self.ema_decay < 1, "optim.ema_decay", self.ema_decay, "must lie in [0, 1) (0: off)")
        require(self.lr_end is None or 0 <= self.lr_end <= self.lr, "optim.lr_end", self.lr_end,
                 f"must lie in [0, optim.lr={self.lr}] (or null: a constant rate)")
        require(0 <= self.lr_decay_from < 1, "optim.lr_decay_from", self.lr_decay_from, "must lie in [0, 1)")
        require(self.batch_size >= 1, "optim.batch_size", self.batch_size, "must be at least 1")
        require(self.updates_per_batch >= 0, "optim.updates_per_batch", self.updates_per_batch, "must be >= 0")
        require(self.max_grad_norm > 0, "optim.max_grad_norm", self.max_grad_norm, "must be positive")


@dataclass
class BufferConfig:
    """Uniform replay over ``size`` transitions, updates from ``warmup_frames`` on; each training
    replication that selects no task is stored ``hindsight_goals`` more times, relabelled with a
    task on a cell it reached (``wh_rl.learner.hindsight``; 0: off). ``augment`` turns each sampled
    batch by one of the 8 rotations and reflections of the map, its moves permuted alike
    (``wh_rl.learner.symmetry``)."""

    size: int = 100_000
    warmup_frames: int = 5_000
    hindsight_goals: int = 0
    augment: bool = False

    def __post_init__(self) -> None:
        require(self.size >= 1, "buffer.size", self.size, "must be at least 1")
        require(self.warmup_frames >= 0, "buffer.warmup_frames", self.warmup_frames, "must be >= 0")
        require(self.hindsight_goals >= 0, "buffer.hindsight_goals", self.hindsight_goals, "must be >= 0 (0: off)")


@dataclass
class CollectorConfig:
    """``frames_per_batch`` action steps per collected batch (a multiple of ``env.num_envs``);
    ``num_collectors`` > 0 runs TorchRL's multi-process collection."""

    frames_per_batch: int = 40
    num_collectors: int = 0

    def __post_init__(self) -> None:
        require(self.frames_per_batch >= 1, "collector.frames_per_batch", self.frames_per_batch, "must be at least 1")
        require(self.num_collectors >= 0, "collector.num_collectors", self.num_collectors, "must be >= 0")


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
        require(self.replications >= 1, "train.replications", self.replications, "must be at least 1")
        require(self.max_frames is None or self.max_frames >= 1, "train.max_frames", self.max_frames,
                 "must be at least 1 (or null)")
        require(self.max_minutes is None or self.max_minutes > 0, "train.max_minutes", self.max_minutes,
                 "must be positive (or null)")
        require(self.warm_start_updates >= 0, "train.warm_start_updates", self.warm_start_updates,
                 "must be >= 0 (0: no supervised warm start)")


@dataclass
class TraceConfig(LiveConfig):
    """Record every ``every``-th training replication (the 0th, k-th, 2k-th, ...) to
    ``<run dir>/traces/train.mcap`` (``train_from_<replications>.mcap`` after a resume);
    0 records none. ``live=true`` serves those replications and the training curve live
    on ``port`` (``wh_rl.traces.live``)."""

    every: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.every >= 0, "trace.every", self.every, "must be >= 0 (0: no training trace)")
        require(not (self.live and self.every == 0), "trace.live", self.live,
                "serves the replications the trace records: set trace.every too (e.g. trace.every=10)")


@dataclass
class EvalConfig:
    """Greedy evaluation: ``blocks`` blocks of ``block_size`` replications every
    ``interval_replications`` training replications (0: none during training), and once
    at the end unless ``at_end`` is false, over ``final_blocks`` blocks (null: ``blocks``; 100: the
    Table 1 protocol's 10,000 replications)."""

    interval_replications: int = 1_000
    blocks: int = 1
    block_size: int = 100
    at_end: bool = True
    final_blocks: Optional[int] = None

    def __post_init__(self) -> None:
        require(self.interval_replications >= 0, "eval.interval_replications", self.interval_replications, "must be >= 0")
        require(self.blocks >= 1, "eval.blocks", self.blocks, "must be at least 1")
        require(self.final_blocks is None or self.final_blocks >= 1, "eval.final_blocks", self.final_blocks,
                "must be null (eval.blocks) or at least 1")
        require(self.block_size >= 1, "eval.block_size", self.block_size, "must be at least 1")


@dataclass
class LoggerConfig:
    """``backend``: csv (offline, default), tensorboard, wandb or none."""

    backend: str = "csv"
    project: str = "wh_rl"

    def __post_init__(self) -> None:
        require_choice("logger.backend", self.backend, ("csv", "tensorboard", "wandb", "none"))


@dataclass
class CheckpointConfig:
    """``checkpoint.pt`` every ``interval_replications`` training replications (and on Ctrl-C, SIGTERM and at
    the end). ``buffer=true`` also dumps the replay buffer beside it (``replay_buffer/``, TorchRL's storage
    checkpointing), so a resumed run samples from the data it had instead of refilling ``buffer.warmup_frames``
    new transitions; it costs the buffer's size on disk at every checkpoint (100,000 paper-layout transitions:
    0.58 GB, ``tools/bench_buffer.py``)."""

    interval_replications: int = 5_000
    buffer: bool = False

    def __post_init__(self) -> None:
        require(self.interval_replications >= 1, "checkpoint.interval_replications", self.interval_replications,
                 "must be at least 1")
