"""Reading the run files of the table's rows (``runs/<key>/run.h5``, docs/file-format.md).

:class:`RunFiles` finds and loads them, :func:`run_geometry` gives what every
figure needs from one run, :func:`pooled_ejecta` pools the ejecta of several
runs (docs/analysis.md, "4. Ejecta").
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["RunFiles", "run_geometry", "projectile_speed", "pooled_ejecta"]


class RunFiles:
    """Lazy access to the run files of the table's rows (``run_dirs``: key -> directory, or the sweep directory)."""

    def __init__(self, df, run_dirs):
        self.df = df
        self.dirs = {}
        if isinstance(run_dirs, Mapping):
            self.dirs = {k: Path(v) for k, v in run_dirs.items()}
        elif run_dirs is not None:
            base = Path(run_dirs)
            for key, rd in zip(df.get("key", []), df.get("run_dir", [])):
                self.dirs[key] = base / str(rd)
        self._cache: dict[str, dict] = {}

    def path(self, key: str) -> Path | None:
        """The run file of ``key``, None if there is none."""
        d = self.dirs.get(key)
        if d is None:
            return None
        p = d / "run.h5" if d.is_dir() or not d.suffix else d
        return p if p.exists() else None

    def load(self, key: str) -> dict | None:
        """The run of ``key`` (:func:`granmech.analysis.runfile.load_run`); one run is kept in memory."""
        if key in self._cache:
            return self._cache[key]
        p = self.path(key)
        if p is None:
            return None
        from ..io import load_run

        run = load_run(p)
        self._cache = {key: run}  # keep one run in memory
        return run


def run_geometry(run: dict) -> dict:
    """Grain radius R, surface height, projectile radius [m] and mass [kg], box [m], impact axis, v0, E_th (SI)."""
    from ..analysis import Frame, impact_axis

    res, box = run["result"], run["box"]
    proj = run["projectile"]
    axis = impact_axis(Frame.coerce(run["first"]), proj, box.lx, box.ly)
    return {"R": float(res["R"]), "z_surface": float(res["z_surface"]), "R_p": float(res["projectile_radius"]),
            "m_p": float(res["projectile_mass"]), "lx": box.lx, "ly": box.ly, "axis": axis,
            "v0": float(run["config"]["v"]), "E_th": float(run["config"]["E_th"])}


def projectile_speed(proj: dict) -> np.ndarray:
    """|v| [m/s] of the projectile's time series."""
    return np.sqrt(sum(np.asarray(proj[k], dtype=float) ** 2 for k in ("vx", "vy", "vz")))


def pooled_ejecta(runs: RunFiles, rows: list[dict]):
    """The EjectaSample of every run in ``rows`` pooled, and the number of run files read."""
    from ..analysis.ejecta import Ejecta, EjectaSample

    samples = []
    for row in rows:
        run = runs.load(row["key"])
        if run is None:
            continue
        g = run_geometry(run)
        ej = Ejecta(g["z_surface"], g["R"], v0=g["v0"], density=run["material"].density)
        ej.compute(run["last"], g["lx"], g["ly"], initial=run["first"])
        samples.append(ej.sample)
    return EjectaSample.pooled(samples), len(samples)
