"""Ctrl-C and SIGTERM held back while a trace record is being written, so a file never holds half of one."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class _HeldSignals:
    """Ctrl-C and SIGTERM, held back while a record is being written.

    Installed for a writer's lifetime (main thread only). A signal that arrives while
    ``held()`` is active runs once the block ends, so the file never holds half a
    replication; the previous handler then runs (SIGTERM without one becomes
    ``KeyboardInterrupt``), and the writer's ``finally`` finishes the file.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self._previous: dict = {}
        self._pending: tuple | None = None
        self._holding = False

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
            # None: a handler not set from Python; treat it as the default.
            self._previous = {sig: signal.SIG_DFL if handler is None else handler for sig, handler in previous.items()}

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous = {}

    @contextmanager
    def held(self):
        self._holding = True
        try:
            yield
        finally:
            self._holding = False
            pending, self._pending = self._pending, None
            if pending:
                self._dispatch(*pending)

    def _handle(self, signum, frame) -> None:
        if self._holding:
            self._pending = (signum, frame)
        else:
            self._dispatch(signum, frame)

    def _dispatch(self, signum, frame) -> None:
        previous = self._previous.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame)
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt(f"signal {signum}")
