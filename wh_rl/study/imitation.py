"""Imitation of the hindsight plans through the assignment layer (issue 49's item 4; Jungel et al., INFORMS J.
Computing 2024): ``shift.rule=policy``'s linear weights fit so that its assignment takes the tasks a hindsight
plan (``wh_rl.fleet.hindsight``) has the free vehicles take, by the perturbed Fenchel–Young loss through
``linear_sum_assignment`` (Berthet et al., NeurIPS 2020).

The expert's decisions (``expert_decisions``, a job a replication): the training stream's hindsight plan, its
candidates the tuned baselines, executed in the shift; at each of its decisions the free vehicles that take a
task are the rows, every open task a column, and the policy's cost terms (``PolicyRule.terms``) of each pair the
features. The cost of a pair is ``reach + Σ_k w_k φ_k``; with ``Z`` standard normal noise on the cost and
``ŷ`` the mean of ``argmin_y <cost + ε Z, y>`` over ``PERTURBATIONS`` draws, the loss's gradient in ``w_k`` is
``Σ φ_k (y* − ŷ)`` (``y*`` the plan's choices), and Adam (torch) steps on the weights in units of their searched
ranges, kept inside them; the epoch that agrees best with held-out decisions is kept. Behaviour cloning only:
the expert is a whole-shift plan, whose choice at a state off its own trajectory is not defined without solving
the routing problem again from that state, so DAgger's relabelling is not done.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from wh_rl.common.atomic import atomic_output
from wh_rl.fleet.simulation import compose, prepare

LINEAR = ("urgency_weight_s", "age_weight", "policy.loaded_weight", "policy.slack_weight_s", "policy.next_weight",
          "policy.traffic_weight_s")
"""The policy's weights that enter its cost linearly (``PolicyRule.terms``): the ones imitation can fit."""
PERTURBATIONS = 8
"""Noise draws a decision a step (the perturbed argmin's Monte-Carlo mean)."""
BATCH = 64
"""Decisions an Adam step."""
HELD_OUT = 0.2
"""The share of the expert's decisions kept out of the fit to choose its epoch."""


@dataclass
class Decisions:
    """The expert's decisions: per decision the rows' ``reach`` (``[rows, tasks]``), the cost terms
    (``[rows, tasks, len(LINEAR)]``, in ``LINEAR``'s order) and each row's chosen column."""

    reach: list[np.ndarray]
    terms: list[np.ndarray]
    chosen: list[np.ndarray]


class Recorder:
    """Executes the hindsight plan (``PlanRule``) and records its decisions with the policy's cost terms."""

    batchable, joint, by_vehicle = True, True, True

    def __init__(self, plan, policy, decisions: Decisions):
        self.plan, self.policy, self.decisions = plan, policy, decisions

    @property
    def traffic(self):
        return self.policy.traffic

    @traffic.setter
    def traffic(self, traffic) -> None:  # the shift's reservations (wh_rl.fleet.shift.start_shift)
        self.policy.traffic = traffic

    def choose(self, cells, tasks, now: float = 0.0, busy=(), *, vehicles):
        choices = self.plan.choose(cells, tasks, now, busy, vehicles=vehicles)
        rows = [i for i, choice in enumerate(choices) if choice is not None]
        if rows and len(tasks) > len(rows):  # a choice among more tasks than takers
            reach, terms = self.policy.terms([cells[i] for i in rows], tasks, now)
            column = {task.id: j for j, task in enumerate(tasks)}
            self.decisions.reach.append(reach)
            self.decisions.terms.append(np.stack([terms[key] for key in LINEAR], axis=-1))
            self.decisions.chosen.append(np.array([column[choices[i].task.id] for i in rows]))
        return choices


def expert_overrides(baselines: dict[str, dict], hindsight_seconds: float, slack_scale_s: float) -> list[str]:
    """The hindsight plan's overrides: its candidates the tuned ``baselines`` (rule -> weights); and the slack
    scale of the policy whose terms are recorded."""
    from wh_rl.study.dispatch import reference_overrides

    return [*reference_overrides(baselines, hindsight_seconds), f"shift.policy.slack_scale_s={slack_scale_s:.6g}"]


def expert_decisions(job: tuple[list[str], int]) -> Decisions:
    """The decisions of the hindsight plan of replication ``r`` of the shift the overrides describe (a job for
    the engine: ``(overrides, r)``), with the cost terms of ``shift.rule=policy`` on that shift."""
    from wh_rl.fleet.factory import make_rule
    from wh_rl.fleet.policy import PolicyRule
    from wh_rl.fleet.shift import run_shift

    overrides, r = job
    plan = prepare(compose(overrides))
    shift, tasks = plan.cfg.shift, plan.tasks[r]
    decisions = Decisions([], [], [])
    expert = make_rule(shift, plan.site, r, None, tasks)
    run_shift(plan.site, shift, list(tasks), Recorder(expert, PolicyRule(plan.site, replace(shift, rule="policy")),
                                                      decisions))
    return decisions


def agreement(decisions: Decisions, weights: np.ndarray, which=None) -> float:
    """The share of the rows of the decisions (``which``: their indices; None: all) whose assignment under
    ``weights`` (``LINEAR``'s) takes the plan's task."""
    agreed = rows = 0
    for d in range(len(decisions.chosen)) if which is None else which:
        chosen = decisions.chosen[d]
        r, c = linear_sum_assignment(decisions.reach[d] + decisions.terms[d] @ weights)
        agreed, rows = agreed + int((c == chosen[r]).sum()), rows + len(chosen)
    return agreed / max(rows, 1)


def fit(decisions: Decisions, start: dict[str, float], keys: list[str], ranges: dict[str, tuple[float, float]], *,
        epochs: int, noise_s: float, lr: float, seed: int) -> tuple[dict[str, float], list[dict]]:
    """The weights ``keys`` (the others as ``start``) fit to ``decisions`` from ``start`` (see the module), each
    kept inside its range (a floored one at 0 or more: below, the policy reads it as off). A random
    ``HELD_OUT`` share of the decisions is not fit: the epoch (0: the start) whose assignment agrees with the
    most of their rows is returned, so the fit moves only as far as it imitates plans it did not see. Returns
    the weights (as ``start``, the fit ones replaced) and per epoch the mean loss, the agreement on the fit
    decisions and on the held-out ones, the weights and whether it is the one returned (``kept``); with no
    decision to fit, the start and its one entry (no epochs, no loss)."""
    from wh_rl.study.policy_search import FLOORED

    rng = np.random.default_rng(seed)
    shuffled = rng.permutation(len(decisions.chosen))
    cut = int(round(HELD_OUT * len(shuffled)))
    held, fitted = shuffled[:cut], shuffled[cut:]
    index = [LINEAR.index(key) for key in keys]
    scale = np.array([(ranges[key][1] - ranges[key][0]) / 2 for key in keys])
    low = np.array([max(ranges[key][0], 0.0) if key in FLOORED else ranges[key][0] for key in keys]) / scale
    high = np.array([ranges[key][1] for key in keys]) / scale
    weights = np.array([start.get(key, 0.0) for key in LINEAR])
    unit = torch.tensor(np.clip(weights[index] / scale, low, high), dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.Adam([unit], lr=lr)

    def scored(epoch: int, loss: float | None) -> dict:
        return {"epoch": epoch, "loss": loss, "agreement": agreement(decisions, weights, fitted),
                "held_out_agreement": agreement(decisions, weights, held), "weights": weights[index].tolist()}

    history = [scored(0, None)]
    for epoch in range(1, epochs + 1) if len(fitted) else ():  # no decision to fit: the start alone
        order, losses = rng.permutation(fitted), []
        for begin in range(0, len(order), BATCH):
            weights[index] = unit.detach().numpy() * scale
            grad = np.zeros(len(keys))
            for d in order[begin:begin + BATCH]:
                cost = decisions.reach[d] + decisions.terms[d] @ weights
                chosen = decisions.chosen[d]
                target = np.zeros_like(cost)
                target[np.arange(len(chosen)), chosen] = 1.0
                mean, lowest = np.zeros_like(cost), 0.0
                for noise in rng.standard_normal((PERTURBATIONS, *cost.shape)):
                    perturbed = cost + noise_s * noise
                    r, c = linear_sum_assignment(perturbed)
                    mean[r, c] += 1.0 / PERTURBATIONS
                    lowest += float(perturbed[r, c].sum()) / PERTURBATIONS
                losses.append(float((cost * target).sum()) - lowest)  # Fenchel–Young, >= 0 in expectation
                grad += np.einsum("rtk,rt->k", decisions.terms[d][..., index], target - mean)
            unit.grad = torch.from_numpy(grad * scale / len(order[begin:begin + BATCH]))
            optimiser.step()
            with torch.no_grad():
                unit.copy_(torch.clamp(unit, torch.from_numpy(low), torch.from_numpy(high)))
        weights[index] = unit.detach().numpy() * scale
        history.append(scored(epoch, float(np.mean(losses))))
    best = max(history, key=lambda h: (h["held_out_agreement"], -h["epoch"]))  # ties: the earlier epoch
    for h in history:
        h["kept"] = h is best
    return {**start, **dict(zip(keys, best["weights"]))}, history


def imitate(engine_args, training: list[str], validation: list[str], objective, *, params: dict[str, float],
            keys: list[str], ranges: dict[str, tuple[float, float]], baselines: dict[str, dict],
            hindsight_seconds: float, epochs: int, noise_s: float, lr: float, seed: int) -> dict:
    """The policy ``params`` refit by imitating the hindsight plans of the ``training`` streams (``fit`` of
    ``keys``), then scored on the ``validation`` streams (``objective``; ``engine_args``:
    ``wh_rl.study.dispatch.figures_of``'s). The expert's decisions are kept in the sweep, named by what they
    were made from: a rerun reads them. Returns ``params`` (the fit's, as the rule reads them), ``decisions``,
    ``history``, ``validation_objective``, ``validation_tardiness_s`` (mean weighted tardiness) and
    ``validation_figures`` (per replication)."""
    from wh_rl.common.engine import run_jobs
    from wh_rl.study.dispatch import figures_of, job_key, mean_of, rule_overrides
    from wh_rl.study.policy_search import clipped

    expert = training + expert_overrides(baselines, hindsight_seconds, params["policy.slack_scale_s"])
    path = engine_args.sweep / f"imitation_{job_key(expert)}.pt"
    started = time.monotonic()
    if path.is_file():
        decisions = Decisions(**torch.load(path, weights_only=False))
    else:
        decisions = Decisions([], [], [])
        replications = prepare(compose(training)).cfg.shift.replications
        for n, (_, made) in enumerate(run_jobs(expert_decisions, [(expert, r) for r in range(replications)],
                                               engine_args.jobs, engine_args.cluster), 1):
            for name in ("reach", "terms", "chosen"):
                getattr(decisions, name).extend(getattr(made, name))
            print(f"{engine_args.tool}: hindsight plan {n}/{replications} ({(time.monotonic() - started) / 60:.1f} "
                  "min)", file=sys.stderr, flush=True)
        with atomic_output(path, "wb") as stream:
            torch.save(vars(decisions), stream)
    fitted, history = fit(decisions, params, keys, ranges, epochs=epochs, noise_s=noise_s, lr=lr, seed=seed)
    fitted = {key: float(f"{value:.6g}") for key, value in clipped(fitted).items()}
    (scored,) = figures_of(engine_args, [validation + rule_overrides("policy", fitted)])
    best = next(h for h in history if h["kept"])
    print(f"{engine_args.tool}: imitation of {len(decisions.chosen)} decisions: held-out agreement "
          f"{history[0]['held_out_agreement']:.3f} at the start, {best['held_out_agreement']:.3f} at epoch "
          f"{best['epoch']} (kept), validation objective "
          f"{objective(scored):.1f} s ({(time.monotonic() - started) / 60:.1f} min)", file=sys.stderr, flush=True)
    return {"params": fitted, "decisions": len(decisions.chosen), "history": history,
            "validation_objective": objective(scored), "validation_tardiness_s": mean_of(scored, "weighted_tardiness_s"),
            "validation_figures": scored}
