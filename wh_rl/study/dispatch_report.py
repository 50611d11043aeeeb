"""The dispatch study's report: ``shift.md`` (capacity, tuned weights, findings, the room against hindsight,
the goals of the learned rule, sustained rates, a table per point) and the plot of waits against the rate."""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np

from wh_rl.common.atomic import atomic_output
from wh_rl.fleet.report import format_value
from wh_rl.study.dispatch import (
    ABLATION,
    BASELINES,
    COLUMNS,
    GAPS,
    GOAL_GAIN,
    GOAL_LOAD,
    REFERENCE,
    SUSTAINED_SHARE,
    TARDINESS_FLOOR_S,
    TRAINING_SEED_OFFSET,
    best_baseline,
    compare,
    goal_check,
    group,
    interval,
    mean_of,
    rows,
    sustained,
)
from wh_rl.study.hindsight_choice import PLAN


def stat(point: dict, rule: str, name: str) -> str:
    values = [v for v in point["rules"][rule]["per_replication"][name] if v is not None]
    if not values:
        return "n/a"
    mu, half = interval(values)
    return f"{format_value(mu)} ± {format_value(half)}"


def difference_text(mu: float, half: float, relative: float) -> str:
    """``mean ± half-width``, the change relative to the baseline where its mean is a second or
    more (a share of next to nothing says nothing), and whether the interval excludes zero."""
    verdict = "lower" if mu + half < 0 else "higher" if mu - half > 0 else "no difference"
    shown_rel = not math.isnan(relative) and abs(mu / relative if relative else 0.0) >= 1.0
    rel = f", {100 * relative:+.1f} %" if shown_rel else ""
    return f"{format_value(mu)} ± {format_value(half)}{rel} ({verdict})"


FOLDER_FLAGS = ("--sweep", "--out")
"""The arguments naming where a run kept its jobs and wrote its report: the machine's, left out of the command
the report shows (the defaults write ``docs/results`` from ``runs/compare_dispatch``)."""


def portable(arguments: str) -> str:
    """``arguments`` less the folder flags and their values: the command that remakes the committed report."""
    words, kept = shlex.split(arguments), []
    for k, word in enumerate(words):
        if word in FOLDER_FLAGS or (k and words[k - 1] in FOLDER_FLAGS) or word.startswith(tuple(f"{f}=" for f in
                                                                                                   FOLDER_FLAGS)):
            continue
        kept.append(word)
    return shlex.join(kept)


def markdown(result: dict) -> str:
    setup = result["setup"]
    lines = ["# Dispatching rules over congested shifts", "",
             f"Regenerate with `tools/run python tools/compare_dispatch.py {portable(setup['arguments'])}`; "
             f"{_run_time(setup)} {setup['provenance']}.", "",
             f"Setup: congestion on (`wh_rl.fleet.traffic`: one vehicle a cell, trips planned around each other, "
             f"idle vehicles parked at homes off the aisles), the `shift` options {', '.join(setup['maps'])} "
             f"(`conf/shift/`), Poisson arrivals for {setup['hours']:g} h then every task delivered, priority classes, "
             f"due times and loading times as those files say. {setup['replications']} replications a point on "
             f"held-out streams (seed {setup['seed']}), the same arrivals for every rule; the weights tuned on training "
             f"streams (seed {setup['seed'] + TRAINING_SEED_OFFSET}). ± is the 95 % t interval of the mean; "
             "\"against the best baseline\" is the paired difference (same arrivals) and its 95 % interval.", "",
             "## Capacity", "", "`nearest` at an arrival rate no fleet can carry: deliveries an hour.", "",
             "| map | vehicles | capacity tasks/h |", "|---|---:|---:|"]
    lines += [f"| {c['map']} | {c['vehicles']} | {format_value(c['tasks_per_hour'])} |" for c in result["capacity"]]
    lines += ["", "## Tuned weights", "", "| map | vehicles | load | rule | weights |", "|---|---:|---:|---|---|"]
    lines += [f"| {t['map']} | {t['vehicles']} | {t['load']:g} | {rule} | "
              + ", ".join(f"{k}={v:g}" for k, v in params.items()) + " |"
              for t in result["tuned"] for rule, params in t["rules"].items()]
    lines += ["", "## Findings", ""]
    for point in result["points"]:
        best = best_baseline(point)
        where = f"{point['map']}, {point['vehicles']} vehicles, {format_value(point['rate'])}/h (load {point['load']:g})"
        lines.append(f"- {where}: best baseline {best} (weighted tardiness {stat(point, best, 'weighted_tardiness_s')} s, "
                     f"p95 wait {stat(point, best, 'wait_s_p95')} s, utilisation {stat(point, best, 'utilisation')}).")
        for rule in point["rules"]:
            if rule in BASELINES:
                continue
            parts = [f"{name} {difference_text(*compare(point, rule, best, key))}"
                     for key, name in (("weighted_tardiness_s", "weighted tardiness"), ("wait_s_p95", "p95 wait"))]
            lines.append(f"  - {rule} against {best}: " + "; ".join(parts) + ".")
    lines += room(result)
    lines += goals(result)
    lines += ablation_lines(result)
    lines += ["", "## Sustained arrival rates", "",
              f"The highest rate at which the fleet delivered at least {100 * SUSTAINED_SHARE:.0f} % of the window's "
              "arrivals within the window (of the rates run).", "", "| map | vehicles | rule | sustained tasks/h |",
              "|---|---:|---|---:|"]
    for (shift, vehicles), points in group(result["points"]).items():
        for rule in points[0]["rules"]:
            rates = [p["rate"] for p in points if sustained(p["rules"], setup["hours"])[rule]]
            lines.append(f"| {shift} | {vehicles} | {rule} | {format_value(max(rates)) if rates else 'none'} |")
    lines += ["", "![mean and p95 wait against the arrival rate](shift_wait.png)", ""]
    for point in result["points"]:
        lines += [f"## {point['map']}, {point['vehicles']} vehicles, {format_value(point['rate'])} arrivals/h "
                  f"(load {point['load']:g})", "", "| rule | " + " | ".join(h for _, h in COLUMNS) + " |",
                  "|---" + "|---:" * len(COLUMNS) + "|"]
        lines += [f"| {rule} | " + " | ".join(stat(point, rule, key) for key, _ in COLUMNS) + " |"
                  for rule in point["rules"]]
        lines.append("")
    return "\n".join(lines)


def _run_time(setup: dict) -> str:
    """What the run that wrote the report computed, and how long it took."""
    if setup["reused"] == setup["job_count"]:
        return (f"this report was written from jobs earlier runs computed (all {setup['job_count']} read back from "
                "the sweep folder; their time: docs/study.md, \"The study's time\").")
    return (f"this run took {setup['minutes']:.1f} min with {setup['jobs']} process(es), reusing the {setup['reused']} "
            f"of its {setup['job_count']} jobs already kept under the sweep folder.")


def _search(setup: dict) -> str:
    """The room text's words on the hindsight search, where the study ran one."""
    evaluations = setup.get("hindsight_evaluations", 0)
    return (f", then up to {evaluations} more executed plans a replication (the candidates at other weights and "
            "horizons and with an age term, repairs of late and long-waiting tasks) toward the candidates' lowest p95 wait and lowest weighted "
            "tardiness at once (`shift.hindsight_evaluations`)") if evaluations else ""


def room(result: dict) -> list[str]:
    """Each point's hindsight check (at or below every baseline's mean p95 wait and weighted
    tardiness) and every rule's gap to hindsight: the paired difference rule - hindsight, its
    95 % interval and its share of the rule's mean."""
    points = [p for p in result["points"] if REFERENCE in p["rules"]]
    if not points:
        return []
    lines = ["", "## Room: the gap to hindsight", "",
             f"`{REFERENCE}` is a plan made knowing every arrival of the replication (OR-Tools routing, "
             f"{result['setup'].get('hindsight_seconds', 0):g} s a replication, each due time planned early by "
             "`shift.hindsight_due_margin_s`; `wh_rl.fleet.hindsight`), executed in the same congested shift, and per "
             "replication the best of it and the runs of the point's front baselines (those no other baseline beats "
             "on both figures; the best of them warm-starts the solver)" + _search(result['setup']) + ". The row "
             "takes one executed plan a replication, of the job's front (its plans no other beats on both figures) "
             "and every baseline's run on that stream, chosen across the point's replications at once: its mean "
             "p95 wait and weighted tardiness at most t times the lowest of any baseline's, t least "
             "(`wh_rl.study.hindsight_choice`, scipy's MILP). It is a reference, not an online rule: no dispatcher "
             "knows the future; made of the baselines' runs and its own plans, it is not a bound, and a learned "
             "dispatcher may go below it (a negative gap). A rule's gap is its mean minus hindsight's, paired by replication (± the 95 % "
             "interval; the share is of the rule's mean).", "",
             "| map | vehicles | load | best baseline | hindsight at or below every baseline | t | "
             "replications from the job's plans | "
             + " | ".join(f"best's gap: {h}" for _, h in GAPS) + " |",
             "|---|---:|---:|---|---|---:|---:|" + "---:|" * len(GAPS)]
    for point in points:
        best = best_baseline(point)
        means = {rule: {key: float(np.mean([v for v in r["per_replication"][key] if v is not None] or [0.0]))
                        for key in ("wait_s_p95", "weighted_tardiness_s")} for rule, r in point["rules"].items()}
        named = {"wait_s_p95": "p95 wait", "weighted_tardiness_s": "weighted tardiness"}
        above = [f"{rule} ({named[key]})" for rule in means if rule in BASELINES
                 for key in means[rule] if means[REFERENCE][key] > means[rule][key] + 1e-9]
        params = point["rules"][REFERENCE]["params"]
        chosen = params.get("chosen", {})
        lines.append(f"| {point['map']} | {point['vehicles']} | {point['load']:g} | {best} | "
                     + ("yes" if not above else "no: above " + ", ".join(above)) + " | "
                     + (f"{params['t']:.4f}" if "t" in params else "") + " | "
                     + (f"{chosen.get(PLAN, 0)}/{sum(chosen.values())}" if chosen else "") + " | "
                     + " | ".join(gap_text(point, best, key) for key, _ in GAPS) + " |")
    for point in points:
        lines += ["", f"### {point['map']}, {point['vehicles']} vehicles, load {point['load']:g}: every rule's gap", "",
                  "| rule | " + " | ".join(h for _, h in GAPS) + " |", "|---" + "|---:" * len(GAPS) + "|"]
        lines += [f"| {rule} | " + " | ".join(gap_text(point, rule, key) for key, _ in GAPS) + " |"
                  for rule in point["rules"] if rule != REFERENCE]
    return lines


def gap_text(point: dict, rule: str, key: str) -> str:
    """``rule``'s paired gap to hindsight on ``key``: ``mean ± half-width (share of rule's mean)``."""
    mu, half, _ = compare(point, rule, REFERENCE, key)
    base = float(np.mean([v for v in point["rules"][rule]["per_replication"][key] if v is not None] or [0.0]))
    share = f" ({100 * mu / base:+.1f} %)" if abs(base) >= 1.0 else ""
    return f"{format_value(mu)} ± {format_value(half)}{share}"


def goals(result: dict, rule: str = "learned") -> list[str]:
    """The goals of ``rule`` at every point (``wh_rl.study.dispatch.goal_check``: at loads of 0.95 and more a
    lower p95 wait than the best baseline's by the share it needs, weighted tardiness not higher; below, no
    worse), and its sustained rate against the best baseline's (the moonshot)."""
    points = [p for p in result["points"] if rule in p["rules"]]
    if not points:
        return []
    lines = ["", f"## Goals ({rule})", "",
             f"At loads of {GOAL_LOAD:g} and more: p95 wait below the best baseline's with the paired interval "
             f"excluding zero, by {100 * GOAL_GAIN:g} % or half the best baseline's gap to hindsight, whichever is "
             f"smaller, and weighted tardiness not higher (the interval's upper end at most 0, or both under "
             f"{TARDINESS_FLOOR_S:g} s); below, no worse on either figure. Paired intervals at the Bonferroni level "
             "over the point's baselines." + budgets(result["setup"]), ""]
    for point in points:
        check = goal_check(point, rule, point["load"])
        verdicts = [f"{name} {'met' if check[key]['met'] else 'missed'}: "
                    + difference_text(check[key]["mean"], check[key]["half_width"],
                                      float("nan") if check[key]["relative"] is None else check[key]["relative"])
                    for key, name in (("wait_s_p95", "p95 wait"), ("weighted_tardiness_s", "weighted tardiness"))]
        needed = f", needs {100 * check['needed']:.1f} % lower p95" if point["load"] >= GOAL_LOAD else ""
        lines.append(f"- {point['map']}, {point['vehicles']} vehicles, load {point['load']:g}, against "
                     f"{check['best_baseline']}{needed}: " + "; ".join(verdicts) + ".")
    for (shift, vehicles), group_points in group(points).items():
        rates = {r: max([p["rate"] for p in group_points if sustained(p["rules"], result["setup"]["hours"])[r]],
                        default=0.0) for r in group_points[0]["rules"]}
        top = max(v for r, v in rates.items() if r in BASELINES)
        lines.append(f"- {shift}, {vehicles} vehicles: {rule} sustains {format_value(rates[rule])}/h, the best baseline "
                     f"{format_value(top)}/h ({'met' if rates[rule] >= top else 'missed'}).")
    return lines


def budgets(setup: dict) -> str:
    """The search budgets of the baselines' tuning and of the learned rule's training, where the report has
    them (reports before they were recorded have not)."""
    tuning, learned = setup.get("tuning"), setup.get("learned")
    if not tuning or not learned or "trials" not in learned:  # a model not written by wh_rl.train_dispatch
        return ""
    value_streams = (f" on {learned['value_validation_replications']} validation streams"
                     if "value_validation_replications" in learned else "")
    value = (f", then {learned['value_rounds']} rounds of its learned value (θ from "
             f"{', '.join(f'{w:g}' for w in learned['value_weights'])} s{value_streams})") \
        if learned.get("value_rounds") else ""
    baselines = (f" beside its start and the tuned baselines' weights ({learned['baseline_trials']} TPE trials × "
                 f"{learned['baseline_replications']} training streams; what ships no later than they on validation)"
                 if learned.get("baseline_trials") else "")
    if learned.get("across_loads"):
        baselines += " and the training-best parameters of its map and fleet's other scenarios"
    imitation = (f", then imitation of the hindsight plans of its training streams ({learned['imitation_epochs']} "
                 f"epochs, {learned['hindsight_seconds']:g} s a plan; kept where it validates clearly lower)"
                 if learned.get("imitation_epochs") else "")
    return (f" Budgets: each tuned baseline {tuning['trials']} {tuning['sampler']} trials × {tuning['replications']} "
            f"training streams a point (objective p95 wait + weighted tardiness); {learned['model']} "
            f"({learned['scenarios']} scenarios) {learned['trials']} CMA-ES trials × {learned['replications']} "
            f"training streams a scenario over {', '.join(learned['terms'])}, the best {learned['top']} on "
            f"{learned['validation_replications']} validation streams{baselines} (objective p95 wait + "
            f"{learned['tardiness_weight']:g} × weighted tardiness){imitation}{value}.")


def ablation_lines(result: dict) -> list[str]:
    """The learned dispatcher's ablation (``wh_rl.study.dispatch.ABLATION``) at every point: each stage's mean
    p95 wait and weighted tardiness, and each stage against the one before (paired, 95 %)."""
    points = [p for p in result["points"] if "ablation" in p]
    if not points:
        return []
    stages = list(ABLATION)
    steps = list(zip(stages[1:], stages))
    lines = ["", "## Ablation (learned)", "",
             "The learned dispatcher built up a part at a time on the same held-out streams: the policy's assignment "
             "cost at the search's start (rolling horizon at λ 1000 s, horizon 80 s, its other terms off), with the "
             "parameters policy search fit for the point's scenario (validated beside its start and the tuned "
             "baselines' weights), refit by imitating the hindsight plans of its training streams (where validation kept the "
             "fit; elsewhere the search's), and with the learned value its model weighs (θ; where validation kept "
             "none the decisions are the stage before's). Means p95 wait / weighted tardiness, seconds; each step "
             "paired against the stage before, 95 %.", "",
             "| map | vehicles | load | " + " | ".join(ABLATION.values()) + " | θ s | "
             + " | ".join(f"{ABLATION[a]}: Δ p95 | Δ tardiness" for a, _ in steps) + " |",
             "|---|---:|---:|" + "---:|" * (len(stages) + 1 + 2 * len(steps))]
    for point in points:
        stage_point = {"rules": point["ablation"]}
        means = [f"{format_value(mean_of(rows(point['ablation'][s]['per_replication']), 'wait_s_p95'))} / "
                 f"{mean_of(rows(point['ablation'][s]['per_replication']), 'weighted_tardiness_s'):.3f}" for s in stages]
        diffs = [difference_text(*compare(stage_point, a, b, key)) for a, b in steps
                 for key in ("wait_s_p95", "weighted_tardiness_s")]
        theta = point["ablation"]["values"]["params"]["value_weight_s"]
        lines.append(f"| {point['map']} | {point['vehicles']} | {point['load']:g} | " + " | ".join(means)
                     + f" | {format_value(theta) if theta else 'none'} | " + " | ".join(diffs) + " |")
    return lines


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = group(result["points"])
    figure, axes = plt.subplots(2, len(groups), figsize=(4.8 * len(groups), 7.5), squeeze=False)
    for column, ((shift, vehicles), points) in enumerate(groups.items()):
        for row, (name, label) in enumerate((("wait_s_mean", "mean wait (s)"), ("wait_s_p95", "p95 wait (s)"))):
            ax = axes[row][column]
            for rule in points[0]["rules"]:
                ax.plot([p["rate"] for p in points], [interval(p["rules"][rule]["per_replication"][name])[0]
                                                      for p in points], marker="o", label=rule)
            ax.set(title=f"{shift}, {vehicles} vehicles", xlabel="arrivals per hour", ylabel=label, yscale="log")
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    figure.tight_layout()
    with atomic_output(path, "wb") as stream:
        figure.savefig(stream, format="png", dpi=100)
