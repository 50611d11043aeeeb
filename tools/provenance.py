"""Where a report's numbers were made: commit, date, machine; and the paths it names, from the
repository's root (for the tools' markdown reports)."""

from __future__ import annotations

import datetime
import os
import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def provenance() -> str:
    """``Commit <short hash>, <date>; <platform>, <n> CPU cores, Python <version>``."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    return (f"Commit {commit}, {datetime.date.today().isoformat()}; {platform.platform()}, "
            f"{os.cpu_count()} CPU cores, Python {platform.python_version()}")


def shown(path: Path) -> Path:
    """A path as a report names it: relative to the repository when inside it."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
