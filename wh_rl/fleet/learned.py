"""The learned dispatcher (``shift.rule=learned``): a learned value of each (free vehicle,
open task) pair, fed into the assignment.

The pattern of learned dispatch at scale (Xu et al., KDD 2018: learned values, then a
matching each decision): a small network scores every pair from what the rules cannot
all see at once (the travel there and on to the drop-off, how long the task has waited,
the slack to its due time and its class, how many other free vehicles are closer, the
queue per vehicle, the share of the fleet busy, and the congestion ahead: how much of the
path to the pickup other vehicles have reserved in the next minute), and
``scipy.optimize.linear_sum_assignment`` gives each free vehicle the task that maximises
the summed value (the advantage of a dueling Q-network, ``PairValue``). The score is a prior (the ``hungarian_urgency`` cost, travel less
``prior_weight_s`` times urgency, negated) plus the network's correction, whose last
layer starts at zero, so an untrained network decides as that rule does and the DQN
(``wh_rl.train_dispatch``, in the SimPy shift itself: ``wh_rl.fleet.dispatch_env``) learns
what to change.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from wh_rl.common.paths import config_dir
from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.rules import Choice, class_weight, urgency
from wh_rl.fleet.site import Site
from wh_rl.fleet.tasks import Task

FEATURES = ("travel", "loaded", "waited", "slack", "class_weight", "urgency", "closer_free", "open_per_vehicle",
            "busy_share", "reserved_ahead")
"""One pair's inputs, in order (seconds over ``TIME_SCALE_S``; shares and counts per vehicle)."""
TIME_SCALE_S = 300.0
MODEL_KIND = "wh_rl.dispatch"
DEFAULT_MODEL = Path("models") / "dispatch.pt"
"""``shift.model`` when ``shift.rule=learned`` leaves it null (from the working directory, else the checkout's)."""


def pair_features(site: Site, shift: ShiftConfig, cells: Sequence[int], tasks: Sequence[Task], now: float,
                  busy: Sequence, vehicles: int, traffic=None) -> np.ndarray:
    """``[len(cells), len(tasks), len(FEATURES)]`` float32 (see the module); ``traffic``: the
    shift's ``wh_rl.fleet.traffic.Traffic`` (None without congestion: nothing reserved)."""
    seconds = shift.cell_seconds
    pickups = np.fromiter((t.pickup for t in tasks), dtype=np.int64, count=len(tasks))
    travel = np.stack([site.distance[cell][pickups] for cell in cells]).astype(np.float64) * seconds
    loaded = np.array([site.distance[t.pickup, t.dropoff] for t in tasks], dtype=np.float64) * seconds
    arrival = np.array([t.arrival_s for t in tasks])
    due = np.array([t.due_s if t.due_s is not None else t.arrival_s + 3600.0 for t in tasks])
    service = shift.pickup_seconds + shift.dropoff_seconds
    weight = np.array([1.0 if t.due_s is None else class_weight(shift, t.priority) for t in tasks])
    urgent = np.array([urgency(shift, t, now) for t in tasks])
    closer = (travel[None, :, :] < travel[:, None, :]).sum(axis=0) / vehicles  # other free vehicles nearer the task
    rows, count = len(cells), len(tasks)
    ahead = np.zeros(count) if traffic is None else traffic.reserved_near(pickups, int(now / seconds))
    out = np.empty((rows, count, len(FEATURES)), dtype=np.float32)
    out[..., 0] = travel / TIME_SCALE_S
    out[..., 1] = loaded[None] / TIME_SCALE_S
    out[..., 2] = (now - arrival)[None] / TIME_SCALE_S
    out[..., 3] = (due[None] - now - travel - loaded[None] - service) / TIME_SCALE_S
    out[..., 4] = weight[None]
    out[..., 5] = urgent[None]
    out[..., 6] = closer
    out[..., 7] = count / vehicles
    out[..., 8] = len(busy) / vehicles
    out[..., 9] = ahead[None]
    return out


class PairValue(nn.Module):
    """Q of each offered pair as a dueling sum: ``V(state) + A(pair)``. The advantage ``A`` is
    the prior ``-(travel - prior_weight_s * urgency) / 100`` (in seconds) plus an MLP over the
    pair's features, its last layer zero at the start; ``V`` reads the mean of the offered
    pairs' features. Only ``A`` ranks the choices, so the values' scale (a shift's cost to
    go) is ``V``'s to learn and the ranking starts as the prior's. Input ``[..., K, F]``,
    output ``[..., K]``; the assignment uses ``advantage``."""

    def __init__(self, hidden: int = 64, prior_weight_s: float = 1000.0):
        super().__init__()
        self.hidden, self.prior_weight_s = hidden, prior_weight_s
        self.correction = nn.Sequential(nn.Linear(len(FEATURES), hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                                        nn.ReLU(), nn.Linear(hidden, 1))
        nn.init.zeros_(self.correction[-1].weight)
        nn.init.zeros_(self.correction[-1].bias)
        self.state = nn.Sequential(nn.Linear(len(FEATURES), hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, pairs: torch.Tensor) -> torch.Tensor:
        return self.state(pairs.mean(dim=-2)) + self.advantage(pairs)

    def advantage(self, pairs: torch.Tensor) -> torch.Tensor:
        return self._prior(pairs) + self.correction(pairs).squeeze(-1)

    def _prior(self, pairs):
        return -(pairs[..., 0] * TIME_SCALE_S - self.prior_weight_s * pairs[..., 5]) / 100.0

    def numpy(self):
        """``advantage`` on numpy arrays, for deciding (``numpy_forward``)."""
        correction = numpy_forward(self.correction)
        return lambda pairs: self._prior(pairs) + correction(pairs)


def numpy_forward(net: nn.Module):
    """``net``'s stack of ``Linear`` layers with ReLU between them, as a function of numpy arrays ``[..., in]`` to
    ``[...]``: a few small matrix products, with none of torch's per-call and thread-pool cost (tens of ms a call
    on a loaded 2-core host), for deciding."""
    layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
              for m in net.modules() if isinstance(m, nn.Linear)]

    def forward(inputs: np.ndarray) -> np.ndarray:
        hidden = inputs
        for i, (weight, bias) in enumerate(layers):
            hidden = hidden @ weight + bias
            if i < len(layers) - 1:
                np.maximum(hidden, 0.0, out=hidden)
        return hidden[..., 0]
    return forward


def read_model_file(path: Path, label: str, kind: str, missing_hint: str, wrong_kind: str) -> dict:
    """A fleet model file's payload; ``ShiftError`` starting with ``label`` for a missing or unreadable file,
    ``wrong_kind`` (the whole message) for a file of another kind."""
    if not path.is_file():
        raise ShiftError(f"{label}: model not found ({missing_hint})")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several types for a corrupt file
        raise ShiftError(f"{label}: not a readable model ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("kind") != kind:
        raise ShiftError(wrong_kind)
    return payload


def save_model(path: str | Path, net: PairValue, trained_steps: int, config: dict) -> None:
    """A dispatcher model file (written whole or not at all)."""
    from wh_rl.common.atomic import atomic_output

    payload = {"kind": MODEL_KIND, "features": FEATURES, "hidden": net.hidden, "prior_weight_s": net.prior_weight_s,
               "state_dict": net.state_dict(), "trained_steps": trained_steps, "config": config}
    with atomic_output(Path(path), "wb") as stream:
        torch.save(payload, stream)


def model_path(shift: ShiftConfig) -> Path:
    """``shift.model``, or ``DEFAULT_MODEL`` from the working directory, else from the checkout."""
    if shift.model:
        return Path(shift.model).expanduser()
    here = DEFAULT_MODEL
    return here if here.is_file() else config_dir().parent / DEFAULT_MODEL


def load_model(shift: ShiftConfig) -> PairValue:
    """The network of a dispatcher model file; ``ShiftError`` (naming ``shift.model``) for a
    missing file, another kind of file, other features or a model no step has trained."""
    path = model_path(shift)
    where = f"shift.model={shift.model or path}"
    payload = read_model_file(path, f"{where}: {path}", MODEL_KIND, "train one: python -m wh_rl.train_dispatch",
                              f"{where}: {path} is not a dispatcher model (shift.rule=learned needs one written by "
                              "python -m wh_rl.train_dispatch; a task selector model goes with shift.rule=dqn)")
    if tuple(payload["features"]) != FEATURES:
        raise ShiftError(f"{where}: {path} reads the features {payload['features']}, this version {FEATURES}")
    if payload["trained_steps"] <= 0:
        raise ShiftError(f"{where}: {path} is untrained (0 steps); train it: python -m wh_rl.train_dispatch")
    net = PairValue(payload["hidden"], payload["prior_weight_s"])
    net.load_state_dict(payload["state_dict"])
    return net.eval()


class LearnedRule:
    """``shift.rule=learned``: the assignment of free vehicles to open tasks that maximises the
    summed pair values (every pair scored, one task a vehicle)."""

    batchable, joint = True, True

    def __init__(self, site: Site, shift: ShiftConfig, net: PairValue):
        self.site, self.shift = site, shift
        self.value = net.numpy()
        self.vehicles = len(site.start_cells)
        self.traffic = None  # the shift's reservations, bound by wh_rl.fleet.shift.start_shift

    def values(self, cells: Sequence[int], tasks: Sequence[Task], now: float, busy=()) -> np.ndarray:
        return self.value(pair_features(self.site, self.shift, cells, tasks, now, busy, self.vehicles, self.traffic))

    def choose(self, cells: Sequence[int], tasks: Sequence[Task], now: float = 0.0, busy=()) -> list[Choice | None]:
        rows, columns = linear_sum_assignment(-self.values(cells, tasks, now, busy))
        choices: list[Choice | None] = [None] * len(cells)
        for row, column in zip(rows, columns):
            choices[row] = Choice(tasks[column], frozenset())
        return choices
