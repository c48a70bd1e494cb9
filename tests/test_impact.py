"""The impact experiment (docs/model.md §4): stopping, conservation, checkpoints, configuration.

All checks are physics or invariants, never the code's own earlier output:

* momentum: the forces are pairwise and there is no gravity, so the total
  momentum of projectile + grains stays m_p v0 (to round-off);
* energy: the ledger's total (kinetic + elastic + surface + dissipated) is a
  constant of the motion;
* stopping: the target is tiny (261 grains, 16 R) and floats free in z, so the
  projectile cannot come to rest in the lab frame -- it ends up moving with the
  whole target at the centre-of-mass speed u = m_p v0 / (m_p + N m) (momentum
  conservation).  The plateau criterion's threshold is therefore set from that
  drift: twice the distance u covers in one plateau window.  Once the
  projectile moves with the target it cannot change its depth by less than
  that, and as long as it is still ploughing through (speed >> u) it cannot
  trigger it either;
* resume: a run killed after a checkpoint and resumed must end bit for bit
  where the uninterrupted run ends.

Runs are short (a few us of simulated time on a few hundred grains); the
module-scoped fixtures share one target and one full impact among the tests.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

import granmech
from conftest import TIMING, assert_run_files_equal
from granmech import io as gio
from granmech.cli import app
from granmech.config import ImpactConfig
from granmech.impact import SERIES, ImpactRun, setup_impact
from granmech.engine import Simulation, SimulationError
from granmech.material import Material
from granmech.state import GRAIN, PROJECTILE
from granmech.target import build_target

# -------------------------------------------------------------------------
# the tiny target and the physics numbers of the main run
# -------------------------------------------------------------------------
SIDE_R = 16.0
PHI = 0.267
V0 = 2.0                 # m/s: deep enough to test depth, shallow enough to stop in 16 R
PLATEAU_WINDOW = 0.5e-6  # s
CK_STEPS = 15_000        # checkpoint cadence of the main run (about 3-4 checkpoints)
KILL_AFTER = 25_000      # -> killed at the checkpoint of step 30 000, before the stop (~6 us)

MAT = Material()
R = MAT.radius
M_GRAIN = MAT.density * 4.0 / 3.0 * math.pi * R**3      # docs/model.md §1
M_PROJ = MAT.density * 4.0 / 3.0 * math.pi * (3 * R)**3  # docs/model.md §4: radius 3R, mass 27 m


def tmp_files(directory: Path) -> list[str]:
    """Temporary files of the atomic writer (``.<name>.tmp-<pid>-<hex>``)."""
    return sorted(p.name for p in Path(directory).iterdir() if ".tmp-" in p.name)


@pytest.fixture(scope="module")
def target_file(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("impact_target")
    tg = build_target(MAT, PHI, side_R=SIDE_R, seed=0)
    path = d / "target.h5"
    gio.save_target(path, tg.to_state(), MAT, tg.params, tg.checks)
    return path


@pytest.fixture(scope="module")
def n_grains(target_file) -> int:
    state, _, _, _ = gio.load_target(target_file)
    return int(np.count_nonzero(state.types == GRAIN))


def main_config(n_grains: int) -> ImpactConfig:
    # centre-of-mass speed of projectile + target (momentum conservation)
    u_cm = M_PROJ * V0 / (M_PROJ + n_grains * M_GRAIN)
    plateau_R = 2.0 * u_cm * PLATEAU_WINDOW / R
    return ImpactConfig(v=V0, t_max=12e-6, plateau_depth_R=plateau_R, plateau_window=PLATEAU_WINDOW,
                        t_after_stop=0.2e-6, frame_every=2e-6, checkpoint_every_steps=CK_STEPS)


@pytest.fixture(scope="module")
def main_run(target_file, n_grains, tmp_path_factory):
    """One full impact at 2 m/s to the stop (uninterrupted)."""
    out = tmp_path_factory.mktemp("impact_main") / "run.h5"
    run = setup_impact(target_file, main_config(n_grains), out)
    result = run.run()
    return run, result, out


# =========================================================================
# 1. deceleration, stop, depth
# =========================================================================
def test_projectile_decelerates_stops_and_depth_within_target(main_run):
    run, res, out = main_run
    ser = {k: np.asarray(run.series[k]) for k in SERIES}
    t = ser["t"]
    speed = np.sqrt(ser["vx"]**2 + ser["vy"]**2 + ser["vz"]**2)
    assert speed[0] == pytest.approx(V0, rel=1e-15, abs=0)

    # ballistic window, defined from the trajectory only: from the first
    # contact (first sample whose speed differs from v0: before it the
    # projectile flies free) to the first sample below 0.3 v0
    i0 = int(np.argmax(np.abs(speed - V0) > 1e-9 * V0))
    assert i0 > 0, "the projectile starts 0.5 R above the surface: it must fly free at first"
    below = np.nonzero(speed < 0.3 * V0)[0]
    assert below.size, "the projectile never slowed below 0.3 v0"
    i1 = int(below[0])
    assert i1 > i0 + 50
    w, tw = speed[i0:i1 + 1], t[i0:i1 + 1]
    # pointwise: never more than 2 % v0 above the lowest speed so far.  (Noise:
    # grains stuck to the front and pushed ahead faster than the projectile pull it
    # along by adhesion until they break off; one grain of mass m = m_p/27 could
    # give back at most ~2 v0/27 = 7 % v0.)
    rise = w - np.minimum.accumulate(w)
    assert rise.max() < 0.02 * V0, f"speed rose by {rise.max():.3g} m/s during the ballistic phase"
    # on average (blocks of 0.25 us, ~200 steps): decreasing, up to 0.5 % v0 of noise
    blk = 0.25e-6
    nb = int((tw[-1] - tw[0]) // blk)
    assert nb >= 5
    means = np.array([w[(tw >= tw[0] + k * blk) & (tw < tw[0] + (k + 1) * blk)].mean() for k in range(nb)])
    assert np.all(np.diff(means) < 5e-3 * V0), f"block-mean speed not decreasing: {means}"
    assert means[-1] < 0.5 * means[0]

    # the run stops
    assert res["stopped"]
    assert res["stop_criterion"] in ("E_th", "plateau")
    assert res["end_reason"] == "settled after stop"
    t_stop = res["t_stop"]
    assert tw[-1] <= t_stop < 12e-6
    # the depths are measured from the original surface, the top face z = L of the
    # volume (docs/model.md §3), in R
    z_surface = SIDE_R * R
    k_stop = int(np.argmin(np.abs(t - t_stop)))
    assert t[k_stop] == t_stop
    depth = res["penetration_depth_R"]
    assert depth == pytest.approx((z_surface - ser["z"][k_stop]) / R, rel=1e-12, abs=1e-12)
    assert 0.0 < depth < SIDE_R
    assert res["penetration_depth_tip_R"] < SIDE_R
    # tip = centre + projectile radius (3 R)
    assert res["penetration_depth_tip_R"] - depth == pytest.approx(3.0, rel=0, abs=1e-12)
    if res["stop_criterion"] == "plateau":
        # the criterion as documented: depth change over one window below the threshold
        k_back = int(np.argmin(np.abs(t - (t_stop - PLATEAU_WINDOW))))
        change = abs(ser["z"][k_stop] - ser["z"][k_back]) / R
        assert change < run.config.plateau_depth_R * 1.05
    else:
        assert ser["ke"][k_stop] < run.config.E_th
    # and it goes on for t_after_stop after the stop
    assert res["t_end"] == pytest.approx(t_stop + 0.2e-6, abs=2 * run.config.sample_every * run.sim.dt)


def test_projectile_mass_and_start_position(main_run, target_file):
    """Projectile: radius 3R, mass 27 m, lowest point 0.5 R above the highest grain, centred."""
    run, _, out = main_run
    first = gio.read_frame(out, "first")
    p = np.nonzero(first.types == PROJECTILE)[0]
    assert p.size == 1
    p = int(p[0])
    assert first.radius[p] == pytest.approx(3 * R, rel=1e-14, abs=0)
    assert first.mass[p] == pytest.approx(27 * M_GRAIN, rel=1e-12, abs=0)
    g = first.types == GRAIN
    top = np.max(first.x[g, 2] + first.radius[g])
    assert first.x[p, 2] - 3 * R - top == pytest.approx(0.5 * R, rel=1e-9, abs=0)
    assert first.x[p, 0] == pytest.approx(SIDE_R * R / 2, rel=1e-12, abs=0)
    assert first.x[p, 1] == pytest.approx(SIDE_R * R / 2, rel=1e-12, abs=0)
    np.testing.assert_array_equal(first.v[p], [0.0, 0.0, -V0])


# =========================================================================
# 2. momentum
# =========================================================================
def test_momentum_of_projectile_and_grains_conserved(main_run):
    run, _, _ = main_run
    s = run.state
    P = (s.mass[:, None] * s.v).sum(axis=0)
    p0 = M_PROJ * V0
    np.testing.assert_allclose(P / p0, [0.0, 0.0, -1.0], rtol=0, atol=1e-11)
    # and the target really took up momentum (the test is not vacuous)
    g = s.types == GRAIN
    assert (s.mass[g] * s.v[g, 2]).sum() < -0.3 * p0


def test_target_drift_follows_from_the_projectile_series(main_run):
    """The creep analysis measures the projectile against the target's centre
    of mass computed from the projectile's own series (momentum conservation
    of a free target, :func:`granmech.analysis.creep.relative_height`): the
    grains' centre of mass in the stored frames moves by exactly that much."""
    from granmech.analysis.creep import relative_height
    from granmech.analysis.runfile import analyze_run

    run, _, out = main_run
    frames = [gio.read_frame(out, "first"), gio.read_frame(out, "last")]
    times = gio.frame_times(out)
    com = []
    for f in frames:
        g = f.types == GRAIN
        com.append(float((f.mass[g] * f.x[g, 2]).sum() / f.mass[g].sum()))
    M = float(frames[0].mass[frames[0].types == GRAIN].sum())
    t, z = np.asarray(run.series["t"]), np.asarray(run.series["z"])
    drift = z - relative_height(t, z, -V0, M_PROJ, M)
    predicted = np.interp(times[-1], t, drift) - np.interp(times[0], t, drift)
    assert abs(predicted) > 0.05 * R                     # the target did move
    assert com[1] - com[0] == pytest.approx(predicted, rel=1e-6)
    assert analyze_run(out)["creep_frame"] == "target centre of mass"


# =========================================================================
# 3. energy ledger
# =========================================================================
def test_energy_ledger_closes(main_run):
    run, res, out = main_run
    with gio.open_run(out, kind="impact") as f:
        total = f["ledger"]["total"][()]
        t_led = f["ledger"]["t"][()]
        e_p0 = float(f["result"].attrs["E_projectile0"])
        assert bool(f.attrs["complete"])
    assert e_p0 == pytest.approx(0.5 * M_PROJ * V0**2, rel=1e-12, abs=0)
    assert t_led[0] == 0.0 and t_led[-1] == pytest.approx(res["t_end"], rel=1e-12, abs=0)
    assert len(total) >= 10
    assert abs(total[-1] - total[0]) / e_p0 < 1e-2
    assert np.max(np.abs(total - total[0])) / e_p0 < 1e-2


# =========================================================================
# 4. kill and resume
# =========================================================================
def _state_arrays(run):
    s = run.state
    return {"x": s.x, "v": s.v, "omega": s.omega, "image": s.image, "ids": s.ids, "work": run.sim.work}


def test_kill_and_resume_in_process_bit_identical(main_run, target_file, n_grains, tmp_path):
    ref_run, ref_res, ref_out = main_run
    out = tmp_path / "killed.h5"
    run = setup_impact(target_file, main_config(n_grains), out)
    partial = run.run(kill_after_steps=KILL_AFTER)
    step_killed = run.state.step
    assert KILL_AFTER <= step_killed < KILL_AFTER + CK_STEPS + 100
    assert not partial["stopped"], "kill before the stop, so that the resumed run crosses it"
    del run
    with gio.open_run(out, kind="impact") as f:
        assert not bool(f.attrs["complete"])
        assert int(f["checkpoint"].attrs["step"]) == step_killed

    resumed = ImpactRun.resume(out)
    assert resumed.state.step == step_killed
    res = resumed.run()

    a, b = _state_arrays(resumed), _state_arrays(ref_run)
    for k in a:
        assert np.array_equal(a[k], b[k]), f"{k} differs after resume"
    assert resumed.state.step == ref_run.state.step
    assert resumed.state.time == ref_run.state.time
    for k in SERIES:
        assert np.array_equal(np.asarray(resumed.series[k]), np.asarray(ref_run.series[k])), k
    for k in resumed.ledger:
        assert np.array_equal(np.asarray(resumed.ledger[k]), np.asarray(ref_run.ledger[k])), k
    for k, val in ref_res.items():
        if k not in TIMING:
            assert res[k] == val, k
    # the files are the same in every dataset and attribute but the times of day and the timings
    assert_run_files_equal(out, ref_out)


def test_frames_after_stop_and_a_finished_run_taken_further(main_run, target_file, n_grains, tmp_path):
    """Frames at fixed times after the stop; a finished run continued to a later end follows,
    bit for bit, the run configured with that end from the start."""
    ref_run, ref_res, ref_out = main_run
    after = (0.0, 0.1e-6, 0.6e-6)
    cfg = ImpactConfig.from_dict({**main_config(n_grains).to_dict(), "frames_after_stop": list(after)})
    whole = setup_impact(target_file, cfg, tmp_path / "whole.h5")
    res = whole.run()
    assert res["t_stop"] == ref_res["t_stop"], "extra frames do not change the run"
    dt = whole.sim.dt
    for tau in after:
        assert min(abs(t - (res["t_stop"] + tau)) for t in whole.frame_times) <= 10 * dt + 1e-15, tau
    assert abs(res["t_end"] - (res["t_stop"] + max(after))) <= 10 * dt + 1e-15
    rows = granmech.analysis.ejecta_after_stop(tmp_path / "whole.h5")
    assert all(r["t_after_stop"] >= 0 for r in rows)
    for tau in after:
        assert min(abs(r["t_after_stop"] - tau) for r in rows) <= 10 * dt, tau
    assert all("ejecta_yield" in r for r in rows)

    longer = tmp_path / "longer.h5"
    longer.write_bytes(ref_out.read_bytes())
    with pytest.raises(granmech.ParameterError, match="already past"):
        ImpactRun.resume(longer, frames_after_stop=[0.0])
    with pytest.raises(granmech.ParameterError, match="would change its physics"):
        ImpactRun.resume(longer, v=3.0)
    cont = ImpactRun.resume(longer, t_after_stop=max(after))
    cres = cont.run()
    a, b = _state_arrays(cont), _state_arrays(whole)
    for k in a:
        assert np.array_equal(a[k], b[k]), f"{k} differs in the run taken further"
    assert cres["t_end"] == res["t_end"] and cres["t_stop"] == res["t_stop"]
    assert "t_after_stop: 2e-07 -> 6e-07" in cres["continued_with"]
    assert gio.read_config(longer)["t_after_stop"] == max(after)


def test_resume_refuses_flags_that_change_the_physics(impact_run_file):
    r = CliRunner().invoke(app, ["impact", "--resume", str(impact_run_file), "--v", "3", "-q"])
    assert r.exit_code == 2 and "--v" in r.output


def _granmech_cli() -> tuple[list[str], dict]:
    """The command line of the package under test, and its environment.

    `python -m granmech` from the directory holding the imported package: the
    subprocess runs the same code as this test process and finds the kernels it
    compiled in the numba cache (the installed script could import another copy,
    compiled from cold: minutes on a 2-core machine)."""
    path = [str(Path(granmech.__file__).resolve().parent.parent), os.environ.get("PYTHONPATH", "")]
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "PYTHONPATH": os.pathsep.join(filter(None, path))}
    return [sys.executable, "-m", "granmech"], env


def _final_frame_equal(a: Path, b: Path):
    fa, fb = gio.read_frame(a, "last"), gio.read_frame(b, "last")
    assert fa.step == fb.step and fa.time == fb.time
    ia, ib = np.argsort(fa.ids), np.argsort(fb.ids)
    np.testing.assert_array_equal(fa.ids[ia], fb.ids[ib])
    for name in ("x", "v", "omega", "image", "radius", "mass", "types"):
        assert np.array_equal(getattr(fa, name)[ia], getattr(fb, name)[ib]), name


def _checkpoint_step(path: Path) -> int:
    """Step of the checkpoint in the run file, -1 while there is none (the file is
    replaced atomically, so what is there is always a whole file)."""
    if not path.exists():
        return -1
    with h5py.File(path, "r") as f:
        return int(f["checkpoint"].attrs["step"])


def test_sigkill_and_resume_bit_identical(target_file, tmp_path):
    """A real SIGKILL of `granmech impact`, then `granmech impact --resume`."""
    exe, env = _granmech_cli()
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("t_max = 1.5e-6\ncheckpoint_every_steps = 400\ncheckpoint_every_wall = 0.2\n"
                   "frame_every = 0.5e-6\n")
    ref = tmp_path / "ref.h5"
    done = subprocess.run(exe + ["impact", str(target_file), "--v", "8", "-o", str(ref), "--config",
                                 str(cfg), "-q"], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr

    killed = tmp_path / "run.h5"
    proc = subprocess.Popen(exe + ["impact", str(target_file), "--v", "8", "-o", str(killed), "--config",
                                   str(cfg), "-q"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=env)
    try:
        # wait for a checkpoint about a third of the way (the run has ~12 700 steps)
        t0 = time.monotonic()
        while _checkpoint_step(killed) < 4000:
            assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read()}"
            assert time.monotonic() - t0 < 60, "no checkpoint within 60 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:  # pragma: no cover
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, "the process finished before it could be killed"
    with gio.open_run(killed, kind="impact") as f:  # the file under the final name is complete
        assert not bool(f.attrs["complete"]), "killed too late: the run had finished"
        step_killed = int(f["checkpoint"].attrs["step"])
    assert step_killed >= 4000
    with gio.open_run(ref, kind="impact") as f:
        assert step_killed < int(f["result"].attrs["steps"])

    resumed = subprocess.run(exe + ["impact", "--resume", str(killed), "-q"], capture_output=True,
                             text=True, env=env, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    with gio.open_run(killed, kind="impact") as f:
        assert bool(f.attrs["complete"])
    _final_frame_equal(killed, ref)
    with h5py.File(killed) as fa, h5py.File(ref) as fb:
        for k in SERIES:
            assert np.array_equal(fa["projectile"][k][()], fb["projectile"][k][()]), k


# =========================================================================
# 5. configuration round trip
# =========================================================================
CONFIG_TOML = """\
v = 3.5                  # m/s
offset_R = [1.5, -2.0]   # R
t_max = 3e-7             # s
frame_every = 1e-7       # s
sample_every = 5         # steps
E_th = 2e-16             # J
[material]
A = 2e-10                # s
"""


def test_config_round_trip_file_run_stored(target_file, tmp_path):
    cfg_path = tmp_path / "run.toml"
    cfg_path.write_text(CONFIG_TOML)
    out = tmp_path / "run.h5"
    r = CliRunner().invoke(app, ["impact", str(target_file), "--config", str(cfg_path), "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    raw = tomllib.loads(CONFIG_TOML)
    with gio.open_run(out, kind="impact") as f:
        stored = json.loads(f["config"].attrs["json"])
        code_version = f["config"].attrs["code_version"]
        A_used = float(f["material"].attrs["A"])
        gamma_used = float(f["material"].attrs["gamma"])
    back = ImpactConfig.from_dict(stored)
    assert back == ImpactConfig.from_toml(cfg_path)
    # each key of the file, as written
    for k, val in raw.items():
        if k == "material":
            continue
        got = getattr(back, k)
        if isinstance(val, list):
            assert list(got) == val, k
        else:
            assert got == val, k
    assert back.material == {"A": 2e-10}
    assert A_used == 2e-10 and gamma_used == MAT.gamma
    # the stored configuration is complete: every field of ImpactConfig
    assert set(stored) == set(ImpactConfig().to_dict())
    assert code_version == granmech.__version__
    # and the run used it: speed, offset, cadence
    first = gio.read_frame(out, "first")
    p = int(np.nonzero(first.types == PROJECTILE)[0][0])
    L = SIDE_R * R
    assert first.v[p, 2] == -3.5
    assert first.x[p, 0] == pytest.approx(L / 2 + 1.5 * R, rel=1e-12, abs=0)
    assert first.x[p, 1] == pytest.approx(L / 2 - 2.0 * R, rel=1e-12, abs=0)
    t_frames = gio.frame_times(out)
    # frames at 0, 1e-7, 2e-7 and the last one at t_max (first and last always)
    assert len(t_frames) == 4
    assert t_frames[0] == 0.0
    np.testing.assert_allclose(t_frames[1:3], [1e-7, 2e-7], rtol=0, atol=5 * 1.2e-10)
    assert t_frames[-1] >= 3e-7 - 1.2e-10


def test_config_from_flags_stored(target_file, tmp_path):
    """Flags override the file; the stored config is the effective one."""
    cfg_path = tmp_path / "run.toml"
    cfg_path.write_text(CONFIG_TOML)
    out = tmp_path / "run.h5"
    r = CliRunner().invoke(app, ["impact", str(target_file), "--config", str(cfg_path), "--v", "4",
                                 "--offset", "0,1", "--t-max", "1e-7", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    with gio.open_run(out, kind="impact") as f:
        back = ImpactConfig.from_dict(json.loads(f["config"].attrs["json"]))
    assert back.v == 4.0 and back.offset_R == (0.0, 1.0) and back.t_max == 1e-7
    assert back.frame_every == 1e-7 and back.material == {"A": 2e-10}


# =========================================================================
# 6. bad inputs
# =========================================================================
@pytest.fixture
def no_computing(monkeypatch):
    """Any list build, force evaluation or time step fails the test."""
    def forbid(*a, **k):
        raise AssertionError("computation started before the input was rejected")

    for name in ("rebuild", "compute_forces", "run"):
        monkeypatch.setattr(Simulation, name, forbid)
    monkeypatch.setattr(ImpactRun, "run", forbid)


def _bad_cases(target: Path, impact_run: Path, text: Path, d: Path):
    def toml(name, body):
        p = d / name
        p.write_text(body)
        return str(p)

    T = str(target)
    return {
        "v_zero": ([T, "--v", "0"], ["v", "m/s"]),
        "v_negative": ([T, "--v=-3"], ["v", "m/s"]),
        "v_negative_toml": ([T, "--config", toml("v.toml", "v = -1.0\n")], ["v", "m/s"]),
        "missing_target": ([str(d / "nope.h5"), "--v", "5"], ["nope.h5", "target"]),
        "text_target": ([str(text), "--v", "5"], ["notes.txt", "target"]),
        "impact_run_as_target": ([str(impact_run), "--v", "5"], ["impact", "target"]),
        "unknown_key": ([T, "--config", toml("u.toml", "v = 5.0\nspeed = 3.0\n")], ["speed"]),
        "unknown_material_key": ([T, "--config", toml("m.toml", "v = 5.0\n[material]\nfoo = 1\n")], ["foo"]),
        "offset_outside": ([T, "--v", "5", "--offset", "9,0"], ["offset", "R"]),
        "offset_outside_toml": ([T, "--config", toml("o.toml", "v = 5.0\noffset_R = [0, -12.5]\n")],
                                ["offset", "R"]),
        "unstable_dt": ([T, "--v", "5", "--dt", "1e-8"], ["dt", " s"]),
        "gamma_differs": ([T, "--config", toml("g.toml", "v = 5.0\n[material]\ngamma = 0.01\n")],
                          ["gamma", "J/m^2"]),
    }


CASES = ["v_zero", "v_negative", "v_negative_toml", "missing_target", "text_target", "impact_run_as_target",
         "unknown_key", "unknown_material_key", "offset_outside", "offset_outside_toml", "unstable_dt",
         "gamma_differs"]


@pytest.fixture(scope="module")
def impact_run_file(target_file, tmp_path_factory) -> Path:
    """A small, complete impact run file (to be refused as a target)."""
    out = tmp_path_factory.mktemp("impact_small") / "small_run.h5"
    run = setup_impact(target_file, ImpactConfig(v=5.0, t_max=5e-8), out)
    run.run()
    return out


@pytest.mark.parametrize("case", CASES)
def test_bad_inputs_rejected_before_computing(case, target_file, impact_run_file, tmp_path, no_computing):
    text = tmp_path / "notes.txt"
    text.write_text("not a target\n")
    args, words = _bad_cases(target_file, impact_run_file, text, tmp_path)[case]
    out = tmp_path / "out" / "run.h5"
    out.parent.mkdir()
    r = CliRunner().invoke(app, ["impact", *args, "-o", str(out), "-q"])
    assert r.exit_code == 2, (r.output, r.exception)
    msg = r.output
    assert "error:" in msg
    for w in words:
        assert w in msg, f"{w!r} not in message {msg!r}"
    assert list(out.parent.iterdir()) == [], "an output file was created"


def test_existing_output_refused_without_overwrite(target_file, tmp_path, no_computing):
    out = tmp_path / "run.h5"
    out.write_bytes(b"precious")
    r = CliRunner().invoke(app, ["impact", str(target_file), "--v", "5", "-o", str(out), "-q"])
    assert r.exit_code == 2
    assert "--overwrite" in r.output
    assert out.read_bytes() == b"precious"


def test_resume_refuses_finished_run_and_target(impact_run_file, target_file, no_computing):
    before = impact_run_file.read_bytes()
    r = CliRunner().invoke(app, ["impact", "--resume", str(impact_run_file), "-q"])
    assert r.exit_code == 2 and "finished" in r.output
    assert impact_run_file.read_bytes() == before
    r = CliRunner().invoke(app, ["impact", "--resume", str(target_file), "-q"])
    assert r.exit_code == 2 and "impact" in r.output


# =========================================================================
# 7. no half-written output on failure
# =========================================================================
def _small_config(**kw) -> ImpactConfig:
    base = dict(v=5.0, t_max=4e-7, checkpoint_every_steps=200, frame_every=1e-7)
    base.update(kw)
    return ImpactConfig(**base)


def _fail_on_call(monkeypatch, cls, name, k, exc):
    """Make cls.name raise exc on its k-th call (1-based)."""
    orig = getattr(cls, name)
    calls = {"n": 0}

    def wrapped(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == k:
            raise exc
        return orig(self, *a, **kw)

    monkeypatch.setattr(cls, name, wrapped)
    return calls


def test_failure_before_first_checkpoint_leaves_no_file(target_file, tmp_path, monkeypatch):
    out = tmp_path / "run.h5"
    run = setup_impact(target_file, _small_config(), out)
    _fail_on_call(monkeypatch, Simulation, "run", 5, SimulationError("injected failure"))
    with pytest.raises(SimulationError, match="injected"):
        run.run()
    assert list(tmp_path.iterdir()) == []


def test_failure_mid_run_leaves_last_complete_checkpoint(target_file, tmp_path, monkeypatch):
    out = tmp_path / "run.h5"
    run = setup_impact(target_file, _small_config(), out)
    # sample_every = 10 steps per Simulation.run call; checkpoints every 200 steps
    # (20 calls): the 50th call fails after the checkpoints of steps 200 and 400
    _fail_on_call(monkeypatch, Simulation, "run", 50, SimulationError("injected failure"))
    with pytest.raises(SimulationError, match="injected"):
        run.run()
    assert tmp_files(tmp_path) == []
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]
    with gio.open_run(out, kind="impact") as f:
        assert not bool(f.attrs["complete"])
        assert int(f["checkpoint"].attrs["step"]) == 400
        assert len(f["projectile"]["t"]) == 41  # initial sample + one per 10 steps
    monkeypatch.undo()
    # the checkpoint left behind is usable
    res = ImpactRun.resume(out).run()
    assert res["end_reason"] == "t_max"
    with gio.open_run(out, kind="impact") as f:
        assert bool(f.attrs["complete"])


def test_failure_while_writing_keeps_previous_file(target_file, tmp_path, monkeypatch):
    """A failure inside the write itself (half of the file written) leaves the previous one."""
    out = tmp_path / "run.h5"
    run = setup_impact(target_file, _small_config(), out)
    from granmech.io import runs

    orig, calls = runs._write_checkpoint, {"n": 0}

    def failing(g, ck):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("disk full (injected)")
        return orig(g, ck)

    monkeypatch.setattr(runs, "_write_checkpoint", failing)
    with pytest.raises(OSError, match="injected"):
        run.run()
    assert tmp_files(tmp_path) == []
    assert [p.name for p in tmp_path.iterdir()] == ["run.h5"]
    with gio.open_run(out, kind="impact") as f:
        assert not bool(f.attrs["complete"])
        assert int(f["checkpoint"].attrs["step"]) == 200
        assert len(f["frames"]) == 1



def test_version_1_files_load_or_are_refused_naming_the_version(target_file, tmp_path):
    """Files of layout version 1: targets load, impact runs are analysed, and their
    checkpoints (without z_bottom) are refused by resume with a message naming the version."""
    t1 = tmp_path / "t1.h5"
    t1.write_bytes(target_file.read_bytes())
    with h5py.File(t1, "r+") as f:
        f.attrs["format_version"] = np.int64(1)
    st, _, _, _ = gio.load_target(t1)
    assert st.n == gio.load_target(target_file)[0].n
    out = tmp_path / "run.h5"
    run = setup_impact(target_file, _small_config(), out)
    run.run(kill_after_steps=200)
    with h5py.File(out, "r+") as f:
        f.attrs["format_version"] = np.int64(1)
        del f["checkpoint"].attrs["z_bottom"]
        result = gio.read_dict_attrs(f["result"])
        del result["cpu_s"], f["result"]
        gio.write_dict_attrs(f.create_group("result"), result)
    with pytest.raises(gio.FormatError, match="version 1"):
        ImpactRun.resume(out)
    from granmech.analysis.runfile import analyze_run

    assert analyze_run(out)["n_grains"] > 0
    with h5py.File(out, "r+") as f:
        f.attrs["format_version"] = np.int64(gio.FORMAT_VERSION + 1)
    with pytest.raises(gio.FormatError, match=f"version {gio.FORMAT_VERSION + 1}"):
        analyze_run(out)
