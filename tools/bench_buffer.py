"""Disk size of the replay buffer that ``checkpoint.buffer=true`` keeps beside a checkpoint, per transition.

Collects ``--transitions`` transitions as training stores them (the run's config with ``--override``s,
ε-greedy from an untrained network), dumps them with ``wh_rl.learner.checkpoint.save_buffer`` (TorchRL's
storage checkpointing) and prints the bytes a transition takes and what ``buffer.size`` of them would.

    python tools/bench_buffer.py                               # the paper layout, the default buffer.size
    python tools/bench_buffer.py --override layout=warehouse model=planner
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path

from torchrl.collectors import Collector

from wh_rl.config import compose_config
from wh_rl.learner.checkpoint import save_buffer
from wh_rl.learner.data import make_replay_buffer
from wh_rl.learner.models import make_actor, make_exploration_policy
from wh_rl.warehouse.factory import make_env


def dump_bytes(overrides: list[str], transitions: int) -> tuple[int, int]:
    """(bytes of the dump of ``transitions`` collected transitions, the config's ``buffer.size``)."""
    cfg = compose_config(["device=cpu", *overrides])
    size = cfg.buffer.size
    cfg.buffer.size = transitions
    env = make_env(cfg)
    policy, _ = make_exploration_policy(cfg, env, make_actor(cfg, env))
    buffer = make_replay_buffer(cfg, env)
    collector = Collector(env, policy, frames_per_batch=cfg.collector.frames_per_batch, total_frames=transitions,
                          auto_register_policy_transforms=False)
    for data in collector:
        buffer.extend(data.reshape(-1))
    collector.shutdown()
    with tempfile.TemporaryDirectory() as tmp:
        folder = save_buffer(buffer, Path(tmp), frames=len(buffer))
        dumped = int(subprocess.run(["du", "-sb", str(folder)], capture_output=True, text=True, check=True)
                     .stdout.split()[0])
    return dumped, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=2000, help="how many to collect and dump")
    parser.add_argument("--override", nargs="*", default=[], help="Hydra overrides of the training config")
    args = parser.parse_args()
    dumped, size = dump_bytes(args.override, args.transitions)
    each = dumped / args.transitions
    print(f"{args.transitions} transitions: {dumped:,} bytes, {each:,.0f} bytes each; "
          f"buffer.size={size:,}: {each * size / 1e9:.2f} GB")


if __name__ == "__main__":
    main()
