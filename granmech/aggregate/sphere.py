"""A porous sphere grown by the target builder's lowest-local-filling-factor rule (docs/aggregates.md).

Lengths are SI (m) unless the name ends in ``_R`` (units of the grain radius R).
The compiled growth is :mod:`granmech.aggregate.ball`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..material import Material, ParameterError
from .ball import grow_ball
from .build import Aggregate, check_float, check_int, check_material, check_seed, clearance, contact_distance, \
    finish
from .checks import ball_volume_inside

#: Smallest sphere radius accepted [R].
MIN_RADIUS_R = 4.0
#: Largest filling factor accepted [-]: where the growth stalls with max_tries = 100 from
#: about 15 R (smaller spheres stall lower and raise RuntimeError; docs/aggregates.md,
#: "The limit on phi").
PHI_MAX = 0.35


def n_grains_for_sphere(radius_R: float, phi: float) -> int:
    """N = round(phi (r_s/R)^3): N V_grain = phi (4/3) pi r_s^3."""
    return int(round(phi * radius_R ** 3))


def _grid(rs: float, clear: float, r_loc: float):
    """Cells >= the clearance (overlap test over 27 cells), r_loc / k for counting."""
    k = max(1, int(r_loc // clear))
    cell_target = max(clear, r_loc / k)
    nc = max(1, int(2.0 * rs / cell_target))
    cell = 2.0 * rs / nc
    return nc, cell, int(math.ceil(r_loc / cell))


def sphere_checks(positions: np.ndarray, centre: np.ndarray, R: float, rs: float, r_loc: float) -> dict:
    """Checks of a porous sphere of radius rs [m] centred at ``centre`` [m]: n_outside (grains
    not wholly inside, 1e-12 m tolerance), phi_sphere (exact grain volume inside rs over the
    sphere's volume), phi_core (the same inside rs - r_loc - R, where no count is corrected;
    nan when that is below 2R) and phi_core_expected = phi_sphere (rs / (rs - R))^3, the core
    value of centres spread uniformly over the ball |x| <= rs - R open to them."""
    d = np.sqrt(np.sum((np.asarray(positions) - centre) ** 2, axis=1))
    vs = 4.0 / 3.0 * math.pi * rs ** 3
    phi_sphere = float(ball_volume_inside(d, R, rs).sum()) / vs
    r_core = rs - r_loc - R
    phi_core = float(ball_volume_inside(d, R, r_core).sum()) / (4.0 / 3.0 * math.pi * r_core ** 3) \
        if r_core >= 2.0 * R else float("nan")
    return {"sphere_radius": rs, "sphere_centre": np.asarray(centre, dtype=np.float64),
            "n_outside": int(np.count_nonzero(d + R > rs + 1e-12)), "max_centre_distance": float(d.max()),
            "phi_sphere": phi_sphere, "core_radius": r_core, "phi_core": phi_core,
            "phi_core_expected": phi_sphere * (rs / (rs - R)) ** 3}


def porous_sphere(radius_R: float, phi: float, material: Material, seed: int = 0, max_tries: int = 100,
                  local_radius_R: float = 5.0) -> Aggregate:
    """A porous sphere of radius radius_R R and filling factor phi: N = round(phi radius_R^3)
    grains grown as a tree by the target builder's rule (docs/model.md §3; Ringl, Bringa &
    Urbassek 2012, PRE 86, 061313, Sec. II C) inside the sphere: each new grain goes in a
    random direction at dc = 2R - delta_equ from the grain of lowest local filling factor
    (count of centres within local_radius_R R, corrected for the part of the counting sphere
    outside the ball open to centres), is accepted when its centre lies within r_s - R (the
    grain inside the sphere) and no other centre is closer than 2R; up to max_tries
    directions per parent (:mod:`granmech.aggregate.ball`).

    radius_R : sphere radius [R] (>= MIN_RADIUS_R); phi : filling factor (0, PHI_MAX] [-];
    seed : PCG64 seed (>= 0); max_tries : directions per parent (>= 1);
    local_radius_R : counting radius [R] (0, 100].
    Positions are centred on their centre of mass; ``checks["sphere_centre"]`` is the
    sphere's centre in those coordinates.
    Raises ParameterError (bad parameter) or RuntimeError (the growth stalled).
    """
    radius_R = check_float("radius_R", radius_R, MIN_RADIUS_R, 1e4, "sphere radius in units of the grain radius R")
    phi = check_float("phi", phi, 0.0, PHI_MAX, "filling factor, dimensionless", lo_open=True)
    check_material(material)
    seed = check_seed(seed)
    max_tries = check_int("max_tries", max_tries, 1, None, "number of directions per parent")
    local_radius_R = check_float("local_radius_R", local_radius_R, 0.0, 100.0,
                                 "counting radius in units of the grain radius R", lo_open=True)
    n_total = n_grains_for_sphere(radius_R, phi)
    if n_total < 1:
        raise ParameterError(f"phi = {phi:g} gives no grain in a sphere of radius {radius_R:g} R "
                             f"(phi is dimensionless, the radius in R)")
    R = material.radius
    rs = radius_R * R
    dc, clear = contact_distance(material), clearance(material)
    r_loc = local_radius_R * R
    nc, cell, reach = _grid(rs, clear, r_loc)
    fp = np.array([rs - R, R, dc, r_loc, cell, -rs, clear], dtype=np.float64)
    ip = np.array([nc, reach, max_tries], dtype=np.int64)
    n_buckets = int(((r_loc + 0.5 * dc) / (0.5 * dc)) ** 3) + 2
    pos = np.zeros((n_total, 3))
    counts = np.zeros(n_total, np.int64)
    frac = np.ones(n_total)
    qtype = np.zeros(n_total, np.int8)
    head = np.full(nc ** 3, -1, np.int64)
    nxt = np.full(n_total, -1, np.int64)
    arr = np.zeros(n_total, np.int64)
    bpos = np.full(n_total, -1, np.int64)
    bstart = np.zeros(n_buckets + 2, np.int64)
    meta = np.zeros(1, np.int64)
    heap = np.zeros(n_total, np.int64)
    hpos = np.full(n_total, -1, np.int64)
    key = np.zeros(n_total)
    sc = np.zeros(6, np.int64)
    nbuf = max(nc, 2 * reach + 1)
    bx, by, bz = np.zeros(nbuf, np.int64), np.zeros(nbuf, np.int64), np.zeros(nbuf, np.int64)
    rng = np.random.Generator(np.random.PCG64(seed))
    t0 = time.perf_counter()
    grow_ball(rng, n_total, pos, counts, frac, qtype, head, nxt, arr, bpos, bstart, meta, heap, hpos, key,
              sc, fp, ip, bx, by, bz)
    dt = time.perf_counter() - t0
    n_placed = int(sc[0])
    if n_placed < n_total:
        raise RuntimeError(f"porous-sphere growth stalled: every grain blocked after {n_placed} of {n_total} "
                           f"grains (phi reached {n_placed / radius_R ** 3:.4f} of {phi:g}); lower phi or "
                           f"raise max_tries")
    stats = {"n_blocked": int(sc[1]), "n_tries": int(sc[3]), "n_fail_outside": int(sc[4]),
             "n_fail_overlap": int(sc[5])}
    cm = pos.mean(axis=0)
    stats.update(sphere_checks(pos - cm, -cm, R, rs, r_loc))
    if stats["n_outside"]:
        raise RuntimeError(f"porous_sphere bug: {stats['n_outside']} grains not inside the sphere")
    params = {"radius_R": radius_R, "phi": phi, "seed": seed, "max_tries": max_tries,
              "local_radius_R": local_radius_R, "n_requested": n_total}
    return finish(pos, material, "porous_sphere", params, stats, dt, tree=True, checks_centre=np.zeros(3))
