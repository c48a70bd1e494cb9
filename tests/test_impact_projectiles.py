"""Aggregate projectiles and oblique incidence (docs/model.md §4, docs/analysis.md §7).

Expected values come from the geometry of the set-up (the path, the gap, the rotation),
from conservation of momentum (pairwise forces, no gravity, a free periodic target), from
the ledger's constant total, and from planted fragment sets; never from the code's output.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from granmech import io as gio
from granmech.aggregate import bam
from granmech.analysis.projectile import ProjectileFragments
from granmech.analysis.summary import impact_axis
from granmech.analysis._geometry import Frame
from granmech.config import ImpactConfig
from granmech.impact import (ImpactRun, add_aggregate_projectile, add_projectile, path_direction,
                             projectile_radius, projectile_rotation, setup_impact)
from granmech.material import Material, ParameterError
from granmech.state import GRAIN, PROJECTILE, PROJECTILE_GRAIN
from granmech.study import SweepSpec
from granmech.target import build_target

MAT = Material()
R = MAT.radius
SIDE_R = 16.0


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("projectiles")
    tg = build_target(MAT, 0.3, side_R=SIDE_R, seed=2)
    gio.save_target(d / "target.h5", tg.to_state(), MAT, tg.params, tg.checks)
    agg = bam(24, MAT, seed=4, migrations=2)
    agg.save(d / "agg.h5")
    return d / "target.h5", d / "agg.h5", agg


def top_of(state):
    return float(np.max(state.x[:, 2] + state.radius))


# ------------------------------------------------------------------ set-up
@pytest.mark.parametrize("angle", [0.0, 30.0, 60.0])
def test_solid_projectile_on_an_oblique_path(files, angle):
    state, _, _, _ = gio.load_target(files[0])
    gap, v = 0.5, 10.0
    full = add_projectile(state, MAT, v, offset_R=(1.0, -2.0), gap_R=gap, incidence_deg=angle)
    p = full.n - 1
    a = math.radians(angle)
    assert full.types[p] == PROJECTILE
    np.testing.assert_allclose(full.v[p], v * np.array([math.sin(a), 0.0, -math.cos(a)]), rtol=0, atol=1e-12)
    x0 = state.box.lx / 2 + 1.0 * R
    top = top_of(state)
    # the lowest point starts gap above the top and reaches the top's plane right above x0
    assert full.x[p, 2] - 3 * R == pytest.approx(top + gap * R, abs=1e-18)
    s = gap * R / math.cos(a)                             # path length to that plane
    np.testing.assert_allclose(full.x[p, :2] + s * np.array([math.sin(a), 0.0]),
                               [x0, state.box.ly / 2 - 2.0 * R], rtol=0, atol=1e-15)
    if angle == 0.0:  # the vertical set-up, exactly as its formula
        assert full.x[p, 0] == (state.box.lx / 2 + 1.0 * R) % state.box.lx and full.v[p, 0] == 0.0


def test_aggregate_projectile_placed_whole_rotated_and_moving(files):
    target, _, agg = files
    state, _, _, _ = gio.load_target(target)
    angle, v, gap = 40.0, 5.0, 0.5
    rot = projectile_rotation(7)
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-14) and np.linalg.det(rot) == pytest.approx(1.0)
    assert np.array_equal(rot, projectile_rotation(7)) and not np.allclose(rot, projectile_rotation(8))
    # an offset near the x face, so that the aggregate straddles it
    off = (SIDE_R / 2 - 1.0, 0.0)
    full = add_aggregate_projectile(state, MAT, agg, v, offset_R=off, gap_R=gap, incidence_deg=angle, rotation=rot)
    sel = full.types == PROJECTILE_GRAIN
    n0 = state.n
    assert sel.sum() == agg.n and not sel[:n0].any()
    assert np.array_equal(full.ids[sel], np.arange(state.ids.max() + 1, state.ids.max() + 1 + agg.n))
    assert np.all((full.x[sel, 0] >= 0) & (full.x[sel, 0] < state.box.lx))
    assert np.any(full.image[sel, 0] != 0), "the aggregate should straddle the x face"
    u = full.x[sel].copy()
    u[:, 0] += full.image[sel, 0] * state.box.lx
    u[:, 1] += full.image[sel, 1] * state.box.ly
    expect = (agg.positions - agg.positions.mean(axis=0)) @ rot.T
    d = u - u.mean(axis=0)
    np.testing.assert_allclose(d, expect, rtol=0, atol=1e-15)       # rigidly turned, whole
    # the radius the run uses for the tip: the outer radius, largest centre distance + R
    r_out = float(np.linalg.norm(d, axis=1).max()) + R
    assert projectile_radius(full, ImpactConfig(projectile_file="a.h5"), R) == pytest.approx(r_out, rel=1e-12)
    a = math.radians(angle)
    np.testing.assert_allclose(full.v[sel], np.tile(v * np.array([math.sin(a), 0, -math.cos(a)]), (agg.n, 1)),
                               atol=1e-12)
    assert np.all(full.omega[sel] == 0.0) and np.all(full.radius[sel] == R)
    top = top_of(state)
    lowest = float((u[:, 2] - R).min())
    assert lowest == pytest.approx(top + gap * R, abs=1e-18)
    # the path of the lowest grain's bottom reaches the top's plane right above the impact point
    low = u[np.argmin(u[:, 2])] - [0, 0, R]
    s = gap * R / math.cos(a)
    reach = low[0] + s * math.sin(a) - (u[np.argmin(u[:, 2]), 0] - u[:, 0].mean())
    assert reach == pytest.approx(state.box.lx / 2 + off[0] * R, abs=1e-15)


# ------------------------------------------------------------------ a run
@pytest.fixture(scope="module")
def agg_run(files, tmp_path_factory):
    target, aggfile, _ = files
    out = tmp_path_factory.mktemp("aggrun") / "run.h5"
    cfg = ImpactConfig(v=10.0, projectile_file=str(aggfile), incidence_deg=30.0, seed=3, t_max=1.2e-6,
                       ledger_every=200, frame_every=0.6e-6, checkpoint_every_steps=4000)
    run = setup_impact(target, cfg, out)
    s = run.state
    start = (s.x.copy(), s.v.copy(), s.mass.copy(), s.types.copy())
    res = run.run()
    return run, res, out, start, cfg


def test_aggregate_run_conserves_momentum_and_follows_the_centre_of_mass(agg_run):
    run, res, out, (x0, v0, m, types), cfg = agg_run
    sel = types == PROJECTILE_GRAIN
    M = m[sel].sum()
    p_start = (m[:, None] * v0).sum(axis=0)
    np.testing.assert_allclose(p_start, M * cfg.v * path_direction(30.0), rtol=1e-13)
    s = run.state
    p_end = (s.mass[:, None] * s.v).sum(axis=0)
    np.testing.assert_allclose(p_end, p_start, rtol=0, atol=1e-12 * np.abs(p_start).max())
    ser = run.series
    com = (m[sel, None] * x0[sel]).sum(axis=0) / M       # no grain had wrapped at the start here
    assert ser["z"][0] == pytest.approx(com[2], rel=1e-14)
    assert ser["ke"][0] == pytest.approx(0.5 * M * cfg.v ** 2, rel=1e-12)
    assert run.e_projectile0 == ser["ke"][0]
    # the series' last centre of mass is that of the projectile's grains now (unwrapped)
    now = s.types == PROJECTILE_GRAIN
    u = s.x[now].copy()
    u[:, 0] += s.image[now, 0] * s.box.lx
    u[:, 1] += s.image[now, 1] * s.box.ly
    np.testing.assert_allclose([ser["x"][-1], ser["y"][-1], ser["z"][-1]],
                               (s.mass[now, None] * u).sum(axis=0) / s.mass[now].sum(), rtol=1e-13)
    assert res["end_reason"] == "t_max"


def test_aggregate_run_ledger_closes(agg_run):
    run = agg_run[0]
    total = np.asarray(run.ledger["total"])
    assert np.max(np.abs(total - total[0])) < 1e-2 * run.e_projectile0


def test_aggregate_run_file_analysis_and_resume(agg_run, files, tmp_path):
    from granmech.analysis.runfile import analyze_run

    run, res, out, _, cfg = agg_run
    a = analyze_run(out)
    assert a["projectile_n_grains"] == 24 and a["n_grains"] == int(np.sum(run.state.types == GRAIN))
    assert 1 <= a["projectile_n_fragments"] <= 24
    assert a["projectile_phi_c_initial"] is not None
    with gio.open_run(out, kind="impact") as f:
        assert json.loads(f["target"].attrs["projectile"])["n"] == 24
    from granmech.io.info import file_info

    assert file_info(out)["n_by_type"] == {"grain": a["n_grains"], "projectile": 0, "projectile_grain": 24}
    # killed and resumed: bit for bit
    killed = tmp_path / "killed.h5"
    r2 = setup_impact(files[0], cfg, killed)
    r2.run(kill_after_steps=3000)
    r3 = ImpactRun.resume(killed)
    r3.run()
    for k in ("x", "v", "omega"):
        assert np.array_equal(getattr(r3.state, k), getattr(run.state, k)), k
    assert np.array_equal(np.asarray(r3.series["z"]), np.asarray(run.series["z"]))


# ---------------------------------------------------------------- analyses
def test_oblique_axis_where_the_lowest_point_crosses_the_surface():
    lx = ly = 100.0
    ser = {"x": [10.0], "y": [20.0], "z": [50.0], "vx": [3.0], "vy": [0.0], "vz": [-4.0]}
    first = Frame.coerce({"x": np.zeros((1, 3)), "radius": np.ones(1), "types": np.array([GRAIN])})
    # lowest point at z = 48 reaches z_surface = 40 after t = 8 / 4 = 2: x = 10 + 6
    assert impact_axis(first, ser, lx, ly, z_surface=40.0, R_p=2.0) == pytest.approx((16.0, 20.0))
    ser["vx"] = [0.0]
    assert impact_axis(first, ser, lx, ly, z_surface=40.0, R_p=2.0) == pytest.approx((10.0, 20.0))


def lattice(n, spacing, origin):
    idx = np.array([(i, j, k) for i in range(n) for j in range(n) for k in range(n)], float)
    return origin + spacing * idx


def test_projectile_fragments_on_a_planted_set():
    """A 3x3x3 projectile fragment below the surface, a 2x2x2 one rising above it, 5 monomers."""
    s = 2 * R - 0.002 * R
    zs = 0.0
    big = lattice(3, s, np.array([0.0, 0.0, -10 * R]))
    small = lattice(2, s, np.array([30 * R, 0.0, 5 * R]))
    mono = np.array([[60 * R + 10 * R * i, 40 * R, -3 * R] for i in range(5)])
    target = np.array([[0.0, 60 * R, -20 * R]])
    x = np.vstack([target, big, small, mono])
    n = len(x)
    types = np.array([GRAIN] + [PROJECTILE_GRAIN] * (n - 1))
    v = np.zeros((n, 3))
    v[1 + 27:1 + 35, 2] = 1.0                               # the small fragment rises
    frame = {"x": x, "radius": np.full(n, R), "types": types, "v": v, "ids": np.arange(1, n + 1)}
    pf = ProjectileFragments(R, zs).compute(frame, 1000 * R, 1000 * R)
    r = pf.results()
    assert r["projectile_n_grains"] == 40 and r["projectile_n_fragments"] == 7 and r["projectile_n_monomers"] == 5
    assert r["projectile_largest_fragment_fraction"] == pytest.approx(27 / 40)
    # phi_c of the 3x3x3 lattice: R_g^2 = 3 * (2/3) s^2 = 2 s^2, R_c = sqrt(10/3) s
    assert r["projectile_largest_fragment_phi_c"] == pytest.approx(27 * (R / (math.sqrt(10 / 3) * s)) ** 3)
    assert r["projectile_fraction_below_surface"] == pytest.approx(32 / 40)
    assert r["projectile_fraction_rising_above_surface"] == pytest.approx(8 / 40)
    z = x[1:, 2]
    assert r["projectile_depth_com_R"] == pytest.approx(-z.mean() / R)
    assert r["projectile_depth_max_R"] == pytest.approx(10 * R / R)
    assert pf.figure() is not None
    none = ProjectileFragments(R, zs).compute({"x": target, "radius": [R], "types": [GRAIN]}, 1.0, 1.0)
    assert none.results()["projectile_n_grains"] == 0 and "no aggregate projectile" in \
        none.reasons["projectile_n_fragments"]


# ------------------------------------------------------------- bad input
def test_bad_projectile_inputs(files, tmp_path):
    target, aggfile, _ = files
    with pytest.raises(ParameterError, match=r"incidence_deg .*deg"):
        ImpactConfig(incidence_deg=85.0)
    with pytest.raises(ParameterError, match="projectile_file must be"):
        ImpactConfig(projectile_file=3)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        setup_impact(target, ImpactConfig(v=1.0, projectile_file=str(tmp_path / "none.h5")), tmp_path / "r.h5")
    other = bam(10, Material(gamma=0.2), seed=1)
    state, _, _, _ = gio.load_target(target)
    with pytest.raises(ParameterError, match="differ from the target"):
        add_aggregate_projectile(state, MAT, other, 1.0)
    with pytest.raises(ParameterError, match="projectile_file is not a sweep parameter"):
        SweepSpec.from_dict({"fixed": {"phi": 0.3, "projectile_file": str(aggfile)}, "grid": {"v": [1.0]}}).points()


def test_cli_impact_with_an_aggregate_on_an_oblique_path(files, tmp_path):
    from typer.testing import CliRunner

    from granmech.cli import app

    target, aggfile, _ = files
    out = tmp_path / "cli.h5"
    r = CliRunner().invoke(app, ["impact", str(target), "--v", "5", "--projectile", str(aggfile), "--incidence",
                                 "30", "--seed", "2", "--t-max", "1e-7", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    cfg = gio.read_config(out)
    assert cfg["projectile_file"] == str(aggfile) and cfg["incidence_deg"] == 30.0 and cfg["seed"] == 2
    first = gio.load_run(out)["first"]
    assert int(np.sum(first.types == PROJECTILE_GRAIN)) == 24
    r = CliRunner().invoke(app, ["impact", "--resume", str(out), "--incidence", "10"])
    assert r.exit_code != 0 and "--incidence" in r.output
