"""Executors: how the missing points of a sweep get computed (docs/study.md, "Where it runs").

``"dask"`` submits one task per point to a Dask cluster (a local one of
:func:`local_cluster_size`, or an existing scheduler); ``"serial"`` calls the
task for one point after the other in this process and never imports Dask.
Both are generators of ``(point, row)`` in completion order: a point whose
task raises yields its :func:`~granmech.study.table.failed_row` and the
others go on.
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from ..material import ParameterError
from .spec import Point
from .table import failed_row

#: The executors :func:`~granmech.study.run_sweep` knows.
EXECUTORS = ("dask", "serial")


def available_cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def local_cluster_size(n_tasks: int, workers: int | None = None, threads_per_worker: int | None = None,
                       cores: int | None = None) -> tuple[int, int]:
    """(workers, numba threads per worker) of a local cluster: by default one worker
    per core (at most one per task), the cores shared out as numba threads."""
    cores = cores or available_cores()
    if workers is not None and workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    if threads_per_worker is not None and threads_per_worker < 1:
        raise ParameterError(f"threads per worker must be >= 1, got {threads_per_worker}")
    w = workers or max(1, min(cores, n_tasks))
    t = threads_per_worker or max(1, cores // w)
    return w, t


def check_executor(executor: str, scheduler: str | None = None, workers: int | None = None,
                   threads_per_worker: int | None = None) -> str:
    """The executor's name, after checking it and the options that go with it (ParameterError)."""
    if executor not in EXECUTORS:
        raise ParameterError(f"unknown executor {executor!r}; known: 'dask' (a Dask cluster: local worker "
                             f"processes or an existing scheduler), 'serial' (one point after the other "
                             f"in this process)")
    local_cluster_size(1, workers, threads_per_worker)  # the sizes' own checks
    if executor == "serial":
        if scheduler is not None:
            raise ParameterError("the serial executor runs in this process: a scheduler needs executor 'dask'")
        if workers not in (None, 1):
            raise ParameterError(f"the serial executor runs one point at a time: workers must be 1 or not "
                                 f"given, got {workers}")
    return executor


def run_serial(fn: Callable, points: list[Point], out_dir: str, *, threads_per_worker: int | None = None,
               run_figures: bool = False, task_kwargs: Mapping[str, Any] | None = None
               ) -> Iterator[tuple[Point, dict]]:
    """``fn`` for one point after the other in this process.

    ``threads_per_worker``: numba threads of each task (None = the process's
    setting); the process's number of numba threads is restored at the end.
    """
    import numba

    kw = dict(task_kwargs or {})
    before = numba.get_num_threads()
    try:
        for p in points:
            try:
                row = fn(p, out_dir, threads=threads_per_worker, run_figures=run_figures, **kw)
            except Exception as exc:  # noqa: BLE001 - record and go on with the others
                row = failed_row(p, exc)
            yield p, row
    finally:
        numba.set_num_threads(before)


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int, threads: int | None):
    """A Dask client of ``scheduler``, or of a local cluster of ``workers`` processes x 1 Dask thread
    with ``threads`` numba threads each (``NUMBA_NUM_THREADS`` in the workers' environment)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    env = {"NUMBA_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the dashboard's missing bokeh
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               env=env, silence_logs=logging.ERROR)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def run_dask(fn: Callable, points: list[Point], out_dir: str, *, scheduler: str | None = None,
             workers: int | None = None, threads_per_worker: int | None = None, run_figures: bool = False,
             task_kwargs: Mapping[str, Any] | None = None) -> Iterator[tuple[Point, dict]]:
    """``fn`` for every point as a Dask task (``retries=2``), on a local cluster or ``scheduler``.

    A local cluster has :func:`local_cluster_size` workers and threads; with a
    scheduler, ``threads_per_worker`` (if given) sets the numba threads of each task.
    """
    from distributed import as_completed

    kw = dict(task_kwargs or {})
    w, t = local_cluster_size(len(points), workers, threads_per_worker)
    if scheduler is not None:
        t = threads_per_worker
    with dask_client(scheduler, w, t) as client:
        futures = {client.submit(fn, p, out_dir, threads=t, run_figures=run_figures, **kw, pure=False,
                                 retries=2, key=f"run-{p.key}"): p for p in points}
        for fut in as_completed(futures):
            p = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - record and go on with the others
                row = failed_row(p, exc)
            yield p, row
