"""Independent jobs spread over processes, or over a cluster's machines, with joblib.

Local runs use joblib's ``loky`` processes (kept for the whole batch, so a worker's
caches, such as a site's distance rows, serve every job it runs); given the address of a
Dask scheduler, the same batch runs on that cluster's workers through joblib's ``dask``
backend (``distributed``). joblib rather than Ray: one call for both cases, no service to
start for the local one, and a small dependency; Dask's scheduler and workers are one
command each on every machine (``docs/study.md``).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

CONNECT_SECONDS = 10
"""How long a cluster's scheduler may take to answer before the run gives up."""


def _indexed(function: Callable, index: int, argument: Any) -> tuple[int, Any]:
    return index, function(argument)


def run_jobs(function: Callable[[Any], Any], arguments: Sequence[Any], workers: int,
             cluster: str | None = None) -> Iterator[tuple[int, Any]]:
    """``(i, function(arguments[i]))`` for every argument, in the order they finish, on
    ``workers`` local processes (one: in this process) or on the Dask cluster whose
    scheduler is at ``cluster`` (e.g. ``tcp://10.0.0.5:8786``; its workers set the parallelism)."""
    if not arguments:
        return
    if cluster is None and workers == 1:
        for i, argument in enumerate(arguments):
            yield i, function(argument)
        return
    from joblib import Parallel, delayed, parallel_config

    jobs = (delayed(_indexed)(function, i, argument) for i, argument in enumerate(arguments))
    if cluster is None:
        with _terminate_as_exit():
            yield from Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")(jobs)
        return
    from distributed import Client

    with Client(cluster), parallel_config(backend="dask"):
        yield from Parallel(n_jobs=-1, return_as="generator_unordered")(jobs)


@contextmanager
def _terminate_as_exit() -> Iterator[None]:
    """SIGTERM as ``SystemExit`` while a local batch runs (in the main thread), so that joblib aborts the batch
    and stops its worker processes: ended by SIGTERM's default action, the driver left its loky workers running
    their jobs to the end."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def check_cluster(address: str) -> int:
    """The number of workers of the Dask cluster at ``address``; ``OSError`` naming the
    fault where no scheduler answers there within ``CONNECT_SECONDS`` or it has no worker."""
    from distributed import Client

    try:
        with Client(address, timeout=CONNECT_SECONDS) as client:
            workers = len(client.scheduler_info()["workers"])
    except (OSError, TimeoutError, ValueError) as err:
        raise OSError(f"--cluster {address}: no Dask scheduler answered within {CONNECT_SECONDS} s "
                      f"({type(err).__name__}: {err})") from None
    if not workers:
        raise OSError(f"--cluster {address}: the scheduler has no workers (start some: dask worker {address})")
    return workers


def optuna_storage(spec: str | None, default_journal: Path, key: str = "--storage "):
    """An Optuna storage: an RDB URL as it is (``sqlite:///study.db``, ``postgresql://...``:
    drivers on several machines share its studies), else a journal file at the path
    ``spec`` (default ``default_journal``; its folder is made). ``ValueError`` names a bad one
    after ``key`` (the flag or the Hydra key that gave it)."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if spec is not None and "://" in spec:
        try:
            return optuna.storages.RDBStorage(spec)
        except Exception as err:  # SQLAlchemy's own errors: a bad URL, a missing driver, a refused connection
            raise ValueError(f"{key}{spec}: {type(err).__name__}: {str(err).splitlines()[0]}") from None
    path = Path(spec) if spec is not None else default_journal
    if path.is_dir():
        raise ValueError(f"{key}{path}: a folder; give a journal file's path or an RDB URL")
    path.parent.mkdir(parents=True, exist_ok=True)
    return JournalStorage(JournalFileBackend(str(path)))
