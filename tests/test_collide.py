"""Two-body collisions with the full engine (granmech.collide.collide), against
Hertz theory and an independent scipy integration of the two-body ODE.

Reference (docs/model.md §2.1): the overlap of a head-on pair obeys
    mu delta'' = -max{0, (4/3) M sqrt(R_red delta) (delta + A delta')} + f_adh,
with mu = m_i m_j/(m_i + m_j), delta(0) = 0, delta'(0) = v.  Without damping and
adhesion the contact time is t_c = 2.868 (mu^2/(R_red M^2 v))^(1/5) and the
restitution is 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import R0, approx, delta_equ, f_adh, hertz_time, reduced_modulus, reduced_radius, sphere_mass
from granmech.collide import collide
from granmech.engine import Simulation
from granmech.material import Material, ParameterError
from granmech.state import Box, State
from granmech.timestep import default_timestep

MAT = Material()
M = reduced_modulus()
M1 = sphere_mass(R0)
PAIRS = {
    # projectile flag: (mu, R_red) -- grain-grain, grain-projectile (radius 3R, mass 27 m, docs/model.md §4)
    False: (M1 / 2, R0 / 2),
    True: (27 * M1 / 28, 0.75 * R0),
}


def ode_collision(v, A, mu, rr, gamma=0.0, rtol=1e-11):
    """Restitution and contact time of the docs/model.md §2.1 normal law by scipy (Radau-free RK, tight
    tolerances).  The contact ends when delta returns to 0."""
    fad = 4 * math.pi * rr * gamma

    def rhs(t, y):
        d, dd = y
        dpos = max(d, 0.0)
        rep = max(0.0, 4.0 / 3.0 * M * math.sqrt(rr * dpos) * (dpos + A * dd))
        return [dd, (-rep + fad) / mu]

    def out(t, y):
        return y[0]
    out.terminal = True
    out.direction = -1

    tc = hertz_time(v, mu, rr)
    sol = solve_ivp(rhs, (0.0, 50 * tc), [0.0, v], method="DOP853", rtol=rtol, atol=[1e-22, 1e-14 * v],
                    events=out, max_step=tc / 200)
    assert sol.status == 1, "the ODE pair did not separate"
    t_end = sol.t_events[0][0]
    v_end = sol.y_events[0][0][1]
    return -v_end / v, t_end


# ================================================================== elastic: Hertz
@pytest.mark.parametrize("projectile", [False, True])
@pytest.mark.parametrize("v", [0.1, 1.0, 10.0])
def test_elastic_hertz_collision(v, projectile):
    """gamma = 0, A = 0: restitution 1 to 1e-3, contact time within 0.1 % of Hertz's."""
    mat = MAT.replace(gamma=0.0, A=0.0)
    mu, rr = PAIRS[projectile]
    r = collide(mat, v, projectile=projectile)
    assert not r["stuck"]
    assert r["restitution"] == approx(1.0, abs=1e-3)
    assert r["contact_time"] == approx(hertz_time(v, mu, rr), rel=1e-3)
    # maximum overlap: mu v^2/2 = (8/15) M sqrt(R_red) delta_m^(5/2)
    dm = (15 * mu * v * v / (16 * M * math.sqrt(rr))) ** 0.4
    assert r["max_overlap"] == approx(dm, rel=1e-3)
    # nothing dissipates; the ledger closes
    assert r["work_normal"] == 0.0
    assert abs(r["work_friction"]) < 1e-12 * 0.5 * mu * v * v   # round-off tangential motion only
    assert abs(r["energy_balance_residual"]) < 1e-4


def test_hertz_contact_time_scaling():
    """t_c ∝ v^(-1/5) across two decades (docs/model.md §2.5 time scales)."""
    mat = MAT.replace(gamma=0.0, A=0.0)
    t1 = collide(mat, 0.1)["contact_time"]
    t2 = collide(mat, 10.0)["contact_time"]
    assert t2 / t1 == approx(100 ** -0.2, rel=1e-3)


# ================================================================== viscoelastic damping
def test_restitution_decreases_with_A():
    """gamma = 0, v = 1 m/s: e(A) strictly decreasing for A = 0, 1e-10, 3e-10, 1e-9 s."""
    es = [collide(MAT.replace(gamma=0.0, A=A), 1.0)["restitution"] for A in (0.0, 1e-10, 3e-10, 1e-9)]
    assert all(a > b for a, b in zip(es, es[1:])), es
    assert es[0] == approx(1.0, abs=1e-3)
    # docs/model.md §1: the default A = 3e-10 s gives e ≈ 0.8 at 1 m/s without adhesion
    assert es[2] == approx(0.8, abs=0.02)


@pytest.mark.parametrize("projectile", [False, True])
@pytest.mark.parametrize("A, v", [(1e-10, 1.0), (3e-10, 1.0), (1e-9, 1.0), (3e-10, 0.1), (3e-10, 10.0)])
def test_viscoelastic_restitution_matches_ode(A, v, projectile):
    """gamma = 0, A > 0: restitution to 1e-3 and contact time to 1e-3 of the scipy solution of
    mu delta'' = -max{0, (4/3) M sqrt(R_red delta)(delta + A delta')}."""
    mu, rr = PAIRS[projectile]
    e_ref, t_ref = ode_collision(v, A, mu, rr)
    r = collide(MAT.replace(gamma=0.0, A=A), v, projectile=projectile)
    assert r["restitution"] == approx(e_ref, abs=1e-3)
    assert r["contact_time"] == approx(t_ref, rel=1e-3)
    # the kinetic energy lost is the work of the normal damping: (1 - e^2) mu v^2/2
    assert r["work_normal"] == approx((1 - e_ref**2) * 0.5 * mu * v * v, rel=5e-3)
    assert abs(r["energy_balance_residual"]) < 1e-3


def test_ode_reference_is_hertz_without_damping():
    """Sanity of the reference itself: A = 0 gives e = 1 and Hertz's contact time."""
    mu, rr = PAIRS[False]
    e, t = ode_collision(1.0, 0.0, mu, rr)
    assert e == approx(1.0, abs=1e-8)
    assert t == approx(hertz_time(1.0, mu, rr), rel=1e-7)


def test_adhesive_restitution_matches_ode():
    """Default material (gamma, A), v = 1 m/s: the ODE with the DMT force agrees too.  The
    switched DMT force costs the engine O(f_adh dt/(mu v)) in e: 2 events x dt/2 at dt = scale/400."""
    mu, rr = PAIRS[False]
    e_ref, t_ref = ode_collision(1.0, MAT.A, mu, rr, gamma=MAT.gamma)
    r = collide(MAT, 1.0)
    bound = f_adh(rr) * r["dt"] / (mu * 1.0)
    assert r["restitution"] == approx(e_ref, abs=max(1e-3, bound))
    assert r["contact_time"] == approx(t_ref, rel=1e-3)
    assert 0 < r["restitution"] < e_ref + bound


# ================================================================== sticking
def test_defaults_slow_sticks_fast_rebounds():
    slow = collide(MAT, 0.01)
    assert slow["stuck"] and slow["restitution"] == 0.0 and slow["contact_time"] is None
    fast = collide(MAT, 10.0)
    assert not fast["stuck"] and 0 < fast["restitution"] < 1


def test_sticking_is_energetic():
    """Elastic adhesion (A = 0): a pair sticks iff it cannot pay the work to separate;
    without damping, it always leaves with e = 1 whatever gamma (energy conservation)."""
    r = collide(MAT.replace(A=0.0), 0.01)
    assert not r["stuck"]
    # the ODE (and energy conservation) says e = 1; the DMT switch costs ~ f_adh dt/(mu v)
    mu, rr = PAIRS[False]
    assert r["restitution"] == approx(1.0, abs=2 * f_adh(rr) * r["dt"] / (mu * 0.01))


def test_stuck_decided_by_negative_energy():
    """A slow pair is called stuck as soon as its centre-of-mass energy is negative
    (it can never pay the work to separate), long before the time limit; the
    incoming kinetic energy at 0.01 m/s is far below the work the first
    contact dissipates."""
    r = collide(MAT, 0.01)
    assert r["stuck"]
    tc = MAT.hertz_contact_time(0.01, R0, R0, M1, M1)
    teq = MAT.contact_period_equ(R0, R0, M1, M1)
    t_limit = max(50 * teq, 20 * tc)
    assert r["steps"] * r["dt"] < 0.2 * t_limit
    # (that such a pair indeed stays together for 50 T_equ: test_stuck_pair_relaxes_to_delta_equ)


def test_sticking_velocity_brackets_collisions():
    """The returned speed sticks just below and rebounds just above (within rel_tol)."""
    from granmech.collide import sticking_velocity
    v = sticking_velocity(MAT, v_lo=0.1, v_hi=1.0, rel_tol=1e-2)
    assert collide(MAT, v * 0.985)["stuck"]
    assert not collide(MAT, v * 1.015)["stuck"]


@pytest.mark.parametrize("kw", [{"rel_tol": 0.0}, {"rel_tol": 2.0}, {"v_lo": 0.5, "v_hi": 0.2}])
def test_sticking_velocity_bad_arguments_refused(kw):
    from granmech.collide import sticking_velocity
    with pytest.raises(ParameterError):
        sticking_velocity(MAT, **kw)


def test_stuck_pair_relaxes_to_delta_equ():
    """Two grains meeting at 0.02 m/s with the default material stick; after long damping
    (50 T_equ; amplitude decay time 3 mu/(k A) = 2.5 T_equ) the overlap is delta_equ within 1 %
    and the pair is at rest."""
    de = delta_equ(reduced_radius(R0, R0))
    box = Box(40 * R0, 40 * R0, 0, 40 * R0)
    x = np.array([[20 * R0, 20 * R0, 10 * R0], [20 * R0, 20 * R0, 12 * R0 + 1e-3 * de]])
    st = State.from_positions(x, box, MAT)
    st.v[:, 2] = [0.01, -0.01]
    sim = Simulation(st, MAT)
    k = 2 * M * math.sqrt(R0 / 2 * de)
    T_equ = 2 * math.pi * math.sqrt(M1 / 2 / k)
    sim.run(int(50 * T_equ / sim.dt))
    d = np.linalg.norm(st.x[0] - st.x[1])
    assert 2 * R0 - d == approx(de, rel=1e-2)
    assert abs(st.v[0, 2] - st.v[1, 2]) < 1e-6
    assert sim.energies()["w_normal"] > 0.5 * 0.5 * (M1 / 2) * 0.02**2


# ================================================================== time-step convergence
def _series(mat, v, b, dts):
    out = []
    for dt in dts:
        r = collide(mat, v, impact_parameter=b, dt=dt)
        assert not r["stuck"]
        out.append((r["contact_time"], r["restitution"], r["work_friction"]))
    return np.array(out)


def test_dt_convergence_elastic_is_second_order():
    """gamma = A = 0, head-on, v = 1 m/s: velocity Verlet is second order, the contact time
    error shrinks by ~4 per halving of dt (dt0 = default step, ~40 steps per collision)."""
    dt0 = default_timestep(MAT)
    res = _series(MAT.replace(gamma=0.0, A=0.0), 1.0, 0.0, [dt0, dt0 / 2, dt0 / 4])
    d = np.abs(np.diff(res[:, 0]))
    assert d[1] < d[0]
    assert math.log2(d[0] / d[1]) > 1.8


def test_dt_convergence_oblique_with_friction():
    """gamma = 0, default A and eta (unchanged physical parameters), v = 1 m/s, impact parameter
    R/2 so that sliding and rolling act: contact time, restitution and friction work converge
    as dt is halved (dt0 = default step, ~40 steps per collision).

    The velocity-dependent forces are evaluated at the half-step velocities
    (granmech.engine), an O(dt) error: the contact time converges at order 1, not 2.
    Restitution and friction work are already converged to < 2e-4 at dt0 (their differences
    sit at the level where higher-order terms and round-off take over)."""
    dt0 = default_timestep(MAT)
    res = _series(MAT.replace(gamma=0.0), 1.0, 0.5 * R0, [dt0, dt0 / 2, dt0 / 4])
    d = np.abs(np.diff(res, axis=0))
    assert res[-1, 2] > 0                      # friction did work
    # contact time: differences shrink at order ~1 (2^-1 per halving)
    assert d[1, 0] < d[0, 0]
    assert math.log2(d[0, 0] / d[1, 0]) > 0.8
    lim = 2 * res[-1, 0] - res[-2, 0]          # Richardson, order 1
    assert res[-1, 0] == approx(lim, rel=2e-3)
    # restitution and friction work: differences shrink or are below 2e-4 relative
    for col in (1, 2):
        rel = d[:, col] / abs(res[-1, col])
        assert d[1, col] < d[0, col] or rel.max() < 2e-4, (col, rel)
        assert rel.max() < 1e-3, (col, rel)


def test_dt_convergence_with_adhesion_is_bounded():
    """Default material, head-on, v = 1 m/s: the DMT force switches on and off between steps,
    a velocity error of at most f_adh dt/(2 mu) per event (touch, separation): the restitution
    at dt stays within f_adh dt/(mu v) of a 16x finer result, a bound that halves with dt.  (The
    error itself depends on where the switches fall within a step and is not monotonic in dt.)"""
    dt0 = default_timestep(MAT)
    mu, rr = PAIRS[False]
    fine = collide(MAT, 1.0, dt=dt0 / 16)["restitution"]
    errs = []
    for dt in (dt0, dt0 / 2, dt0 / 4):
        e = collide(MAT, 1.0, dt=dt)["restitution"]
        errs.append(abs(e - fine))
        assert errs[-1] <= f_adh(rr) * dt / (mu * 1.0)


# ================================================================== argument checks
@pytest.mark.parametrize("v", [0.0, -1.0, float("nan")])
def test_bad_speed_refused(v):
    with pytest.raises(ParameterError) as ei:
        collide(MAT, v)
    assert "m/s" in str(ei.value)


def test_bad_impact_parameter_refused():
    with pytest.raises(ParameterError):
        collide(MAT, 1.0, impact_parameter=2.0 * R0)
    with pytest.raises(ParameterError):
        collide(MAT, 1.0, impact_parameter=-0.1 * R0)
