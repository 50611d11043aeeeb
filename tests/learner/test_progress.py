"""wh_rl.learner.progress: the budget that runs out first, the bar that shows it, and Ctrl-C/SIGTERM as a
request to stop between batches."""

from __future__ import annotations

import math
import signal
from dataclasses import replace

import pytest

from wh_rl.config import compose_config
from wh_rl.learner.progress import BudgetBar, Progress, StopRequest, budget_used


@pytest.fixture(scope="module")
def cfg():
    base = compose_config(["experiment=smoke"])
    return replace(base, train=replace(base.train, replications=1000, max_frames=50_000, max_minutes=10.0))


def test_the_budget_with_the_largest_share_used_is_the_one_shown(cfg):
    assert budget_used(cfg, Progress(frames=10_000, replications=100, wall_seconds=60)) == (
        "action steps", 10_000, 50_000, 0.2)  # 20 % of the steps, 10 % of the replications and of the minutes
    assert budget_used(cfg, Progress(frames=10_000, replications=500, wall_seconds=60)) == (
        "replications", 500, 1000, 0.5)
    name, used, budget, share = budget_used(cfg, Progress(frames=10, replications=1, wall_seconds=540))
    assert (name, budget) == ("minutes", 10.0) and math.isclose(used, 9.0) and math.isclose(share, 0.9)
    no_minutes = replace(cfg, train=replace(cfg.train, max_minutes=None))
    assert budget_used(no_minutes, Progress(wall_seconds=1e6))[0] == "replications"  # a null budget never counts


def test_the_bar_names_its_budget_and_the_runs_state(cfg):
    bar = BudgetBar(cfg, Progress(frames=12_345, replications=10), enabled=False)
    assert bar.description == "action steps 12,345/50,000"
    bar.set_postfix(12_345, 0.5, float("nan"), None)
    assert bar.postfix == {"frames": 12_345, "eps": "0.500", "loss": "-", "acc0": "-"}  # no update, no evaluation yet
    bar.set_postfix(12_345, 0.25, 0.01234, 97.5)
    assert bar.postfix == {"frames": 12_345, "eps": "0.250", "loss": "0.0123", "acc0": "97.5%"}
    bar.update(Progress(frames=12_345, replications=10, wall_seconds=570))
    assert bar.description == "minutes 9.5/10"
    bar.close()


def test_a_signal_asks_to_stop_and_a_second_ctrl_c_interrupts():
    stop = StopRequest()
    with stop.installed():
        assert signal.getsignal(signal.SIGTERM) is stop
        stop(signal.SIGTERM, None)
        assert stop.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            stop(signal.SIGINT, None)
    assert signal.getsignal(signal.SIGTERM) is not stop  # the previous handlers are back
