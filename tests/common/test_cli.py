"""wh_rl.common.cli: the argparse types and the JSON reader of the tools, each fault one line."""

from __future__ import annotations

import argparse

import pytest

from wh_rl.common.cli import absolute_path, at_least_one, read_json


def test_at_least_one():
    assert at_least_one("3") == 3
    for text, message in (("0", "0: must be at least 1"), ("x", "'x' is not a whole number")):
        with pytest.raises(argparse.ArgumentTypeError, match=f"^{message}$"):
            at_least_one(text)


def test_absolute_path_is_made_from_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert absolute_path("runs/a") == tmp_path / "runs" / "a" and absolute_path("runs/a").is_absolute()


def test_read_json_names_the_tool_and_file(tmp_path):
    (tmp_path / "ok.json").write_text('{"a": 1}')
    assert read_json(tmp_path / "ok.json", "tool") == {"a": 1}
    with pytest.raises(SystemExit) as missing:
        read_json(tmp_path / "gone.json", "tool", "train the row first")
    assert str(missing.value.code) == f"tool: {tmp_path / 'gone.json'}: No such file or directory: train the row first"
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SystemExit) as bad:
        read_json(tmp_path / "bad.json", "tool")
    assert str(bad.value.code).startswith(f"tool: {tmp_path / 'bad.json'}: not readable JSON (JSONDecodeError: ")
