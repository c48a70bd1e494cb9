"""analyze_arrays on a synthetic impact with planted answers; figures; None with reasons."""

import json
import math

import numpy as np
import pytest

from granmech.analysis import SUMMARY_KEYS, analyze_arrays
from granmech.analysis.drag import poncelet_speed
from granmech.analysis.synthetic import carve, random_packing

R = 0.76e-6
M = 3.6776e-15
M_P = 27 * M
R_P = 3 * R
L = 32 * R
ZS = 32 * R
V0 = 10.0
AXIS = (L / 2, L / 2)


@pytest.fixture(scope="module")
def impact():
    x = random_packing(L, L, ZS, 0.3, R, seed=2)
    n = len(x)
    ids = np.arange(1, n + 2)
    types = np.append(np.ones(n, int), 2)
    radius = np.append(np.full(n, R), R_P)
    mass = np.append(np.full(n, M), M_P)
    x0 = np.vstack([x, [[AXIS[0], AXIS[1], ZS + 3.5 * R]]])
    v0 = np.zeros((n + 1, 3))
    v0[-1, 2] = -V0
    first = {"x": x0, "v": v0, "radius": radius, "ids": ids, "types": types, "mass": mass}
    # final: a hole of radius 4 R and depth 12 R, the projectile at its bottom, 20 of the
    # removed grains flying up in 10 dimers, the others falling back (not ejected)
    hole = np.flatnonzero(carve(x, AXIS, ZS, "cylinder", 8 * R, 12 * R, L, L))
    xf = x0.copy()
    vf = np.zeros_like(v0)
    xf[-1] = [AXIS[0], AXIS[1], ZS - 9 * R]
    for k, i in enumerate(hole):
        pair, member = divmod(k, 2)
        if pair < 10:
            xf[i] = [3 * R + 5 * (pair % 5) * R + member * 1.99 * R, (5 + 7 * (pair // 5)) * R, ZS + 20 * R]
            vf[i] = [0.3, 0.0, 1.0 + 0.1 * pair]
        else:
            xf[i] = [3 * R + 2.5 * (k % 10) * R, 25 * R, ZS + 30 * R + 2.5 * R * (k // 10)]
            vf[i] = [0.0, 0.0, -0.5]
    last = {"x": xf, "v": vf, "radius": radius, "ids": ids, "types": types, "mass": mass}
    # projectile series: free flight, Poncelet drag, then adhesive stop at 9 R
    t = np.linspace(0, 12e-6, 2401)
    t_hit = 3.5 * R / V0
    vb = np.where(t < t_hit, V0, poncelet_speed(t, t_hit, V0, 2.0, 1 / (3 * R)))
    zb = ZS + 3.5 * R - np.concatenate([[0.0], np.cumsum(0.5 * (vb[1:] + vb[:-1]) * np.diff(t))])
    i1 = int(np.searchsorted(-zb, -(ZS - 7 * R)))
    v1, t1 = vb[i1], t[i1]
    decel = v1**2 / (2 * 2 * R)  # the last 2 R at constant deceleration
    v = np.where(t < t1, vb, np.maximum(v1 - decel * (t - t1), 0.0))
    z = ZS + 3.5 * R - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    proj = {"t": t, "z": z, "vz": -v, "ke": 0.5 * M_P * v**2, "x": np.full_like(t, AXIS[0]),
            "y": np.full_like(t, AXIS[1])}
    s = np.linspace(0, 1, 50)
    e0 = 0.5 * M_P * V0**2
    ledger = {"t": s * 12e-6, "ke_projectile": e0 * (1 - s), "ke_trans": e0 * (1 - s) + 0.1 * e0 * s,
              "ke_rot": 0.0 * s, "e_elastic": 0.05 * e0 * s, "e_adhesive": 0.15 * e0 * s,
              "w_normal": 0.4 * e0 * s, "w_slide": 0.2 * e0 * s, "w_roll": 0.07 * e0 * s, "w_twist": 0.03 * e0 * s}
    return proj, first, last, ledger


def test_summary_values_and_figures(impact, tmp_path):
    proj, first, last, ledger = impact
    out = analyze_arrays(proj, first, last, L, L, ZS, R, R_P, M_P, V0, ledger=ledger, figures_dir=tmp_path,
                         strict=True)
    json.dumps(out)  # JSON-serialisable
    for k in SUMMARY_KEYS:
        assert k in out
    assert out["stopped"] is True and out["stop_criterion"] == "E_th"
    assert out["penetration_depth_R"] == pytest.approx(9.0, abs=0.1)
    assert out["penetration_depth_tip_R"] == pytest.approx(12.0, abs=0.1)
    assert out["poncelet_alpha"] == pytest.approx(2.0, abs=0.02)
    assert out["m_over_f"] == pytest.approx(3 * R, rel=0.02)
    assert out["crater_diameter_R"] == pytest.approx(8.0, abs=1.0)
    assert out["crater_depth_R"] == pytest.approx(12.0, abs=1.0)
    assert out["ejecta_yield"] == 20
    assert out["ejecta_cluster_fraction"] == 1.0 and out["ejecta_largest_cluster"] == 2
    assert out["ejecta_max_speed_over_v0"] == pytest.approx(math.hypot(0.3, 1.9) / V0)
    assert 0 < out["ejecta_max_depth_R"] <= 12.0
    assert out["ejecta_thompson_U"] > 0 and out["ejecta_maxwell_T"] > 0
    assert out["energy_balance_residual"] == pytest.approx(0.0, abs=1e-12)
    assert out["impact_axis"] == pytest.approx(list(AXIS))
    assert len(out["figures"]) == 6
    for p in out["figures"]:
        assert (tmp_path / p.split("/")[-1]).stat().st_size > 10_000
    # the synthetic stop follows one drag law to the end: no creep stage, and the reason says so
    assert out["creep_onset_v"] is None and out["reasons"]["creep_onset_v"]
    assert all(out[k] is not None for k in SUMMARY_KEYS
               if k not in ("compaction_max", "compaction_width_R", "creep_onset_v", "creep_depth_gain_R"))
    assert set(out["reasons"]) <= {k for k, v in out.items() if v is None} | {k for k in out["reasons"]
                                                                             if k.startswith("figure_")}


def test_no_ejecta_never_stopped(impact):
    proj, first, last, _ = impact
    fast = dict(proj)
    n = len(proj["t"])
    fast["vz"] = np.full(n, -V0)
    fast["ke"] = np.full(n, 0.5 * M_P * V0**2)
    fast["z"] = ZS + 3.5 * R - V0 * proj["t"]
    quiet = dict(last)
    quiet["v"] = -np.abs(last["v"])  # everything above the surface falls back
    out = analyze_arrays(fast, first, quiet, L, L, ZS, R, R_P, M_P, V0)
    assert out["stopped"] is False
    for k in ("t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R"):
        assert out[k] is None and "never stopped" in out["reasons"][k]
    assert out["ejecta_yield"] == 0
    for k in ("ejecta_thompson_U", "ejecta_maxwell_T", "ejecta_max_speed_over_v0", "ejecta_max_depth_R",
              "ejecta_angle_peak_deg", "ejecta_cluster_fraction", "ejecta_largest_cluster"):
        assert out[k] is None and out["reasons"][k]
    assert out["energy_balance_residual"] is None
    assert out["reasons"]["energy_balance_residual"] == "no energy ledger given"
    assert out["figures"] == []


def test_failing_analysis_is_reported_not_raised(impact):
    proj, first, last, _ = impact
    broken = {k: v for k, v in last.items() if k != "v"}  # no velocities: ejecta cannot select
    out = analyze_arrays(proj, first, broken, L, L, ZS, R, R_P, M_P, V0)
    assert out["ejecta_yield"] is None and "ejecta failed" in out["reasons"]["ejecta_yield"]
    assert out["crater_depth_R"] is not None  # the others still ran
    with pytest.raises(Exception):
        analyze_arrays(proj, first, broken, L, L, ZS, R, R_P, M_P, V0, strict=True)
