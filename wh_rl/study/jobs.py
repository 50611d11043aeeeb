"""The runner the studies share: training runs as subprocesses (``python -m wh_rl.train ...``), a few at a
time, each with one torch thread where several share the cores, each one's output appended to its log. The
first failure stops the others (a training run saves its checkpoint on SIGTERM, so a rerun of the tool
resumes them) and ends the tool with one line naming the run and its log."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from wh_rl.common.build_info import CHECKOUT

POLL_SECONDS = 0.5


@dataclass(frozen=True)
class Job:
    """One command to run: ``label`` names it in messages; its output goes to ``log`` (appended)."""

    label: str
    command: list[str]
    log: Path


def run_jobs(tool: str, jobs: list[Job], workers: int) -> None:
    """Run every job, ``workers`` at a time (``OMP_NUM_THREADS=1`` each when more than one), from the
    checkout; on the first failure terminate the rest and exit with ``<tool>: <label> failed (exit N);
    see <log>``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"} if workers > 1 else None
    todo, running = list(jobs), []
    try:
        while todo or running:
            while todo and len(running) < workers:
                job = todo.pop(0)
                job.log.parent.mkdir(parents=True, exist_ok=True)
                print("+", shlex.join(job.command), flush=True)
                log = open(job.log, "a")
                running.append((job, log, subprocess.Popen(job.command, stdout=log, stderr=subprocess.STDOUT,
                                                           cwd=CHECKOUT, env=env)))
            time.sleep(POLL_SECONDS)
            for entry in [entry for entry in running if entry[2].poll() is not None]:
                running.remove(entry)
                job, log, process = entry
                log.close()
                if process.returncode:
                    sys.exit(f"{tool}: {job.label} failed (exit {process.returncode}); see {job.log}")
    finally:
        for _, log, process in running:
            process.terminate()  # it saves a checkpoint on SIGTERM: rerunning the tool resumes it
            process.wait()
            log.close()
