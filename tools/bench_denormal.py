"""Denormal floats in a training run's optimizer state, and what they cost an update.

Loads a run's ``checkpoint.pt`` (weights and Adam's moments), counts the float32 values
below 1.2e-38 in each of Adam's moment tensors, then times one training update of that
run's recipe (advantage-learning target, double-DQN loss, backward, clip, Adam step) on a
replay-sized batch of fresh transitions, and the Adam step alone, with
``torch.set_flush_denormal`` off and on. Each setting runs in its own process: the flag is
per thread, and a worker thread started while it was on keeps it.

    python tools/bench_denormal.py --checkpoint runs/table1_fused/2tasks/seed0/checkpoint.pt
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import torch

from wh_rl.learner.checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint


def time_updates(checkpoint: Path, flush: bool, updates: int) -> dict:
    """Milliseconds per update and per Adam step from ``checkpoint``'s state (this process)."""
    torch.set_flush_denormal(flush)
    from wh_rl.config import config_from_saved
    from wh_rl.learner.loss import make_advantage_learning, make_loss, make_optimizer, one_update
    from wh_rl.learner.models import make_actor
    from wh_rl.warehouse.factory import make_env

    saved = load_checkpoint(checkpoint)
    cfg = config_from_saved(saved["config"], source=str(checkpoint))
    env = make_env(cfg)
    loss_module, _ = make_loss(cfg, make_actor(cfg, env))
    loss_module.load_state_dict(saved["loss_module"])
    optimizer = make_optimizer(cfg, loss_module, saved["optimizer"])
    advantage = make_advantage_learning(cfg, loss_module)
    data = env.rollout(8, break_when_any_done=False).reshape(-1)
    batch = data[torch.randint(data.shape[0], (cfg.optim.batch_size,))]

    def update():
        one_update(cfg, loss_module, optimizer, advantage, batch.clone())  # the batch is reused

    def per_call_ms(fn) -> float:
        fn()  # warm-up
        start = time.perf_counter()
        for _ in range(updates):
            fn()
        return (time.perf_counter() - start) / updates * 1000

    return {"update_ms": per_call_ms(update), "step_ms": per_call_ms(optimizer.step)}


def census(checkpoint: Path) -> list[tuple[int, str, tuple, int]]:
    """(parameter index, moment, shape, denormal count) for each of Adam's moment tensors. Read
    from the bits (exponent 0, mantissa not), so a process that flushes denormals counts them too."""
    rows = []
    for index, state in load_checkpoint(checkpoint)["optimizer"]["state"].items():
        for moment in ("exp_avg", "exp_avg_sq"):
            bits = state[moment].float().contiguous().view(torch.int32)
            denormal = ((bits & 0x7F800000) == 0) & ((bits & 0x007FFFFF) != 0)
            rows.append((index, moment, tuple(bits.shape), int(denormal.sum())))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True, help="a training run's checkpoint.pt (or its directory)")
    parser.add_argument("--updates", type=int, default=30, help="timed updates per setting")
    parser.add_argument("--time-one", choices=["off", "on"], help=argparse.SUPPRESS)  # the child process
    args = parser.parse_args()
    try:
        args.checkpoint = resolve_checkpoint(args.checkpoint)
    except CheckpointError as err:
        sys.exit(f"bench_denormal: {err}")
    if args.time_one:
        print(json.dumps(time_updates(args.checkpoint, args.time_one == "on", args.updates)))
        return
    print("| Adam parameter | moment | shape | denormal values | share |")
    print("|---:|---|---|---:|---:|")
    for index, moment, shape, count in census(args.checkpoint):
        if count:
            print(f"| {index} | {moment} | {' x '.join(map(str, shape))} | {count:,} | "
                  f"{count / torch.Size(shape).numel():.1%} |")
    print(f"\ntorch {torch.__version__}, {torch.get_num_threads()} threads; {args.updates} updates per setting\n")
    print("| torch.set_flush_denormal | Adam step ms | update ms |")
    print("|---|---:|---:|")
    for setting in ("off", "on"):
        child = subprocess.run([sys.executable, __file__, "--checkpoint", str(args.checkpoint), "--updates",
                                str(args.updates), "--time-one", setting], capture_output=True, text=True, check=True)
        timing = json.loads(child.stdout.strip().splitlines()[-1])
        print(f"| {setting} | {timing['step_ms']:.1f} | {timing['update_ms']:.1f} |")


if __name__ == "__main__":
    main()
