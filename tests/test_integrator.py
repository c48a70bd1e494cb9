"""The integrator (granmech.engine.Simulation) on many-grain systems, the
friction stability of a compacted cluster (docs/model.md §2.5) and the time-step checks.

Conservation laws are checked against their definitions computed here from the
state arrays (momentum sum m v, angular momentum sum m r x v + I w about the
origin, kinetic energy), not against the engine's own diagnostics; the ledger
``energies()['total']`` is the one engine quantity under test.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np
import pytest

from conftest import (approx, R0, angular_momentum, delta_equ, fcc_cluster, hertz_time, jittered_cubic_cluster,
                      kinetic_energy, reduced_modulus, reduced_radius, shear_modulus, sphere_mass)
from granmech.engine import LIST_LEAD, SKIN_R, Simulation, SimulationError
from granmech.engine.neighbors import brute_force_pairs
from granmech.material import Material, ParameterError
from granmech.state import Box, State
from granmech.timestep import check_timestep, default_timestep

MAT = Material()
DT0 = default_timestep(MAT)
NSTEPS = 1000


def by_id(state, arr):
    """Rows of a per-body array in id order (the engine may reorder bodies)."""
    return arr[np.argsort(state.ids)]


# ====================================================================== shared runs
@pytest.fixture(scope="module")
def periodic_run():
    """The loose jittered-cubic cluster, periodic in x, y, 1000 steps at the default dt
    (with a 0.15 R skin, so that the lists are rebuilt during the run)."""
    st = jittered_cubic_cluster(MAT, periodic=True)
    p0 = (st.mass[:, None] * st.v).sum(axis=0)
    pscale = float(np.sum(st.mass * np.linalg.norm(st.v, axis=1)))
    ke0 = kinetic_energy(st)
    sim = Simulation(st, MAT, skin=0.15 * R0)
    cc0 = sim.contact_counts()
    z0 = st.x[:, 2].copy()            # in the engine's body order at the time of cc0
    e0 = sim.energies()
    sim.run(NSTEPS)
    return dict(sim=sim, state=st, p0=p0, pscale=pscale, ke0=ke0, e0=e0, e1=sim.energies(), cc0=cc0, z0=z0)


@pytest.fixture(scope="module")
def free_run():
    """The same kind of cluster floating in a wide box (nothing wraps), 1000 steps."""
    st = jittered_cubic_cluster(MAT, periodic=False, seed=2)
    r = st.unwrapped()
    L0 = angular_momentum(st)
    Lscale = float(np.sum(st.mass * np.linalg.norm(np.cross(r, st.v), axis=1))
                   + np.sum(st.inertia * np.linalg.norm(st.omega, axis=1)))
    sim = Simulation(st, MAT)
    sim.run(NSTEPS)
    return dict(sim=sim, state=st, L0=L0, Lscale=Lscale)


# ====================================================================== conservation
def test_cluster_is_what_it_claims(periodic_run):
    """Every grain of the jittered lattice touches its 6 axial neighbours with
    0 < delta < 2 delta_equ (conftest construction)."""
    cc = periodic_run["cc0"]
    st = periodic_run["state"]
    assert st.n == 294
    # 6 contacts inside, 5 on the free faces z = min and z = max (z is open)
    zc = periodic_run["z0"]
    face = (zc < zc.min() + 0.5 * R0) | (zc > zc.max() - 0.5 * R0)
    assert face.sum() == 2 * 49
    assert np.all(cc[face] == 5) and np.all(cc[~face] == 6)


def test_state_arrays_are_views_of_the_rows():
    """The simulation keeps x, v, omega and the inertia shares in one row per
    body: the state's arrays are views of it, hold the input values (the
    first list build has put the bodies in cell order) and follow the run."""
    st = jittered_cubic_cluster(MAT, periodic=True, seed=3)
    x0, v0, w0 = (by_id(st, a).copy() for a in (st.x, st.v, st.omega))
    sim = Simulation(st, MAT, skin=0.15 * R0)
    for arr in (st.x, st.v, st.omega, sim.S):
        assert np.shares_memory(arr, sim.rows)
    assert np.array_equal(by_id(st, st.v), v0) and np.array_equal(by_id(st, st.omega), w0)
    assert np.array_equal(by_id(st, st.x), x0)            # a cluster inside the box: nothing wrapped
    assert np.array_equal(sim.S[:, 0], st.radius)
    sim.run(200)
    for arr in (st.x, st.v, st.omega, sim.S):
        assert np.shares_memory(arr, sim.rows)
    assert not np.array_equal(st.v, v0)
    assert np.array_equal(sim.rows[:, 3:6], st.v)
    assert np.array_equal(sim.rows[:, 0:3], st.x)         # the kick pass drifts columns 0..2
    st.v = np.zeros((st.n, 3))                            # an array assigned: the next run takes it
    sim.run(1)
    assert np.shares_memory(st.v, sim.rows)
    assert np.abs(st.v).max() < np.abs(v0).max() * 1e-2   # from rest, one step of the contact forces
    st.omega = np.zeros(3)
    with pytest.raises(ParameterError, match=r"state.omega must have shape"):
        sim.run(1)


def test_momentum_conserved_to_roundoff(periodic_run):
    """Pair forces are equal and opposite (docs/model.md §2.6): sum m v constant to 1e-12 of sum m|v|."""
    st = periodic_run["state"]
    p1 = (st.mass[:, None] * st.v).sum(axis=0)
    assert np.all(np.abs(p1 - periodic_run["p0"]) < 1e-12 * periodic_run["pscale"])


def test_every_channel_active(periodic_run):
    """The random initial velocities and spins make all four dissipation channels work."""
    e1 = periodic_run["e1"]
    for ch in ("w_normal", "w_slide", "w_roll", "w_twist"):
        assert e1[ch] > 0.0, ch
    # the grains moved by more than skin/2 = 0.075 R: the lists were rebuilt
    assert periodic_run["sim"].nlist.stats.builds >= 2
    assert periodic_run["state"].step == NSTEPS
    assert periodic_run["state"].time == approx(NSTEPS * DT0, rel=1e-12)


def test_ledger_kinetic_terms_are_the_state_kinetic_energy(periodic_run):
    st, e1 = periodic_run["state"], periodic_run["e1"]
    assert e1["ke_trans"] + e1["ke_rot"] == approx(kinetic_energy(st), rel=1e-12)
    assert e1["ke_rot"] == approx(0.5 * float(np.sum(st.inertia[:, None] * st.omega**2)), rel=1e-12)




def test_energy_ledger_closes_all_channels(periodic_run):
    """docs/model.md §5.7 'the balance must close': |E_total(end) - E_total(0)| < 1e-3 E_kin(0)."""
    res = abs(periodic_run["e1"]["total"] - periodic_run["e0"]["total"]) / periodic_run["ke0"]
    assert res < 1e-3


def test_energy_ledger_bulk_all_channels():
    """The booking rule away from the start: after 100 warm-up steps (the initial sliding has
    decayed), 1000 more steps with all channels working change the ledger's total by less than
    1e-3 E_kin(0) and by less than 2 % of the work dissipated meanwhile.  (A rule booking
    P(v_{n+1/2}) dt would miss ~ eta dt/(2 m_eff) = 11 % of the viscous sliding work.)"""
    st = jittered_cubic_cluster(MAT, periodic=True)
    ke0 = kinetic_energy(st)
    sim = Simulation(st, MAT)
    sim.run(100)
    e0 = sim.energies()
    sim.run(NSTEPS)
    e1 = sim.energies()
    dw = {c: e1[c] - e0[c] for c in ("w_normal", "w_slide", "w_roll", "w_twist")}
    assert min(dw.values()) > 0
    res = abs(e1["total"] - e0["total"])
    assert res < 1e-3 * ke0
    assert res < 2e-2 * sum(dw.values())


def test_energy_ledger_conservative_part():
    """Without dissipation (A = 0, eta = 0) the ledger is kinetic + Hertz + DMT energy and is
    conserved by velocity Verlet: < 1e-3 E_kin(0) at the default dt, smaller at dt/4."""
    mat = MAT.replace(A=0.0, eta_slide=0.0, eta_roll=0.0, eta_twist=0.0)
    res = []
    for dt in (DT0, DT0 / 4):
        st = jittered_cubic_cluster(mat, periodic=True)
        ke0 = kinetic_energy(st)
        sim = Simulation(st, mat, dt=dt)
        e0 = sim.energies()["total"]
        sim.run(int(round(NSTEPS * DT0 / dt)))
        e = sim.energies()
        assert e["w_normal"] == e["w_slide"] == e["w_roll"] == e["w_twist"] == 0.0
        res.append(abs(e["total"] - e0) / ke0)
    assert res[0] < 1e-3
    assert res[1] < 0.5 * res[0]


def test_sliding_ledger_two_grains():
    """Two grains at delta_equ sliding past each other (only sliding friction on, A = 0): the
    kinetic energy lost must equal the booked sliding work (the potential does not change:
    the normal motion is not excited beyond round-off)."""
    mat = MAT.replace(A=0.0, eta_roll=0.0, eta_twist=0.0)
    de = delta_equ(reduced_radius(R0, R0))
    x = np.array([[20 * R0, 20 * R0, 20 * R0], [20 * R0, 20 * R0, 22 * R0 - de]])
    st = State.from_positions(x, Box(40 * R0, 40 * R0, 0, 40 * R0), mat)
    st.v[:, 0] = [0.05, -0.05]
    ke0 = kinetic_energy(st)
    sim = Simulation(st, mat)
    sim.run(400)
    e = sim.energies()
    lost = ke0 - kinetic_energy(st)
    assert lost > 0.2 * ke0   # the friction did work
    assert e["w_slide"] == approx(lost, rel=1e-3)


def test_angular_momentum_conserved_free_cluster(free_run):
    """L = sum m r x v + I w about the origin (unwrapped r), all channels active, no wrapping:
    conserved to round-off (the sliding force acts at the common contact point, docs/model.md §2.2)."""
    st, sim = free_run["state"], free_run["sim"]
    assert np.all(st.image == 0)
    e = sim.energies()
    assert min(e["w_normal"], e["w_slide"], e["w_roll"], e["w_twist"]) > 0
    L1 = angular_momentum(st)
    assert np.all(np.abs(L1 - free_run["L0"]) < 1e-10 * free_run["Lscale"])
    assert np.all(np.abs(L1 - free_run["L0"]) < 1e-10 * np.linalg.norm(free_run["L0"]))


def test_bit_identical_with_1_and_2_threads(restore_threads):
    """The result must not depend on the number of threads (fixed chunking, docs/model.md §2.6 'by construction')."""
    out = []
    for nthreads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
        numba.set_num_threads(nthreads)
        st = jittered_cubic_cluster(MAT, periodic=True, seed=3)
        sim = Simulation(st, MAT, skin=0.15 * R0)     # a small skin: rebuilds in the run
        sim.run(700)
        assert sim.nlist.stats.builds >= 2
        out.append((by_id(st, st.x), by_id(st, st.v), by_id(st, st.omega), by_id(st, st.image),
                    sim.work.copy(), by_id(st, sim.F), by_id(st, sim.T), sim.energies()["total"]))
    for a, b in zip(*out):
        assert np.array_equal(a, b)
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("only one numba thread available: identity checked trivially")



def test_quiet_skins_change_no_force(monkeypatch):
    """With the bodies kept in one order (no reordering after the first build),
    the run with per-body skins is the one-skin run to round-off, although its
    lists are rebuilt at other steps.  Not bit for bit: lists built at other
    steps (from other cells, other lead positions) may hold a body's touching
    pairs in another order, and the force sums then round differently (here the
    first difference, 4e-22 m, appears after ~1000 steps)."""
    import granmech.engine.simulation as simulation
    monkeypatch.setattr(simulation, "SORT_EVERY", 10**9)
    build_steps = []
    rebuild = Simulation.rebuild

    def recording(self, uniform=False):
        build_steps.append(self.state.step)
        rebuild(self, uniform)

    monkeypatch.setattr(Simulation, "rebuild", recording)
    runs = []
    for quiet in (None, SKIN_R * R0):
        st = _impact_on_fcc_block()
        build_steps.clear()
        sim = Simulation(st, MAT, quiet_skin=quiet)
        sim.run(3000)
        runs.append((st.x.copy(), st.v.copy(), st.omega.copy(), sim.work.copy(), list(build_steps)))
    (xa, va, wa, ea, ba), (xb, vb, wb, eb, bb) = runs
    assert ba != bb                       # the lists were rebuilt at other steps
    assert np.abs(xa - xb).max() < 1e-9 * R0
    assert np.abs(va - vb).max() < 1e-9 * np.abs(va).max()
    assert np.abs(wa - wb).max() < 1e-9 * np.abs(wa).max()
    assert ea.sum() > 0
    np.testing.assert_allclose(ea, eb, rtol=1e-9, atol=0.0)


def test_a_quiet_grain_crossing_its_skin_in_one_step(monkeypatch):
    """A grain given the quiet skin that crosses it in the very step after the
    build (here: a grain moving 0.05 R per step, forced quiet at every adaptive
    build) makes the run build again with the full skin for all, and go on
    with every contact listed; crossing even skin/2 in one step stops the run
    with a message naming dt."""
    import granmech.engine.neighbors as neighbors
    real = neighbors._adaptive_half_skins
    for per_step, fails in ((0.05 * R0, False), (0.5 * R0, True)):
        st = fcc_cluster(MAT, cells=(4, 4, 3))
        k = int(np.argmax(st.x[:, 2]))               # a grain of the top layer ...
        st.v[k] = [0.0, 0.0, per_step / DT0]         # ... flying off upwards
        gid = st.ids[k]

        def misclassify(*args):
            real(*args)
            args[-1][np.flatnonzero(st.ids == gid)[0]] = args[-3]     # hs[k] = hs_quiet
        monkeypatch.setattr(neighbors, "_adaptive_half_skins", misclassify)
        sim = Simulation(st, MAT, check=False)
        if fails:
            with pytest.raises(SimulationError, match="moved more than skin/2.*Reduce dt"):
                sim.run(20)
            continue
        calls = []
        rebuild = sim.rebuild
        sim.rebuild = lambda uniform=False: (calls.append(uniform), rebuild(uniform=uniform))
        for _ in range(6):
            sim.run(7)
            touching = {tuple(p) for p in brute_force_pairs(st.x, st.radius, st.box, 0.0).tolist()}
            assert touching <= {tuple(p) for p in sim.nlist.pairs().tolist()}
        assert calls.count(True) >= 4 and calls.count(False) >= 4
        assert st.step == 42


def test_restore_replays_per_body_skins():
    """A checkpoint taken while quiet and full skins are both in use resumes bit
    for bit with its half skins."""
    st = _impact_on_fcc_block()
    sim = Simulation(st, MAT)
    sim.run(150)
    nl = sim.nlist
    assert np.unique(nl.half_skin[nl.small]).size == 2
    ck = (sim.dt, nl.x_ref.copy(), nl.x_large_build.copy(), sim.F.copy(), sim.T.copy(),
          sim.D.copy(), sim.work.copy(), nl.stats.builds, nl.stats.large_builds,
          sim.d_small_at_large_build)
    st2 = st.copy()
    sim2 = Simulation.restore(st2, MAT, *ck, half_skin=nl.half_skin.copy())
    assert np.array_equal(sim2.nlist.pairs(), nl.pairs())
    for s in (sim, sim2):
        s.run(300)
    assert np.array_equal(st.x, st2.x) and np.array_equal(st.v, st2.v)
    assert np.array_equal(sim.work, sim2.work)


def test_list_rebuilt_when_a_grain_moves_half_the_skin():
    """One grain flies at v = 1 m/s past a resting one.  Each build lists it
    LIST_LEAD skin/2 ahead on its path (it is the fastest body), so the list is
    rebuilt each time it has moved (1 + LIST_LEAD) skin/2 since the build, i.e.
    every k = floor((1 + LIST_LEAD) skin/(2 v dt)) + 1 steps."""
    v = 1.0
    box = Box(40 * R0, 40 * R0, 0, 40 * R0)
    x = np.array([[10 * R0, 10 * R0, 5 * R0], [30 * R0, 30 * R0, 5 * R0]])
    st = State.from_positions(x, box, MAT)
    st.v[0] = [0, 0, v]
    sim = Simulation(st, MAT)
    skin = sim.skin
    assert skin == approx(SKIN_R * R0)
    assert 0 < LIST_LEAD < 1
    k0 = int(np.flatnonzero(st.ids == 1)[0])       # the moving grain (bodies may be reordered)
    np.testing.assert_allclose(sim.nlist.x_ref[k0] - x[0], [0, 0, LIST_LEAD * skin / 2], rtol=1e-12)
    k = math.floor((1 + LIST_LEAD) * skin / 2 / (v * DT0)) + 1
    assert sim.nlist.stats.builds == 1
    sim.run(k - 1)
    assert sim.nlist.stats.builds == 1
    sim.run(1)
    assert sim.nlist.stats.builds == 2
    sim.run(2 * k + k // 2)
    assert sim.nlist.stats.builds == 4
    # a system at rest never rebuilds
    st2 = State.from_positions(x, box, MAT)
    sim2 = Simulation(st2, MAT)
    sim2.run(3 * k)
    assert sim2.nlist.stats.builds == 1


def _impact_on_fcc_block():
    """A resting FCC block (every bond at delta_equ) hit by a grain at 20 m/s and
    by a 2R body at 10 m/s from above."""
    st = fcc_cluster(MAT, cells=(5, 5, 3))
    top = st.x[:, 2].max()
    x = np.vstack([st.x, [[0.3 * st.box.lx, 0.4 * st.box.ly, top + 2.05 * R0],
                          [0.7 * st.box.lx, 0.6 * st.box.ly, top + 3.1 * R0]]])
    radius = np.concatenate([st.radius, [R0, 2 * R0]])
    box = Box(st.box.lx, st.box.ly, 0.0, top + 6 * R0)
    st2 = State.from_positions(x, box, MAT, radius=radius)
    st2.v[-2] = [0.0, 0.0, -20.0]
    st2.v[-1] = [0.0, 0.0, -10.0]
    return st2


def test_quiet_skins_never_miss_a_contact():
    """With per-body skins (the default quiet_skin), at every step of an impact
    on a resting block every touching pair is in the lists (brute force over
    all pairs).  The first build already gives the resting grains away from
    the two impactors the quiet skin; the moving grains are listed ahead on
    their paths.  (A skin of 0.15 R, for several rebuilds in 500 steps.)"""
    st = _impact_on_fcc_block()
    sim = Simulation(st, MAT, skin=0.15 * R0)
    nl = sim.nlist
    assert sim.quiet_skin < sim.skin
    h = nl.half_skin[nl.small]
    assert nl.stats.builds == 1 and np.any(h == 0.5 * sim.quiet_skin) and np.any(h == 0.5 * sim.skin)
    mixed = False
    for step in range(500):
        sim.run(1)
        touching = brute_force_pairs(st.x, st.radius, st.box, 0.0)
        listed = {tuple(p) for p in nl.pairs().tolist()}
        missing = [tuple(p) for p in touching.tolist() if tuple(p) not in listed]
        assert not missing, f"step {step}: touching pairs not listed: {missing[:5]}"
        h = nl.half_skin[nl.small]
        mixed |= bool(np.any(h == 0.5 * sim.quiet_skin) and np.any(h == 0.5 * sim.skin))
    assert mixed                                   # both kinds of skin were in use
    assert nl.stats.builds > 3


def test_quiet_skins_give_the_same_trajectory():
    """quiet_skin only changes which non-touching pairs are listed: the run
    agrees with the one-skin run (to round-off of a different body order)."""
    runs = []
    for quiet in (None, SKIN_R * R0):
        st = _impact_on_fcc_block()
        sim = Simulation(st, MAT, quiet_skin=quiet)
        sim.run(600)
        runs.append((by_id(st, st.x), by_id(st, st.v), sim.work.copy(), sim.nlist.stats.builds))
    (xa, va, wa, ba), (xb, vb, wb, bb) = runs
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-9 * R0)
    np.testing.assert_allclose(va, vb, rtol=0, atol=1e-9 * 20.0)
    np.testing.assert_allclose(wa, wb, rtol=1e-9, atol=1e-12 * abs(wb).max())
    assert wa.sum() > 0


def test_large_body_list_rebuilt_when_it_moves_its_skin():
    """The projectile (3R) moves at 10 m/s among resting grains: only its own candidate list is
    rebuilt, each time it has moved more than skin_large (default 1 R)."""
    v = 10.0
    box = Box(40 * R0, 40 * R0, 0, 40 * R0)
    x = np.array([[10 * R0, 10 * R0, 5 * R0], [30 * R0, 30 * R0, 5 * R0], [20 * R0, 10 * R0, 5 * R0]])
    st = State.from_positions(x, box, MAT, radius=np.array([R0, R0, 3 * R0]))
    st.v[2] = [0, 0, v]
    sim = Simulation(st, MAT)
    assert sim.skin_large == approx(R0)
    k = math.floor(sim.skin_large / (v * DT0)) + 1
    sim.run(3 * k + k // 2)
    assert sim.nlist.stats.builds == 1
    assert sim.nlist.stats.large_builds == 1 + 3


# ====================================================================== the scheme itself
def two_body_reference(mat, v, nsteps, dt, gamma_on=True):
    """Independent velocity Verlet (docs/model.md §2.6) of a head-on pair along z with the docs/model.md §2.1 force,
    the velocity-dependent damping evaluated at the half-step velocities (granmech.engine.kick docs)."""
    R = mat.radius
    m = sphere_mass(R, mat.density)
    M = mat.youngs_modulus / (2 * (1 - mat.poisson_ratio**2))
    rr = R / 2
    fad = 4 * math.pi * rr * mat.gamma

    def force(z1, z2, v1, v2):        # on body 2 (above), along +z
        delta = 2 * R - (z2 - z1)
        if delta <= 0:
            return 0.0
        ddot = -(v2 - v1)
        rep = max(0.0, 4 / 3 * M * math.sqrt(rr * delta) * (delta + mat.A * ddot))
        return rep - fad

    z1, z2 = 10 * R, 12 * R - 0.2 * mat.delta_equ()
    v1, v2 = 0.5 * v, -0.5 * v
    f = force(z1, z2, v1, v2)
    h = 0.5 * dt
    for _ in range(nsteps):
        v1 -= h * f / m
        v2 += h * f / m
        z1 += dt * v1
        z2 += dt * v2
        f = force(z1, z2, v1, v2)
        v1 -= h * f / m
        v2 += h * f / m
    return np.array([z1, z2]), np.array([v1, v2])


@pytest.mark.parametrize("kw", [dict(gamma=0.0, A=0.0), dict(A=0.0), dict()])
def test_two_body_matches_independent_verlet(kw):
    """A head-on collision followed step by step: the engine equals an independent numpy
    velocity Verlet of the docs/model.md §2.1 force to round-off (Hertz, + DMT, + viscoelastic damping)."""
    mat = MAT.replace(**kw)
    v = 0.5
    R = mat.radius
    x = np.array([[20 * R, 20 * R, 10 * R], [20 * R, 20 * R, 12 * R - 0.2 * mat.delta_equ()]])
    st = State.from_positions(x, Box(40 * R, 40 * R, 0, 40 * R), mat)
    st.v[:, 2] = [0.5 * v, -0.5 * v]
    sim = Simulation(st, mat)
    nsteps = 150
    sim.run(nsteps)
    zr, vr = two_body_reference(mat, v, nsteps, sim.dt)
    order = np.argsort(st.ids)
    np.testing.assert_allclose(st.x[order, 2], zr, rtol=1e-13)
    np.testing.assert_allclose(st.v[order, 2], vr, rtol=0, atol=1e-9 * v)
    assert np.all(st.v[:, :2] == 0) and np.all(st.omega == 0)


def test_gravity_free_fall_and_ledger():
    """Constant force: Verlet is exact, z = z0 + v0 t + g t^2/2, v = v0 + g t; the ledger keeps
    -g sum m z (docs/model.md §2.6, optional gravity)."""
    g = -9.81
    x = np.array([[10 * R0, 10 * R0, 5 * R0]])
    st = State.from_positions(x, Box(20 * R0, 20 * R0, 0, 20 * R0), MAT)
    st.v[0] = [0.0, 0.0, 0.3]
    sim = Simulation(st, MAT, gravity=g)
    e0 = sim.energies()["total"]
    n = 500
    sim.run(n)
    t = n * sim.dt
    assert st.x[0, 2] == approx(5 * R0 + 0.3 * t + 0.5 * g * t * t, rel=1e-12)
    assert st.v[0, 2] == approx(0.3 + g * t, rel=1e-12)
    assert sim.energies()["total"] == approx(e0, rel=1e-12)


def test_periodic_wrap_and_unwrapped_positions():
    """A grain crossing the periodic faces is wrapped into [0, L) and counted in image;
    state.unwrapped() is then x0 + v t."""
    box = Box(10 * R0, 10 * R0, 0, 10 * R0)
    x = np.array([[9.9 * R0, 0.05 * R0, 5 * R0]])
    st = State.from_positions(x, box, MAT)
    v = np.array([25.0, -20.0, 0.0])
    st.v[0] = v
    sim = Simulation(st, MAT)
    n = 1200
    sim.run(n)
    assert 0 <= st.x[0, 0] < box.lx and 0 <= st.x[0, 1] < box.ly
    assert st.image[0, 0] >= 1 and st.image[0, 1] <= -1
    np.testing.assert_allclose(st.unwrapped()[0], x[0] + v * n * sim.dt, rtol=1e-12)


def test_unwrapped_initial_positions_are_wrapped():
    """Bodies given outside [0, L) (x < 0, y >= L) are wrapped at start-up, with their images
    counted, and their contacts across the periodic face are found (NeighborList.build itself
    expects wrapped positions: at x < 0 it bins into the wrong cell)."""
    de = delta_equ(reduced_radius(R0, R0))
    box = Box(12 * R0, 12 * R0, 0, 12 * R0)
    d = 2 * R0 - 0.5 * de
    x = np.array([[-0.3 * R0, 12.2 * R0, 5 * R0], [-0.3 * R0 + d, 12.2 * R0, 5 * R0],
                  [-0.3 * R0 - d, 12.2 * R0, 5 * R0]])
    st = State.from_positions(x, box, MAT)
    sim = Simulation(st, MAT)
    assert np.all((st.x[:, 0] >= 0) & (st.x[:, 0] < box.lx) & (st.x[:, 1] >= 0) & (st.x[:, 1] < box.ly))
    np.testing.assert_allclose(by_id(st, st.unwrapped()), x, rtol=0, atol=1e-12 * box.lx)
    cc = by_id(st, sim.contact_counts())
    assert list(cc) == [2, 1, 1]
    # overlap 0.5 delta_equ < delta_equ: the outer grains are pulled towards the middle one
    F = by_id(st, sim.F)
    assert F[1, 0] < 0 < F[2, 0]


# ====================================================================== friction stability (docs/model.md §2.5)
#: "at rest" thresholds: 1e-6 m/s for the half-step speed; the same surface speed for the spin,
#: |w| R < 1e-6 m/s, i.e. |w| < 1e-6 m/s / 0.76 um = 1.3 rad/s
V_REST = 1e-6
W_REST = V_REST / R0


def half_step(sim):
    """Half-step velocities v - dt/2 F/m and w - dt/2 T/I (the state holds full-step values)."""
    st = sim.state
    vh = st.v - 0.5 * sim.dt * sim.F / st.mass[:, None]
    wh = st.omega - 0.5 * sim.dt * sim.T / st.inertia[:, None]
    return vh, wh


def rest_run(mat, nsteps=2000, tail=40, w_seed=0.0, check=True):
    """Run the compacted FCC cluster; sample max |v|, |w| (full and half steps) in blocks, then
    step one at a time for the last ``tail`` steps, recording every grain's half-step spin."""
    st = fcc_cluster(mat)
    if w_seed:
        st.omega[:] = np.random.default_rng(0).normal(0, w_seed, (st.n, 3))
    sim = Simulation(st, mat, check=check)
    cc = sim.contact_counts()
    blocks = []
    for _ in range((nsteps - tail) // 100):
        sim.run(100)
        vh, wh = half_step(sim)
        blocks.append((np.abs(st.v).max(), np.abs(vh).max(), np.abs(st.omega).max(), np.abs(wh).max()))
    trace = []
    for _ in range(tail):
        sim.run(1)
        vh, wh = half_step(sim)
        blocks.append((np.abs(st.v).max(), np.abs(vh).max(), np.abs(st.omega).max(), np.abs(wh).max()))
        trace.append(by_id(st, wh))
    return sim, cc, np.array(blocks), np.array(trace)


def chattering(trace, floor=1e-9):
    """Components whose half-step spin flips sign at every step of the trace without decaying."""
    s = np.sign(trace)
    flips = np.all(s[1:] * s[:-1] < 0, axis=0)
    amp0, amp1 = np.abs(trace[:4]).max(axis=0), np.abs(trace[-4:]).max(axis=0)
    return flips & (amp1 >= 0.9 * amp0) & (amp1 > floor)


def test_fcc_cluster_has_twelve_contacts():
    st = fcc_cluster(MAT)
    sim = Simulation(st, MAT)
    cc = sim.contact_counts()
    assert st.n == 400
    assert np.bincount(cc).argmax() == 12 and cc.max() == 12 and (cc == 12).sum() == 300
    # at delta_equ every contact is at rest: forces vanish to round-off of f_adh
    assert np.abs(sim.F).max() < 1e-9 * MAT.f_adh()


def test_compacted_cluster_at_rest_stays_at_rest_default_eta():
    """docs/model.md §2.5: a grain with ~12 contacts must be stable at the default dt and eta.
    (With the former defaults, eta dt/m_eff = 0.225/0.223/0.223, this failed: the half-step
    spin of an inner grain flipped sign every step growing x1.4 per step from round-off and
    saturated at ~350 rad/s while the full-step spins stayed ~1e-5 rad/s.)"""
    sim, cc, blocks, trace = rest_run(MAT)
    assert cc.max() == 12
    assert blocks[:, 1].max() < V_REST and blocks[:, 3].max() < W_REST
    assert not chattering(trace).any()


def test_compacted_cluster_stable_at_reduced_eta():
    """The same check at half the default viscosities (eta dt/m_eff = 0.11): half-step and
    full-step velocities stay at round-off level and do not grow, no sign-flip chatter."""
    mat = MAT.replace(eta_slide=0.5 * MAT.eta_slide, eta_roll=0.5 * MAT.eta_roll,
                      eta_twist=0.5 * MAT.eta_twist)
    sim, cc, blocks, trace = rest_run(mat)
    assert blocks[:, 0].max() < V_REST and blocks[:, 1].max() < V_REST
    assert blocks[:, 2].max() < W_REST and blocks[:, 3].max() < W_REST
    # no growth: the last samples are not above the early ones (beyond round-off noise)
    assert blocks[-10:, 3].max() <= max(10 * blocks[:5, 3].max(), 1e-9)
    assert not chattering(trace).any()
    # and the half-step velocities after single steps (sim.run(1))
    sim.run(1)
    vh, wh = half_step(sim)
    assert np.abs(vh).max() < V_REST and np.abs(wh).max() < W_REST


def test_compacted_cluster_spin_perturbation_decays_at_reduced_eta():
    """Random spins of 10 rad/s on every grain of the compacted cluster decay (eta x 0.5)."""
    mat = MAT.replace(eta_slide=0.5 * MAT.eta_slide, eta_roll=0.5 * MAT.eta_roll,
                      eta_twist=0.5 * MAT.eta_twist)
    sim, cc, blocks, trace = rest_run(mat, w_seed=10.0)
    assert blocks[-1, 3] < 1e-2 * 10.0
    assert blocks[-1, 1] < V_REST
    assert not chattering(trace).any()


@pytest.mark.parametrize("factor", [0.25, 100.0, 1e4])
def test_compacted_cluster_stable_at_any_viscosity(factor):
    """The friction update is stable at any eta: with the three viscosities at
    `factor` x the defaults (eta dt/m_eff up to 2250 for sliding), the 12-contact cluster at
    rest stays at rest (half-step velocities included), and a random 10 rad/s spin
    perturbation decays without sign-flip chatter."""
    mat = MAT.replace(eta_slide=factor * MAT.eta_slide, eta_roll=factor * MAT.eta_roll,
                      eta_twist=factor * MAT.eta_twist)
    sim, cc, blocks, trace = rest_run(mat)
    assert cc.max() == 12
    assert blocks[:, 1].max() < V_REST and blocks[:, 3].max() < W_REST
    assert not chattering(trace).any()
    sim, cc, blocks, trace = rest_run(mat, w_seed=10.0)
    assert blocks[-1, 3] < 1e-2 * 10.0 and blocks[-1, 1] < V_REST
    assert not chattering(trace).any()


def test_chatter_detector_sees_the_explicit_update_fail():
    """Control: with the time step taken out of the friction laws (p[dt] = 0: eta itself,
    not limited) twice the default viscosities (eta dt/m_eff = 0.45 > 2/12) make the
    cluster chatter, and the detector sees it; the engine's limited update at the same eta
    does not (test above)."""
    mat = MAT.replace(eta_slide=2 * MAT.eta_slide, eta_roll=2 * MAT.eta_roll, eta_twist=2 * MAT.eta_twist)
    st = fcc_cluster(mat)
    sim = Simulation(st, mat)
    sim.params[-1] = 0.0
    trace, peak = [], 0.0
    for _ in range(600):
        sim.run(1)
        vh, wh = half_step(sim)
        peak = max(peak, np.abs(wh).max())
        trace.append(by_id(st, wh))
    assert peak > W_REST
    assert chattering(np.array(trace[-40:])).any()
    # the chatter hides at integer times: full-step spins are far smaller
    assert np.abs(st.omega).max() < 0.5 * np.abs(trace[-1]).max()


@pytest.mark.parametrize("factor", [100.0, 1e4])
def test_ledger_and_momenta_at_large_viscosity(factor):
    """At factor x the default viscosities (the branch 100 / 1e4 times narrower), in the
    loose cluster with every channel working: the ledger closes to 1e-3 E_kin(0) after 1000
    steps, every channel dissipates, and momentum (periodic run) is conserved to round-off."""
    mat = MAT.replace(eta_slide=factor * MAT.eta_slide, eta_roll=factor * MAT.eta_roll,
                      eta_twist=factor * MAT.eta_twist)
    st = jittered_cubic_cluster(mat, periodic=True)
    ke0 = kinetic_energy(st)
    p0 = (st.mass[:, None] * st.v).sum(axis=0)
    pscale = float(np.sum(st.mass * np.linalg.norm(st.v, axis=1)))
    sim = Simulation(st, mat)
    e0 = sim.energies()
    sim.run(NSTEPS)
    e1 = sim.energies()
    assert min(e1[c] for c in ("w_normal", "w_slide", "w_roll", "w_twist")) > 0
    assert abs(e1["total"] - e0["total"]) < 1e-3 * ke0
    p1 = (st.mass[:, None] * st.v).sum(axis=0)
    assert np.abs(p1 - p0).max() < 1e-12 * pscale


def test_limit_leaves_an_unstiff_run_unchanged():
    """Where no contact's eta dt k exceeds 1 the limited update is the explicit law itself:
    the loose cluster at dt/2 (every channel working) runs bit for bit as with the time step
    taken out of the law (p[dt] = 0, never limited)."""
    runs = []
    for unlimited in (False, True):
        st = jittered_cubic_cluster(MAT, periodic=True, seed=3)
        sim = Simulation(st, MAT, dt=0.5 * DT0)
        if unlimited:
            sim.params[-1] = 0.0
        sim.run(400)
        runs.append((st.x.copy(), st.v.copy(), sim.work.copy()))
    (xa, va, wa), (xb, vb, wb) = runs
    assert np.array_equal(xa, xb) and np.array_equal(va, vb) and np.array_equal(wa, wb)
    assert wa.min() > 0


def test_large_viscosities_accepted():
    """No eta is refused any more: 1e4 x the default viscosities start without error."""
    mat = MAT.replace(eta_slide=1e4 * MAT.eta_slide, eta_roll=1e4 * MAT.eta_roll,
                      eta_twist=1e4 * MAT.eta_twist)
    Simulation(fcc_cluster(mat, cells=(3, 3, 2)), mat)


def _spinning_on_a_held_grain(mat, w0):
    """Grain 0 on top of a held grain 1 at delta_equ (normal force zero), spinning at w0
    [rad/s] about y: its surface slides over the held grain at a_0 w0 along -x."""
    R = mat.radius
    de = delta_equ(reduced_radius(R, R))
    box = Box(20 * R, 20 * R, 0, 20 * R)
    x = np.array([[10 * R, 10 * R, 10 * R + 2 * R - de], [10 * R, 10 * R, 10 * R]])
    st = State.from_positions(x, box, mat)
    st.omega[0] = [0.0, w0, 0.0]
    return st


def _sliding_velocity(sim):
    """Half-step sliding velocity at the contact point of the pair (grain on the held one) and
    the overlap [m/s, m], from the state (v_c = (v_i - v_j) - (a_i w_i + a_j w_j) x n)."""
    st = sim.state
    vh, wh = half_step(sim)
    vh[sim.held()] = 0.0        # a held body does not move, whatever its force
    wh[sim.held()] = 0.0
    i, j = np.argsort(st.ids)
    d = st.x[i] - st.x[j]
    dist = np.linalg.norm(d)
    n = d / dist
    ai = 0.5 * dist            # equal radii: the contact point is midway
    vc = (vh[i] - vh[j]) - np.cross(ai * wh[i], n)
    vt = vc - np.dot(vc, n) * n
    return np.linalg.norm(vt), 2 * R0 - dist, ai


@pytest.mark.parametrize("c", [0.2, 0.6, 10.0, 100.0])
def test_sliding_grain_threshold_then_exponential_decay(c):
    """A grain sliding on a held grain (constant normal load: the contact at delta_equ) with
    eta dt/m_eff = c.  Above the crossover its sliding speed u falls by the threshold's
    f_slide dt/m_eff per step (f_slide = G pi a^2/2, m_eff = 1/(1/m + a^2/I) for a grain on a
    fixed one); below it u decays by the factor 1 - c per step (the explicit step of
    du/dt = -eta u/m_eff: exponential), and for c >= 1 the limited viscosity m_eff/dt stops
    it in one step, never reversing it; the ledger closes.  Rolling is switched off (xi = 0)
    so that sliding acts alone."""
    base = MAT.replace(xi=0.0)
    m = sphere_mass(R0)
    de = delta_equ(reduced_radius(R0, R0))
    a_i = R0 - de / 2
    meff = 1.0 / (1.0 / m + a_i**2 / (0.4 * m * R0**2))
    fslide = shear_modulus() * math.pi * (R0 / 2 * de) / 2
    mat = base.replace(eta_slide=c * meff / DT0)
    du = fslide * DT0 / meff                       # speed lost per step at the threshold
    vstar = fslide / mat.eta_slide
    u0 = max(12 * du, 3 * vstar * (1 + c))
    st = _spinning_on_a_held_grain(mat, -u0 / a_i)
    held = np.array([False, True])
    sim = Simulation(st, mat, held=held, v_max=30.0)
    e0 = sim.energies()["total"]
    ke0 = kinetic_energy(st)
    us, threshold_steps, viscous = [], 0, []
    for _ in range(60):
        u_prev, delta, ai = _sliding_velocity(sim)     # the inputs of the force of this step
        sim.run(1)
        u = _sliding_velocity(sim)[0]
        us.append(u)
        a2 = R0 / 2 * delta
        t_now = shear_modulus() * math.pi * a2 / 2
        k = 1.0 / m + ai**2 / (0.4 * m * R0**2)
        eta_eff = min(mat.eta_slide, 1.0 / (DT0 * k))
        if eta_eff * u_prev > t_now:                # threshold branch
            threshold_steps += 1
            assert u_prev - u == approx(t_now * DT0 * k, rel=0.03)
        elif u_prev > 1e-4 * u0:                    # viscous branch, above the geometry noise
            viscous.append(u / u_prev)
    assert threshold_steps >= 3
    assert len(viscous) >= 1
    if c < 1:
        np.testing.assert_allclose(viscous[:2], 1 - c * meff * k, rtol=0.03)
    else:
        assert viscous[0] < 1e-3                  # stopped in one step, not reversed
    assert us[-1] < 1e-3 * u0
    assert abs(sim.energies()["total"] - e0) < 1e-3 * ke0


def test_crossover_speed_sets_the_sliding_law():
    """Material.replace(v_slide_star=...) and the engine agree: a grain sliding on a held
    grain at speed u < v* with the continuous law (dt -> 0 limit, checked through the force of
    the first evaluation: F_t = eta u with eta = f_slide/v*)."""
    vstar = 0.6
    mat = MAT.replace(xi=0.0, v_slide_star=vstar)
    de = delta_equ(reduced_radius(R0, R0))
    fslide = shear_modulus() * math.pi * (R0 / 2 * de) / 2
    assert mat.eta_slide == approx(fslide / vstar, rel=1e-12)
    u = 0.1 * vstar
    st = _spinning_on_a_held_grain(mat, -u / (R0 - de / 2))
    sim = Simulation(st, mat, held=np.array([False, True]))
    sim.params[-1] = 0.0                        # the continuous law, no limit
    sim.compute_forces()
    i = int(np.argsort(st.ids)[0])
    ft = np.hypot(sim.F[i, 0], sim.F[i, 1])
    assert ft == approx(mat.eta_slide * u, rel=1e-9)


# ====================================================================== time step (docs/model.md §2.5)
def test_unstable_dt_refused():
    st = fcc_cluster(MAT, cells=(3, 3, 2))
    with pytest.raises(ParameterError) as ei:
        Simulation(st, MAT, dt=1e-9)
    msg = str(ei.value)
    assert "dt" in msg and " s" in msg


@pytest.mark.parametrize("bad", [0.0, -1e-10, float("nan"), float("inf")])
def test_nonsense_dt_refused(bad):
    with pytest.raises(ParameterError) as ei:
        check_timestep(MAT, bad)
    assert "dt" in str(ei.value) and " s" in str(ei.value)


def test_check_timestep_report_values():
    """The report against the closed forms: t_c(v_max) = 2.868 (mu^2/(R_red M^2 v))^(1/5),
    T_equ = 2 pi sqrt(mu / (2 M sqrt(R_red delta_equ))), eta dt/m_eff per law."""
    mu, rr, M = sphere_mass(R0) / 2, R0 / 2, reduced_modulus()
    dt = 1e-10
    rep = check_timestep(MAT, dt, v_max=30.0)
    tc = hertz_time(30.0, mu, rr)
    teq = 2 * math.pi * math.sqrt(mu / (2 * M * math.sqrt(rr * delta_equ(rr))))
    assert rep["dt"] == dt and rep["v_max"] == 30.0
    assert rep["hertz_time_vmax"] == approx(tc, rel=1e-12)
    assert rep["hertz_time_1mps"] == approx(hertz_time(1.0, mu, rr), rel=1e-12)
    assert rep["contact_period_equ"] == approx(teq, rel=1e-12)
    assert rep["steps_per_collision"] == approx(tc / dt, rel=1e-12)
    assert rep["steps_per_period_equ"] == approx(teq / dt, rel=1e-12)
    m, I = sphere_mass(R0), 0.4 * sphere_mass(R0) * R0**2
    assert rep["eta_dt_over_meff_sliding"] == approx(MAT.eta_slide * dt / (m / 7), rel=1e-12)
    assert rep["eta_dt_over_meff_rolling"] == approx(MAT.eta_roll * dt / (I / 2), rel=1e-12)
    assert rep["eta_dt_over_meff_twisting"] == approx(MAT.eta_twist * dt / (I / 2), rel=1e-12)
    # the default step: min(t_c(30 m/s)/20, T_equ/50), about 0.1 ns (docs/model.md §2.6)
    assert DT0 == approx(min(tc / 20, teq / 50), rel=1e-12)
    assert 0.05e-9 <= DT0 <= 0.15e-9


def test_timestep_limits():
    """Refused above t_c/5 and above T_equ/10; warned above t_c/15."""
    mu, rr = sphere_mass(R0) / 2, R0 / 2
    tc = hertz_time(30.0, mu, rr)
    mat = MAT.replace(eta_slide=0.0, eta_roll=0.0, eta_twist=0.0)   # leave the eta check out
    with pytest.raises(ParameterError):
        check_timestep(mat, 1.01 * tc / 5)
    with pytest.warns(UserWarning):
        check_timestep(mat, 1.01 * tc / 15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_timestep(mat, 0.99 * tc / 15)
    # at a low v_max the contact period at delta_equ binds: T_equ/10 = 0.98 ns
    M = reduced_modulus()
    teq = 2 * math.pi * math.sqrt(mu / (2 * M * math.sqrt(rr * delta_equ(rr))))
    with pytest.raises(ParameterError) as ei:
        check_timestep(mat, 1.5 * teq / 10, v_max=0.01)
    assert "delta_equ" in str(ei.value)


@pytest.mark.parametrize("field, comp", [("x", 0), ("x", 1), ("x", 2), ("v", 1), ("omega", 2)])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_nonfinite_initial_state_raises_simulation_error(field, comp, bad):
    """A NaN (or inf) anywhere in the initial positions, velocities or spins stops the run with a
    SimulationError naming the array (it used to pass silently, or to fail in the binning with an
    unrelated ValueError after int(NaN) had been used as a cell index)."""
    st = fcc_cluster(MAT, cells=(3, 3, 2))
    getattr(st, field)[7, comp] = bad
    with pytest.raises(SimulationError) as ei:
        sim = Simulation(st, MAT)
        sim.run(10)
    assert field in str(ei.value)


BLOWUP_SCRIPT = r"""
import sys
sys.path.insert(0, "tests")
import numpy as np
from conftest import fcc_cluster
from granmech.material import Material
from granmech.engine import Simulation
mat = Material()
st = fcc_cluster(mat, cells=(3, 3, 2))
st.v[:] = np.random.default_rng(0).normal(0, 30.0, st.v.shape)
sim = Simulation(st, mat, dt=3e-8, check=False)   # 250 x the default step, check forced off
try:
    sim.run(200)
    print("no-error")
except Exception as e:
    print(type(e).__name__, str(e).replace(chr(10), " "))
"""


def test_blown_up_run_raises_simulation_error():
    """A run made unstable on purpose (dt 250 x the default, start-up check off) must stop with a
    SimulationError that says what to change (dt).  Run in a subprocess: it may crash."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", BLOWUP_SCRIPT], cwd=root, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, f"return code {out.returncode}: {out.stderr[-500:]}"
    name, _, msg = out.stdout.strip().partition(" ")
    assert name == "SimulationError", out.stdout
    assert "dt" in msg
