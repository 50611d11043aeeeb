"""Shared fixtures: tiny hand-built maps and configs, and command-line tools run in this process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from wh_rl.warehouse.layout import parse_layout

# A 5x6 map: one rack block, one marked candidate per side.
#   col 012345
#   0   ######
#   1   #..T.#
#   2   #.SS.#
#   3   #T...#
#   4   ######
TINY = "######\n#..T.#\n#.SS.#\n#T...#\n######"

if os.environ.get("PYTEST_XDIST_WORKER"):
    # pytest-xdist runs one worker per core (pyproject.toml): one torch thread each, in this process
    # and in the training and evaluation subprocesses the tests start.
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def denormals_kept():
    """``train()`` flushes denormals to zero for its whole process (``train.flush_denormal``, the recipe's);
    put torch's default back after each test, so no test sees another's setting (hypothesis refuses to
    draw floats when they flush)."""
    yield
    torch.set_flush_denormal(False)


@pytest.fixture
def tiny_layout():
    return parse_layout(TINY, name="tiny")


@pytest.fixture
def run_main(monkeypatch, capsys):
    """Run a command-line tool's ``main()`` in this process with ``argv`` as its command line and return
    what a subprocess would: a ``CompletedProcess`` with the exit status (``sys.exit``'s, or what ``main()``
    returns), stdout and stderr, the message of ``sys.exit(message)`` included (the interpreter prints it on
    the way out, with status 1). Any other exception propagates: the traceback a user would see fails the
    test. A subprocess pays a Python start with torch and torchrl, about 6 s a case on this project's
    machines; keep one subprocess test per tool for the real entry point."""
    def run(main, *argv, cwd=None, check=False):
        if cwd is not None:
            monkeypatch.chdir(cwd)
        monkeypatch.setattr(sys, "argv", [str(arg) for arg in argv])
        capsys.readouterr()
        try:
            status, message = main() or 0, ""  # a main() that returns its exit status, or None
        except SystemExit as stop:
            status, message = (1, f"{stop.code}\n") if isinstance(stop.code, str) else (stop.code or 0, "")
        out, err = capsys.readouterr()
        if check and status != 0:
            raise AssertionError(f"exit {status}\nstdout:\n{out}\nstderr:\n{err}{message}")
        return subprocess.CompletedProcess(argv, status, out, err + message)
    return run


@pytest.fixture(scope="session")
def exact_planner_model(tmp_path_factory):
    """A model file of ``experiment=generalize``'s planner with its weights set by hand to value
    iteration (``wh_rl.learner.planner.set_value_iteration``): an exact selector on any map, in no time."""
    from omegaconf import OmegaConf

    from wh_rl.config import compose_config
    from wh_rl.learner.models import make_actor
    from wh_rl.learner.planner import set_value_iteration
    from wh_rl.learner.policy import save_model
    from wh_rl.warehouse.factory import make_env

    cfg = compose_config(["experiment=generalize", "layout.generator.count=2", "device=cpu"])
    actor = make_actor(cfg, make_env(cfg, num_envs=1))
    set_value_iteration(actor.module[0].module)
    return save_model(tmp_path_factory.mktemp("models") / "exact.pt", OmegaConf.to_container(OmegaConf.structured(cfg)),
                      actor)
