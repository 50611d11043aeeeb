"""A learned value of each vehicle's post-decision state (Xu et al., KDD 2018; NeurADP, Shah et al., AAAI
2020), for ``shift.rule=policy``'s assignment (``shift.policy.value_weight_s``).

The post-decision state of a vehicle that has just taken a task (``FEATURES``): where it will be free (the
drop-off's row and column as shares of the map, and the mean empty leg from it to a task candidate), how long
until then, the open tasks of each class per vehicle, and the time into the shift. Its value ``V`` is the cost
the vehicle's **own** next tasks will carry from there on (each task's ``task_cost``, paid when the vehicle
takes it), discounted by ``gamma_per_s ** Δt`` over the seconds ``Δt`` between the vehicle's decisions: a
semi-MDP's discount, since the time between decisions varies with the load. It is fit by TD(λ) policy
evaluation on the executed shifts of the policy it will serve (``fit``: TorchRL's
``td_lambda_return_estimate`` with a per-step γ), not by Q-learning: it values where a vehicle ends up under a
fixed policy, and the assignment adds ``value_weight_s · V(after)`` to each pair's cost (not discounted to when
the vehicle is free: ``wh_rl.fleet.policy`` says why).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torchrl.modules import MLP
from torchrl.objectives.value.functional import td_lambda_return_estimate

from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.learned import numpy_forward, read_model_file
from wh_rl.fleet.rules import class_weight
from wh_rl.fleet.shift import ShiftRecord
from wh_rl.fleet.site import Site

TIME_SCALE_S = 300.0
"""Seconds a unit of the time features."""
WAIT_SCALE_S, LATENESS_WEIGHT, COST_SCALE = 300.0, 10.0, 1000.0
"""A task's cost: ``(wait² / WAIT_SCALE_S + LATENESS_WEIGHT × class weight × lateness) / COST_SCALE``: squared
waits weigh the tail the study scores."""
MODEL_KIND = "wh_rl.dispatch_value"
HIDDEN = (64, 64)


def feature_names(classes: int) -> tuple[str, ...]:
    """The post-decision state's inputs, in order, for a shift of ``classes`` priority classes."""
    return ("row", "col", "next_leg", "free_in", *(f"open_class{c}" for c in range(classes)), "shift_time")


def task_cost(wait_s, weighted_lateness_s):
    """The cost a task carries (see ``WAIT_SCALE_S``), on floats or arrays."""
    return (np.square(wait_s) / WAIT_SCALE_S + LATENESS_WEIGHT * np.asarray(weighted_lateness_s)) / COST_SCALE


class Features:
    """The post-decision features of a site and shift: ``of(dropoffs, free_in_s, open_by_class, now)``."""

    def __init__(self, site: Site, shift: ShiftConfig):
        layout = site.layout
        cells = np.arange(layout.height * layout.width)
        self.site, self.cell_seconds = site, shift.cell_seconds
        self.candidates = layout.task_candidate.flatten().nonzero().flatten().numpy()
        self.row, self.col = (cells // layout.width) / layout.height, (cells % layout.width) / layout.width
        self._legs: dict[int, float] = {}  # drop-off cell -> its mean empty leg to a task candidate, scaled
        self.vehicles, self.shift_s = shift.vehicles, shift.hours * 3600.0
        self.classes = len(shift.priority_shares)

    def next_leg(self, dropoffs: np.ndarray) -> np.ndarray:
        """The mean empty leg from each drop-off to a task candidate, over ``TIME_SCALE_S`` (each cell's once)."""
        cells, inverse = np.unique(dropoffs, return_inverse=True)
        for cell in cells.tolist():
            if cell not in self._legs:
                self._legs[cell] = float(self.site.distance[cell][self.candidates].mean()) * self.cell_seconds \
                    / TIME_SCALE_S
        return np.array([self._legs[cell] for cell in cells.tolist()])[inverse].reshape(dropoffs.shape)

    def of(self, dropoffs, free_in_s, open_by_class, now) -> np.ndarray:
        """``[..., F]`` from the drop-off cells and seconds until free (``[...]``), the open tasks by class
        (``[..., classes]``) and the time (``[...]`` or a float)."""
        dropoffs = np.asarray(dropoffs)
        shape = dropoffs.shape
        return np.concatenate([
            np.stack([self.row[dropoffs], self.col[dropoffs], self.next_leg(dropoffs),
                      np.asarray(free_in_s, dtype=np.float64) / TIME_SCALE_S], axis=-1),
            np.asarray(open_by_class, dtype=np.float64) / self.vehicles,
            np.broadcast_to(np.asarray(now, dtype=np.float64) / self.shift_s, shape)[..., None]], axis=-1)


@dataclass(frozen=True)
class Transitions:
    """Every vehicle's post-decision states of one or more shifts, one after another in time order, each
    vehicle's run ended by ``done``: ``features [N, F]``, the ``cost`` of the vehicle's next task, the seconds
    ``dt`` to its next decision (0 where ``done``) and ``done``. ``next`` of state ``k`` is ``k + 1``."""

    features: np.ndarray
    cost: np.ndarray
    dt: np.ndarray
    done: np.ndarray

    @staticmethod
    def concatenate(parts: Sequence[Transitions]) -> Transitions:
        return Transitions(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("features", "cost", "dt",
                                                                                       "done")))


def transitions(record: ShiftRecord, site: Site, shift: ShiftConfig) -> Transitions:
    """The post-decision states of an executed shift (``record``), each vehicle credited with its own tasks:
    state ``k`` of a vehicle is the moment it took its ``k``-th task; the cost between states ``k`` and ``k + 1``
    is that of its ``k + 1``-th task (its wait and weighted lateness as executed); its last state is ``done``."""
    features = Features(site, shift)
    deliveries = record.deliveries
    arrival = np.array([d.task.arrival_s for d in deliveries])
    assigned = np.array([d.assigned_s for d in deliveries])
    classes = np.array([d.task.priority for d in deliveries])
    wait = np.array([d.pickup_s - d.task.arrival_s for d in deliveries])
    late = np.array([0.0 if d.task.due_s is None else class_weight(shift, d.task.priority)
                     * max(0.0, d.done_s - d.task.due_s) for d in deliveries])
    parts = []
    for vehicle in range(record.vehicles):
        mine = sorted((k for k, d in enumerate(deliveries) if d.vehicle == vehicle), key=lambda k: assigned[k])
        if not mine:
            continue
        at = assigned[mine]
        waiting = (arrival[None] <= at[:, None]) & (assigned[None] > at[:, None])  # open then, not yet taken
        open_by_class = np.stack([(waiting & (classes[None] == c)).sum(axis=1) for c in range(features.classes)], 1)
        done_s = np.array([deliveries[k].done_s for k in mine])
        dropoffs = np.array([deliveries[k].task.dropoff for k in mine])
        following = np.array(mine[1:], dtype=np.int64)
        parts.append(Transitions(
            features.of(dropoffs, done_s - at, open_by_class, at),
            np.append(task_cost(wait[following], late[following]), 0.0),
            np.append(np.diff(at), 0.0),
            np.arange(len(mine)) == len(mine) - 1))
    return Transitions.concatenate(parts)


def value_network(features: int) -> MLP:
    """V: the post-decision features to the discounted cost to go (TorchRL's MLP, ``HIDDEN`` ReLU layers)."""
    return MLP(in_features=features, out_features=1, num_cells=list(HIDDEN), activation_class=torch.nn.ReLU)


def lambda_returns(values: torch.Tensor, data: Transitions, gamma_per_s: float, lmbda: float) -> torch.Tensor:
    """The TD(λ) targets of every state: ``G_k = c_k + γ^Δt_k ((1 - λ) V(s_k+1) + λ G_k+1)``, 0 past ``done``,
    from ``values [N]`` (V of each state)."""
    done = torch.as_tensor(data.done)[None, :, None]
    next_value = torch.cat([values[1:], values.new_zeros(1)])[None, :, None]
    gamma = torch.as_tensor(gamma_per_s ** data.dt, dtype=values.dtype)[None, :, None]
    reward = torch.as_tensor(data.cost, dtype=values.dtype)[None, :, None]
    return td_lambda_return_estimate(gamma, lmbda, next_value, reward, done, done, rolling_gamma=True)[0, :, 0]


def fit(data: Transitions, gamma_per_s: float, lmbda: float, rounds: int, epochs: int = 4, batch: int = 256,
        lr: float = 1e-3, seed: int = 0, net: MLP | None = None) -> tuple[MLP, list[float]]:
    """TD(λ) policy evaluation: ``rounds`` times, the targets from the current V (``lambda_returns``), then
    ``epochs`` passes of Adam on the squared error in shuffled batches. Returns V and each round's mean loss."""
    torch.manual_seed(seed)
    net = net or value_network(data.features.shape[1])
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    inputs = torch.as_tensor(data.features, dtype=torch.float32)
    losses = []
    for _ in range(rounds):
        with torch.no_grad():
            targets = lambda_returns(net(inputs).squeeze(-1), data, gamma_per_s, lmbda)
        total = 0.0
        for _ in range(epochs):
            for index in torch.randperm(len(inputs)).split(batch):
                loss = torch.nn.functional.mse_loss(net(inputs[index]).squeeze(-1), targets[index])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += float(loss.detach()) * len(index)
        losses.append(total / (epochs * len(inputs)))
    return net, losses


def value_payload(net: MLP, names: Sequence[str], gamma_per_s: float, info: dict) -> dict:
    """A value model as a file holds it (and a dispatcher model file's scenario embeds it)."""
    return {"kind": MODEL_KIND, "features": list(names), "hidden": list(HIDDEN), "gamma_per_s": gamma_per_s,
            "state_dict": net.state_dict(), "info": info}


def save_value(path: str | Path, net: MLP, names: Sequence[str], gamma_per_s: float, info: dict) -> None:
    """A value model file (written whole or not at all)."""
    from wh_rl.common.atomic import atomic_output

    with atomic_output(Path(path), "wb") as stream:
        torch.save(value_payload(net, names, gamma_per_s, info), stream)


def network_of(payload: dict) -> MLP:
    """The network a value payload holds."""
    net = value_network(len(payload["features"]))
    net.load_state_dict(payload["state_dict"])
    return net


class Value:
    """A value model for deciding: ``V`` on numpy arrays (``[..., F]`` to ``[...]``, ``numpy_forward``), and the
    ``gamma_per_s`` it was fit with."""

    def __init__(self, net: MLP, gamma_per_s: float):
        self.gamma_per_s = gamma_per_s
        self.forward = numpy_forward(net)

    def __call__(self, features: np.ndarray) -> np.ndarray:
        return self.forward(features)


def load_value(path: str, shift: ShiftConfig) -> Value:
    """The value model of ``shift.policy.value_model``; ``ShiftError`` naming the key for a missing or foreign
    file, or one of other features than this shift's."""
    where = f"shift.policy.value_model={path}"
    payload = read_model_file(Path(path), where, MODEL_KIND, "fit one: python tools/fit_dispatch_value.py",
                              f"{where}: not a dispatch value model (write one with python tools/fit_dispatch_value.py)")
    return value_of(payload, shift, where)


def value_of(payload: dict, shift: ShiftConfig, where: str) -> Value:
    """The value a payload holds, for deciding in ``shift``; ``ShiftError`` starting with ``where`` if it reads
    other features than this shift's."""
    names = feature_names(len(shift.priority_shares))
    if tuple(payload["features"]) != names:
        raise ShiftError(f"{where}: reads the features {payload['features']}, this shift's are {list(names)}")
    return Value(network_of(payload), payload["gamma_per_s"])
