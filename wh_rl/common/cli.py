"""How the command-line entry points end on a user's mistake: one message on stderr, no traceback.
The Hydra ones (``wh_rl.train``, ``wh_rl.evaluate``, ``wh_rl.simulate``) exit 1 and, in a sweep
(``-m``), let the sweep's other jobs still run, end it with one line naming the jobs that failed
(``SweepFailures``), and leave no output folder behind that holds only what Hydra wrote before the
job ran; the argparse ones refuse a count below one at parsing and exit 1 naming
the file when a JSON input is missing or damaged. Also where a resumed training run's Hydra job log
goes (``move_job_log_to``: into the run it resumes, leaving no new output folder)."""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
from pathlib import Path
from typing import Any, NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode


class JobFailed(CompactHydraException):
    """One sweep job's error. Hydra's launchers keep running the other jobs after an exception (but
    not after ``SystemExit``), then raise the first failed job's and exit 1; a compact exception is
    printed as its message alone."""


def fail(message: str) -> NoReturn:
    """End this run with ``message``: ``sys.exit`` in a single run; in a sweep job, print it now (a
    long sweep shows each failure when it happens) and raise ``JobFailed`` so the sweep goes on.
    Either way the job's output folder goes if the job wrote nothing into it (``discard_untouched_output``)."""
    if HydraConfig.initialized():
        discard_untouched_output()
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            print(message, file=sys.stderr, flush=True)
            raise JobFailed(message)
    sys.exit(message)


def discard_untouched_output() -> None:
    """Remove this Hydra job's output folder if it holds only what Hydra writes before the job runs (its
    ``.hydra/`` and the job's log), and the folders above it that this leaves empty, up to the working
    directory: a run refused for a user's mistake (``task_count=400``) leaves nothing behind. A folder
    holding anything else (a checkpoint, a trace, a file of the user's) is kept whole."""
    hydra = HydraConfig.get()
    remove_if_only(Path(hydra.runtime.output_dir), {hydra.output_subdir, f"{hydra.job.name}.log"})


def remove_if_only(folder: Path, names: set[str]) -> None:
    """Remove ``folder`` if it holds nothing but entries named in ``names``, and the folders above it
    that this leaves empty, up to the working directory."""
    folder = folder.resolve()
    if not folder.is_dir() or any(entry.name not in names for entry in folder.iterdir()):
        return
    shutil.rmtree(folder)
    cwd = Path.cwd()
    for parent in folder.parents:
        if cwd not in parent.parents or any(parent.iterdir()):
            break
        parent.rmdir()


class SweepFailures(Callback):
    """Ends a sweep whose jobs ``fail``ed on a user's mistake with one line and exit 1, once every job
    has run. Without it Hydra ends the sweep by printing the first failure again with a hint to set
    HYDRA_FULL_ERROR for a stack trace a user's mistake does not have, and keeps the sweep folder
    when it holds only its ``multirun.yaml`` (every job failed); this callback removes that folder.
    It acts only where the jobs run in the sweep's own process (the default launcher): a launcher
    that runs them elsewhere keeps Hydra's ending, which still exits 1."""

    def __init__(self) -> None:
        self.sweep_pid: int | None = None
        self.jobs = 0
        self.failed: list[tuple[int, JobFailed]] = []  # each failed job's number and error

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        self.sweep_pid = os.getpid()

    def on_job_end(self, config: Any, job_return: JobReturn, **kwargs: Any) -> None:
        if os.getpid() != self.sweep_pid:
            return
        self.jobs += 1
        error = job_return._return_value  # the job's exception; the public property would raise it
        if job_return.status == JobStatus.FAILED and isinstance(error, JobFailed):
            self.failed.append((job_return.hydra_cfg.hydra.job.num, error))
            job_return.status, job_return.return_value = JobStatus.COMPLETED, None  # reported at the sweep's end

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        if not self.failed:
            return
        remove_if_only(Path(config.hydra.sweep.dir), {"multirun.yaml"})
        tool = str(self.failed[0][1]).split(":", 1)[0]
        jobs = ", ".join(f"#{n}" for n, _ in self.failed)
        sys.exit(f"{tool}: {len(self.failed)} of {self.jobs} sweep jobs failed ({jobs}); each error is above")


def move_job_log_to(run_dir: Path) -> None:
    """A resumed run keeps to the run directory it resumes: Hydra's log for this job goes on in that
    directory's log (what it holds so far appended there), and the output folder Hydra made for the
    command is removed when that leaves it holding only Hydra's own files (``discard_untouched_output``)."""
    hydra = HydraConfig.get()
    output = Path(hydra.runtime.output_dir).resolve()
    if output == run_dir.resolve():
        return
    target = run_dir / f"{hydra.job.name}.log"
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).parent == output:
            handler.close()
            with open(target, "a", encoding="utf-8") as log:
                log.write(Path(handler.baseFilename).read_text(encoding="utf-8"))
            moved = logging.FileHandler(target, encoding="utf-8")
            moved.setLevel(handler.level)
            moved.setFormatter(handler.formatter)
            root.removeHandler(handler)
            root.addHandler(moved)
    discard_untouched_output()


def at_least_one(text: str) -> int:
    """An argparse ``type`` for a count of things to make or play (maps, replications, decisions):
    a whole number of at least 1, refused by argparse's one-line usage error otherwise."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    return value


def absolute_path(text: str) -> Path:
    """An argparse ``type`` for a path that a tool hands to the jobs it starts: made absolute from the
    caller's working directory at parsing, since the jobs run from the repository root."""
    return Path(text).resolve()


def read_json(path: Path, tool: str, missing: str = "") -> object:
    """A JSON file a tool reads, or a one-line exit naming ``tool`` and ``path`` when the file is
    missing, unreadable or not JSON; ``missing`` says what to do when it is not there."""
    try:
        return json.loads(path.read_text())
    except OSError as err:
        sys.exit(f"{tool}: {path}: {err.strerror}" + (f": {missing}" if missing else ""))
    except ValueError as err:  # JSONDecodeError, UnicodeDecodeError
        sys.exit(f"{tool}: {path}: not readable JSON ({type(err).__name__}: {err})")
