r"""Compaction of the target under the impact point (docs/model.md §5.4) and per-grain local compaction.

Profile delta phi(z)
--------------------
In a vertical cylinder of radius ``radius`` (default: the projectile radius
R_p, i.e. the projectile's diameter) around the impact axis (x0, y0) --
horizontal distances by the periodic minimum image -- the filling factor is

    phi(z_k) = V_grains(cylinder ∩ bin k) / (pi radius^2 dz),

with the grain volume inside the cylinder computed from quadrature points of
each sphere (default 6 per axis, 136 points, so grains cut by the cylinder
wall or by a bin face are split correctly). Only grains (type 1) count; the
projectile does not. Bins of width ``bin_R`` R (default 2 R: one grain
diameter, the smallest width over which phi of a packing is meaningful; with a
3 R cylinder one bin holds ~57 R^3, a few grains' volume at phi ~ 0.3) run
down from the original surface z_surface to the bottom of the target.

delta phi(z) = phi_final(z) - phi_initial(z) (absolute, not relative). The
same grains sit in the same bins wherever the target did not move, so the
undisturbed part of the profile is exactly zero.

delta phi_max is the largest delta phi; w_mod is the extent in z of the
contiguous run of bins around the maximum with delta phi >= delta phi_max/e,
its two ends interpolated linearly between the bin centres where the profile
crosses delta phi_max/e (the end of the profile if it never does:
``compaction_width_truncated``). Ringl et al., PRE 86, 061313 (2012), Sec. V.

Per-grain local compaction (for the cross-section figure, docs/model.md §5.3)
---------------------------------------------------------------------
phi_loc = (number of grain centres within 5 R, itself included) * V_grain /
((4/3) pi (5R)^3) in each frame (the measure of the target builder, docs/model.md §3);
relative local compaction = phi_loc,final / phi_loc,initial - 1 of the same
grain (matched by id).
"""

from __future__ import annotations

import math

import numpy as np

from ..material import ParameterError
from ._base import Analysis, positive, result
from ._geometry import Frame, horizontal_distance, local_filling_factor, match_ids, sphere_samples
from .figures import COLORS, new_figure, note


def cylinder_profile(frame: Frame, axis, lx: float, ly: float, radius: float, edges: np.ndarray,
                     quadrature: int = 6) -> np.ndarray:
    """Filling factor of the grains inside the cylinder rho < radius per z bin (edges increasing, m)."""
    g = frame.grain_mask
    x, r = frame.x[g], frame.radius[g]
    near = horizontal_distance(x, axis, lx, ly) < radius + r
    vol = np.zeros(len(edges) - 1)
    for pts, w in sphere_samples(x[near], r[near], quadrature):
        inside = horizontal_distance(pts, axis, lx, ly) < radius
        h, _ = np.histogram(pts[inside, 2], bins=edges, weights=w[inside])
        vol += h
    return vol / (math.pi * radius**2 * np.diff(edges))


def relative_local_compaction(final, initial, lx: float, ly: float, R: float, count_radius_R: float = 5.0,
                              select: np.ndarray | None = None):
    """phi_loc,final / phi_loc,initial - 1 for grains of ``final`` (matched by id); NaN if unmatched.

    ``select``: indices (or mask) of the final frame's bodies to evaluate (default all
    grains). Returns (relative, phi_loc_final, phi_loc_initial) for the selected bodies.
    """
    final, initial = Frame.coerce(final), Frame.coerce(initial)
    if final.ids is None or initial.ids is None:
        raise ParameterError("relative local compaction needs 'ids' in both frames to match grains")
    gf, gi = final.grain_mask, initial.grain_mask
    sel = np.flatnonzero(gf) if select is None else np.flatnonzero(_as_mask(select, final.n))
    phi_f = local_filling_factor(final.x[gf], lx, ly, R, count_radius_R, centres=final.x[sel])
    src = match_ids(initial.ids, final.ids[sel])
    matched = src >= 0
    phi_i = np.full(len(sel), np.nan)
    if np.any(matched):
        phi_i[matched] = local_filling_factor(initial.x[gi], lx, ly, R, count_radius_R,
                                              centres=initial.x[src[matched]])
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = phi_f / phi_i - 1.0
    return rel, phi_f, phi_i


def _as_mask(select, n):
    s = np.asarray(select)
    if s.dtype == bool:
        return s
    m = np.zeros(n, bool)
    m[s] = True
    return m


class Compaction(Analysis):
    """delta phi(z) in the cylinder under the impact point, delta phi_max and w_mod (docs/model.md §5.4).

    Parameters (SI)
    ---------------
    R : grain radius [m]
    z_surface : original surface height [m]
    radius : cylinder radius [m] (use the projectile radius R_p)
    bin_R : bin width in R (default 2)
    quadrature : quadrature points per axis and sphere (default 6)
    z_bottom : lower end of the profile [m] (default: lowest grain of either frame)

    ``compute(final, initial, lx, ly, axis)``: frames (dicts of arrays or
    :class:`Frame`), box lengths [m], impact axis (x0, y0) [m].
    """

    def __init__(self, R: float, z_surface: float, radius: float, bin_R: float = 2.0, quadrature: int = 6,
                 z_bottom: float | None = None) -> None:
        super().__init__()
        self.R = positive("R", R, "m")
        self.z_surface = float(z_surface)
        self.radius = positive("radius", radius, "m")
        self.bin_R = positive("bin_R", bin_R, "R")
        self.quadrature = int(quadrature)
        self.z_bottom = z_bottom

    compaction_max = result("compaction_max", "delta phi_max (absolute filling-factor change).")
    compaction_width_R = result("compaction_width_R", "w_mod [R]: extent where delta phi >= delta phi_max/e.")
    z = result("z", "Bin centres [m] (array).")
    dphi = result("dphi", "delta phi per bin (array).")

    def compute(self, final, initial, lx: float, ly: float, axis) -> "Compaction":
        self._start()
        final, initial = Frame.coerce(final), Frame.coerce(initial)
        self._axis = (float(axis[0]), float(axis[1]))
        dz = self.bin_R * self.R
        gf, gi = final.grain_mask, initial.grain_mask
        lows = [float(np.min(f.x[g, 2] - f.radius[g])) for f, g in ((final, gf), (initial, gi)) if np.any(g)]
        if not lows:
            self._unset(("compaction_max", "compaction_max_depth_R", "compaction_width_R",
                         "compaction_zone_top_R", "compaction_zone_bottom_R", "compaction_width_truncated"),
                        "no grains in the frames")
            self._set("z", np.zeros(0), scalar=False)
            self._set("dphi", np.zeros(0), scalar=False)
            return self
        z_min = min(lows) if self.z_bottom is None else float(self.z_bottom)
        nb = max(1, int(math.ceil((self.z_surface - z_min) / dz - 1e-9)))
        edges = self.z_surface - dz * np.arange(nb, -1, -1)
        phi_f = cylinder_profile(final, self._axis, lx, ly, self.radius, edges, self.quadrature)
        phi_i = cylinder_profile(initial, self._axis, lx, ly, self.radius, edges, self.quadrature)
        zc = 0.5 * (edges[1:] + edges[:-1])
        d = phi_f - phi_i
        for k, a in (("edges", edges), ("z", zc), ("phi_final", phi_f), ("phi_initial", phi_i), ("dphi", d)):
            self._set(k, a, scalar=False)
        self._set("compaction_bin_R", self.bin_R)
        self._set("compaction_cylinder_radius_R", self.radius / self.R)
        p = final.projectile_index
        self._proj = None if p is None else (float(final.x[p, 2]), float(final.radius[p]))
        self._set("compaction_projectile_depth_R", None if p is None else (self.z_surface - final.x[p, 2]) / self.R,
                  "no projectile (type 2) in the final frame")
        k = int(np.argmax(d))
        dmax = float(d[k])
        if not dmax > 0:
            self._unset(("compaction_max", "compaction_max_depth_R", "compaction_width_R",
                         "compaction_zone_top_R", "compaction_zone_bottom_R", "compaction_width_truncated"),
                        f"no compaction in the cylinder: delta phi <= 0 in every bin (max {dmax:.3g})")
            return self
        thr = dmax / math.e
        hi, trunc_hi = self._crossing(zc, d, k, +1, thr, edges[-1])
        lo, trunc_lo = self._crossing(zc, d, k, -1, thr, edges[0])
        self._set("compaction_max", dmax)
        self._set("compaction_max_depth_R", (self.z_surface - zc[k]) / self.R)
        self._set("compaction_width_R", (hi - lo) / self.R)
        self._set("compaction_zone_top_R", (self.z_surface - hi) / self.R)
        self._set("compaction_zone_bottom_R", (self.z_surface - lo) / self.R)
        self._set("compaction_width_truncated", bool(trunc_hi or trunc_lo))
        return self

    @staticmethod
    def _crossing(zc, d, k, step, thr, end):
        j = k
        while 0 <= j + step < len(d) and d[j + step] >= thr:
            j += step
        if not 0 <= j + step < len(d):
            return float(end), True
        a, b = d[j], d[j + step]
        w = (a - thr) / (a - b) if a != b else 0.5
        return float(zc[j] + w * (zc[j + step] - zc[j])), False

    def figure(self):
        """delta phi against depth, the e-folding zone and the projectile's final position."""
        self._get_check()
        fig, ax = new_figure(1, 1, width=4.8, height=5.0)
        z, d = self._get("z"), self._get("dphi")
        if len(z) == 0:
            note(ax, "no grains")
            return fig
        depth = (z - self.z_surface) / self.R
        ax.stairs(d, (self._get("edges") - self.z_surface) / self.R, orientation="horizontal",
                  color=COLORS["data"], label=r"$\delta\phi$ per bin")
        ax.plot(d, depth, ".", color=COLORS["data"])
        ax.axvline(0.0, color="0.5", lw=0.7)
        dmax = self._get("compaction_max")
        if dmax is not None:
            ax.axvline(dmax / math.e, color=COLORS["fit"], ls=":", lw=0.9, label=r"$\delta\phi_{max}/e$")
            ax.axhspan(-self._get("compaction_zone_bottom_R"), -self._get("compaction_zone_top_R"),
                       color=COLORS["window"], alpha=0.2,
                       label=rf"$w_{{mod}}$ = {self._get('compaction_width_R'):.3g} R")
        if self._proj is not None:
            zc, rp = self._proj
            c = (zc - self.z_surface) / self.R
            ax.axhspan(c - rp / self.R, c + rp / self.R, color="0.6", alpha=0.25, label="projectile (final)")
            ax.axhline(c, color=COLORS["projectile"], lw=1.0, ls="--")
        ax.axhline(0.0, color="k", lw=0.7)
        ax.set_xlabel(r"$\delta\phi = \phi_{final} - \phi_{initial}$")
        ax.set_ylabel(r"$(z - z_{surface})/R$")
        ax.set_title(f"cylinder r = {self.radius / self.R:.3g} R, bins {self.bin_R:g} R")
        ax.legend(loc="lower right")
        return fig
