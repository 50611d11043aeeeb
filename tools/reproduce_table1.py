"""Reproduce the paper's Table 1: train 2, 3 and 4 tasks for several seeds, evaluate, report.

1. ``python -m wh_rl.train experiment=table1 task_count=<k> seed=<s> train.max_frames=<f>``
   into ``<runs>/<k>tasks/seed<s>`` for every task count and seed (the budget: ``--frames``
   action steps or ``--minutes`` of wall time, by default the recipe's own), ``--jobs`` at a time
   (each its own process, one thread each; a finished run is kept, an interrupted one
   resumed); with ``--paper-preset`` also ``experiment=paper`` (the literal reading of the
   paper) at the same budget into ``<runs>/paper_preset/<k>tasks`` (first seed);
2. each run's greedy policy exported (``wh_rl.decision.export_model``) and evaluated with the
   Table 1 protocol (``python -m wh_rl.evaluate ... replications=10000 seed=<eval seed>``:
   every run on the same scenarios, the baselines beside it);
3. the best seed's model (within 0 ft) copied to ``<models>/paper-<k>tasks.pt`` and
   evaluated again on ``--check-replications`` for the test that the shipped models reproduce
   (``--no-ship`` leaves the shipped models and ``table1_check.json`` alone, ``--keep-shipped K``
   those of task count K: its entry in ``table1_check.json`` is carried over);
4. the time to accuracy of each run: the first greedy evaluation during training at or above
   the paper's within-0-ft figure (wall minutes and action steps).

Each evaluated run is recorded in ``<records>/<k>tasks/seed<s>`` (``<records>/paper_preset/<k>tasks``;
``--records`` defaults to ``<out>/runs``):
its training summary and curves, the config it trained with and its evaluations, a few hundred
kB to commit beside the report, which is made from the records alone. A recorded run counts as
finished and scored even when its run directory is gone (a new checkout), so a table can be
trained over several sessions. The best recorded seed of each task count, seeds recorded by
earlier invocations included, also keeps its exported ``model.pt`` (about 7 MB) in its record, and
no other seed does, so that a later checkout can still ship it (``keep_best_model``).

Then ``<out>/table1.json`` (per task count: the mean over seeds, ``seeds``, ``best_seed``, and
``paper_preset``), ``<out>/table1.md`` (seed mean, worst seed, paper, literal preset,
baselines, time to accuracy, commands, machine, commit, date) and the learning curves
``<out>/curves_<k>tasks.png`` of the best seeds.

    python tools/reproduce_table1.py --seeds 0 1 2 --paper-preset      # the whole table
    python tools/reproduce_table1.py --tasks 4 --seeds 0 --frames 2000000 optim.lr=5e-4
    python tools/reproduce_table1.py --tasks 4 --seeds 0 --minutes 30  # a wall-time budget instead
    python tools/reproduce_table1.py --seeds 0 1 2 --report-only       # rebuild the report from the records
    python tools/reproduce_table1.py --seeds 0 1 2 --no-train          # evaluate and report the finished runs

A report covers the runs that have been evaluated: a planned seed without one is left out of
the means and named as missing (``seeds_missing`` in ``table1.json``, a line in ``table1.md``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

from hydra.errors import HydraException  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from plot_curves import CurveError, plot_run, read_scalar, run_config  # noqa: E402
from provenance import provenance, shown  # noqa: E402

from wh_rl.atomic import atomic_output, write_text  # noqa: E402
from wh_rl.checkpoint import load_checkpoint  # noqa: E402
from wh_rl.cli import absolute_path, at_least_one, read_json  # noqa: E402
from wh_rl.config import ConfigError, EvaluateConfig, compose_config  # noqa: E402
from wh_rl.decision import export_model  # noqa: E402
from wh_rl.evaluate import PAPER_TABLE1, format_stat  # noqa: E402
from wh_rl.metrics import FT_THRESHOLDS  # noqa: E402

BASELINES = ("shortest_path", "rectilinear", "random")
FALLBACK_DIR = "evaluate_fallback"  # the best seed with `revisit_fallback=true`, reported apart from the greedy figure
STAT_FIELDS = ("no_selection", "mean_steps")
JOBS_BY_THREADS = {1: 2, 2: 1}  # train_all: one thread a run when two share the 2 cores, torch's default two alone


RECORD_FILES = ("train_summary.json", "logs/scalars/eval/*.csv", "logs/scalars/train/*.csv",
                "evaluate*/eval.json", "evaluate*/baselines.json")
"""What a run's record keeps of its directory (``write_record``), beside its model's config."""
RECORD_LEFT_OUT = ("logs/scalars/train/loss.csv", "logs/scalars/train/lr.csv")
"""Curves with a row per update (about 1.2 MB a run): left in the run directory."""


@dataclass(frozen=True)
class Run:
    """One training run of the reproduction: a task count, a seed and an experiment preset, trained
    in ``directory`` (checkpoints, full logs: not committed) and, once evaluated, kept in
    ``record`` (``write_record``: the small part a report needs, committed with it)."""

    task_count: int
    seed: int
    experiment: str
    directory: Path
    record: Path | None = None
    overrides: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return " ".join([self.experiment, f"{self.task_count} tasks", f"seed {self.seed}", *self.overrides])

    @property
    def results(self) -> Path:
        """Where its figures are read: its record if it has one, else the run directory."""
        return self.record or self.directory


def add_budget_arguments(parser: argparse.ArgumentParser) -> None:
    """``--frames`` and ``--minutes``: the training budget of every run."""
    parser.add_argument("--frames", type=int, default=None,
                        help="training budget per run in action steps (neither this nor --minutes: the recipe's own, "
                             "train.max_frames of conf/experiment/table1.yaml)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="training budget per run in wall minutes (with --frames: whichever ends the run first)")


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
    except (HydraException, ConfigError) as err:
        sys.exit(f"{tool}: {err}" + (f" ({err.__cause__})" if err.__cause__ else ""))
    if args.frames is None and args.minutes is None:
        args.frames, args.minutes = train.max_frames, train.max_minutes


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


def copy_atomically(source: Path, target: Path) -> None:
    """``target`` becomes a whole copy of ``source`` or stays as it was (a killed copy leaves no half model)."""
    with open(source, "rb") as stream, atomic_output(target, "wb") as out:
        shutil.copyfileobj(stream, out)


def budget_overrides(args) -> list[str]:
    """The budget as Hydra overrides: both keys set, so a preset's own budget never applies."""
    return [f"train.max_frames={'null' if args.frames is None else args.frames}",
            f"train.max_minutes={'null' if args.minutes is None else args.minutes}"]


def budget_flags(args) -> str:
    """The budget as this tool's options, for the commands a report prints."""
    return " ".join(([f"--frames {args.frames}"] if args.frames is not None else [])
                    + ([f"--minutes {args.minutes:g}"] if args.minutes is not None else []))


def budget_text(frames: int | None, minutes: float | None) -> str:
    """A budget in words: ``1,300,000 action steps``, ``30 minutes``, or both."""
    parts = ([f"{frames:,} action steps"] if frames is not None else []) + ([f"{minutes:g} minutes"] if minutes is not None else [])
    return " or ".join(parts) + (", whichever ended first" if len(parts) == 2 else "") if parts else "replications only"


def shipped_tasks(args) -> list[int]:
    """The task counts whose best seed replaces ``<models>/paper-<k>tasks.pt``."""
    return [] if args.no_ship else [k for k in args.tasks if k not in args.keep_shipped]


def planned_run(args, task_count: int, seed: int, experiment: str, name: str, overrides: tuple[str, ...] = ()) -> Run:
    """The run ``<runs>/<name>`` with its record ``<records>/<name>``."""
    return Run(task_count, seed, experiment, args.runs / name, args.records / name, overrides)


DEFAULT_PATHS = {"runs": ROOT / "runs" / "table1", "models": ROOT / "models", "out": ROOT / "docs" / "results"}
"""Where the runs, the shipped models and the report go unless ``--runs``, ``--models``, ``--out`` say."""


def add_path_arguments(parser: argparse.ArgumentParser, names: tuple[str, ...] = ("runs", "models", "out")) -> None:
    """``--runs``, ``--models``, ``--out`` (those of ``names``, defaults ``DEFAULT_PATHS``) and ``--records``
    (where the runs' records are kept, ``resolve_records``)."""
    for name in names:
        parser.add_argument(f"--{name}", type=absolute_path, default=DEFAULT_PATHS[name])
    parser.add_argument("--records", type=absolute_path, default=None,
                        help="the runs' records, committed beside the report (default: <out>/runs)")


def path_flags(args) -> str:
    """The path options that differ from their defaults: the report's command repeats them, since
    without them it would read the project's own runs and records and overwrite its own report."""
    defaults = {**DEFAULT_PATHS, "records": args.out / "runs"}
    return "".join(f" --{name} {shown(getattr(args, name))}" for name, default in defaults.items()
                   if name in vars(args) and getattr(args, name) != default)


def resolve_records(args) -> None:
    if args.records is None:
        args.records = args.out / "runs"


def planned_runs(args) -> list[Run]:
    runs = [planned_run(args, k, seed, "table1", f"{k}tasks/seed{seed}") for k in args.tasks for seed in args.seeds]
    runs += [planned_run(args, k, args.seeds[0], "paper", f"paper_preset/{k}tasks") for k in preset_tasks(args)]
    return runs


def preset_tasks(args) -> list[int]:
    """The task counts of the literal ``experiment=paper`` runs: ``--paper-preset`` alone means all."""
    if args.paper_preset is None:
        return []
    return args.paper_preset or list(args.tasks)


def train_command(args, run: Run) -> list[str]:
    if (run.directory / "checkpoint.pt").is_file():  # an interrupted run goes on from its checkpoint
        return [sys.executable, "-m", "wh_rl.train", f"resume={run.directory}", "train.progress=false"]
    return [sys.executable, "-m", "wh_rl.train", f"experiment={run.experiment}", f"task_count={run.task_count}",
            f"seed={run.seed}", *budget_overrides(args), "train.progress=false",
            f"hydra.run.dir={run.directory}", *args.overrides, *run.overrides]


def run(command: list[str], log: Path) -> None:
    """Run a wh_rl entry point, its output appended to ``log``; stop on failure."""
    print("+", shlex.join(command), flush=True)
    log.parent.mkdir(parents=True, exist_ok=True)  # a run directory gone with a checkout: its record still ships
    with open(log, "a") as stream:
        code = subprocess.call(command, stdout=stream, stderr=subprocess.STDOUT, cwd=ROOT)
    if code:
        sys.exit(f"reproduce_table1: {command[2]} failed (exit {code}); see {log}")


def finished(r: Run) -> bool:
    """Whether the run's training has ended: its checkpoint says so, or it is scored (its record
    outlives the run directory)."""
    checkpoint = r.directory / "checkpoint.pt"
    return scored(r) or (checkpoint.is_file() and bool(load_checkpoint(checkpoint).get("finished")))


def scored(r: Run) -> bool:
    """Whether the run has its Table 1 evaluation (in its record, if it has one)."""
    return (r.results / "evaluate" / "eval.json").is_file()


def write_record(r: Run, patterns: tuple[str, ...] = RECORD_FILES) -> None:
    """Copy what a report reads of the run directory into ``r.record`` (``patterns``: by default
    ``RECORD_FILES``, and the config its model trained with, after any resume, as ``config.yaml``)
    on top of the older record, whose other files stay (the best seed's ``model.pt``; everything,
    once the run directory is gone). A killed copy leaves the old record (for a moment as
    ``<record>.old``, which the next copy restores, or drops once the new record is in place) or the
    new one, never a mix."""
    if r.record is None:
        return
    partial = r.record.with_name(r.record.name + ".partial")
    old = r.record.with_name(r.record.name + ".old")
    if old.exists():
        if r.record.exists():
            shutil.rmtree(old)  # killed after the new record was in place: the old one is stale
        else:
            old.replace(r.record)
    shutil.rmtree(partial, ignore_errors=True)
    if r.record.exists():
        shutil.copytree(r.record, partial)
    else:
        partial.mkdir(parents=True)
    left_out = {r.directory / name for name in RECORD_LEFT_OUT}
    for pattern in patterns:
        for source in sorted(r.directory.glob(pattern)):
            if source not in left_out:
                target = partial / source.relative_to(r.directory)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(source, target)
    if (r.directory / "model.pt").is_file():
        OmegaConf.save(OmegaConf.create(load_checkpoint(r.directory / "model.pt")["config"]), partial / "config.yaml")
    if r.record.exists():
        r.record.replace(old)
    partial.replace(r.record)
    shutil.rmtree(old, ignore_errors=True)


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


def recorded_runs(args, k: int) -> list[Run]:
    """Every scored record of ``k`` tasks under ``<records>``, planned by this invocation or not."""
    seeds = [int(m.group(1)) for p in (args.records / f"{k}tasks").glob("seed*")
             if (m := re.fullmatch(r"seed(\d+)", p.name))]
    runs = [planned_run(args, k, seed, "table1", f"{k}tasks/seed{seed}") for seed in sorted(seeds)]
    return [r for r in runs if scored(r)]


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


def train_all(args, runs: list[Run]) -> None:
    """Train the unfinished runs, ``--jobs`` at a time, one thread each."""
    todo = [r for r in runs if not finished(r)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"} if args.jobs > 1 else None
    running: list[tuple[Run, subprocess.Popen]] = []
    while todo or running:
        while todo and len(running) < args.jobs:
            job = todo.pop(0)
            job.directory.mkdir(parents=True, exist_ok=True)
            command = train_command(args, job)
            print("+", shlex.join(command), flush=True)
            log = open(job.directory / "reproduce.log", "a")
            running.append((job, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)))
        job, proc = running[0]
        code = proc.wait()
        running.pop(0)
        if code:
            for _, other in running:
                other.terminate()  # they save a checkpoint on SIGTERM: rerunning resumes them
            sys.exit(f"reproduce_table1: training {job.label} failed (exit {code}); see {job.directory / 'reproduce.log'}")


def evaluate_command(model: Path, replications: int, seed: int, out: Path, *extra: str) -> list[str]:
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
            run(evaluate_command(model, replications, eval_seed, r.directory / "evaluate"), r.directory / "reproduce.log")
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
            run(evaluate_command(require_model(best, "the fallback's evaluation"), args.replications, args.eval_seed,
                                 best.directory / FALLBACK_DIR, "revisit_fallback=true"), best.directory / "reproduce.log")
        ship = k in shipped_tasks(args)
        if ship:
            shipped = args.models / f"paper-{k}tasks.pt"
            copy_atomically(require_model(best, f"shipping {shipped.name}"), shipped)
            run(evaluate_command(shipped, args.check_replications, args.eval_seed, best.directory / "evaluate_check"),
                best.directory / "reproduce.log")
        if fallback or ship:  # one record of both evaluations, beside the training the record already holds
            write_record(best, tuple(f"{name}/{file}" for name in (FALLBACK_DIR, "evaluate_check")
                                     for file in ("eval.json", "baselines.json")))


def evaluation(r: Run, tool: str = "reproduce_table1") -> dict:
    """The run's Table 1 figures (``evaluate/eval.json``); a one-line exit naming ``tool`` and the
    file when it cannot be read or holds no figures for the run's task count."""
    path = r.results / "evaluate" / "eval.json"
    scores = read_json(path, tool)
    figures = scores.get(str(r.task_count)) if isinstance(scores, dict) else None
    if not isinstance(figures, dict) or not {*map(str, FT_THRESHOLDS), *STAT_FIELDS, "replications", "blocks"} <= figures.keys():
        sys.exit(f"{tool}: {path}: no {r.task_count}-task figures")
    return figures


def train_summary(run_dir: Path, tool: str = "reproduce_table1") -> dict:
    """The run's ``train_summary.json``; a one-line exit naming ``tool`` and the file when it cannot
    be read or is not a ``wh_rl.train`` summary."""
    path = run_dir / "train_summary.json"
    summary = read_json(path, tool)
    progress = summary.get("progress") if isinstance(summary, dict) else None
    if not isinstance(progress, dict) or not {"updates", "frames"} <= progress.keys():
        sys.exit(f"{tool}: {path}: no 'progress' with 'updates' and 'frames': not a wh_rl.train summary")
    return summary


@dataclass(frozen=True)
class RunTiming:
    """A run's progress at its end, torch threads, the precision ``model.precision`` resolved
    to, the code commit and the CPU that trained it (``train_summary.json``; None for runs trained
    before it recorded them: one thread when it shared the machine's 2 cores with a second run
    (``--jobs 2``), two alone), the budget it
    trained to, and its first (``reached``, None if never) and best greedy evaluations during
    training against the paper's within-0-ft figure (``paper_timing``)."""

    progress: dict
    reached: dict | None
    best: dict
    threads: int | None
    precision: str | None
    commit: str | None
    cpu: str | None
    budget: str


def run_timing(r: Run, tool: str = "reproduce_table1") -> RunTiming:
    """From the run's record; a one-line exit naming ``tool`` and the file of it at fault."""
    summary = train_summary(r.record, tool)
    reached, best = paper_timing(training_evaluations(r.record, tool), r.task_count)
    train = checked_config(r.record, tool)["train"]  # the budget it trained to, after any resume
    return RunTiming(summary["progress"], reached, best, summary.get("threads"), summary.get("precision"),
                     summary.get("commit"), summary.get("cpu"), budget_text(train["max_frames"], train["max_minutes"]))


def protocols(timing: dict) -> dict[tuple[str, int], int | None]:
    """Per experiment and task count, the ``--jobs`` its runs trained with, read from their threads
    in ``report``'s timing (None when they differ or predate the record)."""
    jobs: dict[tuple[str, int], set] = {}
    for r, t in timing.items():
        jobs.setdefault((r.experiment, r.task_count), set()).add(JOBS_BY_THREADS.get(t.threads))
    return {key: next(iter(v)) if len(v) == 1 else None for key, v in jobs.items()}


def best_run(runs: list[Run], figures=evaluation) -> Run:
    """The run highest within 0 ft (the lowest seed on a tie); ``figures``: a run's Table 1 figures."""
    return max(runs, key=lambda r: (figures(r)["0"]["mean"], -r.seed))


def training_evaluations(run_dir: Path, tool: str) -> list[dict]:
    """The greedy evaluations made during training (``logs/scalars/eval``), in order: each one's
    ``within_0ft``, ``replications``, action steps (``frames``) and ``wall_minutes``; a one-line exit
    naming ``tool`` and the curve file at fault, or that the run made none."""
    scalars = run_dir / "logs" / "scalars" / "eval"
    try:
        steps, accuracy = read_scalar(scalars / "within_0ft.csv")
        _, frames = read_scalar(scalars / "frames.csv")
        _, wall = read_scalar(scalars / "wall_seconds.csv")
    except CurveError as err:
        sys.exit(f"{tool}: {err}")
    except OSError as err:
        sys.exit(f"{tool}: {err.filename}: {err.strerror}")
    evaluations = [{"within_0ft": value, "replications": replications, "frames": int(frame), "wall_minutes": seconds / 60}
                   for replications, value, frame, seconds in zip(steps, accuracy, frames, wall)]
    if not evaluations:
        sys.exit(f"{tool}: {scalars / 'within_0ft.csv'}: no greedy evaluation during training")
    return evaluations


def checked_config(run_dir: Path, tool: str) -> dict:
    """``run_config``, or a one-line exit naming ``tool`` and the config file at fault."""
    try:
        return run_config(run_dir)
    except CurveError as err:
        sys.exit(f"{tool}: {err}")


def paper_timing(evaluations: list[dict], task_count: int) -> tuple[dict | None, dict]:
    """Of a run's ``training_evaluations``, the first at or above the paper's within-0-ft figure for
    ``task_count`` (None if none), and the best one."""
    target = PAPER_TABLE1[str(task_count)]["0"][0]
    reached = next((e for e in evaluations if e["within_0ft"] >= target), None)
    return reached, max(evaluations, key=lambda e: e["within_0ft"])


def minutes_to_paper(reached: dict | None) -> float | None:
    """The wall minutes of ``paper_timing``'s first evaluation at the paper's figure."""
    return round(reached["wall_minutes"], 2) if reached else None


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


def report(args) -> None:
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


def markdown(args, table: dict, baselines: dict, timing: dict) -> str:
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
                  "next-best move on the pathway instead of the greedy one (`wh_rl.rollouts.next_best_move`), so a",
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds (Table 1 goal: 0 1 2)")
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the evaluation scenarios (the same for every run)")
    add_budget_arguments(parser)
    parser.add_argument("--jobs", type=at_least_one, default=1, help="training runs at a time (2 cores here: at most 2)")
    parser.add_argument("--paper-preset", type=int, nargs="*", metavar="K",
                        help="also train experiment=paper (the literal reading) at the same budget, first seed, "
                             "for these task counts (none given: every --tasks)")
    parser.add_argument("--replications", type=int, default=10_000, help="evaluation replications (Table 1: 10,000)")
    parser.add_argument("--check-replications", type=int, default=500,
                        help="replications of the small evaluation that tests reproduce from the shipped models")
    add_path_arguments(parser)
    parser.add_argument("--report-only", action="store_true", help="skip training and evaluation (the report from the records)")
    parser.add_argument("--no-train", action="store_true",
                        help="skip training: evaluate the finished runs and report them (missing seeds are named)")
    parser.add_argument("--no-ship", action="store_true",
                        help="leave <models> and table1_check.json as they are (runs that should not replace the shipped models)")
    parser.add_argument("--keep-shipped", type=int, nargs="+", default=[], metavar="K",
                        help="task counts whose shipped model stays (a better one than this table's best seed)")
    parser.add_argument("overrides", nargs="*",
                        help="Hydra overrides for every run (the recipe itself lives in conf/experiment/table1.yaml), "
                             "e.g. layout=small train.replications=120 for a toy run")
    args = parser.parse_args()
    check_task_counts("reproduce_table1", {"--tasks": args.tasks, "--paper-preset": args.paper_preset or [],
                                           "--keep-shipped": args.keep_shipped})
    check_replications("reproduce_table1", {"--replications": args.replications,
                                            "--check-replications": args.check_replications})
    resolve_budget(args, "reproduce_table1")
    resolve_records(args)
    if not args.report_only:
        args.models.mkdir(parents=True, exist_ok=True)
        runs = planned_runs(args)
        if not args.no_train:
            train_all(args, runs)
        evaluate_all(args, [r for r in runs if finished(r)])
    report(args)


if __name__ == "__main__":
    main()
