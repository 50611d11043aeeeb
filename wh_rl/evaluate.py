"""``python -m wh_rl.evaluate``: the paper's Table 1 protocol for a trained checkpoint.

    python -m wh_rl.evaluate checkpoint=<run dir or .pt> [task_count=4] [replications=10000] [seed=0]
                             [trace.replications=N]   # record the first N to traces/eval.mcap
                             [layout=crossdock]       # another map than the checkpoint's
                             [suite=heldout]          # each held-out map (wh_rl.warehouse.suite), pooled
                             [suite=large]            # maps larger than any in training (48x48 to 63x161)
                             [suite=long]             # racks the length of the hall (serpentine, one long rack)
                             [max_steps=N]            # longer searches than the checkpoint trained with
                             [revisit_fallback=true]  # leave loops by the next-best move (own row)
                             [precision=fp32]         # another precision than the model trained in (marked)
                             [weights=online]         # a checkpoint's online network, not its weight average (marked)

Greedy replications (epsilon = 0) in blocks of 100 on seeded scenarios; the
dispatching baselines (exact shortest path, rectilinear distance, random choice) are
scored on exactly the same scenarios. Writes ``eval.json`` (DQN),
``baselines.json`` and ``table1.md`` to the run directory; with ``suite=`` it writes
``suite.json`` (pooled and per-map reports) and ``table1.md``.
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
from wh_rl.config import register_schemas
from wh_rl.learner.evaluation import evaluate_checkpoint, evaluate_suite, per_map_markdown, table1_markdown
from wh_rl.learner.models import resolve_precision
from wh_rl.warehouse.factory import resolve_device

register_schemas()


@hydra.main(version_base="1.3", config_path=str(config_dir()), config_name="evaluate")
def main(dict_cfg: DictConfig) -> None:
    if OmegaConf.is_missing(dict_cfg, "checkpoint"):
        fail("wh_rl.evaluate: error: checkpoint=<run dir or checkpoint file> is required")
    try:
        run = OmegaConf.to_object(dict_cfg)
        out = Path(HydraConfig.get().runtime.output_dir)
        if run.suite:
            task_count, reports, per_map = evaluate_suite(run)
        else:
            task_count, reports = evaluate_checkpoint(run, out)
    except UserError as err:
        fail(f"wh_rl.evaluate: error: {err}")
    if run.revisit_fallback:  # marked in every file, so the fallback's figure is never read as the greedy one
        reports["dqn"]["revisit_fallback"] = True
    ours = "DQN + revisit fallback" if run.revisit_fallback else "DQN (ours)"
    if run.precision is not None:  # marked too: the figures of a model in another precision than it trained in
        reports["dqn"]["precision"] = resolve_precision(run.precision, resolve_device(run.device))
        ours += f" in {reports['dqn']['precision']}"
    if run.weights is not None:
        reports["dqn"]["weights"] = run.weights
        ours += f", {run.weights} weights"
    table = table1_markdown(task_count, reports, with_paper=run.suite is None and run.layout is None, ours=ours)
    if run.suite:
        write_text(out / "suite.json", json.dumps(
            {"suite": run.suite, "task_count": task_count, "revisit_fallback": run.revisit_fallback,
             "pooled": reports, "maps": per_map}, indent=2) + "\n")
        table += "\n" + per_map_markdown(per_map)
        written = "suite.json and table1.md"
    else:
        write_text(out / "eval.json", json.dumps({str(task_count): reports["dqn"]}, indent=2) + "\n")
        baselines = {rule: {str(task_count): report} for rule, report in reports.items() if rule != "dqn"}
        write_text(out / "baselines.json", json.dumps(baselines, indent=2) + "\n")
        written = "eval.json, baselines.json and table1.md"
    write_text(out / "table1.md", table)
    print(table)
    print(f"wh_rl.evaluate: wrote {written} to {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
