"""Training-loop throughput with the paper's network, against the loop's limit.

Runs the real loop (``wh_rl.train.train``) on the paper layout for a fixed number of
action steps, then, in the same process, times the bare network work that loop did:
the same number of double-DQN updates (loss forward, backward, clip, Adam) on batches
of the same size, and the same number of policy forwards on ``env.num_envs``
observations. The share of the loop's time that is network work is the figure of merit.
Each ``--variants`` entry (Hydra overrides on top of the common ones) gets its own row, in
the same process, so their ratio is measured under the same load.

    python tools/bench_train.py                        # 6,000 action steps, recipe, fp32 and bf16
    python tools/bench_train.py --variants optim.fused=false optim.fused=true   # Adam's kernel
    python tools/bench_train.py --frames 20000 --variants "model.precision=bf16 optim.updates_per_batch=4"
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from wh_rl.config import compose_config
from wh_rl.learner.loss import make_advantage_learning, make_loss, make_optimizer, one_update
from wh_rl.learner.models import make_actor
from wh_rl.train import train
from wh_rl.warehouse.factory import make_env


def bare_network_seconds(cfg, updates: int, policy_calls: int) -> float:
    """Seconds for ``updates`` optimizer steps (advantage-learning target included where the
    config has it) and ``policy_calls`` greedy forwards."""
    env = make_env(cfg)
    actor = make_actor(cfg, env)
    loss_module, _ = make_loss(cfg, actor)
    advantage = make_advantage_learning(cfg, loss_module)
    optimizer = make_optimizer(cfg, loss_module)
    sample = env.rollout(4, actor, break_when_any_done=False).reshape(-1)  # masked moves only, as in training
    batch = sample[torch.randint(sample.shape[0], (cfg.optim.batch_size,))]
    observations = env.reset()
    start = time.perf_counter()
    for _ in range(updates):
        one_update(cfg, loss_module, optimizer, advantage, batch.clone())  # the batch is reused
    with torch.no_grad():
        for _ in range(policy_calls):
            actor(observations.clone())
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=6000, help="action steps of the timed loop")
    parser.add_argument("--variants", nargs="+", default=["model.precision=fp32", "model.precision=bf16"],
                        help="one row each: Hydra overrides separated by spaces, e.g. 'model.precision=bf16 optim.fused=false'")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every row, e.g. optim.updates_per_batch=2")
    args = parser.parse_args()
    fixed = ["train.progress=false", "logger.backend=none", "eval.interval_replications=0", "eval.at_end=false",
             "train.replications=10000000", f"train.max_frames={args.frames}", "train.max_minutes=null",
             "buffer.warmup_frames=256", "checkpoint.interval_replications=10000000"]
    rows = []
    for variant in args.variants:
        cfg = compose_config(fixed + args.overrides + variant.split())
        with tempfile.TemporaryDirectory() as run_dir:
            summary = train(cfg, Path(run_dir))
        progress = summary["progress"]
        loop = progress["wall_seconds"]  # the loop itself, without set-up and the final checkpoint
        policy_calls = progress["frames"] // cfg.env.num_envs
        bare = bare_network_seconds(cfg, progress["updates"], policy_calls)
        rows.append((variant, progress, loop, bare, policy_calls))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; layout {cfg.layout.name}, "
          f"{cfg.task_count} tasks, {cfg.env.num_envs} envs, batch {cfg.optim.batch_size}, "
          f"{cfg.optim.updates_per_batch} update(s) per {cfg.collector.frames_per_batch} frames")
    print("| variant | loop s | frames/s | updates/s | bare network s (updates + policy forwards) | network share |")
    print("|---|---:|---:|---:|---:|---:|")
    for variant, progress, loop, bare, policy_calls in rows:
        print(f"| {variant} | {loop:.1f} | {progress['frames'] / loop:,.0f} | {progress['updates'] / loop:,.1f} | "
              f"{bare:.1f} ({progress['updates']} + {policy_calls}) | {bare / loop:.0%} |")
    if len(rows) == 2:
        print(f"updates/s {rows[1][0]} / {rows[0][0]}: {rows[0][2] / rows[1][2]:.2f}x")


if __name__ == "__main__":
    main()
