"""Porous target builder (docs/model.md §3; Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), Sec. II C).

A target is grown grain by grain in a volume periodic in x and y
(``0 <= x, y < L``) and bounded in z (grain centres in ``[R, Lz - R]``):

1. one grain at a random position;
2. every grain carries its *local count*: the number of grain centres within
   ``r_loc = local_radius_R * R`` of it (itself included); its local filling
   factor is ``count * V_grain / ((4/3) pi r_loc^3)``;
3. the candidate with the smallest local filling factor is taken (ties at
   random, uniformly);
4. a new grain is attached to it in a random isotropic direction at the
   equilibrium centre distance ``2R - delta_equ`` (the material's
   :meth:`~granmech.material.Material.delta_equ`), provided no other centre lies
   closer than 2R (periodic in x, y) and the new centre lies in ``[R, Lz - R]``;
   up to ``max_tries`` directions are tried, and a grain that cannot take a
   neighbour stops being a candidate (counted in ``n_blocked``);
5. until ``N = round(phi L^2 Lz / V_grain)`` grains are placed.

**Tree reading of step 4.**  The new grain touches its parent only: every other
centre is at least 2R away, i.e. it does not even touch.  Each grain but the
first thus brings exactly one contact, the contact network is a tree with
N - 1 contacts and the mean coordination number is 2(N - 1)/N (-> 2).

**Surface correction.**  Centres are confined to ``[R, Lz - R]``; for a grain
closer than ``r_loc`` to one of the planes ``z = R``, ``z = Lz - R`` part of
its counting sphere lies where no centre can be, so the literal count
(``surface_correction=False`` / ``"none"``) is low there; such grains are
picked too often and the target grows dense skins (+43 % in the centre density
of the outer 3R at phi = 0.347, docs/target.md).  The remedies
(``surface_correction=...``):

* ``"mirror"`` (the default, ``True``): the mirror images of the centres in
  the two planes are counted too, i.e. the missing part of the sphere is
  filled with the reflection of the part inside.  Counts stay integers.
* ``"fraction"``: the count is divided by the fraction ``f(z)`` of the
  counting sphere's volume inside ``R <= z <= Lz - R`` (sphere minus the
  spherical caps beyond the planes, cap volume ``pi h^2 (3 r_loc - h) / 3``);
  ``f >= 1/2 > 0``.
* ``"fraction_volume"``: the same with the faces of the volume, ``0 <= z <=
  Lz`` (the literal reading of docs/model.md §3; it under-corrects, because the slab
  ``0 <= z < R`` holds no centre).

Measured 3R skins (side 93 R) with ``"fraction_volume"``: +23 to +31 %; with
the default: about -4 % (phi = 0.191) to +4.5 % (phi = 0.347) of the bulk
centre density, ``"fraction"`` -4 % to +5.5 % (docs/target.md).  What is left
is a thin layer of grains at the plane (centres within 1R of it, +20 % at
phi = 0.347) that does not depend on r_loc (3R, 5R, 7R alike); a count over
several R cannot resolve it.

**Priority structure.**  Counts only ever increase, by one, for the grains
within ``r_loc`` of each new grain (or of its mirror image).  Candidates with
an integer key (the count; all of them except in the ``fraction`` modes) are
kept in a *bucket queue*, laid out as one array sorted by bucket (the layout of
Batagelj & Zaversnik's core decomposition): an increment is one swap, an
insertion shifts one element per higher bucket, the minimum is a scan up to the
lowest occupied bucket, and a grain is drawn uniformly at random inside the
lowest bucket, so ties are broken exactly at random.  In the ``fraction`` modes,
candidates with ``f < 1`` have a real-valued key ``count / f`` and are kept in
an indexed binary min-heap ordered by ``(key, index)`` (a key increase is a
sift-down); equal real keys there occur only with probability zero (centres at
the same z), and a tie between the heap minimum and the lowest bucket (``count
/ f`` exactly an integer) is broken at random with weight one for the heap
grain and one per bucket grain.  Every operation is O(1) or O(log N): the build
is linear in N up to the log of the heap.

Everything runs in one compiled loop (:func:`_grow`) over a cell grid (cell
size >= 2R; overlap test over the 27 neighbour cells, counting over the cells
within ``r_loc``); Python only calls it in chunks to report progress.
All lengths are SI (m) unless the name ends in ``_R`` (units of the grain
radius R).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numba import njit

from .material import Material, ParameterError
from .state import Box, State

#: Smallest side and height of the volume [R] (docs/model.md §3 and the task brief).
MIN_SIDE_R = 12.0
#: Largest filling factor accepted.  The tree growth of step 4 stalls (every
#: candidate blocked) at phi = 0.369-0.376 (side 12 R), 0.385-0.387 (20 R),
#: 0.395-0.397 (40 R), 0.401 (93 R) with max_tries = 100 (0.342 with 10 tries,
#: 0.419 with 1000, at 40 R; docs/target.md).  The limit stays below all of
#: these with max_tries = 100 and above the paper's 0.347; a stall still raises.
PHI_MAX = 0.36
#: Tolerance on the overlap check after a build [m] (round-off of positions).
OVERLAP_TOL = 1e-12
#: Grains placed per call of the compiled loop when a progress callback is given.
PROGRESS_CHUNK = 5000

_DEAD, _IN_BUCKETS, _IN_HEAP = 0, 1, 2
_NONE, _FRACTION, _MIRROR = 0, 1, 2


# ---------------------------------------------------------------- geometry
@njit(cache=True, inline="always")
def _cap_volume(h, r):
    """Volume of a spherical cap of height h of a sphere of radius r [m^3] (h clipped to [0, 2r])."""
    if h <= 0.0:
        return 0.0
    if h >= 2.0 * r:
        return 4.0 / 3.0 * math.pi * r ** 3
    return math.pi * h * h * (3.0 * r - h) / 3.0


@njit(cache=True)
def _fraction_inside(z, r, lz):
    """Fraction of the volume of a sphere (centre height z [m], radius r [m]) inside 0 <= z <= lz [m]."""
    vol = 4.0 / 3.0 * math.pi * r ** 3
    out = _cap_volume(r - z, r) + _cap_volume(z + r - lz, r)
    return 1.0 - out / vol


def sphere_fraction_inside(z, r: float, lz: float) -> np.ndarray:
    """Fraction of a sphere's volume inside the slab ``0 <= z <= lz`` (vectorised).

    z : centre heights [m]; r : sphere radius [m]; lz : slab thickness [m].
    Exactly 1 for ``r <= z <= lz - r``.
    """
    z = np.asarray(z, dtype=np.float64)

    def cap(h):
        h = np.clip(h, 0.0, 2.0 * r)
        return np.pi * h * h * (3.0 * r - h) / 3.0

    return 1.0 - (cap(r - z) + cap(z + r - lz)) / (4.0 / 3.0 * np.pi * r ** 3)


@njit(cache=True, inline="always")
def _min_image(d, L):
    return d - L * math.floor(d / L + 0.5)


@njit(cache=True, inline="always")
def _wrap(x, L):
    x = x - L * math.floor(x / L)
    if x >= L:  # round-off of a tiny negative x
        x = 0.0
    return x


@njit(cache=True, inline="always")
def _cell_index(v, size, n):
    c = int(v / size)
    if c < 0:
        return 0
    if c >= n:
        return n - 1
    return c


@njit(cache=True)
def _axis_cells(c, k, n, periodic, out):
    """Cells within k of cell c along one axis of n cells, each once; returns how many."""
    if periodic:
        if 2 * k + 1 >= n:
            for i in range(n):
                out[i] = i
            return n
        m = 0
        for d in range(-k, k + 1):
            out[m] = (c + d) % n
            m += 1
        return m
    lo = max(0, c - k)
    hi = min(n - 1, c + k)
    for i in range(lo, hi + 1):
        out[i - lo] = i
    return hi - lo + 1


# ------------------------------------------------------------ bucket queue
# Candidates with an integer key (their count) in one array ``arr`` sorted by
# bucket; bucket b occupies arr[bstart[b]:bstart[b+1]]; bucket 0 collects the
# removed (blocked) grains.  meta[0] = top = highest bucket in use; bstart[b]
# for b > top + 1 is stale until top grows.

@njit(cache=True)
def _bq_raise_top(newtop, bstart, meta):
    top = meta[0]
    if newtop > top:
        end = bstart[top + 1]
        for b in range(top + 2, newtop + 2):
            bstart[b] = end
        meta[0] = newtop


@njit(cache=True)
def _bq_insert(x, k, arr, bpos, bstart, meta):
    """Insert grain x into bucket k (shifts one element per higher bucket)."""
    _bq_raise_top(k, bstart, meta)
    top = meta[0]
    f = bstart[top + 1]
    for b in range(top, k, -1):
        s = bstart[b]
        if s < f:
            y = arr[s]
            arr[f] = y
            bpos[y] = f
        bstart[b + 1] += 1
        f = s
    arr[f] = x
    bpos[x] = f
    bstart[k + 1] += 1


@njit(cache=True)
def _bq_increment(x, c, arr, bpos, bstart, meta):
    """Move grain x from bucket c to bucket c + 1 (one swap)."""
    _bq_raise_top(c + 1, bstart, meta)
    last = bstart[c + 1] - 1
    y = arr[last]
    px = bpos[x]
    arr[px] = y
    bpos[y] = px
    arr[last] = x
    bpos[x] = last
    bstart[c + 1] -= 1


@njit(cache=True)
def _bq_remove_min(x, c, arr, bpos, bstart):
    """Move grain x of the lowest occupied bucket c to bucket 0 (removed)."""
    s = bstart[c]
    y = arr[s]
    px = bpos[x]
    arr[px] = y
    bpos[y] = px
    arr[s] = x
    bpos[x] = s
    for b in range(1, c + 1):
        bstart[b] = s + 1


@njit(cache=True)
def _bq_min(bstart, meta):
    """Lowest occupied bucket (>= 1), or -1 when the queue is empty."""
    for b in range(1, meta[0] + 1):
        if bstart[b] < bstart[b + 1]:
            return b
    return -1


# ------------------------------------------------------------ indexed heap
@njit(cache=True, inline="always")
def _hp_less(a, b, key):
    return key[a] < key[b] or (key[a] == key[b] and a < b)


@njit(cache=True)
def _hp_sift_up(i, heap, hpos, key):
    x = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        y = heap[p]
        if _hp_less(x, y, key):
            heap[i] = y
            hpos[y] = i
            i = p
        else:
            break
    heap[i] = x
    hpos[x] = i


@njit(cache=True)
def _hp_sift_down(i, heap, hpos, key, size):
    x = heap[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _hp_less(heap[c + 1], heap[c], key):
            c += 1
        y = heap[c]
        if _hp_less(y, x, key):
            heap[i] = y
            hpos[y] = i
            i = c
        else:
            break
    heap[i] = x
    hpos[x] = i


@njit(cache=True)
def _hp_pop(heap, hpos, key, size):
    """Remove the top of the heap; returns the new size."""
    hpos[heap[0]] = -1
    size -= 1
    if size > 0:
        heap[0] = heap[size]
        hpos[heap[0]] = 0
        _hp_sift_down(0, heap, hpos, key, size)
    return size


# ------------------------------------------------------------ growth kernel
# fp (m): L, Lz, R, contact distance 2R - delta_equ, r_loc, cell_xy, cell_z,
#         zmin = R, zmax = Lz - R, lower and upper plane of the surface correction
# ip:     n_cell_xy, n_cell_z, counting reach in cells (xy, z), max_tries, mode
#         (_NONE, _FRACTION, _MIRROR)
# sc:     n_placed, n_blocked, heap size, directions tried, outside [zmin, zmax], overlapping
# meta:   top bucket of the bucket queue
# Per grain: pos (m), counts (selection count), raw (centres within r_loc),
# frac (fraction of the counting sphere between the planes), qtype (queue).

@njit(cache=True)
def _is_free(x, y, z, parent, pos, head, nxt, fp, ip, bx, by, bz):
    """True when no centre other than ``parent`` lies closer than 2R to (x, y, z)."""
    L = fp[0]
    r2 = (2.0 * fp[2]) ** 2
    ncxy, ncz = ip[0], ip[1]
    cx = _cell_index(x, fp[5], ncxy)
    cy = _cell_index(y, fp[5], ncxy)
    cz = _cell_index(z, fp[6], ncz)
    mx = _axis_cells(cx, 1, ncxy, True, bx)
    my = _axis_cells(cy, 1, ncxy, True, by)
    mz = _axis_cells(cz, 1, ncz, False, bz)
    for a in range(mz):
        for b in range(my):
            for c in range(mx):
                i = head[(bz[a] * ncxy + by[b]) * ncxy + bx[c]]
                while i >= 0:
                    if i != parent:
                        dx = _min_image(pos[i, 0] - x, L)
                        dy = _min_image(pos[i, 1] - y, L)
                        dz = pos[i, 2] - z
                        if dx * dx + dy * dy + dz * dz < r2:
                            return False
                    i = nxt[i]
    return True


@njit(cache=True)
def _count_around(x, y, z, real, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
                  heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Add one to the selection count of every placed grain within r_loc of the point
    (x, y, z) [m], re-ordering the queues, and to its raw count when ``real`` (the point is a
    grain, not a mirror image); returns how many grains there were."""
    L = fp[0]
    rl2 = fp[4] * fp[4]
    ncxy, ncz = ip[0], ip[1]
    cx = _cell_index(x, fp[5], ncxy)
    cy = _cell_index(y, fp[5], ncxy)
    cz = _cell_index(z, fp[6], ncz)
    mx = _axis_cells(cx, ip[2], ncxy, True, bx)
    my = _axis_cells(cy, ip[2], ncxy, True, by)
    mz = _axis_cells(cz, ip[3], ncz, False, bz)
    m = 0
    for a in range(mz):
        for b in range(my):
            for c in range(mx):
                i = head[(bz[a] * ncxy + by[b]) * ncxy + bx[c]]
                while i >= 0:
                    dx = _min_image(pos[i, 0] - x, L)
                    dy = _min_image(pos[i, 1] - y, L)
                    dz = pos[i, 2] - z
                    if dx * dx + dy * dy + dz * dz <= rl2:
                        m += 1
                        counts[i] += 1
                        if real:
                            raw[i] += 1
                        if qtype[i] == _IN_BUCKETS:
                            _bq_increment(i, counts[i] - 1, arr, bpos, bstart, meta)
                        elif qtype[i] == _IN_HEAP:
                            key[i] = counts[i] / frac[i]
                            _hp_sift_down(hpos[i], heap, hpos, key, sc[2])
                    i = nxt[i]
    return m


@njit(cache=True)
def _add_grain(j, x, y, z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
               heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Place grain j at (x, y, z) [m]: update the counts within r_loc, the grid and the queues."""
    ncxy, ncz = ip[0], ip[1]
    mode = ip[5]
    m = _count_around(x, y, z, True, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
                      heap, hpos, key, sc, fp, ip, bx, by, bz)
    raw[j] = m + 1
    if mode == _MIRROR:  # mirror images in the planes z = fp[9] and z = fp[10]
        for plane in (fp[9], fp[10]):
            h = abs(z - plane)
            if h <= fp[4]:
                m += _count_around(x, y, 2.0 * plane - z, False, pos, counts, raw, frac, qtype, head, nxt,
                                   arr, bpos, bstart, meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
                if 2.0 * h <= fp[4]:  # its own image
                    m += 1
    cx = _cell_index(x, fp[5], ncxy)
    cy = _cell_index(y, fp[5], ncxy)
    cz = _cell_index(z, fp[6], ncz)
    pos[j, 0] = x
    pos[j, 1] = y
    pos[j, 2] = z
    cell = (cz * ncxy + cy) * ncxy + cx
    nxt[j] = head[cell]
    head[cell] = j
    counts[j] = m + 1
    f = _fraction_inside(z - fp[9], fp[4], fp[10] - fp[9])
    frac[j] = f
    if mode == _FRACTION and f < 1.0:
        qtype[j] = _IN_HEAP
        key[j] = counts[j] / f
        n = sc[2]
        heap[n] = j
        hpos[j] = n
        sc[2] = n + 1
        _hp_sift_up(n, heap, hpos, key)
    else:
        qtype[j] = _IN_BUCKETS
        _bq_insert(j, counts[j], arr, bpos, bstart, meta)
    sc[0] = j + 1


@njit(cache=True)
def _grow(rng, n_stop, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
          heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Grow the target until n_stop grains are placed.  Returns 0, or 1 when every grain is blocked."""
    L, dc, zmin, zmax = fp[0], fp[3], fp[7], fp[8]
    max_tries = ip[4]
    if sc[0] == 0 and n_stop > 0:
        x = rng.random() * L
        y = rng.random() * L
        z = zmin + rng.random() * (zmax - zmin)
        _add_grain(0, _wrap(x, L), _wrap(y, L), z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos,
                   bstart, meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
    while sc[0] < n_stop:
        # ---- step 3: the candidate of lowest (corrected) local filling factor
        cmin = _bq_min(bstart, meta)
        hsize = sc[2]
        if cmin < 0 and hsize == 0:
            return 1
        from_heap = False
        nb = 0
        if cmin >= 0:
            nb = bstart[cmin + 1] - bstart[cmin]
        if cmin < 0:
            from_heap = True
        elif hsize > 0:
            kh = key[heap[0]]
            if kh < cmin:
                from_heap = True
            elif kh == cmin:
                from_heap = rng.integers(0, nb + 1) == nb
        if from_heap:
            p = heap[0]
        else:
            p = arr[bstart[cmin] + rng.integers(0, nb)]
        # ---- step 4: attach a grain in a random direction
        placed = False
        for t in range(max_tries):
            sc[3] += 1
            cth = 2.0 * rng.random() - 1.0
            sth = math.sqrt(max(0.0, 1.0 - cth * cth))
            ph = 2.0 * math.pi * rng.random()
            z = pos[p, 2] + dc * cth
            if z < zmin or z > zmax:
                sc[4] += 1
                continue
            x = _wrap(pos[p, 0] + dc * sth * math.cos(ph), L)
            y = _wrap(pos[p, 1] + dc * sth * math.sin(ph), L)
            if not _is_free(x, y, z, p, pos, head, nxt, fp, ip, bx, by, bz):
                sc[5] += 1
                continue
            _add_grain(sc[0], x, y, z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart,
                       meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
            placed = True
            break
        if not placed:
            if from_heap:
                sc[2] = _hp_pop(heap, hpos, key, sc[2])
            else:
                _bq_remove_min(p, cmin, arr, bpos, bstart)
            qtype[p] = _DEAD
            sc[1] += 1
    return 0


# ------------------------------------------------------------ Python layer
@dataclass
class Target:
    """A porous target built by :func:`build_target`.

    positions : (N, 3) grain centres [m], x, y in [0, L), z in [R, Lz - R]
    box : the volume, ``Box(lx=L, ly=L, zlo=0, zhi=Lz)`` [m]
    material : the material it was built for (delta_equ depends on gamma)
    params : the build parameters (phi_requested, side_R, height_R, seed,
        surface_correction, max_tries, local_radius_R, n_requested)
    checks : :func:`target_checks` of the result (plus the builder's statistics)
    build_time_s : wall time of the growth [s] (compiled loop, after JIT)
    local_counts : (N,) the builder's final local counts (centres within
        local_radius_R * R, itself included)
    selection_counts : (N,) the counts the selection used (with the mirror
        images for ``surface_correction="mirror"``, else = local_counts)
    """

    positions: np.ndarray
    box: Box
    material: Material
    params: dict
    checks: dict
    build_time_s: float
    local_counts: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    selection_counts: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]

    @property
    def n(self) -> int:
        return len(self.positions)

    def to_state(self) -> State:
        """The target as a :class:`~granmech.state.State` of grains at rest."""
        return State.from_positions(self.positions, self.box, self.material)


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


#: Surface-correction modes (module docstring); ``True`` selects DEFAULT_SURFACE_CORRECTION.
SURFACE_CORRECTIONS = ("none", "fraction", "fraction_volume", "mirror")
DEFAULT_SURFACE_CORRECTION = "mirror"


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
    """Grow a porous target of filling factor phi (docs/model.md §3, Ringl et al. 2012 Sec. II C).

    Parameters
    ----------
    material : grain material; R = material.radius [m], contacts at 2R - delta_equ
    phi : requested filling factor, (0, PHI_MAX] [-]
    side_R : side L of the volume in x and y, periodic [R] (>= 12)
    height_R : height Lz of the volume in z, open [R] (>= 12; default side_R)
    seed : seed of the numpy PCG64 generator (non-negative integer)
    surface_correction : how the local count of grains near the faces is
        corrected when the next parent is chosen: True (= ``"mirror"``), False
        (= ``"none"``, the literal count), ``"fraction"`` (count divided by the
        fraction of the counting sphere inside [R, Lz - R]), ``"fraction_volume"``
        (same with [0, Lz]) or ``"mirror"`` (mirror images of the centres in the
        planes z = R and z = Lz - R are counted too); see the module docstring
    max_tries : random directions tried per parent before it is blocked
    local_radius_R : radius of the counting sphere of step 2 [R] (paper: 5)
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
    kmode = {"none": _NONE, "fraction": _FRACTION, "fraction_volume": _FRACTION, "mirror": _MIRROR}[mode]
    fp = np.array([L, Lz, R, dc, r_loc, cell_xy, cell_z, R, Lz - R, ca, cb], dtype=np.float64)
    ip = np.array([ncxy, ncz, reach_xy, reach_z, max_tries, kmode], dtype=np.int64)
    # rigorous bound on a count: balls of radius dc/2 around the centres are disjoint
    # (twice that with the mirror images)
    n_buckets = (2 if kmode == _MIRROR else 1) * int(((r_loc + 0.5 * dc) / (0.5 * dc)) ** 3) + 2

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
        status = _grow(rng, stop, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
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


# ------------------------------------------------------------ checks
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

    Two profiles are given.  ``phi_z`` (the homogeneity measure) counts grain
    *centres*: slabs tile the range ``[zlo + R, zhi - R]`` open to centres and
    phi = n_centres V_grain / (L^2 thickness); a packing with uniform centre
    density is flat in it up to the faces, so it isolates what the growth
    rule does.  ``phi_z_volume`` is the true volume fraction (exact
    sphere-slab intersection, slabs tiling [zlo, zhi]); it falls off within 2R
    of a face for purely geometric reasons (centres are at least R inside),
    e.g. a uniform centre density gives (s - R)/s = 2/3 of the bulk in a skin
    of s = 3R.  The skin deviations ``skin_top_rel``/``skin_bottom_rel`` are
    those of the centre measure: phi(skin)/phi(bulk) - 1; the ``*_volume``
    variants are the exact-volume ones (reference value -R/s).

    Returns a dict (lengths [m] unless ``_R``): n_grains, n_blocked,
    filling_factor (N V_grain / (L^2 Lz)), phi_z, phi_z_volume, z_slab_R,
    z_slab_volume_R, phi_bulk, phi_skin_top, phi_skin_bottom, skin_top_rel,
    skin_bottom_rel, skin_top_rel_volume, skin_bottom_rel_volume, local_phi
    (per-grain raw values), local_phi_mean/std, local_phi_interior_mean/std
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


def settle_check(state: State, material: Material, steps: int = 10_000, dt: float | None = None,
                 chunk: int = 500) -> dict:
    """Run a built target with the full contact model and report whether it stays at rest.

    The target's contacts sit at delta_equ, where the normal force vanishes;
    with no velocities nothing should move.  Reported (SI): the largest grain
    speed at integer steps, at half steps (v - dt/2 F/m, where friction chatter
    would hide, docs/model.md §2.5) and the largest angular velocity, each as the maximum
    over the run and at its end, and the kinetic energy.  The state is copied.
    """
    from .integrator import Simulation

    if steps < 1:
        raise ParameterError(f"settling steps must be >= 1 (steps), got {steps}")
    sim = Simulation(state.copy(), material, dt=dt)
    s = sim.state
    out = {"settle_steps": int(steps), "settle_dt": sim.dt, "settle_max_speed": 0.0,
           "settle_max_half_step_speed": 0.0, "settle_max_omega": 0.0, "settle_max_ke": 0.0}
    done = 0
    while done < steps:
        k = min(chunk, steps - done)
        sim.run(k)
        done += k
        vh = s.v - 0.5 * sim.dt * sim.F / s.mass[:, None]
        sp = float(np.sqrt(np.einsum("ij,ij->i", s.v, s.v)).max())
        sph = float(np.sqrt(np.einsum("ij,ij->i", vh, vh)).max())
        om = float(np.sqrt(np.einsum("ij,ij->i", s.omega, s.omega)).max())
        ke = sum(s.kinetic_energy())
        out["settle_max_speed"] = max(out["settle_max_speed"], sp)
        out["settle_max_half_step_speed"] = max(out["settle_max_half_step_speed"], sph)
        out["settle_max_omega"] = max(out["settle_max_omega"], om)
        out["settle_max_ke"] = max(out["settle_max_ke"], ke)
    out.update({"settle_final_speed": sp, "settle_final_half_step_speed": sph, "settle_final_omega": om,
                "settle_final_ke": ke, "settle_time": sim.state.time})
    return out
