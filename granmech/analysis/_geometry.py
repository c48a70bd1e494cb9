"""Geometry shared by the analyses: frames, periodic distances, sphere volumes.

The box is periodic in x on [0, lx) and y on [0, ly) and open in z (docs/model.md §2.6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..material import ParameterError
from ..state import GRAIN, PROJECTILE


@dataclass(frozen=True)
class Frame:
    """One snapshot of the bodies as plain arrays (SI units).

    x (N, 3) [m], radius (N,) [m]; optional ids (N,), types (N,) (1 grain,
    2 projectile; default all grains), v (N, 3) [m/s], mass (N,) [kg],
    omega (N, 3) [rad/s], time [s].
    """

    x: np.ndarray
    radius: np.ndarray
    ids: np.ndarray | None = None
    types: np.ndarray | None = None
    v: np.ndarray | None = None
    mass: np.ndarray | None = None
    omega: np.ndarray | None = None
    time: float | None = None

    @classmethod
    def coerce(cls, obj) -> "Frame":
        """A Frame from a Frame, a dict of arrays or an object with those attributes."""
        if isinstance(obj, Frame):
            return obj
        get = (lambda k: obj.get(k)) if isinstance(obj, dict) else (lambda k: getattr(obj, k, None))
        x = get("x")
        if x is None:
            raise ParameterError("a frame needs positions 'x' (N, 3) in m")
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        n = len(x)
        radius = get("radius")
        if radius is None:
            raise ParameterError("a frame needs 'radius' (N,) in m")
        radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)).copy()

        def opt(k, dtype, shape):
            a = get(k)
            if a is None:
                return None
            a = np.asarray(a, dtype=dtype)
            if a.size != int(np.prod(shape)):
                raise ParameterError(f"frame array {k!r} has {a.size} values, expected shape {shape}")
            return a.reshape(shape)

        return cls(x=x, radius=radius, ids=opt("ids", np.int64, (n,)), types=opt("types", np.int64, (n,)),
                   v=opt("v", np.float64, (n, 3)), mass=opt("mass", np.float64, (n,)),
                   omega=opt("omega", np.float64, (n, 3)),
                   time=None if get("time") is None else float(get("time")))

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def grain_mask(self) -> np.ndarray:
        if self.types is None:
            return np.ones(self.n, dtype=bool)
        return self.types == GRAIN

    @property
    def projectile_index(self) -> int | None:
        """Index of the (first) projectile body, or None."""
        if self.types is None:
            return None
        idx = np.flatnonzero(self.types == PROJECTILE)
        return int(idx[0]) if len(idx) else None

    def masses(self, density: float) -> np.ndarray:
        """The given masses, or rho (4/3) pi r^3 [kg]."""
        if self.mass is not None:
            return self.mass
        return density * 4.0 / 3.0 * math.pi * self.radius**3


def wrap(x: np.ndarray, lx: float, ly: float) -> np.ndarray:
    """Positions with x and y wrapped into [0, lx) x [0, ly) (a copy)."""
    out = np.array(x, dtype=np.float64, copy=True).reshape(-1, 3)
    for k, L in ((0, lx), (1, ly)):
        out[:, k] = np.mod(out[:, k], L)
        out[out[:, k] >= L, k] = 0.0  # np.mod can return L for tiny negative values
    return out


def minimum_image(d: np.ndarray, L: float) -> np.ndarray:
    """Minimum-image displacement along a periodic axis of length L."""
    return d - L * np.round(d / L)


def horizontal_distance(x: np.ndarray, axis: tuple, lx: float, ly: float) -> np.ndarray:
    """Periodic (minimum image) distance [m] of each point from the vertical line through axis=(x0, y0)."""
    dx = minimum_image(x[:, 0] - axis[0], lx)
    dy = minimum_image(x[:, 1] - axis[1], ly)
    return np.hypot(dx, dy)


def periodic_tree(x: np.ndarray, lx: float, ly: float, reach: float) -> tuple[cKDTree, np.ndarray, float]:
    """A k-d tree periodic in x, y and effectively open in z.

    z is shifted to start at 0 and given a box length larger than twice the
    extent plus ``reach`` [m], so that no pair within ``reach`` is formed
    across the artificial z period. Returns (tree, shifted positions, z shift).
    """
    p = wrap(x, lx, ly)
    if len(p) == 0:
        zshift = 0.0
        zbox = 1.0
    else:
        zshift = float(p[:, 2].min())
        p[:, 2] -= zshift
        zbox = 2.0 * float(p[:, 2].max()) + 2.0 * reach + 1e-12 + 1e-9 * max(lx, ly)
    return cKDTree(p, boxsize=[lx, ly, zbox]), p, zshift


def contact_pairs(x: np.ndarray, radius: np.ndarray, lx: float, ly: float, tol: float = 0.0) -> np.ndarray:
    """Pairs (i, j), i < j, with centre distance < r_i + r_j + tol [m] (periodic in x, y)."""
    if len(x) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    reach = 2.0 * float(radius.max()) + tol
    tree, p, _ = periodic_tree(x, lx, ly, reach)
    pairs = tree.query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    d = p[pairs[:, 0]] - p[pairs[:, 1]]
    d[:, 0] = minimum_image(d[:, 0], lx)
    d[:, 1] = minimum_image(d[:, 1], ly)
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    keep = dist < radius[pairs[:, 0]] + radius[pairs[:, 1]] + tol
    return pairs[keep].astype(np.int64)


def local_filling_factor(x: np.ndarray, lx: float, ly: float, R: float, count_radius_R: float = 5.0,
                         centres: np.ndarray | None = None) -> np.ndarray:
    """Local filling factor of each point (docs/model.md §3 step 2).

    phi_loc = (number of grain centres ``x`` within ``count_radius_R`` R of the
    point, itself included) * V_grain / ((4/3) pi (count_radius_R R)^3), with
    V_grain = (4/3) pi R^3, periodic in x and y. ``centres`` are the query
    points (default: the grains themselves). No surface correction: the
    figures compare each grain with itself, which cancels the surface deficit.
    """
    rc = count_radius_R * R
    q = x if centres is None else centres
    if len(q) == 0:
        return np.zeros(0)
    if len(x) == 0:
        return np.zeros(len(q))
    allp = np.vstack([x, q])
    tree_all, p_all, _ = periodic_tree(allp, lx, ly, rc)
    tree = cKDTree(p_all[: len(x)], boxsize=tree_all.boxsize)
    counts = np.asarray(tree.query_ball_point(p_all[len(x):], rc, return_length=True), dtype=float)
    return counts * (R / rc) ** 3


def ball_points(n_per_axis: int) -> np.ndarray:
    """Quadrature points of the unit ball: centres of a cubic lattice of spacing 2/n inside it.

    Each point stands for 1/len(points) of the sphere's volume. n=4 gives 32
    points (second moment per axis 0.1875 against 0.2 exact), n=6 gives 136.
    """
    n = int(n_per_axis)
    if n < 1:
        raise ParameterError(f"quadrature points per axis must be >= 1, got {n_per_axis!r}")
    c = (np.arange(n) + 0.5) * 2.0 / n - 1.0
    g = np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = g[np.einsum("ij,ij->i", g, g) <= 1.0]
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    return pts


def sphere_samples(x: np.ndarray, radius: np.ndarray, n_per_axis: int, chunk: int = 20000):
    """Yield (points (k, 3) [m], weights (k,) [m^3]) that split each sphere's volume."""
    unit = ball_points(n_per_axis)
    w_unit = 4.0 / 3.0 * math.pi / len(unit)
    for s in range(0, len(x), chunk):
        xs = x[s:s + chunk]
        rs = radius[s:s + chunk]
        pts = (xs[:, None, :] + rs[:, None, None] * unit[None, :, :]).reshape(-1, 3)
        w = np.repeat(w_unit * rs**3, len(unit))
        yield pts, w


def match_ids(reference_ids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Index into ``reference_ids`` of each id in ``wanted``; -1 where it is absent."""
    reference_ids = np.asarray(reference_ids)
    wanted = np.asarray(wanted)
    out = np.full(len(wanted), -1, dtype=np.int64)
    if len(reference_ids) == 0 or len(wanted) == 0:
        return out
    order = np.argsort(reference_ids, kind="stable")
    srt = reference_ids[order]
    pos = np.searchsorted(srt, wanted)
    ok = pos < len(srt)
    ok[ok] = srt[pos[ok]] == wanted[ok]
    out[ok] = order[pos[ok]]
    return out
