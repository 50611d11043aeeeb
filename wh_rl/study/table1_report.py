"""The Table 1 report, made from the runs' records alone (``wh_rl.study.records``):
``table1.json`` (per task count the seed mean, each seed, the best seed, the literal preset, the
evaluation-time fallback), ``table1_check.json`` (the shipped models' check), ``table1.md`` and
the best seeds' learning curves. ``args`` is ``tools/reproduce_table1.py``'s parsed command line."""

from __future__ import annotations

import json
import sys

from wh_rl.common.atomic import write_text
from wh_rl.common.cli import read_json
from wh_rl.common.provenance import provenance, shown
from wh_rl.learner.evaluation import PAPER_TABLE1, format_stat
from wh_rl.study.curves import CurveError, plot_run
from wh_rl.study.records import (
    STAT_FIELDS,
    Run,
    RunTiming,
    best_run,
    budget_text,
    evaluation,
    minutes_to_paper,
    run_timing,
    scored,
)
from wh_rl.study.table1 import FALLBACK_DIR, budget_flags, path_flags, planned_runs, preset_tasks, shipped_tasks
from wh_rl.warehouse.metrics import FT_THRESHOLDS

BASELINES = ("shortest_path", "rectilinear", "random")  # wh_rl.evaluate's, in the report's columns

JOBS_BY_THREADS = {1: 2, 2: 1}  # train_all: one thread a run when two share the 2 cores, torch's default two alone


def report(args) -> None:
    """``table1.json``, ``table1_check.json`` (not under ``--no-ship``), ``table1.md`` and the best
    seeds' curves in ``<out>``, from the planned runs' records; every record is read and checked, and
    a ``--keep-shipped`` check carried over, before any file is written."""
    planned = planned_runs(args)
    runs = [r for r in planned if scored(r)]
    missing = {k: [r.seed for r in planned if r.task_count == k and r.experiment == "table1" and not scored(r)]
               for k in args.tasks}
    empty = [k for k in args.tasks if not any(r.task_count == k and r.experiment == "table1" for r in runs)]
    if empty:
        sys.exit(f"reproduce_table1: no evaluated run for --tasks {empty} in the records, {args.records}: "
                 "train them first (or name their records with --records)")
    kept = None if args.no_ship else kept_checks(args)  # before any file is written: a refusal leaves none
    timing = {r: run_timing(r) for r in runs}  # every record read and checked before anything is written
    figures = {r: evaluation(r) for r in runs}
    table: dict = {}
    baselines: dict = {}
    check, check_baselines = {}, {}
    fallbacks: dict = {}
    for k in args.tasks:
        seeds = [r for r in runs if r.task_count == k and r.experiment == "table1"]
        per_seed = {}
        for r in seeds:
            per_seed[str(r.seed)] = {**figures[r], "minutes_to_paper": minutes_to_paper(timing[r].reached),
                                     "threads": timing[r].threads, "precision": timing[r].precision,
                                     "commit": timing[r].commit}
        best = best_run(seeds, figures.__getitem__)
        table[str(k)] = {**pooled([figures[r] for r in seeds]), "seeds": per_seed, "best_seed": best.seed}
        if missing[k]:
            table[str(k)]["seeds_missing"] = missing[k]
        baselines[str(k)] = read_json(seeds[0].record / "evaluate" / "baselines.json", "reproduce_table1")
        fallback = best.record / FALLBACK_DIR / "eval.json"
        if fallback.is_file():
            fallbacks[str(k)] = {
                **read_json(fallback, "reproduce_table1")[str(k)], "seed": best.seed, "greedy_0ft": figures[best]["0"]["mean"]}
        if k in shipped_tasks(args):
            check.update(read_json(best.record / "evaluate_check" / "eval.json", "reproduce_table1"))
            for rule, by_count in read_json(best.record / "evaluate_check" / "baselines.json", "reproduce_table1").items():
                check_baselines.setdefault(rule, {}).update(by_count)
        try:
            plot_run(best.record, args.out / f"curves_{k}tasks.png")
        except CurveError as err:  # a run shorter than one block of 100 replications
            print(f"reproduce_table1: no curves for {k} tasks: {err}", file=sys.stderr)
    if preset_tasks(args):  # the task counts whose literal run has been trained and scored
        table["paper_preset"] = {}
        for r in (r for r in runs if r.experiment == "paper"):
            table["paper_preset"][str(r.task_count)] = {
                **figures[r], "minutes_to_paper": minutes_to_paper(timing[r].reached)}
    if fallbacks:
        table["revisit_fallback"] = fallbacks
    write_text(args.out / "table1.json", json.dumps(table, indent=2) + "\n")
    if kept is not None:
        check.update(kept["eval"])
        for rule, by_count in kept["baselines"].items():
            check_baselines.setdefault(rule, {}).update(by_count)
        write_text(args.out / "table1_check.json", json.dumps(
            {"replications": args.check_replications, "seed": args.eval_seed, "eval": dict(sorted(check.items())),
             "baselines": {rule: dict(sorted(by_count.items())) for rule, by_count in check_baselines.items()}},
            indent=2) + "\n")
    write_text(args.out / "table1.md", markdown(args, table, baselines, timing))
    print(f"reproduce_table1: wrote {args.out / 'table1.md'}, table1.json" + ("" if args.no_ship else ", table1_check.json")
          + " and the curves")


def kept_checks(args) -> dict:
    """The ``table1_check.json`` entries of the ``--keep-shipped`` task counts, from the file
    already in ``<out>`` (their models stay, so their committed check figures do too)."""
    kept = {"eval": {}, "baselines": {}}
    if not args.keep_shipped:
        return kept
    path = args.out / "table1_check.json"
    previous = read_json(path, f"reproduce_table1: --keep-shipped {args.keep_shipped}") if path.is_file() else {}
    if (previous.get("replications"), previous.get("seed")) != (args.check_replications, args.eval_seed):
        sys.exit(f"reproduce_table1: --keep-shipped {args.keep_shipped}: {path} must hold the check of "
                 f"{args.check_replications} replications, seed {args.eval_seed}, to carry it over")
    for k in map(str, args.keep_shipped):
        if k not in previous["eval"]:
            sys.exit(f"reproduce_table1: --keep-shipped {k}: {path} has no check for {k} tasks")
        kept["eval"][k] = previous["eval"][k]
        for rule, by_count in previous["baselines"].items():
            kept["baselines"].setdefault(rule, {})[k] = by_count[k]
    return kept


def pooled(reports: list[dict]) -> dict:
    """The seeds together: each cell's mean is the mean of the seeds' block means, its std the
    standard deviation over all their blocks (exact from each seed's block count, mean and std)."""
    out: dict = {}
    blocks = [r["blocks"] for r in reports]
    total = sum(blocks)
    for ft in FT_THRESHOLDS:
        means = [r[str(ft)]["mean"] for r in reports]
        grand = sum(n * m for n, m in zip(blocks, means)) / total
        spread = sum((n - 1) * r[str(ft)]["std"] ** 2 + n * (m - grand) ** 2 for n, m, r in zip(blocks, means, reports))
        out[str(ft)] = {"mean": round(sum(means) / len(means), 4),
                        "std": round((spread / (total - 1)) ** 0.5 if total > 1 else 0.0, 4)}
    for key in STAT_FIELDS:
        out[key] = round(sum(r[key] for r in reports) / len(reports), 4)
    out["replications"] = sum(r["replications"] for r in reports)
    out["blocks"] = total
    return out


def protocols(timing: dict) -> dict[tuple[str, int], int | None]:
    """Per experiment and task count, the ``--jobs`` its runs trained with, read from their threads
    in ``report``'s timing (None when they differ or predate the record)."""
    jobs: dict[tuple[str, int], set] = {}
    for r, t in timing.items():
        jobs.setdefault((r.experiment, r.task_count), set()).add(JOBS_BY_THREADS.get(t.threads))
    return {key: next(iter(v)) if len(v) == 1 else None for key, v in jobs.items()}


def markdown(args, table: dict, baselines: dict, timing: dict) -> str:
    """``table1.md``: ``report``'s table beside the paper's, the baselines, each run's budget and time
    to accuracy, and the commands that made it."""
    tasks = [str(k) for k in args.tasks]
    seeds = " ".join(str(s) for s in args.seeds)
    worst = {k: min(table[k]["seeds"].values(), key=lambda e: e["0"]["mean"]) for k in tasks}
    lines = ["# Table 1: reproduction", "",
             f"Our DQN (the paper's network, `experiment=table1`, seeds {seeds}) beside Li et al. (2018), Table 1:",
             f"% of {args.replications:,} greedy replications (blocks of 100, the same scenarios for every run) whose",
             "selected task is within X ft of the closest task. Ours: the mean over seeds of their block means (standard",
             "deviation over all their blocks); worst seed: the seed lowest within 0 ft. Baselines on the same scenarios.", "",
             "| within | " + " | ".join(f"{k} tasks: ours | worst seed | paper" for k in tasks) + " |",
             "|---" + "|---:|---:|---:" * len(tasks) + "|"]
    for ft in FT_THRESHOLDS:
        cells = []
        for k in tasks:
            ours, paper = table[k][str(ft)], PAPER_TABLE1[k][str(ft)]
            mark = " ✓" if ours["mean"] >= paper[0] else ""
            cells += [format_stat(ours) + mark, format_stat(worst[k][str(ft)]), f"{paper[0]:.2f} ({paper[1]:.2f})"]
        lines.append(f"| {ft} ft | " + " | ".join(cells) + " |")
    for key, label in (("no_selection", "no selection"), ("mean_steps", "mean search steps")):
        unit = "%" if key == "no_selection" else ""
        lines.append(f"| {label} | " + " | ".join(f"{table[k][key]:.2f}{unit} | {worst[k][key]:.2f}{unit} | -"
                                                  for k in tasks) + " |")
    met = sum(table[k][str(ft)]["mean"] >= PAPER_TABLE1[k][str(ft)][0] for k in tasks for ft in FT_THRESHOLDS)
    lines += ["", f"✓: the seed mean at or above the paper's mean. {met} of {len(tasks) * len(FT_THRESHOLDS)} cells.", ""]
    absent = [f"{k} tasks: seed{'s' if len(table[k]['seeds_missing']) > 1 else ''} "
              + ", ".join(map(str, table[k]["seeds_missing"])) for k in tasks if "seeds_missing" in table[k]]
    if absent:
        lines += [f"**Not trained or not evaluated, so not in the figures above:** {'; '.join(absent)} (of seeds {seeds}).", ""]
    if "paper_preset" in table:
        lines += ["## The literal reading of the paper (`experiment=paper`), same budget", "",
                  f"Seed {args.seeds[0]}, {budget_text(args.frames, args.minutes)} a task count, evaluated as above.", "",
                  "| tasks | " + " | ".join(f"within {ft} ft" for ft in FT_THRESHOLDS) + " | no selection |",
                  "|---:" + "|---:" * (len(FT_THRESHOLDS) + 1) + "|"]
        for k, e in table["paper_preset"].items():
            lines.append(f"| {k} | " + " | ".join(format_stat(e[str(ft)]) for ft in FT_THRESHOLDS)
                         + f" | {e['no_selection']:.2f}% |")
        lines.append("")
    if "revisit_fallback" in table:
        lines += ["## An evaluation-time fallback (not the greedy figure)", "",
                  "The best seed's model with `revisit_fallback=true`: on a return to a frame stack it takes the",
                  "next-best move on the pathway instead of the greedy one (`wh_rl.warehouse.rollouts.next_best_move`), so a",
                  "loop is left, not repeated. A search the greedy policy ends at a task plays the same.", "",
                  "| tasks | seed | greedy, within 0 ft | " + " | ".join(f"fallback, within {ft} ft" for ft in FT_THRESHOLDS)
                  + " | no selection |",
                  "|---:|---:|---:" + "|---:" * (len(FT_THRESHOLDS) + 1) + "|"]
        for k, e in table["revisit_fallback"].items():
            lines.append(f"| {k} | {e['seed']} | {e['greedy_0ft']:.2f} | "
                         + " | ".join(format_stat(e[str(ft)]) for ft in FT_THRESHOLDS) + f" | {e['no_selection']:.2f}% |")
        lines.append("")
    lines += ["## Baselines on the same scenarios (within 0 ft / 15 ft)", "",
              "| tasks | exact shortest path | rectilinear distance | random choice |", "|---:|---:|---:|---:|"]
    for k in tasks:
        lines.append(f"| {k} | " + " | ".join(
            f"{baselines[k][rule][k]['0']['mean']:.2f} / {baselines[k][rule][k]['15']['mean']:.2f}"
            for rule in BASELINES) + " |")
    lines += ["", "## Training budget and time to accuracy", "",
              "Time to accuracy: the first greedy evaluation during training (`eval.blocks` blocks of 100, every",
              "`eval.interval_replications`) at or above the paper's within-0-ft figure. Threads: a run with one",
              "shared this machine's 2 cores with a second run (`--jobs 2`), a run with two had them alone (`--jobs 1`).",
              "Precision: what `model.precision=auto` became on the machine (bf16 where its CPU computes bfloat16 natively).", "",
              "| run | threads | precision | code commit | budget | trained for | action steps | updates | replications | time to paper's 0-ft figure | "
              "best greedy evaluation | final, within 0 ft |",
              "|---|---:|---|---|---|---:|---:|---:|---:|---|---|---:|"]

    def when(e: dict) -> str:
        return f"{e['within_0ft']:.0f}% at {e['wall_minutes']:.1f} min, {e['frames']:,} steps"

    for r, t in timing.items():
        final = table["paper_preset"][str(r.task_count)] if r.experiment == "paper" else table[str(r.task_count)]["seeds"][str(r.seed)]
        lines.append(f"| {r.label} | {t.threads or '-'} | {t.precision or '-'} | {t.commit or '-'} | {t.budget} | {t.progress['wall_seconds'] / 60:.1f} min | {t.progress['frames']:,} | "
                     f"{t.progress['updates']:,} | {t.progress['replications']:,} | {when(t.reached) if t.reached else 'not reached'} | "
                     f"{when(t.best)} | {final['0']['mean']:.2f}% |")
    overrides = " ".join(args.overrides)
    preset = preset_tasks(args)
    lines += ["", "## How this was made", "", "```bash",
              f"python tools/reproduce_table1.py --tasks {' '.join(tasks)} --seeds {seeds} {budget_flags(args)} "
              f"--jobs {args.jobs}" + (f" --paper-preset {' '.join(map(str, preset))}" if preset else "")
              + (" --no-ship" if args.no_ship else "")
              + path_flags(args)
              + (f" --keep-shipped {' '.join(map(str, args.keep_shipped))}" if args.keep_shipped else "")
              + (f" {overrides}" if overrides else ""),
              *one_model_command(args, tasks[-1], table[tasks[-1]]["best_seed"]),
              "```", "", *mixed_protocols(args, protocols(timing)), *training_cpus(timing),
              f"- This report: {provenance()}.",
              "- Recipe: `conf/experiment/table1.yaml`; its deviations from the paper, what was tried and what these",
              "  results say: `docs/recipe.md`. Decision latency: `docs/benchmarks.md` (it names the model it timed).",
              f"- This report is made from the runs' records, `{shown(args.records)}/<k>tasks/seed<s>`: each run's training",
              "  summary and curves, the config it trained with and its evaluations (`--report-only` remakes it from them).",
              f"  The runs themselves (checkpoints, per-update logs, models), `{shown(args.runs)}/<k>tasks/seed<s>`, are not",
              "  in the repository. Curves of the best seeds: `curves_<k>tasks.png` beside this file.", ""]
    return "\n".join(lines)


def one_model_command(args, k: str, best_seed: int) -> list[str]:
    """The one-model command that gives a row's figures: the shipped model, or under ``--no-ship``
    (nothing shipped) the best seed's exported model (a planned seed may never have trained)."""
    if args.no_ship:
        comment, checkpoint = "# or, per run, from its exported model (--no-ship: nothing was shipped):", \
            f"{shown(args.runs)}/{k}tasks/seed{best_seed}/model.pt"
    else:
        kept = f", except {', '.join(map(str, args.keep_shipped))} tasks, kept from before" if args.keep_shipped else ""
        comment, checkpoint = ("# or, per task count, from a run's exported model (the shipped "
                               f"models/paper-<k>tasks.pt: the best seed{kept}):"), f"models/paper-{k}tasks.pt"
    return [comment, f"python -m wh_rl.evaluate checkpoint={checkpoint} replications={args.replications} seed={args.eval_seed}"]


def training_cpus(timing: dict[Run, RunTiming], names: dict[Run, str] | None = None) -> list[str]:
    """A line naming the CPUs the runs trained on (their ``train_summary.json``), each with its
    runs when there is more than one (by ``names``, how the report calls them, else their labels);
    runs from before the record are named as such."""
    cpus: dict[str, list[str]] = {}
    for r, t in timing.items():
        cpus.setdefault(t.cpu or "not recorded", []).append((names or {}).get(r, r.label))
    if len(cpus) == 1:
        return [f"- CPU the runs trained on: {next(iter(cpus))}."]
    return ["- CPUs the runs trained on: " + "; ".join(f"{cpu} ({', '.join(labels)})" for cpu, labels in cpus.items()) + "."]


def mixed_protocols(args, jobs: dict[tuple[str, int], int | None]) -> list[str]:
    """A note when the runs trained under different ``--jobs``: the command above would retrain a
    missing run under one, so say how each was trained and how to train them so. The literal
    preset's runs count apart from their task count's seeds (they may have shared the cores with
    another task count's)."""
    groups: dict = {}
    for (experiment, k), j in sorted(jobs.items(), key=lambda item: (item[0][0] == "paper", item[0][1])):
        groups.setdefault(j, {"table1": [], "paper": []})[experiment].append(k)
    if len(groups) < 2:
        return []

    def counts(ks: list[int]) -> str:
        return ", ".join(map(str, ks))

    trained = "; ".join(
        " and ".join(([f"{counts(g['table1'])} tasks"] if g["table1"] else [])
                     + ([f"the `experiment=paper` row at {counts(g['paper'])} tasks"] if g["paper"] else []))
        + (f" with `--jobs {j}`" if j else " with mixed or unrecorded threads") for j, g in groups.items())
    seeds, steps = " ".join(str(s) for s in args.seeds), []
    # a preset-only step comes last: its --tasks names seeds that an earlier step trained (finished runs are kept)
    for j, g in sorted(groups.items(), key=lambda item: not item[1]["table1"]):
        if j:
            steps.append(f"`--tasks {' '.join(map(str, g['table1'] or g['paper']))} --seeds {seeds} {budget_flags(args)} --jobs {j}"
                         + (f" --paper-preset {' '.join(map(str, g['paper']))}" if g["paper"] else "") + " --no-ship`")
    return [f"- Trained under different protocols (the threads column): {trained}. To train them so: "
            f"{', then '.join(steps)}, then the command above with `--no-train`."]
