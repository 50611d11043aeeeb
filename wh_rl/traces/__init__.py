"""Traces: every step of every replication in MCAP for Foxglove (``writer``, ``record``), read back exactly by
``reader`` (``python -m wh_rl.replay``)."""

from wh_rl.traces.reader import TraceError, check_trace, load_replay_buffer, read_trace
from wh_rl.traces.record import record_replications
from wh_rl.traces.writer import TraceWriter

__all__ = ["TraceError", "check_trace", "load_replay_buffer", "read_trace", "record_replications", "TraceWriter"]
