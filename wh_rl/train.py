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
import sys
import time
from dataclasses import asdict
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.record.loggers import get_logger

from wh_rl.common.atomic import write_text
from wh_rl.common.build_info import code_commit, cpu_name
from wh_rl.common.cli import fail, move_job_log_to
from wh_rl.common.errors import UserError
from wh_rl.common.paths import config_dir
from wh_rl.config import Config, config_from_saved, register_schemas, validate
from wh_rl.learner.checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    load_buffer,
    load_checkpoint,
    resolve_checkpoint,
    save_buffer,
    save_checkpoint,
)
from wh_rl.learner.data import (
    finished_replications,
    make_collector,
    make_hindsight,
    make_replay_buffer,
    make_train_trace,
    set_curriculum,
)
from wh_rl.learner.loss import (
    TrainingDiverged,
    make_advantage_learning,
    make_loss,
    make_n_step,
    make_optimizer,
    make_weight_average,
    one_update,
    scheduled_lr,
)
from wh_rl.learner.models import make_actor, make_exploration_policy, with_resolved_precision
from wh_rl.learner.progress import BudgetBar, Progress, StopRequest, budget_used
from wh_rl.learner.symmetry import augment
from wh_rl.learner.walk import play_walks, walking_network
from wh_rl.learner.warm_start import WALK_SEED_OFFSET, warm_start
from wh_rl.traces.live import check_port
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.metrics import FT_THRESHOLDS, block_report
from wh_rl.warehouse.rollouts import play_blocks

EVAL_SEED_OFFSET = 1_000_003
"""The greedy-evaluation env is seeded with ``seed + EVAL_SEED_OFFSET``: its scenarios
never repeat the training stream."""


TRAIN_BLOCK = 100
"""Training replications are scored in blocks of 100, like the paper's curves."""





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
    # A resumed run samples from its saved replay buffer (checkpoint.buffer=true); without one it refills the
    # buffer with warmup_frames transitions before its next update instead of fitting its first batches to a
    # few dozen.
    refill = 1
    if resume_from is not None:
        missing = load_buffer(buffer, run_dir, progress.frames) if cfg.checkpoint.buffer else "checkpoint.buffer=false"
        if missing is None:
            print(f"wh_rl.train: restored the replay buffer ({len(buffer):,} transitions)", file=sys.stderr)
        else:
            refill = min(cfg.buffer.warmup_frames, cfg.buffer.size)
            print(f"wh_rl.train: the replay buffer is not restored ({missing}): {refill:,} new transitions before "
                  "the next update", file=sys.stderr)

    def checkpoint(finished: bool = False) -> Path:
        if cfg.checkpoint.buffer:  # first: a buffer newer than its checkpoint is refused on resume, never used
            save_buffer(buffer, run_dir, progress.frames)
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
                    if trace is not None:
                        trace.add_training("train", block_end, progress.frames, report, float(egreedy.eps))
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
                    blocks = cfg.eval.final_blocks if finished and cfg.eval.final_blocks else cfg.eval.blocks
                    last_eval = evaluate_greedy(cfg, eval_env, played, cell_ft, blocks)
                    log_report(logger, "eval", last_eval, progress.replications)
                    if trace is not None:
                        trace.add_training("eval", progress.replications, progress.frames, last_eval)
                    if average is not None:  # the online network on the same scenarios, for the average's gain
                        eval_env.base_env._generator.set_state(scenarios)
                        log_report(logger, "eval_online", evaluate_greedy(cfg, eval_env, actor, cell_ft, blocks),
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


def evaluate_greedy(cfg: Config, eval_env, actor, cell_ft: float, blocks: int) -> dict:
    """Table-1 figures of the greedy policy over ``blocks`` fresh blocks (a planner walks its move map:
    ``wh_rl.learner.walk``, the same selections as the env's searches)."""
    network = walking_network(actor, eval_env)
    if network is not None:
        played = torch.cat([play_walks(eval_env, network, cfg.policy.mask_obstacles) for _ in range(blocks)])
    else:
        played = play_blocks(eval_env, actor, blocks * cfg.eval.block_size, skip_finished=True, stop_loops=True)
    return block_report(played["selected_task"], played["task_distances"], played["steps"], cell_ft, cfg.eval.block_size)


register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="config")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = validate(dict_cfg)
        if cfg.trace.live:  # before any env is built; the server itself starts with the training trace
            check_port(cfg.trace.port)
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
    except UserError as err:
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
