"""Shared fixtures of the physics test-suite.

Everything here is built from the model's equations (docs/model.md §1-2), never from the
engine's own output: the material numbers are recomputed from their closed
forms, and the many-grain systems are geometric constructions whose contact
overlaps are known in advance.
"""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numba
import numpy as np
import pytest

from granmech.material import Material
from granmech.state import Box, State

# --------------------------------------------------------------------------
# Independent closed forms (docs/model.md §1, §2.1).  Written out here on purpose:
# the tests compare the engine with these, not with itself.
# --------------------------------------------------------------------------
R0 = 0.76e-6          # grain radius [m]
RHO0 = 2000.0         # density [kg/m^3]
Y0 = 54e9             # Young's modulus [Pa]
NU0 = 0.17            # Poisson ratio
GAMMA0 = 0.05         # adhesion parameter [J/m^2]
XI0 = 2e-10           # rolling yield distance [m]


def reduced_radius(ri, rj):
    """R_red = R_i R_j / (R_i + R_j) (docs/model.md §1)."""
    return ri * rj / (ri + rj)


def reduced_modulus(Y=Y0, nu=NU0):
    """M = Y / (2 (1 - nu^2)) (docs/model.md §1)."""
    return Y / (2.0 * (1.0 - nu * nu))


def shear_modulus(Y=Y0, nu=NU0):
    """G = Y / (2 (1 + nu)) (docs/model.md §1)."""
    return Y / (2.0 * (1.0 + nu))


def sphere_mass(r, rho=RHO0):
    """m = rho (4/3) pi r^3 (docs/model.md §1)."""
    return rho * 4.0 / 3.0 * math.pi * r**3


def f_adh(rred, gamma=GAMMA0):
    """f_adh = 4 pi R_red gamma (docs/model.md §2.1)."""
    return 4.0 * math.pi * rred * gamma


def delta_equ(rred, gamma=GAMMA0, M=None):
    """delta_equ = (9 pi^2 gamma^2 R_red / M^2)^(1/3) (docs/model.md §2.1)."""
    M = reduced_modulus() if M is None else M
    return (9.0 * math.pi**2 * gamma**2 * rred / M**2) ** (1.0 / 3.0)


def hertz_prefactor():
    """2 (15/16)^(2/5) * int_0^1 dx / sqrt(1 - x^(5/2)) = 2.868.

    Energy conservation mu v^2/2 = (8/15) M sqrt(R_red) delta^(5/2) gives the
    maximum overlap delta_m = (15 mu v^2 / (16 M sqrt(R_red)))^(2/5) and the
    contact time t_c = 2 (delta_m / v) int_0^1 dx / sqrt(1 - x^(5/2)).
    With u = x^(5/2) the integral is (2/5) B(2/5, 1/2) (Euler beta function).
    """
    from scipy.special import beta

    return 2.0 * (15.0 / 16.0) ** 0.4 * 0.4 * beta(0.4, 0.5)


def hertz_time(v, mu, rred, M=None):
    """Hertz contact time t_c = 2.868 (mu^2 / (R_red M^2 v))^(1/5) (Landau & Lifshitz §9)."""
    M = reduced_modulus() if M is None else M
    return hertz_prefactor() * (mu**2 / (rred * M**2 * v)) ** 0.2


def kinetic_energy(state: State) -> float:
    """Translational + rotational kinetic energy, sum m v^2/2 + I w^2/2 [J]."""
    return 0.5 * float(np.sum(state.mass[:, None] * state.v**2)) + \
        0.5 * float(np.sum(state.inertia[:, None] * state.omega**2))


def angular_momentum(state: State) -> np.ndarray:
    """L = sum m r x v + I w about the origin, from the unwrapped positions [kg m^2/s]."""
    r = state.unwrapped()
    return (state.mass[:, None] * np.cross(r, state.v)).sum(axis=0) + \
        (state.inertia[:, None] * state.omega).sum(axis=0)


# --------------------------------------------------------------------------
# System builders
# --------------------------------------------------------------------------
def jittered_cubic_cluster(mat: Material, n_side=(7, 7, 6), periodic=True, seed=1,
                           v_rms=1.0, w_rms=1e5):
    """A loose cluster: grains on a jittered simple-cubic lattice.

    Lattice spacing s = 2R - 0.9 delta_equ; each coordinate is jittered by at
    most 0.4 delta_equ, so the axial neighbours overlap by
    0.9 delta_equ +- 0.8 delta_equ, i.e. between 0.1 and 1.7 delta_equ
    (< 2 delta_equ, and > 0: every lattice bond is a contact); diagonal
    neighbours are at ~ s sqrt(2) = 2.8 R and never touch.

    ``periodic``: the box matches the lattice in x and y (the bonds across the
    faces are contacts too); otherwise the cluster floats in the middle of a
    box 5 times wider so that nothing ever wraps.
    Random velocities (normal, v_rms per component, m/s) and angular
    velocities (w_rms per component, rad/s) make every channel active.
    """
    R = mat.radius
    de = delta_equ(reduced_radius(R, R), mat.gamma, reduced_modulus(mat.youngs_modulus, mat.poisson_ratio))
    s = 2.0 * R - 0.9 * de
    nx, ny, nz = n_side
    rng = np.random.default_rng(seed)
    ii, jj, kk = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    x = np.stack([ii.ravel(), jj.ravel(), kk.ravel()], axis=1) * s + 0.5 * s
    x = x + rng.uniform(-0.4 * de, 0.4 * de, x.shape)
    if periodic:
        box = Box(lx=nx * s, ly=ny * s, zlo=0.0, zhi=nz * s)
    else:
        L = 5.0 * max(nx, ny) * s
        x[:, 0] += 0.5 * L - 0.5 * nx * s
        x[:, 1] += 0.5 * L - 0.5 * ny * s
        box = Box(lx=L, ly=L, zlo=0.0, zhi=nz * s)
    st = State.from_positions(x, box, mat)
    st.v[:] = rng.normal(0.0, v_rms, (st.n, 3))
    st.omega[:] = rng.normal(0.0, w_rms, (st.n, 3))
    return st


def fcc_cluster(mat: Material, cells=(5, 5, 4)):
    """A compacted cluster: an FCC lattice with nearest-neighbour distance 2R - delta_equ.

    Every nearest-neighbour bond sits exactly at the equilibrium overlap
    delta_equ (docs/model.md §2.1), so the cluster is in mechanical equilibrium at rest;
    inner grains have 12 contacts.  Periodic in x and y (the box is a whole
    number of cubic cells), open in z.
    """
    R = mat.radius
    de = delta_equ(reduced_radius(R, R), mat.gamma, reduced_modulus(mat.youngs_modulus, mat.poisson_ratio))
    a = (2.0 * R - de) * math.sqrt(2.0)   # cubic lattice constant, nn distance a/sqrt(2)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cx, cy, cz = cells
    pts = [(np.array([i, j, k]) + b) for i in range(cx) for j in range(cy) for k in range(cz) for b in basis]
    x = np.array(pts) * a + np.array([0.25 * a, 0.25 * a, 2.0 * R])
    box = Box(lx=cx * a, ly=cy * a, zlo=0.0, zhi=cz * a + 4.0 * R)
    return State.from_positions(x, box, mat)


# --------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------
@pytest.fixture(scope="session")
def mat() -> Material:
    """The default silica material (docs/model.md §1)."""
    return Material()


@pytest.fixture
def loose_cluster(mat):
    """Factory of fresh loose (jittered cubic) clusters; see :func:`jittered_cubic_cluster`."""
    def make(**kw):
        return jittered_cubic_cluster(mat, **kw)
    return make


@pytest.fixture
def compact_cluster(mat):
    """Factory of fresh FCC clusters at delta_equ; see :func:`fcc_cluster`."""
    def make(material=None, **kw):
        return fcc_cluster(mat if material is None else material, **kw)
    return make


@pytest.fixture
def restore_threads():
    """Give numba its original number of threads back after the test."""
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


def approx(expected, rel=None, abs=0.0):
    """pytest.approx without its default absolute tolerance of 1e-12, which would make every
    comparison of a small SI quantity (1e-9 s, 1e-10 m, 1e-16 J) pass trivially."""
    return pytest.approx(expected, rel=rel, abs=abs)


# --------------------------------------------------------------------------
# Run files compared bit for bit (kill-and-resume tests of impacts and collisions)
# --------------------------------------------------------------------------
#: /result attributes that hold wall-clock timings, not results
TIMING = ("wall_s", "cpu_s")


def _same_value(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    return a.shape == b.shape and np.array_equal(a, b)


def run_file_contents(path: Path) -> dict:
    """Every dataset (``/name``) and attribute (``/name@attr``) of an HDF5 file, except the
    root's ``created`` and the timings in /result."""
    items = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            key = "/" + name
            if isinstance(obj, h5py.Dataset):
                items[key] = obj[()]
            for k, v in obj.attrs.items():
                if (key, k) == ("/", "created") or (key == "/result" and k in TIMING):
                    continue
                items[f"{key}@{k}"] = v
        visit("", f)
        f.visititems(visit)
    return items


def assert_run_files_equal(a: Path, b: Path) -> None:
    """Every group, dataset and attribute of two run files equal (bit for bit), except
    the root's ``created`` and the timings in /result."""
    ca, cb = run_file_contents(a), run_file_contents(b)
    assert sorted(ca) == sorted(cb), set(ca) ^ set(cb)
    differ = [k for k in ca if not _same_value(ca[k], cb[k])]
    assert not differ, differ

