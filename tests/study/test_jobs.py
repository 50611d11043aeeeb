"""wh_rl.study.jobs: the runner the studies share runs every command a few at a time with its output in
its log, and the first failure stops the others with one line naming the job and its log."""

from __future__ import annotations

import sys
import time

import pytest

from wh_rl.study.jobs import Job, run_jobs


def _job(tmp_path, name: str, code: str) -> Job:
    return Job(f"job {name}", [sys.executable, "-c", code], tmp_path / "logs" / f"{name}.log")


def test_every_job_runs_with_its_output_in_its_log(tmp_path, capsys):
    jobs = [_job(tmp_path, str(i), f"print('hello {i}')") for i in range(3)]
    run_jobs("tool", jobs, workers=2)
    assert [(tmp_path / "logs" / f"{i}.log").read_text() for i in range(3)] == [f"hello {i}\n" for i in range(3)]
    assert capsys.readouterr().out.count("+ ") == 3  # each command shown as it starts


def test_two_at_a_time_overlap(tmp_path):
    sleepers = [_job(tmp_path, str(i), "import time; time.sleep(1.5)") for i in range(2)]
    start = time.monotonic()
    run_jobs("tool", sleepers, workers=2)
    assert time.monotonic() - start < 2.9  # side by side, not one after the other (3 s)


def test_the_first_failure_stops_the_rest_and_names_the_job(tmp_path):
    jobs = [_job(tmp_path, "slow", "import time; time.sleep(60)"),
            _job(tmp_path, "bad", "import sys; print('boom'); sys.exit(3)"),
            _job(tmp_path, "never", "print('never ran')")]
    start = time.monotonic()
    with pytest.raises(SystemExit) as stop:
        run_jobs("tool", jobs, workers=2)
    assert str(stop.value.code) == f"tool: job bad failed (exit 3); see {tmp_path / 'logs' / 'bad.log'}"
    assert time.monotonic() - start < 30  # the slow one was terminated, not waited for
    assert (tmp_path / "logs" / "bad.log").read_text() == "boom\n"
    assert not (tmp_path / "logs" / "never.log").exists()
