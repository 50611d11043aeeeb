"""Environment throughput: env steps per second with random actions, from one run.

Three ways of stepping a layout (the paper's by default, ``--layout``; 4 tasks) side by side, for each
batch size:

* ``make_env``: the training env, ``WarehouseEnv`` with all transforms (frame stack,
  step counter, return), driven by ``step_and_maybe_reset`` as a Collector does;
* ``raw``: the same step, frame stack and automatic reset as plain tensor operations
  without TorchRL: our limit;
* ``serial``: what a user would write without a batched env, ``torchrl.envs.SerialEnv``
  over one single-instance ``make_env`` per instance (same transforms).

    python tools/bench_env.py               # B = 1, 64, 1024, 4096
    python tools/bench_env.py --batch 4096 --seconds 5 --profile
    python tools/bench_env.py --layout warehouse --batch 1 64 256    # the 63x161 warehouse
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import torch
from torchrl.envs import SerialEnv

from wh_rl.config import Config, LayoutConfig
from wh_rl.warehouse.env import MOVES
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.maps import load_layout


def timed(step, seconds: float, min_steps: int = 3) -> float:
    """Calls of ``step`` per second, after two warm-up calls."""
    step(), step()
    count, start = 0, time.perf_counter()
    while count < min_steps or time.perf_counter() - start < seconds:
        step()
        count += 1
    return count / (time.perf_counter() - start)


LAYOUT = "paper"
"""The layout benchmarked (``--layout``)."""


def config() -> Config:
    return Config(layout=LayoutConfig(name=LAYOUT))


def make_env_stepper(batch: int):
    """One ``step_and_maybe_reset`` of the training env with random actions, per call."""
    env = make_env(config(), num_envs=batch)
    state = {"td": env.reset()}

    def step():
        td = state["td"]
        td["action"] = torch.randint(0, 4, (batch,))
        _, state["td"] = env.step_and_maybe_reset(td)

    return step


def bench_make_env(batch: int, seconds: float) -> float:
    return batch * timed(make_env_stepper(batch), seconds)


def bench_serial(batch: int, seconds: float) -> float:
    cfg = config()
    env = SerialEnv(batch, lambda: make_env(cfg, num_envs=1))
    state = {"td": env.reset()}

    def step():
        td = state["td"]
        td["action"] = torch.randint(0, 4, td.batch_size)
        _, state["td"] = env.step_and_maybe_reset(td)

    rate = batch * timed(step, seconds, min_steps=2)
    env.close()
    return rate


class RawEnv:
    """The env's step, frame stack, step limit and automatic reset in plain torch."""

    def __init__(self, batch: int, task_count: int = 4, max_steps: int = 250, frames: int = 4):
        layout = load_layout(LAYOUT)
        self.batch, self.k, self.max_steps = batch, task_count, max_steps
        self.h, self.w = layout.height, layout.width
        base = torch.zeros(self.h * self.w, dtype=torch.int8)
        base[layout.obstacle.flatten()] = -1
        self.base = base
        self.pathway_cells = layout.pathway.flatten().nonzero().squeeze(1)
        self.candidates = layout.task_candidate.flatten().nonzero().squeeze(1)
        self.walkable = torch.nn.functional.pad(layout.pathway, (1, 1, 1, 1)).flatten()
        self.moves = torch.tensor(MOVES)
        self.rewards = torch.tensor([-0.01, -0.05, -1.0, 1.0])
        self.vehicle = torch.zeros(batch, dtype=torch.long)
        self.tasks = torch.zeros(batch, task_count, dtype=torch.long)
        self.visited = torch.zeros(batch, self.h * self.w, dtype=torch.bool)
        self.plane = base.expand(batch, -1).clone()
        self.stack = torch.zeros(batch, frames, self.h * self.w, dtype=torch.int8)
        self.steps = torch.zeros(batch, dtype=torch.long)
        self.returns = torch.zeros(batch)
        self.reset(torch.arange(batch))

    def reset(self, ids: torch.Tensor) -> None:
        n = ids.numel()
        vehicle = self.pathway_cells[torch.randint(self.pathway_cells.numel(), (n,))]
        scores = torch.rand(n, self.candidates.numel())
        scores.masked_fill_(self.candidates == vehicle.unsqueeze(1), 2.0)
        tasks = self.candidates[scores.topk(self.k, largest=False).indices]
        visited = torch.zeros(n, self.h * self.w, dtype=torch.bool)
        visited.scatter_(1, vehicle.unsqueeze(1), True)
        plane = torch.where(visited, torch.tensor(-5, dtype=torch.int8), self.base)
        plane.scatter_(1, tasks, 100)
        plane.scatter_(1, vehicle.unsqueeze(1), 33)
        self.vehicle[ids], self.tasks[ids], self.visited[ids] = vehicle, tasks, visited
        self.plane[ids] = plane
        self.stack[ids] = plane.unsqueeze(1)
        self.steps[ids], self.returns[ids] = 0, 0.0

    def step(self, action: torch.Tensor):
        w = self.w
        row, col = self.vehicle // w, self.vehicle % w
        move = self.moves[action]
        tr, tc = row + move[:, 0], col + move[:, 1]
        blocked = ~self.walkable[(tr + 1) * (w + 2) + tc + 1]
        target = torch.where(blocked, self.vehicle, tr * w + tc)
        hit = self.tasks == target.unsqueeze(1)
        reached = hit.any(1) & ~blocked
        revisit = self.visited.gather(1, target.unsqueeze(1)).squeeze(1) & ~blocked
        event = torch.where(reached, 3, torch.where(blocked, 2, revisit.long()))
        reward = self.rewards[event]
        self.visited.scatter_(1, target.unsqueeze(1), True)
        plane = self.plane.clone()
        plane.scatter_(1, self.vehicle.unsqueeze(1), -5)
        plane.scatter_(1, target.unsqueeze(1), 33)
        self.plane, self.vehicle = plane, target
        stack = torch.cat((self.stack[:, 1:], plane.unsqueeze(1)), 1)
        self.stack = stack
        self.steps += 1
        self.returns += reward
        done = reached | (self.steps >= self.max_steps)
        out = (stack, reward, done, hit.long().argmax(1))
        ids = done.nonzero().squeeze(1)
        if ids.numel():
            self.stack = stack.clone()  # the output keeps the terminal frames
            self.reset(ids)
        return out


def bench_raw(batch: int, seconds: float) -> float:
    env = RawEnv(batch)
    return batch * timed(lambda: env.step(torch.randint(0, 4, (batch,))), seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    parser.add_argument("--profile", action="store_true", help="also profile 50 make_env steps at the largest batch")
    parser.add_argument("--profile-only", action="store_true", help="only the profile, no table")
    parser.add_argument("--layout", default="paper", help="a conf/layout name or a map file")
    args = parser.parse_args()
    global LAYOUT
    LAYOUT = args.layout
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; layout {args.layout}, 4 tasks, random actions")
    if not args.profile_only:
        print("| B | make_env (steps/s) | raw tensors (steps/s) | SerialEnv (steps/s) | make_env / raw | make_env / serial |")
        print("|---:|---:|---:|---:|---:|---:|")
        for batch in args.batch:
            ours, raw, serial = (bench(batch, args.seconds) for bench in (bench_make_env, bench_raw, bench_serial))
            print(f"| {batch:,} | {ours:,.0f} | {raw:,.0f} | {serial:,.0f} | {ours / raw:.2f} | {ours / serial:,.0f}x |",
                  flush=True)
    if args.profile or args.profile_only:
        step = make_env_stepper(max(args.batch))
        step(), step()
        profiler = cProfile.Profile()
        profiler.runcall(lambda: [step() for _ in range(50)])
        pstats.Stats(profiler).sort_stats("tottime").print_stats(12)

if __name__ == "__main__":
    main()
