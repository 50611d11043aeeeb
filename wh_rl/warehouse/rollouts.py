"""Run whole replications with a policy: each sub-env plays exactly one replication."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase, StepCounter
from torchrl.envs.utils import step_mdp

SUMMARY_KEYS = ("vehicle_position", "task_positions", "task_distances")


@torch.no_grad()
def play_replications(env: EnvBase, policy, scenarios: TensorDictBase | None = None, *,
                      skip_finished: bool = False, stop_loops: bool = False,
                      revisit_fallback: bool = False) -> TensorDict:
    """One replication per sub-env of ``env`` (a ``make_env`` env), played to its end.

    ``scenarios`` (optional): ``vehicle_position`` ``[B, 2]`` and ``task_positions``
    ``[B, K, 2]`` to start from. Returns, per replication: the start
    (``vehicle_position``, ``task_positions``, ``task_distances``), ``selected_task``
    (``-1``: none within the step limit), ``steps`` and ``return``. ``skip_finished``
    runs the policy only on the replications still searching (for a policy that acts
    on each row alone, like the Q-network actor: a batch then costs network work only
    for its unfinished searches).

    ``stop_loops`` (for a deterministic policy of the observation, like the greedy
    actor): the frame stack holds the whole search state, so a replication that sees
    a frame stack it saw before repeats itself until the step limit. It is ended there
    with the outcome it would reach, no task after ``max_steps`` steps, and ``return``
    NaN (not played out). Stacks are compared by a 64-bit hash (``LoopDetector``).

    ``revisit_fallback`` (an evaluation-time rule, reported apart from the greedy
    figure): on the c-th return to a frame stack the policy's move is replaced by the
    (c+1)-th best move by ``action_value`` among those that stay on the pathway
    (``next_best_move``), so a loop is left instead of repeated; the replication is then
    played to a task or the step limit (no loop is cut).
    """
    if revisit_fallback and stop_loops:
        raise ValueError("stop_loops and revisit_fallback exclude each other: the fallback leaves the loops")
    td = env.reset(scenarios.clone() if scenarios is not None else None)
    summary = td.select(*SUMMARY_KEYS).clone()
    batch = env.batch_size[0]
    finished = torch.zeros(batch, dtype=torch.bool, device=env.device)
    selected = torch.full((batch,), -1, dtype=torch.long, device=env.device)
    steps = torch.zeros(batch, dtype=torch.long, device=env.device)
    returns = torch.zeros(batch, dtype=torch.float32, device=env.device)
    loops = LoopDetector(td["observation"]) if stop_loops or revisit_fallback else None
    limit = step_limit(env) if stop_loops else None
    act = with_revisit_fallback(policy) if revisit_fallback else policy
    while not finished.all():
        if revisit_fallback:
            td.set("revisits", loops.visits(td["observation"]))
        elif stop_loops:
            looping = (loops.visits(td["observation"]) > 0) & ~finished
            steps = torch.where(looping, limit, steps)
            returns = torch.where(looping, torch.nan, returns)
            finished |= looping
            if finished.all():
                break
        td = env.step(act_where(act, td, ~finished) if skip_finished else act(td))
        nxt = td["next"]
        done = nxt["done"].squeeze(-1) & ~finished
        selected = torch.where(done, nxt["selected_task"], selected)
        steps = torch.where(done, nxt["step_count"].squeeze(-1), steps)
        returns = torch.where(done, nxt["episode_reward"].squeeze(-1), returns)
        finished |= done
        td = step_mdp(td)
    summary.update({"selected_task": selected, "steps": steps, "return": returns})
    return summary


def step_limit(env: EnvBase) -> int:
    """``max_steps`` of the env's ``StepCounter`` (``make_env`` adds one)."""
    return next(t.max_steps for t in env.transform if isinstance(t, StepCounter))


class LoopDetector:
    """Per row, whether the current frame stack was seen before in this replication.

    Each stack is reduced to a 64-bit linear hash (random weights, int64 wrap-around);
    two different stacks collide with probability about 2^-57 (code differences are
    below 2^7), so a replication's 250 stacks are told apart for all practical purposes.
    """

    def __init__(self, observation: torch.Tensor):
        generator = torch.Generator().manual_seed(0)
        weights = torch.randint(-2**62, 2**62, (observation[0].numel(),), generator=generator) | 1
        self.weights = weights.to(observation.device)
        self.seen = torch.empty((0, observation.shape[0]), dtype=torch.long, device=observation.device)

    def visits(self, observation: torch.Tensor) -> torch.Tensor:
        """How many times each row's ``observation`` was seen before; then remembers it."""
        current = (observation.reshape(observation.shape[0], -1).long() * self.weights).sum(1)
        visits = (self.seen == current).sum(0)
        self.seen = torch.cat([self.seen, current.unsqueeze(0)])
        return visits


def next_best_move(td: TensorDictBase) -> torch.Tensor:
    """``action`` where ``revisits`` is 0; on the c-th revisit, the move ranked c % n by
    ``action_value`` among the n moves of ``action_mask`` (0: the best). For a masked
    greedy policy the first revisit takes the second-best move, the next the third."""
    values = td["action_value"].float().masked_fill(~td["action_mask"], -torch.inf)
    ranked = values.argsort(dim=-1, descending=True, stable=True)
    allowed = td["action_mask"].sum(-1).clamp(min=1)
    revisits = td["revisits"]
    choice = ranked.gather(-1, (revisits % allowed).unsqueeze(-1)).squeeze(-1)
    return torch.where(revisits > 0, choice, td["action"])


def with_revisit_fallback(policy):
    """``policy`` followed by ``next_best_move`` (reads the ``revisits`` count that
    ``play_replications`` writes before each step)."""

    def act(td: TensorDictBase) -> TensorDictBase:
        td = policy(td)
        return td.set("action", next_best_move(td))

    return act


def act_where(policy, td: TensorDictBase, active: torch.Tensor) -> TensorDictBase:
    """``policy(td)`` computed for the ``active`` rows only; the others get action 0,
    which the caller ignores."""
    if active.all():
        return policy(td)
    acted = policy(td[active])
    action = torch.zeros(td.shape[0], *acted["action"].shape[1:], dtype=acted["action"].dtype, device=td.device)
    action[active] = acted["action"]
    return td.set("action", action)


def play_blocks(env: EnvBase, policy, replications: int, *, skip_finished: bool = False,
                stop_loops: bool = False) -> TensorDict:
    """``replications`` replications, ``env.batch_size`` at a time (random starts)."""
    batch = env.batch_size[0]
    if replications % batch:
        raise ValueError(f"replications={replications} is not a multiple of the env batch size {batch}")
    return torch.cat([play_replications(env, policy, skip_finished=skip_finished, stop_loops=stop_loops)
                      for _ in range(replications // batch)])


@torch.no_grad()
def play_steps(env, policy, scenarios: TensorDictBase | None = None, keys=None) -> tuple[TensorDict, torch.Tensor]:
    """One replication per sub-env, like ``wh_rl.warehouse.rollouts.play_replications``, keeping every step.

    Returns ``steps`` ``[B, T]`` (the entries ``keys`` of each transition, e.g. a trace's
    ``wh_rl.traces.writer.BATCH_KEYS``; None: all of them; a sub-env's
    entries after its end are to be ignored) and ``lengths`` ``[B]``: replication ``b``
    is ``steps[b, :lengths[b]]``.
    """
    td = env.reset(scenarios.clone() if scenarios is not None else None)
    batch = env.batch_size[0]
    lengths = torch.zeros(batch, dtype=torch.long, device=env.device)
    finished = torch.zeros(batch, dtype=torch.bool, device=env.device)
    recorded = []
    while not finished.all():
        td = env.step(policy(td))
        recorded.append((td if keys is None else td.select(*keys, strict=False)).clone())
        done = td["next", "done"].squeeze(-1) & ~finished
        lengths[done] = len(recorded)
        finished |= done
        td = step_mdp(td)
    return torch.stack(recorded, dim=1).cpu(), lengths.cpu()
