"""Markdown of shift reports: one run's table, and the runs of a sweep side by side.

``SideBySide`` is a Hydra callback (``conf/simulate.yaml``): at the end of a
``python -m wh_rl.simulate -m ...`` sweep it writes ``<sweep dir>/shift.md``, a column
per job, from the jobs' ``shift.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hydra.experimental.callback import Callback

from wh_rl.common.atomic import write_text


def format_value(value: float | None) -> str:
    """Four significant digits, whole numbers from 1,000 on, ``n/a`` for None."""
    if value is None:
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"


def describe(report: dict) -> str:
    """One line: the rule, the map, the fleet and the tasks of a report."""
    shift, layout = report["config"]["shift"], report["config"]["layout"]
    tasks = f"tasks from {shift['tasks']}" if shift["tasks"] else \
        f"{shift['arrivals_per_hour']:g} arrivals/h over {shift['hours']:g} h"
    return (f"rule {report['rule']}, layout {layout['path'] or layout['name']}, {shift['vehicles']} vehicles, "
            f"{tasks}, {report['replications']} replications (seed {shift['seed']})")


def run_markdown(report: dict) -> str:
    """A run's figures, mean and std over its replications."""
    lines = [f"Shift: {describe(report)}", "", "| metric | mean | std |", "|---|---:|---:|"]
    lines += [f"| {name} | {format_value(stat['mean'])} | {format_value(stat['std'])} |"
              for name, stat in report["metrics"].items()]
    return "\n".join(lines) + "\n"


def job_label(report: dict, common: set[str]) -> str:
    """The overrides that set this job apart from the others of its sweep."""
    own = [override for override in report["overrides"] if override not in common]
    return " ".join(own) or report["rule"]


def side_by_side(reports: list[dict]) -> str:
    """A column per report (mean ± std), a row per figure any of them has."""
    common = set.intersection(*(set(report["overrides"]) for report in reports))
    names = list(dict.fromkeys(name for report in reports for name in report["metrics"]))
    lines = ["| metric | " + " | ".join(job_label(report, common) for report in reports) + " |",
             "|---" + "|---:" * len(reports) + "|"]
    for name in names:
        cells = []
        for report in reports:
            stat = report["metrics"].get(name)
            cells.append("" if stat is None else f"{format_value(stat['mean'])} ± {format_value(stat['std'])}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def collect(sweep_dir: str | Path) -> list[dict]:
    """The ``shift.json`` of each job of a sweep, by job number (failed jobs have none)."""
    paths = [p for p in Path(sweep_dir).glob("*/shift.json") if p.parent.name.isdigit()]
    return [json.loads(p.read_text()) for p in sorted(paths, key=lambda p: int(p.parent.name))]


class SideBySide(Callback):
    """Writes ``<sweep dir>/shift.md`` when a multirun ends."""

    def on_multirun_end(self, config, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        reports = collect(sweep_dir)
        if reports:
            write_text(sweep_dir / "shift.md", side_by_side(reports))
            print(f"wh_rl.simulate: wrote the {len(reports)} runs side by side to {sweep_dir / 'shift.md'}",
                  file=sys.stderr)
