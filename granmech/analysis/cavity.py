"""The open cavity of a crater, told apart from the sagged surface around it (docs/analysis.md §2b).

On the crater grid (:class:`~granmech.analysis.grid.AxisGrid`, cells emptied where
phi_final < f phi_reference, :class:`~granmech.analysis.crater.Crater`), each
column (x, y) has an *open depth*: how far below the original surface one sees
through emptied cells, counting from the first layer below the cap layers
down to the first cell that still holds material.  A thinned or lowered
surface opens only the top layer or two; the hole opens deep.

* opening diameter at depth d: the equivalent-circle diameter 2 sqrt(A/pi) of
  the region of columns open to at least d, taken as the 4-connected region
  that holds the impact axis;
* the opening at the surface and the cone half-angle: a straight line through
  the openings at the depths ``fit_from_R`` .. ``fit_to_R`` (below the sagged
  layers), extrapolated to depth 0; half-angle = atan(-slope / 2);
* cavity volume: the open depths summed over the region open to ``fit_from_R``;
* depression: per column, the *missing thickness*, the sum over the layers from
  the first below the caps down to ``fit_from_R`` of (1 - phi_final/phi_reference)
  (clipped to [0, 1]) times the layer thickness.  The depression is the region
  around the axis where it reaches ``depression_R`` (default 0.5 R), when part
  of it lies outside the hole's opening at the surface (plus two cells, the reach
  of the smoothing); its
  extent is that region's equivalent diameter, its depth the mean missing
  thickness over the part outside the hole (the ring of sagged and thinned
  surface).

Cells below material (an overhang) are not part of the open cavity.

Rim (:func:`rim`): the surface height of a column is the top of its highest grain
(columns of ``bin_R`` x ``bin_R``, default 3 R: narrower columns of a porous target
often hold no grain near the surface); the rise is the final height less the initial
one, averaged in rings around the axis.  Only the grains of the target's largest
contact cluster count (ejecta in flight do not).  A rim exists where the largest mean rise
outside the hole's opening exceeds ``min_rise_R`` (default 0.5 R): the rim-to-rim
diameter is twice that ring's radius, the rim height its rise.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import label

from ._geometry import minimum_image
from .ejecta import contact_clusters

#: keys of :func:`open_cavity` (lengths in R, angle in degrees, volume in R^3)
CAVITY_KEYS = ("crater_opening_diameter_R", "crater_opening_2R_diameter_R", "crater_opening_5R_diameter_R",
               "crater_cone_half_angle_deg", "crater_cavity_volume_R3", "crater_cavity_depth_R",
               "depression_diameter_R", "depression_depth_R", "depression_truncated")
#: keys of :func:`rim`
RIM_KEYS = ("crater_rim_diameter_R", "crater_rim_height_R")


def open_depth_layers(emptied: np.ndarray, k_first: int) -> np.ndarray:
    """(nx, ny) number of consecutive emptied cells from layer ``k_first`` down (layer
    index decreasing with depth), 0 where that layer still holds material."""
    col = emptied[:, :, : k_first + 1][:, :, ::-1]           # from k_first downwards
    run = np.cumprod(col, axis=2, dtype=np.int64)
    return run.sum(axis=2)


def region_holding(mask2d: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """The 4-connected components of ``mask2d`` that hold a cell of ``seeds`` (bool arrays)."""
    labels, _ = label(mask2d)
    keep = np.unique(labels[seeds & mask2d])
    keep = keep[keep > 0]
    return np.isin(labels, keep) if len(keep) else np.zeros_like(mask2d)


def open_cavity(emptied: np.ndarray, fill: np.ndarray, k_first: int, top_depth: float, hz: float,
                cell_area: float, rho: np.ndarray, seeds: np.ndarray, R: float, r_max: float,
                fit_from_R: float = 4.0,
                fit_to_R: float = 10.0, depression_R: float = 0.5,
                depth_R: float | None = None) -> tuple[dict, dict, np.ndarray]:
    """The open-cavity measures (:data:`CAVITY_KEYS`), their reasons, and the (nx, ny) open depths [m].

    emptied : (nx, ny, nz) bool, the emptied cells (inside the search cylinder)
    fill : (nx, ny, nz) phi_final / phi_reference
    k_first : index of the first layer below the cap layers; top_depth : the depth of
        its upper face below the original surface [m]; hz : layer thickness [m]
    cell_area : horizontal cell area [m^2]; rho : (nx, ny) distance of the columns from the
        axis [m]; seeds : (nx, ny) bool, the axis cells; r_max : the search radius [m] (the
        depression is looked for inside it; ``depression_truncated`` when it reaches it)
    fit_from_R, fit_to_R : depth range of the wall fit [R] (capped at 0.6 x ``depth_R``)
    depression_R : the missing thickness that makes a column part of the depression [R]
    depth_R : the crater's depth on the axis [R], if known
    """
    out: dict = {k: None for k in CAVITY_KEYS}
    why: dict = {}
    n_open = open_depth_layers(emptied, k_first)
    depth_open = np.where(n_open > 0, top_depth + n_open * hz, 0.0)

    def opening(d: float) -> float:
        reg = region_holding(depth_open >= d - 1e-9 * R, seeds)
        return 2.0 * math.sqrt(reg.sum() * cell_area / math.pi)

    for key, d in (("crater_opening_2R_diameter_R", 2.0), ("crater_opening_5R_diameter_R", 5.0)):
        out[key] = opening(d * R) / R
    core = region_holding(depth_open >= fit_from_R * R - 1e-9 * R, seeds)
    if not core.any():
        reason = f"no column around the axis is open to {fit_from_R:g} R below the surface"
        for k in ("crater_opening_diameter_R", "crater_cone_half_angle_deg", "crater_cavity_volume_R3",
                  "crater_cavity_depth_R"):
            why[k] = reason
    else:
        out["crater_cavity_volume_R3"] = float(depth_open[core].sum() * cell_area / R**3)
        out["crater_cavity_depth_R"] = float(depth_open[core].max() / R)
        d_hi = fit_to_R if depth_R is None else min(fit_to_R, 0.6 * depth_R)
        depths = np.arange(fit_from_R, d_hi + 1e-9, hz / R)
        diam = np.array([opening(d * R) / R for d in depths])
        use = diam > 0
        if use.sum() >= 2:
            slope, icpt = np.polyfit(depths[use], diam[use], 1)
            out["crater_opening_diameter_R"] = float(icpt)
            out["crater_cone_half_angle_deg"] = float(math.degrees(math.atan(max(-slope, 0.0) / 2.0)))
        else:
            out["crater_opening_diameter_R"] = float(diam[use][0]) if use.any() else None
            why["crater_cone_half_angle_deg"] = (f"fewer than two depths with an opening between "
                                                 f"{fit_from_R:g} and {d_hi:.3g} R")
            if not use.any():
                why["crater_opening_diameter_R"] = why["crater_cone_half_angle_deg"]
    n_deficit = max(1, int(round((fit_from_R * R - top_depth) / hz)))
    lo = max(0, k_first + 1 - n_deficit)
    missing = ((1.0 - np.clip(fill[:, :, lo: k_first + 1], 0.0, 1.0)) * hz).sum(axis=2)
    sagged = region_holding((missing >= depression_R * R) & (rho <= r_max), seeds | core)
    hole_r = 0.5 * (out["crater_opening_diameter_R"] or 0.0) * R + 2.0 * math.sqrt(cell_area)
    ring = sagged & (rho > hole_r)
    if ring.any():
        out["depression_diameter_R"] = 2.0 * math.sqrt(sagged.sum() * cell_area / math.pi) / R
        out["depression_depth_R"] = float(missing[ring].mean() / R)
        out["depression_truncated"] = bool(np.any(sagged & (rho > r_max - 1.5 * math.sqrt(cell_area))))
    else:
        why["depression_truncated"] = "no depression"
        why["depression_diameter_R"] = why["depression_depth_R"] = (
            f"no column outside the hole (beyond {hole_r / R:.3g} R) misses {depression_R:g} R of material "
            f"above {fit_from_R:g} R")
    return out, why, depth_open


def _column_tops(x: np.ndarray, r: np.ndarray, axis, lx: float, ly: float, cell: float, n: int) -> np.ndarray:
    """(n, n) highest grain top [m] per column of an n x n grid of ``cell`` centred on the axis (NaN: none)."""
    dx = minimum_image(x[:, 0] - axis[0], lx)
    dy = minimum_image(x[:, 1] - axis[1], ly)
    i = np.floor(dx / cell + 0.5 * n).astype(int)
    j = np.floor(dy / cell + 0.5 * n).astype(int)
    ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    top = np.full(n * n, -np.inf)
    np.maximum.at(top, i[ok] * n + j[ok], x[ok, 2] + r[ok])
    top[~np.isfinite(top)] = np.nan
    return top.reshape(n, n)


def rim(final: tuple, initial: tuple, axis, lx: float, ly: float, R: float, r_max: float, hole_R: float,
        bin_R: float = 3.0, min_rise_R: float = 0.5, cluster_gap_R: float = 0.01) -> tuple[dict, dict]:
    """``crater_rim_diameter_R`` and ``crater_rim_height_R`` (:data:`RIM_KEYS`) and their reasons.

    final, initial : (positions (N, 3) [m], radii (N,) [m]) of the grains
    r_max : search radius [m]; hole_R : the hole's opening diameter [R] (the rim is looked for
        outside it); cluster_gap_R : grains closer than this gap [R] are one body
    """
    cell = bin_R * R
    n = 2 * int(r_max / cell) + 1
    labels, sizes = contact_clusters(*final, lx, ly, cluster_gap_R * R)
    body = labels == np.argmax(sizes) if len(sizes) else np.zeros(0, bool)
    rise = (_column_tops(final[0][body], final[1][body], axis, lx, ly, cell, n)
            - _column_tops(*initial, axis, lx, ly, cell, n))
    c = (np.arange(n) - 0.5 * (n - 1)) * cell
    rho = np.hypot(c[:, None], c[None, :])
    ring = np.floor(rho / cell).astype(int)
    ok = np.isfinite(rise) & (rho <= r_max) & (rho > 0.5 * hole_R * R)
    if not ok.any():
        return {k: None for k in RIM_KEYS}, {k: "no grain column outside the hole" for k in RIM_KEYS}
    sums = np.bincount(ring[ok], weights=rise[ok])
    counts = np.bincount(ring[ok])
    mean = np.where(counts > 0, sums / np.maximum(counts, 1), -np.inf)
    k = int(np.argmax(mean))
    if mean[k] < min_rise_R * R:
        why = (f"no rim: the surface outside the hole rises by at most {mean[k] / R:.2g} R "
               f"(< {min_rise_R:g} R) in any ring")
        return {k_: None for k_ in RIM_KEYS}, {k_: why for k_ in RIM_KEYS}
    return {"crater_rim_diameter_R": 2.0 * (k + 0.5) * bin_R, "crater_rim_height_R": float(mean[k] / R)}, {}
