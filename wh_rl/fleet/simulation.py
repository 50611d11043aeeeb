"""A replicated shift, from a checked config to its report (``python -m wh_rl.simulate``): ``prepare`` loads and
checks every input (map, stations, start cells, tasks, model) before anything runs, ``run`` plays the
replications, ``report`` gathers the figures, ``compose`` builds the config from overrides in-process."""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass

from omegaconf import OmegaConf

from wh_rl.config import compose_in_process
from wh_rl.config.fleet import ShiftError, SimulateConfig, register_schemas
from wh_rl.fleet.factory import make_rule
from wh_rl.fleet.hindsight import PlanRule
from wh_rl.fleet.learned import learned_shift, learned_value, load_model
from wh_rl.fleet.metrics import replication_metrics, summarize
from wh_rl.fleet.rules import load_selector
from wh_rl.fleet.shift import ShiftRecord, run_shift
from wh_rl.fleet.site import Site, build_site
from wh_rl.fleet.tasks import Task, draw_tasks, read_tasks_csv
from wh_rl.warehouse.maps import layout_from_config


@dataclass
class Plan:
    """A checked shift, ready to run: the site, each replication's tasks, the rule's model
    (``dqn``: a ``TaskSelector``; ``learned``: its model file's payload; else None)."""

    cfg: SimulateConfig
    site: Site
    tasks: list[list[Task]]
    model: object | None


def prepare(cfg: SimulateConfig) -> Plan:
    """Load and check every input (raises ``LayoutError``, ``ShiftError``)."""
    shift = cfg.shift
    layout = layout_from_config(cfg.layout)
    scripted = read_tasks_csv(shift.tasks, layout) if shift.tasks else None
    task_cells = frozenset(cell for task in scripted or () for cell in (task.pickup, task.dropoff))
    site = build_site(layout, shift, layout_path=cfg.layout.path, need_stations=scripted is None, task_cells=task_cells)
    if scripted:
        classes = len(shift.priority_weights or ())
        heavy = next((task for task in scripted if classes and task.priority >= classes), None)
        if heavy is not None:
            raise ShiftError(f"{shift.tasks}: task {heavy.id} has priority {heavy.priority}, but "
                             f"shift.priority_weights gives {classes} classes (0..{classes - 1})")
        tasks = [scripted] * shift.replications
    else:
        tasks = [draw_tasks(site, shift, r) for r in range(shift.replications)]
        empty = next((r for r, drawn in enumerate(tasks) if not drawn), None)
        if empty is not None:
            raise ShiftError(f"shift.arrivals_per_hour={shift.arrivals_per_hour:g}: replication {empty} drew no task "
                             f"in shift.hours={shift.hours:g}; raise either")
    model = load_selector(shift, site) if shift.rule == "dqn" else load_model(shift) if shift.rule == "learned" else None
    if shift.rule == "learned":
        learned_shift(shift, site, model)  # a scenario for this site and fleet, with parameters the shift accepts
        learned_value(shift, site, model)  # and a value (if any) that reads this shift's features
    return Plan(cfg, site, tasks, model)


def run(plan: Plan, progress: bool = False) -> tuple[list[ShiftRecord], list[dict]]:
    """Every replication's record and figures (a hindsight replication's with its ``front``)."""
    shift = plan.cfg.shift
    records, figures = [], []
    for r, tasks in enumerate(plan.tasks):
        rule = make_rule(shift, plan.site, r, plan.model, tasks)
        records.append(run_shift(plan.site, shift, tasks, rule))
        figures.append(replication_metrics(records[-1], shift, plan.site.layout.cell_ft))
        if isinstance(rule, PlanRule) and rule.front:
            figures[-1]["front"] = rule.front
        if progress:
            print(f"wh_rl.simulate: replication {r + 1}/{len(plan.tasks)}: {len(tasks)} tasks, "
                  f"mean wait {figures[-1]['wait_s_mean']:.1f} s", file=sys.stderr, flush=True)
    return records, figures


def compose(overrides: list[str]) -> SimulateConfig:
    """The config that ``python -m wh_rl.simulate <overrides>`` runs, composed in this process
    (for tools that run many shifts); raises ``ConfigError`` like the command line."""
    register_schemas()
    return OmegaConf.to_object(compose_in_process("simulate", overrides))


def report(plan: Plan, figures: list[dict], overrides: list[str] = ()) -> dict:
    """The content of ``shift.json``."""
    return {"rule": plan.cfg.shift.rule, "replications": len(figures), "metrics": summarize(figures),
            "per_replication": figures, "overrides": list(overrides), "config": asdict(plan.cfg)}
