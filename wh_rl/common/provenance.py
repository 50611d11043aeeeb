"""Where a report's numbers were made: commit, date, machine; and the paths it names, from the
checkout's root (for the markdown reports of the tools and of ``wh_rl.study.table1_report``)."""

from __future__ import annotations

import datetime
import os
import platform
from pathlib import Path

from wh_rl.common.build_info import CHECKOUT, code_commit, cpu_name


def provenance() -> str:
    """``Commit <short hash>[-dirty], <date>; <platform>, <CPU model>, <n> CPU cores, Python <version>``."""
    return (f"Commit {code_commit(CHECKOUT)}, {datetime.date.today().isoformat()}; {platform.platform()}, "
            f"{cpu_name() or 'CPU model unknown'}, {os.cpu_count()} CPU cores, Python {platform.python_version()}")


def shown(path: Path) -> Path:
    """A path as a report names it: relative to the checkout when inside it."""
    return path.relative_to(CHECKOUT) if path.is_relative_to(CHECKOUT) else path
