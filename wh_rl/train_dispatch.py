"""``python -m wh_rl.train_dispatch``: train the learned dispatcher (``shift.rule=learned``)
with a double DQN in the SimPy shift itself (``wh_rl.fleet.dispatch_env.DispatchEnv``).

    python -m wh_rl.train_dispatch                          # conf/train_dispatch.yaml -> models/dispatch.pt
    python -m wh_rl.train_dispatch steps=2000 out=/tmp/d.pt # a short run

One loop, top to bottom: TorchRL's Collector steps the env with an epsilon-greedy Q
policy (``QValueActor`` over ``PairValue``, masked to the offered tasks), transitions go
to a replay buffer, ``DQNLoss`` (double DQN, TD(0) targets) is minimised by Adam, and
``SoftUpdate`` moves the target network. The model file is rewritten whole (atomically)
every ``save_every_steps`` steps and at the end, so a killed run leaves the last one.
Each scenario is a line of ``wh_rl.simulate`` overrides (map, fleet, arrival rate); an
episode is one shift of a scenario drawn at random, on a fresh arrival stream.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import hydra
import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from wh_rl.common.cli import fail
from wh_rl.common.errors import UserError
from wh_rl.common.paths import config_dir
from wh_rl.config.checks import require
from wh_rl.fleet.dispatch_env import DispatchEnv
from wh_rl.fleet.learned import PairValue, save_model
from wh_rl.fleet.simulation import compose, prepare

SCHEMA_NAME = "wh_rl_train_dispatch_schema"


@dataclass
class TrainDispatchConfig:
    """Every key of ``conf/train_dispatch.yaml``, typed and range-checked."""

    scenarios: list[str] = field(default_factory=lambda: ["shift=paper shift.vehicles=10 shift.arrivals_per_hour=430"])
    hours: float = 1.0
    steps: int = 60_000
    frames_per_batch: int = 64
    updates_per_batch: int = 8
    batch_size: int = 128
    buffer_size: int = 100_000
    learning_starts: int = 1_000
    lr: float = 5e-4
    gamma: float = 0.98
    tau: float = 0.005
    eps_start: float = 0.3
    eps_end: float = 0.02
    eps_steps: int = 20_000
    hidden: int = 64
    prior_weight_s: float = 1000.0
    max_tasks: int = 8
    cost_scale_s: float = 1000.0
    wait_scale_s: float = 300.0
    lateness_weight: float = 10.0
    seed: int = 0
    save_every_steps: int = 5_000
    out: str = "models/dispatch.pt"
    progress: bool = True

    def __post_init__(self) -> None:
        require(bool(self.scenarios), "scenarios", self.scenarios, "must list at least one line of overrides")
        for key in ("steps", "frames_per_batch", "batch_size", "buffer_size", "hidden", "save_every_steps"):
            require(getattr(self, key) >= 1, key, getattr(self, key), "must be at least 1")
        require(self.max_tasks >= 2, "max_tasks", self.max_tasks, "must be at least 2 (a choice)")
        require(0 < self.gamma < 1, "gamma", self.gamma, "must be in (0, 1)")
        require(0 < self.tau <= 1, "tau", self.tau, "must be in (0, 1]")
        for key in ("lr", "hours", "cost_scale_s", "wait_scale_s"):
            require(getattr(self, key) > 0, key, getattr(self, key), "must be positive")
        require(self.lateness_weight >= 0, "lateness_weight", self.lateness_weight, "must be >= 0")
        require(0 <= self.eps_end <= self.eps_start <= 1, "eps_start/eps_end", (self.eps_start, self.eps_end),
                 "must satisfy 0 <= eps_end <= eps_start <= 1")


ConfigStore.instance().store(name=SCHEMA_NAME, node=TrainDispatchConfig)


def make_plans(cfg: TrainDispatchConfig) -> list:
    """Each scenario's checked shift (raises what ``wh_rl.fleet.simulation.prepare`` raises)."""
    return [prepare(compose([*line.split(), f"shift.hours={cfg.hours}", "shift.replications=1"]))
            for line in cfg.scenarios]


def train(cfg: TrainDispatchConfig, plans: list) -> PairValue:
    torch.manual_seed(cfg.seed)
    env = TransformedEnv(DispatchEnv(plans, cfg.max_tasks, cfg.cost_scale_s, cfg.seed, cfg.wait_scale_s,
                                     cfg.lateness_weight), RewardSum())
    net = PairValue(cfg.hidden, cfg.prior_weight_s)
    actor = QValueActor(net, in_keys=["pairs"], spec=env.action_spec, action_mask_key="action_mask")
    greedy = EGreedyModule(env.action_spec, eps_init=cfg.eps_start, eps_end=cfg.eps_end,
                           annealing_num_steps=cfg.eps_steps, action_mask_key="action_mask")
    collector = Collector(env, TensorDictSequential(actor, greedy), frames_per_batch=cfg.frames_per_batch,
                          total_frames=cfg.steps, auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size)
    loss = DQNLoss(actor, loss_function="smooth_l1", delay_value=True, double_dqn=True, action_space=env.action_spec)
    loss.make_value_estimator(gamma=cfg.gamma)
    target = SoftUpdate(loss, tau=cfg.tau)
    optimizer = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    steps, saved, started, returns = 0, 0, time.monotonic(), []
    for batch in collector:
        steps += batch.numel()
        buffer.extend(batch.reshape(-1))
        greedy.step(batch.numel())
        ended = batch["next", "done"].squeeze(-1)
        returns += batch["next", "episode_reward"][ended].flatten().tolist()
        value = float("nan")
        if len(buffer) >= cfg.learning_starts:
            for _ in range(cfg.updates_per_batch):
                value = loss(buffer.sample())["loss"]
                optimizer.zero_grad()
                value.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 10.0)
                optimizer.step()
                target.step()
            value = float(value.detach())
        if steps - saved >= cfg.save_every_steps or steps >= cfg.steps:
            save_model(cfg.out, net, steps, asdict(cfg))
            saved = steps
            if cfg.progress:
                recent = returns[-5:]
                print(f"wh_rl.train_dispatch: {steps}/{cfg.steps} steps, {time.monotonic() - started:.0f} s, "
                      f"{len(returns)} shifts, last returns {[round(r, 1) for r in recent]}, loss {value:.4f}, "
                      f"eps {greedy.eps.item():.3f}", file=sys.stderr, flush=True)
    collector.shutdown()
    return net


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="train_dispatch")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = OmegaConf.to_object(dict_cfg)
        plans = make_plans(cfg)
    except UserError as err:
        fail(f"wh_rl.train_dispatch: error: {err}")
    Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
    train(cfg, plans)
    print(f"wh_rl.train_dispatch: wrote {cfg.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
