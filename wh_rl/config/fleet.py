"""Structured-config schemas of ``python -m wh_rl.simulate`` (the ``shift`` group).

Like ``wh_rl.config`` does for training and evaluation: the dataclasses type every
key, so Hydra rejects an unknown key or a wrong type while composing, and each
``__post_init__`` range check raises a ``ConfigError`` naming the key. Inputs that
need the map (cells, the CSV, the model) are checked later and raise ``ShiftError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from hydra.core.config_store import ConfigStore

from wh_rl.common.errors import UserError
from wh_rl.config.checks import one_of, require, require_choice, require_device
from wh_rl.config.traces import LiveConfig
from wh_rl.config.warehouse import LayoutConfig

SIMULATE_SCHEMA_NAME = "wh_rl_simulate_schema"

RULES = ("dqn", "nearest", "rectilinear", "fcfs", "random", "priority_nearest", "hungarian", "hungarian_urgency",
         "rolling_horizon", "policy", "learned", "hindsight")
"""The dispatching rules (``wh_rl.fleet.rules``); ``hindsight`` is the full-information reference
(``wh_rl.fleet.hindsight``), not an online rule."""
HINDSIGHT_STARTS = ("nearest", "rectilinear", "fcfs", "priority_nearest", "hungarian", "hungarian_urgency",
                    "rolling_horizon")
"""The online rules a hindsight plan may start from (those that need no model)."""
MAX_HINDSIGHT_SECONDS = 3600.0
MAX_DUE_MARGIN_S = 3600.0
MAX_HINDSIGHT_EVALUATIONS = 1000
MAX_WEIGHT_S = 86_400.0
"""The largest ``urgency_weight_s`` and ``horizon_s``: a day."""
MAX_POLICY_WEIGHT = 100.0
"""The largest size of a unitless weight of ``shift.policy``."""


class ShiftError(UserError, ValueError):
    """A shift input that cannot be used (a cell, the task CSV, the model); the message
    names the file, row or key at fault."""


@dataclass
class HindsightStartConfig:
    """An online rule whose run on the replication's stream is a candidate plan of ``shift.rule=hindsight``
    (and may warm-start its solver): ``rule`` with its own ``urgency_weight_s`` and ``horizon_s`` (null: the
    shift's)."""

    rule: str = "rolling_horizon"
    urgency_weight_s: Optional[float] = None
    horizon_s: Optional[float] = None

    def check(self, key: str) -> None:
        require(self.rule in HINDSIGHT_STARTS, f"{key}.rule", self.rule,
                f"must be an online rule that needs no model: {one_of(HINDSIGHT_STARTS)}")
        for name in ("urgency_weight_s", "horizon_s"):
            value = getattr(self, name)
            require(value is None or (math.isfinite(value) and 0 <= value <= MAX_WEIGHT_S), f"{key}.{name}", value,
                    f"must be null (the shift's) or a number of seconds in [0, {MAX_WEIGHT_S:g}]")


@dataclass
class PolicyConfig:
    """``shift.rule=policy``'s cost terms beyond ``rolling_horizon``'s (``wh_rl.fleet.policy``), seconds a
    unit of each: ``loaded_weight`` a second of the loaded leg, ``slack_weight_s`` the ATCS pressure of the
    slack left after the trip (class weight x exp(-max(slack, 0) / ``slack_scale_s``)), ``next_weight`` a
    second of the expected empty leg from the drop-off to the next pickup, ``traffic_weight_s`` a reserved
    vehicle tick near the pickup a tick of the next minute, ``idle_cost_s`` the cost of keeping a vehicle
    free (null: never). ``value_weight_s`` seconds a unit of the learned value of each vehicle's post-decision
    state (``value_model``, written by ``tools/fit_dispatch_value.py``; ``wh_rl.fleet.value``; not discounted
    to when the vehicle is free, ``wh_rl.fleet.policy`` says why; ``shift.rule=learned`` takes its value from its
    model file instead). All zero (and null) decide as ``rolling_horizon``."""

    loaded_weight: float = 0.0
    slack_weight_s: float = 0.0
    slack_scale_s: float = 300.0
    next_weight: float = 0.0
    traffic_weight_s: float = 0.0
    idle_cost_s: Optional[float] = None
    value_weight_s: float = 0.0
    value_model: Optional[str] = None

    def __post_init__(self) -> None:
        for key in ("loaded_weight", "next_weight"):
            value = getattr(self, key)
            require(math.isfinite(value) and abs(value) <= MAX_POLICY_WEIGHT, f"shift.policy.{key}", value,
                    f"must be a weight in [-{MAX_POLICY_WEIGHT:g}, {MAX_POLICY_WEIGHT:g}]")
        for key in ("slack_weight_s", "traffic_weight_s", "value_weight_s"):
            value = getattr(self, key)
            require(math.isfinite(value) and 0 <= value <= MAX_WEIGHT_S, f"shift.policy.{key}", value,
                    f"must be a number of seconds in [0, {MAX_WEIGHT_S:g}]")
        require(math.isfinite(self.slack_scale_s) and 0 < self.slack_scale_s <= MAX_WEIGHT_S,
                "shift.policy.slack_scale_s", self.slack_scale_s, f"must be seconds in (0, {MAX_WEIGHT_S:g}]")
        require(self.idle_cost_s is None or (math.isfinite(self.idle_cost_s) and 0 <= self.idle_cost_s <= MAX_WEIGHT_S),
                "shift.policy.idle_cost_s", self.idle_cost_s, f"must be null or seconds in [0, {MAX_WEIGHT_S:g}]")
        require(not self.value_weight_s or bool(self.value_model), "shift.policy.value_weight_s", self.value_weight_s,
                "weighs a learned value: give shift.policy.value_model=<a file of tools/fit_dispatch_value.py>")


def _cells(key: str, cells: Optional[list[list[int]]]) -> None:
    for i, cell in enumerate(cells or []):
        require(len(cell) == 2, f"{key}[{i}]", cell, "must be [row, col]")


@dataclass
class ShiftConfig:
    """One shift, replicated.

    Tasks arrive as a Poisson stream at ``arrivals_per_hour`` during ``hours``, each
    with a pickup at a uniformly drawn task candidate, a drop-off at a uniformly
    drawn station, a priority class ``i`` drawn with probability
    ``priority_shares[i]`` (higher is more urgent) and, with ``due_after_s``, a due
    time that long after its arrival (one value per class); or they are read from
    ``tasks`` (a CSV file, ``wh_rl.fleet.tasks``). Cells are ``[row, col]`` from the
    map's top left. ``congestion`` true: a cell holds one vehicle and vehicles plan
    around each other (``wh_rl.fleet.traffic``), each parked at its start cell (its
    home) when idle; ``start_cells`` null then chooses homes near the stations. With
    ``congestion`` false vehicles pass through each other and ``start_cells`` null
    puts vehicle ``i`` at station ``i mod S``. ``priority_weights`` weigh class ``i``
    in ``weighted_tardiness_s`` and in the urgency rules (null: ``i + 1``).
    ``hungarian_urgency`` and ``rolling_horizon`` subtract ``urgency_weight_s`` times a
    task's urgency from its travel seconds, and ``age_weight`` times the seconds it has waited (0: not
    at all; large: the oldest tasks first); ``rolling_horizon`` also counts the vehicles
    that become free within ``horizon_s`` (``wh_rl.fleet.rules``); ``policy`` adds the cost terms of
    ``policy`` (``PolicyConfig``) to ``rolling_horizon``'s.
    ``rule=dqn`` needs ``model`` (a model file or run directory); ``rule=learned`` reads
    ``model`` too, null meaning ``models/dispatch.pt`` (``wh_rl.fleet.learned``: ``policy`` with the
    parameters trained for the map and fleet, in place of ``urgency_weight_s``, ``horizon_s``, ``age_weight``
    and ``policy``'s own); ``batch_decisions``
    false runs its searches one vehicle at a time (same choices, slower).
    ``rule=hindsight`` plans each replication knowing all its arrivals (OR-Tools, for
    ``hindsight_seconds``, planning each due time ``hindsight_due_margin_s`` early), warm-started from
    the best run of the online rules ``hindsight_starts`` (each with its weights; empty: from the
    solver's own first solution), executes the plan and keeps the best of it and those runs:
    a reference for the online rules, not one of them (``wh_rl.fleet.hindsight``); with
    ``hindsight_evaluations`` it executes up to that many more plans a replication (the candidates at other
    weights, repairs) toward the candidates' lowest p95 wait and lowest weighted tardiness at once.
    ``trace`` records replication 0 to ``<run dir>/traces/shift.mcap``, a scene every
    ``trace_step_s`` simulated seconds.
    """

    rule: str = "nearest"
    vehicles: int = 10
    start_cells: Optional[list[list[int]]] = None
    stations: Optional[list[list[int]]] = None
    congestion: bool = True
    hours: float = 8.0
    arrivals_per_hour: float = 125.0
    tasks: Optional[str] = None
    cell_seconds: float = 1.0
    pickup_seconds: float = 10.0
    dropoff_seconds: float = 10.0
    priority_shares: list[float] = field(default_factory=lambda: [1.0])
    due_after_s: Optional[list[float]] = None
    priority_weights: Optional[list[float]] = None
    urgency_weight_s: float = 0.0
    horizon_s: float = 60.0
    age_weight: float = 0.0
    replications: int = 5
    seed: int = 0
    model: Optional[str] = None
    batch_decisions: bool = True
    device: str = "cpu"
    trace: bool = False
    trace_step_s: float = 5.0
    hindsight_seconds: float = 10.0
    hindsight_starts: list[HindsightStartConfig] = field(default_factory=lambda: [HindsightStartConfig()])
    hindsight_due_margin_s: float = 180.0
    hindsight_evaluations: int = 0
    policy: PolicyConfig = field(default_factory=PolicyConfig)

    def __post_init__(self) -> None:
        require_choice("shift.rule", self.rule, RULES)
        require(self.rule != "dqn" or bool(self.model), "shift.rule", self.rule,
                 "needs shift.model=<model file or run directory> (e.g. models/paper-4tasks.pt)")
        require(self.vehicles >= 1, "shift.vehicles", self.vehicles, "must be at least 1")
        require(self.hours > 0, "shift.hours", self.hours, "must be positive")
        require(self.arrivals_per_hour > 0, "shift.arrivals_per_hour", self.arrivals_per_hour, "must be positive")
        require(self.cell_seconds > 0, "shift.cell_seconds", self.cell_seconds, "must be positive")
        for key in ("pickup_seconds", "dropoff_seconds"):
            require(getattr(self, key) >= 0, f"shift.{key}", getattr(self, key), "must be >= 0")
        require(bool(self.priority_shares) and min(self.priority_shares) >= 0 and sum(self.priority_shares) > 0,
                 "shift.priority_shares", self.priority_shares, "must be shares >= 0 with a positive sum")
        require(self.due_after_s is None or (len(self.due_after_s) == len(self.priority_shares)
                                              and min(self.due_after_s) > 0), "shift.due_after_s", self.due_after_s,
                 f"must be null or {len(self.priority_shares)} positive values (one per priority class)")
        require(self.priority_weights is None or (len(self.priority_weights) == len(self.priority_shares)
                                                   and min(self.priority_weights) > 0), "shift.priority_weights",
                 self.priority_weights,
                 f"must be null or {len(self.priority_shares)} positive values (one per priority class)")
        for key in ("urgency_weight_s", "horizon_s"):
            value = getattr(self, key)
            require(math.isfinite(value) and 0 <= value <= MAX_WEIGHT_S, f"shift.{key}", value,
                     f"must be a number of seconds in [0, {MAX_WEIGHT_S:g}]")
        require(math.isfinite(self.age_weight) and 0 <= self.age_weight <= MAX_POLICY_WEIGHT, "shift.age_weight",
                self.age_weight, f"must be seconds of cost a second of wait, in [0, {MAX_POLICY_WEIGHT:g}]")
        require(self.replications >= 1, "shift.replications", self.replications, "must be at least 1")
        require_device("shift.device", self.device)
        require(math.isfinite(self.hindsight_seconds) and 0 < self.hindsight_seconds <= MAX_HINDSIGHT_SECONDS,
                 "shift.hindsight_seconds", self.hindsight_seconds,
                 f"must be the solver's seconds a replication, in (0, {MAX_HINDSIGHT_SECONDS:g}]")
        for k, start in enumerate(self.hindsight_starts):
            start.check(f"shift.hindsight_starts[{k}]")
        require(math.isfinite(self.hindsight_due_margin_s) and 0 <= self.hindsight_due_margin_s <= MAX_DUE_MARGIN_S,
                "shift.hindsight_due_margin_s", self.hindsight_due_margin_s,
                f"must be a number of seconds in [0, {MAX_DUE_MARGIN_S:g}]")
        require(0 <= self.hindsight_evaluations <= MAX_HINDSIGHT_EVALUATIONS, "shift.hindsight_evaluations",
                self.hindsight_evaluations, f"must be the executed plans a replication, in [0, {MAX_HINDSIGHT_EVALUATIONS}]")
        require(not (self.hindsight_evaluations and not self.hindsight_starts), "shift.hindsight_evaluations",
                self.hindsight_evaluations, "searches toward the candidates' figures: give shift.hindsight_starts")
        require(self.trace_step_s > 0, "shift.trace_step_s", self.trace_step_s, "must be positive")
        _cells("shift.stations", self.stations)
        _cells("shift.start_cells", self.start_cells)


@dataclass
class ShiftLiveConfig(LiveConfig):
    """``trace.live=true`` serves replication 0's shift live (what ``shift.trace=true`` writes), paced at
    ``speed`` simulated seconds per wall-clock second (60: an 8-hour shift in 8 minutes)."""

    speed: float = 60.0

    def __post_init__(self) -> None:
        super().__post_init__()
        require(self.speed > 0, "trace.speed", self.speed, "must be > 0 (simulated seconds per second)")


@dataclass
class SimulateConfig:
    """``python -m wh_rl.simulate``: a ``layout`` (the group of training and evaluation)
    and a ``shift``."""

    layout: LayoutConfig = field(default_factory=LayoutConfig)
    shift: ShiftConfig = field(default_factory=ShiftConfig)
    trace: ShiftLiveConfig = field(default_factory=lambda: ShiftLiveConfig())


def register_schemas() -> None:
    """Store the schema under its own name, outside any group (as ``wh_rl.config`` does)."""
    ConfigStore.instance().store(name=SIMULATE_SCHEMA_NAME, node=SimulateConfig)
