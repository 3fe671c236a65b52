"""Where the worker processes of ``gcpgp-opt benchmark`` and ``gcpgp-opt tune`` run: one thread each, and the Dask
client of ``--dask-scheduler``.

``--dask-scheduler`` takes either

* a scheduler **address** (``tcp://host:8786``): a cluster started and stopped by someone else, or
* ``local:N``: a :class:`distributed.LocalCluster` of N worker processes with one thread each, listening on
  127.0.0.1, started by the command and closed when it ends, also on an error, Ctrl-C or SIGTERM (no worker
  process is left behind; a worker also exits when the command's process is killed). ``local`` alone is
  ``local:W`` with W the command's ``--workers``. N that is not an integer >= 1 is a one-line error before any
  work.

Both run the same picklable tasks with the same code as the serial and ``--workers`` paths, so a benchmark gives
the same ``scenarios.csv`` on either (:mod:`gcpgp_opt.benchmark.runner`). :func:`dask_client` is the one place
that reads the spec and makes the client; :func:`local_workers` checks a spec without starting anything.

The ``local:N`` workers and the ``--workers`` pools of both commands pin torch and the BLAS / OpenMP libraries to
one thread (the workers are the parallelism): they are started inside :func:`one_thread_env`, so they inherit
:data:`THREAD_VARS` = 1 before they import numpy or torch (torch then uses one thread too). The ``local:N`` cluster
keeps it for its whole life, so a worker that a Dask nanny restarts after a crash is pinned as well. The ``local:N``
workers also run the ``--workers`` pool's initializer (:func:`dask_setup`, a Dask preload): they ignore SIGINT, so
Ctrl-C, which reaches the whole process group, stops the run through this process alone (one line, no worker
tracebacks).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Callable, Iterator
from typing import Any

from gcpgp_opt.errors import UserError

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Environment variables that set the thread count of OpenMP (torch), OpenBLAS, MKL and numexpr."""

LOCAL = "local"
"""``--dask-scheduler local:N`` (or ``local``): start a LocalCluster here instead of connecting to an address."""

NEEDS_DISTRIBUTED = "--dask-scheduler needs dask distributed; install it with pip install 'gcpgp-opt[distributed]'"


@contextlib.contextmanager
def one_thread_env() -> Iterator[None]:
    """While inside, :data:`THREAD_VARS` are ``1`` in this process's environment, so that processes spawned meanwhile
    inherit one-thread BLAS / OpenMP settings (set before they import numpy or torch); restored on exit."""
    old = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, val in old.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val


def local_workers(spec: str, workers: int = 1, error: Callable[[str], Exception] = UserError) -> int | None:
    """The number of LocalCluster workers of ``spec`` (``local:N`` -> N, ``local`` -> ``workers``), or None when
    ``spec`` is a scheduler address. Raises ``error`` (one line) for a ``local:`` spec whose N is not an integer
    >= 1."""
    head, sep, count = spec.partition(":")
    if head != LOCAL:
        return None
    if not sep:
        return workers
    if not re.fullmatch(r"[0-9]+", count.strip()) or int(count) < 1:
        raise error(
            f"--dask-scheduler {spec}: expected local:N with N an integer >= 1 (the worker processes of a "
            "LocalCluster started here) or a scheduler address"
        )
    return int(count)


def worker_init() -> None:
    """Pool workers ignore SIGINT: Ctrl-C reaches the whole process group, and only the parent stops the run.

    A worker also ends as soon as the benchmark process is gone (SIGKILL, the OOM killer): a
    ``ProcessPoolExecutor`` worker would otherwise finish its scenario and then wait for work forever, an orphan
    (found by ``benchmarks/fault_injection.py``)."""
    import multiprocessing as mp
    import signal
    import threading
    from multiprocessing.connection import wait

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = mp.parent_process()
    if parent is not None and parent.sentinel is not None:
        sentinel = parent.sentinel

        def exit_with_parent() -> None:
            wait([sentinel])  # ready once the parent has died
            os._exit(1)

        threading.Thread(target=exit_with_parent, name="gcpgp-opt-exit-with-parent", daemon=True).start()


def dask_setup(worker: Any) -> None:
    """Dask preload of the ``local:N`` workers (run in each worker process as it starts, restarts included): the
    ``--workers`` pool's initializer, :func:`worker_init` (SIGINT ignored, exit with the parent process)."""
    worker_init()


@contextlib.contextmanager
def dask_client(
    spec: str, workers: int = 1, *, timeout_s: float = 10.0, error: Callable[[str], Exception] = UserError
) -> Iterator[Any]:
    """A :class:`distributed.Client` of ``spec``: the scheduler at an address (``error`` when none answers within
    ``timeout_s``), or a LocalCluster of :func:`local_workers` processes (one thread each, :func:`one_thread_env`)
    that is closed, with its worker processes, when the block ends for any reason."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise error(NEEDS_DISTRIBUTED) from exc
    n = local_workers(spec, workers, error)
    if n is not None:
        with (
            one_thread_env(),
            LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                preload=[__name__],  # dask_setup
                # the workers' log lines about a stop (tasks cancelled by Ctrl-C, a heartbeat that met the closed
                # scheduler) are noise here: what ends a run is reported by the caller in one line
                silence_logs=logging.CRITICAL,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client
        return
    try:
        client = Client(spec, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        raise error(
            f"--dask-scheduler {spec}: no scheduler answered within {timeout_s:g} s ({type(exc).__name__})"
        ) from None
    with client:
        yield client
