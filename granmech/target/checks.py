"""Homogeneity and contact checks of a packing of equal grains, and their text summary.

:func:`target_checks` is a pure function of the positions (usable after impacts
too): filling factor, centre-density and exact-volume profiles in z, skins
against the bulk, local filling factors, coordination and the tree test
(docs/model.md §3; the measures are defined in docs/target.md, "Checks").
Lengths in m unless the name ends in ``_R`` (units of the grain radius R).
"""

from __future__ import annotations

import numpy as np

from ..material import Material
from ..state import Box
from .geometry import sphere_fraction_inside


def _periodic_tree(positions: np.ndarray, box: Box, rmax: float):
    """cKDTree periodic in x, y (box) and effectively open in z; returns (tree, shifted points)."""
    from scipy.spatial import cKDTree

    p = np.array(positions, dtype=np.float64, copy=True).reshape(-1, 3)
    for k, L in ((0, box.lx), (1, box.ly)):
        p[:, k] = np.mod(p[:, k], L)
        p[p[:, k] >= L, k] = 0.0
    zmin = p[:, 2].min() if len(p) else 0.0
    p[:, 2] -= zmin
    span = (p[:, 2].max() if len(p) else 0.0)
    lz = 2.0 * span + 4.0 * rmax + 1.0 * box.lx  # large: no pair closes through z
    return cKDTree(p, boxsize=[box.lx, box.ly, lz]), p


def _slab_volume_profile(z: np.ndarray, R: float, edges: np.ndarray) -> np.ndarray:
    """Grain volume [m^3] inside each slab [edges[k], edges[k+1]] by exact sphere-slab intersection."""

    def F(e):  # total volume of all spheres below height e
        t = np.clip(e - z, -R, R)
        return float(np.sum(np.pi * (R * R * t - t ** 3 / 3.0) + 2.0 / 3.0 * np.pi * R ** 3))

    G = np.array([F(e) for e in edges])
    return np.diff(G)


def target_checks(positions: np.ndarray, box: Box, material: Material, n_slabs: int | None = None,
                  slab_R: float = 3.0, skin_R: float = 3.0, bulk_margin_R: float = 5.0,
                  local_radius_R: float = 5.0, n_blocked: int | None = None, n_bins: int = 30) -> dict:
    """Homogeneity and contact checks of a packing of equal grains (docs/model.md §3).  Pure function.

    Parameters
    ----------
    positions : (N, 3) centres [m]; x, y periodic in the box, z open
    box : volume; z range [zlo, zhi] defines the filling factor and the faces [m]
    material : gives R [m] (all grains have radius R)
    n_slabs : number of slabs of the profiles (default: slabs of about slab_R)
    slab_R : slab thickness of the profiles when n_slabs is None [R]
    skin_R : thickness of the top and bottom skins compared with the bulk [R]
    bulk_margin_R : the bulk excludes this much next to each skin's outer edge [R]
        (centres in [zlo + R + bulk_margin, zhi - R - bulk_margin])
    local_radius_R : counting radius of the local filling factor [R]
    n_blocked : the builder's blocked-grain count, copied into the result
    n_bins : bins of the histograms

    ``phi_z`` is the centre density in slabs tiling ``[zlo + R, zhi - R]`` (the
    homogeneity measure; flat up to the faces for uniform centres),
    ``phi_z_volume`` the exact volume fraction in slabs tiling ``[zlo, zhi]``;
    ``skin_*_rel`` = phi(skin)/phi(bulk) - 1 by centres, ``*_volume`` by exact
    volume (reference -R/s for a skin of thickness s).  Why two measures:
    docs/target.md, "Checks".

    Returns a dict (lengths [m] unless ``_R``): n_grains, n_blocked,
    filling_factor (N V_grain / (L^2 Lz)), phi_z, phi_z_volume, z_slab_R,
    z_slab_volume_R, phi_bulk, bulk_range_R, phi_skin_top, phi_skin_bottom, skin_top_rel,
    skin_bottom_rel, skin_top_rel_volume, skin_bottom_rel_volume, local_counts,
    local_phi (per-grain raw values), local_phi_mean/std, local_phi_interior_mean/std
    (grains whose counting sphere lies inside the volume),
    local_phi_corrected_mean/std, local_phi_hist (counts, edges), coordination_mean,
    coordination_hist (number of grains with 0, 1, 2, ... contacts), n_contacts,
    n_isolated, n_components, is_tree, max_overlap [m], min_z, max_z [m].
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    R = material.radius
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = len(x)
    L2 = box.lx * box.ly
    lz = box.zhi - box.zlo
    vg = material.grain_volume
    out: dict = {"n_grains": n, "n_blocked": n_blocked, "filling_factor": n * vg / (L2 * lz)}
    z = x[:, 2] - box.zlo

    # centre profile over [R, lz - R]
    span = lz - 2.0 * R
    ns = max(1, int(round(span / (slab_R * R)))) if n_slabs is None else int(n_slabs)
    edges = R + np.linspace(0.0, span, ns + 1)
    hist_c, _ = np.histogram(z, bins=edges)
    t = span / ns
    out["phi_z"] = hist_c * vg / (L2 * t)
    out["z_slab_R"] = 0.5 * (edges[1:] + edges[:-1]) / R
    # exact-volume profile over [0, lz]
    ns_v = max(1, int(round(lz / (slab_R * R)))) if n_slabs is None else int(n_slabs)
    edges_v = np.linspace(0.0, lz, ns_v + 1)
    out["phi_z_volume"] = _slab_volume_profile(z, R, edges_v) / (L2 * (lz / ns_v))
    out["z_slab_volume_R"] = 0.5 * (edges_v[1:] + edges_v[:-1]) / R

    # skins and bulk
    s = skin_R * R
    m = bulk_margin_R * R

    def centre_phi(a, b):
        if b <= a:
            return float("nan")
        return float(np.count_nonzero((z >= a) & (z < b))) * vg / (L2 * (b - a))

    bulk_lo, bulk_hi = R + s + m, lz - R - s - m
    if bulk_hi <= bulk_lo:  # short volume: the middle third
        bulk_lo, bulk_hi = R + span / 3.0, lz - R - span / 3.0
    phi_bulk = centre_phi(bulk_lo, bulk_hi)
    phi_top = centre_phi(lz - R - s, lz - R + 1e-9 * R)
    phi_bot = centre_phi(R - 1e-9 * R, R + s)
    out.update(phi_bulk=phi_bulk, phi_skin_top=phi_top, phi_skin_bottom=phi_bot,
               skin_top_rel=phi_top / phi_bulk - 1.0 if phi_bulk > 0 else float("nan"),
               skin_bottom_rel=phi_bot / phi_bulk - 1.0 if phi_bulk > 0 else float("nan"),
               bulk_range_R=(bulk_lo / R, bulk_hi / R))
    def volume_phi(a, b):
        return float(_slab_volume_profile(z, R, np.array([a, b]))[0]) / (L2 * (b - a))

    phi_bulk_v = volume_phi(bulk_lo, bulk_hi)
    nan = float("nan")
    out["skin_top_rel_volume"] = volume_phi(lz - s, lz) / phi_bulk_v - 1.0 if phi_bulk_v > 0 else nan
    out["skin_bottom_rel_volume"] = volume_phi(0.0, s) / phi_bulk_v - 1.0 if phi_bulk_v > 0 else nan

    if n == 0:
        return out
    r_loc = local_radius_R * R
    tree, _ = _periodic_tree(x, box, max(r_loc, 2.0 * R))
    counts = tree.query_ball_point(tree.data, r_loc, return_length=True).astype(np.int64)
    vloc = 4.0 / 3.0 * np.pi * r_loc ** 3
    lphi = counts * vg / vloc
    f = sphere_fraction_inside(z, r_loc, lz)
    inside = f >= 1.0
    corr = lphi / np.clip(f, 1e-12, None)
    out["local_counts"] = counts
    out["local_phi"] = lphi
    out["local_phi_mean"], out["local_phi_std"] = float(lphi.mean()), float(lphi.std())
    if inside.any():
        out["local_phi_interior_mean"] = float(lphi[inside].mean())
        out["local_phi_interior_std"] = float(lphi[inside].std())
    else:
        out["local_phi_interior_mean"] = out["local_phi_interior_std"] = float("nan")
    out["local_phi_corrected_mean"], out["local_phi_corrected_std"] = float(corr.mean()), float(corr.std())
    hi = max(float(corr.max()), float(lphi.max())) * 1.0001
    out["local_phi_hist"] = np.histogram(lphi, bins=n_bins, range=(0.0, hi))

    pairs = tree.query_pairs(2.0 * R, output_type="ndarray")
    if len(pairs):
        d = x[pairs[:, 0]] - x[pairs[:, 1]]
        d[:, 0] -= box.lx * np.round(d[:, 0] / box.lx)
        d[:, 1] -= box.ly * np.round(d[:, 1] / box.ly)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        keep = dist < 2.0 * R
        pairs, dist = pairs[keep], dist[keep]
    coord = np.bincount(pairs.ravel(), minlength=n) if len(pairs) else np.zeros(n, np.int64)
    out["n_contacts"] = int(len(pairs))
    out["coordination_mean"] = float(coord.mean())
    out["coordination_hist"] = np.bincount(coord)
    out["n_isolated"] = int(np.count_nonzero(coord == 0))
    out["max_overlap"] = float(np.max(2.0 * R - dist)) if len(pairs) else 0.0
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) \
        else coo_matrix((n, n))
    out["n_components"] = int(connected_components(g, directed=False)[0])
    out["is_tree"] = bool(out["n_components"] == 1 and out["n_contacts"] == n - 1)
    out["min_z"], out["max_z"] = float(x[:, 2].min()), float(x[:, 2].max())
    return out


def describe(checks: dict) -> str:
    """Human-readable summary of :func:`target_checks` (one quantity a line)."""
    def g(k, fmt="{:.4f}"):
        v = checks.get(k)
        return "n/a" if v is None else fmt.format(v)

    lines = [
        f"grains               {checks.get('n_grains')}  (blocked candidates: {checks.get('n_blocked')})",
        f"filling factor       {g('filling_factor')}",
        f"phi bulk / skins     bulk {g('phi_bulk')}  top 3R {g('phi_skin_top')} ({g('skin_top_rel', '{:+.1%}')})"
        f"  bottom 3R {g('phi_skin_bottom')} ({g('skin_bottom_rel', '{:+.1%}')})  [centre density]",
        f"skins (true volume)  top {g('skin_top_rel_volume', '{:+.1%}')}  bottom "
        f"{g('skin_bottom_rel_volume', '{:+.1%}')}  (uniform centres: -33.3% for 3R)",
    ]
    if "phi_z" in checks:
        pz = np.asarray(checks["phi_z"])
        lines.append(f"phi(z) slabs         {len(pz)}: min {pz.min():.4f} max {pz.max():.4f} "
                     f"std/mean {pz.std() / pz.mean() if pz.mean() > 0 else float('nan'):.3f}")
    if "local_phi_mean" in checks:
        lines.append(f"local phi (5R)       mean {g('local_phi_mean')} std {g('local_phi_std')}; interior "
                     f"{g('local_phi_interior_mean')} +- {g('local_phi_interior_std')}; corrected "
                     f"{g('local_phi_corrected_mean')} +- {g('local_phi_corrected_std')}")
    if "coordination_mean" in checks:
        lines.append(f"coordination         mean {g('coordination_mean')}  contacts {checks['n_contacts']}  "
                     f"isolated {checks['n_isolated']}  components {checks['n_components']}  "
                     f"tree {checks['is_tree']}")
        lines.append(f"max overlap          {g('max_overlap', '{:.4g}')} m")
    if "min_z" in checks:
        lines.append(f"centre z range       [{g('min_z', '{:.6g}')}, {g('max_z', '{:.6g}')}] m")
    if "surface_correction" in checks:
        lines.append(f"surface correction   {checks['surface_correction']}; directions tried {checks['n_tries']} "
                     f"(outside {checks['n_fail_outside']}, overlapping {checks['n_fail_overlap']})")
    return "\n".join(lines)
