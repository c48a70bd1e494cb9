"""Analyses of an impact run file: read the arrays, call :func:`analyze_arrays`.

The run's own stopping result (the criterion that ended the stopping phase of
the run, :mod:`granmech.impact`) is the one reported under ``stopped``,
``t_stop``, ``stop_criterion`` and the penetration depths; the stopping
analysis' own re-detection on the time series is kept under ``analysis_*``
keys for comparison.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import iter_frames, load_run
from ..state import GRAIN
from ._geometry import Frame
from .ejecta import Ejecta
from .summary import analyze_arrays

#: keys taken from the run's own result
RUN_STOP_KEYS = ("stopped", "t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R")


def _free_target_mass(run: dict, cfg: dict) -> float | None:
    """The mass of the target's grains [kg] when the target is free (no
    gravity, nothing held: its momentum is what the projectile lost), else None."""
    if cfg.get("gravity", 0.0) != 0.0 or cfg.get("hold_bottom_R", 0.0) != 0.0:
        return None
    first = Frame.coerce(run["first"])
    m = first.masses(run["material"].density)
    return float(np.sum(m[first.types == GRAIN]))


def analyze_run(path: str | Path, figures_dir: str | Path | None = None) -> dict:
    """Every analysis of one run file as a flat dict (see :data:`SUMMARY_KEYS`)."""
    run = load_run(path)
    res, cfg, box = run["result"], run["config"], run["box"]
    v0 = float(cfg["v"])
    out = analyze_arrays(run["projectile"], run["first"], run["last"], box.lx, box.ly,
                         float(res["z_surface"]), float(res["R"]), float(res["projectile_radius"]),
                         float(res["projectile_mass"]), v0, ledger=run["ledger"], E_th=float(cfg["E_th"]),
                         figures_dir=figures_dir, density=run["material"].density,
                         stopping={"plateau_depth_R": cfg["plateau_depth_R"],
                                   "plateau_window": cfg["plateau_window"]},
                         creep={"target_mass": _free_target_mass(run, cfg)})
    reasons = out.setdefault("reasons", {})
    for k in RUN_STOP_KEYS:
        out[f"analysis_{k}"] = out.get(k)
        out[k] = res.get(k)
        reasons.pop(k, None)
        if out[k] is None and k != "stopped":
            reasons[k] = "the projectile did not stop before t_max" if not res.get("stopped") else "not recorded"
    for k in ("t_stop_eth", "depth_eth_R", "t_stop_plateau", "depth_plateau_R", "t_end", "end_reason",
              "bottom_warning", "wall_s", "cpu_s", "steps"):
        out[f"run_{k}"] = res.get(k)
    out["v0"] = v0
    out["run_complete"] = run["complete"]
    out["n_grains"] = int(np.sum(run["first"].types == 1))
    return out


def ejecta_after_stop(path: str | Path, ejecta: dict | None = None) -> list[dict]:
    """The ejecta statistics (:class:`~granmech.analysis.ejecta.Ejecta`) at every frame from
    the stop on, in time order: one dict of its results per frame, with ``t`` [s] and
    ``t_after_stop`` [s] (frames at fixed times after the stop: ImpactConfig.frames_after_stop).
    Empty when the projectile did not stop."""
    run = load_run(path)
    res, cfg = run["result"], run["config"]
    if not res.get("stopped"):
        return []
    t_stop = float(res["t_stop"])
    rows = []
    for frame in iter_frames(path):
        if frame.time < t_stop * (1.0 - 1e-12):   # the stop's own frame is taken at t_stop itself
            continue
        e = Ejecta(float(res["z_surface"]), float(res["R"]), v0=float(cfg["v"]), density=run["material"].density,
                   **(ejecta or {})).compute(frame, run["box"].lx, run["box"].ly, initial=run["first"])
        rows.append({"t": frame.time, "t_after_stop": frame.time - t_stop, **e.results()})
    return rows
