r"""The reference study of Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), as a built-in sweep.

:func:`paper_spec` gives the sweep at one of three scales, :func:`make_figures`
draws the multi-run figures fig01-fig11 from the results table (and the run
files), :func:`write_report` the Markdown report with the table of fitted
constants, and :func:`run_paper` does all of it (``granmech paper``).

The study (docs/model.md §6)
-------------------
* block ``speed``: the five filling factors 0.191, 0.228, 0.267, 0.307, 0.347
  x the impact speeds (full: 1, 2, 4, 7, 12, 20, 30 m/s), central impact,
  gamma = 50 mJ/m^2; one target per filling factor, its height chosen per phi
  so that the 30 m/s projectile stops well above the bottom;
* block ``repeats``: nine impacts at phi = 0.267, 30 m/s on the same target,
  offsets drawn uniformly in a disc of 3 R (``random_offset_R = 3``, impact
  seeds 0..8) -- the error bars of the table;
* block ``gamma``: gamma = 2, 5, 10, 20, 50, 100, 200 mJ/m^2 at phi = 0.307,
  30 m/s, each gamma with its own target (docs/model.md §3), deeper for low gamma. The
  50 mJ/m^2 point is the ``speed`` block's 0.307 / 30 m/s run (same key).

Scales (:data:`SCALES`): ``full`` is the paper's box (93 R side); ``reduced``
a 40 R box with four speeds (1, 3, 10, 30 m/s) planned for about an hour on
2 cores; ``tiny`` 16 R boxes, two speeds, two filling factors, two repeats,
two gammas and a short t_max -- minutes, for CI and for trying it out (the
projectile does not stop in most tiny runs: the figures then say so).
Heights and the planning numbers are in :data:`SCALES` and docs/study.md.

Every figure labels its axes with units; where a quantity is null in the
table (a run that did not stop has no penetration depth, a run without ejecta
no Thompson U) the figure plots what exists and says what is missing; nothing
is filled in.
"""

from __future__ import annotations

import io as _io
import json
import math
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .material import Material, ParameterError
from .study import Block, SweepSpec, run_sweep

__all__ = ["PHIS", "GAMMAS", "SCALES", "paper_spec", "make_figures", "fitted_constants", "write_report",
           "run_paper"]

#: The paper's filling factors.
PHIS = (0.191, 0.228, 0.267, 0.307, 0.347)
#: Surface energies of the adhesion study [J/m^2].
GAMMAS = (0.002, 0.005, 0.010, 0.020, 0.050, 0.100, 0.200)
#: phi and speed of the repeated impacts and of the adhesion study.
REPEAT_PHI, REPEAT_V, REPEAT_N, REPEAT_OFFSET_R = 0.267, 30.0, 9, 3.0
GAMMA_PHI, GAMMA_V = 0.307, 30.0

#: Default plateau criterion of ImpactConfig: depth change [R] over the window [s].
PLATEAU_DEPTH_R, PLATEAU_WINDOW = 0.2, 2e-6

#: The scales.  heights_phi: target height [R] per phi (speed and repeats
#: blocks); heights_gamma: per gamma (adhesion block; missing -> the phi's);
#: impact: ImpactConfig values common to every run; plateau: "drift" applies
#: :func:`drift_plateau_R` (small boxes), "default" keeps ImpactConfig's.
SCALES: dict[str, dict[str, Any]] = {
    "full": {
        "side_R": 93.0,
        "phis": PHIS,
        "speeds": (1.0, 2.0, 4.0, 7.0, 12.0, 20.0, 30.0),
        "heights_phi": {0.191: 110.0, 0.228: 100.0, 0.267: 93.0, 0.307: 93.0, 0.347: 93.0},
        "repeats": REPEAT_N,
        "gammas": GAMMAS,
        "heights_gamma": {0.002: 150.0, 0.005: 130.0, 0.010: 115.0, 0.020: 100.0},
        "impact": {"t_max": 60e-6, "t_after_stop": 2e-6, "frame_every": 5e-6},
        "plateau": "default",
    },
    "reduced": {
        "side_R": 40.0,
        "phis": PHIS,
        "speeds": (1.0, 3.0, 10.0, 30.0),
        "heights_phi": {0.191: 85.0, 0.228: 70.0, 0.267: 58.0, 0.307: 50.0, 0.347: 44.0},
        "repeats": REPEAT_N,
        "gammas": GAMMAS,
        "heights_gamma": {0.002: 80.0, 0.005: 72.0, 0.010: 64.0, 0.020: 58.0, 0.100: 46.0, 0.200: 44.0},
        "impact": {"t_max": 25e-6, "t_after_stop": 1e-6, "frame_every": 5e-6},
        "plateau": "drift",
    },
    "tiny": {
        "side_R": 16.0,
        "phis": (0.191, 0.267, 0.347),
        "speeds": (2.0, 30.0),
        "heights_phi": {0.191: 60.0, 0.267: 40.0, 0.347: 32.0},
        "repeats": 2,
        "gammas": (0.005, 0.050),
        "heights_gamma": {0.005: 50.0},
        "repeat_phi": 0.267,
        "gamma_phi": 0.347,
        "impact": {"t_max": 12e-6, "t_after_stop": 0.5e-6, "frame_every": 2e-6, "plateau_window": 1e-6},
        "plateau": "drift",
    },
}


def drift_speed(n_grains: int, v: float, projectile_radius_R: float = 3.0) -> float:
    """The common speed m_p v / (M + m_p) [m/s] of projectile and target once all momentum is shared.

    The target is free (periodic in x, y, open in z, no gravity, nothing held),
    so the projectile can never come to rest in the laboratory frame: it ends
    moving with the target at this speed (projectile mass 27 grain masses).
    The energy criterion (v_th = 0.045 m/s) can only trigger when this is
    below v_th, i.e. for M > m_p (v / v_th - 1): 18 000 grains at 30 m/s.
    """
    mp = projectile_radius_R ** 3
    return mp * v / (n_grains + mp)


def drift_plateau_R(n_grains: int, v: float, window: float = PLATEAU_WINDOW,
                    radius: float = Material().radius, projectile_radius_R: float = 3.0) -> float:
    """The plateau depth [R] of the ``"drift"`` rule: the default threshold speed
    (0.2 R per 2 µs = 0.076 m/s) or twice the drift speed, whichever is larger,
    times the window.  A projectile whose mean speed over the window is below
    it moves (at most) with the target's bulk: it has stopped relative to the
    target.  Rounded up to 0.01 R; a documented rule, the same for every run."""
    v_pl = max(PLATEAU_DEPTH_R * radius / PLATEAU_WINDOW, 2.0 * drift_speed(n_grains, v, projectile_radius_R))
    return math.ceil(100.0 * v_pl * window / radius) / 100.0


def paper_spec(scale: str = "reduced") -> SweepSpec:
    """The study as a :class:`~granmech.study.SweepSpec` (blocks ``speed``, ``repeats``, ``gamma``)."""
    from .target import n_grains_for

    if scale not in SCALES:
        raise ParameterError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    side, imp = sc["side_R"], dict(sc["impact"])
    window = imp.get("plateau_window", PLATEAU_WINDOW)
    mat = Material()

    def run_fixed(phi, height, v):
        f = {"side_R": side, "height_R": height, **imp}
        if sc["plateau"] == "drift":
            f["plateau_depth_R"] = max(imp.get("plateau_depth_R", PLATEAU_DEPTH_R) * window / PLATEAU_WINDOW,
                                       drift_plateau_R(n_grains_for(mat, phi, side, height), v, window))
        return f

    blocks = []
    for phi in sc["phis"]:
        h = sc["heights_phi"][phi]
        for v in sc["speeds"]:
            blocks.append(Block("speed", grid={"phi": [phi], "v": [v]}, fixed=run_fixed(phi, h, v)))
    rphi = sc.get("repeat_phi", REPEAT_PHI)
    blocks.append(Block("repeats", grid={"phi": [rphi], "v": [REPEAT_V], "repeat": [sc["repeats"]]},
                        fixed={**run_fixed(rphi, sc["heights_phi"][rphi], REPEAT_V),
                               "random_offset_R": REPEAT_OFFSET_R}))
    gphi = sc.get("gamma_phi", GAMMA_PHI)
    for g in sc["gammas"]:
        h = sc["heights_gamma"].get(g, sc["heights_phi"].get(gphi))
        blocks.append(Block("gamma", grid={"phi": [gphi], "v": [GAMMA_V], "gamma": [g]},
                            fixed=run_fixed(gphi, h, GAMMA_V)))
    return SweepSpec(blocks=blocks, name=f"paper-{scale}")


# =========================================================================
# table helpers
# =========================================================================

def _in_block(df, name: str):
    if "blocks" not in df:
        return np.zeros(len(df), dtype=bool)
    return df["blocks"].astype(str).str.split(";").apply(lambda b: name in b).to_numpy()


def _ok(df):
    return df[df["status"] != "failed"] if "status" in df else df


def _num(df, col: str) -> np.ndarray:
    """A column as float (None/missing -> NaN); a missing column is all NaN."""
    if col not in df:
        return np.full(len(df), np.nan)
    vals = []
    for v in df[col].tolist():
        try:
            f = float(v) if v is not None and not isinstance(v, str) else float("nan")
        except (TypeError, ValueError):
            f = float("nan")
        vals.append(f)
    return np.asarray(vals, dtype=float)


def _mean_sd(x) -> tuple[float | None, float | None, int]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return None, None, 0
    return float(x.mean()), (float(x.std(ddof=1)) if len(x) > 1 else None), len(x)


def _fmt(v, sd=None, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    s = f"{v:.{digits}g}"
    if sd is not None and math.isfinite(sd):
        s += f" ± {sd:.2g}"
    return s


def _missing_note(df, col: str, what: str) -> str | None:
    vals = _num(df, col)
    n_miss = int(np.sum(~np.isfinite(vals)))
    if not n_miss:
        return None
    reasons = set()
    if "reasons" in df:
        for r, v in zip(df["reasons"].tolist(), vals):
            if not np.isfinite(v) and isinstance(r, str):
                with_reason = json.loads(r).get(col)
                if with_reason:
                    reasons.add(with_reason.split(";")[0][:90])
    extra = f" ({'; '.join(sorted(reasons)[:2])})" if reasons else ""
    return f"{what}: {n_miss} of {len(vals)} runs have no value{extra}"


def _note_fig(fig, notes: list[str]) -> None:
    if notes:
        import textwrap

        text = textwrap.fill("not plotted: " + " | ".join(notes), width=int(fig.get_figwidth() * 17))
        fig.text(0.01, -0.01, text, fontsize=6.5, color="0.3", va="top", ha="left")


# =========================================================================
# run files
# =========================================================================

class _Runs:
    """Lazy access to the run files of the table's rows (``run_dirs``: key -> directory)."""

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
        d = self.dirs.get(key)
        if d is None:
            return None
        p = d / "run.h5" if d.is_dir() or not d.suffix else d
        return p if p.exists() else None

    def load(self, key: str) -> dict | None:
        if key in self._cache:
            return self._cache[key]
        p = self.path(key)
        if p is None:
            return None
        from .analysis.runfile import load_run

        run = load_run(p)
        self._cache = {key: run}  # keep one run in memory
        return run


def _geometry(run: dict) -> dict:
    from .analysis._geometry import Frame
    from .analysis.summary import impact_axis

    res, box = run["result"], run["box"]
    proj = run["projectile"]
    axis = impact_axis(Frame.coerce(run["first"]), proj, box.lx, box.ly)
    return {"R": float(res["R"]), "z_surface": float(res["z_surface"]), "R_p": float(res["projectile_radius"]),
            "m_p": float(res["projectile_mass"]), "lx": box.lx, "ly": box.ly, "axis": axis,
            "v0": float(run["config"]["v"]), "E_th": float(run["config"]["E_th"])}


def _speed(proj: dict) -> np.ndarray:
    return np.sqrt(sum(np.asarray(proj[k], dtype=float) ** 2 for k in ("vx", "vy", "vz")))


def _fig_to_array(fig) -> np.ndarray:
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    buf.seek(0)
    import matplotlib.image as mpimg

    return mpimg.imread(buf)


# =========================================================================
# figures
# =========================================================================

def _label(row) -> str:
    g = row.get("gamma")
    s = f"φ = {row.get('phi'):.3f}, v = {row.get('v'):g} m/s"
    if g is not None and abs(float(g) - 0.05) > 1e-12:
        s += f", γ = {1e3 * float(g):g} mJ/m²"
    return s


def _pick(df, block: str, phi=None, v=None, prefer_repeat0=True):
    """The first non-failed row of a block (closest phi / v when given)."""
    sub = _ok(df)[_in_block(_ok(df), block)]
    if len(sub) == 0:
        return None
    score = np.zeros(len(sub))
    if phi is not None:
        score += np.abs(_num(sub, "phi") - phi) * 100
    if v is not None:
        score += np.abs(np.log(_num(sub, "v") / v))
    if prefer_repeat0:
        score += _num(sub, "repeat") * 1e-3
    return sub.iloc[int(np.argmin(score))].to_dict()


def fig01_target(runs: _Runs, row: dict | None, az_deg: float = 35.0, el_deg: float = 22.0):
    """The target with the projectile above it: an orthographic 3D rendering, grains to scale."""
    from matplotlib.collections import EllipseCollection
    from matplotlib import cm

    from .analysis.figures import new_figure, note

    fig, ax = new_figure(1, 1, width=8.0, height=7.0)
    run = runs.load(row["key"]) if row is not None else None
    if run is None:
        note(ax, "no run file for the target view")
        ax.set_xlabel("projected horizontal [R]")
        ax.set_ylabel("projected vertical [R]")
        return fig, ["fig01: no run file"]
    first = run["first"]
    g = _geometry(run)
    R = g["R"]
    X = np.array(first.x, dtype=float) / R
    X[:, 0] -= 0.5 * g["lx"] / R
    X[:, 1] -= 0.5 * g["ly"] / R
    r = np.asarray(first.radius) / R
    types = np.asarray(first.types)
    a, e = math.radians(az_deg), math.radians(el_deg)
    u = np.array([-math.sin(a), math.cos(a), 0.0])
    w = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    dvec = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    su, sw, sd = X @ u, X @ w, X @ dvec
    order = np.argsort(sd)  # far first: painter's algorithm
    from matplotlib.colors import ListedColormap, Normalize

    zmin, zmax = X[types == 1, 2].min(), X[types == 1, 2].max()
    cmap = ListedColormap(cm.YlOrBr(np.linspace(0.8, 0.2, 256)))
    norm = Normalize(zmin, zmax)
    base = cmap(norm(X[:, 2]))
    shade = 0.55 + 0.45 * (sd - sd.min()) / max(np.ptp(sd), 1e-9)
    colors = base.copy()
    colors[:, :3] *= shade[:, None]
    colors[types == 2] = (0.55, 0.08, 0.08, 1.0)
    coll = EllipseCollection(2 * r[order], 2 * r[order], np.zeros(len(order)), units="xy",
                             offsets=np.column_stack([su[order], sw[order]]), offset_transform=ax.transData,
                             facecolors=colors[order], edgecolors=(0, 0, 0, 0.35), linewidths=0.15)
    ax.add_collection(coll)
    cb = fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.6, pad=0.02)
    cb.set_label("grain height z [R] (shaded by distance from the viewer)")
    # the build volume's edges
    hx, hy, zh = 0.5 * g["lx"] / R, 0.5 * g["ly"] / R, g["z_surface"] / R
    corners = np.array([[sx * hx, sy * hy, z] for z in (0.0, zh) for sx in (-1, 1) for sy in (-1, 1)])
    edges = [(0, 1), (0, 2), (1, 3), (2, 3), (4, 5), (4, 6), (5, 7), (6, 7), (0, 4), (1, 5), (2, 6), (3, 7)]
    for i, j in edges:
        p, q = corners[i], corners[j]
        ax.plot([p @ u, q @ u], [p @ w, q @ w], color="0.4", lw=0.6, zorder=0)
    pad = 2.0
    ax.set_xlim(min(su.min(), (corners @ u).min()) - pad, max(su.max(), (corners @ u).max()) + pad)
    ax.set_ylim(min(sw.min(), (corners @ w).min()) - pad, max(sw.max(), (corners @ w).max()) + pad)
    ax.set_aspect("equal")
    ax.grid(False)
    # scale bar and axis triad
    L = 5.0 if hx <= 8 else (10.0 if hx <= 30 else 20.0)
    x0, y0 = ax.get_xlim()[0] + 1.0, ax.get_ylim()[0] + 1.0
    ax.plot([x0, x0 + L], [y0, y0], color="k", lw=2.5)
    ax.text(x0 + L / 2, y0 + 0.6, f"{L:g} R = {L * R * 1e6:.3g} µm", ha="center", va="bottom", fontsize=8)
    span = max(np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()))
    k = max(3.0, 0.06 * span)
    tx, ty = ax.get_xlim()[0] + 1.5 * k, ax.get_ylim()[1] - 1.7 * k
    for vec, name in ((np.array([1.0, 0, 0]), "x"), (np.array([0, 1.0, 0]), "y"), (np.array([0, 0, 1.0]), "z")):
        ax.annotate("", xy=(tx + k * (vec @ u), ty + k * (vec @ w)), xytext=(tx, ty),
                    arrowprops=dict(arrowstyle="->", lw=1.0))
        ax.text(tx + 1.25 * k * (vec @ u), ty + 1.25 * k * (vec @ w), name, fontsize=8, ha="center",
                va="center")
    n_gr = int(np.sum(types == 1))
    ax.set_title(f"porous target, {_label(row)}: {n_gr} grains (radius R = {R * 1e6:.2f} µm), "
                 f"box {g['lx'] / R:.0f} x {g['ly'] / R:.0f} x {zh:.0f} R; projectile radius "
                 f"{g['R_p'] / R:g} R (dark red), {0.5:g} R above the highest grain\n"
                 f"orthographic view, azimuth {az_deg:g}°, elevation {el_deg:g}°; grains to scale", fontsize=8)
    ax.set_xlabel("projected horizontal coordinate [R]")
    ax.set_ylabel("projected vertical coordinate [R]")
    return fig, []


def fig02_stopping(runs: _Runs, row: dict | None):
    """The stopping law of one run: v(t) and 1/v - 1/v0 with the fits (Stopping.figure)."""
    from .analysis.figures import new_figure, note
    from .analysis.stopping import Stopping

    run = runs.load(row["key"]) if row is not None else None
    if run is None:
        fig, ax = new_figure()
        note(ax, "no run file for the stopping law")
        ax.set_xlabel("t [µs]")
        ax.set_ylabel("projectile speed v [m/s]")
        return fig, ["fig02: no run file"]
    g = _geometry(run)
    cfg = run["config"]
    p = run["projectile"]
    st = Stopping(g["m_p"], g["R"], g["R_p"], g["z_surface"], g["E_th"], g["v0"],
                  plateau_depth_R=cfg["plateau_depth_R"], plateau_window=cfg["plateau_window"])
    st.compute(p["t"], p["z"], v=_speed(p), vz=p.get("vz"), ke=p.get("ke"))
    fig = st.figure()
    r = st.results()
    notes = []
    if r.get("poncelet_alpha") is None:
        notes.append("no drag-law fit: " + st.reasons.get("poncelet_alpha", "")[:100])
    if r.get("t_stop") is None:
        notes.append("no stop within the run: " + st.reasons.get("t_stop", "")[:100])
    a = r.get("poncelet_alpha")
    mof = r.get("m_over_f_R")
    fig.suptitle(f"stopping law, {_label(row)}: α = {_fmt(a, r.get('poncelet_alpha_err'))}, "
                 f"m_p/f = {_fmt(mof)} R (α = 2 line)", fontsize=9)
    _note_fig(fig, notes)
    return fig, notes


def _series_by(df, group: str, x: str, y: str):
    """{group value: (x array, y array)} sorted by x, rows with NaN y dropped (counted)."""
    out = {}
    gv = _num(df, group)
    xv, yv = _num(df, x), _num(df, y)
    for val in sorted(set(gv[np.isfinite(gv)].tolist())):
        m = (gv == val) & np.isfinite(xv) & np.isfinite(yv)
        o = np.argsort(xv[m])
        out[val] = (xv[m][o], yv[m][o])
    return out


def _unstopped(df, group: str, x: str) -> dict:
    """{group value: (x, depth at the end of the run)} for the runs without a stop (no D)."""
    d = df[~np.isfinite(_num(df, "penetration_depth_R"))]
    return _series_by(d, group, x, "depth_final_R")


def _plot_unstopped(ax, groups: dict, colors, labels=None, transform=lambda x: x) -> int:
    """Open markers at the depth reached by t_max of runs that did not stop (a lower bound of D)."""
    n = 0
    for i, (c, (key, (x, y))) in enumerate(zip(colors, groups.items())):
        if len(x):
            lab = (labels[i] + ": " if labels else "") + "not stopped, depth at t_max (≥ D)"
            ax.plot(transform(x), y, "o", mfc="none", color=c, ms=5, label=lab)
            n += len(x)
    return n


def _logx(ax, values) -> None:
    """Logarithmic x axis with plain tick labels at the given values (speeds, gammas)."""
    from matplotlib import ticker

    ax.set_xscale("log")
    vals = sorted({float(v) for v in np.asarray(values, dtype=float).ravel() if np.isfinite(v) and v > 0})
    if vals:
        ax.set_xticks(vals)
        ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda x, _: f"{x:g}"))
        ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.set_xlim(vals[0] / 1.3, vals[-1] * 1.3)


def _legend(ax, loc: str = "best") -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc=loc, fontsize=6.5, framealpha=0.85)


def _cmap(n):
    from matplotlib import cm

    return [cm.viridis(i / max(n - 1, 1)) for i in range(n)]


def fig03_depth_speed(df):
    """D against v for each phi with the fits D = a + b ln v."""
    from .analysis.figures import new_figure, note
    from .analysis.stopping import fit_depth_log_speed

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    fig, (a1, a2) = new_figure(1, 2, width=11, height=4.2)
    notes = [n for n in [_missing_note(sp, "penetration_depth_R", "D")] if n]
    fits = {}
    groups = _series_by(sp, "phi", "v", "penetration_depth_R")
    cols = _cmap(len(groups))
    for c, (phi, (v, D)) in zip(cols, groups.items()):
        if len(v) == 0:
            continue
        a1.plot(v, D, "o", color=c, label=f"φ = {phi:.3f}")
        fit = fit_depth_log_speed(v, D)
        fits[phi] = fit
        if fit.get("slope") is not None:
            vv = np.geomspace(v.min(), v.max(), 50)
            a1.plot(vv, fit["intercept"] + fit["slope"] * np.log(vv), "-", color=c, lw=1.0)
    b = _series_by(sp, "phi", "v", "ballistic_depth_R")
    for c, (phi, (v, Db)) in zip(cols, b.items()):
        if len(v):
            a1.plot(v, Db, "x", color=c, ms=4, alpha=0.7)
    un = _unstopped(sp, "phi", "v")
    n_un = _plot_unstopped(a1, {k: un.get(k, (np.zeros(0), np.zeros(0))) for k in groups}, cols,
                           [f"φ = {k:.3f}" for k in groups])
    if not any(len(v) for v, _ in groups.values()):
        note(a1, "no run with a penetration depth" + (" (open: depth at t_max)" if n_un else ""))
    _logx(a1, _num(sp, "v"))
    a1.set_xlabel("impact speed v [m/s]")
    a1.set_ylabel("penetration depth D [R] (projectile centre)")
    a1.set_title("D against v; lines: D = a + b ln v\n×: ballistic prediction (m_p/f) ln(v/v_th)")
    if groups:
        _legend(a1, "upper left")
    ratio = _series_by(sp, "phi", "v", "depth_ratio_real_over_ballistic")
    for c, (phi, (v, q)) in zip(cols, ratio.items()):
        if len(v):
            a2.plot(v, q, "o-", color=c, label=f"φ = {phi:.3f}")
    if not any(len(v) for v, _ in ratio.values()):
        note(a2, "no run with both D and the ballistic prediction")
    a2.axhline(1.0, color="0.5", lw=0.8, ls="--")
    _logx(a2, _num(sp, "v"))
    a2.set_xlabel("impact speed v [m/s]")
    a2.set_ylabel(r"$D / D_{ballistic}$")
    a2.set_title("real over purely ballistic depth\n(< 1: adhesion helps to stop)")
    n = _missing_note(sp, "depth_ratio_real_over_ballistic", "D/D_ballistic")
    if n:
        notes.append(n)
    _note_fig(fig, notes)
    return fig, notes, fits


def fig04_depth_phi(df):
    """D against phi for each v with the 1/phi test."""
    from .analysis.figures import new_figure, note
    from .analysis.stopping import fit_depth_inverse_phi

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    fig, (a1, a2) = new_figure(1, 2, width=11, height=4.2)
    notes = [n for n in [_missing_note(sp, "penetration_depth_R", "D")] if n]
    groups = _series_by(sp, "v", "phi", "penetration_depth_R")
    fits = {}
    for c, (v, (phi, D)) in zip(_cmap(len(groups)), groups.items()):
        if len(phi) == 0:
            continue
        a1.plot(phi, D, "o", color=c, label=f"v = {v:g} m/s")
        a2.plot(1.0 / phi, D, "o", color=c, label=f"v = {v:g} m/s")
        fit = fit_depth_inverse_phi(phi, D)
        fits[v] = fit
        if fit.get("c") is not None:
            pp = np.linspace(phi.min(), phi.max(), 50)
            a1.plot(pp, fit["c"] / pp, "-", color=c, lw=1.0)
            a2.plot(1.0 / pp, fit["c"] / pp, "-", color=c, lw=1.0,
                    label=f"c = {fit['c']:.3g} R, p = {_fmt(fit['p'], fit['p_err'])}")
    un = _unstopped(sp, "v", "phi")
    cols4 = _cmap(len(groups))
    ung = {k: un.get(k, (np.zeros(0), np.zeros(0))) for k in groups}
    labs = [f"v = {k:g} m/s" for k in groups]
    _plot_unstopped(a1, ung, cols4, labs)
    _plot_unstopped(a2, ung, cols4, labs, transform=lambda x: 1.0 / x)
    if not any(len(p) for p, _ in groups.values()):
        note(a1, "no run with a penetration depth")
        note(a2, "no run with a penetration depth")
    a1.set_xlabel("filling factor φ")
    a1.set_ylabel("penetration depth D [R]")
    a1.set_title("D against φ; lines: D = c/φ")
    a2.set_xlabel("1/φ")
    a2.set_ylabel("penetration depth D [R]")
    a2.set_title("1/φ test: a line through 0 if D ∝ 1/φ\n(p: exponent of a free fit D ∝ φ^-p)")
    for a in (a1, a2):
        if groups:
            _legend(a, "best")
    a2.set_xlim(left=0)
    a2.set_ylim(bottom=0)
    _note_fig(fig, notes)
    return fig, notes, fits


def _crater_fig(runs: _Runs, row: dict):
    from .analysis.crater import Crater

    run = runs.load(row["key"])
    if run is None:
        return None
    g = _geometry(run)
    cr = Crater(g["R"], g["z_surface"]).compute(run["last"], g["lx"], g["ly"], g["axis"], initial=run["first"])
    fig = cr.figure()
    fig.suptitle(_label(row), fontsize=10)
    return fig


def fig05_crater_sections(runs: _Runs, df):
    """Two crater cross-sections (Crater.figure), lowest and highest phi at the highest speed."""
    from .analysis.figures import new_figure, note

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    notes = []
    images = []
    if len(sp):
        vmax = np.nanmax(_num(sp, "v"))
        phis = sorted(set(_num(sp, "phi").tolist()))
        for row in (_pick(df, "speed", phi=phis[0], v=vmax), _pick(df, "speed", phi=phis[-1], v=vmax)):
            sub = _crater_fig(runs, row) if row is not None else None
            if sub is None:
                notes.append("a crater section: no run file")
            else:
                images.append(_fig_to_array(sub))
    else:
        notes.append("fig05: no speed-block runs")
    if images:
        h = max(im.shape[0] for im in images)
        w = sum(im.shape[1] for im in images)
        width = 14.0
        fig, axes = new_figure(1, len(images), width=width, height=width * h / w + 0.3, squeeze=False)
        for a, im in zip(axes[0], images):
            a.imshow(im)
            a.axis("off")
        fig.subplots_adjust(left=0, right=1, top=1, bottom=0.02, wspace=0.01)
    else:
        fig, ax = new_figure()
        note(ax, "no run file for a crater section")
        ax.set_xlabel(r"$(x - x_0)/R$")
        ax.set_ylabel(r"$(z - z_{surface})/R$")
    _note_fig(fig, notes)
    return fig, notes


def fig06_crater(df):
    """Crater diameter against v (per phi) and phi (per v); aspect ratio against phi."""
    from .analysis.figures import new_figure, note

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    fig, (a1, a2, a3) = new_figure(1, 3, width=14, height=4.2)
    notes = [n for n in (_missing_note(sp, "crater_diameter_R", "crater diameter"),
                         _missing_note(sp, "crater_aspect_ratio", "aspect ratio")) if n]
    g1 = _series_by(sp, "phi", "v", "crater_diameter_R")
    for c, (phi, (v, d)) in zip(_cmap(len(g1)), g1.items()):
        if len(v):
            a1.plot(v, d, "o-", color=c, label=f"φ = {phi:.3f}")
    g2 = _series_by(sp, "v", "phi", "crater_diameter_R")
    for c, (v, (phi, d)) in zip(_cmap(len(g2)), g2.items()):
        if len(phi):
            a2.plot(phi, d, "o-", color=c, label=f"v = {v:g} m/s")
    g3 = _series_by(sp, "v", "phi", "crater_aspect_ratio")
    for c, (v, (phi, ar)) in zip(_cmap(len(g3)), g3.items()):
        if len(phi):
            a3.plot(phi, ar, "o-", color=c, label=f"v = {v:g} m/s")
    for a, g in ((a1, g1), (a2, g2), (a3, g3)):
        if not any(len(x) for x, _ in g.values()):
            note(a, "no run with a crater")
        elif g:
            _legend(a, "best")
    _logx(a1, _num(sp, "v"))
    a1.set_xlabel("impact speed v [m/s]")
    a1.set_ylabel("crater diameter [R] (at the original surface)")
    a2.set_xlabel("filling factor φ")
    a2.set_ylabel("crater diameter [R]")
    a3.set_xlabel("filling factor φ")
    a3.set_ylabel("aspect ratio depth/diameter")
    _note_fig(fig, notes)
    return fig, notes


def fig07_compaction_profile(runs: _Runs, row: dict | None):
    """delta phi(z) under the impact point for one case (Compaction.figure)."""
    from .analysis.compaction import Compaction
    from .analysis.figures import new_figure, note

    run = runs.load(row["key"]) if row is not None else None
    if run is None:
        fig, ax = new_figure()
        note(ax, "no run file")
        ax.set_xlabel(r"$\delta\phi$")
        ax.set_ylabel(r"$(z - z_{surface})/R$")
        return fig, ["fig07: no run file"]
    g = _geometry(run)
    cp = Compaction(g["R"], g["z_surface"], g["R_p"]).compute(run["last"], run["first"], g["lx"], g["ly"], g["axis"])
    fig = cp.figure()
    fig.suptitle(f"compaction under the impact point, {_label(row)}", fontsize=9)
    notes = []
    if cp.results().get("compaction_max") is None:
        notes.append(cp.reasons.get("compaction_max", "no compaction")[:100])
    _note_fig(fig, notes)
    return fig, notes


def fig08_compaction(df):
    """delta phi_max and w_mod against phi for each v."""
    from .analysis.figures import new_figure, note

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    fig, (a1, a2) = new_figure(1, 2, width=11, height=4.2)
    notes = [n for n in (_missing_note(sp, "compaction_max", "δφ_max"),
                         _missing_note(sp, "compaction_width_R", "w_mod")) if n]
    for a, col, lab in ((a1, "compaction_max", r"$\delta\phi_{max}$ (filling-factor change)"),
                        (a2, "compaction_width_R", r"$w_{mod}$ [R] (zone with $\delta\phi \geq \delta\phi_{max}/e$)")):
        g = _series_by(sp, "v", "phi", col)
        for c, (v, (phi, y)) in zip(_cmap(len(g)), g.items()):
            if len(phi):
                a.plot(phi, y, "o-", color=c, label=f"v = {v:g} m/s")
        if not any(len(x) for x, _ in g.values()):
            note(a, "no run with compaction")
        elif g:
            _legend(a, "best")
        a.set_xlabel("filling factor φ")
        a.set_ylabel(lab)
    _note_fig(fig, notes)
    return fig, notes


def fig09_yield(df):
    """Ejecta yield against v with the linear fit Y = alpha v per phi."""
    from .analysis.ejecta import fit_yield_linear
    from .analysis.figures import new_figure, note

    sp = _ok(df)[_in_block(_ok(df), "speed")]
    fig, ax = new_figure(1, 1, width=6.5, height=4.5)
    notes = [n for n in [_missing_note(sp, "ejecta_yield", "yield")] if n]
    g = _series_by(sp, "phi", "v", "ejecta_yield")
    fits = {}
    for c, (phi, (v, Y)) in zip(_cmap(len(g)), g.items()):
        if not len(v):
            continue
        fit = fit_yield_linear(v, Y)
        fits[phi] = fit
        lab = f"φ = {phi:.3f}"
        if fit.get("alpha") is not None:
            vv = np.linspace(0, v.max(), 20)
            ax.plot(vv, fit["alpha"] * vv, "-", color=c, lw=1.0)
            lab += f": α = {_fmt(fit['alpha'], fit['alpha_err'])} s/m"
        ax.plot(v, Y, "o", color=c, label=lab)
    if not g:
        note(ax, "no run with a yield")
    else:
        _legend(ax, "upper left")
    ax.set_xlabel("impact speed v [m/s]")
    ax.set_ylabel("yield Y [ejected grains]")
    ax.set_title("ejecta yield; lines: Y = α v")
    _note_fig(fig, notes)
    return fig, notes, fits


def pooled_ejecta(runs: _Runs, rows: list[dict]):
    """The EjectaSample of every run in ``rows`` pooled, and the number of run files read."""
    from .analysis.ejecta import Ejecta, EjectaSample

    samples = []
    for row in rows:
        run = runs.load(row["key"])
        if run is None:
            continue
        g = _geometry(run)
        ej = Ejecta(g["z_surface"], g["R"], v0=g["v0"], density=run["material"].density)
        ej.compute(run["last"], g["lx"], g["ly"], initial=run["first"])
        samples.append(ej.sample)
    return EjectaSample.pooled(samples), len(samples)


def fig10_ejecta(runs: _Runs, df):
    """Pooled ejecta distributions over the repeats (EjectaDistributions.figure)."""
    from .analysis.ejecta import EjectaDistributions

    rep = _ok(df)[_in_block(_ok(df), "repeats")]
    rows = [r for _, r in rep.iterrows()]
    pooled, n = pooled_ejecta(runs, [r.to_dict() for r in rows])
    dist = EjectaDistributions().compute(pooled)
    fig = dist.figure()
    head = rows[0].to_dict() if rows else None
    title = (f"ejecta pooled over {n} repeated impacts ({_label(head)}, offsets within "
             f"{REPEAT_OFFSET_R:g} R)" if head is not None else "no repeated impacts")
    fig.suptitle(title, fontsize=10)
    notes = []
    if n < len(rows):
        notes.append(f"{len(rows) - n} repeat run files missing")
    res = dist.results()
    for k, what in (("ejecta_thompson_U", "Thompson U"), ("ejecta_maxwell_T", "Maxwell T"),
                    ("ejecta_cluster_fraction", "cluster fraction")):
        if res.get(k) is None:
            notes.append(f"{what}: {dist.reasons.get(k, 'not computed')}")
    _note_fig(fig, notes)
    return fig, notes, dist, n


def fig11_adhesion(runs: _Runs, df):
    """D against gamma, and v(t) for each gamma."""
    from .analysis.figures import US, new_figure, note

    gb = _ok(df)[_in_block(_ok(df), "gamma")]
    fig, (a1, a2) = new_figure(1, 2, width=11, height=4.2)
    notes = [n for n in [_missing_note(gb, "penetration_depth_R", "D")] if n]
    gam, D = _num(gb, "gamma"), _num(gb, "penetration_depth_R")
    o = np.argsort(gam)
    m = np.isfinite(D[o])
    if m.any():
        a1.plot(1e3 * gam[o][m], D[o][m], "o-", color="k", label="D at the stop")
    df_ = _num(gb, "depth_final_R")[o]
    mu = ~m & np.isfinite(df_)
    if mu.any():
        a1.plot(1e3 * gam[o][mu], df_[mu], "o", mfc="none", color="k",
                label="not stopped, depth at t_max (≥ D)")
    if not m.any():
        note(a1, "no run with a penetration depth")
    _legend(a1, "best")
    _logx(a1, 1e3 * gam)
    a1.set_xlabel("surface energy γ [mJ/m²]")
    a1.set_ylabel("penetration depth D [R]")
    a1.set_title(f"D against γ (φ = {_num(gb, 'phi')[0]:.3f}, v = {GAMMA_V:g} m/s)" if len(gb) else "D against γ")
    rows = [gb.iloc[i].to_dict() for i in o]
    cols = _cmap(len(rows))
    drawn = 0
    for c, row in zip(cols, rows):
        run = runs.load(row["key"])
        if run is None:
            notes.append(f"γ = {1e3 * row['gamma']:g} mJ/m²: no run file")
            continue
        p = run["projectile"]
        a2.plot(np.asarray(p["t"]) * US, _speed(p), "-", color=c, label=f"γ = {1e3 * row['gamma']:g} mJ/m²")
        drawn += 1
    if drawn:
        a2.set_yscale("log")
        _legend(a2, "best")
    else:
        note(a2, "no run files")
    a2.set_xlabel("t [µs]")
    a2.set_ylabel("projectile speed v [m/s]")
    a2.set_title("v(t) for each γ")
    _note_fig(fig, notes)
    return fig, notes


def make_figures(results_df, out_dir: str | Path, run_dirs=None) -> dict:
    """Draw fig01-fig11 from the results table into ``out_dir`` (PNG).

    results_df : the table of :func:`granmech.study.run_sweep` (blocks ``speed``,
        ``repeats``, ``gamma`` as in :func:`paper_spec`; any subset works)
    run_dirs : the sweep directory (the table's ``run_dir`` column is relative to
        it) or a mapping key -> run directory; needed by fig01, 02, 05, 07, 10, 11
        (without run files those figures say so)

    Returns {"figures": {name: path}, "notes": {name: [what is missing]},
    "fits": {...}, "pooled_ejecta": {...}, "errors": {name: message}}.
    """
    from .analysis.figures import new_figure, note, save

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = results_df
    runs = _Runs(df, run_dirs)
    figs: dict[str, str] = {}
    notes: dict[str, list] = {}
    errors: dict[str, str] = {}
    fits: dict[str, Any] = {}
    pooled: dict[str, Any] = {}
    sp_phis = sorted(set(_num(_ok(df)[_in_block(_ok(df), "speed")], "phi").tolist()))
    mid_phi = sp_phis[len(sp_phis) // 2] if sp_phis else REPEAT_PHI
    rep_row = _pick(df, "repeats") or _pick(df, "speed", phi=REPEAT_PHI, v=REPEAT_V)
    # the target view: the repeat target (central filling factor, a speed-block run else)
    view_row = _pick(df, "speed", phi=mid_phi, v=REPEAT_V) or rep_row
    comp_row = _pick(df, "speed", phi=mid_phi, v=np.nanmax(_num(df, "v")) if len(df) else REPEAT_V)

    def draw(name, fn):
        t0 = time.perf_counter()
        try:
            res = fn()
        except Exception as exc:  # noqa: BLE001 - one failing figure must not hide the others
            errors[name] = f"{type(exc).__name__}: {exc}"
            fig, ax = new_figure()
            note(ax, f"figure failed: {type(exc).__name__}: {str(exc)[:80]}")
            ax.set_xlabel("-")
            ax.set_ylabel("-")
            res = (fig, [errors[name]])
        fig, nts = res[0], res[1]
        figs[name] = save(fig, out / f"{name}.png")
        notes[name] = list(nts)
        if len(res) > 2:
            fits[name] = res[2]
        if len(res) > 3:
            pooled["n_runs"] = res[3]
        notes[name + "_time_s"] = [f"{time.perf_counter() - t0:.1f}"]
        return res

    draw("fig01_target", lambda: fig01_target(runs, view_row))
    draw("fig02_stopping", lambda: fig02_stopping(runs, rep_row))
    draw("fig03_depth_vs_speed", lambda: fig03_depth_speed(df))
    draw("fig04_depth_vs_phi", lambda: fig04_depth_phi(df))
    draw("fig05_crater_sections", lambda: fig05_crater_sections(runs, df))
    draw("fig06_crater", lambda: fig06_crater(df))
    draw("fig07_compaction_profile", lambda: fig07_compaction_profile(runs, comp_row))
    draw("fig08_compaction", lambda: fig08_compaction(df))
    draw("fig09_yield", lambda: fig09_yield(df))
    r10 = draw("fig10_ejecta", lambda: fig10_ejecta(runs, df))
    draw("fig11_adhesion", lambda: fig11_adhesion(runs, df))
    if len(r10) > 2 and hasattr(r10[2], "results"):
        pooled.update(r10[2].results())
    timings = {k[:-7]: float(v[0]) for k, v in notes.items() if k.endswith("_time_s")}
    notes = {k: v for k, v in notes.items() if not k.endswith("_time_s")}
    return {"figures": figs, "notes": notes, "fits": fits, "pooled_ejecta": pooled, "errors": errors,
            "timings_s": timings}


# =========================================================================
# constants and report
# =========================================================================

def fitted_constants(df, figures: dict | None = None) -> list[dict]:
    """The table of fitted constants: rows {quantity, case, value, error, unit, n, note}."""
    rows: list[dict] = []
    ok = _ok(df)

    def add(q, case, val, err, unit, n, note=""):
        rows.append({"quantity": q, "case": case, "value": val, "error": err, "unit": unit, "n": n, "note": note})

    rep = ok[_in_block(ok, "repeats")]
    sp = ok[_in_block(ok, "speed")]
    gb = ok[_in_block(ok, "gamma")]
    rlab = f"repeats ({len(rep)} runs)"
    for col, q, unit in (("poncelet_alpha", "α (drag exponent, free fit)", "-"),
                         ("poncelet_f", "f (free fit)", "kg m^(1-α) s^(α-2)"),
                         ("m_over_f_R", "m_p/f (α = 2 line)", "R"),
                         ("penetration_depth_R", "penetration depth D", "R"),
                         ("depth_ratio_real_over_ballistic", "D / D_ballistic", "-"),
                         ("crater_diameter_R", "crater diameter", "R"),
                         ("crater_depth_R", "crater depth", "R"),
                         ("compaction_max", "δφ_max", "-"),
                         ("compaction_width_R", "w_mod", "R"),
                         ("ejecta_yield", "yield Y", "grains"),
                         ("ejecta_thompson_U", "Thompson U (per run)", "J"),
                         ("ejecta_maxwell_T", "Maxwell T (per run)", "K"),
                         ("ejecta_cluster_fraction", "cluster fraction (per run)", "-"),
                         ("ejecta_largest_cluster", "largest cluster (per run)", "grains")):
        m, s, n = _mean_sd(_num(rep, col))
        add(q, rlab, m, s, unit, n, "mean ± sample sd over the repeats" if n > 1 else
            ("single run" if n == 1 else "no value in any repeat"))
    pe = (figures or {}).get("pooled_ejecta", {})
    if pe:
        add("Thompson U (pooled)", rlab, pe.get("ejecta_thompson_U"), pe.get("ejecta_thompson_U_err"), "J",
            pe.get("ejecta_n"), "maximum likelihood on the pooled ejecta")
        add("Maxwell T (pooled)", rlab, pe.get("ejecta_maxwell_T"), pe.get("ejecta_maxwell_T_err"), "K",
            pe.get("ejecta_n"), "maximum likelihood on the pooled ejecta")
        add("cluster fraction (pooled)", rlab, pe.get("ejecta_cluster_fraction"), None, "-", pe.get("ejecta_n"),
            "ejected grains in clusters of >= 2")
        add("largest cluster (pooled)", rlab, pe.get("ejecta_largest_cluster"), None, "grains", pe.get("ejecta_n"))
    for phi in sorted(set(_num(sp, "phi")[np.isfinite(_num(sp, "phi"))].tolist())):
        sub = sp[_num(sp, "phi") == phi]
        case = f"φ = {phi:.3f}, speed block"
        # the drag law belongs to the ballistic phase: report it at the highest
        # speed with a fit (low speeds have little or no ballistic phase, and
        # an average over speeds would mix regimes)
        v_sub, a_sub = _num(sub, "v"), _num(sub, "poncelet_alpha")
        ok_v = np.isfinite(a_sub) & np.isfinite(v_sub)
        if ok_v.any():
            k = int(np.flatnonzero(ok_v)[np.argmax(v_sub[ok_v])])
            vk = float(v_sub[k])
            ae, mf = _num(sub, "poncelet_alpha_err")[k], _num(sub, "m_over_f_R")[k]
            mfe = _num(sub, "m_over_f_err")[k] / Material().radius
            add(f"α (free fit, v = {vk:g} m/s)", case, float(a_sub[k]), float(ae), "-", 1, "fit error")
            add(f"m_p/f (α = 2 line, v = {vk:g} m/s)", case, float(mf), float(mfe), "R", 1, "fit error")
        else:
            add("α (free fit)", case, None, None, "-", 0, "no run of the block has a drag-law fit")
    ff = (figures or {}).get("fits", {})
    for phi, fit in sorted(ff.get("fig03_depth_vs_speed", {}).items()):
        add("dD/d ln v (D = a + b ln v)", f"φ = {phi:.3f}", fit.get("slope"), fit.get("slope_err"), "R",
            fit.get("n"), fit.get("reason", f"r² = {_fmt(fit.get('r2'))}"))
    for v, fit in sorted(ff.get("fig04_depth_vs_phi", {}).items()):
        add("c of D = c/φ", f"v = {v:g} m/s", fit.get("c"), fit.get("c_err"), "R", fit.get("n"),
            fit.get("reason", f"r² = {_fmt(fit.get('r2'))}; free exponent p = {_fmt(fit.get('p'), fit.get('p_err'))}"))
    for phi, fit in sorted(ff.get("fig09_yield", {}).items()):
        add("yield slope α (Y = α v)", f"φ = {phi:.3f}", fit.get("alpha"), fit.get("alpha_err"), "s/m",
            fit.get("n"), fit.get("reason", f"r² = {_fmt(fit.get('r2'))}"))
    if len(gb):
        order = np.argsort(_num(gb, "gamma"))
        gam, D, Dend = _num(gb, "gamma")[order], _num(gb, "penetration_depth_R")[order], \
            _num(gb, "depth_final_R")[order]
        for g, d, de in zip(gam, D, Dend):
            if np.isfinite(d):
                add("penetration depth D", f"γ = {1e3 * g:g} mJ/m²", float(d), None, "R", 1)
            else:
                add("penetration depth D", f"γ = {1e3 * g:g} mJ/m²", None, None, "R", 0,
                    "not stopped within t_max" + (f" (depth at t_max {de:.3g} R)" if np.isfinite(de) else ""))
    return rows


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


FIGURE_CAPTIONS = {
    "fig01_target": "The porous target with the projectile above it (orthographic rendering, grains to scale).",
    "fig02_stopping": "Stopping law of one run: v(t) with the fit of F = −f|v|^α, and 1/v − 1/v0 against t "
                      "with the α = 2 line; shaded: the ballistic window.",
    "fig03_depth_vs_speed": "Penetration depth D against v for each φ with the fits D = a + b ln v; crosses: the "
                            "purely ballistic prediction (m_p/f) ln(v0/v_th); right: the ratio D/D_ballistic.",
    "fig04_depth_vs_phi": "D against φ for each v with the 1/φ law; right: D against 1/φ (a line through the "
                          "origin when D ∝ 1/φ).",
    "fig05_crater_sections": "Crater cross-sections through the impact axis (lowest and highest φ at the highest "
                             "speed), grains coloured by relative local compaction (−10 % blue, 0 green, +10 % red).",
    "fig06_crater": "Crater diameter against v and φ, aspect ratio (depth/diameter) against φ.",
    "fig07_compaction_profile": "δφ(z) in the cylinder of the projectile's radius under the impact point; the "
                                "zone δφ ≥ δφ_max/e (w_mod) shaded.",
    "fig08_compaction": "δφ_max and w_mod against φ for each v.",
    "fig09_yield": "Ejecta yield against v with the linear fit Y = α v per φ.",
    "fig10_ejecta": "Ejecta pooled over the repeated impacts: energy with the Thompson and Maxwell fits, speed, "
                    "depth of origin, angle N(ϑ)/(2π sin ϑ), cluster sizes, statistics.",
    "fig11_adhesion": "Penetration depth against γ, and v(t) for each γ (φ = 0.307, 30 m/s).",
}


def write_report(df, out_dir: str | Path, figures: dict, timing: dict, spec: SweepSpec | None = None,
                 scale: str | None = None) -> Path:
    """``report.md``: configuration, wall times, the table of fitted constants, the figures."""
    out = Path(out_dir)
    ok = _ok(df)
    n_fail = int((df["status"] == "failed").sum()) if "status" in df else 0
    lines = ["# granmech: the study of Ringl, Bringa & Urbassek, PRE 86, 061313 (2012)"
             + (f" — scale `{scale}`" if scale else ""), ""]
    sc = SCALES.get(scale or "", {})
    if sc:
        lines += [f"Box side {sc['side_R']:g} R; filling factors {', '.join(f'{p:g}' for p in sc['phis'])}; "
                  f"speeds {', '.join(f'{v:g}' for v in sc['speeds'])} m/s; {sc['repeats']} repeats at "
                  f"φ = {sc.get('repeat_phi', REPEAT_PHI):g}, {REPEAT_V:g} m/s (offsets within {REPEAT_OFFSET_R:g} R); "
                  f"γ = {', '.join(f'{1e3 * g:g}' for g in sc['gammas'])} mJ/m² at φ = "
                  f"{sc.get('gamma_phi', GAMMA_PHI):g}, {GAMMA_V:g} m/s. Run settings: "
                  + ", ".join(f"{k} = {v:g}" for k, v in sc["impact"].items()) + " (SI).", ""]
    tw = _num(ok, "task_wall_s")
    tc = _num(ok, "task_cpu_s")
    ng = _num(ok, "n_grains")
    st = _num(ok, "run_steps")
    gs = float(np.nansum(ng * st)) if len(ok) else 0.0
    lines += ["## Wall time", "",
              _md_table(["what", "value"], [
                  ["runs (points)", f"{len(df)} ({n_fail} failed)"],
                  ["workers × numba threads", timing.get("cluster", "—")],
                  ["sweep wall time", f"{timing.get('sweep_wall_s', float('nan')):.1f} s"],
                  ["sum of the tasks' wall time (this invocation)", f"{np.nansum(tw[_cached_mask(ok)]):.1f} s"],
                  ["sum of the tasks' CPU time (this invocation)", f"{np.nansum(tc[_cached_mask(ok)]):.1f} s"],
                  ["grain-steps, all runs", f"{gs:.3g}"],
                  ["figures and report", f"{timing.get('figures_wall_s', float('nan')):.1f} s"],
                  ["total", f"{timing.get('wall_s', float('nan')):.1f} s"],
              ]), ""]
    lines += ["## Stopping", "",
              "The target is free (periodic in x, y, open in z, nothing held): the projectile ends moving with "
              "the target at the drift speed m_p v/(M + m_p), which must lie below v_th = sqrt(2 E_th/m_p) "
              "= 0.045 m/s for the energy criterion to trigger. In small boxes it does not; the `drift` plateau "
              "rule (paper.drift_plateau_R) then ends the stopping phase when the projectile's mean speed over "
              "the plateau window falls below max(0.076 m/s, 2 × drift speed).", "",
              _md_table(["block", "runs", "E_th", "plateau", "not stopped", "drift speed [m/s]",
                         "plateau threshold [m/s]"], _stop_rows(ok)), ""]
    consts = fitted_constants(df, figures)
    lines += ["## Fitted constants", "",
              "Error bars: the sample standard deviation over the repeated impacts (random offsets) where the "
              "case says *repeats*, the standard error of the fit elsewhere. A dash: the quantity could not be "
              "computed (see the note and the figure).", "",
              _md_table(["quantity", "case", "value", "unit", "n", "note"],
                        [[c["quantity"], c["case"], _fmt(c["value"], c["error"]), c["unit"],
                          "—" if c["n"] is None else c["n"], c["note"]] for c in consts]), ""]
    lines += ["## Figures", ""]
    for name, path in figures.get("figures", {}).items():
        rel = os.path.relpath(path, out)
        lines += [f"### {name}", "", f"![{name}]({rel})", "", FIGURE_CAPTIONS.get(name, "")]
        nts = figures.get("notes", {}).get(name) or []
        if nts:
            lines += ["", "Missing: " + "; ".join(nts)]
        if name in figures.get("errors", {}):
            lines += ["", f"**The figure failed:** {figures['errors'][name]}"]
        lines += [""]
    cols = [("block", None), ("phi", "{:.3f}"), ("v", "{:g}"), ("gamma", "{:g}"), ("repeat", "{:g}"),
            ("status", None), ("stopped", None), ("penetration_depth_R", "{:.2f}"), ("poncelet_alpha", "{:.3f}"),
            ("crater_diameter_R", "{:.2f}"), ("compaction_max", "{:.3f}"), ("ejecta_yield", "{:g}"),
            ("n_grains", "{:g}"), ("task_wall_s", "{:.1f}")]
    body = []
    for _, r in df.iterrows():
        row = []
        for c, f in cols:
            v = r.get(c)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                row.append("—")
            elif f is None:
                row.append(str(v))
            else:
                try:
                    row.append(f.format(float(v)))
                except (TypeError, ValueError):
                    row.append(str(v))
        body.append(row)
    lines += ["## Runs", "", _md_table([c for c, _ in cols], body), "",
              "The full table with every analysis key: `results.csv` / `results.parquet`; per run: "
              "`runs/<key>/analysis.json` (with the reasons of every null value).", ""]
    path = out / "report.md"
    from .io import atomic_output

    with atomic_output(path, overwrite=True) as tmp:
        tmp.write_text("\n".join(lines))
    return path


def _stop_rows(ok) -> list[list[str]]:
    rows = []
    R = Material().radius
    for block in ("speed", "repeats", "gamma"):
        sub = ok[_in_block(ok, block)]
        if not len(sub):
            continue
        crit = sub["stop_criterion"].tolist() if "stop_criterion" in sub else [None] * len(sub)
        n_e = sum(1 for c in crit if c == "E_th")
        n_p = sum(1 for c in crit if c == "plateau")
        mp = _num(sub, "projectile_radius_R") ** 3
        drift = mp * _num(sub, "v") / (_num(sub, "n_grains") + mp)
        thr = _num(sub, "plateau_depth_R") * R / _num(sub, "plateau_window")
        rows.append([block, len(sub), n_e, n_p, len(sub) - n_e - n_p,
                     f"{np.nanmin(drift):.3g} – {np.nanmax(drift):.3g}",
                     f"{np.nanmin(thr):.3g} – {np.nanmax(thr):.3g}"])
    return rows


def _cached_mask(df):
    if "status" not in df:
        return np.ones(len(df), dtype=bool)
    return (df["status"] != "cached").to_numpy()


def run_paper(scale: str = "tiny", out_dir: str | Path = "paper-tiny", scheduler: str | None = None,
              workers: int | None = None, threads_per_worker: int | None = None, progress: bool = True) -> dict:
    """The whole study: the sweep, the figures (``DIR/figures``) and ``DIR/report.md``."""
    from .study import local_cluster_size

    t0 = time.perf_counter()
    spec = paper_spec(scale)
    out = Path(out_dir)
    npts = len(spec.points())
    w, t = local_cluster_size(npts, workers, threads_per_worker)
    df = run_sweep(spec, out, scheduler=scheduler, workers=workers, threads_per_worker=threads_per_worker,
                   progress=progress)
    t1 = time.perf_counter()
    figs = make_figures(df, out / "figures", run_dirs=out)
    t2 = time.perf_counter()
    timing = {"sweep_wall_s": t1 - t0, "figures_wall_s": 0.0, "wall_s": 0.0,
              "cluster": f"{w} × {t}" if scheduler is None else f"scheduler {scheduler}"}
    timing.update(figures_wall_s=t2 - t1, wall_s=t2 - t0)
    report = write_report(df, out, figs, timing, spec, scale)
    t3 = time.perf_counter()
    n_failed = int((df["status"] == "failed").sum())
    notes = {k: "; ".join(v) for k, v in figs["notes"].items() if v}
    return {"n_runs": len(df), "n_failed": n_failed, "sweep_wall_s": t1 - t0, "figures_wall_s": t3 - t1,
            "figure_only_s": t2 - t1, "wall_s": t3 - t0, "report": str(report), "figures": figs["figures"],
            "figure_notes": notes, "errors": figs["errors"]}
