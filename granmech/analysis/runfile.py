"""Analyses of an impact run file: read the arrays, call :func:`analyze_arrays`.

The run's own stopping result (the criterion that ended the stopping phase of
the run, :mod:`granmech.impact`) is the one reported under ``stopped``,
``t_stop``, ``stop_criterion`` and the penetration depths; the stopping
analysis' own re-detection on the time series is kept under ``analysis_*``
keys for comparison.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import open_run, read_box, read_dict_attrs, read_frame, read_material
from ..state import PROJECTILE
from ._geometry import Frame
from .summary import analyze_arrays

#: keys taken from the run's own result
RUN_STOP_KEYS = ("stopped", "t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R")


def load_run(path: str | Path) -> dict:
    """The arrays and metadata of an impact run file (SI)."""
    path = Path(path)
    with open_run(path, kind="impact") as f:
        for grp in ("projectile", "ledger", "result", "config", "frames"):
            if grp not in f:
                raise ValueError(f"'{path}' is an impact run without /{grp}: the file is incomplete")
        projectile = {k: f["projectile"][k][()] for k in f["projectile"]}
        ledger = {k: f["ledger"][k][()] for k in f["ledger"]}
        result = read_dict_attrs(f["result"])
        config = json.loads(f["config"].attrs["json"])
        material = read_material(f)
        box = read_box(f)
        complete = bool(f.attrs.get("complete", False))
    first = read_frame(path, "first")
    last = read_frame(path, "last")
    return {"projectile": projectile, "ledger": ledger, "result": result, "config": config,
            "material": material, "box": box, "first": first, "last": last, "complete": complete}


def _free_target_mass(run: dict, cfg: dict) -> float | None:
    """The mass of everything but the projectile [kg] when the target is free (no
    gravity, nothing held: its momentum is what the projectile lost), else None."""
    if cfg.get("gravity", 0.0) != 0.0 or cfg.get("hold_bottom_R", 0.0) != 0.0:
        return None
    first = Frame.coerce(run["first"])
    m = first.masses(run["material"].density)
    return float(np.sum(m[first.types != PROJECTILE]))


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
              "bottom_warning", "wall_s", "steps"):
        out[f"run_{k}"] = res.get(k)
    out["v0"] = v0
    out["run_complete"] = run["complete"]
    out["n_grains"] = int(np.sum(run["first"].types == 1))
    return out
