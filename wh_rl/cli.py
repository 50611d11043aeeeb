"""How the Hydra entry points (``wh_rl.train``, ``wh_rl.evaluate``, ``wh_rl.simulate``) end a run on a
user's mistake: one message on stderr and exit status 1, no traceback, and in a sweep (``-m``) the
sweep's other jobs still run."""

from __future__ import annotations

import sys
from typing import NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.errors import CompactHydraException
from hydra.types import RunMode


class JobFailed(CompactHydraException):
    """One sweep job's error. Hydra's launchers keep running the other jobs after an exception (but
    not after ``SystemExit``), then raise the first failed job's and exit 1; a compact exception is
    printed as its message alone."""


def fail(message: str) -> NoReturn:
    """End this run with ``message``: ``sys.exit`` in a single run; in a sweep job, print it now (a
    long sweep shows each failure when it happens) and raise ``JobFailed`` so the sweep goes on."""
    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        print(message, file=sys.stderr, flush=True)
        raise JobFailed(message)
    sys.exit(message)
