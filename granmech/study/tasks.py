"""The task of one point: skip, resume, or build the target, run and analyse.

What each ``status`` means and how the lock makes a point run exactly once is
in docs/study.md, "Keys, files, exactly once".
"""

from __future__ import annotations

import os
import socket
import time
import warnings
from collections.abc import Callable
from pathlib import Path

from .. import __version__
from ..config import ImpactConfig
from ..io import read_config, run_state
from .keys import aggregate_config, target_config, target_material
from .spec import Point
from .store import aggregate_paths, ensure_config, file_lock, load_record, log_attempt, now_utc, run_dir, \
    target_path, write_json
from .table import record_row

#: The attempts.log event of each way a run starts.
START_EVENTS = {"ran": "start", "resumed": "resume", "analysed": "analyse"}


def ensure_target(point: Point, out_dir: str | os.PathLike) -> Path:
    """The point's target file: reused when it exists, else built once (locked, atomic)."""
    from ..io import save_target
    from ..target import build_target

    path = target_path(out_dir, point)
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(path.parent / f".{point.target_key}.lock"):
        if path.exists():
            return path
        t = point.target
        mat = target_material(t)
        tg = build_target(mat, t["phi"], side_R=t["side_R"], height_R=t["height_R"], seed=t["target_seed"],
                          surface_correction=t["surface_correction"], max_tries=t["max_tries"],
                          local_radius_R=t["local_radius_R"])
        params = {**tg.params, "study_target_key": point.target_key}
        save_target(path, tg.to_state(), mat, params, tg.checks, overwrite=False)
        write_json(path.with_suffix(".json"), target_config(t))
    return path


def ensure_aggregates(point: Point, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """The two aggregate files of a collision point (aggregate 0 built with ``aggregate_seed``,
    aggregate 1 with ``aggregate_seed + 1``): reused when they exist, else built once (locked, atomic)."""
    from ..aggregate import BUILDER_SIZES, build_aggregate
    from ..material import Material

    paths = aggregate_paths(out_dir, point)
    if all(p.exists() for p in paths):
        return paths
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    with file_lock(paths[0].parent / f".{point.target_key}.lock"):
        a = point.aggregate
        mat = Material(gamma=a["gamma"])
        for i, path in enumerate(paths):
            if not path.exists():
                agg = build_aggregate(a["builder"], mat, a["aggregate_seed"] + i,
                                      **{k: a[k] for k in BUILDER_SIZES[a["builder"]]})
                agg.params["study_aggregate_key"] = point.target_key
                agg.save(path)
        json_path = paths[0].parent / f"{point.target_key}.json"
        if not json_path.exists():
            write_json(json_path, aggregate_config(a))
    return paths


def _used_offset(path: Path) -> tuple:
    """The impact offset (x, y) [R] the run used (drawn when ``random_offset_R`` > 0)."""
    off = read_config(path).get("offset_R", [None, None])
    return float(off[0]), float(off[1])


def _open_run(point: Point, out_dir: Path, d: Path):
    """(run or None, status) for ``d/run.h5``: resumed, only to analyse, or set up anew."""
    from ..impact import ImpactRun, setup_impact

    from ..aggregate_collision import CollisionConfig, CollisionRun, setup_collision

    collision = point.kind == "collision"
    rp = d / "run.h5"
    if rp.exists():
        state = run_state(rp)
        if state == "complete":
            return None, "analysed"
        if state == "incomplete":
            try:
                return (CollisionRun if collision else ImpactRun).resume(rp), "resumed"
            except (ValueError, KeyError, OSError) as exc:
                log_attempt(d, f"resume-failed ({type(exc).__name__}: {exc}); restarting")
        else:
            log_attempt(d, "unreadable run.h5; restarting")
        rp.unlink()
    if collision:
        a, b = ensure_aggregates(point, out_dir)
        return setup_collision(a, b, CollisionConfig.from_dict(point.collision), rp), "ran"
    tpath = ensure_target(point, out_dir)
    return setup_impact(tpath, ImpactConfig.from_dict(point.impact), rp), "ran"


def analyzer(point: Point) -> Callable:
    """The analysis of a point's run file: ``f(run_path, figures_dir=None) -> dict``."""
    if point.kind == "collision":
        from ..aggregate_collision import analyze_collision

        return lambda rp, figures_dir=None: analyze_collision(rp, figures=figures_dir)
    from ..analysis.runfile import analyze_run

    return analyze_run


def is_current(d: Path) -> bool:
    """``d/analysis.json`` exists and holds analyses of the current
    :data:`~granmech.analysis.summary.ANALYSIS_VERSION` (records without one are of version 1)."""
    from ..analysis.summary import ANALYSIS_VERSION

    return (d / "analysis.json").exists() and load_record(d).get("analysis_version", 1) == ANALYSIS_VERSION


def _reanalyse(d: Path, rec: dict, analyze_run: Callable, run_figures: bool) -> dict:
    """A stored record whose analyses are of an older version, recomputed from its run file
    (the run itself is not repeated); kept as it was when the run file is not complete."""
    from ..analysis.summary import ANALYSIS_VERSION

    rp = d / "run.h5"
    if not rp.exists() or run_state(rp) != "complete":
        log_attempt(d, "reanalyse-skipped (no complete run.h5)")
        return record_row(rec, status="cached")
    log_attempt(d, "reanalyse")
    rec = {**rec, "status": "reanalysed", "analysis_version": ANALYSIS_VERSION, "reanalysed": now_utc(),
           "analysis": analyze_run(rp, figures_dir=(d / "figures") if run_figures else None)}
    write_json(d / "analysis.json", rec, overwrite=True)
    log_attempt(d, "done")
    return record_row(rec)


def run_point(point: Point, out_dir: str | os.PathLike, *, threads: int | None = None,
              run_figures: bool = False, progress: Callable | None = None) -> dict:
    """The task of one point: skip, resume, or build + run + analyse; returns the table row.

    ``threads``: numba threads for this task (``numba.set_num_threads``; None =
    leave the process default). ``run_figures``: the run's analysis figures in
    ``runs/<key>/figures``. ``progress``: passed to :meth:`ImpactRun.run`
    (called with the run after every sample). The row's ``status`` is
    ``cached``, ``ran``, ``resumed``, ``analysed`` or ``reanalysed`` (a stored record of
    an older :data:`ANALYSIS_VERSION` recomputed from its complete run file).
    """
    out_dir = Path(out_dir)
    d = run_dir(out_dir, point)
    aj = d / "analysis.json"
    if is_current(d):
        return record_row(load_record(d), status="cached")
    d.mkdir(parents=True, exist_ok=True)
    with file_lock(d / ".lock"):
        if is_current(d):  # another task finished it while we waited
            return record_row(load_record(d), status="cached")
        from ..analysis.summary import ANALYSIS_VERSION

        analyze_run = analyzer(point)
        if aj.exists():
            return _reanalyse(d, load_record(d), analyze_run, run_figures)
        import numba

        config = ensure_config(d, point)
        if threads:
            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        t0, c0 = time.perf_counter(), time.process_time()
        rp = d / "run.h5"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            run, status = _open_run(point, out_dir, d)
            log_attempt(d, START_EVENTS[status])
            if run is not None:
                run.run(progress=progress)
            analysis = analyze_run(rp, figures_dir=(d / "figures") if run_figures else None)
        rec = {
            "key": point.key, "target_key": point.target_key, "status": status, "columns": point.columns(),
            "config": config,
            "task_wall_s": time.perf_counter() - t0, "task_cpu_s": time.process_time() - c0,
            "threads": numba.get_num_threads(), "host": socket.gethostname(), "pid": os.getpid(),
            "code_version": __version__, "analysis_version": ANALYSIS_VERSION, "finished": now_utc(),
            "run_warnings": sorted({str(w.message) for w in caught}),
            "analysis": analysis,
        }
        if point.kind == "impact":
            rec["offset_used_x_R"], rec["offset_used_y_R"] = _used_offset(rp)
        write_json(aj, rec, overwrite=False)
        log_attempt(d, "done")
    return record_row(rec)
