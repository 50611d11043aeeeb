"""``python -m wh_rl.train``: the paper's double DQN with TorchRL parts, one explicit loop.

    python -m wh_rl.train task_count=4                  # our recipe on the paper's scenario (experiment=table1)
    python -m wh_rl.train experiment=smoke              # end to end in well under a minute
    python -m wh_rl.train -m task_count=2,3,4 seed=0,1  # a sweep, one numbered directory per job
    python -m wh_rl.train resume=<run dir or checkpoint> [train.max_frames=...]

Outputs go to Hydra's run directory: ``checkpoint.pt`` (at intervals, on Ctrl-C or
SIGTERM, and at the end), ``logs/`` (CSV scalars by default), ``train_summary.json`` and,
with ``trace.every=k``, every k-th training replication in ``traces/train.mcap``.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import MultiStepTransform
from torchrl.objectives import DQNLoss, HardUpdate
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from wh_rl.atomic import write_text
from wh_rl.build_info import code_commit, cpu_name
from wh_rl.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint, resolve_checkpoint, save_checkpoint
from wh_rl.cli import fail, move_job_log_to
from wh_rl.config import Config, ConfigError, config_from_saved, register_schemas, validate
from wh_rl.env import curriculum_share, make_env
from wh_rl.hindsight import HindsightRelabelling
from wh_rl.layout import LayoutError
from wh_rl.metrics import FT_THRESHOLDS, block_report
from wh_rl.models import make_actor, make_exploration_policy, with_resolved_precision
from wh_rl.paths import config_dir
from wh_rl.rollouts import play_blocks
from wh_rl.symmetry import augment
from wh_rl.trace import TraceWriter
from wh_rl.warm_start import WALK_SEED_OFFSET, warm_start

EVAL_SEED_OFFSET = 1_000_003
"""The greedy-evaluation env is seeded with ``seed + EVAL_SEED_OFFSET``: its scenarios
never repeat the training stream."""
TRAIN_BLOCK = 100
"""Training replications are scored in blocks of 100, like the paper's curves."""
USER_ERRORS = (ConfigError, LayoutError, CheckpointError)


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite."""


class StopRequest:
    """SIGTERM or Ctrl-C asks the loop to save a checkpoint and stop between batches
    (raising from a signal handler mid-update can break library context managers);
    a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.signum: int | None = None

    def __call__(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    @contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@dataclass
class Progress:
    """Counters saved in every checkpoint; a resumed run continues from them."""

    frames: int = 0
    replications: int = 0
    updates: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    wall_seconds: float = 0.0


def budget_used(cfg: Config, progress: Progress) -> tuple[str, float, float, float]:
    """The budget with the largest share used (the first to run out at the current pace):
    its name, the amount used, the budget and the share."""
    budgets = {"replications": cfg.train.replications, "action steps": cfg.train.max_frames,
               "minutes": cfg.train.max_minutes}
    used = {"replications": progress.replications, "action steps": progress.frames,
            "minutes": progress.wall_seconds / 60}
    name = max((n for n in budgets if budgets[n]), key=lambda n: used[n] / budgets[n])
    return name, used[name], budgets[name], used[name] / budgets[name]


def scheduled_lr(cfg: Config, share: float) -> float:
    """``optim.lr`` until ``optim.lr_decay_from`` of the budget, then linear to ``optim.lr_end``
    at the budget's end (``lr_end`` null: constant). A wall-time budget has no known step
    count, so torch's step-based schedulers cannot express this."""
    optim = cfg.optim
    if optim.lr_end is None:
        return optim.lr
    fraction = min(max((share - optim.lr_decay_from) / (1 - optim.lr_decay_from), 0.0), 1.0)
    return optim.lr + fraction * (optim.lr_end - optim.lr)


class BudgetBar:
    """A progress bar toward whichever budget ends the run first: ``train.replications``,
    ``train.max_frames`` (action steps) or ``train.max_minutes``. It shows the budget with
    the largest share used (the first to run out at the current pace) and its share; the
    ETA is that budget's, not a replication count's (early replications are 250 steps
    long, so a bar over replications overstates the time by hours)."""

    def __init__(self, cfg: Config, progress: Progress, enabled: bool):
        self.cfg = cfg
        self.bar = tqdm(total=1.0, disable=not enabled, dynamic_ncols=True, file=sys.stderr,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")
        self.update(progress)

    def update(self, progress: Progress) -> None:
        name, used, budget, share = budget_used(self.cfg, progress)
        done = f"{used:.1f}/{budget:g}" if name == "minutes" else f"{used:,}/{budget:,}"
        self.description = f"{name} {done}"
        self.bar.set_description_str(self.description, refresh=False)
        self.bar.update(min(share, 1.0) - self.bar.n)

    def set_postfix(self, frames: int, eps: float, loss: float, acc0: float | None) -> None:
        """The run's state beside the bar: ``-`` for the loss before this process's first update (the
        warm-up, or a resumed run refilling its buffer) and for the accuracy before the first evaluation."""
        self.postfix = dict(frames=frames, eps=f"{eps:.3f}", loss="-" if math.isnan(loss) else f"{loss:.4f}",
                            acc0="-" if acc0 is None else f"{acc0:.1f}%")
        self.bar.set_postfix(**self.postfix, refresh=False)

    def close(self) -> None:
        self.bar.close()


def make_collector(cfg: Config, env, policy) -> Collector:
    """TorchRL's Collector over the batched env; ``collector.num_collectors`` > 0 runs
    that many worker processes, each with its own batched env."""
    common = dict(
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=-1,
        device=env.device,
        auto_register_policy_transforms=False,  # a feed-forward Q-network needs no InitTracker
    )
    if cfg.collector.num_collectors == 0:
        return Collector(env, policy, **common)
    factories = [partial(make_env, cfg, seed=cfg.seed + 1 + i) for i in range(cfg.collector.num_collectors)]
    return Collector(factories, policy, num_collectors=cfg.collector.num_collectors, **common)


def make_loss(cfg: Config, actor) -> tuple[DQNLoss, HardUpdate]:
    """Double-DQN loss (target network delayed) and its hard target copy.

    HardUpdate counts its own ``step()`` calls; the loop calls it once per collected
    batch, so an interval of ``target_update_frames / frames_per_batch`` calls copies
    the online network every ``target_update_frames`` action steps.
    """
    loss_module = DQNLoss(
        actor, loss_function=cfg.loss.loss_function, delay_value=True, double_dqn=cfg.loss.double_dqn
    )
    loss_module.make_value_estimator(gamma=cfg.loss.gamma)
    target_updater = HardUpdate(
        loss_module, value_network_update_interval=cfg.loss.target_update_frames // cfg.collector.frames_per_batch
    )
    return loss_module, target_updater


def make_optimizer(cfg: Config, loss_module: DQNLoss, state: dict | None = None) -> torch.optim.Adam:
    """Adam over the online network at ``optim.lr``, fused into one kernel with ``optim.fused``;
    ``state`` (a resumed run's) restores its moments and step counts, while the fused flag
    that state carries gives way to the config's."""
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr, fused=cfg.optim.fused)
    if state is not None:
        optimizer.load_state_dict(state)
        for group in optimizer.param_groups:
            group["fused"] = cfg.optim.fused
    return optimizer


class NStepTransitions:
    """n-step transitions from Collector batches ``[B, T]`` with TorchRL's
    ``MultiStepTransform`` (it lags ``n_steps`` behind and returns None until then).

    Near an episode's end the transform shortens the window to the terminal step but
    keeps the one-step ``("next", "terminated")`` flag, so the target would bootstrap
    from the terminal state; a window ends in a terminal state exactly when a task is
    selected there, which the (gathered) ``("next", "selected_task")`` records.
    """

    def __init__(self, n_steps: int, gamma: float):
        self.transform = MultiStepTransform(n_steps=n_steps, gamma=gamma)

    def __call__(self, data: TensorDict) -> TensorDict | None:
        out = self.transform.inv(data)
        if out is None:
            return None
        out["next", "terminated"] = (out["next", "selected_task"] >= 0).unsqueeze(-1)
        return out.reshape(-1)


class AdvantageLearning:
    """Advantage learning (Bellemare et al., 2016, "Increasing the action gap") as a correction
    of the sampled reward: the target becomes Y - alpha * (V(S) - Q(S, A)), with Q and
    V = max over the actor's allowed moves read from the target network. The optimal policy is
    unchanged, but at the fixed point every other move's gap to the best grows by 1 / (1 - alpha),
    so the fit error that flips a greedy argmax must be that much larger (``docs/recipe.md``)."""

    def __init__(self, loss_module: DQNLoss, alpha: float):
        self.loss_module, self.alpha = loss_module, alpha

    @torch.no_grad()
    def __call__(self, batch: TensorDict) -> TensorDict:
        actor = self.loss_module.value_network
        with self.loss_module.target_value_network_params.to_module(actor):
            values = actor(batch.select(*actor.in_keys))["action_value"]  # a new td: batch keeps its keys
        gap = values.max(-1).values - values.gather(-1, batch["action"].unsqueeze(-1)).squeeze(-1)
        batch["next", "reward"] = batch["next", "reward"] - self.alpha * gap.unsqueeze(-1)
        return batch


def make_advantage_learning(cfg: Config, loss_module: DQNLoss) -> AdvantageLearning | None:
    """The advantage-learning correction of ``loss.advantage_learning`` (None when it is 0: off)."""
    return AdvantageLearning(loss_module, cfg.loss.advantage_learning) if cfg.loss.advantage_learning else None


def one_update(cfg: Config, loss_module: DQNLoss, optimizer: torch.optim.Optimizer,
               advantage: AdvantageLearning | None, batch: TensorDict) -> float:
    """One optimizer step on a replay ``batch`` (which the advantage-learning correction, where
    set, changes in place): loss, backward, gradient-norm clip, Adam. Returns the loss; a loss
    that is not finite raises ``TrainingDiverged`` before it can reach the weights."""
    loss = loss_module(batch if advantage is None else advantage(batch))["loss"]
    if not torch.isfinite(loss):
        raise TrainingDiverged(f"the loss became {loss.item()}")
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
    optimizer.step()
    return loss.item()


def make_weight_average(cfg: Config, actor) -> AveragedModel | None:
    """The policy the run plays, an exponential moving average of the online ``actor``'s weights
    (``optim.ema_decay``; None when 0: off): ``update_parameters(actor)`` after each Adam step
    copies the weights the first time and then moves the average (1 − decay) of the way toward
    them. Its ``module`` is a greedy actor of its own; the online actor and its target learn as
    without it."""
    if not cfg.optim.ema_decay:
        return None
    return AveragedModel(actor, multi_avg_fn=get_ema_multi_avg_fn(cfg.optim.ema_decay))


def make_n_step(cfg: Config) -> NStepTransitions | None:
    """An n-step window of ``loss.n_steps`` (None for one-step targets). Each stream of batches needs
    its own: the window holds the last steps it was given."""
    return NStepTransitions(cfg.loss.n_steps, cfg.loss.gamma) if cfg.loss.n_steps > 1 else None


def make_hindsight(cfg: Config, env) -> HindsightRelabelling | None:
    """``buffer.hindsight_goals`` relabelled copies of each failed training replication, through an
    n-step window of their own (None when 0: off)."""
    if not cfg.buffer.hindsight_goals:
        return None
    return HindsightRelabelling(env, cfg.buffer.hindsight_goals, cfg.env.max_steps, make_n_step(cfg))


def make_replay_buffer(cfg: Config, env) -> TensorDictReplayBuffer:
    """Uniform replay over ``buffer.size`` transitions (int8 observations, as collected)."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.buffer.size, device=env.device), batch_size=cfg.optim.batch_size
    )


def make_train_trace(cfg: Config, run_dir: Path, env, progress: Progress):
    """The writer of ``trace.every`` (a null context when 0). Opened inside the trainer's
    ``StopRequest``, it holds a signal until the replication being written is whole and
    then hands it on, so Ctrl-C/SIGTERM still stop the loop between batches."""
    if not cfg.trace.every:
        return nullcontext()
    name = f"train_from_{progress.replications}.mcap" if progress.replications else "train.mcap"
    writer = TraceWriter(run_dir / "traces" / name, env, config=cfg)
    writer.finished = progress.replications  # a resumed run goes on counting
    return writer


def set_curriculum(cfg: Config, env, frames: int) -> None:
    """Let the training env's resets draw from the share of its maps (smallest first) that
    ``env.curriculum_frames`` allows after ``frames`` action steps (``wh_rl.env.curriculum_share``)."""
    if cfg.env.curriculum_frames:
        base = env.base_env
        base.sampled_layouts = max(1, math.ceil(curriculum_share(cfg, frames) * len(base.layouts)))


def finished_replications(data: TensorDict) -> TensorDict:
    """The replications that ended in a collected batch (flat ``[F]`` data)."""
    done = data["next", "done"].squeeze(-1)
    nxt = data["next"][done]
    return TensorDict(
        {
            "selected_task": nxt["selected_task"],
            "task_distances": nxt["task_distances"],
            "steps": nxt["step_count"].squeeze(-1),
        },
        batch_size=nxt.batch_size,
    )


def log_report(logger, prefix: str, report: dict, step: int) -> None:
    if logger is None:
        return
    for ft in FT_THRESHOLDS:
        logger.log_scalar(f"{prefix}/within_{ft}ft", report[str(ft)]["mean"], step=step)
    logger.log_scalar(f"{prefix}/no_selection", report["no_selection"], step=step)
    logger.log_scalar(f"{prefix}/mean_steps", report["mean_steps"], step=step)


def train(cfg: Config, run_dir: Path, resume_from: dict | None = None) -> dict:
    """Train, evaluate periodically, checkpoint; return the summary written to
    ``train_summary.json``."""
    commit = code_commit()  # the code this process loaded, whatever the checkout holds when the run ends
    torch.set_flush_denormal(cfg.train.flush_denormal)
    torch.manual_seed(cfg.seed)
    env = make_env(cfg)
    # What model.precision=auto means here, kept in the checkpoint and the exported model, so that
    # they evaluate and resume in the precision they trained in on any machine.
    cfg = with_resolved_precision(cfg, env.device)
    cell_ft = env.base_env.cell_ft
    actor = make_actor(cfg, env)
    policy, egreedy = make_exploration_policy(cfg, env, actor)
    loss_module, target_updater = make_loss(cfg, actor)
    optimizer = make_optimizer(cfg, loss_module, resume_from["optimizer"] if resume_from else None)
    buffer = make_replay_buffer(cfg, env)
    n_step = make_n_step(cfg)
    hindsight = make_hindsight(cfg, env)
    advantage = make_advantage_learning(cfg, loss_module)
    average = make_weight_average(cfg, actor)
    played = actor if average is None else average.module  # the greedy policy evaluated (and saved as weight_average)
    eval_env = make_env(cfg, num_envs=cfg.eval.block_size, seed=cfg.seed + EVAL_SEED_OFFSET)
    progress = Progress(next_eval=cfg.eval.interval_replications, next_checkpoint=cfg.checkpoint.interval_replications)
    if resume_from is not None:
        loss_module.load_state_dict(resume_from["loss_module"])
        egreedy.load_state_dict(resume_from["egreedy"])
        target_updater.counter = resume_from["target_updater_counter"]
        if average is not None and "weight_average" in resume_from:  # else it starts at the next update
            average.module.load_state_dict(resume_from["weight_average"]["actor"])
            average.n_averaged.fill_(resume_from["weight_average"]["updates"])
        progress = Progress(**resume_from["progress"])
        torch.set_rng_state(resume_from["rng"]["torch"])
        env.base_env._generator.set_state(resume_from["rng"]["env"])
        eval_env.base_env._generator.set_state(resume_from["rng"]["eval_env"])
    checkpoint_path = run_dir / CHECKPOINT_NAME
    # The replay buffer is not checkpointed (100,000 paper-layout transitions are about 0.5 GB), so a
    # resumed run refills it with warmup_frames transitions before its next update instead of
    # fitting its first batches to a few dozen.
    refill = min(cfg.buffer.warmup_frames, cfg.buffer.size) if resume_from is not None else 1
    if resume_from is not None:
        print(f"wh_rl.train: the replay buffer is not saved: {refill:,} new transitions before the next update",
              file=sys.stderr)

    def checkpoint(finished: bool = False) -> Path:
        return save_checkpoint(
            checkpoint_path,
            {
                "config": OmegaConf.to_container(OmegaConf.structured(cfg)),
                "loss_module": loss_module.state_dict(),
                "optimizer": optimizer.state_dict(),
                "egreedy": egreedy.state_dict(),
                "target_updater_counter": target_updater.counter,
                "progress": asdict(progress),
                "rng": {
                    "torch": torch.get_rng_state(),
                    "env": env.base_env._generator.get_state(),
                    "eval_env": eval_env.base_env._generator.get_state(),
                },
                "last_eval": last_eval,
                "finished": finished,
                **({} if average is None else
                   {"weight_average": {"actor": average.module.state_dict(), "updates": int(average.n_averaged)}}),
            },
        )

    logger = None
    if cfg.logger.backend != "none":
        extra = {"project": cfg.logger.project} if cfg.logger.backend == "wandb" else {}
        logger = get_logger(cfg.logger.backend, logger_name=str(run_dir), experiment_name="logs", **extra)
    if resume_from is None and cfg.train.warm_start_updates:
        error = warm_start(cfg, make_env(cfg, seed=cfg.seed + WALK_SEED_OFFSET), actor, optimizer, target_updater)
        print(f"wh_rl.train: warm start, {cfg.train.warm_start_updates:,} updates on exact Q*: squared error "
              f"{error:.5f}", file=sys.stderr)
    set_curriculum(cfg, env, progress.frames)
    collector = make_collector(cfg, env, policy)
    pending: list[TensorDict] = []
    last_eval: dict | None = resume_from.get("last_eval") if resume_from else None
    bar = BudgetBar(cfg, progress, enabled=cfg.train.progress)
    started = time.monotonic() - progress.wall_seconds
    loss_value = float("nan")
    stop = StopRequest()
    try:
        with stop.installed(), make_train_trace(cfg, run_dir, env, progress) as trace:
            for data in collector:
                # 1. Store the batch (and trace it) and count the replications it finished (exploration curves).
                if trace is not None:
                    trace.add_batch(data, epsilon=float(egreedy.eps), every=cfg.trace.every)
                transitions = data.reshape(-1) if n_step is None else n_step(data)
                if transitions is not None:
                    buffer.extend(transitions)
                relabelled = None if hindsight is None else hindsight(data)
                if relabelled is not None:
                    buffer.extend(relabelled)
                data = data.reshape(-1)
                progress.frames += data.shape[0]
                egreedy.step(data.shape[0])
                set_curriculum(cfg, env, progress.frames)
                ended = finished_replications(data)
                progress.replications += ended.shape[0]
                pending.append(ended)
                done_so_far = torch.cat(pending)
                while done_so_far.shape[0] >= TRAIN_BLOCK:
                    block, done_so_far = done_so_far[:TRAIN_BLOCK], done_so_far[TRAIN_BLOCK:]
                    report = block_report(block["selected_task"], block["task_distances"], block["steps"], cell_ft)
                    block_end = progress.replications - done_so_far.shape[0]  # this block's last replication
                    log_report(logger, "train", report, block_end)
                    if logger is not None:
                        logger.log_scalar("train/eps", float(egreedy.eps), step=block_end)
                        logger.log_scalar("train/frames", progress.frames, step=block_end)
                pending = [done_so_far]

                # 2. Learn: double-DQN updates on replay samples once the buffer is warm.
                updated = False
                if progress.frames >= cfg.buffer.warmup_frames and len(buffer) >= refill:
                    progress.wall_seconds = time.monotonic() - started
                    lr = scheduled_lr(cfg, budget_used(cfg, progress)[3])
                    for group in optimizer.param_groups:
                        group["lr"] = lr
                    for _ in range(cfg.optim.updates_per_batch):
                        batch = buffer.sample()
                        try:
                            loss_value = one_update(cfg, loss_module, optimizer, advantage,
                                                    augment(batch) if cfg.buffer.augment else batch)
                        except TrainingDiverged as err:
                            raise TrainingDiverged(
                                f"{err} at frame {progress.frames} (update {progress.updates}); stopped. "
                                f"The last good checkpoint is {checkpoint_path if checkpoint_path.exists() else 'none'}"
                            ) from None
                        if average is not None:
                            average.update_parameters(actor)
                        progress.updates += 1
                        updated = True
                target_updater.step()
                if cfg.collector.num_collectors:  # in-process collection shares the actor's weights
                    collector.update_policy_weights_()

                # 3. Greedy evaluation, logging, checkpoints.
                progress.wall_seconds = time.monotonic() - started
                finished = budget_used(cfg, progress)[3] >= 1
                due = cfg.eval.interval_replications and progress.replications >= progress.next_eval
                if due or (finished and cfg.eval.at_end):
                    scenarios = eval_env.base_env._generator.get_state()
                    last_eval = evaluate_greedy(cfg, eval_env, played, cell_ft)
                    log_report(logger, "eval", last_eval, progress.replications)
                    if average is not None:  # the online network on the same scenarios, for the average's gain
                        eval_env.base_env._generator.set_state(scenarios)
                        log_report(logger, "eval_online", evaluate_greedy(cfg, eval_env, actor, cell_ft),
                                   progress.replications)
                    if logger is not None:  # for time-to-accuracy: when (wall, action steps) it was reached
                        logger.log_scalar("eval/frames", progress.frames, step=progress.replications)
                        logger.log_scalar("eval/wall_seconds", time.monotonic() - started, step=progress.replications)
                    progress.next_eval = progress.replications + cfg.eval.interval_replications
                if logger is not None and updated:  # not while a resumed run refills its buffer
                    logger.log_scalar("train/loss", loss_value, step=progress.replications)
                    logger.log_scalar("train/lr", optimizer.param_groups[0]["lr"], step=progress.replications)
                bar.set_postfix(progress.frames, float(egreedy.eps), loss_value, last_eval["0"]["mean"] if last_eval else None)
                progress.wall_seconds = time.monotonic() - started
                bar.update(progress)
                if progress.replications >= progress.next_checkpoint and not finished:
                    checkpoint()
                    progress.next_checkpoint = progress.replications + cfg.checkpoint.interval_replications
                if stop.signum is not None:
                    raise KeyboardInterrupt(f"signal {stop.signum}")
                if finished:
                    break
    except KeyboardInterrupt:
        progress.wall_seconds = time.monotonic() - started
        path = checkpoint()
        bar.close()
        print(f"\nwh_rl.train: interrupted; saved {path} (resume with resume={run_dir})", file=sys.stderr)
        raise
    finally:
        bar.close()
        collector.shutdown()
    progress.wall_seconds = time.monotonic() - started
    checkpoint(finished=True)
    summary = {"progress": asdict(progress), "last_eval": last_eval, "checkpoint": str(checkpoint_path),
               "threads": torch.get_num_threads(), "precision": cfg.model.precision,
               "commit": commit, "cpu": cpu_name()}
    write_text(run_dir / "train_summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def evaluate_greedy(cfg: Config, eval_env, actor, cell_ft: float) -> dict:
    """Table-1 figures of the greedy policy over ``eval.blocks`` fresh blocks."""
    played = play_blocks(eval_env, actor, cfg.eval.blocks * cfg.eval.block_size, skip_finished=True,
                        stop_loops=True)
    return block_report(played["selected_task"], played["task_distances"], played["steps"], cell_ft, cfg.eval.block_size)


register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="config")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = validate(dict_cfg)
        run_dir = Path(HydraConfig.get().runtime.output_dir)
        resume_from = None
        if cfg.resume:
            path = resolve_checkpoint(cfg.resume)
            resume_from = load_checkpoint(path)
            if resume_from.get("model_only"):
                raise CheckpointError(f"{path}: a model file (no optimizer or replay state); resume needs a "
                                      "training run's checkpoint.pt")
            if resume_from.get("finished"):
                print(f"wh_rl.train: {path} is a finished run; resuming extends it to the new budget", file=sys.stderr)
            # The checkpoint's config, with the command line's dotted overrides on top
            # (e.g. train.max_frames=2000000 extends the budget).
            overrides = [o for o in HydraConfig.get().overrides.task if not o.startswith("resume=")]
            cfg = config_from_saved(resume_from["config"], overrides, source=str(path))
            run_dir = path.parent
            move_job_log_to(run_dir)
            print(f"wh_rl.train: resuming {path} at {resume_from['progress']['replications']} replications",
                  file=sys.stderr)
        summary = train(cfg, run_dir, resume_from)
    except USER_ERRORS as err:
        fail(f"wh_rl.train: error: {err}")
    except TrainingDiverged as err:
        fail(f"wh_rl.train: {err}")
    except KeyboardInterrupt:
        sys.exit(130)
    report = summary["last_eval"]
    if report:
        cells = ", ".join(f"{ft} ft {report[str(ft)]['mean']:.1f}%" for ft in FT_THRESHOLDS)
        print(f"wh_rl.train: done in {run_dir}: greedy accuracy ({report['replications']} replications) within {cells}; "
              f"no selection {report['no_selection']:.1f}%", file=sys.stderr)


if __name__ == "__main__":
    main()
