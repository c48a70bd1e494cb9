"""``granmech paper``: the reference study from nothing (or from its cache) to ``DIR/report.md``.

docs/study.md, "The reference study"; the sweep is cached and resumable
(docs/study.md, "Keys, files, exactly once"), so a second call only redraws.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..study import run_sweep
from .figures import make_figures
from .preset import paper_spec
from .report import write_report

__all__ = ["run_paper"]


def run_paper(scale: str = "tiny", out_dir: str | Path = "paper-tiny", scheduler: str | None = None,
              workers: int | None = None, threads_per_worker: int | None = None, progress: bool = True,
              executor: str = "dask") -> dict:
    """The whole study: the sweep, the figures (``DIR/figures``) and ``DIR/report.md``.

    executor : "dask" (a local cluster or ``scheduler``) or "serial" (this process)

    Returns the counts (``n_runs``, ``n_failed``), this invocation's wall times
    [s] (``sweep_wall_s``, ``figures_wall_s`` with the report, ``figure_only_s``,
    ``wall_s``), the report's path, the figures, their notes and errors.
    """
    from ..study import local_cluster_size

    t0 = time.perf_counter()
    spec = paper_spec(scale)
    out = Path(out_dir)
    npts = len(spec.points())
    w, t = local_cluster_size(npts, workers, threads_per_worker) if executor == "dask" else (1, threads_per_worker)
    df = run_sweep(spec, out, scheduler=scheduler, workers=workers, threads_per_worker=threads_per_worker,
                   progress=progress, executor=executor)
    t1 = time.perf_counter()
    figs = make_figures(df, out / "figures", run_dirs=out)
    t2 = time.perf_counter()
    timing = {"sweep_wall_s": t1 - t0, "figures_wall_s": t2 - t1, "wall_s": t2 - t0,
              "cluster": (f"scheduler {scheduler}" if scheduler is not None else
                          f"{w} × {t}" if executor == "dask" else f"serial, {t or 'default'} threads")}
    report = write_report(df, out, figs, timing, spec, scale)
    t3 = time.perf_counter()
    n_failed = int((df["status"] == "failed").sum())
    notes = {k: "; ".join(v) for k, v in figs["notes"].items() if v}
    return {"n_runs": len(df), "n_failed": n_failed, "sweep_wall_s": t1 - t0, "figures_wall_s": t3 - t1,
            "figure_only_s": t2 - t1, "wall_s": t3 - t0, "report": str(report), "figures": figs["figures"],
            "figure_notes": notes, "errors": figs["errors"]}
