"""The double-DQN update: TorchRL's ``DQNLoss`` with ``HardUpdate``, its optimiser and schedule, and the recipe's levers on the target (n-step, advantage learning, weight averaging)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.envs import MultiStepTransform
from torchrl.objectives import DQNLoss, HardUpdate

from wh_rl.config import Config


class TrainingDiverged(RuntimeError):
    """The loss became NaN or infinite."""



def scheduled_lr(cfg: Config, share: float) -> float:
    """``optim.lr`` until ``optim.lr_decay_from`` of the budget, then linear to ``optim.lr_end``
    at the budget's end (``lr_end`` null: constant). A wall-time budget has no known step
    count, so torch's step-based schedulers cannot express this."""
    optim = cfg.optim
    if optim.lr_end is None:
        return optim.lr
    fraction = min(max((share - optim.lr_decay_from) / (1 - optim.lr_decay_from), 0.0), 1.0)
    return optim.lr + fraction * (optim.lr_end - optim.lr)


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
