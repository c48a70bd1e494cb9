"""The public Python API (``import granmech as gm``): the README's session, targets
saved and loaded, impacts from a Target or a file, custom bodies, the examples."""

from __future__ import annotations

import math
import re
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

import granmech as gm
from granmech.io import load_target
from granmech.state import ARRAY_FIELDS

REPO = Path(__file__).resolve().parent.parent
MAT = gm.Material()
R = MAT.radius


def readme_session() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split("## From Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_python_session_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = readme_session()
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    m = re.search(r"D = ([0-9.]+) R, crater diameter ([0-9.]+) R", out)
    assert m, out
    a = namespace["a"]
    assert float(m.group(1)) == pytest.approx(a["penetration_depth_R"], abs=0.005)
    assert a.stopped and a.penetration_depth_R > 0
    assert (tmp_path / "run.h5").exists() and (tmp_path / "target.h5").exists()
    assert a.figures and all(Path(p).exists() for p in a.figures)
    # the analysis object is the flat dict of `granmech analyze --json`
    from granmech.analysis.runfile import analyze_run

    ref = analyze_run(tmp_path / "run.h5")
    assert set(a.to_dict()) == set(ref)
    assert a.to_dict()["crater_diameter_R"] == ref["crater_diameter_R"]


@pytest.fixture(scope="module")
def small_target():
    return gm.build_target(MAT, phi=0.3, side_R=12, seed=4)


def test_target_save_load_round_trip(small_target, tmp_path):
    p = small_target.save(tmp_path / "t.h5")
    back = gm.Target.load(p)
    assert np.array_equal(back.positions, small_target.positions)
    assert back.box == small_target.box and back.material == small_target.material
    assert back.params == small_target.params
    # the state an impact starts from is the one stored in the file
    stored, _, _, _ = load_target(p)
    for name in ARRAY_FIELDS:
        assert np.array_equal(getattr(back.to_state(), name), getattr(stored, name)), name
    with pytest.raises(FileExistsError):
        small_target.save(p)


def test_impact_from_target_equals_impact_from_file(small_target, tmp_path):
    path = small_target.save(tmp_path / "t.h5")
    opts = dict(t_max=1e-7, frame_every=1e-7)
    a = gm.Impact(small_target, v=5.0, out=tmp_path / "a.h5", **opts)
    b = gm.Impact(path, v=5.0, out=tmp_path / "b.h5", **opts)
    a.run(), b.run()
    for name in ("x", "v", "omega"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
    assert a.result["steps"] == b.result["steps"] > 0
    # examples/compare_runs.py puts them side by side: the same numbers in both columns
    sys.path.insert(0, str(REPO / "examples"))
    try:
        ns = runpy.run_path(str(REPO / "examples" / "compare_runs.py"), run_name="example")
    finally:
        sys.path.remove(str(REPO / "examples"))
    text = ns["table"](["a", "b"], [ns["load"](str(a.out)), ns["load"](str(b.out))])
    row = next(line for line in text.splitlines() if line.startswith("| ejecta"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == cells[2], row
    # examples/crater_sensitivity.py: one row per definition, the default marked
    ns = runpy.run_path(str(REPO / "examples" / "crater_sensitivity.py"), run_name="example")
    rows = [line for line in ns["table"]([ns["measure"](str(a.out))], "a").splitlines() if line.startswith("| 0.")]
    assert len(rows) == 18 and sum("(default)" in line for line in rows) == 1
    # examples/ejecta_statistics.py: one row per run, a cell per column
    ns = runpy.run_path(str(REPO / "examples" / "ejecta_statistics.py"), run_name="example")
    line = ns["row"](str(a.out), "a")
    assert line.count("|") == len(ns["COLUMNS"]) + 3


def test_impact_options_and_errors(small_target, tmp_path):
    cfg = gm.ImpactConfig(v=3.0, random_offset_R=2.0, seed=5)
    run = gm.Impact(small_target, config=cfg, t_max=1e-7)
    assert cfg.offset_R == (0.0, 0.0), "the caller's configuration is not changed"
    assert run.config.offset_R != (0.0, 0.0) and math.hypot(*run.config.offset_R) <= 2.0
    assert run.out.parent.exists()                        # out=None: a temporary directory
    with pytest.raises(gm.ParameterError, match="m/s"):
        gm.Impact(small_target)
    with pytest.raises(gm.ParameterError, match="t_max"):
        gm.Impact(small_target, v=3.0, t_max=-1.0)
    (tmp_path / "x.h5").write_bytes(b"")
    with pytest.raises(FileExistsError, match="overwrite"):
        gm.Impact(small_target, v=3.0, out=tmp_path / "x.h5")


def test_state_from_spheres_two_grains_collide_as_collide_says():
    """Two grains built from spheres, run on the engine: the restitution is the one of
    :func:`granmech.collide.collide` (its own set-up), and momentum is conserved."""
    v = 5.0
    x = np.array([[0.0, 0.0, 0.0], [2 * R + 0.02 * R, 0.0, 0.0]])
    box = gm.Box.enclosing(x, R, margin=10 * R)
    st = gm.State.from_spheres(x, R, MAT, box, v=[[v / 2, 0, 0], [-v / 2, 0, 0]])
    sim = gm.Simulation(st, MAT)
    p0 = st.momentum().copy()
    sim.run(4000)
    k = np.argsort(sim.state.ids)
    vx = sim.state.v[k, 0]
    e = (vx[1] - vx[0]) / v
    ref = gm.collide.collide(MAT, v)["restitution"]
    assert e == pytest.approx(ref, rel=2e-3)
    assert np.allclose(sim.state.momentum(), p0, atol=1e-12 * MAT.mass(R) * v)


@pytest.mark.parametrize("bad, match", [
    (dict(x=np.zeros((2, 2))), "shape"),
    (dict(v=np.zeros((3, 3))), "m/s"),
    (dict(ids=[1, 1]), "distinct"),
    (dict(radius=-1.0), "radius"),
])
def test_state_from_spheres_refuses_bad_input(bad, match):
    args = dict(x=np.array([[0.0, 0, 0], [3 * R, 0, 0]]), radius=R)
    args.update({k: v for k, v in bad.items() if k in ("x", "radius")})
    box = gm.Box(lx=20 * R, ly=20 * R, zlo=-5 * R, zhi=5 * R)
    kw = {k: v for k, v in bad.items() if k in ("v", "ids")}
    with pytest.raises(gm.ParameterError, match=match):
        gm.State.from_spheres(args["x"], args["radius"], MAT, box, **kw)


# ------------------------------------------------------------------ examples
def run_example(name: str, argv: list[str], monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    ns = runpy.run_path(str(REPO / "examples" / name), run_name="example")
    return ns["main"](argv)


def test_example_impact(monkeypatch, tmp_path, capsys):
    res = run_example("impact.py", ["--side", "12", "--v", "5", "--t-max", "3e-7", "-o", "out"],
                      monkeypatch, tmp_path)
    assert (tmp_path / "out" / "analysis.json").exists() and res.figures
    assert "penetration_depth_R" in capsys.readouterr().out


def test_example_small_sweep(monkeypatch, tmp_path, capsys):
    table = run_example("small_sweep.py", ["--side", "12", "--t-max", "2e-7", "-o", "sw"], monkeypatch, tmp_path)
    assert len(table) == 4 and set(table["status"]) == {"ran"}
    assert (tmp_path / "sw" / "results.csv").exists()
    # examples/friction_summary.py reads any sweep directory
    monkeypatch.syspath_prepend(str(REPO / "examples"))
    ns = runpy.run_path(str(REPO / "examples" / "friction_summary.py"), run_name="example")
    assert ns["main"]([str(tmp_path / "sw")]) == 0
    out = capsys.readouterr().out
    assert "4 runs" in out and "dissipation split" in out


def test_example_grain_on_target(monkeypatch, tmp_path, capsys):
    sim = run_example("grain_on_target.py", ["--side", "12", "--steps", "2000", "--v", "2"], monkeypatch, tmp_path)
    out = capsys.readouterr().out
    balance = float(re.search(r"balance\s+([-+0-9.e]+)", out).group(1))
    assert abs(balance) < 1e-3
    assert sim.state.step == 2000
