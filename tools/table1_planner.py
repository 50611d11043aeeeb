"""Table 1 with the layout-general planner, as its own rows beside the paper network's.

Scores, on the paper layout with the Table 1 protocol (``--replications`` greedy replications in
blocks of 100, seed ``--seed``, the same scenarios for every model and task count), each planner
model given (``--models NAME=PATH``; by default the planner trained on the paper layout alone and
``models/general.pt`` zero-shot), for 2, 3 and 4 tasks, and writes ``<out>/table1_planner.{md,json}``
beside the paper's Table 1 and our paper-network reproduction (read from ``docs/results/table1.json``,
which stays as it is).

    python tools/table1_planner.py
    python tools/table1_planner.py --models general=models/general.pt --replications 1000 --out /tmp/t1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import at_least_one, read_json
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import provenance, shown
from wh_rl.config import EvaluateConfig
from wh_rl.learner.evaluation import PAPER_TABLE1, evaluate_on, format_stat, policy_config
from wh_rl.study.table1 import check_replications
from wh_rl.warehouse.maps import load_layout
from wh_rl.warehouse.metrics import FT_THRESHOLDS

ROOT = Path(__file__).resolve().parents[1]

TASKS = ("2", "3", "4")
DEFAULT_MODELS = {"planner trained on paper": ROOT / "models" / "planner-paper.pt",
                  "general, zero-shot": ROOT / "models" / "general.pt"}


def model_argument(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"{text}: give NAME=PATH")
    return name, Path(path).resolve()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", type=model_argument, nargs="+", default=list(DEFAULT_MODELS.items()))
    parser.add_argument("--replications", type=at_least_one, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reproduction", type=Path, default=ROOT / "docs" / "results" / "table1.json",
                        help="our paper-network Table 1 (tools/reproduce_table1.py)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results")
    args = parser.parse_args(argv)
    check_replications("table1_planner", {"--replications": args.replications})
    ours = read_json(args.reproduction, "table1_planner", "tools/reproduce_table1.py writes it")
    paper = load_layout("paper")
    started = time.monotonic()
    results: dict = {}
    rule: dict = {}
    try:
        for name, path in args.models:
            for task_count in TASKS:
                run = EvaluateConfig(checkpoint=str(path), task_count=int(task_count), replications=args.replications,
                                     seed=args.seed, device="cpu")
                checkpoint, cfg = policy_config(run)
                reports = evaluate_on(checkpoint, cfg, run, paper, args.replications)[1]
                results.setdefault(name, {})[task_count] = reports["dqn"]
                rule[task_count] = reports["rectilinear"]  # the same scenarios for every model
                print(f"table1_planner: {name}, {task_count} tasks: {reports['dqn']['0']['mean']:.2f}% within 0 ft",
                      file=sys.stderr, flush=True)
    except UserError as err:
        print(f"table1_planner: error: {err}", file=sys.stderr)
        return 2
    results["paper network (ours, table1.md)"] = {k: {ft: ours[k][ft] for ft in (*map(str, FT_THRESHOLDS), "no_selection")}
                                                  for k in TASKS}
    results["Li et al. (2018)"] = {k: {ft: {"mean": m, "std": s} for ft, (m, s) in PAPER_TABLE1[k].items()}
                                   for k in TASKS}
    results["rectilinear"] = rule
    write_text(args.out / "table1_planner.json", json.dumps(results, indent=2) + "\n")
    columns = list(results)
    lines = ["# Table 1 with the layout-general planner", "",
             f"The paper layout, the Table 1 protocol: {args.replications:,} greedy replications a task count in blocks of",
             f"100 (seed {args.seed}, the same scenarios for every planner row), % within X ft of the closest task, mean",
             "over blocks (std). The paper network's rows (`docs/results/table1.md`: three seeds, 30,000",
             "replications a task count) and the paper's own stay as they are.", ""]
    for task_count in TASKS:
        lines += [f"| {task_count} tasks | " + " | ".join(columns) + " |", "|---|" + "---:|" * len(columns)]
        for ft in map(str, FT_THRESHOLDS):
            lines.append(f"| {ft} ft | " + " | ".join(format_stat(results[c][task_count][ft]) for c in columns) + " |")
        lines.append("| no selection | " + " | ".join(
            f"{results[c][task_count]['no_selection']:.2f}%" if "no_selection" in results[c][task_count] else "–"
            for c in columns) + " |")
        lines.append("")
    models = " ".join(f"'{name}={shown(path)}'" for name, path in args.models)
    lines += ["```bash", f"python tools/table1_planner.py --models {models} --replications {args.replications} "
              f"--seed {args.seed}", "```", "", f"- {provenance()}; {(time.monotonic() - started) / 60:.1f} minutes.", ""]
    write_text(args.out / "table1_planner.md", "\n".join(lines))
    print(f"table1_planner: wrote {args.out / 'table1_planner.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
