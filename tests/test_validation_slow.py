"""Long physics validation at paper scale (marked ``slow``: ``python3 -m pytest -m slow``).

Not part of the default suite (minutes, not seconds).  Every expected value
comes from an equation or an independent computation, never from an earlier
run of the code:

1. a head-on collision (docs/model.md §2.1, friction off) against the dt -> 0
   reference, the same law solved as an ODE by scipy (DOP853, rtol 1e-12,
   exact event location; ``benchmarks/collision_reference.py``): restitution
   and contact time to 1e-4 at 0.1-30 m/s for three materials, and the
   sticking velocity to 1e-4;
2. the paper's target (docs/model.md §3: 93 R, phi = 0.267, about 51,000 grains),
   checked by an independent k-d tree: grain count, filling factor, the tree
   of contacts at 2R - delta_equ, no other overlap, homogeneous up to both
   faces;
3. the projectile at 30 m/s into that target for 2 us (20,000 steps of 51,000
   grains): momentum conserved to round-off, the energy ledger closing, the
   projectile slowed and the target set in motion.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from granmech import io as gio
from granmech.config import ImpactConfig
from granmech.impact import setup_impact
from granmech.material import Material
from granmech.state import GRAIN, PROJECTILE
from granmech.target import build_target

pytestmark = pytest.mark.slow

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
if not (BENCH / "crosscheck.py").exists():  # pragma: no cover
    pytest.skip("benchmarks/crosscheck.py is not in this checkout", allow_module_level=True)
sys.path.insert(0, str(BENCH))
import collision_reference as ref  # noqa: E402
import crosscheck  # noqa: E402  (its granmech side and schedule; LAMMPS is not run here)

MAT = Material()
R = MAT.radius
V_GRAIN = 4.0 / 3.0 * math.pi * R**3
RTOL = crosscheck.RTOL          # 1e-4, the cross-check tolerance


# =========================================================================
# 1. two-body collisions against the ODE reference
# =========================================================================
@pytest.mark.parametrize("case", sorted(crosscheck.CASES))
def test_collision_matches_ode_reference(case):
    """crosscheck.py's cases, speeds (0.1-30 m/s) and time steps, granmech against
    the ODE instead of LAMMPS."""
    gamma, A = crosscheck.CASES[case]["gamma"], crosscheck.CASES[case]["A"]
    p = ref.Params(gamma=gamma, A=A)
    assert p.mass == pytest.approx(MAT.density * V_GRAIN, rel=1e-14)   # the same grain
    v_stick = ref.sticking_velocity(p) if gamma > 0 else 0.0
    for v in crosscheck.SPEEDS:
        want = ref.collide(p, v)
        got = crosscheck.granmech_collide(gamma, A, v, crosscheck.dt_schedule(v, 1e-13, v_stick))
        assert got["stuck"] == want["stuck"], (case, v)
        if want["stuck"]:
            continue
        assert got["restitution"] == pytest.approx(want["restitution"], rel=RTOL), (case, v)
        assert got["contact_time"] == pytest.approx(want["contact_time"], rel=RTOL), (case, v)
        if A == 0.0:  # Hertz: e = 1 and the closed-form contact time
            assert got["restitution"] == pytest.approx(1.0, rel=RTOL)
            assert got["contact_time"] == pytest.approx(p.hertz_time(v), rel=RTOL)


def test_sticking_velocity_matches_ode_reference():
    want = ref.sticking_velocity(ref.Params())
    got = crosscheck.granmech_sticking(MAT.gamma, MAT.A)
    assert 0.1 < want < 1.0
    assert got == pytest.approx(want, rel=RTOL)


# =========================================================================
# 2. the paper's target
# =========================================================================
PHI, SIDE_R = 0.267, 93.0


@pytest.fixture(scope="module")
def paper_target():
    return build_target(MAT, PHI, side_R=SIDE_R, seed=0)


def test_paper_target_geometry(paper_target):
    L = SIDE_R * R
    st = paper_target.to_state()
    g = st.types == GRAIN
    x = st.x[g]
    n = len(x)
    # docs/model.md §3 step 5: N = phi L^3 / V_grain
    assert n == round(PHI * L**3 / V_GRAIN)
    assert n * V_GRAIN / L**3 == pytest.approx(PHI, abs=1 / n)
    assert np.all(x[:, 2] >= R * (1 - 1e-12)) and np.all(x[:, 2] <= L - R * (1 - 1e-12))
    # every pair closer than 2R, by an independent k-d tree (periodic in x, y)
    tree = cKDTree(x, boxsize=[L, L, L + 10 * R])
    pairs = tree.query_pairs(2.0 * R * (1 - 1e-9), output_type="ndarray")
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d[:, :2] -= L * np.round(d[:, :2] / L)
    dist = np.sqrt((d * d).sum(axis=1))
    # ... all of them contacts at the equilibrium distance 2R - delta_equ (docs/model.md §3 step 4)
    np.testing.assert_allclose(dist, 2.0 * R - MAT.delta_equ(), rtol=0, atol=1e-12)
    # ... forming one tree: N - 1 contacts, connected
    assert len(pairs) == n - 1
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    assert connected_components(graph, directed=False)[0] == 1
    # homogeneous up to both faces (docs/model.md §3): centre density of the outer 3R
    # within 5 % of the bulk (the skins were 15 % denser without the correction)
    z = x[:, 2]
    bulk = np.count_nonzero((z > 10 * R) & (z < L - 10 * R)) / (L - 20 * R)
    top = np.count_nonzero(z > L - 4 * R) / (3 * R)      # centres lie in [R, L - R]
    bottom = np.count_nonzero(z < 4 * R) / (3 * R)
    assert abs(top / bulk - 1) < 0.05 and abs(bottom / bulk - 1) < 0.05, (top / bulk, bottom / bulk)


# =========================================================================
# 3. the 30 m/s impact into the paper's target (the first 2 us)
# =========================================================================
V0 = 30.0
M_PROJ = 27.0 * MAT.density * V_GRAIN     # docs/model.md §4: radius 3R, mass 27 m


@pytest.fixture(scope="module")
def paper_impact(paper_target, tmp_path_factory):
    d = tmp_path_factory.mktemp("paper_impact")
    tg = paper_target
    gio.save_target(d / "target.h5", tg.to_state(), MAT, tg.params, tg.checks)
    cfg = ImpactConfig(v=V0, t_max=2e-6, dt=1e-10, frame_every=1e-6, ledger_every=1000)  # the peer benchmark's dt
    run = setup_impact(d / "target.h5", cfg, d / "run.h5")
    res = run.run()
    return run, res, d / "run.h5"


def test_paper_impact_conserves_momentum(paper_impact):
    run, _, _ = paper_impact
    s = run.state
    p0 = M_PROJ * V0
    P = (s.mass[:, None] * s.v).sum(axis=0)
    np.testing.assert_allclose(P / p0, [0.0, 0.0, -1.0], rtol=0, atol=1e-11)
    g = s.types == GRAIN
    assert (s.mass[g] * s.v[g, 2]).sum() < -0.5 * p0       # the target took most of it (0.83)


def test_paper_impact_energy_ledger_closes(paper_impact):
    run, res, out = paper_impact
    with gio.open_run(out, kind="impact") as f:
        total = f["ledger"]["total"][()]
        e_p0 = float(f["result"].attrs["E_projectile0"])
    assert e_p0 == pytest.approx(0.5 * M_PROJ * V0**2, rel=1e-12)
    assert len(total) >= 10
    assert np.max(np.abs(total - total[0])) / e_p0 < 5e-3  # measured 7.8e-4


def test_paper_impact_projectile_slowed(paper_impact):
    run, res, _ = paper_impact
    s = run.state
    p = int(np.nonzero(s.types == PROJECTILE)[0][0])
    speed = float(np.linalg.norm(s.v[p]))
    assert speed < 0.5 * V0                                   # measured 5.1 m/s
    assert s.v[p, 2] < 0.0                                    # still going in at 2 us
    assert res["steps"] == round(2e-6 / 1e-10)
