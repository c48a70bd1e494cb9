"""Particle arrays and the simulation box: the one place where the state lives.

A :class:`Box` is periodic in x and y (``0 <= x < lx``, ``0 <= y < ly``) and
open in z; ``zlo``/``zhi`` are the nominal z bounds of the volume the target was
built in (used for export and for the surface), not walls.  Either of x and y
may be open too (``periodic=(False, True)``, ...; :meth:`Box.open` for a box
with no periodic direction): positions are then never wrapped in it, the image
count stays 0, and pair separations are plain differences; ``lx``/``ly`` are
then only the nominal extent (it sizes the folded neighbour grid,
docs/engine.md "Open boundaries").

A :class:`State` holds every body of a simulation -- grains and, for an
impact, the projectile -- as plain numpy arrays (SI units):

==============  ==========  ====================================================
array           shape        meaning
==============  ==========  ====================================================
``x``           (N, 3) f8    centre position [m], x and y wrapped into the box where periodic
``v``           (N, 3) f8    velocity [m/s]
``omega``       (N, 3) f8    angular velocity [rad/s]
``radius``      (N,) f8      radius [m]
``mass``        (N,) f8      mass [kg]
``inertia``     (N,) f8      moment of inertia (solid sphere, 2/5 m r^2) [kg m^2]
``ids``         (N,) i8      stable identifier, 1-based (as in LAMMPS dumps)
``types``       (N,) i4      1 = grain, 2 = projectile, 3 = grain of an aggregate projectile
``image``       (N, 2) i4    periodic image counts in x and y (unwrapped x = x + image*L; 0 if open)
==============  ==========  ====================================================

``time`` [s] and ``step`` travel with the state.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .material import Material, ParameterError

GRAIN = 1
PROJECTILE = 2
PROJECTILE_GRAIN = 3


@dataclass(frozen=True)
class Box:
    """Simulation box [m]: periodic in x on [0, lx) and y on [0, ly), open in z.

    ``periodic`` (x, y): which of x and y are periodic (default both).  In an
    open direction nothing is wrapped and no minimum image is taken; ``lx`` or
    ``ly`` is then the nominal extent of the volume (positions may lie anywhere)."""

    lx: float
    ly: float
    zlo: float
    zhi: float
    periodic: tuple[bool, bool] = (True, True)

    def __post_init__(self) -> None:
        for name in ("lx", "ly"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f"box {name} must be a positive length in m, got {v!r}")
        if not (np.isfinite(self.zlo) and np.isfinite(self.zhi) and self.zhi > self.zlo):
            raise ParameterError(f"box z bounds must satisfy zlo < zhi (m), got {self.zlo!r}, {self.zhi!r}")
        p = self.periodic
        ok = (not isinstance(p, (str, bytes)) and np.ndim(p) == 1 and len(p) == 2
              and all(isinstance(f, (bool, np.bool_)) for f in p))
        if not ok:
            raise ParameterError(f"box periodic must be two booleans (periodic in x, in y), got {p!r}")
        object.__setattr__(self, "periodic", (bool(p[0]), bool(p[1])))

    @property
    def lengths(self) -> np.ndarray:
        return np.array([self.lx, self.ly, self.zhi - self.zlo])

    @property
    def periods(self) -> tuple[float, float]:
        """The periods in x and y [m] as the engine's kernels take them: lx, ly,
        or 0.0 for an open direction (a minimum image in a period 0 is the plain
        difference; nothing is wrapped)."""
        return (float(self.lx) if self.periodic[0] else 0.0, float(self.ly) if self.periodic[1] else 0.0)

    @property
    def fully_periodic(self) -> bool:
        """Whether x and y are both periodic (the box the engine knew first)."""
        return self.periodic == (True, True)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def enclosing(cls, x: np.ndarray, radius: np.ndarray | float, margin: float,
                  periodic: tuple[bool, bool] = (True, True)) -> "Box":
        """The box that holds spheres at x [m] of radius [m] with ``margin`` [m] of empty
        space on every side (periodic x, y: no sphere meets another's image).
        ``periodic`` as for :class:`Box`; (False, False) is :meth:`open`."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(x),))
        if not (np.isfinite(margin) and margin >= 0):
            raise ParameterError(f"margin must be a length >= 0 in m, got {margin!r}")
        if len(x) == 0:
            raise ParameterError("x must hold at least one position to enclose (m)")
        lo, hi = (x - r[:, None]).min(axis=0) - margin, (x + r[:, None]).max(axis=0) + margin
        return cls(lx=float(hi[0] - lo[0]), ly=float(hi[1] - lo[1]), zlo=float(lo[2]), zhi=float(hi[2]),
                   periodic=periodic)

    @classmethod
    def open(cls, x: np.ndarray, radius: np.ndarray | float, margin: float = 0.0) -> "Box":
        """A box with no periodic direction around spheres at x [m] of radius [m]
        (``margin`` [m] on every side of the nominal extent; the bodies may leave it:
        nothing is wrapped, and the neighbour grid folds, docs/engine.md)."""
        return cls.enclosing(x, radius, margin, periodic=(False, False))


@dataclass
class State:
    """All bodies of a simulation as arrays (see module docstring for units)."""

    x: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    ids: np.ndarray
    types: np.ndarray
    box: Box
    image: np.ndarray = field(default=None)  # type: ignore[assignment]
    time: float = 0.0
    step: int = 0

    def __post_init__(self) -> None:
        n = len(self.radius)
        self.x = np.ascontiguousarray(self.x, dtype=np.float64).reshape(n, 3)
        self.v = np.ascontiguousarray(self.v, dtype=np.float64).reshape(n, 3)
        self.omega = np.ascontiguousarray(self.omega, dtype=np.float64).reshape(n, 3)
        self.radius = np.ascontiguousarray(self.radius, dtype=np.float64)
        self.mass = np.ascontiguousarray(self.mass, dtype=np.float64)
        self.inertia = np.ascontiguousarray(self.inertia, dtype=np.float64)
        self.ids = np.ascontiguousarray(self.ids, dtype=np.int64)
        self.types = np.ascontiguousarray(self.types, dtype=np.int32)
        if self.image is None:
            self.image = np.zeros((n, 2), dtype=np.int32)
        self.image = np.ascontiguousarray(self.image, dtype=np.int32).reshape(n, 2)
        for name in ("mass", "inertia", "ids", "types"):
            if len(getattr(self, name)) != n:
                raise ParameterError(f"state array {name} has length {len(getattr(self, name))}, expected {n}")
        if n and (np.any(~np.isfinite(self.radius)) or np.any(self.radius <= 0)):
            raise ParameterError("every radius must be a positive length in m")
        if n and np.any(self.mass <= 0):
            raise ParameterError("every mass must be positive (kg)")

    @property
    def n(self) -> int:
        return len(self.radius)

    @classmethod
    def from_positions(cls, x: np.ndarray, box: Box, material: Material,
                       radius: np.ndarray | float | None = None,
                       types: np.ndarray | None = None) -> "State":
        """Bodies at rest at positions x [m], solid spheres of the material's density."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        n = len(x)
        r = np.full(n, material.radius) if radius is None else np.broadcast_to(
            np.asarray(radius, dtype=np.float64), (n,)).copy()
        m = material.density * 4.0 / 3.0 * np.pi * r**3
        return cls(x=x.copy(), v=np.zeros((n, 3)), omega=np.zeros((n, 3)), radius=r, mass=m,
                   inertia=0.4 * m * r * r, ids=np.arange(1, n + 1),
                   types=np.full(n, GRAIN, np.int32) if types is None else types, box=box)

    @classmethod
    def from_spheres(cls, x: np.ndarray, radius: np.ndarray | float, material: Material, box: Box, *,
                     v: np.ndarray | None = None, omega: np.ndarray | None = None,
                     types: np.ndarray | int = GRAIN, ids: np.ndarray | None = None) -> "State":
        """Any set of solid spheres of the material's density: centres x (N, 3) [m],
        radius (N,) or one value [m], velocities v [m/s] and angular velocities omega
        [rad/s] (default at rest), types (1 = grain), ids (default 1..N).  x and y are
        wrapped into the box where it is periodic.  Overlaps are allowed (they are contacts)."""
        x = np.array(x, dtype=np.float64, ndmin=2)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ParameterError(f"x must be an (N, 3) array of positions in m, got shape {x.shape}")
        n = len(x)
        if not np.all(np.isfinite(x)):
            raise ParameterError("every position must be finite (m)")
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,)).copy()

        def vec(a, what, unit):
            if a is None:
                return np.zeros((n, 3))
            a = np.array(a, dtype=np.float64, ndmin=2)
            a = np.broadcast_to(a, (n, 3)).copy() if a.shape in ((1, 3), (n, 3)) else None
            if a is None or not np.all(np.isfinite(a)):
                raise ParameterError(f"{what} must be finite, shape (N, 3) or (3,), in {unit}")
            return a

        ids = np.arange(1, n + 1) if ids is None else np.asarray(ids, dtype=np.int64)
        if len(ids) != n or len(np.unique(ids)) != n:
            raise ParameterError(f"ids must be {n} distinct integers (no unit)")
        m = material.density * 4.0 / 3.0 * np.pi * r**3
        st = cls(x=x, v=vec(v, "v", "m/s"), omega=vec(omega, "omega", "rad/s"), radius=r, mass=m,
                 inertia=0.4 * m * r * r, ids=ids, types=np.broadcast_to(np.asarray(types, np.int32), (n,)).copy(),
                 box=box)
        st.wrap()
        return st

    def copy(self) -> "State":
        return dataclasses.replace(self, **{f: getattr(self, f).copy() for f in ARRAY_FIELDS})

    def wrap(self) -> None:
        """Wrap x and y into the box where it is periodic, counting images."""
        for k, L in enumerate(self.box.periods):
            if L == 0.0:                    # open: never wrapped
                continue
            shift = np.floor(self.x[:, k] / L).astype(np.int32)
            self.x[:, k] -= shift * L
            self.image[:, k] += shift

    def unwrapped(self) -> np.ndarray:
        """Positions [m] with the periodic images undone (open directions as they are)."""
        out = self.x.copy()
        px, py = self.box.periods
        if px:
            out[:, 0] += self.image[:, 0] * px
        if py:
            out[:, 1] += self.image[:, 1] * py
        return out

    def momentum(self) -> np.ndarray:
        """Total linear momentum [kg m/s]."""
        return (self.mass[:, None] * self.v).sum(axis=0)

    def kinetic_energy(self) -> tuple[float, float]:
        """Translational and rotational kinetic energy [J]."""
        et = 0.5 * float(np.sum(self.mass * np.einsum("ij,ij->i", self.v, self.v)))
        er = 0.5 * float(np.sum(self.inertia * np.einsum("ij,ij->i", self.omega, self.omega)))
        return et, er


ARRAY_FIELDS = ("x", "v", "omega", "radius", "mass", "inertia", "ids", "types", "image")
