"""wh_rl.common.errors: every user-facing error is a UserError and keeps its builtin base, and the
entry points catch that one type (no tuple of error classes written out per entry point)."""

from __future__ import annotations

from pathlib import Path

import pytest

from wh_rl.common.errors import UserError
from wh_rl.config.checks import ConfigError
from wh_rl.config.fleet import ShiftError
from wh_rl.learner.checkpoint import CheckpointError
from wh_rl.study.curves import CurveError
from wh_rl.traces.live import LiveError
from wh_rl.traces.reader import TraceError
from wh_rl.warehouse.layout import LayoutError

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("error, builtin", [(ConfigError, ValueError), (ShiftError, ValueError),
                                            (LayoutError, ValueError), (CheckpointError, ValueError),
                                            (TraceError, ValueError), (CurveError, ValueError),
                                            (LiveError, RuntimeError)])
def test_every_user_error_is_one_family_and_keeps_its_builtin_base(error, builtin):
    assert issubclass(error, UserError) and issubclass(error, builtin)
    with pytest.raises(UserError, match="^shift.vehicles=0: must be at least 1$"):
        raise error("shift.vehicles=0: must be at least 1")


@pytest.mark.parametrize("entry", ["train", "evaluate", "simulate", "train_dispatch", "replay", "generate"])
def test_each_entry_point_catches_user_error_alone(entry):
    source = (ROOT / "wh_rl" / f"{entry}.py").read_text()
    assert "except UserError as err" in source or "except (UserError, " in source
    for name in ("ConfigError", "LayoutError", "CheckpointError", "ShiftError", "LiveError", "TraceError"):
        assert f"except ({name}" not in source and f", {name})" not in source
