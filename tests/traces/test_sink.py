"""wh_rl.traces.sink and wh_rl.traces.signals: a trace file appears under its name only when closed, with its
metadata and end record; a signal that arrives while a record is written waits for the record's end."""

from __future__ import annotations

import signal

import pytest
from mcap.reader import make_reader

from wh_rl.traces.signals import _HeldSignals
from wh_rl.traces.sink import TraceSink, end_status
from wh_rl.traces.spec import END_RECORD, PARTIAL_SUFFIX

SCHEMA = {"type": "object", "properties": {"value": {"type": "integer"}}}


def test_the_file_is_partial_until_closed_and_holds_the_records(tmp_path):
    path = tmp_path / "t" / "trace.mcap"
    sink = TraceSink(path, {"/wh_rl/test": SCHEMA}, {"wh_rl.run": {"who": "test"}})
    sink.log("/wh_rl/test", '{"value": 1}', 5)
    sink.log("/wh_rl/test", '{"value": 2}', 9)
    assert not path.exists() and (tmp_path / "t" / f"trace.mcap{PARTIAL_SUFFIX}").exists()
    sink.close({"status": end_status(None)})
    assert path.exists() and not (tmp_path / "t" / f"trace.mcap{PARTIAL_SUFFIX}").exists()
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        messages = [(channel.topic, message.log_time, message.data) for _, channel, message in reader.iter_messages()]
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert messages == [("/wh_rl/test", 5, b'{"value": 1}'), ("/wh_rl/test", 9, b'{"value": 2}')]
    assert metadata == {"wh_rl.run": {"who": "test"}, END_RECORD: {"status": "complete"}}


def test_the_end_status_names_how_the_writing_ended():
    assert end_status(None) == "complete"
    assert end_status(KeyboardInterrupt) == "interrupted"
    assert end_status(OSError) == "failed (OSError)"


def test_a_signal_during_a_record_runs_after_it():
    seen = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(("handler", signum)))
    held = _HeldSignals()
    held.install()
    try:
        with held.held():
            signal.raise_signal(signal.SIGTERM)
            seen.append("record written")
        assert seen == ["record written", ("handler", signal.SIGTERM)]  # held back to the record's end
        signal.raise_signal(signal.SIGTERM)  # outside a record: at once
        assert seen[-1] == ("handler", signal.SIGTERM) and len(seen) == 3
    finally:
        held.restore()
        signal.signal(signal.SIGTERM, previous)
    held = _HeldSignals()
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    held.install()
    try:
        with pytest.raises(KeyboardInterrupt, match="signal 15"):  # no handler of its own: an interrupt
            signal.raise_signal(signal.SIGTERM)
    finally:
        held.restore()
        signal.signal(signal.SIGTERM, previous)
