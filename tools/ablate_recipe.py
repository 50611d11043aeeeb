"""The recipe's ablation: ``experiment=table1`` with one lever off at a time, one task count and
seed, the same budget as the recipe's own run: by default the recipe's own (``train.max_frames``
action steps, which hold the number of updates fixed whatever the host's pace), or ``--frames`` /
``--minutes``.

Trains ``<runs>/ablation/<lever>`` (``--jobs`` at a time; finished runs are kept, interrupted
ones resumed), scores each with the Table 1 protocol on the same scenarios as the recipe's run
``<runs>/<k>tasks/seed<s>`` (trained here too if ``tools/reproduce_table1.py`` has not), records
each as ``tools/reproduce_table1.py`` does (``<records>/ablation/<lever>``, ``--records`` by
default ``<out>/runs``: a recorded lever is not retrained), and writes
``<out>/ablation.{md,json}``: each run's greedy within-0-ft figure, no selection, time to the
paper's figure and best greedy evaluation during training. A lever whose override changes nothing
on this host (``bf16`` where ``model.precision=auto`` is fp32 already, a CPU without native bfloat16)
is not trained: its row is the recipe's own run, marked as such. ``--report-only`` reports the levers
scored so far and names the others, so an ablation can be trained a few levers at a time.

    python tools/ablate_recipe.py --jobs 2                     # every lever, 4 tasks, seed 0, the recipe's budget
    python tools/ablate_recipe.py --frames 792080 --jobs 2     # every lever at 792,080 action steps
    python tools/ablate_recipe.py --levers mask_obstacles bf16 --report-only
"""

from __future__ import annotations

import argparse
import json
import sys

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import at_least_one
from wh_rl.common.provenance import provenance
from wh_rl.config import Config, compose_config
from wh_rl.learner.evaluation import PAPER_TABLE1, format_stat
from wh_rl.learner.models import with_resolved_precision
from wh_rl.study.records import Run, budget_text, evaluation, minutes_to_paper, run_timing, scored
from wh_rl.study.table1 import (
    add_budget_arguments,
    add_path_arguments,
    budget_flags,
    check_replications,
    check_task_counts,
    evaluate_runs,
    path_flags,
    planned_run,
    resolve_budget,
    resolve_records,
    train_all,
)
from wh_rl.study.table1_report import training_cpus
from wh_rl.warehouse.factory import resolve_device

LEVERS = {
    "bf16": "model.precision=fp32",  # the recipe's auto is fp32 already on a CPU without native bf16
    "mask_obstacles": "policy.mask_obstacles=false",
    "unvisited_exploration": "exploration.random_moves=free",
    "n_steps": "loss.n_steps=1",
    "short_anneal": "exploration.anneal_frames=200000",
    "gamma_095": "loss.gamma=0.99",
    "advantage_learning": "loss.advantage_learning=0",
    "lr_decay": "optim.lr_end=null",
}
"""Each lever of ``conf/experiment/table1.yaml`` and the override that turns it off (back to the
previous recipe's value)."""

RECIPE = "none (the recipe)"


def run_names(runs: dict[str, Run]) -> dict[Run, str]:
    """What the report calls each run: its lever, or "the recipe" (also for a lever that is the recipe's run here)."""
    names: dict[Run, str] = {}
    for lever, r in runs.items():
        names.setdefault(r, "the recipe" if lever == RECIPE else lever)
    return names


def trained_config(overrides: list[str]) -> Config:
    """The config a run with ``overrides`` trains on this host: ``model.precision=auto`` resolved as
    ``wh_rl.train`` resolves it, since that is what makes the ``bf16`` lever a no-op on a CPU without
    native bfloat16."""
    cfg = compose_config(["experiment=table1", *overrides])
    return with_resolved_precision(cfg, resolve_device(cfg.device))


def levers_off_already(levers: list[str], overrides: list[str]) -> list[str]:
    """The levers whose override changes nothing on this host: their run would be the recipe's own,
    so it is not trained again and the recipe's row stands for it."""
    recipe = trained_config(overrides)
    return [lever for lever in levers if trained_config([*overrides, LEVERS[lever]]) == recipe]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--levers", nargs="+", default=list(LEVERS), choices=list(LEVERS))
    parser.add_argument("--tasks", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-seed", type=int, default=0)
    add_budget_arguments(parser)
    parser.add_argument("--jobs", type=at_least_one, default=1)
    parser.add_argument("--replications", type=int, default=10_000)
    add_path_arguments(parser, ("runs", "out"))
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run (e.g. layout=small for a toy run)")
    args = parser.parse_args()
    check_task_counts("ablate_recipe", {"--tasks": [args.tasks]})
    check_replications("ablate_recipe", {"--replications": args.replications})
    resolve_budget(args, "ablate_recipe")  # train_command gives every run this budget
    resolve_records(args)
    recipe = planned_run(args, args.tasks, args.seed, "table1", f"{args.tasks}tasks/seed{args.seed}")
    same = levers_off_already(args.levers, args.overrides)
    for lever in same:
        print(f"ablate_recipe: {lever} ({LEVERS[lever]}) is the recipe itself on this host; its row is the recipe's run",
              file=sys.stderr)
    runs = {RECIPE: recipe} | {
        lever: recipe if lever in same else
        planned_run(args, args.tasks, args.seed, "table1", f"ablation/{lever}", (LEVERS[lever],))
        for lever in args.levers}
    distinct = list(dict.fromkeys(runs.values()))  # a lever that is the recipe here shares its run
    if not args.report_only:
        train_all(args, distinct)
        evaluate_runs(distinct, args.replications, args.eval_seed)
    if not scored(recipe):
        sys.exit(f"ablate_recipe: the recipe's own run has no evaluation in {recipe.results}: train it first "
                 "(tools/reproduce_table1.py, or this tool without --report-only)")
    missing = [lever for lever, r in runs.items() if not scored(r)]
    if missing:  # a report of the levers scored so far: an ablation can be trained over several sessions
        print(f"ablate_recipe: no evaluation yet for {', '.join(missing)} (in {args.records / 'ablation'}); "
              "their rows are left out", file=sys.stderr)
    target = PAPER_TABLE1[str(args.tasks)]["0"][0]
    rows, table, timings = [], {}, {}
    for lever, r in runs.items():
        if lever in missing:
            continue
        t = timings[r] = run_timing(r, "ablate_recipe")
        e = evaluation(r, "ablate_recipe")
        override = LEVERS.get(lever, "")
        table[lever] = {"override": override, **e, "minutes_to_paper": minutes_to_paper(t.reached),
                        "frames_to_paper": t.reached["frames"] if t.reached else None,
                        "best_during_training": t.best, "progress": t.progress, "threads": t.threads, "commit": t.commit,
                        **({"same_run_as_the_recipe": True} if lever in same else {})}
        when = f"{t.reached['wall_minutes']:.1f} min ({t.reached['frames']:,} steps)" if t.reached else "not reached"
        name = f"{lever} (the recipe's own run: no change on this host)" if lever in same else lever
        rows.append(f"| {name} | `{override or '-'}` | {t.threads or '-'} | {t.commit or '-'} | {format_stat(e['0'])} | {e['no_selection']:.2f}% | "
                    f"{when} | {t.best['within_0ft']:.0f}% at {t.best['wall_minutes']:.1f} min | {t.progress['frames']:,} | "
                    f"{t.progress['updates']:,} |")
    write_text(args.out / "ablation.json", json.dumps({**table, **({"levers_missing": missing} if missing else {})},
                                                       indent=2) + "\n")
    budget = budget_text(args.frames, args.minutes)
    common = f" with {', '.join(f'`{o}`' for o in args.overrides)} in every run" if args.overrides else ""
    lines = ["# Ablation of the Table 1 recipe", "",
             f"`experiment=table1` with one lever off, {args.tasks} tasks, seed {args.seed}, {budget} each{common}, "
             "on this machine's 2 cores (threads: two when a run had them alone, one when it shared them with a second run); "
             f"greedy within 0 ft over {args.replications:,} "
             f"replications (blocks of 100, the same scenarios for every row). Paper: {target:.2f}%.", "",
             "| lever off | override | threads | code commit | greedy within 0 ft | no selection | time to the paper's figure | "
             "best greedy evaluation during training | action steps | updates |",
             "|---|---|---:|---|---:|---:|---|---|---:|---:|", *rows, "",
             "```bash",
             "python tools/ablate_recipe.py" + (f" --levers {' '.join(args.levers)}" if args.levers != list(LEVERS) else "")
             + f" --tasks {args.tasks} --seed {args.seed} "
             + budget_flags(args)
             + f" --jobs {args.jobs} --replications {args.replications}" + path_flags(args)
             + "".join(f" {o}" for o in args.overrides),
             "```", "", *([f"- Not trained and scored yet: {', '.join(missing)}."] if missing else []),
             *training_cpus(timings, run_names(runs)), f"- This report: {provenance()}.", ""]
    write_text(args.out / "ablation.md", "\n".join(lines))
    print(f"ablate_recipe: wrote {args.out / 'ablation.md'} and ablation.json")


if __name__ == "__main__":
    main()
