"""Geometry helpers of the target builder: sphere-slab fractions, periodic wrap, cell grid.

Lengths in m (any consistent unit works).  Compiled helpers are called from
:mod:`granmech.target.growth`; :func:`sphere_fraction_inside` is the vectorised
version used by :mod:`granmech.target.checks`.  See docs/target.md.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _cap_volume(h, r):
    """Volume of a spherical cap of height h of a sphere of radius r [m^3] (h clipped to [0, 2r])."""
    if h <= 0.0:
        return 0.0
    if h >= 2.0 * r:
        return 4.0 / 3.0 * math.pi * r ** 3
    return math.pi * h * h * (3.0 * r - h) / 3.0


@njit(cache=True)
def fraction_inside(z, r, lz):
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
def min_image(d, L):
    """Minimum-image separation of d on a periodic axis of length L [m]."""
    return d - L * math.floor(d / L + 0.5)


@njit(cache=True, inline="always")
def wrap(x, L):
    """x wrapped into [0, L) [m]."""
    x = x - L * math.floor(x / L)
    if x >= L:  # round-off of a tiny negative x
        x = 0.0
    return x


@njit(cache=True, inline="always")
def cell_index(v, size, n):
    """Index of the cell of size ``size`` [m] holding coordinate v [m], clipped to [0, n - 1]."""
    c = int(v / size)
    if c < 0:
        return 0
    if c >= n:
        return n - 1
    return c


@njit(cache=True)
def axis_cells(c, k, n, periodic, out):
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
