"""A supervised warm start before the DQN (``train.warm_start_updates``): regression on exact Q*.

For ``train.warm_start_updates`` Adam steps the online network is fitted to the exact action values
of the states it visits (``WarehouseEnv.optimal_action_values`` at the run's ``loss.gamma``; the
fixed point of advantage learning where ``loss.advantage_learning`` is set), on the moves the
policy may take (all four, or the free ones with ``policy.mask_obstacles``). The states come from
walks in a training env of their own that take the optimal move half the time and otherwise a
random free move onto an unvisited cell where there is one. Then the target network is copied from
the online one and the DQN starts from there: a row of the layout-general ablation
(``docs/recipe.md``), measuring what exact targets buy before bootstrapped ones.
"""

from __future__ import annotations

import torch

from wh_rl.config import Config
from wh_rl.warehouse.oracle import advantage_learning_values

WALK_SEED_OFFSET = 2_000_003
"""The warm start's walks are seeded ``seed + WALK_SEED_OFFSET``: apart from training and evaluation."""


def warm_start(cfg: Config, env, actor, optimizer: torch.optim.Optimizer, target_updater) -> float:
    """Fit ``actor`` (through ``optimizer``) for ``cfg.train.warm_start_updates`` steps of
    ``cfg.env.num_envs`` states each on walks in ``env`` (a ``make_env`` env of its own), then copy
    it to the target network; returns the last squared error."""
    generator = torch.Generator().manual_seed(cfg.seed + WALK_SEED_OFFSET)
    base = env.base_env
    td = env.reset()
    error = float("nan")
    for _ in range(cfg.train.warm_start_updates):
        targets = advantage_learning_values(base.optimal_action_values(cfg.loss.gamma), cfg.loss.advantage_learning)
        moves = td["action_mask"] if cfg.policy.mask_obstacles else torch.ones_like(td["action_mask"])
        values = actor(td.clone())["action_value"]
        loss = (values - targets).square()[moves].mean()
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(actor.parameters(), cfg.optim.max_grad_norm)
        optimizer.step()
        error = loss.item()
        with torch.no_grad():
            best = targets.masked_fill(~td["action_mask"], -torch.inf).argmax(1)
            random = torch.multinomial(td["exploration_mask"].float(), 1, generator=generator).squeeze(1)
            optimal = torch.rand(best.shape, generator=generator) < 0.5
            td["action"] = torch.where(optimal, best, random)
            td = env.step_and_maybe_reset(td)[1]
    target_updater.init_()
    return error
