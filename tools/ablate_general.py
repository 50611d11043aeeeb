"""The ablation of training across layouts: ``experiment=generalize`` with one lever changed a row.

Each row trains ``python -m wh_rl.train experiment=generalize <overrides> train.max_frames=<frames>``
into ``<runs>/<row>`` (a finished run is kept, an interrupted one resumed), one torch thread each,
``--jobs`` at a time, then scores it greedily with 4 tasks on the held-out suite (``--replications``
split over its 10 maps) and on the 63x161 warehouse (``--large-replications``), the rectilinear rule
beside it on the same scenarios. A budget short of the shipped model's shows what each lever buys
on the way; ``dqn`` is the DQN alone, the row every other is read against. Writes
``<out>/ablation_general.{md,json}``.

    python tools/ablate_general.py                               # every row, 40,000 action steps each
    python tools/ablate_general.py --rows dqn curriculum --frames 20000 --out /tmp/ablation
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import absolute_path, at_least_one, read_json
from wh_rl.common.provenance import provenance, shown
from wh_rl.config import EvaluateConfig
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.evaluation import evaluate_on, format_stat, policy_config
from wh_rl.study.jobs import Job, run_jobs
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.suite import heldout_layouts

ROOT = Path(__file__).resolve().parents[1]

ROWS = {
    "dqn": [],
    "curriculum": ["env.curriculum_frames={frames}"],
    "augment": ["buffer.augment=true"],
    "k20": ["model.iterations=20"],
    "warm_start": ["train.warm_start_updates=2000"],
    "unmasked": ["policy.mask_obstacles=false"],
    "ungated": ["model.gated=false", "model.closed_obstacles=false"],
}
"""Each row's overrides of ``experiment=generalize`` (``{frames}``: the row budget)."""
WHY = {
    "dqn": "the DQN alone (experiment=generalize)",
    "curriculum": "maps opened smallest first over the whole budget (env.curriculum_frames)",
    "augment": "each replay batch turned by one of the 8 symmetries (buffer.augment)",
    "k20": "K = 20 propagation steps in training and play, not until the values settle (model.iterations)",
    "warm_start": "2,000 updates of regression on exact Q* before the DQN (train.warm_start_updates)",
    "unmasked": "moves into obstacles not masked (policy.mask_obstacles=false), as the paper's DQN",
    "ungated": "one learned gate for every cell, whatever its code (model.gated=false model.closed_obstacles=false): values pass through racks",
}
TASKS = 4


def train_command(row: str, args) -> list[str] | None:
    run = args.runs / row
    if (run / "train_summary.json").is_file():
        return None
    if (run / "checkpoint.pt").is_file():
        return [sys.executable, "-m", "wh_rl.train", f"resume={run}", "train.progress=false"]
    overrides = [o.format(frames=args.frames) for o in ROWS[row]]
    return [sys.executable, "-m", "wh_rl.train", "experiment=generalize", *overrides, f"train.max_frames={args.frames}",
            f"seed={args.seed}", "train.progress=false", f"hydra.run.dir={run}"]


def train_all(args) -> None:
    """Train the rows not trained yet, ``--jobs`` at a time (``wh_rl.study.jobs``)."""
    run_jobs("ablate_general", [Job(f"row {row}", command, args.runs / f"{row}.log")
                                for row in args.rows if (command := train_command(row, args))], args.jobs)


def score_row(row: str, args) -> dict:
    run = args.runs / row
    summary = read_json(run / "train_summary.json", "ablate_general", "train the row first")
    held, large = [], None
    for layouts, replications in ((heldout_layouts(), args.replications // 10), ([load_layout("warehouse")],
                                                                                 args.large_replications)):
        settings = EvaluateConfig(checkpoint=str(run), task_count=TASKS, replications=replications, seed=args.seed,
                                  device="cpu")
        checkpoint, cfg = policy_config(settings)
        for layout in layouts:
            reports = evaluate_on(checkpoint, cfg, settings, layout, replications)[1]
            if layout.name == "warehouse":
                large = reports
            else:
                held.append(reports)
    pooled = {key: sum(r[key]["0"]["mean"] for r in held) / len(held) for key in ("dqn", "rectilinear")}
    progress = load_checkpoint(run / "checkpoint.pt")["progress"]
    return {"overrides": [o.format(frames=args.frames) for o in ROWS[row]], "heldout_mean": pooled["dqn"],
            "heldout_lowest": min(r["dqn"]["0"]["mean"] for r in held),
            "heldout_no_selection": sum(r["dqn"]["no_selection"] for r in held) / len(held),
            "rectilinear_heldout_mean": pooled["rectilinear"], "warehouse": large["dqn"]["0"],
            "warehouse_no_selection": large["dqn"]["no_selection"], "frames": progress["frames"],
            "updates": progress["updates"], "minutes": progress["wall_seconds"] / 60,
            "training_eval": summary["last_eval"]["0"]["mean"] if summary.get("last_eval") else None}


def markdown(args, rows: dict) -> str:
    lines = ["# Training across layouts: the ablation", "",
             f"Each row: `experiment=generalize` with one change, {args.frames:,} action steps (seed {args.seed}), then",
             f"4 tasks greedily on the held-out suite ({args.replications // 10:,} replications on each of its 10 maps) and",
             f"on the 63x161 warehouse ({args.large_replications:,}), none of them seen in training. The shipped",
             "model is the `dqn` row's recipe trained to its full budget (`docs/results/generalization.md`).", "",
             "| row | what changes | held-out mean | lowest map | no selection | warehouse 63x161 | training eval | updates | minutes |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row, r in rows.items():
        lines.append(f"| `{row}` | {WHY[row]} | {r['heldout_mean']:.2f}% | {r['heldout_lowest']:.2f}% | "
                     f"{r['heldout_no_selection']:.2f}% | {format_stat(r['warehouse'])} | "
                     f"{r['training_eval'] if r['training_eval'] is not None else '–'}% | {r['updates']:,} | "
                     f"{r['minutes']:.1f} |")
    rect = next(iter(rows.values()))["rectilinear_heldout_mean"]
    lines += ["", f"The rectilinear rule on the same held-out scenarios: {rect:.2f}% (mean over the maps). `training eval`:",
              "the run's last greedy evaluation on its own training distribution (100 replications, 1-6 tasks).",
              "Minutes are wall time of one torch thread, with another training process beside it.", "",
              "```bash", f"python tools/ablate_general.py --rows {' '.join(rows)} --frames {args.frames} --seed {args.seed} "
              f"--replications {args.replications} --large-replications {args.large_replications} --jobs {args.jobs}",
              "```", "", f"- {provenance()}.", f"- Runs (not in the repository): `{shown(args.runs)}/<row>`.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    parser.add_argument("--frames", type=at_least_one, default=40_000, help="action steps a row trains")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--replications", type=at_least_one, default=1000, help="held-out suite, over its 10 maps")
    parser.add_argument("--large-replications", type=at_least_one, default=200, help="the 63x161 warehouse")
    parser.add_argument("--jobs", type=at_least_one, default=1, help="rows trained at a time (one thread each)")
    parser.add_argument("--runs", type=absolute_path, default=ROOT / "runs" / "ablation_general")
    parser.add_argument("--out", type=absolute_path, default=ROOT / "docs" / "results")
    parser.add_argument("--report-only", action="store_true", help="score the trained rows, train none")
    args = parser.parse_args(argv)
    if args.replications % 1000 or args.large_replications % 100:
        parser.error("--replications must be a multiple of 1,000 (blocks of 100 on 10 maps), "
                     "--large-replications of 100")
    started = time.monotonic()
    if not args.report_only:
        train_all(args)
    rows = {row: score_row(row, args) for row in args.rows}
    write_text(args.out / "ablation_general.json", json.dumps(rows, indent=2) + "\n")
    write_text(args.out / "ablation_general.md", markdown(args, rows))
    print(f"ablate_general: wrote {args.out / 'ablation_general.md'} ({(time.monotonic() - started) / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
