"""Cost of recording traces: greedy replications with and without ``wh_rl.traces``, in one run.

The paper layout (``--layout`` another), 4 tasks, a randomly initialised actor of the paper's
CNN (``--model planner``: the layout-general planner, which takes any map size), ``--envs``
replications at a time. Each round plays the same scenarios twice (the env is
reseeded): ``wh_rl.warehouse.rollouts.play_blocks`` (an evaluation as the trainer runs it), then
``wh_rl.traces.record.record_replications`` into a temporary file. Prints both times (the
fastest round of each, the least disturbed on a shared machine), their ratio (the
budget is 1.5x), the time spent inside the trace writer (encoding and writing, the
cost recording adds) and the trace's bytes per action step.

    python tools/bench_trace.py                      # 1,000 replications, 100 envs, 1 round
    python tools/bench_trace.py --rounds 2 --threads 2
    python tools/bench_trace.py --layout warehouse --model planner --replications 200   # 63x161
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from wh_rl.config import Config, LayoutConfig, ModelConfig
from wh_rl.learner.models import make_actor
from wh_rl.traces.record import record_replications
from wh_rl.traces.writer import TraceWriter
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.rollouts import play_blocks


class WriterClock:
    """Accumulates the wall time spent in ``TraceWriter.add_replication`` and ``close``."""

    def __init__(self):
        self.seconds = 0.0
        for name in ("add_replication", "close"):
            setattr(TraceWriter, name, self._timed(getattr(TraceWriter, name)))

    def _timed(self, method):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
        return timed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=1000)
    parser.add_argument("--envs", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: steady on a shared machine)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--layout", default="paper", help="a conf/layout name or a map file")
    parser.add_argument("--model", default="paper_cnn", choices=["paper_cnn", "planner"])
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    model = ModelConfig() if args.model == "paper_cnn" else ModelConfig(name="planner", channels=[], kernels=[],
                                                                          strides=[], dilations=[], hidden=32)
    cfg = Config(device="cpu", layout=LayoutConfig(name=args.layout), model=model)
    env = make_env(cfg, num_envs=args.envs, seed=args.seed)
    actor = make_actor(cfg, env)
    clock = WriterClock()
    plain, traced, writer = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        for _ in range(args.rounds):
            env.set_seed(args.seed)
            start = time.perf_counter()
            played = play_blocks(env, actor, args.replications)
            plain.append(time.perf_counter() - start)
            env.set_seed(args.seed)
            clock.seconds = 0.0
            start = time.perf_counter()
            recorded = record_replications(env, actor, path, replications=args.replications, config=cfg)
            traced.append(time.perf_counter() - start)
            writer.append(clock.seconds)
            if not torch.equal(played["steps"], recorded["steps"]):
                raise SystemExit("bench_trace: the two passes played different replications")
        size = os.path.getsize(path)
    steps = int(played["steps"].sum())
    base, rec, inside = min(plain), min(traced), min(writer)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, torch threads {args.threads}, torch {torch.__version__}")
    print(f"{args.replications} greedy replications, layout {args.layout}, {args.model}, 4 tasks, {args.envs} envs: "
          f"{steps} action steps; "
          f"best of {args.rounds} round(s)")
    print(f"play_blocks          {base:8.2f} s  ({steps / base:,.0f} steps/s)")
    print(f"record_replications  {rec:8.2f} s  ({steps / rec:,.0f} steps/s)")
    print(f"ratio {rec / base:.2f}x (budget 1.50x); in the trace writer {inside:.2f} s "
          f"({inside / steps * 1e6:.0f} us per step, {inside / base:.0%} of play_blocks)")
    print(f"trace {size / 1e6:.1f} MB, {size / steps:.0f} bytes per step")


if __name__ == "__main__":
    main()
