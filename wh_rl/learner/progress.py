"""A training run's progress: the budget it spends, the bar that shows it, and Ctrl-C/SIGTERM as a request to stop between batches."""

from __future__ import annotations

import math
import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass

from tqdm import tqdm

from wh_rl.config import Config


class StopRequest:
    """SIGTERM or Ctrl-C asks the loop to save a checkpoint and stop between batches
    (raising from a signal handler mid-update can break library context managers);
    a second Ctrl-C interrupts at once."""

    def __init__(self):
        self.signum: int | None = None

    def __call__(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    @contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@dataclass
class Progress:
    """Counters saved in every checkpoint; a resumed run continues from them."""

    frames: int = 0
    replications: int = 0
    updates: int = 0
    next_eval: int = 0
    next_checkpoint: int = 0
    wall_seconds: float = 0.0


def budget_used(cfg: Config, progress: Progress) -> tuple[str, float, float, float]:
    """The budget with the largest share used (the first to run out at the current pace):
    its name, the amount used, the budget and the share."""
    budgets = {"replications": cfg.train.replications, "action steps": cfg.train.max_frames,
               "minutes": cfg.train.max_minutes}
    used = {"replications": progress.replications, "action steps": progress.frames,
            "minutes": progress.wall_seconds / 60}
    name = max((n for n in budgets if budgets[n]), key=lambda n: used[n] / budgets[n])
    return name, used[name], budgets[name], used[name] / budgets[name]


class BudgetBar:
    """A progress bar toward whichever budget ends the run first: ``train.replications``,
    ``train.max_frames`` (action steps) or ``train.max_minutes``. It shows the budget with
    the largest share used (the first to run out at the current pace) and its share; the
    ETA is that budget's, not a replication count's (early replications are 250 steps
    long, so a bar over replications overstates the time by hours)."""

    def __init__(self, cfg: Config, progress: Progress, enabled: bool):
        self.cfg = cfg
        self.bar = tqdm(total=1.0, disable=not enabled, dynamic_ncols=True, file=sys.stderr,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")
        self.update(progress)

    def update(self, progress: Progress) -> None:
        name, used, budget, share = budget_used(self.cfg, progress)
        done = f"{used:.1f}/{budget:g}" if name == "minutes" else f"{used:,}/{budget:,}"
        self.description = f"{name} {done}"
        self.bar.set_description_str(self.description, refresh=False)
        self.bar.update(min(share, 1.0) - self.bar.n)

    def set_postfix(self, frames: int, eps: float, loss: float, acc0: float | None) -> None:
        """The run's state beside the bar: ``-`` for the loss before this process's first update (the
        warm-up, or a resumed run refilling its buffer) and for the accuracy before the first evaluation."""
        self.postfix = dict(frames=frames, eps=f"{eps:.3f}", loss="-" if math.isnan(loss) else f"{loss:.4f}",
                            acc0="-" if acc0 is None else f"{acc0:.1f}%")
        self.bar.set_postfix(**self.postfix, refresh=False)

    def close(self) -> None:
        self.bar.close()
