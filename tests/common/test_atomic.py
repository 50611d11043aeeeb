"""wh_rl.common.atomic: an output file appears whole or not at all, with open()'s permissions."""

from __future__ import annotations

import os

import pytest

from wh_rl.common.atomic import atomic_output, write_text


def test_a_finished_write_replaces_the_file_whole(tmp_path):
    target = tmp_path / "deep" / "report.md"
    assert write_text(target, "first\n") == target and target.read_text() == "first\n"
    with atomic_output(target, "wb") as stream:
        stream.write(b"second\n")
        assert target.read_text() == "first\n"  # the old file stays until the new one is complete
    assert target.read_bytes() == b"second\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.md"]  # no temp file left
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_an_interrupted_write_leaves_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "shift.json"
    target.write_text("kept")
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(target) as stream:
            stream.write("half")
            raise KeyboardInterrupt
    assert target.read_text() == "kept" and [p.name for p in tmp_path.iterdir()] == ["shift.json"]
