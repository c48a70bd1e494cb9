"""The pair law (docs/model.md §2.1-2.4), called directly on the compiled functions of
``granmech.contact``.

Reference values come from the equations of docs/model.md §2, written out below with numpy
vector algebra (``reference_pair``), independently of the engine's scalar code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import approx, R0, XI0, delta_equ, f_adh, reduced_modulus, reduced_radius, shear_modulus
from granmech import contact
from granmech.material import Material

MAT = Material()
P = MAT.kernel_params()
M = reduced_modulus()
G = shear_modulus()
RR = R0 / 2
FADH = f_adh(RR)
DE = delta_equ(RR)


def call(xi, xj, vi, vj, wi, wj, ri=R0, rj=R0, p=P, shares=(0.0, 0.0, 0.0, 0.0)):
    """pair_interaction with vector arguments; returns (F_i, tau_i, tau_j, powers).
    ``shares``: the inertia shares (Z/m, Z/I of i, then of j) of the friction
    update; they act only when p holds a time step (the default P: dt = 0, the continuous law)."""
    d = np.asarray(xi, float) - np.asarray(xj, float)
    r = contact.pair_interaction(d[0], d[1], d[2], *map(float, vi), *map(float, vj),
                                 *map(float, wi), *map(float, wj), float(ri), float(rj),
                                 *map(float, shares), p)
    r = np.array(r)
    return r[0:3], r[3:6], r[6:9], r[9:13]


def reference_pair(xi, xj, vi, vj, wi, wj, ri, rj, mat=MAT, lever="contact"):
    """docs/model.md §2.1-2.4 written out with vectors.  Returns (F_i, tau_i, tau_j).

    ``lever``: the lever arms of the sliding velocity v_c = (v_i - v_j) - (l_i w_i + l_j w_j) x n.
    the common form (LAMMPS granular styles) has l = R_i, R_j ("radius"); the engine (docs/model.md §2.2) uses the distances a_i, a_j of the
    contact point x_c from the centres ("contact", docs/physics.md), i.e. the relative velocity
    of the material points at x_c, where the force acts; they differ by ~delta/2."""
    xi, xj, vi, vj, wi, wj = (np.asarray(a, float) for a in (xi, xj, vi, vj, wi, wj))
    Mr = mat.youngs_modulus / (2 * (1 - mat.poisson_ratio**2))
    Gs = mat.youngs_modulus / (2 * (1 + mat.poisson_ratio))
    dvec = xi - xj
    d = np.linalg.norm(dvec)
    delta = ri + rj - d
    if delta <= 0:
        return np.zeros(3), np.zeros(3), np.zeros(3)
    n = dvec / d
    rred = ri * rj / (ri + rj)
    fad = 4 * math.pi * rred * mat.gamma
    g = vi - vj
    ddot = -g @ n
    # §2.1 normal force, clipped repulsion + DMT
    Fn = max(0.0, 4 / 3 * Mr * math.sqrt(rred * delta) * (delta + mat.A * ddot)) - fad
    F = Fn * n
    a = math.sqrt(delta * rred)
    tau_i = np.zeros(3)
    tau_j = np.zeros(3)
    # §2.2 sliding at the contact point x_c on the line of centres
    a_i = (d * d + ri * ri - rj * rj) / (2 * d)
    li, lj = (ri, rj) if lever == "radius" else (a_i, d - a_i)
    vc = g - np.cross(li * wi + lj * wj, n)
    vt = vc - (vc @ n) * n
    if np.linalg.norm(vt) > 0:
        mag = min(Gs * math.pi * a * a / 2, mat.eta_slide * np.linalg.norm(vt))
        Ft = -mag * vt / np.linalg.norm(vt)
        F = F + Ft
        xc = xi - a_i * n
        tau_i = tau_i + np.cross(xc - xi, Ft)
        tau_j = tau_j + np.cross(xc - xj, -Ft)
    # §2.3 rolling
    dw = wi - wj
    wr = dw - (dw @ n) * n
    if np.linalg.norm(wr) > 0:
        mag = min(2 * fad * mat.xi, mat.eta_roll * np.linalg.norm(wr))
        tr = -mag * wr / np.linalg.norm(wr)
        tau_i = tau_i + tr
        tau_j = tau_j - tr
    # §2.4 twisting
    wtw = (dw @ n) * n
    if np.linalg.norm(wtw) > 0:
        mag = min(Gs * a**3 / (3 * math.pi), mat.eta_twist * np.linalg.norm(wtw))
        tt = -mag * wtw / np.linalg.norm(wtw)
        tau_i = tau_i + tt
        tau_j = tau_j - tt
    return F, tau_i, tau_j


def random_contacts(n, seed, unequal=False, v_scale=1.0, w_scale=1e5):
    """Random overlapping pairs: delta in (0, 4 delta_equ), random direction, v, omega."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        ri = R0
        rj = R0 * (3.0 if (unequal and rng.random() < 0.5) else rng.uniform(0.8, 1.2) if unequal else 1.0)
        de = delta_equ(reduced_radius(ri, rj))
        delta = rng.uniform(1e-3, 4.0) * de
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        xj = rng.uniform(-5e-6, 5e-6, 3)
        xi = xj + (ri + rj - delta) * u
        vi, vj = rng.normal(0, v_scale, 3), rng.normal(0, v_scale, 3)
        wi, wj = rng.normal(0, w_scale, 3), rng.normal(0, w_scale, 3)
        out.append((xi, xj, vi, vj, wi, wj, ri, rj))
    return out


# ============================================================ scalar functions
def test_reduced_radius_and_adhesion_force():
    assert contact.reduced_radius(R0, 3 * R0) == approx(0.75 * R0, rel=1e-15)
    assert contact.adhesion_force(RR, 0.05) == approx(4 * math.pi * RR * 0.05, rel=1e-15)


def test_normal_force_formula_random():
    """F_n = max{0, (4/3) M sqrt(R_red delta)(delta + A ddot)} - f_adh (docs/model.md §2.1)."""
    rng = np.random.default_rng(3)
    A = 3e-10
    for _ in range(200):
        delta = rng.uniform(0, 5) * DE
        ddot = rng.normal(0, 3)
        Fn, Fel, Fdiss = contact.normal_force(delta, ddot, RR, M, A, FADH)
        k = 4 / 3 * M * math.sqrt(RR * delta)
        rep = max(0.0, k * (delta + A * ddot))
        assert Fn == approx(rep - FADH, rel=1e-12, abs=1e-12 * FADH)
        assert Fel == approx(k * delta, rel=1e-12, abs=1e-20)
        assert Fdiss == approx(rep - k * delta, rel=1e-12, abs=1e-12 * FADH)


def test_normal_force_zero_at_equilibrium():
    """At rest at delta_equ repulsion balances adhesion (docs/model.md §2.1): F_n = 0 to round-off of f_adh."""
    Fn, Fel, Fdiss = contact.normal_force(DE, 0.0, RR, M, 3e-10, FADH)
    assert abs(Fn) < 1e-12 * FADH
    assert Fel == approx(FADH, rel=1e-12)
    assert Fdiss == 0.0
    # and through the full pair law at distance 2R - delta_equ
    F, ti, tj, pw = call([0, 0, 2 * R0 - DE], [0, 0, 0], [0] * 3, [0] * 3, [0] * 3, [0] * 3)
    assert np.all(np.abs(F) < 1e-9 * FADH)  # 1e-9: d = 2R - delta_equ rounds at eps * 2R ~ 3e-22 m
    assert np.all(ti == 0) and np.all(tj == 0) and np.all(pw == 0)


def test_equilibrium_is_stable():
    """Compressed beyond delta_equ the net force repels, below it attracts."""
    for fac, sign in ((1.01, 1), (0.99, -1), (2.0, 1), (0.5, -1)):
        Fn, _, _ = contact.normal_force(fac * DE, 0.0, RR, M, 3e-10, FADH)
        assert np.sign(Fn) == sign


def test_pull_off_force_is_f_adh():
    """The most attractive force is -f_adh, reached at delta -> 0+ (DMT, docs/model.md §2.1)."""
    Fn, _, _ = contact.normal_force(1e-30, 0.0, RR, M, 3e-10, FADH)
    assert Fn == approx(-FADH, rel=1e-12)
    rng = np.random.default_rng(5)
    deltas = np.concatenate([np.geomspace(1e-30, 1e-8, 300), rng.uniform(0, 10 * DE, 300)])
    ddots = np.concatenate([rng.normal(0, 10, 300), -np.geomspace(1e-3, 1e4, 300)])
    fmin = min(contact.normal_force(d, dd, RR, M, 3e-10, FADH)[0] for d in deltas for dd in ddots[::20])
    assert fmin >= -FADH * (1 + 1e-15)
    assert fmin == approx(-FADH, rel=1e-6)


def test_clip_repulsion_never_attractive():
    """Large negative ddot: the repulsive part is clipped at 0, F_n = -f_adh exactly (docs/model.md §2.1)."""
    for delta in (0.1 * DE, DE, 5 * DE):
        Fn, Fel, Fdiss = contact.normal_force(delta, -100.0, RR, M, 3e-10, FADH)
        assert Fn == -FADH
        assert Fdiss == -Fel  # the damping removes all of the elastic repulsion, not more
        # the dissipated power of the clipped damping is still >= 0: F_diss * ddot = Fel * 100
        assert Fdiss * -100.0 > 0


def test_energy_functions_match_forces():
    """d U_el/d delta = F_el = (4/3) M sqrt(R_red) delta^(3/2); d U_adh/d delta = -f_adh (finite differences)."""
    for delta in (0.3 * DE, DE, 3 * DE):
        h = 1e-5 * delta
        dUel = (contact.elastic_energy(delta + h, RR, M) - contact.elastic_energy(delta - h, RR, M)) / (2 * h)
        assert dUel == approx(4 / 3 * M * math.sqrt(RR) * delta**1.5, rel=1e-8)
        dUad = (contact.adhesive_energy(delta + h, FADH) - contact.adhesive_energy(delta - h, FADH)) / (2 * h)
        assert dUad == approx(-FADH, rel=1e-8)
        # closed forms
        assert contact.elastic_energy(delta, RR, M) == approx(8 / 15 * M * math.sqrt(RR) * delta**2.5, rel=1e-13)
        assert contact.adhesive_energy(delta, FADH) == approx(-FADH * delta, rel=1e-15)
    # the total potential U_el + U_adh has its minimum at delta_equ: dU/ddelta = F_el - f_adh = 0
    h = 1e-6 * DE
    U = lambda d: contact.elastic_energy(d, RR, M) + contact.adhesive_energy(d, FADH)
    assert abs((U(DE + h) - U(DE - h)) / (2 * h)) < 1e-7 * FADH


def test_pair_potential():
    """pair_potential(d^2): (U_el, U_adh) at delta = R_i + R_j - d, zero when apart."""
    for ri, rj in ((R0, R0), (R0, 3 * R0)):
        rr = reduced_radius(ri, rj)
        delta = 0.7 * delta_equ(rr)
        d = ri + rj - delta
        el, ad = contact.pair_potential(d * d, ri, rj, P)
        assert el == approx(8 / 15 * M * math.sqrt(rr) * delta**2.5, rel=1e-6)
        assert ad == approx(-f_adh(rr) * delta, rel=1e-6)
        assert contact.pair_potential((ri + rj) ** 2 * (1 + 1e-12), ri, rj, P) == (0.0, 0.0)


def test_thresholds():
    a = math.sqrt(DE * RR)
    assert contact.sliding_threshold(a, G) == approx(G * math.pi * a * a / 2, rel=1e-15)
    assert contact.rolling_threshold(FADH, XI0) == approx(2 * FADH * XI0, rel=1e-15)
    assert contact.twisting_threshold(a, G) == approx(G * a**3 / (3 * math.pi), rel=1e-14)
    # regularised magnitude min(threshold, eta |rate|)
    assert contact.regularised_magnitude(1.0, 2.0, 0.1) == approx(0.2)
    assert contact.regularised_magnitude(1.0, 2.0, 10.0) == 1.0


# ============================================================ the full pair law
def test_no_force_without_overlap():
    F, ti, tj, pw = call([0, 0, 2 * R0], [0, 0, 0], [1, 2, -3], [0, 0, 3], [1e5] * 3, [-1e5] * 3)
    assert np.all(F == 0) and np.all(ti == 0) and np.all(tj == 0) and np.all(pw == 0)
    F, *_ = call([0, 0, 2 * R0 * (1 + 1e-9)], [0, 0, 0], [0] * 3, [0, 0, 3], [0] * 3, [0] * 3)
    assert np.all(F == 0)


@pytest.mark.parametrize("unequal", [False, True])
def test_pair_law_matches_spec_equations(unequal):
    """The compiled law equals the docs/model.md §2.1-2.4 equations written with vectors (with the
    engine's contact-point lever arms of the sliding velocity, see reference_pair)."""
    for args in random_contacts(300, seed=11 + unequal, unequal=unequal):
        F, ti, tj, _ = call(*args)
        Fr, tir, tjr = reference_pair(*args)
        scale_f = max(np.linalg.norm(Fr), FADH)
        scale_t = scale_f * R0
        np.testing.assert_allclose(F, Fr, rtol=0, atol=1e-11 * scale_f)
        np.testing.assert_allclose(ti, tir, rtol=0, atol=1e-11 * scale_t)
        np.testing.assert_allclose(tj, tjr, rtol=0, atol=1e-11 * scale_t)


@pytest.mark.parametrize("unequal", [False, True])
def test_contact_lever_arms_differ_from_spec_radius_lever_arms_by_order_delta(unequal):
    """The engine's v_c uses a_i, a_j instead of the common form's R_i, R_j (docs/model.md §2.2).  The regularised law
    v -> min(T, eta |v|) v/|v| is eta-Lipschitz (eta times a projection onto a ball), so the two
    forces differ by at most eta_s |((R_i - a_i) w_i + (R_j - a_j) w_j) x n|, with
    R_i - a_i ~ delta/2: an O(delta/R) change of the law."""
    for (xi, xj, vi, vj, wi, wj, ri, rj) in random_contacts(300, seed=51 + unequal, unequal=unequal):
        F, *_ = call(xi, xj, vi, vj, wi, wj, ri, rj)
        Fr, *_ = reference_pair(xi, xj, vi, vj, wi, wj, ri, rj, lever="radius")
        d = np.linalg.norm(xi - xj)
        n = (xi - xj) / d
        a_i = (d * d + ri * ri - rj * rj) / (2 * d)
        dvt = np.cross((ri - a_i) * wi + (rj - (d - a_i)) * wj, n)
        bound = MAT.eta_slide * np.linalg.norm(dvt)
        assert np.linalg.norm(F - Fr) <= bound * (1 + 1e-6) + 1e-12 * np.linalg.norm(F)
        assert 0 < ri - a_i < (ri + rj - d)   # the lever arms differ by less than delta


def test_sliding_saturates_and_is_viscous_below():
    """|F_t| = G pi a^2/2 for large |v_t|; = eta_s |v_t| for small (docs/model.md §2.2, §2.5); opposite to v_t."""
    delta = DE
    a2 = delta * RR
    fslide = G * math.pi * a2 / 2
    xi, xj = [0, 0, 2 * R0 - delta], [0, 0, 0]
    for vt, expect in ((100.0, fslide), (1e3, fslide), (1e-3, MAT.eta_slide * 1e-3), (0.5, MAT.eta_slide * 0.5)):
        # v_t along x: translation only, no spin; n = z so delta_dot = 0
        F, ti, tj, pw = call(xi, xj, [vt, 0, 0], [0, 0, 0], [0] * 3, [0] * 3)
        assert F[0] == approx(-expect, rel=1e-12)
        assert abs(F[1]) < 1e-20
        assert abs(F[2]) < 1e-9 * FADH  # normal part: 0 at delta_equ, at rest in the normal direction
        assert pw[1] == approx(expect * vt, rel=1e-10)  # P = |F_t| |v_t| when nothing spins
    # the crossover lies at eta_s |v_t| = G pi a^2 / 2
    assert MAT.crossover_rates()["sliding_m_per_s"] == approx(fslide / MAT.eta_slide, rel=1e-12)


def test_sliding_uses_contact_point_velocity():
    """v_c = (v_i - v_j) - (a_i w_i + a_j w_j) x n: a pure spin of i slides like a translation
    of its material point at x_c, a_i = d/2 from the centre for equal radii."""
    delta = DE
    d = 2 * R0 - delta
    xi, xj = [0, 0, d], [0, 0, 0]   # n = +z
    w = 1e4  # rad/s about y: (a w y) x z = a w x  ->  v_c = -a w x
    F_spin, ti, tj, _ = call(xi, xj, [0] * 3, [0] * 3, [0, w, 0], [0] * 3)
    F_tr, *_ = call(xi, xj, [-d / 2 * w, 0, 0], [0] * 3, [0] * 3, [0] * 3)
    np.testing.assert_allclose(F_spin[:2], F_tr[:2], rtol=1e-12)
    assert F_spin[0] > 0  # opposite to v_c = -a w x
    # torque on i: (x_c - x_i) x F_t, x_c - x_i = -a_i n, plus the rolling torque of the
    # relative rotation w_i - w_j = w y (saturated: -D_r y, docs/model.md §2.3)
    expect = np.cross([0, 0, -d / 2], F_spin * [1, 1, 0]) + np.array([0, -2 * FADH * XI0, 0])
    np.testing.assert_allclose(ti, expect, rtol=1e-9, atol=1e-30)
    # counter-rotating equal grains (w_j = -w_i) do not slide: a_i w_i + a_j w_j = 0 up to
    # the rounding of a_j = d - a_i
    F0, *_ = call(xi, xj, [0] * 3, [0] * 3, [0, w, 0], [0, -w, 0])
    assert abs(F0[0]) < 1e-12 * MAT.eta_slide * w * R0 and abs(F0[1]) < 1e-30


def test_rolling_torque_saturates_opposite_on_i_and_j():
    """|tau| = D_r = 2 f_adh xi at saturation, eta_r |w_r| below; tau_j = -tau_i (docs/model.md §2.3)."""
    delta = DE
    xi, xj = [0, 0, 2 * R0 - delta], [0, 0, 0]   # n = +z, rolling axis tangential (x)
    Dr = 2 * FADH * XI0
    for w, expect in ((1e5, Dr), (1e4, Dr), (1.0, MAT.eta_roll * 2.0)):
        # w_i = -w_j: relative rolling rate 2w, and a_i w_i + a_j w_j = 0 (to the rounding
        # of a_j = d - a_i): no sliding
        F, ti, tj, pw = call(xi, xj, [0] * 3, [0] * 3, [w, 0, 0], [-w, 0, 0])
        assert ti[0] == approx(-expect, rel=1e-12)
        assert abs(ti[1]) < 1e-12 * expect and abs(ti[2]) < 1e-40
        np.testing.assert_allclose(tj, -ti, rtol=1e-12, atol=1e-12 * expect)
        assert pw[2] == approx(expect * 2 * w, rel=1e-12)
        assert pw[1] < 1e-12 * pw[2] and pw[3] == 0.0


def test_twisting_torque_saturates_opposite_on_i_and_j():
    """|tau| = D_t = G a^3/(3 pi) at saturation, eta_t |w_tw| below; tau_j = -tau_i (docs/model.md §2.4)."""
    for delta in (0.5 * DE, DE, 2 * DE):
        a = math.sqrt(delta * RR)
        Dt = G * a**3 / (3 * math.pi)
        xi, xj = [0, 0, 2 * R0 - delta], [0, 0, 0]   # n = +z: twist about z
        for w, expect in ((1e7, Dt), (1e8, Dt), (10.0, MAT.eta_twist * 10.0)):
            F, ti, tj, pw = call(xi, xj, [0] * 3, [0] * 3, [0, 0, w], [0, 0, 0])
            assert ti[2] == approx(-expect, rel=1e-9)
            np.testing.assert_array_equal(tj, -ti)
            assert pw[3] == approx(expect * w, rel=1e-9)
            assert pw[1] == 0.0 and pw[2] == 0.0  # w x n = 0: no sliding; w || n: no rolling


@pytest.mark.parametrize("unequal", [False, True])
def test_antisymmetry_swap_i_j(unequal):
    """Swapping i and j negates the force and swaps the torques, to round-off.

    (Not bit-exactly: the sliding lever arms are a_i and a_j = d - a_i, and d - a_i differs
    from the swapped pair's a_j formula by an ulp.  The integrator evaluates every pair once
    and applies +F and -F, so momentum stays exact; see test_integrator.)"""
    for (xi, xj, vi, vj, wi, wj, ri, rj) in random_contacts(300, seed=21 + unequal, unequal=unequal):
        F, ti, tj, pw = call(xi, xj, vi, vj, wi, wj, ri, rj)
        F2, ti2, tj2, pw2 = call(xj, xi, vj, vi, wj, wi, rj, ri)
        np.testing.assert_allclose(F2, -F, rtol=0, atol=1e-14 * np.linalg.norm(F))
        tscale = np.linalg.norm(F) * (ri + rj) * 1e-14 + 1e-300
        np.testing.assert_allclose(ti2, tj, rtol=0, atol=tscale)
        np.testing.assert_allclose(tj2, ti, rtol=0, atol=tscale)
        np.testing.assert_allclose(pw2, pw, rtol=1e-10, atol=1e-12 * np.abs(pw).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dissipated_powers_nonnegative_random(seed):
    """Every channel's power >= 0 on random inputs (equal and unequal radii, all regimes)."""
    cases = (random_contacts(400, seed, unequal=False) + random_contacts(400, seed + 100, unequal=True)
             + random_contacts(200, seed + 200, v_scale=1e-3, w_scale=1e2)       # viscous branches
             + random_contacts(200, seed + 300, v_scale=30.0, w_scale=1e8))      # saturated
    for args in cases:
        *_, pw = call(*args)
        assert np.all(pw >= 0.0), (args, pw)


@pytest.mark.parametrize("unequal", [False, True])
def test_power_balance(unequal):
    """Energy bookkeeping of one pair at one instant:
    mechanical power on the bodies F.(v_i - v_j) + tau_i.w_i + tau_j.w_j
    = -(F_el - f_adh) ddot - (p_normal + p_slide + p_roll + p_twist),
    with U = U_el + U_adh, dU/dt = (F_el - f_adh) ddot (docs/model.md §2.1)."""
    for (xi, xj, vi, vj, wi, wj, ri, rj) in random_contacts(300, seed=31 + unequal, unequal=unequal):
        F, ti, tj, pw = call(xi, xj, vi, vj, wi, wj, ri, rj)
        d = np.linalg.norm(xi - xj)
        n = (xi - xj) / d
        delta = ri + rj - d
        rr = reduced_radius(ri, rj)
        ddot = -(vi - vj) @ n
        Fel = 4 / 3 * M * math.sqrt(rr) * delta**1.5
        pmech = F @ (vi - vj) + ti @ wi + tj @ wj
        dUdt = (Fel - f_adh(rr)) * ddot
        scale = np.abs(F).max() * np.abs(vi - vj).max() + np.abs(ti).max() * np.abs(wi).max() + np.abs(dUdt)
        assert pmech + dUdt + pw.sum() == approx(0.0, abs=1e-9 * scale)


@pytest.mark.parametrize("unequal", [False, True])
def test_pair_angular_momentum_conserved(unequal):
    """About the origin: r_i x F_i + r_j x F_j + tau_i + tau_j = 0 with F_j = -F_i (docs/model.md §2.2),
    on random inputs with sliding active, to round-off."""
    nslide = 0
    for (xi, xj, vi, vj, wi, wj, ri, rj) in random_contacts(300, seed=41 + unequal, unequal=unequal):
        F, ti, tj, pw = call(xi, xj, vi, vj, wi, wj, ri, rj)
        nslide += pw[1] > 0
        total = np.cross(xi, F) + np.cross(xj, -F) + ti + tj
        scale = np.linalg.norm(F) * (np.linalg.norm(xi) + np.linalg.norm(xj)) + np.linalg.norm(ti) + np.linalg.norm(tj)
        assert np.all(np.abs(total) <= 1e-13 * scale), total / scale
        # the same identity in the pair's own frame: (x_i - x_j) x F + tau_i + tau_j = 0
        own = np.cross(xi - xj, F) + ti + tj
        assert np.all(np.abs(own) <= 1e-13 * np.linalg.norm(F) * (ri + rj))
    assert nslide == 300


def test_angular_momentum_with_radius_lever_arms_would_fail():
    """Why the contact point matters (docs/model.md §2.2): with lever arms R_i, R_j instead of a_i, a_j the
    pair torque misses (x_i - x_j) x F_t by (R_i + R_j - d) n x F_t = delta n x F_t.  The engine's
    torques must therefore differ from the R-lever-arm torques by exactly that amount."""
    xi, xj = np.array([0, 0, 2 * R0 - DE]), np.zeros(3)
    F, ti, tj, _ = call(xi, xj, [0.3, 0, 0], [0] * 3, [0] * 3, [0] * 3)
    n = np.array([0, 0, 1.0])
    Ft = F - (F @ n) * n
    ti_R = np.cross(-R0 * n, Ft)
    tj_R = np.cross(R0 * n, -Ft)
    np.testing.assert_allclose((ti + tj) - (ti_R + tj_R), DE * np.cross(n, Ft), rtol=1e-6)


@pytest.mark.parametrize("lever", ["contact", "radius"])
def test_sliding_power_nonnegative_when_surfaces_nearly_comove(lever):
    """Both grains spin the same way about y (w = 1e5 rad/s) and translate so that the surface
    velocity computed with lever arms l (the contact-point a_i = d/2, or the common form's R) cancels
    up to 1e-7 m/s.  With lever arms R the residual velocity at x_c is in fact
    (delta/2)(w_i + w_j) x n = 4.8e-5 m/s the other way, and a force against the R-based v_t
    did positive work (P = -4e-18 W; found by this test, the engine now uses a_i, a_j).  The
    power must be >= 0 and equal to |F_t| |v_t(x_c)|."""
    d = 2 * R0 - DE
    xi, xj = np.array([d, 0, 0]), np.zeros(3)   # n = +x
    w = np.array([0.0, 1e5, 0.0])
    n = np.array([1.0, 0, 0])
    l = d / 2 if lever == "contact" else R0
    g = np.cross(l * w + l * w, n) + np.array([0, 0, 1e-7])
    F, ti, tj, pw = call(xi, xj, g, [0] * 3, w, w)
    vt_true = g - np.cross(d / 2 * w + d / 2 * w, n)     # material points at x_c (n-part is 0)
    Ft = F - (F @ n) * n
    assert pw[1] >= 0.0, pw
    assert pw[1] == approx(-Ft @ vt_true, rel=1e-9)
    assert pw[1] == approx(np.linalg.norm(Ft) * np.linalg.norm(vt_true), rel=1e-9)
