"""The threaded, blocked force loop equals the pair law summed pair by pair.

The engine evaluates overlapping pairs in SIMD blocks, split into body ranges
and cross-range pairs, with the large body on its own list.  The reference
here knows none of that: it finds every overlapping pair by brute force
(minimum image) and adds :func:`granmech.contact.pair_interaction` to both
bodies in plain Python.  Forces, torques and the 12 dissipative components
per body must agree to round-off, and the torque less its sliding and rolling
parts must be the twisting torque.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from conftest import R0
from granmech.contact import pair_interaction
from granmech.engine import Simulation
from granmech.material import Material
from granmech.engine.neighbors import brute_force_pairs
from granmech.state import PROJECTILE, Box, State

MAT = Material()


def _packing(seed: int) -> State:
    """~870 grains on a jittered cubic lattice of spacing ~2R (many overlaps,
    a periodic box), random velocities and spins, a 3R projectile pressed
    into the top layer."""
    rng = np.random.default_rng(seed)
    a = 2.0 * R0 * 0.9995
    nx, ny, nz = 12, 12, 7
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    x = (g.reshape(-1, 3) + 0.5) * a + rng.uniform(-0.02, 0.02, (nx * ny * nz, 3)) * R0
    keep = rng.random(len(x)) < 0.85
    x = x[keep]
    box = Box(lx=nx * a, ly=ny * a, zlo=0.0, zhi=(nz + 8) * a)
    cx, cy = (nx // 2 + 0.5) * a, (ny // 2 + 0.5) * a
    column = np.hypot(x[:, 0] - cx, x[:, 1] - cy) < 0.5 * R0
    xp = np.array([[cx, cy, x[column, 2].max() + 4.0 * R0 - 0.05 * R0]])
    x = np.vstack([x, xp])
    radius = np.full(len(x), R0)
    radius[-1] = 3.0 * R0
    types = np.ones(len(x), np.int32)
    types[-1] = PROJECTILE
    st = State.from_positions(x, box, MAT, radius=radius, types=types)
    st.v[:] = rng.normal(0.0, 0.05, st.v.shape)
    st.omega[:] = rng.normal(0.0, 0.05 / R0, st.omega.shape)
    st.v[-1] = [0.3, -0.2, -5.0]
    return st


def _reference(st: State, p: np.ndarray):
    """F, T, D by brute force, in the layout of the integrator (see _add_i),
    with the twisting torques as D[:, 12:15] (which the integrator does not store),
    and the contact count of every body.  The inertia shares of the
    friction update are Z/m and Z/I with Z = max(contacts, 1) (docs/physics.md)."""
    n = st.n
    F = np.zeros((n, 3))
    T = np.zeros((n, 3))
    D = np.zeros((n, 15))
    pairs = brute_force_pairs(st.x, st.radius, st.box, 0.0)
    Z = np.zeros(n)
    for i, j in pairs:
        Z[i] += 1
        Z[j] += 1
    zm = np.maximum(Z, 1) / st.mass
    zi = np.maximum(Z, 1) / st.inertia
    lx, ly = st.box.lx, st.box.ly
    for i, j in pairs:
        d = st.x[i] - st.x[j]
        d[0] -= lx * np.round(d[0] / lx)
        d[1] -= ly * np.round(d[1] / ly)
        r = pair_interaction(d[0], d[1], d[2], *st.v[i], *st.v[j], *st.omega[i], *st.omega[j],
                             st.radius[i], st.radius[j], zm[i], zi[i], zm[j], zi[j], p)
        r = np.array(r)
        F[i] += r[0:3]
        F[j] -= r[0:3]
        T[i] += r[3:6]
        T[j] += r[6:9]
        D[i, 0:3] += r[13:16]
        D[j, 0:3] -= r[13:16]
        D[i, 3:6] += r[16:19]
        D[j, 3:6] -= r[16:19]
        D[i, 6:9] += r[19:22]
        D[j, 6:9] += r[22:25]
        D[i, 9:12] += r[25:28]
        D[j, 9:12] -= r[25:28]
        D[i, 12:15] += r[28:31]
        D[j, 12:15] -= r[28:31]
    return F, T, D, len(pairs), Z


@pytest.mark.parametrize("seed", [0, 1])
def test_force_loop_equals_pairwise_sum(seed):
    st = _packing(seed)
    sim = Simulation(st, MAT)   # builds the lists (and reorders the bodies) and computes forces
    nl = sim.nlist
    assert nl.n_cross > 50 and len(nl.large_ids) == 1      # every path of the loop is used
    F, T, D, npairs, Z = _reference(sim.state, sim.params)
    assert npairs > st.n                                    # a connected packing
    assert sim.params[-1] == sim.dt > 0                     # the limited friction update is on
    assert np.array_equal(sim.C, Z)
    touching_large = int(np.sum(sim.contact_counts()[sim.state.types == PROJECTILE]))
    assert touching_large >= 1
    for got, want in ((sim.F, F), (sim.T, T), (sim.D, D[:, :12])):
        scale = np.abs(want).max()
        assert np.abs(got - want).max() <= 1e-12 * scale
    # the ledger's twisting torque, T minus the sliding and rolling torques (central normal force)
    twist = sim.T - sim.D[:, 6:9] - sim.D[:, 9:12]
    assert np.abs(D[:, 12:15]).max() > 1e-6 * np.abs(T).max()   # twisting does act here
    assert np.abs(twist - D[:, 12:15]).max() <= 1e-12 * np.abs(T).max()


def test_force_loop_thread_count_independent():
    st = _packing(2)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = Simulation(st, MAT)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        b = Simulation(_packing(2), MAT)
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(a.F, b.F) and np.array_equal(a.T, b.T) and np.array_equal(a.D, b.D)


def test_force_ranges_grow_with_the_body_count():
    """At least FORCE_CHUNKS ranges, none of more than RANGE_BODIES bodies."""
    from granmech.engine import FORCE_CHUNKS, RANGE_BODIES, force_ranges
    assert force_ranges(1) == force_ranges(FORCE_CHUNKS * RANGE_BODIES) == FORCE_CHUNKS
    assert force_ranges(FORCE_CHUNKS * RANGE_BODIES + 1) == FORCE_CHUNKS + 1
    assert force_ranges(1_000_000) == 245


def test_many_small_ranges_sum_the_same_forces(monkeypatch):
    """A packing cut into ranges of 12 bodies (many pairs across ranges) gives
    the pairwise sums to round-off, with 1 and 2 threads bit for bit alike."""
    import granmech.engine.simulation as simulation
    c = Simulation(_packing(3), MAT)
    monkeypatch.setattr(simulation, "RANGE_BODIES", 12)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = Simulation(_packing(3), MAT)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        b = Simulation(_packing(3), MAT)
    finally:
        numba.set_num_threads(before)
    assert a.nlist.nchunks == -(-a.state.n // 12) > 64
    assert a.workspace.acc.shape[0] == 4 * a.nlist.nchunks
    assert c.nlist.nchunks == 16 and a.nlist.n_cross > 1.5 * c.nlist.n_cross
    assert np.array_equal(a.F, b.F) and np.array_equal(a.T, b.T) and np.array_equal(a.D, b.D)
    F, T, D, _, _ = _reference(a.state, a.params)
    for got, want in ((a.F, F), (a.T, T), (a.D, D[:, :12])):
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()


def test_kernel_timing_leaves_the_run_unchanged():
    """bench.kernel_times runs the kernels on a live simulation: afterwards the
    run continues exactly as one that was never timed."""
    from granmech.bench import kernel_times
    a = Simulation(_packing(3), MAT)
    b = Simulation(_packing(3), MAT)
    a.run(30)
    b.run(30)
    kernel_times(a, reps=2, groups=2)
    a.run(300)
    b.run(300)
    assert a.nlist.stats.builds == b.nlist.stats.builds > 2
    for name in ("x", "v", "omega"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name))
    assert np.array_equal(a.work_done(), b.work_done())


def test_ledger_off_same_trajectory_no_work():
    """The ledger only books work: switched off, the trajectory is bit for bit
    the same, and asking for the work is refused with a clear error."""
    from granmech.engine import SimulationError
    a = Simulation(_packing(4), MAT)
    b = Simulation(_packing(4), MAT, ledger=False)
    a.run(300)
    b.run(300)
    assert a.nlist.stats.builds == b.nlist.stats.builds > 2
    for name in ("x", "v", "omega"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name))
    assert np.array_equal(a.F, b.F) and np.array_equal(a.T, b.T)
    assert b.D.shape == (b.state.n, 0)
    with pytest.raises(SimulationError, match="ledger"):
        b.work_done()
    with pytest.raises(SimulationError, match="ledger"):
        b.check_energy(1.0)
    e = b.energies()
    assert "total" not in e and e["ke_trans"] == a.energies()["ke_trans"]


def test_pair_law_runs_in_simd_lanes():
    """The block loop of the pair law compiles to vector arithmetic (LLVM
    ``<n x double>`` divisions and square roots, n >= 2): a change that makes
    the pair law branch or read memory the compiler cannot prove separate
    falls back to one pair at a time, about a third slower, with the same
    results, so only this test notices."""
    import re

    from granmech.engine import forces as integrator

    blk = integrator._pair_block
    opts = {k: v for k, v in blk.targetoptions.items() if k not in ("cache", "nopython")}
    fresh = numba.njit(**opts)(blk.py_func)        # not from the cache: its IR can be read
    fresh(np.ones(integrator.NROW * integrator.BLK), MAT.kernel_params(dt=1e-10))
    ir = "\n".join(fresh.inspect_llvm().values())
    assert re.search(r"fdiv <\d+ x double>", ir), "the pair law's divisions are scalar"
    assert re.search(r"sqrt\.v\d+f64", ir), "the pair law's square roots are scalar"


def test_force_loop_indexes_without_wraparound():
    """The force loop indexes with unsigned integers, so numba adds no
    negative-index wraparound (a compare with 0 and a select at each access
    through an index read from the lists): with signed indices the loop over
    the own pairs compiles to 40 such compares, with the same results, so only
    this test notices.  It compiles the loop over the own pairs and the
    evaluation and adding of the cross-range pairs afresh (their IR can then
    be read), in plain functions: the parallel regions around them would take
    ten times as long to compile."""
    import re

    from granmech.engine import forces

    @numba.njit(error_model="numpy")
    def own(R, pi, pj, n, lx, ly, p, A, D, buf, bi, bj):
        forces._pairs_in_blocks(R, pi, pj, 0, n, lx, ly, p, A, D, forces.U0, buf, bi, bj)

    @numba.njit(error_model="numpy")
    def cross(R, lists, n, lx, ly, p, A, D, buf, bq, XR, hit):
        nb = forces.U0
        for q in range(forces.U0, forces.U(n)):
            nb = forces._store_pair(buf, bq, nb, R, forces.U(lists.cross_i[q]), forces.U(lists.cross_j[q]),
                                    q, lx, ly, p, XR, hit)
        forces._cross_shares(A, D, lists, XR, hit, 0, forces.U0)

    st = _packing(5)
    sim = Simulation(st, MAT, dt=1e-10)
    bodies, step, _ = sim.bundles()
    lists = sim.nlist.kernel_lists()
    buf = np.zeros(forces.NROW * forces.BLK)
    bi = np.empty(forces.BLK, np.uint32)
    bj = np.empty(forces.BLK, np.uint32)
    A, D = bodies.A.copy(), bodies.D.copy()
    own(bodies.rows, lists.own_i, lists.own_j, 1, step.lx, step.ly, sim.params, A, D, buf, bi, bj)
    XR = np.zeros(forces.NREC * len(lists.cross_i))
    hit = np.zeros(len(lists.cross_i), np.uint64)
    cross(bodies.rows, lists, 1, step.lx, step.ly, sim.params, A, D, buf, bi, XR, hit)
    for fn in (own, cross):
        ir = "\n".join(fn.inspect_llvm().values())
        negative_tests = len(re.findall(r"icmp slt i64 %[\w.$\"]+, 0\b", ir))
        assert negative_tests < 10, f"{negative_tests} negative-index tests in {fn.__name__}"


def test_kick_indexes_without_wraparound():
    """The kick of a chunk indexes with unsigned integers too: with signed ones
    (its chunk and range start as arguments, not constants the compiler could
    fold) it compiles to 13 negative-index compares, with unsigned ones to 3."""
    import re

    from granmech.engine import verlet
    from granmech.engine.bundles import N_LEDGER, SecondKick

    @numba.njit(error_model="numpy")
    def kick_one(bodies, step, second_kick, dmax, bad, c, Ar, Dr, lo, acc):
        verlet.kick_chunk(bodies, step, second_kick, dmax, bad, c, Ar, Dr, lo, acc)

    sim = Simulation(_packing(5), MAT, dt=1e-10)
    bodies, step, _ = sim.bundles()
    nl, ws = sim.nlist, sim.workspace
    kick_one(bodies, step._replace(dt=0.0, gz=0.0), SecondKick(True, True, nl.x_ref, nl.lim2),
             ws.dmax.copy(), ws.bad.copy(), 0, bodies.A, np.zeros((len(bodies.rows), N_LEDGER)), 0,
             ws.acc.copy())
    ir = "\n".join(kick_one.inspect_llvm().values())
    negative_tests = len(re.findall(r"icmp slt i64 %[\w.$\"]+, 0\b", ir))
    assert negative_tests < 8, f"{negative_tests} negative-index tests in the kick"


def test_force_loop_books_the_powers_at_the_full_step_velocities():
    """The force loop books each channel's power at v_{n+1} = v_{n+1/2} + dt/2 F/m
    (+ g) per chunk: after a run (whose last step ends at v_{n+1}), the chunks'
    sums equal -sum D . v over all bodies, the large one included, recomputed
    here from the dissipative parts the last step kept (an error in the kept
    rows or in the booking would show)."""
    sim = Simulation(_packing(6), MAT)
    assert sim.workspace.acc.shape[0] % sim.nlist.nchunks == 0     # every force range holds whole chunks
    assert len(sim.nlist.large_ids) == 1
    sim.run(40)
    v, w, D, T = sim.state.v, sim.state.omega, sim.D, sim.T
    want = -np.array([np.sum(D[:, 0:3] * v),
                      np.sum(D[:, 3:6] * v) + np.sum(D[:, 6:9] * w),
                      np.sum(D[:, 9:12] * w),
                      np.sum((T - D[:, 6:9] - D[:, 9:12]) * w)])
    got = sim.workspace.acc.sum(axis=0)
    assert np.all(np.abs(want) > 0)
    assert np.allclose(got, want, rtol=1e-10, atol=0)


def test_force_ranges_kick_as_the_kick_pass_does():
    """In the stepping loop each force range kicks its own bodies as soon as
    their forces are complete: the same bodies, forces, powers, displacement
    maxima and non-finite flags as the forces first and then the kick pass over
    all chunks, bit for bit, with and without the next step's drift (every
    output array is first set to a value no step gives, so a store that did
    not happen shows).  As in the stepping loop, a force evaluation followed
    by the next step's drift keeps neither the forces nor the dissipative
    parts (the ranges sum them in scratch rows): A and D are then unchanged."""
    from granmech.engine.bundles import SecondKick
    from granmech.engine.forces import compute_forces
    from granmech.engine.kick import kick

    sim = Simulation(_packing(6), MAT)
    sim.run(30)
    bodies, step, large = sim.bundles()
    nl, ws = sim.nlist, sim.workspace
    outputs = (sim.rows, sim.A, sim.D, ws.acc, ws.dmax, ws.bad)
    start = [a.copy() for a in outputs]
    lists = nl.kernel_lists()
    for then_drift in (True, False):
        got = []
        for in_ranges in (True, False):
            for a, b in zip(outputs, start):
                a[...] = b
            ws.dmax[...] = 7.0
            ws.bad[...] = 7
            plan = SecondKick(True, then_drift, nl.x_ref, nl.lim2)
            if in_ranges:       # as the stepping loop calls it
                compute_forces(bodies, step, sim.params, lists, large, ws, not then_drift, plan)
            else:               # the forces kept, then the kick pass reads them
                compute_forces(bodies, step, sim.params, lists, large, ws, True, plan._replace(on=False))
                kick(bodies, step, plan, ws)
            got.append([a.copy() for a in outputs])
        assert np.all(got[0][5] == 0) and np.all(got[0][4][:, 0] < 7.0)
        assert not np.array_equal(got[0][0], start[0]) and not np.array_equal(got[1][0], start[0])
        for name, a, b in zip(("rows", "A", "D", "acc", "dmax", "bad"), *got):
            if then_drift and name in ("A", "D"):
                assert np.array_equal(a, start[1 if name == "A" else 2]), name
            else:
                assert np.array_equal(a, b), name
