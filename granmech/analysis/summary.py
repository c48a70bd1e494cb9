"""All analyses of one impact run from plain arrays, as one flat dict (the results table row).

:func:`analyze_arrays` runs :class:`~granmech.analysis.stopping.Stopping`,
:class:`~granmech.analysis.creep.Creep`,
:class:`~granmech.analysis.crater.Crater`,
:class:`~granmech.analysis.compaction.Compaction`,
:class:`~granmech.analysis.ejecta.Ejecta` and
:class:`~granmech.analysis.energy.EnergyBudget` and merges their scalar
results. A value that cannot be computed is ``None`` and ``reasons[key]`` says
why. The keys with their units are listed in :data:`SUMMARY_KEYS` and in
docs/analysis.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..material import SILICA, ParameterError
from ..state import PROJECTILE_GRAIN
from ._geometry import Frame
from .compaction import Compaction
from .crater import Crater
from .creep import CREEP_KEYS, Creep
from .ejecta import Ejecta
from .energy import EnergyBudget
from .figures import save
from .projectile import PROJECTILE_KEYS, ProjectileFragments
from .stopping import Stopping

#: Generation of the analyses' definitions, raised when a default measure changes meaning so
#: that a sweep recomputes its stored analyses from the run files (2: ``crater_diameter_R`` and
#: ``crater_aspect_ratio`` follow the open cavity, docs/analysis.md §2).
ANALYSIS_VERSION = 2

#: The guaranteed keys of the summary and their units.
SUMMARY_KEYS = {
    "stopped": "bool",
    "t_stop": "s",
    "stop_criterion": "'E_th' | 'plateau'",
    "penetration_depth_R": "R (projectile centre below the original surface)",
    "penetration_depth_tip_R": "R (leading point)",
    "poncelet_alpha": "-",
    "poncelet_alpha_err": "-",
    "poncelet_f": "kg m^(1-alpha) s^(alpha-2)",
    "m_over_f": "m (alpha = 2 fit)",
    "creep_onset_v": "m/s (relative to the target; None: no creep stage)",
    "creep_depth_gain_R": "R",
    "crater_diameter_R": "R (the open hole's width 5 R below the original surface)",
    "crater_depth_R": "R",
    "crater_aspect_ratio": "- (depth/diameter)",
    "crater_emptied_diameter_R": "R (every emptied cell, extrapolated to the surface)",
    "crater_emptied_aspect_ratio": "- (depth/emptied diameter)",
    "crater_volume_R3": "R^3",
    "compaction_max": "- (filling-factor change)",
    "compaction_width_R": "R",
    "ejecta_yield": "grains",
    "ejecta_thompson_U": "J",
    "ejecta_maxwell_T": "K",
    "ejecta_max_speed_over_v0": "-",
    "ejecta_max_depth_R": "R",
    "ejecta_angle_peak_deg": "deg",
    "ejecta_cluster_fraction": "-",
    "ejecta_largest_cluster": "grains",
    "energy_balance_residual": "- (fraction of the projectile's initial energy)",
}


def impact_axis(first: Frame, projectile: dict, lx: float, ly: float,
                z_surface: float | None = None, R_p: float = 0.0) -> tuple[float, float]:
    """The impact axis (x0, y0) [m], vertical: on an oblique path (the series' first velocity
    has a lateral part), where the straight path of the projectile's lowest point (``R_p`` [m]
    below the first sample's centre) crosses the original surface ``z_surface``; else the
    projectile's position in the first frame, else the first sample of the series' x, y,
    else the box centre."""
    ser = {k: np.asarray(projectile[k], dtype=float) for k in ("x", "y", "z", "vx", "vy", "vz")
           if projectile.get(k) is not None and len(projectile[k])}
    if z_surface is not None and len(ser) == 6 and (ser["vx"][0] or ser["vy"][0]) and ser["vz"][0] < 0:
        t = (ser["z"][0] - R_p - z_surface) / -ser["vz"][0]
        return float((ser["x"][0] + ser["vx"][0] * t) % lx), float((ser["y"][0] + ser["vy"][0] * t) % ly)
    p = first.projectile_index
    if p is not None:
        return float(first.x[p, 0] % lx), float(first.x[p, 1] % ly)
    if "x" in ser and "y" in ser:
        return float(ser["x"][0] % lx), float(ser["y"][0] % ly)
    return 0.5 * lx, 0.5 * ly


def _speed(projectile: dict) -> np.ndarray | None:
    if projectile.get("v") is not None:
        return np.abs(np.asarray(projectile["v"], dtype=float))
    if all(projectile.get(k) is not None for k in ("vx", "vy", "vz")):
        return np.sqrt(sum(np.asarray(projectile[k], dtype=float) ** 2 for k in ("vx", "vy", "vz")))
    return None


def analyze_arrays(projectile: dict, first, last, lx: float, ly: float, z_surface: float, R: float,
                   R_p: float, m_p: float, v0: float, ledger: dict | None = None, E_th: float = 1e-16, *,
                   axis: tuple | None = None, figures_dir: str | Path | None = None, figure_format: str = "png",
                   density: float = SILICA.density, strict: bool = False, stopping: dict | None = None,
                   crater: dict | None = None, compaction: dict | None = None, ejecta: dict | None = None,
                   creep: dict | None = None) -> dict:
    """Every measurement of one impact (docs/model.md §5) as a flat, JSON-serialisable dict.

    Parameters (SI)
    ---------------
    projectile : series dict: ``t`` [s], ``z`` [m], ``vz`` [m/s]; optional ``v`` (speed)
        or ``vx``, ``vy``; ``ke`` [J]; ``x``, ``y`` [m]
    first, last : the first and the last frame, dicts of arrays (``x``, ``v``, ``radius``,
        ``ids``, ``types``; optional ``mass``) or :class:`~granmech.analysis._geometry.Frame`
    lx, ly : periodic box lengths [m]
    z_surface : original target surface (top face of the build volume) [m]
    R, R_p, m_p : grain radius [m], projectile radius [m], projectile mass [kg]
    v0 : impact speed [m/s]
    ledger : energy ledger dict (see :mod:`granmech.analysis.energy`), optional
    E_th : stopping threshold [J]
    axis : impact axis (x0, y0) [m] (default: :func:`impact_axis`)
    figures_dir : if given, every figure is written there; the paths are in ``figures``
    strict : re-raise errors of an analysis (default: record them in ``reasons``)
    stopping, crater, compaction, ejecta, creep : extra keyword options of each analysis
        (``creep={"target_mass": M}`` [kg] measures the creep against a free target's
        centre of mass; without it, in the lab frame)

    Returns the keys of :data:`SUMMARY_KEYS` and every other scalar result of the
    analyses, plus ``reasons`` {key: why it is None}, ``impact_axis`` [m] and
    ``figures`` (list of written files; empty without ``figures_dir``).
    """
    first, last = Frame.coerce(first), Frame.coerce(last)
    for name, val, unit in (("lx", lx, "m"), ("ly", ly, "m"), ("R", R, "m"), ("R_p", R_p, "m"),
                            ("m_p", m_p, "kg"), ("v0", v0, "m/s")):
        if not (isinstance(val, (int, float, np.floating)) and math.isfinite(val) and val > 0):
            raise ParameterError(f"{name} must be a positive number in {unit}, got {val!r}")
    ax = tuple(axis) if axis is not None else impact_axis(first, projectile, lx, ly, z_surface, R_p)
    out: dict = {}
    reasons: dict = {}
    figs: dict = {}

    def run(name, keys, fn):
        try:
            obj = fn()
        except Exception as exc:  # noqa: BLE001 - one failing analysis must not hide the others
            if strict:
                raise
            for k in keys:
                out[k] = None
                reasons[k] = f"{name} failed: {type(exc).__name__}: {exc}"
            return None
        out.update(obj.results())
        reasons.update(obj.reasons)
        figs[name] = obj
        return obj

    run("stopping", [k for k in SUMMARY_KEYS if k.startswith(("stop", "t_stop", "penetration", "poncelet", "m_over"))],
        lambda: Stopping(m_p, R, R_p, z_surface, E_th, v0, **(stopping or {})).compute(
            projectile["t"], projectile["z"], v=_speed(projectile), vz=projectile.get("vz"),
            ke=projectile.get("ke")))
    run("creep", list(CREEP_KEYS),
        lambda: Creep(m_p, R, z_surface, **(creep or {})).compute(
            projectile["t"], projectile["z"], -v0, t_start=out.get("adhesion_onset_t"), t_end=out.get("t_stop")))
    run("crater", [k for k in SUMMARY_KEYS if k.startswith("crater")],
        lambda: Crater(R, z_surface, **(crater or {})).compute(last, lx, ly, ax, initial=first))
    comp = dict(compaction or {})
    comp_radius = comp.pop("radius", R_p)
    run("compaction", [k for k in SUMMARY_KEYS if k.startswith("compaction")],
        lambda: Compaction(R, z_surface, comp_radius, **comp).compute(last, first, lx, ly, ax))
    run("ejecta", [k for k in SUMMARY_KEYS if k.startswith("ejecta")],
        lambda: Ejecta(z_surface, R, v0=v0, density=density, **(ejecta or {})).compute(last, lx, ly, initial=first))
    if first.types is not None and np.any(first.types == PROJECTILE_GRAIN):
        run("projectile", list(PROJECTILE_KEYS),
            lambda: ProjectileFragments(R, z_surface).compute(last, lx, ly, initial=first))
    if ledger is None:
        out["energy_balance_residual"] = None
        reasons["energy_balance_residual"] = "no energy ledger given"
    else:
        run("energy", ["energy_balance_residual"], lambda: EnergyBudget().compute(ledger))
    for k in SUMMARY_KEYS:
        if k not in out:
            out[k] = None
            reasons.setdefault(k, "not computed")
    out["impact_axis"] = [float(ax[0]), float(ax[1])]
    out["reasons"] = {k: v for k, v in reasons.items() if k in out and out[k] is None}
    written = []
    if figures_dir is not None:
        d = Path(figures_dir)
        names = {"stopping": "stopping", "creep": "creep", "crater": "crater_section", "compaction": "compaction",
                 "ejecta": "ejecta", "energy": "energy_budget", "projectile": "projectile_fragments"}
        for name, obj in figs.items():
            try:
                written.append(save(obj.figure(), d / f"{names[name]}.{figure_format}"))
            except Exception as exc:  # noqa: BLE001
                if strict:
                    raise
                out["reasons"][f"figure_{name}"] = f"figure failed: {type(exc).__name__}: {exc}"
    out["figures"] = written
    return out
