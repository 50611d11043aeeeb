"""The Table 1 protocol over several training runs (``tools/reproduce_table1.py``, and
``tools/ablate_recipe.py`` for its levers): the options they share (budget, paths, checks made
before anything trains), the runs they plan, the training jobs (``--jobs`` at a time, each its own
process), each run's export and Table 1 evaluation, and the best seed shipped with its check.
``args`` is the tool's parsed command line. The report: ``wh_rl.study.table1_report``."""

from __future__ import annotations

import argparse
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from hydra.errors import HydraException

from wh_rl.common.atomic import atomic_output
from wh_rl.common.build_info import CHECKOUT
from wh_rl.common.cli import absolute_path
from wh_rl.common.errors import UserError
from wh_rl.common.provenance import shown
from wh_rl.config import ConfigError, EvaluateConfig, compose_config
from wh_rl.learner.evaluation import PAPER_TABLE1
from wh_rl.learner.policy import export_model
from wh_rl.study.jobs import Job, run_jobs
from wh_rl.study.records import Run, best_run, finished, scored, write_record

FALLBACK_DIR = "evaluate_fallback"  # the best seed with `revisit_fallback=true`, reported apart from the greedy figure

DEFAULT_PATHS = {"runs": CHECKOUT / "runs" / "table1", "models": CHECKOUT / "models",
                 "out": CHECKOUT / "docs" / "results"}
"""Where the runs, the shipped models and the report go unless ``--runs``, ``--models``, ``--out`` say."""


def add_budget_arguments(parser: argparse.ArgumentParser) -> None:
    """``--frames`` and ``--minutes``: the training budget of every run."""
    parser.add_argument("--frames", type=int, default=None,
                        help="training budget per run in action steps (neither this nor --minutes: the recipe's own, "
                             "train.max_frames of conf/experiment/table1.yaml)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="training budget per run in wall minutes (with --frames: whichever ends the run first)")


def add_path_arguments(parser: argparse.ArgumentParser, names: tuple[str, ...] = ("runs", "models", "out")) -> None:
    """``--runs``, ``--models``, ``--out`` (those of ``names``, defaults ``DEFAULT_PATHS``) and ``--records``
    (where the runs' records are kept, ``resolve_records``)."""
    for name in names:
        parser.add_argument(f"--{name}", type=absolute_path, default=DEFAULT_PATHS[name])
    parser.add_argument("--records", type=absolute_path, default=None,
                        help="the runs' records, committed beside the report (default: <out>/runs)")


def resolve_budget(args, tool: str) -> None:
    """Check ``--frames`` / ``--minutes`` and the command's overrides (composed with ``experiment=table1``:
    a bad one is one message before anything trains); with neither flag, take the recipe's budget, so
    that every run, the literal preset included, trains to the same one and the report's command names it."""
    if args.frames is not None and args.frames < 1:
        sys.exit(f"{tool}: --frames {args.frames}: must be at least 1")
    if args.minutes is not None and args.minutes <= 0:
        sys.exit(f"{tool}: --minutes {args.minutes:g}: must be positive")
    try:
        train = compose_config(["experiment=table1", *args.overrides]).train
    except (UserError, HydraException) as err:
        sys.exit(f"{tool}: {err}" + (f" ({err.__cause__})" if err.__cause__ else ""))
    if args.frames is None and args.minutes is None:
        args.frames, args.minutes = train.max_frames, train.max_minutes


def resolve_records(args) -> None:
    """``--records`` left out: the records go beside the report, ``<out>/runs``."""
    if args.records is None:
        args.records = args.out / "runs"


def check_replications(tool: str, counts: dict[str, int]) -> None:
    """Refuse, before anything trains rather than at the first evaluation, a count that
    ``wh_rl.evaluate``'s own config check (``EvaluateConfig``: whole blocks of ``block_size``) would."""
    for flag, count in counts.items():
        try:
            EvaluateConfig(replications=count)
        except ConfigError:
            block = EvaluateConfig().block_size
            sys.exit(f"{tool}: {flag} {count}: must be a positive multiple of {block} (evaluations run in blocks of {block})")


def check_task_counts(tool: str, counts: dict[str, list[int]]) -> None:
    """Each flag's task counts must be Table 1's (2, 3, 4): the report looks up the paper's figures by them."""
    for flag, ks in counts.items():
        bad = [k for k in ks if str(k) not in PAPER_TABLE1]
        if bad:
            sys.exit(f"{tool}: {flag} {bad}: the paper's Table 1 has 2, 3 and 4 tasks only")


def budget_overrides(args) -> list[str]:
    """The budget as Hydra overrides: both keys set, so a preset's own budget never applies."""
    return [f"train.max_frames={'null' if args.frames is None else args.frames}",
            f"train.max_minutes={'null' if args.minutes is None else args.minutes}"]


def budget_flags(args) -> str:
    """The budget as this tool's options, for the commands a report prints."""
    return " ".join(([f"--frames {args.frames}"] if args.frames is not None else [])
                    + ([f"--minutes {args.minutes:g}"] if args.minutes is not None else []))


def path_flags(args) -> str:
    """The path options that differ from their defaults: the report's command repeats them, since
    without them it would read the project's own runs and records and overwrite its own report."""
    defaults = {**DEFAULT_PATHS, "records": args.out / "runs"}
    return "".join(f" --{name} {shown(getattr(args, name))}" for name, default in defaults.items()
                   if name in vars(args) and getattr(args, name) != default)


def preset_tasks(args) -> list[int]:
    """The task counts of the literal ``experiment=paper`` runs: ``--paper-preset`` alone means all."""
    if args.paper_preset is None:
        return []
    return args.paper_preset or list(args.tasks)


def shipped_tasks(args) -> list[int]:
    """The task counts whose best seed replaces ``<models>/paper-<k>tasks.pt``."""
    return [] if args.no_ship else [k for k in args.tasks if k not in args.keep_shipped]


def planned_run(args, task_count: int, seed: int, experiment: str, name: str, overrides: tuple[str, ...] = ()) -> Run:
    """The run ``<runs>/<name>`` with its record ``<records>/<name>``."""
    return Run(task_count, seed, experiment, args.runs / name, args.records / name, overrides)


def planned_runs(args) -> list[Run]:
    """Every ``--tasks`` by every ``--seeds``, then the literal preset's runs (first seed)."""
    runs = [planned_run(args, k, seed, "table1", f"{k}tasks/seed{seed}") for k in args.tasks for seed in args.seeds]
    runs += [planned_run(args, k, args.seeds[0], "paper", f"paper_preset/{k}tasks") for k in preset_tasks(args)]
    return runs


def recorded_runs(args, k: int) -> list[Run]:
    """Every scored record of ``k`` tasks under ``<records>``, planned by this invocation or not."""
    seeds = [int(m.group(1)) for p in (args.records / f"{k}tasks").glob("seed*")
             if (m := re.fullmatch(r"seed(\d+)", p.name))]
    runs = [planned_run(args, k, seed, "table1", f"{k}tasks/seed{seed}") for seed in sorted(seeds)]
    return [r for r in runs if scored(r)]


def train_command(args, run: Run) -> list[str]:
    """``python -m wh_rl.train`` for ``run`` at the budget and overrides of ``args``, or resuming it."""
    if (run.directory / "checkpoint.pt").is_file():  # an interrupted run goes on from its checkpoint
        return [sys.executable, "-m", "wh_rl.train", f"resume={run.directory}", "train.progress=false"]
    return [sys.executable, "-m", "wh_rl.train", f"experiment={run.experiment}", f"task_count={run.task_count}",
            f"seed={run.seed}", *budget_overrides(args), "train.progress=false",
            f"hydra.run.dir={run.directory}", *args.overrides, *run.overrides]


def train_all(args, runs: list[Run]) -> None:
    """Train the unfinished runs, ``--jobs`` at a time (``wh_rl.study.jobs``)."""
    todo = [r for r in runs if not finished(r)]
    run_jobs("reproduce_table1", [Job(f"training {r.label}", train_command(args, r), r.directory / "reproduce.log")
                                  for r in todo], args.jobs)


def run_logged(command: list[str], log: Path) -> None:
    """Run a wh_rl entry point, its output appended to ``log``; stop on failure."""
    print("+", shlex.join(command), flush=True)
    log.parent.mkdir(parents=True, exist_ok=True)  # a run directory gone with a checkout: its record still ships
    with open(log, "a") as stream:
        code = subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT, cwd=CHECKOUT)
    if code:
        sys.exit(f"reproduce_table1: {command[2]} failed (exit {code}); see {log}")


def evaluate_command(model: Path, replications: int, seed: int, out: Path, *extra: str) -> list[str]:
    """``python -m wh_rl.evaluate`` of ``model`` into ``out``, with ``extra`` overrides."""
    return [sys.executable, "-m", "wh_rl.evaluate", f"checkpoint={model}", f"replications={replications}",
            f"seed={seed}", f"hydra.run.dir={out}", *extra]


def evaluate_runs(runs: list[Run], replications: int, eval_seed: int) -> None:
    """Each run's greedy policy exported to ``model.pt`` and scored with the Table 1 protocol
    (the same scenarios for all) into ``<run>/evaluate``, then recorded; a run already scored is kept."""
    for r in runs:
        if scored(r):
            continue
        if not (r.directory / "evaluate" / "eval.json").is_file():
            model = export_model(r.directory, r.directory / "model.pt")
            run_logged(evaluate_command(model, replications, eval_seed, r.directory / "evaluate"),
                       r.directory / "reproduce.log")
        write_record(r)


def evaluate_all(args, runs: list[Run]) -> None:
    """The Table 1 protocol on every run, then the best seed of each task count exported to
    ``<models>`` with its check evaluation."""
    evaluate_runs(runs, args.replications, args.eval_seed)
    for k in args.tasks:
        keep_best_model(args, k)
        candidates = [r for r in runs if r.task_count == k and r.experiment == "table1"]
        if not candidates:
            continue  # nothing trained for k yet: the report names it
        best = best_run(candidates)
        fallback = not (best.results / FALLBACK_DIR / "eval.json").is_file()  # the evaluation-time fallback's own row
        if fallback:
            model = require_model(best, "the fallback's evaluation")
            run_logged(evaluate_command(model, args.replications, args.eval_seed, best.directory / FALLBACK_DIR,
                                        "revisit_fallback=true"), best.directory / "reproduce.log")
        ship = k in shipped_tasks(args)
        if ship:
            shipped = args.models / f"paper-{k}tasks.pt"
            copy_atomically(require_model(best, f"shipping {shipped.name}"), shipped)
            run_logged(evaluate_command(shipped, args.check_replications, args.eval_seed, best.directory / "evaluate_check"),
                       best.directory / "reproduce.log")
        if fallback or ship:  # one record of both evaluations, beside the training the record already holds
            write_record(best, tuple(f"{name}/{file}" for name in (FALLBACK_DIR, "evaluate_check")
                                     for file in ("eval.json", "baselines.json")))


def require_model(r: Run, purpose: str) -> Path:
    """The run's exported model, from its directory or else its record; a clear exit when neither has it."""
    model = r.directory / "model.pt"
    if model.is_file():
        return model
    if r.record is not None and (r.record / "model.pt").is_file():
        return r.record / "model.pt"
    sys.exit(f"reproduce_table1: {purpose} needs {model}, but only the record {r.record} of {r.label} is left "
             "(the run directory is gone, and the record keeps no model): retrain it, or leave its task count out "
             "(--no-ship, --keep-shipped K)")


def keep_best_model(args, k: int) -> None:
    """The best recorded seed of ``k`` tasks keeps its ``model.pt`` in its record, and no other
    record does: run directories do not outlive a checkout, and shipping the best seed needs its
    model. A best seed whose model is gone with its run directory is named, and nothing is removed."""
    recorded = recorded_runs(args, k)
    if not recorded:
        return
    best = best_run(recorded)
    kept = best.record / "model.pt"
    if not kept.is_file():
        source = best.directory / "model.pt"
        if not source.is_file():
            print(f"reproduce_table1: the best {k}-task seed, {best.seed}, has no model.pt in {best.directory} or its "
                  f"record {best.record}: shipping it needs it retrained", file=sys.stderr)
            return
        copy_atomically(source, kept)
    for other in recorded:
        if other != best:
            (other.record / "model.pt").unlink(missing_ok=True)


def copy_atomically(source: Path, target: Path) -> None:
    """``target`` becomes a whole copy of ``source`` or stays as it was (a killed copy leaves no half model)."""
    with open(source, "rb") as stream, atomic_output(target, "wb") as out:
        shutil.copyfileobj(stream, out)
