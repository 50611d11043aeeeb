"""wh_rl.common.engine: the study's shifts give the same figures in one process, on two local
processes and on a Dask cluster (a local instance); the Optuna storages; clear errors for a
cluster that does not answer and a storage that cannot be used; a terminated driver stops its workers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("joblib", reason="the study extra (pip install -e .[study]) is not installed")
distributed = pytest.importorskip("distributed", reason="the study extra (pip install -e .[study]) is not installed")
optuna = pytest.importorskip("optuna", reason="the study extra (pip install -e .[study]) is not installed")

from wh_rl.common import engine  # noqa: E402
from wh_rl.study.dispatch import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

JOBS = [["shift=paper", "shift.vehicles=2", f"shift.arrivals_per_hour={rate}", "shift.hours=0.1",
         "shift.replications=2", f"shift.rule={rule}", "shift.seed=3"]
        for rate, rule in ((100, "nearest"), (150, "hungarian"), (150, "rolling_horizon"))]


def _without_wall_time(results) -> dict:
    """Each job's figures less ``decision_ms`` (wall time: the one figure that is not the seed's)."""
    return {i: [{k: v for k, v in figures.items() if k != "decision_ms"} for figures in replications]
            for i, replications in results}


def test_the_same_jobs_give_the_same_figures_in_one_process_on_two_and_on_a_dask_cluster():
    alone = _without_wall_time(engine.run_jobs(simulate, JOBS, workers=1))
    assert sorted(alone) == [0, 1, 2] and all(len(r) == 2 for r in alone.values())
    assert alone == _without_wall_time(engine.run_jobs(simulate, JOBS, workers=2))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        assert engine.check_cluster(cluster.scheduler_address) == 1
        on_cluster = engine.run_jobs(simulate, JOBS, workers=1, cluster=cluster.scheduler_address)
        assert alone == _without_wall_time(on_cluster)


def test_a_cluster_that_does_not_answer_is_one_error_naming_it(monkeypatch):
    monkeypatch.setattr(engine, "CONNECT_SECONDS", 1)
    with pytest.raises(OSError) as raised:
        engine.check_cluster("tcp://127.0.0.1:9")
    assert str(raised.value).startswith("--cluster tcp://127.0.0.1:9: no Dask scheduler answered within 1 s (")


def test_storages(tmp_path):
    journal = engine.optuna_storage(None, tmp_path / "sweep" / "optuna.journal")
    study = optuna.create_study(study_name="s", storage=journal)
    study.optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=2)
    again = optuna.load_study(study_name="s", storage=engine.optuna_storage(str(tmp_path / "sweep" / "optuna.journal"),
                                                                              tmp_path / "unused"))
    assert len(again.trials) == 2 and (tmp_path / "sweep" / "optuna.journal").is_file()
    rdb = engine.optuna_storage(f"sqlite:///{tmp_path / 'studies.db'}", tmp_path / "unused")
    optuna.create_study(study_name="t", storage=rdb).optimize(lambda trial: trial.suggest_float("x", 0, 1), n_trials=1)
    assert (tmp_path / "studies.db").is_file() and not (tmp_path / "unused").exists()
    with pytest.raises(ValueError, match=r"^--storage nosuchdb://x: "):
        engine.optuna_storage("nosuchdb://x", tmp_path / "unused")
    with pytest.raises(ValueError, match=r"a folder; give a journal file's path or an RDB URL$"):
        engine.optuna_storage(str(tmp_path), tmp_path / "unused")


SLEEPER = '''
import os, sys, time
from pathlib import Path
from wh_rl.common.engine import run_jobs

def job(i):
    (Path(sys.argv[1]) / f"worker{i}").write_text(str(os.getpid()))
    time.sleep(120)

if __name__ == "__main__":
    for _ in run_jobs(job, [0, 1], 2):
        pass
'''


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_a_terminated_driver_stops_its_local_workers(tmp_path):
    """SIGTERM to a driver whose two loky workers are mid-job: it exits with 143 and the workers are gone (they
    used to run their jobs to the end)."""
    script = tmp_path / "driver.py"
    script.write_text(SLEEPER)
    driver = subprocess.Popen([sys.executable, str(script), str(tmp_path)], cwd=ROOT,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("worker*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    workers = [int(path.read_text()) for path in tmp_path.glob("worker*")]
    assert len(workers) == 2 and all(_alive(pid) for pid in workers)
    driver.send_signal(signal.SIGTERM)
    assert driver.wait(timeout=30) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers)
    assert "Traceback" not in driver.stderr.read()
