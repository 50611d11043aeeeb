"""The live view (``trace.live=true``): a trace's messages served over Foxglove's WebSocket server.

Open the Foxglove app, "Open connection", ``ws://localhost:8765`` (``trace.port``), and load the
shipped layout (``conf/foxglove/``): the vehicle's search, the training curve (``/wh_rl/training``)
or a shift's fleet move while the run goes on. Messages carry the trace's simulated time; a client
sees what is logged after it subscribes.
"""

from __future__ import annotations

import socket

import foxglove

from wh_rl.common.errors import UserError

SERVER_NAME = "wh_rl"


class LiveError(UserError, RuntimeError):
    """The live view cannot start (its port is taken); one line naming the port and the key to change."""


def serve(context: foxglove.Context, port: int):
    """Start Foxglove's WebSocket server on ``127.0.0.1:port`` for the channels of ``context``."""
    try:
        return foxglove.start_server(name=SERVER_NAME, port=port, context=context)
    except RuntimeError as err:
        if "in use" in str(err):
            check_port(port)  # raises the one-line error
        raise LiveError(f"trace.port={port}: the live view could not start ({err})") from None


def check_port(port: int) -> None:
    """Raise ``LiveError`` now if ``port`` is taken, for a run that starts its live view only later."""
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: TIME_WAIT is no conflict
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            raise LiveError(f"trace.port={port}: port {port} is in use (another live view or server?); "
                            f"pick a free one, e.g. trace.port={port + 1}") from None
