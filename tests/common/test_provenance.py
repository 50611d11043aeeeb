"""wh_rl.common.provenance: what a report says it was made with, and the paths it names."""

from __future__ import annotations

import datetime
import os
import platform
import re
from pathlib import Path

from wh_rl.common.build_info import CHECKOUT
from wh_rl.common.provenance import provenance, shown


def test_provenance_names_commit_date_machine_and_python():
    text = provenance()
    assert re.match(r"^Commit [0-9a-f]{7,}(-dirty)?, \d{4}-\d{2}-\d{2}; ", text) or text.startswith("Commit unknown")
    assert datetime.date.today().isoformat() in text and f"{os.cpu_count()} CPU cores" in text
    assert text.endswith(f"Python {platform.python_version()}") and platform.platform() in text


def test_shown_is_relative_to_the_checkout_inside_it():
    assert shown(CHECKOUT / "docs" / "results") == Path("docs/results")
    assert shown(Path("/elsewhere/out")) == Path("/elsewhere/out")
