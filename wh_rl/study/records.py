"""A training run of a study (Table 1, an ablation, probes side by side) and its record: the small
part of its directory that a report reads (training summary, curves, config, evaluations), kept
apart so that reports can be remade in a checkout without the run directories; and the figures a
report takes from it, each read with a one-line exit naming the tool and the file at fault."""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from wh_rl.common.cli import read_json
from wh_rl.learner.checkpoint import load_checkpoint
from wh_rl.learner.evaluation import PAPER_TABLE1
from wh_rl.study.curves import CurveError, read_scalar, run_config
from wh_rl.warehouse.metrics import FT_THRESHOLDS

STAT_FIELDS = ("no_selection", "mean_steps")  # an evaluation's figures beside its within-X-ft cells

RECORD_FILES = ("train_summary.json", "logs/scalars/eval/*.csv", "logs/scalars/train/*.csv",
                "evaluate*/eval.json", "evaluate*/baselines.json")
"""What a run's record keeps of its directory (``write_record``), beside its model's config."""

RECORD_LEFT_OUT = ("logs/scalars/train/loss.csv", "logs/scalars/train/lr.csv")
"""Curves with a row per update (about 1.2 MB a run): left in the run directory."""


@dataclass(frozen=True)
class Run:
    """One training run of a study: a task count, a seed and an experiment preset, trained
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


def best_run(runs: list[Run], figures=evaluation) -> Run:
    """The run highest within 0 ft (the lowest seed on a tie); ``figures``: a run's Table 1 figures."""
    return max(runs, key=lambda r: (figures(r)["0"]["mean"], -r.seed))


def budget_text(frames: int | None, minutes: float | None) -> str:
    """A budget in words: ``1,300,000 action steps``, ``30 minutes``, or both."""
    parts = ([f"{frames:,} action steps"] if frames is not None else []) + ([f"{minutes:g} minutes"] if minutes is not None else [])
    return " or ".join(parts) + (", whichever ended first" if len(parts) == 2 else "") if parts else "replications only"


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
