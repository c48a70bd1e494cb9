"""Porous-target builder: parameters, the :class:`Target` result and :func:`build_target`.

Tree growth at the lowest local filling factor in a volume periodic in x, y
and open in z (docs/model.md §3; algorithm, surface-correction modes and
measurements in docs/target.md).  Lengths are SI (m) unless the name ends in
``_R`` (units of the grain radius R).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..io import load_target, save_target
from ..material import Material, ParameterError
from ..state import Box, State
from .checks import target_checks
from .growth import MODE_FRACTION, MODE_MIRROR, MODE_NONE, grow

#: Smallest side and height of the volume [R] (docs/model.md §3).
MIN_SIDE_R = 12.0
#: Largest filling factor accepted [-]: above the paper's 0.347, below where the
#: growth stalls with max_tries = 100 (docs/target.md, "The limit on φ").
PHI_MAX = 0.36
#: Tolerance on the overlap check after a build [m] (round-off of positions).
OVERLAP_TOL = 1e-12
#: Grains placed per call of the compiled loop when a progress callback is given.
PROGRESS_CHUNK = 5000
#: Surface-correction modes (docs/target.md, "Surface correction"); ``True`` selects
#: DEFAULT_SURFACE_CORRECTION, ``False`` ``"none"``.
SURFACE_CORRECTIONS = ("none", "fraction", "fraction_volume", "mirror")
DEFAULT_SURFACE_CORRECTION = "mirror"


@dataclass
class Target:
    """A porous target built by :func:`build_target`.

    positions : (N, 3) grain centres [m], x, y in [0, L), z in [R, Lz - R]
    box : the volume, ``Box(lx=L, ly=L, zlo=0, zhi=Lz)`` [m]
    material : the material it was built for (delta_equ depends on gamma)
    params : the build parameters (phi_requested, side_R, height_R, seed,
        surface_correction, max_tries, local_radius_R, n_requested)
    checks : :func:`~granmech.target.checks.target_checks` of the result (plus
        the builder's statistics)
    build_time_s : wall time of the growth [s] (compiled loop, after JIT); None
        for a target read from a file
    local_counts : (N,) the builder's final local counts (centres within
        local_radius_R * R, itself included)
    selection_counts : (N,) the counts the selection used (with the mirror
        images for ``surface_correction="mirror"``, else = local_counts)
    path : the file it was read from or last saved to (None: only in memory)
    """

    positions: np.ndarray
    box: Box
    material: Material
    params: dict
    checks: dict
    build_time_s: float | None
    local_counts: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    selection_counts: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    path: Path | None = field(repr=False, default=None)

    @property
    def n(self) -> int:
        return len(self.positions)

    def to_state(self) -> State:
        """The target as a :class:`~granmech.state.State` of grains at rest."""
        return State.from_positions(self.positions, self.box, self.material)

    def save(self, path: str | Path, overwrite: bool = False) -> Path:
        """Write the target file (docs/file-format.md) atomically; returns its path."""
        self.path = save_target(path, self.to_state(), self.material, self.params, self.checks,
                                overwrite=overwrite)
        return self.path

    @classmethod
    def load(cls, path: str | Path) -> "Target":
        """A target file as a Target (grains in the order of their ids)."""
        state, material, params, checks = load_target(path)
        order = np.argsort(state.ids, kind="stable")
        return cls(positions=state.x[order], box=state.box, material=material, params=params, checks=checks,
                   build_time_s=None, path=Path(path))


def _check_number(name: str, value, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number ({unit}), got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite ({unit}), got {value!r}")
    return v


def validate_params(phi, side_R, height_R, seed, max_tries, local_radius_R):
    """The builder's parameters checked (units in every message); returns them normalised
    (height_R None -> side_R; seed and max_tries as int)."""
    phi = _check_number("phi", phi, "filling factor, dimensionless")
    if not (0.0 < phi <= PHI_MAX):
        raise ParameterError(
            f"phi must lie in (0, {PHI_MAX}] (filling factor, dimensionless), got {phi:g}; "
            f"the tree growth of docs/model.md §3 stalls at phi ~ 0.38-0.40 (see docs/target.md)")
    side_R = _check_number("side_R", side_R, "units of the grain radius R")
    if side_R < MIN_SIDE_R:
        raise ParameterError(f"side_R must be >= {MIN_SIDE_R:g} (units of the grain radius R), got {side_R:g} R")
    height_R = side_R if height_R is None else _check_number("height_R", height_R, "units of the grain radius R")
    if height_R < MIN_SIDE_R:
        raise ParameterError(
            f"height_R must be >= {MIN_SIDE_R:g} (units of the grain radius R), got {height_R:g} R")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer (dimensionless), got {seed!r}")
    if isinstance(max_tries, (bool, np.bool_)) or not isinstance(max_tries, (int, np.integer)) or max_tries < 1:
        raise ParameterError(f"max_tries must be an integer >= 1 (number of directions), got {max_tries!r}")
    local_radius_R = _check_number("local_radius_R", local_radius_R, "units of the grain radius R")
    if not (0.0 < local_radius_R < 0.5 * side_R):
        raise ParameterError(
            f"local_radius_R must lie in (0, side_R/2) = (0, {0.5 * side_R:g}) (units of the grain radius R), "
            f"got {local_radius_R:g} R")
    return phi, side_R, height_R, int(seed), int(max_tries), local_radius_R


def n_grains_for(material: Material, phi: float, side_R: float, height_R: float | None = None) -> int:
    """N = round(phi L^2 Lz / V_grain) for a volume side_R x side_R x height_R [R]."""
    h = side_R if height_R is None else height_R
    return int(round(phi * side_R * side_R * h / (4.0 / 3.0 * math.pi)))


def surface_mode(surface_correction) -> str:
    """The surface-correction mode named by ``surface_correction`` (True -> the default)."""
    if isinstance(surface_correction, (bool, np.bool_)):
        return DEFAULT_SURFACE_CORRECTION if surface_correction else "none"
    if isinstance(surface_correction, str) and surface_correction in SURFACE_CORRECTIONS:
        return surface_correction
    raise ParameterError(f"surface_correction must be True, False or one of {', '.join(SURFACE_CORRECTIONS)} "
                         f"(a mode, no unit), got {surface_correction!r}")


def _grid(L: float, Lz: float, R: float, r_loc: float):
    """Cell grid: cells >= 2R (overlap test over 27 cells), r_loc / k for counting (k cells reach)."""
    k = max(1, int(r_loc // (2.0 * R)))
    cell_target = max(2.0 * R, r_loc / k)  # 2.5 R for r_loc = 5 R: counting over 5^3 cells
    ncxy = max(1, int(L / cell_target))
    ncz = max(1, int(Lz / cell_target))
    cell_xy, cell_z = L / ncxy, Lz / ncz
    return ncxy, ncz, cell_xy, cell_z, int(math.ceil(r_loc / cell_xy)), int(math.ceil(r_loc / cell_z))


def build_target(material: Material, phi: float, side_R: float = 93.0, height_R: float | None = None,
                 seed: int = 0, surface_correction: bool | str = True, max_tries: int = 100,
                 local_radius_R: float = 5.0,
                 progress: Callable[[int, int], None] | None = None) -> Target:
    """Grow a porous target of filling factor phi (docs/model.md §3; docs/target.md).

    Parameters
    ----------
    material : grain material; R = material.radius [m], contacts at 2R - delta_equ
    phi : requested filling factor, (0, PHI_MAX] [-]
    side_R : side L of the volume in x and y, periodic [R] (>= 12)
    height_R : height Lz of the volume in z, open [R] (>= 12; default side_R)
    seed : seed of the numpy PCG64 generator (non-negative integer)
    surface_correction : correction of the local count near the planes z = R,
        z = Lz - R when the next parent is chosen: True (= ``"mirror"``), False
        (= ``"none"``), or one of :data:`SURFACE_CORRECTIONS` (docs/target.md)
    max_tries : random directions tried per parent before it is blocked
    local_radius_R : radius of the counting sphere [R] (paper: 5)
    progress : optional callable(n_placed, n_total), called every
        :data:`PROGRESS_CHUNK` grains

    Raises
    ------
    ParameterError : a parameter is out of range (the message names it and its unit)
    RuntimeError : the growth stalled (every grain blocked) before N grains, or
        the result violates the construction (overlap deeper than delta_equ,
        a centre outside [R, Lz - R]) -- a bug, never a warning.
    """
    phi, side_R, height_R, seed, max_tries, local_radius_R = validate_params(
        phi, side_R, height_R, seed, max_tries, local_radius_R)
    mode = surface_mode(surface_correction)
    R = material.radius
    L, Lz = side_R * R, height_R * R
    delta = material.delta_equ()
    dc = 2.0 * R - delta
    if not (0.0 < dc <= 2.0 * R):
        raise ParameterError(f"material delta_equ = {delta:g} m must lie in [0, 2R) (m)")
    r_loc = local_radius_R * R
    n_total = n_grains_for(material, phi, side_R, height_R)
    if n_total < 1:
        raise ParameterError(f"phi = {phi:g} gives no grain in a {side_R:g} x {side_R:g} x {height_R:g} R^3 "
                             f"volume (phi is dimensionless, lengths in R)")

    ncxy, ncz, cell_xy, cell_z, reach_xy, reach_z = _grid(L, Lz, R, r_loc)
    # planes of the correction: the range open to centres, or the volume's faces
    ca, cb = (0.0, Lz) if mode == "fraction_volume" else (R, Lz - R)
    kmode = {"none": MODE_NONE, "fraction": MODE_FRACTION, "fraction_volume": MODE_FRACTION,
             "mirror": MODE_MIRROR}[mode]
    # array layout: granmech.target.growth
    fp = np.array([L, Lz, R, dc, r_loc, cell_xy, cell_z, R, Lz - R, ca, cb], dtype=np.float64)
    ip = np.array([ncxy, ncz, reach_xy, reach_z, max_tries, kmode], dtype=np.int64)
    # rigorous bound on a count: balls of radius dc/2 around the centres are disjoint
    # (twice that with the mirror images)
    n_buckets = (2 if kmode == MODE_MIRROR else 1) * int(((r_loc + 0.5 * dc) / (0.5 * dc)) ** 3) + 2

    pos = np.zeros((n_total, 3))
    counts = np.zeros(n_total, np.int64)      # selection count (with mirror images)
    raw = np.zeros(n_total, np.int64)         # centres within r_loc, itself included
    frac = np.ones(n_total)
    qtype = np.zeros(n_total, np.int8)
    head = np.full(ncxy * ncxy * ncz, -1, np.int64)
    nxt = np.full(n_total, -1, np.int64)
    arr = np.zeros(n_total, np.int64)
    bpos = np.full(n_total, -1, np.int64)
    bstart = np.zeros(n_buckets + 2, np.int64)
    meta = np.zeros(1, np.int64)
    heap = np.zeros(n_total, np.int64)
    hpos = np.full(n_total, -1, np.int64)
    key = np.zeros(n_total)
    sc = np.zeros(6, np.int64)
    nbuf = max(ncxy, ncz, 2 * max(reach_xy, reach_z) + 1)
    bx, by, bz = np.zeros(nbuf, np.int64), np.zeros(nbuf, np.int64), np.zeros(nbuf, np.int64)
    rng = np.random.Generator(np.random.PCG64(seed))

    t0 = time.perf_counter()
    chunk = n_total if progress is None else PROGRESS_CHUNK
    status = 0
    while sc[0] < n_total and status == 0:
        stop = min(n_total, int(sc[0]) + chunk)
        status = grow(rng, stop, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
                      heap, hpos, key, sc, fp, ip, bx, by, bz)
        if progress is not None:
            progress(int(sc[0]), n_total)
    build_time = time.perf_counter() - t0
    n_placed, n_blocked = int(sc[0]), int(sc[1])
    if n_placed < n_total:
        raise RuntimeError(
            f"target growth stalled: every grain blocked after {n_placed} of {n_total} grains "
            f"(phi reached {n_placed / n_total * phi:.4f} of {phi:g}); lower phi or raise max_tries")

    box = Box(lx=L, ly=L, zlo=0.0, zhi=Lz)
    t1 = time.perf_counter()
    checks = target_checks(pos, box, material, local_radius_R=local_radius_R, n_blocked=n_blocked)
    checks.update(n_tries=int(sc[3]), n_fail_outside=int(sc[4]), n_fail_overlap=int(sc[5]),
                  surface_correction=mode, checks_time_s=time.perf_counter() - t1)
    if not checks["max_overlap"] <= delta + OVERLAP_TOL:
        raise RuntimeError(f"target builder bug: overlap {checks['max_overlap']:.6g} m deeper than "
                           f"delta_equ = {delta:.6g} m")
    if checks["min_z"] < R or checks["max_z"] > Lz - R:
        raise RuntimeError(f"target builder bug: centre z outside [R, Lz - R]: "
                           f"[{checks['min_z']:.6g}, {checks['max_z']:.6g}] m vs [{R:.6g}, {Lz - R:.6g}] m")
    params = dict(phi_requested=phi, side_R=side_R, height_R=height_R, seed=seed,
                  surface_correction=mode, max_tries=max_tries,
                  local_radius_R=local_radius_R, n_requested=n_total)
    return Target(positions=pos, box=box, material=material, params=params, checks=checks,
                  build_time_s=build_time, local_counts=raw, selection_counts=counts)
