"""``python -m wh_rl.simulate``: a warehouse shift with a fleet of vehicles, replicated.

    python -m wh_rl.simulate                                   # shift=paper, rule nearest, 5 replications
    python -m wh_rl.simulate shift.rule=dqn shift.model=models/paper-4tasks.pt
    python -m wh_rl.simulate shift.rule=learned                # the learned dispatcher, models/dispatch.pt
    python -m wh_rl.simulate shift.rule=hungarian_urgency shift.urgency_weight_s=300
    python -m wh_rl.simulate shift.tasks=my_tasks.csv shift.vehicles=4 shift.start_cells=[[1,1],[1,2],[1,3],[1,4]]
    python -m wh_rl.simulate -m shift.rule=nearest,rectilinear,fcfs   # the rules side by side
    python -m wh_rl.simulate shift.trace=true                  # replication 0 to traces/shift.mcap
    python -m wh_rl.simulate trace.live=true                   # ... served live on ws://localhost:8765

Every input is checked before the first replication runs (the map, the stations and
start cells, the task CSV, the model), so bad input stops with one line and leaves no
output. Writes ``shift.json`` (``rule``, ``replications``, ``metrics``: mean and std of
each figure of ``wh_rl.fleet.metrics``, ``per_replication``, ``overrides``, ``config``)
and ``shift.md`` to the run directory, each written whole or not at all.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import fail
from wh_rl.common.paths import config_dir
from wh_rl.config import ConfigError
from wh_rl.config.fleet import ShiftError, SimulateConfig, register_schemas
from wh_rl.fleet.learned import load_model
from wh_rl.fleet.metrics import replication_metrics, summarize
from wh_rl.fleet.report import run_markdown
from wh_rl.fleet.rules import load_selector, make_rule
from wh_rl.fleet.shift import ShiftRecord, run_shift
from wh_rl.fleet.site import Site, build_site
from wh_rl.fleet.tasks import Task, draw_tasks, read_tasks_csv
from wh_rl.fleet.trace import serve_shift, write_shift_trace
from wh_rl.traces.live import LiveError, check_port
from wh_rl.learner.checkpoint import CheckpointError
from wh_rl.warehouse.layout import LayoutError, layout_from_config


@dataclass
class Plan:
    """A checked shift, ready to run: the site, each replication's tasks, the rule's model
    (``dqn``: a ``TaskSelector``; ``learned``: a ``PairValue``; else None)."""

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
    return Plan(cfg, site, tasks, model)


def run(plan: Plan, progress: bool = False) -> tuple[list[ShiftRecord], list[dict]]:
    """Every replication's record and figures."""
    shift = plan.cfg.shift
    records, figures = [], []
    for r, tasks in enumerate(plan.tasks):
        records.append(run_shift(plan.site, shift, tasks, make_rule(shift, plan.site, r, plan.model)))
        figures.append(replication_metrics(records[-1], shift, plan.site.layout.cell_ft))
        if progress:
            print(f"wh_rl.simulate: replication {r + 1}/{len(plan.tasks)}: {len(tasks)} tasks, "
                  f"mean wait {figures[-1]['wait_s_mean']:.1f} s", file=sys.stderr, flush=True)
    return records, figures


def compose(overrides: list[str]) -> SimulateConfig:
    """The config that ``python -m wh_rl.simulate <overrides>`` runs, composed in this process
    (for tools that run many shifts); raises ``ConfigError`` like the command line."""
    from hydra import compose as compose_config
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():  # inside a Hydra app of this project: its config search path
        return OmegaConf.to_object(compose_config("simulate", overrides=list(overrides)))
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return OmegaConf.to_object(compose_config("simulate", overrides=list(overrides)))


def report(plan: Plan, figures: list[dict], overrides: list[str] = ()) -> dict:
    """The content of ``shift.json``."""
    return {"rule": plan.cfg.shift.rule, "replications": len(figures), "metrics": summarize(figures),
            "per_replication": figures, "overrides": list(overrides), "config": asdict(plan.cfg)}


register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="simulate")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = OmegaConf.to_object(dict_cfg)
        plan = prepare(cfg)
        if cfg.trace.live:
            check_port(cfg.trace.port)
    except (ConfigError, LayoutError, CheckpointError, ShiftError, LiveError) as err:
        fail(f"wh_rl.simulate: error: {err}")
    out = Path(HydraConfig.get().runtime.output_dir)
    records, figures = run(plan, progress=True)
    if cfg.shift.trace:
        write_shift_trace(out / "traces" / "shift.mcap", plan.site, cfg, records[0])
    result = report(plan, figures, HydraConfig.get().overrides.task)
    markdown = run_markdown(result)
    write_text(out / "shift.json", json.dumps(result, indent=2, allow_nan=False) + "\n")
    write_text(out / "shift.md", markdown)
    print(markdown)
    print(f"wh_rl.simulate: wrote shift.json and shift.md to {out}", file=sys.stderr)
    if cfg.trace.live:  # after the results are written: Ctrl-C while watching loses nothing
        print(f"wh_rl.simulate: serving replication 0 live on ws://localhost:{cfg.trace.port} "
              f"({cfg.trace.speed:g} simulated seconds a second; Ctrl-C stops)", file=sys.stderr)
        try:
            serve_shift(cfg.trace.port, plan.site, cfg, records[0])
        except LiveError as err:
            fail(f"wh_rl.simulate: error: {err}")
        except KeyboardInterrupt:
            sys.exit(130)


if __name__ == "__main__":
    main()
