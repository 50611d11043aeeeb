"""Where a report's numbers were made: commit, date, machine; and the paths it names, from the
repository's root (for the tools' markdown reports)."""

from __future__ import annotations

import datetime
import os
import platform
from pathlib import Path

from wh_rl.build_info import code_commit, cpu_name

ROOT = Path(__file__).resolve().parents[1]


def provenance() -> str:
    """``Commit <short hash>[-dirty], <date>; <platform>, <CPU model>, <n> CPU cores, Python <version>``."""
    return (f"Commit {code_commit(ROOT)}, {datetime.date.today().isoformat()}; {platform.platform()}, "
            f"{cpu_name() or 'CPU model unknown'}, {os.cpu_count()} CPU cores, Python {platform.python_version()}")


def shown(path: Path) -> Path:
    """A path as a report names it: relative to the repository when inside it."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
