"""The command line (`granmech ...`): outputs checked against the numbers of docs/model.md §1 and closed forms.

Everything goes through ``typer.testing.CliRunner`` on :data:`granmech.cli.app`,
except one call of the installed ``granmech`` script (the entry point).  The
LAMMPS dump is parsed here by a small reader of our own, not by granmech.io.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.special import beta
from typer.testing import CliRunner

from granmech.cli import app

# docs/model.md §1 (silica defaults)
R = 0.76e-6
RHO = 2000.0
Y = 54e9
NU = 0.17
GAMMA = 0.05
M_GRAIN = RHO * 4.0 / 3.0 * math.pi * R**3
R_RED = R / 2
M_RED = Y / (2.0 * (1.0 - NU**2))
F_ADH = 4.0 * math.pi * R_RED * GAMMA                                # docs/model.md §2.1
DELTA_EQU = (9.0 * math.pi**2 * GAMMA**2 * R_RED / M_RED**2) ** (1 / 3)  # docs/model.md §2.1


def hertz_time(v, mu=M_GRAIN / 2, rred=R_RED, M=M_RED):
    """t_c = 2 (15/16)^(2/5) (2/5) B(2/5, 1/2) (mu^2 / (R_red M^2 v))^(1/5) = 2.868 (...)^(1/5)."""
    c = 2.0 * (15.0 / 16.0) ** 0.4 * 0.4 * beta(0.4, 0.5)
    return c * (mu**2 / (rred * M**2 * v)) ** 0.2


runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def out_json(r):
    assert r.exit_code == 0, (r.output, r.exception)
    return json.loads(r.stdout)


# -------------------------------------------------------------------------
# materials
# -------------------------------------------------------------------------
def test_materials_json_spec_numbers():
    d = out_json(invoke("materials", "--json"))
    # the numbers printed in docs/model.md §1 (4-5 significant digits)
    assert d["f_adh"] == pytest.approx(2.3876e-7, rel=5e-5, abs=0)
    assert d["delta_equ"] == pytest.approx(4.779e-10, rel=5e-4, abs=0)
    assert d["E_break"] == pytest.approx(1.141e-16, rel=5e-4, abs=0)
    assert d["grain_mass"] == pytest.approx(3.6776e-15, rel=5e-5, abs=0)
    # and the closed forms, tightly
    assert d["f_adh"] == pytest.approx(F_ADH, rel=1e-12, abs=0)
    assert d["delta_equ"] == pytest.approx(DELTA_EQU, rel=1e-12, abs=0)
    assert d["E_break"] == pytest.approx(F_ADH * DELTA_EQU, rel=1e-12, abs=0)
    assert d["grain_mass"] == pytest.approx(M_GRAIN, rel=1e-12, abs=0)
    assert d["reduced_modulus"] == pytest.approx(M_RED, rel=1e-12, abs=0)
    assert d["shear_modulus"] == pytest.approx(Y / (2 * (1 + NU)), rel=1e-12, abs=0)
    for k, val in (("radius", R), ("density", RHO), ("youngs_modulus", Y), ("poisson_ratio", NU),
                   ("gamma", GAMMA), ("xi", 2e-10), ("A", 3e-10)):
        assert d[k] == val, k
    # the default step resolves a 30 m/s collision (docs/model.md §2.5) with many steps
    assert "dt_default" in d
    assert 0 < d["dt_default"] <= hertz_time(30.0) / 20 * (1 + 1e-9)
    assert d["hertz_time_1mps"] == pytest.approx(hertz_time(1.0), rel=1e-4, abs=0)


def test_materials_hertz_time_exact():
    d = out_json(invoke("materials", "--json"))
    assert d["hertz_time_1mps"] == pytest.approx(hertz_time(1.0), rel=1e-9, abs=0)


def test_materials_text_output():
    r = invoke("materials", "--gamma", "0.1")
    assert r.exit_code == 0, r.output
    assert "f_adh" in r.output and " N" in r.output and "dt =" in r.output


# -------------------------------------------------------------------------
# collide
# -------------------------------------------------------------------------
def test_collide_elastic_hertz():
    """Without adhesion and dissipation a head-on collision is elastic and lasts the Hertz time."""
    d = out_json(invoke("collide", "--v", "1", "--gamma", "0", "--A", "0", "--json"))
    assert d["stuck"] is False
    assert d["restitution"] == pytest.approx(1.0, abs=1e-3)
    assert d["contact_time"] == pytest.approx(hertz_time(1.0), rel=1e-2)
    # maximum overlap: mu v^2 / 2 = (8/15) M sqrt(R_red) delta_m^(5/2)
    dm = (15 * (M_GRAIN / 2) * 1.0**2 / (16 * M_RED * math.sqrt(R_RED))) ** 0.4
    assert d["max_overlap"] == pytest.approx(dm, rel=1e-2)


def test_collide_sticking_and_bouncing():
    # 0.01 m/s: kinetic energy mu v^2/2 = 9e-20 J, a thousandth of E_break: the pair sticks
    slow = out_json(invoke("collide", "--v", "0.01", "--json"))
    assert 0.5 * (M_GRAIN / 2) * 0.01**2 < 1e-3 * F_ADH * DELTA_EQU
    assert slow["stuck"] is True
    # 10 m/s: ~1e5 E_break: it bounces
    fast = out_json(invoke("collide", "--v", "10", "--json"))
    assert fast["stuck"] is False
    assert 0 < fast["restitution"] < 1


def test_collide_requires_v():
    r = invoke("collide", "--json")
    assert r.exit_code == 2
    assert "--v" in r.output


# -------------------------------------------------------------------------
# target, info, export
# -------------------------------------------------------------------------
SIDE = 14
PHI = 0.25


@pytest.fixture(scope="module")
def tdir(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def target(tdir):
    path = tdir / "t.h5"
    r = invoke("target", "--phi", PHI, "--side", SIDE, "-o", path, "-q")
    assert r.exit_code == 0, (r.output, r.exception)
    assert path.exists()
    return path


def test_target_and_info(target):
    d = out_json(invoke("info", target, "--json"))
    n_expected = round(PHI * SIDE**3 / (4.0 / 3.0 * math.pi))   # N = phi L^2 Lz / V_grain, Lz = L here (docs/model.md §3)
    assert d["n_grains"] == n_expected
    phi_achieved = n_expected * 4.0 / 3.0 * math.pi / SIDE**3
    assert d["filling_factor"] == pytest.approx(phi_achieved, rel=1e-9)
    assert d["filling_factor"] == pytest.approx(PHI, rel=5e-3)
    assert d["side"] == SIDE
    assert d["kind"] == "target"
    # contacts at 2R - delta_equ, no deeper (docs/model.md §3, step 4)
    assert 0 <= d["max_overlap"] <= DELTA_EQU * (1 + 1e-9)
    # a tree: every grain but the first brings one contact (docs/model.md §3)
    assert d["mean_coordination"] == pytest.approx(2 * (n_expected - 1) / n_expected, rel=1e-12)
    assert isinstance(d["n_blocked"], int) and 0 <= d["n_blocked"] < n_expected


def test_info_text(target):
    r = invoke("info", target)
    assert r.exit_code == 0
    assert "n_grains" in r.output and "filling_factor" in r.output


def test_target_existing_output_needs_overwrite(target):
    before = target.read_bytes()
    r = invoke("target", "--phi", PHI, "--side", SIDE, "-o", target, "-q")
    assert r.exit_code == 2
    assert "--overwrite" in r.output
    assert target.read_bytes() == before


@pytest.mark.parametrize("phi", ["0.9", "0", "-0.1", "nan"])
def test_target_bad_phi(tdir, phi):
    out = tdir / f"bad_{phi}.h5"
    r = invoke("target", "--phi", phi, "--side", SIDE, "-o", out, "-q")
    assert r.exit_code == 2
    assert "phi" in r.output
    assert not out.exists()


def parse_dump(path):
    """A minimal reader of a one-frame LAMMPS text dump (independent of granmech.io)."""
    lines = path.read_text().splitlines()
    assert lines[0] == "ITEM: TIMESTEP"
    int(lines[1])
    assert lines[2] == "ITEM: NUMBER OF ATOMS"
    n = int(lines[3])
    box_header = lines[4]
    bounds = np.array([[float(t) for t in lines[5 + k].split()] for k in range(3)])
    assert lines[8].startswith("ITEM: ATOMS ")
    cols = lines[8].split()[2:]
    rows = [ln.split() for ln in lines[9:9 + n]]
    assert len(rows) == n and all(len(r) == len(cols) for r in rows)
    assert len(lines) == 9 + n
    data = {c: np.array([float(r[i]) for r in rows]) for i, c in enumerate(cols)}
    return box_header, bounds, cols, data


def test_export_lammps_dump_independent_parse(target, tdir):
    dump = tdir / "t.dump"
    r = invoke("export", target, "--format", "lammps-dump", "-o", dump)
    assert r.exit_code == 0, r.output
    header, bounds, cols, d = parse_dump(dump)
    assert header == "ITEM: BOX BOUNDS pp pp ff"
    assert cols == "id type radius x y z vx vy vz omegax omegay omegaz".split()
    L = SIDE * R
    n = len(d["id"])
    assert n == round(PHI * SIDE**3 / (4.0 / 3.0 * math.pi))
    np.testing.assert_allclose(bounds[0], [0, L], rtol=1e-12)
    np.testing.assert_allclose(bounds[1], [0, L], rtol=1e-12)
    assert sorted(d["id"].astype(int)) == sorted(set(d["id"].astype(int)))
    np.testing.assert_array_equal(d["radius"], np.full(n, R))
    for c in ("vx", "vy", "vz", "omegax", "omegay", "omegaz"):
        np.testing.assert_array_equal(d[c], 0.0)   # a target at rest
    x = np.stack([d["x"], d["y"], d["z"]], axis=1)
    assert np.all((x[:, :2] >= 0) & (x[:, :2] < L)), "x, y must be wrapped into the periodic box"
    # centres in [R, L - R] in z (docs/model.md §3)
    assert np.all(x[:, 2] >= R * (1 - 1e-12)) and np.all(x[:, 2] <= (L - R) * (1 + 1e-12))
    # no pair closer than the equilibrium contact distance (periodic in x and y only)
    tree = cKDTree(x, boxsize=[L, L, 10 * L])
    dmin_allowed = 2 * R - DELTA_EQU - 1e-12
    close = tree.query_pairs(dmin_allowed)
    assert not close, f"{len(close)} pairs closer than 2R - delta_equ"
    # and the target is connected by contacts at that distance: N - 1 pairs (a tree)
    touching = tree.query_pairs(2 * R - DELTA_EQU + 1e-12)
    assert len(touching) == n - 1


def test_export_refuses_existing_output(target, tdir):
    dump = tdir / "exists.dump"
    dump.write_text("keep")
    r = invoke("export", target, "-o", dump)
    assert r.exit_code == 2
    assert dump.read_text() == "keep"


# -------------------------------------------------------------------------
# impact
# -------------------------------------------------------------------------
def test_impact_missing_v(target, tdir):
    out = tdir / "nov.h5"
    r = invoke("impact", target, "-o", out, "-q")
    assert r.exit_code == 2
    assert "--v" in r.output and "m/s" in r.output
    assert not out.exists()


def test_impact_short_json(target, tdir):
    out = tdir / "run.h5"
    r = invoke("impact", target, "--v", "5", "-o", out, "--t-max", "2e-7", "-q", "--json")
    d = out_json(r)
    assert {"stopped", "t_end"} <= set(d)
    # 0.2 us at 5 m/s is 1.3 R of travel: the projectile has barely touched the surface
    assert d["stopped"] is False
    assert d["end_reason"] == "t_max"
    assert 2e-7 * (1 - 1e-3) <= d["t_end"] < 2e-7 + 20 * 1.2e-10
    assert out.exists()


# -------------------------------------------------------------------------
# bench, version, the installed script
# -------------------------------------------------------------------------
def test_bench_json():
    d = out_json(invoke("bench", "--n", "300", "--steps", "20", "--json"))
    assert d["grain_steps_per_s"] > 0
    assert d["steps"] == 20
    assert set(d["time_split"]) == {"forces", "neighbours", "integration", "other"}
    assert all(d["kernel_seconds"][k] > 0 for k in ("forces", "kick", "list_build"))
    # the split is of the timed run itself: its parts are disjoint and cover the wall time
    ts = d["time_split"]
    assert all(v >= 0.0 for v in ts.values())
    assert abs(sum(ts.values()) - 1.0) < 1e-9
    assert 0.0 < d["stepping_s"] + d["lists_s"] <= d["wall_s"]
    assert ts["neighbours"] == pytest.approx(d["lists_s"] / d["wall_s"], rel=1e-12)
    assert d["ledger"] is True
    d = out_json(invoke("bench", "--n", "300", "--steps", "20", "--no-ledger", "--json"))
    assert d["ledger"] is False and d["grain_steps_per_s"] > 0


def test_installed_script_materials():
    exe = shutil.which("granmech")
    if exe is None:  # pragma: no cover
        pytest.skip("the granmech script is not on PATH")
    p = subprocess.run([exe, "materials", "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["f_adh"] == pytest.approx(F_ADH, rel=1e-12, abs=0)
    bad = subprocess.run([exe, "collide", "--v", "0", "--json"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "m/s" in bad.stderr
