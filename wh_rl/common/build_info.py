"""What a run was made with, kept in its ``train_summary.json``: the code's commit and the CPU.
A report made later, at another commit or on another machine, names these for each run instead of
its own."""

from __future__ import annotations

import subprocess
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[2]
"""The folder above the package: a git checkout when ``wh_rl`` runs from one (editable or ``PYTHONPATH``)."""

NOT_CODE = (":(exclude)docs", ":(exclude)*.md")
"""Git pathspecs of what a changed file there does not make the code dirty."""


def code_commit(checkout: Path = CHECKOUT) -> str | None:
    """The short hash of ``checkout``'s HEAD, with ``-dirty`` when a tracked file of the code differs
    from it (not ``docs/`` or a markdown file: the reports a tool writes there while it runs); None
    when ``wh_rl`` does not run from a git checkout (an installed wheel) or git is missing."""
    if not (checkout / ".git").exists():  # a wheel in a venv inside some checkout must not take its HEAD
        return None

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=checkout, capture_output=True, text=True, check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        changed = git("status", "--porcelain", "--untracked-files=no", "--", ".", *NOT_CODE)
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("-dirty" if changed else "")


def cpuinfo_value(key: str, cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """The value of the first ``key : value`` line of Linux's ``/proc/cpuinfo`` (None elsewhere)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name.strip() == key:
            return value.strip()
    return None


def cpu_name(cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """The CPU's model name (``Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz``); None where unknown."""
    return cpuinfo_value("model name", cpuinfo)
