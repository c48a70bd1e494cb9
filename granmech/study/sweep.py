"""Run a sweep: validate it, skip the finished points, compute the others, write the table.

The files it writes and the executors are described in docs/study.md.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any

from .executors import check_executor, run_dask, run_serial
from .outcomes import outcome_figures
from .spec import SweepSpec
from .store import load_record, prepare_sweep_dir, run_dir
from .table import record_row, results_table, write_results
from .tasks import is_current, run_point


def run_sweep(spec: "SweepSpec | str | os.PathLike", out_dir: str | os.PathLike, scheduler: str | None = None,
              workers: int | None = None, threads_per_worker: int | None = None, progress: bool = True,
              task: Callable | None = None, task_kwargs: Mapping[str, Any] | None = None,
              executor: str = "dask"):
    """Run every missing point of a sweep and write the results table.

    spec : a :class:`SweepSpec` or the path of a sweep TOML file (validated first:
        nothing runs, nothing is created, when any point is invalid)
    out_dir : the sweep directory (created; on a cluster, a path every worker sees)
    scheduler : address of an existing Dask scheduler (``tcp://host:8786``); default:
        a local cluster of ``workers`` processes x 1 Dask thread
    workers, threads_per_worker : local cluster size (:func:`local_cluster_size`);
        with a scheduler or the serial executor, ``threads_per_worker`` sets the
        numba threads of each task (None: the workers' or this process's setting)
    progress : a progress bar over the whole sweep (stderr)
    task : the task function (default :func:`run_point`; same signature) -- a hook for tests
    task_kwargs : extra keyword arguments of the task (e.g. ``progress``)
    executor : ``"dask"`` (default) or ``"serial"`` (one point after the other in
        this process, no Dask; not with ``scheduler`` or ``workers`` > 1)

    Returns the results DataFrame (one row per point, in the sweep's order),
    also written as ``results.csv`` and ``results.parquet`` (a collision sweep also writes
    ``outcomes/``: :func:`~granmech.study.outcomes.outcome_figures`); ``df.attrs["wall_s"]``
    is the time spent on the missing points [s].  Points whose task failed (with
    Dask: after the retries) have ``status = "failed"``, ``error`` and ``traceback``.
    """
    from tqdm import tqdm

    check_executor(executor, scheduler, workers, threads_per_worker)
    spec = SweepSpec.load(spec)
    points = spec.points()  # validates everything before anything runs
    out = prepare_sweep_dir(out_dir, spec, points)
    rows: dict[str, dict] = {}
    missing = []
    for p in points:
        d = run_dir(out, p)
        if is_current(d):
            rows[p.key] = record_row(load_record(d), status="cached")
        else:
            missing.append(p)
    t0 = time.perf_counter()
    if missing:
        common = dict(threads_per_worker=threads_per_worker, run_figures=spec.run_figures,
                      task_kwargs=task_kwargs)
        if executor == "serial":
            results = run_serial(task or run_point, missing, str(out), **common)
        else:
            results = run_dask(task or run_point, missing, str(out), scheduler=scheduler, workers=workers,
                               **common)
        bar = tqdm(total=len(points), initial=len(points) - len(missing), unit="run", desc=spec.name,
                   file=sys.stderr, disable=not progress, dynamic_ncols=True)
        try:
            for p, row in results:
                rows[p.key] = row
                bar.update(1)
                bar.set_postfix_str(f"{p.block} {p.key[:8]} {row['status']}")
        finally:
            results.close()
            bar.close()
    df = results_table([rows[p.key] for p in points])
    df.attrs["wall_s"] = time.perf_counter() - t0
    write_results(df, out)
    if spec.kind == "collision" and "collision_class" in df:
        outcome_figures(df, out / "outcomes")
    return df
