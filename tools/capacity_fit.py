"""The network's ceiling: fit the Q-network by regression on the exact Q*, no RL.

States come from ``make_env`` (the real stacked observations) along walks that take
the optimal move with probability ``--optimal`` and otherwise a random move onto a free,
preferably unvisited cell; each state's target is ``WarehouseEnv.optimal_action_values``
(all four actions, from the oracle's distances). Every ``--eval-every`` updates the
greedy policy plays Table-1 replications, as ``wh_rl.evaluate`` does. With exact
targets this bounds what the DQN can reach after as many updates, and it ranks
learning rate, batch, input scale, gamma and precision in minutes rather than hours.
``--advantage-learning`` fits the fixed point of the recipe's advantage-learning target
instead of Q* itself, and ``--loss-moves free`` leaves blocked moves out of the loss, as a
DQN with masked moves never trains them; ``--loss-moves taken`` trains only the move the walk
took from each state, one target per state as a DQN's transition carries. ``--dqn-walks`` walks
by the recipe's epsilon-greedy exploration of the network being fitted (``cfg.exploration``,
stepped per action step as the training loop does) instead of the optimal move, so that the
states and moves trained are those a DQN's replay would hold, with exact targets. ``--save``
writes the fitted network as a model file at every evaluation (its config's ``loss.gamma`` and
``loss.advantage_learning`` the fit's), for ``tools/diagnose.py value-errors`` and ``wh_rl.evaluate``.

    python tools/capacity_fit.py --minutes 20                         # paper layout, 4 tasks
    python tools/capacity_fit.py --minutes 20 --lr 1e-3 model.precision=bf16
    python tools/capacity_fit.py --minutes 100 --gamma 0.95 --advantage-learning 0.9 --loss-moves free
    python tools/capacity_fit.py --minutes 100 --gamma 0.95 --advantage-learning 0.9 --loss-moves taken --dqn-walks
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import torch
from hydra.errors import HydraException
from omegaconf import OmegaConf

from wh_rl.common.cli import at_least_one
from wh_rl.common.errors import UserError
from wh_rl.config import compose_config
from wh_rl.learner.models import make_actor, make_exploration_policy, resolve_precision
from wh_rl.learner.policy import save_model
from wh_rl.warehouse.factory import make_env
from wh_rl.warehouse.metrics import block_report
from wh_rl.warehouse.oracle import advantage_learning_values
from wh_rl.warehouse.rollouts import play_blocks


def behaviour_actions(td, q_star: torch.Tensor, optimal: float, generator: torch.Generator) -> torch.Tensor:
    """The optimal move with probability ``optimal``, else a uniform draw from ``exploration_mask``."""
    best = q_star.argmax(1)
    weights = td["exploration_mask"].float()
    random = torch.multinomial(weights, 1, generator=generator).squeeze(1)
    take_best = torch.rand(best.shape, generator=generator) < optimal
    return torch.where(take_best, best, random)


def moves_in_loss(td, loss_moves: str) -> torch.Tensor:
    """The ``[B, 4]`` mask of the moves whose targets a state contributes to the loss: ``all`` four,
    the ``free`` ones (``action_mask``: onto pathway cells), or the one ``taken`` (``td["action"]``)."""
    if loss_moves == "all":
        return torch.ones_like(td["action_mask"])
    if loss_moves == "free":
        return td["action_mask"]
    return torch.nn.functional.one_hot(td["action"], 4).bool()


def fit_loss(q: torch.Tensor, targets: torch.Tensor, moves: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the moves a ``[B, 4]`` mask keeps."""
    return (q - targets).square()[moves].mean()


def alpha_in_unit_interval(text: str) -> float:
    """argparse type: an advantage-learning coefficient in [0, 1)."""
    alpha = float(text)
    if not 0 <= alpha < 1:
        raise argparse.ArgumentTypeError(f"{text}: must be in [0, 1)")
    return alpha


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=10.0, help="wall-time budget of the fit")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--batch", type=at_least_one, default=64)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--advantage-learning", type=alpha_in_unit_interval, default=0.0, metavar="ALPHA",
                        help="fit the advantage-learning fixed point: gaps to the best move times 1/(1-ALPHA)")
    parser.add_argument("--loss-moves", choices=("all", "free", "taken"), default="all",
                        help="the moves the loss covers: all four, those onto pathway cells (action_mask), "
                             "or the one the walk took")
    walks = parser.add_mutually_exclusive_group()
    walks.add_argument("--optimal", type=float, default=0.5, help="share of optimal moves in the walks")
    walks.add_argument("--dqn-walks", action="store_true",
                       help="walk by the recipe's epsilon-greedy exploration of the network being fitted")
    parser.add_argument("--buffer", type=at_least_one, default=50_000, help="states kept for sampling")
    parser.add_argument("--envs", type=at_least_one, default=16, help="walks stepped (new states) per update")
    parser.add_argument("--eval-every", type=at_least_one, default=2_000, help="updates between greedy evaluations")
    parser.add_argument("--eval-replications", type=at_least_one, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path, default=None, metavar="PATH",
                        help="write the fitted network as a model file at every evaluation")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. task_count=2 model.precision=bf16")
    args = parser.parse_args()
    if args.minutes <= 0:
        parser.error(f"--minutes {args.minutes:g}: must be positive")
    if args.eval_replications % 100:
        parser.error(f"--eval-replications {args.eval_replications}: must be a multiple of 100 (blocks of 100)")
    try:  # the maps are read and checked against task_count when the envs are made
        cfg = compose_config([f"seed={args.seed}", *args.overrides])
        env = make_env(cfg, num_envs=args.envs)
        eval_env = make_env(cfg, num_envs=100, seed=args.seed + 1_000_003)
    except (UserError, HydraException) as err:
        raise SystemExit(f"capacity_fit: {str(err).splitlines()[0]}") from None
    torch.set_flush_denormal(cfg.train.flush_denormal)  # the training loop's two speed settings
    torch.manual_seed(args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    actor = make_actor(cfg, env)
    explore, egreedy = make_exploration_policy(cfg, env, actor)
    network = actor.module[0].module  # the Q-network inside QValueActor
    optimizer = torch.optim.Adam(network.parameters(), lr=args.lr, fused=cfg.optim.fused)
    fitted = replace(cfg, loss=replace(cfg.loss, gamma=args.gamma, advantage_learning=args.advantage_learning))
    fitted_config = OmegaConf.to_container(OmegaConf.structured(fitted))  # what --save writes: the fit's targets
    obs_shape = env.observation_spec["observation"].shape[1:]
    states = torch.zeros(args.buffer, *obs_shape, dtype=torch.int8)
    targets = torch.zeros(args.buffer, 4)
    loss_moves = torch.zeros(args.buffer, 4, dtype=torch.bool)
    stored = 0
    td = env.reset()
    print(f"capacity fit: {cfg.layout.name}, {cfg.task_count} tasks, lr {args.lr}, batch {args.batch}, gamma "
          f"{args.gamma}, advantage learning {args.advantage_learning}, loss over {args.loss_moves} moves, walks: "
          f"{'epsilon-greedy on the fit' if args.dqn_walks else f'{args.optimal:g} optimal'}, "
          f"{resolve_precision(cfg.model.precision, torch.device('cpu'))}, obs_scale {cfg.model.obs_scale}, policy.mask_obstacles="
          f"{cfg.policy.mask_obstacles}, optim.fused={cfg.optim.fused}, train.flush_denormal={cfg.train.flush_denormal}, "
          f"{torch.get_num_threads()} thread(s)")
    print("| updates | minutes | mse | greedy within 0 ft | within 15 ft | no selection |")
    print("|---:|---:|---:|---:|---:|---:|")
    started, updates, running_mse = time.monotonic(), 0, float("nan")
    while True:
        q_star = env.base_env.optimal_action_values(args.gamma)
        slots = torch.arange(stored, stored + args.envs) % args.buffer
        if args.dqn_walks:
            with torch.no_grad():
                explore(td)
            egreedy.step(args.envs)
        else:
            td["action"] = behaviour_actions(td, q_star, args.optimal, generator)
        states[slots], loss_moves[slots] = td["observation"], moves_in_loss(td, args.loss_moves)
        targets[slots] = advantage_learning_values(q_star, args.advantage_learning)
        stored += args.envs
        _, td = env.step_and_maybe_reset(td)
        if stored < 10 * args.batch:
            continue
        pick = torch.randint(min(stored, args.buffer), (args.batch,), generator=generator)
        loss = fit_loss(network(states[pick]), targets[pick], loss_moves[pick])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        updates += 1
        running_mse = loss.item() if updates == 1 else 0.98 * running_mse + 0.02 * loss.item()
        minutes = (time.monotonic() - started) / 60
        last = minutes >= args.minutes
        if updates % args.eval_every == 0 or last:
            played = play_blocks(eval_env, actor, args.eval_replications, skip_finished=True, stop_loops=True)
            report = block_report(played["selected_task"], played["task_distances"], played["steps"],
                                  eval_env.base_env.cell_ft)
            print(f"| {updates:,} | {minutes:.1f} | {running_mse:.4f} | {report['0']['mean']:.1f}% | "
                  f"{report['15']['mean']:.1f}% | {report['no_selection']:.1f}% |", flush=True)
            if args.save is not None:
                save_model(args.save, fitted_config, actor, progress={"updates": updates})
        if last:
            break


if __name__ == "__main__":
    main()
