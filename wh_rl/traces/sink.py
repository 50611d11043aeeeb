"""Where a trace's messages go: an MCAP file, a live view, or both, through one foxglove-sdk context.

Foxglove's own topics are typed SDK channels (``foxglove.Grid`` and the rest, protobuf-encoded with
the SDK's schemas); the project's own records are JSON channels with their own JSON schemas. The file
is written to ``<path>.partial`` and renamed to ``<path>`` when closed, so a killed process never
leaves a file that looks finished.
"""

from __future__ import annotations

import os
from pathlib import Path

import foxglove
from foxglove.mcap import MCAPWriteOptions

from wh_rl.traces.live import serve
from wh_rl.traces.spec import END_RECORD, PARTIAL_SUFFIX, PROFILE


def end_status(error: type[BaseException] | None) -> str:
    """The ``wh_rl.end`` status of a trace whose writing ended by ``error`` (None: it did not fail)."""
    if error is None:
        return "complete"
    return "interrupted" if issubclass(error, KeyboardInterrupt) else f"failed ({error.__name__})"


class TraceSink:
    """One trace's channels (``topics``: topic -> an SDK channel class, or our own JSON schema as a dict),
    logged to ``path`` (None: no file) and, with ``live_port``, served live."""

    def __init__(self, path: Path | None, topics: dict, records: dict[str, dict[str, str]], *,
                 live_port: int | None = None):
        self.path = path
        self.partial_path = None if path is None else path.with_name(path.name + PARTIAL_SUFFIX)
        self.context = foxglove.Context()
        self._writer = self._server = None
        self._channels = {}
        if live_port is not None:
            self._server = serve(self.context, live_port)  # first: a busy port leaves no file
        try:
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = foxglove.open_mcap(
                    self.partial_path, allow_overwrite=True, context=self.context,
                    writer_options=MCAPWriteOptions(profile=PROFILE, compression_threads=0))
                for name, record in records.items():
                    self._writer.write_metadata(name, record)
            self._channels = {
                topic: kind(topic, context=self.context) if isinstance(kind, type) else
                foxglove.Channel(topic, schema=kind, message_encoding="json", context=self.context)
                for topic, kind in topics.items()}
        except BaseException:
            self.close()
            raise

    def log(self, topic: str, message, ns: int) -> None:
        """Log a typed SDK message, or our own record as JSON text, at simulated time ``ns``."""
        self._channels[topic].log(message.encode() if isinstance(message, str) else message, log_time=ns)

    def close(self, end: dict[str, str] | None = None) -> None:
        """Finish the file (the ``wh_rl.end`` record, summary, fsync) and rename it; stop the live view."""
        writer, server, self._writer, self._server = self._writer, self._server, None, None
        for channel in self._channels.values():  # the SDK keeps every open channel in a process-wide registry
            channel.close()
        self._channels = {}
        try:
            if writer is not None:
                if end is not None:
                    writer.write_metadata(END_RECORD, end)
                writer.close()
                descriptor = os.open(self.partial_path, os.O_RDONLY)
                try:
                    os.fsync(descriptor)
                finally:
                    os.close(descriptor)
                os.replace(self.partial_path, self.path)
        finally:
            if server is not None:
                server.stop()
