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
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import fail
from wh_rl.common.errors import UserError
from wh_rl.common.paths import config_dir
from wh_rl.config.fleet import register_schemas
from wh_rl.fleet.report import run_markdown
from wh_rl.fleet.simulation import prepare, report, run
from wh_rl.fleet.trace import serve_shift, write_shift_trace
from wh_rl.traces.live import LiveError, check_port

register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="simulate")
def main(dict_cfg: DictConfig) -> None:
    try:
        cfg = OmegaConf.to_object(dict_cfg)
        plan = prepare(cfg)
        if cfg.trace.live:
            check_port(cfg.trace.port)
    except UserError as err:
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
