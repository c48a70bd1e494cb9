"""The creep-stage analysis on synthetic stops with known stages.

The projectile's speed relative to the target is built with a known ln s(t):
a fast stage, then the adhesion stage (decay rate k1), then from a known break
the creep (k2); its lab-frame height follows from momentum conservation of a
free target of mass M, integrated here by the trapezoid rule.  The analysis
must find the break, the speed there and both rates, and the depth gained.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.analysis.creep import Creep, relative_height
from granmech.material import ParameterError

R = 0.76e-6
M_P = 27 * 4.0 / 3.0 * math.pi * R**3 * 2000.0      # a 3 R projectile of density 2000 kg/m^3
M_T = 50_000 / 27 * M_P                              # 50,000 grains
V0 = 30.0
T0, TB = 4e-6, 7e-6                                  # adhesion onset, creep onset [s]
S0, K1, K2 = 2.0, 1.0 / 1e-6, 1.0 / 20e-6            # speed at T0 [m/s], decay rates [1/s]:
#                                                      2 -> 0.1 m/s in the adhesion stage, 0.1 -> 0.04 creeping
Z_SURF = 100 * R


def _stop(k2=K2, t_end=25e-6, dt=2e-9, jitter_R=0.0, seed=0):
    """t, lab z of the projectile, the relative downward speed s(t) and the relative height."""
    t = np.arange(0.0, t_end, dt)
    k0 = math.log(V0 / S0) / T0
    ln_s = np.where(t < T0, math.log(V0) - k0 * t,
                    np.where(t < TB, math.log(S0) - K1 * (t - T0),
                             math.log(S0) - K1 * (TB - T0) - k2 * (t - TB)))
    s = np.exp(ln_s)
    v_rel = -s
    v_p = (v_rel + M_P * (-V0) / M_T) / (1.0 + M_P / M_T)   # from m_p v_p + M V = m_p v0
    z = Z_SURF + 3 * R + np.concatenate([[0.0], np.cumsum(0.5 * (v_p[1:] + v_p[:-1]) * dt)])
    h = Z_SURF + np.concatenate([[0.0], np.cumsum(0.5 * (v_rel[1:] + v_rel[:-1]) * dt)])
    if jitter_R:
        z = z + jitter_R * R * np.random.default_rng(seed).standard_normal(len(z))
    return t, z, s, h


def test_relative_height_is_the_motion_against_the_target():
    t, z, _, h = _stop()
    rel = relative_height(t, z, -V0, M_P, M_T)
    dev = (rel - rel[0]) - (h - h[0])
    assert np.max(np.abs(dev)) < 1e-6 * R


@pytest.mark.parametrize("jitter_R", [0.0, 0.003])
def test_finds_the_known_creep_stage(jitter_R):
    t, z, s, h = _stop(jitter_R=jitter_R)
    c = Creep(M_P, R, Z_SURF, target_mass=M_T).compute(t, z, -V0, t_start=T0)
    r = c.results()
    assert r["creep_frame"] == "target centre of mass"
    assert r["creep_onset_t"] == pytest.approx(TB, abs=0.15e-6)
    s_b = S0 * math.exp(-K1 * (TB - T0))
    assert r["creep_onset_v"] == pytest.approx(s_b, rel=0.03)
    assert r["creep_efold_before"] == pytest.approx(1 / K1, rel=0.1)
    assert r["creep_efold_after"] == pytest.approx(1 / K2, rel=0.1)
    gain = (np.interp(r["creep_onset_t"], t, h) - h[-1]) / R     # exact, from the known relative motion
    assert r["creep_depth_gain_R"] == pytest.approx(gain, abs=0.02 + 0.05 * jitter_R / 0.003)
    assert r["creep_duration"] == pytest.approx(t[-1] - r["creep_onset_t"])
    depth = (Z_SURF - np.interp(r["creep_onset_t"], t, z)) / R
    assert r["creep_onset_depth_R"] == pytest.approx(depth)


def test_lab_frame_sees_the_target_drift():
    """Without the target's mass the creep speed includes the target's drift
    m_p (v0 - v_p)/M, comparable to the creep speed itself here."""
    t, z, _, _ = _stop()
    lab = Creep(M_P, R, Z_SURF).compute(t, z, -V0, t_start=T0).results()
    com = Creep(M_P, R, Z_SURF, target_mass=M_T).compute(t, z, -V0, t_start=T0).results()
    assert lab["creep_frame"] == "lab"
    drift = M_P * V0 / (M_T + M_P)
    assert lab["creep_onset_v"] - com["creep_onset_v"] == pytest.approx(drift, rel=0.15)


def test_no_creep_when_the_decay_does_not_slow():
    t, z, _, _ = _stop(k2=K1)
    c = Creep(M_P, R, Z_SURF, target_mass=M_T).compute(t, z, -V0, t_start=T0)
    assert c.onset_t is None
    assert "no creep stage" in c.reasons["creep_onset_t"]


def test_no_range_without_an_adhesion_onset():
    t, z, _, _ = _stop()
    c = Creep(M_P, R, Z_SURF).compute(t, z, -V0, t_start=None)
    assert c.onset_v is None and "adhesion onset" in c.reasons["creep_onset_v"]


@pytest.mark.parametrize("kw, unit", [({"smooth": -1e-6}, "in s"), ({"target_mass": 0.0}, "in kg"),
                                      ({"min_ratio": 1.0}, "> 1")])
def test_bad_parameters_refused(kw, unit):
    with pytest.raises(ParameterError, match=unit):
        Creep(M_P, R, Z_SURF, **kw)


def test_figure_draws_the_fit_and_the_onset(tmp_path):
    from granmech.analysis.figures import save

    t, z, _, _ = _stop()
    c = Creep(M_P, R, Z_SURF, target_mass=M_T).compute(t, z, -V0, t_start=T0)
    ax = c.figure().axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "two-line fit of ln s" in labels and any(lab.startswith("creep onset") for lab in labels)
    assert (tmp_path / save(c.figure(), tmp_path / "creep.png")).stat().st_size > 10_000
    empty = Creep(M_P, R, Z_SURF).compute(t, z, -V0, t_start=None).figure()
    assert empty.axes[0].texts                      # says why there is nothing to draw
