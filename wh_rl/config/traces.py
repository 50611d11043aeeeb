"""The live view's schema, shared by the ``trace`` group of training, evaluation and ``wh_rl.simulate``."""

from __future__ import annotations

from dataclasses import dataclass

from wh_rl.config.checks import require


@dataclass
class LiveConfig:
    """``live=true`` serves what the trace holds over Foxglove's WebSocket server while the run goes on:
    open the Foxglove app on ``ws://localhost:<port>`` (``wh_rl.traces.live``)."""

    live: bool = False
    port: int = 8765

    def __post_init__(self) -> None:
        require(1 <= self.port <= 65535, "trace.port", self.port, "must be a TCP port in [1, 65535]")
