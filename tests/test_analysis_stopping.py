"""Stopping law, window, stop detection and depth (granmech.analysis.stopping)."""

import math

import numpy as np
import pytest

from granmech.analysis import NotComputedError, Stopping, fit_depth_inverse_phi, fit_depth_log_speed
from granmech.analysis.figures import save
from granmech.analysis.drag import poncelet_speed, poncelet_time

R = 0.76e-6
M_GRAIN = 3.6776e-15
M_P = 27 * M_GRAIN
R_P = 3 * R
Z_S = 93 * R
V0 = 30.0


def series(alpha, f_over_m, t_end=40e-6, n=4000, noise=0.01, seed=1, v0=V0, z0=Z_S):
    """v(t) from the integrated law with multiplicative noise; z by integrating the exact v."""
    t = np.linspace(0.0, t_end, n)
    v = poncelet_speed(t, 0.0, v0, alpha, f_over_m)
    z = z0 - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    rng = np.random.default_rng(seed)
    return t, z, v * (1.0 + noise * rng.standard_normal(n))


@pytest.mark.parametrize("alpha", [2.0, 1.5])
def test_fit_recovers_alpha_and_f(alpha):
    m_over_f2 = 4e-6  # m, a typical Poncelet length
    f_over_m = (1.0 / m_over_f2) * V0 ** (2.0 - alpha)  # same initial deceleration for both laws
    t, z, v = series(alpha, f_over_m)
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
    r = s.results()
    assert r["window_n"] >= 20
    assert abs(r["poncelet_alpha"] - alpha) < max(4 * r["poncelet_alpha_err"], 0.03)
    f_true = M_P * f_over_m
    assert abs(r["poncelet_f"] / f_true - 1) < max(4 * r["poncelet_f_err"] / f_true, 0.03)
    assert s.alpha == r["poncelet_alpha"]
    if alpha == 2.0:
        # 1/v - 1/v0 is a straight line of slope f/m_p
        assert r["linear_r2"] > 0.99
        assert abs(r["m_over_f"] / m_over_f2 - 1) < 0.03


def test_poncelet_time_inverts_speed():
    for alpha in (1.0, 1.0 + 1e-12, 1.5, 2.0, 2.5):
        t = np.linspace(0, 1e-6, 7)
        v = poncelet_speed(t, 0.0, V0, alpha, 1e5 * V0 ** (2 - alpha))
        m_over_f = 1.0 / (1e5 * V0 ** (2 - alpha))
        assert np.allclose(poncelet_time(v, V0, alpha, m_over_f), t, atol=1e-15)


def test_law_is_stable_near_alpha_one():
    # no cancellation: alpha = 1 +- 1e-9 agrees with the exponential to ~1e-9 relative
    t = np.linspace(0, 2e-6, 50)
    k = 1e6  # 1/s
    exact = V0 * np.exp(-k * t)
    for alpha in (1.0 - 1e-9, 1.0 + 1e-9, 1.0 - 1e-13):
        v = poncelet_speed(t, 0.0, V0, alpha, k * V0 ** (1 - alpha))
        assert np.allclose(v, exact, rtol=1e-7, atol=0)
    # alpha < 1 stops in finite time: zero afterwards, no NaN
    v = poncelet_speed(np.linspace(0, 1e-4, 11), 0.0, V0, 0.5, 1e6)
    assert np.all(np.isfinite(v)) and v[-1] == 0.0


def jumpy_series(seed, tail, m_over_f2=4e-6, v_a=0.15 * V0, spacing_R=0.25, kick=0.03, t_end=3e-6, n=3001):
    """A staircase v(t) like the one of a projectile hitting discrete grains, with an adhesion tail.

    The underlying motion is the alpha = 2 law (m_p/f = ``m_over_f2``) from V0 down to ``v_a``
    (at t_a), then either ``"creep"`` (an alpha = 2 law 5x weaker: the speed decays more slowly
    than the extrapolated law) or ``"grip"`` (constant deceleration, twice the law's at t_a, to
    rest). Collisions happen at depths a Poisson process apart (mean ``spacing_R`` R); between two
    collisions the speed is constant, equal to the mean speed of the underlying motion over the
    interval (so z stays on it at the collisions), times a random kick exp(``kick`` N(0, 1)).
    With these defaults a step is Delta ln v ~ 0.25 R / 5.3 R ~ 5 % plus 3 % kicks, ~40 steps in
    the ballistic phase -- like the demo run (steps of 5-10 %, ~10 R of ballistic depth).
    """
    k = 1.0 / m_over_f2
    t = np.linspace(0.0, t_end, n)
    t_a = (1.0 / v_a - 1.0 / V0) / k
    law = poncelet_speed(t, 0.0, V0, 2.0, k)
    if tail == "creep":
        after = poncelet_speed(t, t_a, v_a, 2.0, k / 5.0)
    else:
        after = np.maximum(v_a - 2.0 * k * v_a**2 * (t - t_a), 0.0)
    vt = np.where(t < t_a, law, after)
    xt = np.concatenate([[0.0], np.cumsum(0.5 * (vt[1:] + vt[:-1]) * np.diff(t))])
    rng = np.random.default_rng(seed)
    xk = np.cumsum(rng.exponential(spacing_R * R, size=int(3 * xt[-1] / (spacing_R * R)) + 10))
    tk = np.interp(xk[xk < xt[-1]], xt, t)
    edges = np.concatenate([[0.0], tk, [t_end]])
    level = np.diff(np.interp(edges, t, xt)) / np.diff(edges) * np.exp(kick * rng.standard_normal(len(edges) - 1))
    v = level[np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(level) - 1)]
    z = Z_S - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return t, z, v, t_a


@pytest.mark.parametrize("tail", ["creep", "grip"])
def test_jumpy_staircase_window_fit_and_onset(tail, tmp_path):
    """Stepwise collisions and an adhesion tail: the window ends at the change of regime, alpha = 2.

    Tolerances (from 40 seeds of this generator, seeds 0-3 used here, not picked): the window end
    is 0.98-1.41 t_a (the tail must build up a 10 % departure of the smoothed data first, and the
    departure needs 4 grain crossings to count); alpha is 1.82-2.29 (median 2.09 creep, 1.96 grip,
    scatter 0.07; the tail admitted before the departure biases it by < 0.1), so |alpha - 2| < 0.3
    is about 4 x the scatter; the reported error is 0.03-0.17, comparable to the scatter -- an
    uncorrected curve_fit error would be ~10x smaller; m_p/f within 0.89-1.22 of 4 um.
    """
    for seed in range(4):
        t, z, v, t_a = jumpy_series(seed, tail)
        s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
        r = s.results()
        assert r["window_t_start"] == 0.0
        assert r["window_end_rule"] in ("departure", "stop")
        assert 0.9 * t_a < r["window_t_end"] < 1.5 * t_a
        assert abs(r["poncelet_alpha"] - 2.0) < 0.3
        assert 0.02 < r["poncelet_alpha_err"] < 0.25
        assert r["poncelet_residual_corr_samples"] > 3  # the staircase is correlated
        assert abs(r["m_over_f"] / 4e-6 - 1.0) < 0.3
        assert r["linear_r2"] > 0.9
        # the onset: creep stays above the extrapolated law, grip below
        assert r["adhesion_onset_side"] == ("above" if tail == "creep" else "below")
        assert 0.9 * t_a < r["adhesion_onset_t"] < 1.5 * t_a
    p = save(s.figure(), tmp_path / "stopping_jumpy.png")
    assert (tmp_path / "stopping_jumpy.png").stat().st_size > 10_000 and p.endswith(".png")


def test_whole_decade_fit_would_absorb_the_tail():
    # why the window is grown and not the whole decade of speed: on the creep series the
    # explicit window down to 0.1 v0 includes the tail, and alpha comes out far from 2
    t, z, v, t_a = jumpy_series(0, "creep")
    t_dec = t[np.flatnonzero(v < 0.1 * V0)[0] - 1] if np.any(v < 0.1 * V0) else t[-1]
    whole = Stopping(M_P, R, R_P, Z_S, window=(0.0, t_dec)).compute(t, z, v).results()
    grown = Stopping(M_P, R, R_P, Z_S).compute(t, z, v).results()
    assert whole["window_end_rule"] == "explicit"
    assert abs(grown["poncelet_alpha"] - 2.0) < 0.3 < abs(whole["poncelet_alpha"] - 2.0)


def test_window_start_contact():
    # "contact": the leading point reaches the surface (centre at z_surface + R_p)
    t = np.linspace(0, 20e-6, 2001)
    t_hit = 1e-6
    v = np.where(t < t_hit, V0, poncelet_speed(t, t_hit, V0, 2.0, 1 / 4e-6))
    z = Z_S + V0 * t_hit - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    r = Stopping(M_P, R, R_P, Z_S, window_start="contact").compute(t, z, v).results()
    assert r["window_t_start"] == pytest.approx(t_hit - R_P / V0, abs=2e-8)
    assert r["window_depth_start_R"] == pytest.approx(-3.0, abs=0.4)  # one sample is 0.39 R


def stop_series(t_stop=10e-6, creep=False):
    """Ballistic phase, then a constant (adhesive) deceleration to rest, then rest or creep."""
    t = np.linspace(0.0, 30e-6, 3001)
    vb = poncelet_speed(t, 0.0, V0, 2.0, 1 / 4e-6)
    t1 = 3e-6
    v1 = float(np.interp(t1, t, vb))
    decel = v1 / (t_stop - t1)
    v = np.where(t < t1, vb, np.maximum(v1 - decel * (t - t1), 0.0))
    if creep:  # creep at 0.05 m/s: energy slightly above E_th = 1e-16 J (v_th = 0.045 m/s)
        v = np.maximum(v, 0.05)
    z = Z_S - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return t, z, v


def test_stop_by_energy_and_depths():
    t, z, v = stop_series()
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
    r = s.results()
    assert r["stopped"] is True
    assert r["stop_criterion"] == "E_th"
    v_th = math.sqrt(2e-16 / M_P)
    assert r["v_th"] == pytest.approx(v_th)
    # v reaches v_th on the linear ramp v1 - decel (t - t1), v1 = v(3 us), decel = v1 / 7 us
    v1 = V0 / (1 + V0 * 3e-6 / 4e-6)
    t_expect = 3e-6 + (v1 - v_th) / (v1 / 7e-6)
    assert r["t_stop"] == pytest.approx(t_expect, abs=0.02e-6)
    d = (Z_S - np.interp(r["t_stop"], t, z)) / R
    assert r["penetration_depth_R"] == pytest.approx(d, rel=1e-6)
    assert r["penetration_depth_tip_R"] == pytest.approx(d + 3.0, rel=1e-6)
    # the plateau comes later and is reported too
    assert r["t_stop_plateau"] is not None and r["t_stop_plateau"] >= r["t_stop"]
    assert r["depth_plateau_R"] == pytest.approx(d, abs=0.2)
    # the adhesion phase departs from the ballistic law
    assert r["adhesion_onset_t"] is not None and 3e-6 <= r["adhesion_onset_t"] < 10e-6
    assert r["window_t_end"] <= r["adhesion_onset_t"]
    # ballistic prediction (m/f) ln(v0/v_th) is deeper than the real depth
    assert r["ballistic_depth_R"] == pytest.approx(4e-6 * math.log(V0 / v_th) / R, rel=0.03)
    assert 0 < r["depth_ratio_real_over_ballistic"] < 1


def test_stop_by_plateau_when_energy_hovers():
    t, z, v = stop_series(creep=True)
    # creeping at 0.05 m/s moves 0.1 um = 0.13 R per 2 us: a plateau for 0.2 R / 2 us
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
    r = s.results()
    assert r["stopped"] and r["stop_criterion"] == "plateau"
    assert r["t_stop_eth"] is None and "E_th" in s.reasons["t_stop_eth"]
    # the creep starts at ~9.7 us; the plateau is recorded at the end of the quiet 2 us window
    assert 10e-6 < r["t_stop"] < 12.5e-6
    assert r["penetration_depth_R"] < r["depth_final_R"]
    # a stricter plateau never triggers: never stopped, None with reasons
    s2 = Stopping(M_P, R, R_P, Z_S, plateau_depth_R=0.05).compute(t, z, v)
    r2 = s2.results()
    assert r2["stopped"] is False
    for k in ("t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R"):
        assert r2[k] is None
        assert "never stopped" in s2.reasons[k]
    assert r2["depth_final_R"] > 0


def test_never_stopped_and_figure(tmp_path):
    t, z, v = series(2.0, 1 / 4e-6, t_end=5e-6, n=500)
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
    r = s.results()
    assert r["stopped"] is False and r["t_stop"] is None and "never stopped" in s.reasons["t_stop"]
    assert r["depth_ratio_real_over_ballistic"] is None
    assert r["poncelet_alpha"] == pytest.approx(2.0, abs=0.05)
    p = save(s.figure(), tmp_path / "stopping.png")
    assert (tmp_path / "stopping.png").stat().st_size > 10_000 and p.endswith(".png")


def test_window_start_after_surface_and_not_computed():
    # free flight above the surface first: the window starts when the centre crosses z_surface
    t = np.linspace(0, 20e-6, 2001)
    t_hit = 1e-6
    v = np.where(t < t_hit, V0, poncelet_speed(t, t_hit, V0, 2.0, 1 / 4e-6))
    z = Z_S + V0 * t_hit - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z, v)
    assert s.results()["window_t_start"] == pytest.approx(t_hit, abs=2e-8)
    assert s.results()["poncelet_alpha"] == pytest.approx(2.0, abs=0.01)
    with pytest.raises(NotComputedError):
        Stopping(M_P, R, R_P, Z_S).t_stop
    # a projectile that never reaches the surface: no fit, with a reason
    s = Stopping(M_P, R, R_P, Z_S).compute(t, z + 50 * R, v)
    assert s.results()["poncelet_alpha"] is None and "window" in s.reasons["poncelet_alpha"]


def test_constant_force_is_alpha_zero():
    """A constant resisting force (alpha = 0: v falls linearly) lies inside the fit range."""
    t = np.linspace(0, 10e-6, 2001)
    v = V0 * (1.0 - t / 12e-6)
    z = Z_S - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    r = Stopping(M_P, R, R_P, Z_S, window=(0.0, 8e-6)).compute(t, z, v).results()
    assert r["poncelet_alpha"] == pytest.approx(0.0, abs=0.01)
    assert r["poncelet_f"] == pytest.approx(M_P * V0 / 12e-6, rel=0.01)


def test_fit_on_the_alpha_bound_is_refused():
    """A deceleration that grows as the speed falls faster than any |v|^alpha with
    alpha >= -2 (v = v0 (1 - (t/T)^6)) is no drag law: no alpha, with a reason."""
    t = np.linspace(0, 10e-6, 2001)
    v = V0 * (1.0 - (t / 11e-6) ** 6)
    z = Z_S - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    s = Stopping(M_P, R, R_P, Z_S, window=(0.0, 10e-6)).compute(t, z, v)
    assert s.results()["poncelet_alpha"] is None
    assert "bound" in s.reasons["poncelet_alpha"]


def test_study_fits():
    v = np.array([5.0, 10.0, 20.0, 30.0])
    D = 3.0 + 2.0 * np.log(v)
    out = fit_depth_log_speed(v, D)
    assert out["slope"] == pytest.approx(2.0) and out["intercept"] == pytest.approx(3.0)
    phi = np.array([0.191, 0.228, 0.267, 0.307, 0.347])
    out = fit_depth_inverse_phi(phi, 5.0 / phi)
    assert out["c"] == pytest.approx(5.0) and out["p"] == pytest.approx(1.0)
    assert fit_depth_log_speed([1, 2], [1, 2])["slope"] is None
