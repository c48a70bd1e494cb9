#!/usr/bin/env python3
"""Physics cross-check of granmech against LAMMPS (issue 7, item 2).

A head-on grain-grain collision with friction off (Hertz + DMT + viscoelastic
damping, docs/model.md §2.1), in three independent codes:

* granmech: :func:`granmech.collide.collide` (the full engine), run here;
* LAMMPS: ``pair_style granular`` through ``benchmarks/lammps_collide.py``,
  run as a subprocess in the LAMMPS venv (``bash benchmarks/lammps_setup.sh``);
* reference: the same law as an ODE, adaptive DOP853 with exact event location
  (``benchmarks/collision_reference.py``), the dt -> 0 limit of both.

Cases: silica defaults (gamma = 0.05 J/m^2, A = 3e-10 s), viscoelastic without
adhesion (gamma = 0), pure Hertz (gamma = 0, A = 0: restitution 1 and
t_c = 2.868 (mu^2/(R_red M^2 v))^(1/5)).  Speeds 0.1 ... 30 m/s.

Acceptance (issue 7): granmech and LAMMPS agree to 1e-4 relative in restitution
and contact time at every speed (same time step in both), and on the sticking
velocity.  Run it (takes a few minutes on 2 cores)::

    python3 benchmarks/crosscheck.py                 # everything, table + verdict
    python3 benchmarks/crosscheck.py --quick         # defaults case only, no sticking
    python3 benchmarks/crosscheck.py --json out.json

Time step.  Both codes use velocity Verlet with the constant DMT force switched
on at the first step with overlap > 0, so each carries an O(dt) error that
depends on where between two steps the touch and the separation fall (a
switch-on half a step early or late is an error of f_adh dt / 2 in impulse).
Near the sticking velocity the outgoing speed is small and this error is
amplified: at 0.3 m/s (v_stick = 0.284 m/s) dt = 1e-13 s still leaves ~1.5e-4
relative in each code.  The default schedule therefore uses dt = 1e-13 s, dt/5
for v < 2 v_stick, and 1e-12 s for v < 0.7 v_stick, where only "stuck" is
compared.  ``--dt`` changes the base step.

Sticking velocity.  granmech's :func:`granmech.collide.sticking_velocity`
and the LAMMPS bisection both run at dt = 3e-14 s; granmech bisects in
[0.1, 1] m/s to hi/lo - 1 <= 1e-5 (LAMMPS to 1e-6), so the comparison is at
1e-4 with 1e-5 to spare.  Both call a pair stuck once it is in contact with
negative centre-of-mass energy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import collision_reference as ref  # noqa: E402

VENV = os.environ.get("LAMMPS_VENV", os.path.join(HERE, ".venv-lammps"))
SPEEDS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)
RTOL = 1e-4
CASES = {
    "silica": {"gamma": 0.05, "A": 3e-10},
    "viscoelastic_no_adhesion": {"gamma": 0.0, "A": 3e-10},
    "hertz": {"gamma": 0.0, "A": 0.0},
}


# ------------------------------------------------------------------- LAMMPS
def lammps_run(gamma: float, A: float, dt: float, speeds, sticking: bool = False,
               model: str = "spec", rel: float = 1e-6) -> dict:
    """Run benchmarks/lammps_collide.py in the LAMMPS venv; return its JSON."""
    py = os.path.join(VENV, "bin", "python")
    if not os.path.exists(py):
        raise SystemExit(f"no LAMMPS venv at {VENV}: run  bash benchmarks/lammps_setup.sh")
    env = dict(os.environ)
    lib = os.path.join(VENV, "lib")
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    with tempfile.TemporaryDirectory() as td:
        out = os.path.join(td, "lammps.json")
        cmd = [py, os.path.join(HERE, "lammps_collide.py"), "--model", model, "--gamma", repr(gamma),
               "--A", repr(A), "--dt", repr(dt), "--json", out, "--rel", repr(rel), "--speeds",
               *[repr(float(v)) for v in speeds]]
        if not sticking:
            cmd.append("--no-sticking")
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        with open(out) as fh:
            return json.load(fh)


# ----------------------------------------------------------------- granmech
def granmech_collide(gamma: float, A: float, v: float, dt: float) -> dict:
    from granmech.collide import collide
    from granmech.material import Material
    r = collide(Material(gamma=gamma, A=A), v, impact_parameter=0.0, projectile=False, dt=dt)
    ct = r.get("contact_time")
    return {"restitution": float(r["restitution"]), "stuck": bool(r["stuck"]),
            "contact_time": math.inf if (r["stuck"] or ct is None) else float(ct),
            "max_overlap": float(r["max_overlap"])}


#: time step [s] and bisection tolerance of the granmech sticking velocity
STICK_DT, STICK_RTOL = 3e-14, 1e-5


def granmech_sticking(gamma: float, A: float):
    from granmech.collide import sticking_velocity
    from granmech.material import Material
    return sticking_velocity(Material(gamma=gamma, A=A), v_lo=0.1, v_hi=1.0, rel_tol=STICK_RTOL,
                             dt=STICK_DT)


# -------------------------------------------------------------------- check
def rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(b), 1e-300)


def dt_schedule(v: float, base: float, v_stick: float) -> float:
    if v_stick > 0 and v < 0.7 * v_stick:
        return 1e-12
    if v_stick > 0 and v < 2.0 * v_stick:
        return base / 5.0
    return base


def check_case(name: str, gamma: float, A: float, speeds, base_dt: float, sticking: bool,
               log=print) -> dict:
    p = ref.Params(gamma=gamma, A=A)
    t0 = time.perf_counter()
    v_stick_ref = ref.sticking_velocity(p) if gamma > 0 else 0.0
    # LAMMPS, grouped by time step
    dts = {v: dt_schedule(v, base_dt, v_stick_ref) for v in speeds}
    lmp = {}
    for dt in sorted(set(dts.values())):
        vs = [v for v in speeds if dts[v] == dt]
        res = lammps_run(gamma, A, dt, vs)
        for v in vs:
            lmp[v] = res["collisions"][repr(float(v))]
    rows, ok = [], True
    for v in speeds:
        g = granmech_collide(gamma, A, v, dts[v])
        r = ref.collide(p, v)
        l = lmp[v]
        row = {"v": v, "dt": dts[v], "granmech": g, "lammps": l, "reference": r}
        if g["stuck"] or l["stuck"] or r["stuck"]:
            row["pass"] = g["stuck"] == l["stuck"] == r["stuck"]
        else:
            row["d_restitution"] = rel(g["restitution"], l["restitution"])
            row["d_contact_time"] = rel(g["contact_time"], l["contact_time"])
            row["pass"] = row["d_restitution"] <= RTOL and row["d_contact_time"] <= RTOL
        ok &= row["pass"]
        rows.append(row)
    out = {"case": name, "gamma": gamma, "A": A, "rows": rows}
    if gamma == 0.0 and A == 0.0:
        out["hertz_formula"] = {repr(v): p.hertz_time(v) for v in speeds}
    if sticking and gamma > 0:
        vg = granmech_sticking(gamma, A)
        vl = lammps_run(gamma, A, STICK_DT, [], sticking=True)["sticking_velocity"]
        tol = RTOL
        out["sticking"] = {"granmech": vg, "lammps": vl, "reference": v_stick_ref,
                           "d": rel(vg, vl) if vg else math.inf, "tol": tol}
        out["sticking"]["pass"] = bool(vg) and rel(vg, vl) <= tol
        ok &= out["sticking"]["pass"]
    out["pass"] = bool(ok)
    out["seconds"] = time.perf_counter() - t0
    _print_case(out, log)
    return out


def _fmt(x, f="%.8f"):
    return "stuck" if x is None or (isinstance(x, float) and math.isinf(x)) else f % x


def _print_case(c: dict, log=print) -> None:
    log(f"\n== {c['case']}: gamma = {c['gamma']} J/m^2, A = {c['A']} s")
    log(f"{'v m/s':>6} {'dt s':>7} | {'e granmech':>11} {'e LAMMPS':>11} {'e ref':>11} {'rel':>8} |"
        f" {'t_c granmech':>13} {'t_c LAMMPS':>13} {'t_c ref':>13} {'rel':>8} | ok")
    for r in c["rows"]:
        g, l, x = r["granmech"], r["lammps"], r["reference"]
        de = r.get("d_restitution"); dc = r.get("d_contact_time")
        log(f"{r['v']:6g} {r['dt']:7.0e} | {_fmt(g['restitution'])!s:>11} {_fmt(l['restitution'])!s:>11} "
            f"{_fmt(x['restitution'])!s:>11} {('%.1e' % de) if de is not None else '-':>8} | "
            f"{_fmt(g['contact_time'], '%.6e')!s:>13} {_fmt(l['contact_time'], '%.6e')!s:>13} "
            f"{_fmt(x['contact_time'], '%.6e')!s:>13} {('%.1e' % dc) if dc is not None else '-':>8} | "
            f"{'yes' if r['pass'] else 'NO'}")
    if "hertz_formula" in c:
        log("   Hertz formula t_c = 2.868 (mu^2/(R_red M^2 v))^(1/5): " +
            ", ".join(f"{v}: {t:.6e}" for v, t in c["hertz_formula"].items()))
    if "sticking" in c:
        s = c["sticking"]
        log(f"   sticking velocity: granmech {s['granmech']!s} m/s, LAMMPS {s['lammps']:.7f} m/s, "
            f"reference {s['reference']:.7f} m/s, rel {s['d']:.1e} (tol {s['tol']:.1e}) "
            f"{'yes' if s['pass'] else 'NO'}")


def markdown(cases) -> str:
    """The README tables of a list of check_case results."""
    out = []
    for c in cases:
        out.append(f"\n**{c['case']}** (gamma = {c['gamma']} J/m^2, A = {c['A']} s)\n")
        out.append("| v [m/s] | dt [s] | e granmech | e LAMMPS | e reference | rel. diff e "
                   "| t_c granmech [ns] | t_c LAMMPS [ns] | t_c reference [ns] | rel. diff t_c |")
        out.append("|---|---|---|---|---|---|---|---|---|---|")
        for r in c["rows"]:
            g, l, x = r["granmech"], r["lammps"], r["reference"]
            if g["stuck"] or l["stuck"]:
                out.append(f"| {r['v']:g} | {r['dt']:.0e} | {'stuck' if g['stuck'] else g['restitution']} | "
                           f"{'stuck' if l['stuck'] else l['restitution']} | "
                           f"{'stuck' if x['stuck'] else x['restitution']} | - | - | - | - | - |")
                continue
            out.append(f"| {r['v']:g} | {r['dt']:.0e} | {g['restitution']:.8f} | {l['restitution']:.8f} | "
                       f"{x['restitution']:.8f} | {r['d_restitution']:.1e} | {g['contact_time'] * 1e9:.6f} | "
                       f"{l['contact_time'] * 1e9:.6f} | {x['contact_time'] * 1e9:.6f} | "
                       f"{r['d_contact_time']:.1e} |")
        if "sticking" in c:
            s = c["sticking"]
            vg = "none" if s["granmech"] is None else f"{s['granmech']:.5f}"
            out.append(f"\nSticking velocity: granmech {vg} m/s, LAMMPS {s['lammps']:.7f} m/s, "
                       f"reference {s['reference']:.7f} m/s (rel. diff granmech-LAMMPS {s['d']:.1e}, "
                       f"tolerance {s['tol']:.1e}).")
        if "hertz_formula" in c:
            out.append("\nHertz formula t_c = 2.8683 (mu^2/(R_red M^2 v))^(1/5) [ns]: " +
                       ", ".join(f"{v}: {t * 1e9:.6f}" for v, t in c["hertz_formula"].items()))
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=list(SPEEDS))
    ap.add_argument("--dt", type=float, default=1e-13, help="base time step [s] of both codes")
    ap.add_argument("--cases", nargs="+", choices=list(CASES), default=list(CASES))
    ap.add_argument("--no-sticking", action="store_true")
    ap.add_argument("--quick", action="store_true", help="silica case only, no sticking velocity")
    ap.add_argument("--json", help="write all numbers here")
    ap.add_argument("--markdown", help="write the README tables here")
    a = ap.parse_args(argv)
    cases = ["silica"] if a.quick else a.cases
    sticking = not (a.no_sticking or a.quick)
    results = [check_case(c, CASES[c]["gamma"], CASES[c]["A"], a.speeds, a.dt, sticking)
               for c in cases]
    ok = all(r["pass"] for r in results)
    print(f"\ncross-check granmech vs LAMMPS (rtol {RTOL:g}): {'PASS' if ok else 'FAIL'}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"pass": ok, "rtol": RTOL, "cases": results}, fh, indent=1,
                      default=lambda x: None)
    if a.markdown:
        with open(a.markdown, "w") as fh:
            fh.write(markdown(results))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
