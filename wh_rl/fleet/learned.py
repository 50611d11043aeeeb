"""The learned dispatcher (``shift.rule=learned``): ``shift.rule=policy``'s assignment with the parameters that
policy search fit on the shift's own figures for the site and fleet (``python -m wh_rl.train_dispatch``).

A model file (``models/dispatch.pt``) holds one parameter set per trained scenario: the site (its map, by
content), the fleet size and the arrival rate it was searched at, with the parameters (``shift.<key>`` of
``policy``: the assignment's weights and the policy's terms), their validation figures and, where validation
kept one, a learned value of each vehicle's post-decision state with its weight (``wh_rl.fleet.value``). A
shift takes the scenario of its map and fleet whose rate is nearest its own; the rule is then ``PolicyRule``
with those parameters in place of the shift's own and that value (so ``learned`` decides exactly as ``policy``
does with them, tested).
This replaces the double DQN over pair features this project shipped before (docs/dispatch.md says why: it
was worse than the tuned rules at every load of 0.85 and more).

``numpy_forward`` and ``read_model_file`` are shared with the learned value (``wh_rl.fleet.value``).
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from wh_rl.common.paths import config_dir
from wh_rl.config.fleet import ShiftConfig, ShiftError
from wh_rl.fleet.site import Site
from wh_rl.warehouse.layout import Layout

MODEL_KIND = "wh_rl.dispatch_policy"
DEFAULT_MODEL = Path("models") / "dispatch.pt"
"""``shift.model`` when ``shift.rule=learned`` leaves it null (from the working directory, else the checkout's)."""
TRAIN = "python -m wh_rl.train_dispatch"


def site_key(layout: Layout) -> str:
    """A map's identity in a model file: the hash of its cells (the same map under another name or path is the
    same site)."""
    return hashlib.sha256(layout.ascii_map.encode()).hexdigest()[:16]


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


def save_model(path: str | Path, scenarios: list[dict], config: dict) -> None:
    """A dispatcher model file (written whole or not at all): ``scenarios`` each with ``site`` (``site_key``),
    ``map`` (its name, for messages), ``vehicles``, ``rate``, ``params`` and what else its search reports."""
    from wh_rl.common.atomic import atomic_output

    with atomic_output(Path(path), "wb") as stream:
        torch.save({"kind": MODEL_KIND, "scenarios": scenarios, "config": config}, stream)


def model_path(shift: ShiftConfig) -> Path:
    """``shift.model``, or ``DEFAULT_MODEL`` from the working directory, else from the checkout."""
    if shift.model:
        return Path(shift.model).expanduser()
    here = DEFAULT_MODEL
    return here if here.is_file() else config_dir().parent / DEFAULT_MODEL


def load_model(shift: ShiftConfig) -> dict:
    """The payload of a dispatcher model file; ``ShiftError`` (naming ``shift.model``) for a missing file,
    another kind of file or one with no trained scenario."""
    path = model_path(shift)
    where = f"shift.model={shift.model or path}"
    payload = read_model_file(path, f"{where}: {path}", MODEL_KIND, f"train one: {TRAIN}",
                              f"{where}: {path} is not a dispatcher model (shift.rule=learned needs one written by "
                              f"{TRAIN}; a task selector model goes with shift.rule=dqn)")
    if not payload["scenarios"]:
        raise ShiftError(f"{where}: {path} holds no trained scenario; train it: {TRAIN}")
    payload["path"] = str(path)
    return payload


def scenario_of(shift: ShiftConfig, site: Site, model: dict) -> dict:
    """The scenario ``model`` holds for ``shift``'s site and fleet whose rate is nearest
    ``shift.arrivals_per_hour``; ``ShiftError`` where it holds none."""
    key, vehicles = site_key(site.layout), shift.vehicles
    here = [s for s in model["scenarios"] if s["site"] == key and s["vehicles"] == vehicles]
    if not here:
        held = ", ".join(sorted({f"{s['map']} with {s['vehicles']} vehicles" for s in model["scenarios"]}))
        raise ShiftError(f"shift.model={shift.model or model['path']}: no dispatcher trained for map "
                         f"'{site.layout.name}' with {vehicles} vehicles (it holds {held}); train one: "
                         f"{TRAIN} 'scenarios=[\"shift=... shift.vehicles={vehicles} shift.arrivals_per_hour=...\"]'")
    return min(here, key=lambda s: (abs(s["rate"] - shift.arrivals_per_hour), s["rate"]))


def learned_shift(shift: ShiftConfig, site: Site, model: dict) -> ShiftConfig:
    """``shift`` as ``shift.rule=policy`` with the parameters of its scenario in ``model`` (``scenario_of``)."""
    params = scenario_of(shift, site, model)["params"]
    policy = {key.split(".", 1)[1]: value for key, value in params.items() if key.startswith("policy.")}
    own = {key: value for key, value in params.items() if not key.startswith("policy.")}
    return replace(shift, rule="policy", **own, policy=replace(shift.policy, **policy))


def learned_value(shift: ShiftConfig, site: Site, model: dict) -> tuple | None:
    """The learned value of the vehicles' post-decision states its scenario in ``model`` weighs in the
    assignment, and its weight (``(wh_rl.fleet.value.Value, seconds)``); None where validation kept none."""
    value = scenario_of(shift, site, model).get("value")
    if value is None:
        return None
    from wh_rl.fleet.value import value_of  # it reads this module's model files

    return value_of(value["model"], shift, f"shift.model={shift.model or model['path']}"), value["weight_s"]
