#!/usr/bin/env python3
"""Side-by-side peer benchmark: granmech vs LAMMPS on the same configuration (issue 7).

One command, both codes, the same machine, the same invocation::

    bash benchmarks/lammps_setup.sh                       # once
    python3 benchmarks/peer_benchmark.py                  # phi = 26.7 %, 93 R, 2000 steps, 5 rounds,
                                                          # granmech with and without its ledger (~5 min)
    python3 benchmarks/peer_benchmark.py --n 5000 --steps 1000 --json out.json

(a) builds the paper target (``granmech.bench.bench_state``: target builder +
the radius-3R projectile at 30 m/s, seed fixed), (b) runs granmech on it for
``--steps`` steps at dt = 0.1 ns on ``--threads`` threads (hook
:func:`run_granmech`), (c) writes the same bodies as a LAMMPS data file and
deck with the closest built-in model (``lammps_deck.py``) and runs it on
``--np`` MPI ranks, once per neighbour skin of ``--lammps-skin`` (LAMMPS has
one skin for all atoms; the fastest run is compared), (d) prints both throughputs in grain-steps/s (bodies x
steps / loop time), the ratio, and each code's time split.

Idle-machine check: the CPU use of everything else is sampled from
/proc/stat before each timed run; the run is refused when more than
``--max-busy`` (default 0.15) of the cores are busy, unless ``--force``, and
the numbers are then flagged ``machine_busy``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import lammps_deck  # noqa: E402


# ------------------------------------------------------------- idle check
def _cpu_times():
    with open("/proc/stat") as fh:
        vals = [int(x) for x in fh.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
    return sum(vals), idle


def busy_fraction(seconds: float = 2.0) -> float:
    """Fraction of all cores busy over `seconds` (this process is asleep meanwhile)."""
    t0, i0 = _cpu_times()
    time.sleep(seconds)
    t1, i1 = _cpu_times()
    return 1.0 - (i1 - i0) / max(t1 - t0, 1)


def wait_idle(max_busy: float, force: bool, patience_s: float = 60.0, log=print) -> dict:
    """Wait up to patience_s for the machine to be idle; refuse (SystemExit) unless force."""
    t_end = time.time() + patience_s
    while True:
        b = busy_fraction()
        if b <= max_busy:
            return {"busy_fraction": b, "machine_busy": False}
        if time.time() > t_end:
            msg = (f"machine busy: {100 * b:.0f}% of {os.cpu_count()} cores used by other processes "
                   f"(limit {100 * max_busy:.0f}%)")
            if force:
                log("WARNING " + msg + "; running anyway (--force), results flagged machine_busy")
                return {"busy_fraction": b, "machine_busy": True}
            raise SystemExit(msg + "; rerun on an idle machine or pass --force")
        time.sleep(5.0)


# ----------------------------------------------------------------- hooks
def build_workload(phi: float, side_R: float | None, n: int | None, v: float, seed: int):
    """HOOK: the benchmark state (granmech.bench.bench_state) and its material."""
    from granmech.bench import bench_state
    from granmech.material import Material
    mat = Material()
    state, t_build = bench_state(mat, phi=phi, side_R=side_R, n=n, v=v, seed=seed)
    return mat, state, t_build


def run_granmech(mat, phi: float, side_R: float | None, n: int | None, steps: int, dt: float,
                 threads: int | None, v: float, seed: int, ledger: bool = True) -> dict:
    """HOOK: granmech's own benchmark on the same workload (same builder, same seed).

    Uses ``granmech.bench.run_bench``; it rebuilds the identical target from the seed."""
    from granmech.bench import run_bench
    r = run_bench(mat, phi=phi, side_R=side_R, n=n, steps=steps, threads=threads, dt=dt, v=v,
                  seed=seed, ledger=ledger)
    return r


def state_arrays(state) -> dict:
    """Arrays of a granmech State for lammps_deck.write_deck."""
    b = state.box
    return {"positions": state.x, "radii": state.radius, "masses": state.mass, "types": state.types,
            "velocities": state.v, "omega": state.omega, "lx": b.lx, "ly": b.ly, "zlo": b.zlo,
            "zhi": b.zhi}


def code_under_test() -> dict:
    """Which granmech ran: its package directory, and the git revision of the
    checkout it lives in (with ``+dirty`` for uncommitted changes; None outside
    a checkout) -- an installed copy in site-packages is not the checkout."""
    import subprocess

    import granmech
    path = os.path.dirname(os.path.abspath(granmech.__file__))
    try:
        rev = subprocess.run(["git", "-C", path, "rev-parse", "--short", "HEAD"], check=True,
                             capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", path, "status", "--porcelain", "--", "."], check=True,
                               capture_output=True, text=True).stdout.strip()
        rev += "+dirty" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        rev = None
    return {"granmech_path": path, "git_revision": rev}


# ------------------------------------------------------------------ main
#: the acceptance numbers of issue 7 (2 cores, the phi = 0.267 paper target at 30 m/s)
TARGET_RATE, TARGET_RATIO = 3.3e7, 3.0


def acceptance(rounds: list[dict]) -> dict:
    """Issue 7's acceptance per mode (ledger on; off where measured): how many
    rounds reached both TARGET_RATE [grain-steps/s] and TARGET_RATIO, and
    whether the medians over the rounds (each taken on its own) do."""
    modes = {}
    for mode, rate_key, ratio_key in (("ledger on", "granmech_grain_steps_per_s", "ratio"),
                                      ("ledger off", "granmech_no_ledger_grain_steps_per_s",
                                       "ratio_no_ledger")):
        pts = [(r[rate_key], r[ratio_key]) for r in rounds
               if r.get(rate_key) is not None and r.get(ratio_key) is not None]
        if not pts:
            continue
        rate = float(np.median([p[0] for p in pts]))
        ratio = float(np.median([p[1] for p in pts]))
        modes[mode] = {"rounds": len(pts),
                       "rounds_meeting_both": sum(1 for q, x in pts if q >= TARGET_RATE and x >= TARGET_RATIO),
                       "median_rate": rate, "median_ratio": ratio,
                       "medians_meet_both": bool(rate >= TARGET_RATE and ratio >= TARGET_RATIO)}
    return {"target_grain_steps_per_s": TARGET_RATE, "target_ratio": TARGET_RATIO, "modes": modes}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phi", type=float, default=0.267)
    ap.add_argument("--side", type=float, default=None, help="target side [R] (default 93 unless --n)")
    ap.add_argument("--n", type=int, default=None, help="grain count (sets the side)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--dt", type=float, default=1e-10)
    ap.add_argument("--v", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="granmech threads")
    ap.add_argument("--np", type=int, default=2, dest="np_ranks", help="LAMMPS MPI ranks")
    ap.add_argument("--neighbor", choices=("bin", "multi"), default="bin")
    ap.add_argument("--lammps-skin", default="0.4,0.7",
                    help="LAMMPS neighbour skins [R], comma-separated: each round runs LAMMPS "
                         "with each and compares with the fastest (LAMMPS has one skin for all "
                         "atoms; on this workload 0.4-0.7 R were its fastest: benchmarks/README.md)")
    ap.add_argument("--processors", default=None, help="LAMMPS processors grid, e.g. '2 1 1'")
    ap.add_argument("--max-busy", type=float, default=0.15)
    ap.add_argument("--force", action="store_true", help="run (flagged) even when the machine is busy")
    ap.add_argument("--idle-wait", type=float, default=60.0,
                    help="seconds to wait for an idle machine before refusing (or --force)")
    ap.add_argument("--skip-granmech", action="store_true")
    ap.add_argument("--ledger", choices=("on", "off", "both"), default="both",
                    help="granmech with its energy ledger, without (LAMMPS' work), or both each "
                         "round (the default)")
    ap.add_argument("--repeat", type=int, default=5,
                    help="rounds of (granmech, LAMMPS), alternating; the median ratio is reported")
    ap.add_argument("--workdir", default=os.path.join(HERE, "_lammps_runs", "peer"))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error("--repeat must be >= 1")
    try:
        skins = [float(t) for t in a.lammps_skin.split(",")]
    except ValueError:
        ap.error(f"--lammps-skin must be comma-separated numbers (R), got {a.lammps_skin!r}")
    if not skins or min(skins) <= 0:
        ap.error(f"--lammps-skin must be positive lengths in R, got {a.lammps_skin!r}")
    side = a.side if (a.side is not None or a.n is not None) else 93.0

    mat, state, t_build = build_workload(a.phi, side, a.n, a.v, a.seed)
    code = code_under_test()
    print(f"granmech {code['granmech_path']} (git {code['git_revision']})")
    print(f"workload: {state.n} bodies (phi = {a.phi}, side {side if side else 'from n'} R), "
          f"target built in {t_build:.1f} s; {a.steps} steps at dt = {a.dt:g} s")
    out = {"phi": a.phi, "side_R": side, "n": a.n, "steps": a.steps, "dt": a.dt,
           "bodies": int(state.n), "cpu_count": os.cpu_count(), **code}

    rounds = []
    for k in range(a.repeat):
        rnd = {}
        if not a.skip_granmech:
            rnd["granmech_idle"] = wait_idle(a.max_busy, a.force, a.idle_wait)
            g = run_granmech(mat, a.phi, side, a.n, a.steps, a.dt, a.threads, a.v, a.seed,
                             ledger=a.ledger != "off")
            rnd["granmech"] = g
            print(f"[{k + 1}/{a.repeat}] granmech ({g.get('threads')} threads, ledger "
                  f"{'on' if g['ledger'] else 'off'}): {g['grain_steps_per_s']:.3e} grain-steps/s; "
                  + ", ".join(f"{key} {100 * val:.1f}%" for key, val in g.get("time_split", {}).items()))
            if a.ledger == "both":
                g0 = run_granmech(mat, a.phi, side, a.n, a.steps, a.dt, a.threads, a.v, a.seed,
                                  ledger=False)
                rnd["granmech_no_ledger"] = g0
                print(f"[{k + 1}/{a.repeat}] granmech ({g0.get('threads')} threads, ledger off): "
                      f"{g0['grain_steps_per_s']:.3e} grain-steps/s")
        arr = state_arrays(state)
        rnd["lammps_idle"] = wait_idle(a.max_busy, a.force, a.idle_wait)
        runs = []
        for sk in skins:
            lm = lammps_deck.run_lammps(**arr, steps=a.steps, workdir=a.workdir,
                                        mat=lammps_deck.material_from_granmech(mat),
                                        np_ranks=a.np_ranks, dt=a.dt, neighbor_style=a.neighbor,
                                        processors=a.processors, skin=sk * mat.radius)
            lm["skin_R"] = sk
            runs.append(lm)
            print(f"[{k + 1}/{a.repeat}] LAMMPS ({lm['procs']} MPI ranks, skin {sk:g} R): "
                  f"{lm['grain_steps_per_s']:.3e} grain-steps/s; "
                  + ", ".join(f"{key} {val['percent']:.1f}%" for key, val in lm["time_split"].items()))
        lm = max(runs, key=lambda r: r["grain_steps_per_s"])     # LAMMPS at its best skin
        rnd["lammps"] = lm
        rnd["lammps_by_skin"] = {f"{r['skin_R']:g}": r["grain_steps_per_s"] for r in runs}
        if "granmech" in rnd:
            rnd["ratio"] = rnd["granmech"]["grain_steps_per_s"] / lm["grain_steps_per_s"]
            print(f"[{k + 1}/{a.repeat}] ratio granmech / LAMMPS = {rnd['ratio']:.2f}")
        if "granmech_no_ledger" in rnd:
            rnd["ratio_no_ledger"] = rnd["granmech_no_ledger"]["grain_steps_per_s"] / lm["grain_steps_per_s"]
            print(f"[{k + 1}/{a.repeat}] ratio granmech without ledger / LAMMPS = "
                  f"{rnd['ratio_no_ledger']:.2f}")
        rounds.append(rnd)
    # the machine's speed drifts (other tenants): runs alternate, and the round
    # with the median ratio is reported, with the spread of all rounds
    if not a.skip_granmech:
        order = sorted(range(len(rounds)), key=lambda i: rounds[i]["ratio"])
        med = rounds[order[len(order) // 2]]
        ratios = [r["ratio"] for r in rounds]
        out["ratio_granmech_over_lammps"] = med["ratio"]
        out["ratio_min"], out["ratio_max"] = min(ratios), max(ratios)
    else:
        med = rounds[-1]
    out.update({key: med[key] for key in ("granmech_idle", "granmech", "lammps_idle", "lammps") if key in med})
    if a.ledger == "both":
        r0 = sorted(r["ratio_no_ledger"] for r in rounds)
        out["ratio_no_ledger_median"] = r0[len(r0) // 2]
    out["rounds"] = [{"granmech_grain_steps_per_s": r.get("granmech", {}).get("grain_steps_per_s"),
                      "granmech_no_ledger_grain_steps_per_s":
                          r.get("granmech_no_ledger", {}).get("grain_steps_per_s"),
                      "ratio_no_ledger": r.get("ratio_no_ledger"),
                      "lammps_grain_steps_per_s": r["lammps"]["grain_steps_per_s"],
                      "lammps_skin_R": r["lammps"]["skin_R"],
                      "lammps_by_skin": r["lammps_by_skin"],
                      "lammps_cpu_use_percent": r["lammps"].get("cpu_use_percent"),
                      "ratio": r.get("ratio")} for r in rounds]
    lm = out["lammps"]
    if len(rounds) > 1 and not a.skip_granmech:
        print(f"median ratio granmech / LAMMPS = {out['ratio_granmech_over_lammps']:.2f} "
              f"(rounds: {', '.join(f'{x:.2f}' for x in ratios)})")
    if "ratio_no_ledger_median" in out:
        print(f"median ratio granmech without ledger / LAMMPS = {out['ratio_no_ledger_median']:.2f}")
    if not a.skip_granmech:
        out["acceptance"] = acceptance(out["rounds"])
        for mode, acc in out["acceptance"]["modes"].items():
            print(f"issue 7 ({TARGET_RATE:.2g} grain-steps/s and {TARGET_RATIO:g}x LAMMPS), {mode}: "
                  f"{acc['rounds_meeting_both']} of {acc['rounds']} rounds meet both; medians "
                  f"{acc['median_rate']:.3g} grain-steps/s and {acc['median_ratio']:.2f}x: "
                  f"{'met' if acc['medians_meet_both'] else 'not met'}")
    out["machine_busy"] = any(r.get(k, {}).get("machine_busy", False)
                              for r in rounds for k in ("granmech_idle", "lammps_idle"))
    # LAMMPS reports its own CPU use per rank; well below 100 % means it was disturbed
    cpu = lm.get("cpu_use_percent")
    out["lammps_disturbed"] = cpu is not None and cpu < 90.0
    if out["machine_busy"] or out["lammps_disturbed"]:
        print(f"WARNING: numbers flagged: machine_busy={out['machine_busy']}, "
              f"LAMMPS CPU use {cpu}%")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
