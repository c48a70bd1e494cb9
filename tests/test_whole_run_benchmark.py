"""Smoke test of benchmarks/whole_run.py on a tiny target (14 R, 176 bodies, 0.05 us).

What can fail: the windows must cover the run (steps add up, times contiguous), the time
shares must be shares, the benchmark's extra work (kernel timings, phase copies) must leave the
trajectory as the plain run has it, the reference probe must time the early phase after every
window and move on by its steps, the drift-corrected ratio must be the formula's, a phase file
must resume to its step and on to the same end, and short mode must restart from it without
modifying it and reproduce the uninterrupted run bit for bit (what makes the phases comparable).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from granmech.impact import ImpactRun, setup_impact

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "whole_run.py"
SIDE_R, T_MAX_US, WINDOW_US, SAVE_AT_US = 14.0, 0.05, 0.02, 0.02
#: steps of the reference probe after every window
PROBE = 10
#: steps run after the phase in the bit-for-bit checks (two chunks of the run)
AFTER = 20


def _load_script():
    spec = importlib.util.spec_from_file_location("whole_run", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


wr = _load_script()


@pytest.fixture(scope="module")
def target():
    return wr.build_paper_target(0.267, SIDE_R, None, seed=1)[0]


@pytest.fixture(scope="module")
def config():
    return wr.impact_config(30.0, T_MAX_US, 0.0)


@pytest.fixture(scope="module")
def bench(target, config, tmp_path_factory):
    """The benchmarked run: (its report, the run)."""
    d = tmp_path_factory.mktemp("whole_run")
    run = setup_impact(target, config, d / "run.h5")
    return wr.timed_run(run, WINDOW_US, [SAVE_AT_US], d, reference_steps=PROBE), run


@pytest.fixture(scope="module")
def plain(target, config, tmp_path_factory):
    """The same impact without the benchmark: (the run, positions after every chunk by step)."""
    run = setup_impact(target, config, tmp_path_factory.mktemp("plain") / "run.h5")
    seen = {}
    run.run(progress=lambda r: seen.setdefault(r.state.step, r.state.x.copy()))
    return run, seen


@pytest.fixture(scope="module")
def phase(bench):
    report, _ = bench
    assert len(report["phases"]) == 1 and report["phases_not_reached_us"] == []
    return report["phases"][0]


def _digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _check_shares(shares: dict) -> None:
    assert set(shares) == set(wr.PARTS)
    assert all(0.0 <= s <= 1.0 for s in shares.values()), shares
    assert abs(sum(shares.values()) - 1.0) < 1e-9


def test_windows_cover_the_run(bench):
    report, run = bench
    wins = report["windows"]
    assert len(wins) == math.ceil(T_MAX_US / WINDOW_US - 1e-9)
    assert sum(w["steps"] for w in wins) == report["steps"] == run.state.step > 0
    assert wins[0]["t_start_us"] == 0.0 and wins[-1]["t_end_us"] == report["t_end_us"]
    assert all(a["t_end_us"] == b["t_start_us"] for a, b in zip(wins, wins[1:]))
    assert sum(w["list_builds"] for w in wins) == run.sim.nlist.stats.builds - 1     # the first build: before
    for w in wins:
        _check_shares(w["time_split"])
        assert w["grain_steps_per_s"] > 0 and w["pairs_per_body"] > 0 and w["pairs_per_body_mean"] > 0
    assert report["seconds"]["io"] > 0 and report["seconds"]["ledger_samples"] > 0
    assert report["grain_steps_per_s_without_io"] > report["grain_steps_per_s"] > 0
    assert report["end_reason"] == "t_max" and 0 <= report["ledger_closure"]["final"] < 0.01


def test_reference_probe_after_every_window(bench, phase):
    """Every window (all end at or after the phase time) has its probe of the phase's state,
    which moves on by PROBE steps each time; the whole-run figure uses them all."""
    report, _ = bench
    probes = [w["reference"] for w in report["windows"]]
    dt_us = report["dt_s"] / 1e-6
    for k, p in enumerate(probes):
        assert p["steps"] == PROBE and p["grain_steps_per_s"] > 0
        steps = wr.REFERENCE_WARMUP + PROBE * (k + 1)
        assert p["t_us"] == pytest.approx(phase["t_us"] + steps * dt_us, rel=1e-9)
    ref = report["against_reference"]
    assert ref["windows"] == ref["of_windows"] == len(report["windows"]) and ref["ratio"] > 0


def test_drift_correction_on_known_windows():
    """Two probed windows and one without a probe: the reference needs 0.5 s and 2 s for the
    windows' grain-steps, the run took 1 s and 4 s, so the ratio is 2.5 / 5; the unprobed
    window is left out."""
    n = 10
    wins = [{"steps": 100, "wall_s": 1.0, "reference": {"grain_steps_per_s": n * 100 / 0.5}},
            {"steps": 200, "wall_s": 4.0, "reference": {"grain_steps_per_s": n * 200 / 2.0}},
            {"steps": 50, "wall_s": 9.0}]
    out = wr.drift_corrected(wins, n)
    assert out["ratio"] == pytest.approx(0.5) and (out["windows"], out["of_windows"]) == (2, 3)
    assert out["grain_steps_per_s"] == pytest.approx(n * 300 / 5.0)
    assert out["reference_grain_steps_per_s"] == pytest.approx(n * 300 / 2.5)
    assert wr.drift_corrected(wins[2:], n) is None


def test_benchmark_leaves_the_trajectory_alone(bench, plain):
    """Kernel timings at every window's end and the phase write: the run as without them."""
    _, run = bench
    ref, _ = plain
    assert run.state.step == ref.state.step
    for name in ("x", "v", "omega", "ids"):
        assert np.array_equal(getattr(run.state, name), getattr(ref.state, name)), name
    assert np.array_equal(run.ledger["total"], ref.ledger["total"])


def test_phase_file_resumes_to_its_step_and_the_same_end(bench, phase, tmp_path):
    _, run = bench
    assert Path(phase["path"]).is_file() and phase["t_us"] >= SAVE_AT_US
    copy = tmp_path / "resumed.h5"
    shutil.copyfile(phase["path"], copy)
    again = ImpactRun.resume(copy)
    assert again.state.step == phase["step"]
    again.run()
    assert again.state.step == run.state.step
    assert np.array_equal(again.state.x, run.state.x)


@pytest.mark.parametrize("ledger", [True, False])
def test_short_restart_reproduces_the_uninterrupted_run(phase, plain, ledger):
    _, seen = plain
    sim = wr.restore_simulation(phase["path"], ledger=ledger)
    assert sim.state.step == phase["step"]
    r = wr.timed_steps(sim, AFTER)
    assert r["steps"] == AFTER
    _check_shares(r["time_split"])
    assert np.array_equal(sim.state.x, seen[phase["step"] + AFTER])


def test_short_mode_rounds(phase):
    before = _digest(phase["path"])
    res = wr.short_phase(Path(phase["path"]), [True, False], steps=AFTER, rounds=2, busy_s=0.01,
                         max_busy=0.15, warmup=2)
    assert _digest(phase["path"]) == before                     # read only
    assert res["step"] == phase["step"] and set(res["modes"]) == {"ledger on", "ledger off"}
    for m in res["modes"].values():
        assert len(m["rounds"]) == 2
        g = m["grain_steps_per_s"]
        assert all(math.isfinite(v) and v > 0 for v in g.values()) and g["q1"] <= g["median"] <= g["q3"]
        assert m["pairs_per_body"] > 0
        for r in m["rounds"]:
            assert r["steps"] == AFTER and r["t_start_us"] == phase["t_us"]
            assert isinstance(r["machine_busy"], bool) and 0.0 <= r["busy_fraction"] <= 1.0
            _check_shares(r["time_split"])


def test_command_line_writes_json(tmp_path, capsys, restore_threads):
    common = ["--threads", "1", "--busy-seconds", "0.01", "--outdir", str(tmp_path)]
    assert wr.main(["--side", str(SIDE_R), "--t-max", "0.03", "--window", "0.02", "--save-at", "0.01,1",
                    "--json", str(tmp_path / "run.json"), *common]) == 0
    out = json.loads((tmp_path / "run.json").read_text())
    assert [p["save_at_us"] for p in out["phases"]] == [0.01] and out["phases_not_reached_us"] == [1.0]
    assert wr.main(["short", "--steps", "10", "--rounds", "1", "--ledger", "both",
                    "--json", str(tmp_path / "short.json"), *common]) == 0
    short = json.loads((tmp_path / "short.json").read_text())
    for o in (out, short):
        for key in ("git_head", "git_dirty", "numba_version", "threads", "cpu_count", "date", "command",
                    "machine_busy"):
            assert key in o, key
        assert o["threads"] == 1
    assert short["phases"][0]["path"] == out["phases"][0]["path"]
    assert "grain-steps/s" in capsys.readouterr().out
