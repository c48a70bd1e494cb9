"""Ejecta selection, angles, fits, clusters, pooling and tiny samples (granmech.analysis.ejecta)."""

import math

import numpy as np
import pytest

from granmech.analysis import (K_B, Ejecta, EjectaDistributions, EjectaSample, contact_clusters, fit_maxwell_lsq,
                               fit_maxwell_mle, fit_thompson_lsq, fit_thompson_mle, fit_yield_linear, log_histogram,
                               sample_maxwell_energy, sample_thompson, save, select_ejecta, thompson_cdf)

R = 0.76e-6
M = 3.6776e-15
ZS = 93 * R
L = 93 * R
V0 = 20.0


def hand_frame():
    """Grains with known positions and velocities; a projectile above the surface moving up."""
    rows = [  # (x, y, z, vx, vy, vz, type)
        (10, 10, 95, 0.0, 0.0, 2.0, 1),                                   # ejected, 0 deg
        (20, 10, 96, math.sin(math.radians(30)), 0, math.cos(math.radians(30)), 1),  # ejected, 30 deg
        (30, 10, 97, 0, 3 * math.sin(math.radians(60)), 3 * math.cos(math.radians(60)), 1),  # 60 deg
        (40, 10, 98, 1.0, 0.0, -1.0, 1),                                  # above but falling: no
        (50, 10, 90, 0.0, 0.0, 5.0, 1),                                   # below the surface: no
        (60, 10, 99, 0.0, 0.0, 4.0, 2),                                   # projectile: no
    ]
    a = np.array(rows, float)
    return {"x": a[:, :3] * R, "v": a[:, 3:6], "radius": np.where(a[:, 6] == 2, 3 * R, R),
            "ids": np.arange(1, 7) * 10, "types": a[:, 6].astype(int),
            "mass": np.where(a[:, 6] == 2, 27 * M, M)}


def test_selection_angles_energies_depths(tmp_path):
    fr = hand_frame()
    assert select_ejecta(fr, ZS).tolist() == [True, True, True, False, False, False]
    init = {"x": np.array([[10, 10, 80], [20, 10, 90], [30, 10, 92.5], [0, 0, 50], [0, 0, 60], [60, 10, 99]]) * R,
            "radius": np.full(6, R), "ids": fr["ids"][::-1].copy(), "types": np.ones(6, int)}
    init["x"] = init["x"][::-1].copy()  # same ids, stored in another order
    ej = Ejecta(ZS, R, v0=V0).compute(fr, L, L, initial=init)
    r = ej.results()
    assert r["ejecta_yield"] == 3 and ej.ejecta_yield == 3
    s = ej.sample
    assert np.allclose(np.degrees(s.angles), [0.0, 30.0, 60.0])
    assert np.allclose(s.speeds, [2.0, 1.0, 3.0])
    assert np.allclose(s.energies, 0.5 * M * np.array([4.0, 1.0, 9.0]))
    assert np.allclose(s.depths_R, [13.0, 3.0, 0.5])
    assert r["ejecta_max_depth_R"] == pytest.approx(13.0)
    assert r["ejecta_max_speed_over_v0"] == pytest.approx(3.0 / V0)
    assert r["ejecta_angle_median_deg"] == pytest.approx(30.0)
    # 3 grains: below min_fit_samples -> fits and peaks None, with reasons
    assert r["ejecta_thompson_U"] is None and "need >= 5" in ej.reasons["ejecta_thompson_U"]
    assert r["ejecta_angle_peak_deg"] is None
    assert r["ejecta_cluster_fraction"] == 0.0 and r["ejecta_largest_cluster"] == 1
    save(ej.figure(), tmp_path / "ejecta.png")
    assert (tmp_path / "ejecta.png").stat().st_size > 20_000


def test_angle_distribution_per_solid_angle():
    # isotropic emission into the upper half space: N(theta)/(2 pi sin theta) is flat (= 1/(2 pi) per sr)
    rng = np.random.default_rng(3)
    n = 20000
    cos_t = rng.random(n)
    s = EjectaSample(energies=np.ones(n), speeds=np.ones(n), speeds_over_v0=np.ones(n), angles=np.arccos(cos_t),
                     depths_R=np.zeros(n), cluster_sizes=np.ones(n, int), yields=(n,))
    d = EjectaDistributions().compute(s)
    per_sr = d._get("angle_hist")["per_sr"]
    assert np.allclose(per_sr, 1 / (2 * math.pi), rtol=0.15)
    # a cone at 45 deg peaks there in both measures
    th = np.radians(rng.normal(45.0, 4.0, 500))
    s2 = EjectaSample(energies=np.ones(500), speeds=np.ones(500), speeds_over_v0=np.ones(500), angles=th,
                      depths_R=np.zeros(500), cluster_sizes=np.ones(500, int), yields=(500,))
    r = EjectaDistributions().compute(s2).results()
    assert r["ejecta_angle_peak_deg"] == pytest.approx(45.0, abs=5.0)
    assert r["ejecta_angle_mode_deg"] == pytest.approx(45.0, abs=5.0)


def test_thompson_recovers_U():
    rng = np.random.default_rng(7)
    U = 3e-15
    E = sample_thompson(3000, U, rng)
    # the sampler follows the CDF (E/(E+U))^2
    q = np.sort(thompson_cdf(E, U))
    assert np.max(np.abs(q - (np.arange(1, len(q) + 1) - 0.5) / len(q))) < 0.03
    mle = fit_thompson_mle(E)
    assert mle["U_err"] == pytest.approx(U * math.sqrt(2 / 3000), rel=0.2)
    assert abs(mle["U"] - U) < 3 * mle["U_err"]
    lsq = fit_thompson_lsq(E)
    assert lsq["U"] == pytest.approx(U, rel=0.15)
    assert lsq["c"] == pytest.approx(2 * U, rel=0.3)  # the normalised pdf has c = 2U
    # small samples: the MLE still works (n = 10), within its (large) error
    small = fit_thompson_mle(sample_thompson(10, U, np.random.default_rng(1)))
    assert small["U"] > 0 and abs(small["U"] - U) < 3 * small["U_err"]
    assert fit_thompson_lsq(E[:10])["U"] is None


def test_maxwell_recovers_T():
    rng = np.random.default_rng(11)
    T = 2.0e8  # K
    E = sample_maxwell_energy(3000, K_B * T, rng)
    mle = fit_maxwell_mle(E)
    assert abs(mle["T"] - T) < 3 * mle["T_err"]
    assert mle["T_err"] == pytest.approx(T * math.sqrt(2 / (3 * 3000)), rel=0.05)
    lsq = fit_maxwell_lsq(E)
    assert lsq["T"] == pytest.approx(T, rel=0.1)


def cluster_frame():
    """5 monomers, 3 dimers (one across the x face), 2 trimers (one across the y face)."""
    d = 1.99 * R  # in contact (adhesive contacts sit at 2R - delta_equ)
    pts = []
    for k in range(5):
        pts.append((5 * R + 10 * k * R, 80 * R, 0))
    for k in range(2):
        p = (5 * R + 12 * k * R, 40 * R, 0)
        pts += [p, (p[0] + d, p[1], 0)]
    pts += [(0.3 * R, 20 * R, 0), (L - 1.69 * R, 20 * R, 0)]                 # dimer across x = 0
    pts += [(50 * R, 50 * R, 0), (50 * R + d, 50 * R, 0), (50 * R + 2 * d, 50 * R, 0)]
    pts += [(70 * R, 0.5 * R, 0), (70 * R, L - 1.49 * R, 0), (70 * R + d, 0.5 * R, 0)]  # across y = 0
    x = np.array([(a, b, ZS + 5 * R) for a, b, _ in pts])
    n = len(x)
    return {"x": x, "v": np.tile([0.0, 0.0, 1.0], (n, 1)), "radius": np.full(n, R),
            "ids": np.arange(1, n + 1), "types": np.ones(n, int)}


def test_clusters_planted():
    fr = cluster_frame()
    labels, sizes = contact_clusters(fr["x"], fr["radius"], L, L)
    assert sorted(sizes.tolist()) == [1] * 5 + [2] * 3 + [3] * 2
    r = Ejecta(ZS, R, v0=V0).compute(fr, L, L).results()
    assert r["ejecta_yield"] == 17
    assert r["ejecta_cluster_fraction"] == pytest.approx(12 / 17)
    assert r["ejecta_largest_cluster"] == 3
    assert r["ejecta_n_clusters"] == 5
    # grains just out of contact are monomers
    far = dict(fr)
    far["x"] = fr["x"] * 1.02
    assert contact_clusters(far["x"], far["radius"], L * 1.02, L * 1.02)[1].max() == 1


@pytest.mark.parametrize("n", [0, 1, 5])
def test_tiny_samples(n, tmp_path):
    rng = np.random.default_rng(n)
    fr = {"x": np.column_stack([rng.random(n) * L, rng.random(n) * L, ZS + 10 * R + 3 * R * np.arange(n)]),
          "v": np.column_stack([rng.normal(size=n), rng.normal(size=n), 1 + rng.random(n)]),
          "radius": np.full(n, R), "ids": np.arange(1, n + 1), "types": np.ones(n, int)}
    ej = Ejecta(ZS, R, v0=V0).compute(fr, L, L)
    r = ej.results()
    assert r["ejecta_yield"] == n
    edges, counts, dens = log_histogram(ej.sample.energies)
    assert counts.sum() == n and len(edges) == (0 if n == 0 else len(counts) + 1)
    if n == 0:
        for k in ("ejecta_thompson_U", "ejecta_maxwell_T", "ejecta_max_speed_over_v0", "ejecta_angle_peak_deg",
                  "ejecta_cluster_fraction", "ejecta_largest_cluster", "ejecta_max_depth_R"):
            assert r[k] is None and ej.reasons[k]
        assert "no ejected grains" in ej.reasons["ejecta_thompson_U"]
    elif n == 1:
        assert r["ejecta_thompson_U"] is None and r["ejecta_max_speed_over_v0"] is not None
        assert len(counts) == 1
    else:
        assert r["ejecta_thompson_U"] is not None and r["ejecta_maxwell_T"] is not None
        assert r["ejecta_thompson_U_lsq"] is None and "need >= 20" in ej.reasons["ejecta_thompson_U_lsq"]
    assert r["ejecta_max_depth_R"] is None  # no initial frame given
    save(ej.figure(), tmp_path / f"ejecta{n}.png")
    assert (tmp_path / f"ejecta{n}.png").stat().st_size > 10_000


def test_pooling_runs():
    rng = np.random.default_rng(5)
    U = 1e-15
    runs = []
    for k in range(6):  # six small runs of 40 grains each
        E = sample_thompson(40, U, rng)
        runs.append(EjectaSample(energies=E, speeds=np.sqrt(2 * E / M), speeds_over_v0=np.sqrt(2 * E / M) / V0,
                                 angles=np.full(40, 0.5), depths_R=np.full(40, 1.0 + k),
                                 cluster_sizes=np.array([1] * 36 + [2, 2]), yields=(40,)))
    pooled = EjectaSample.pooled(runs)
    assert pooled.n == 240 and pooled.n_runs == 6 and pooled.yields == (40,) * 6
    d = EjectaDistributions().compute(pooled)
    r = d.results()
    assert abs(r["ejecta_thompson_U"] - U) < 3 * r["ejecta_thompson_U_err"]
    assert r["ejecta_cluster_fraction"] == pytest.approx(24 / 240)
    assert r["ejecta_max_depth_R"] == 6.0
    back = EjectaSample.from_dict(pooled.to_dict())
    assert np.array_equal(back.energies, pooled.energies) and back.yields == pooled.yields
    assert EjectaSample.pooled([]).n == 0


def test_yield_fit():
    v = np.array([5.0, 10.0, 20.0, 30.0])
    out = fit_yield_linear(v, 3.0 * v)
    assert out["alpha"] == pytest.approx(3.0) and out["r2"] == pytest.approx(1.0)
    assert fit_yield_linear([5.0], [1.0])["alpha"] is None


# ---------------------------------------------------------------- the same statistics by other choices
def test_linear_bin_fit_and_ks_test_tell_thompson_from_maxwell():
    rng = np.random.default_rng(11)
    U = 3e-16
    E = sample_thompson(4000, U, rng)
    from granmech.analysis.ejecta import fit_thompson_lsq_linear, thompson_ks

    lin = fit_thompson_lsq_linear(E)
    assert lin["U"] == pytest.approx(U, rel=0.15)
    good = thompson_ks(E, fit_thompson_mle(E)["U"])
    assert good["p"] > 0.01 and good["D"] < 0.03
    Em = sample_maxwell_energy(4000, 2e-16, rng)
    bad = thompson_ks(Em, fit_thompson_mle(Em)["U"])
    assert bad["p"] < 1e-6
    assert fit_thompson_lsq_linear(E[:10])["U"] is None


def test_clusters_as_bodies_and_rotational_energy():
    """Six ejected pairs in contact, each moving as one, and four single grains; every grain
    spins at w.  Body energies are (1/2) M |P/M|^2 by hand; the rotational share is
    sum (1/5) m r^2 w^2 / sum ((1/2) m v^2 + (1/5) m r^2 w^2)."""
    rows, vel, spin = [], [], []
    for k in range(6):
        base = np.array([10.0 + 8 * k, 20.0, 100.0]) * R
        rows += [base, base + [2 * R * 0.999, 0.0, 0.0]]
        vel += [[0.0, 0.0, 1.0 + k]] * 2
    for k in range(4):
        rows.append(np.array([10.0 + 8 * k, 60.0, 100.0]) * R)
        vel.append([0.5, 0.0, 2.0 + k])
    n = len(rows)
    w = np.tile([1e5, 0.0, 0.0], (n, 1))
    fr = {"x": np.array(rows), "v": np.array(vel), "omega": w, "radius": np.full(n, R), "mass": np.full(n, M),
          "types": np.ones(n, int), "ids": np.arange(1, n + 1)}
    e = Ejecta(ZS, R, v0=V0).compute(fr, L, L)
    r = e.results()
    assert r["ejecta_yield"] == n and r["ejecta_body_yield"] == 10
    v = np.array(vel)
    pair_e = [0.5 * (2 * M) * float(v[2 * k] @ v[2 * k]) for k in range(6)]
    single_e = [0.5 * M * float(v[12 + k] @ v[12 + k]) for k in range(4)]
    assert r["ejecta_thompson_U_bodies"] == pytest.approx(fit_thompson_mle(pair_e + single_e)["U"], rel=1e-12)
    e_tr = 0.5 * M * np.einsum("ij,ij->i", v, v)
    e_rot = 0.2 * M * R**2 * 1e10 * np.ones(n)
    assert r["ejecta_rotational_share"] == pytest.approx(e_rot.sum() / (e_tr + e_rot).sum(), rel=1e-12)
    assert r["ejecta_thompson_U_total"] == pytest.approx(fit_thompson_mle(e_tr + e_rot)["U"], rel=1e-12)
    no_spin = Ejecta(ZS, R).compute({k: val for k, val in fr.items() if k != "omega"}, L, L)
    assert no_spin.results()["ejecta_thompson_U_total"] is None
    assert "angular" in no_spin.reasons["ejecta_thompson_U_total"]
