#!/usr/bin/env python3
"""Head-on grain-grain collision in LAMMPS (`pair_style granular`), friction off.

Runs under the LAMMPS virtual environment made by ``lammps_setup.sh`` (it
re-executes itself there, with ``LD_LIBRARY_PATH=<venv>/lib`` for the wheel's
``libmpi.so.12``, when started from another python).  Pure standard library
otherwise: no numpy, no granmech.

    benchmarks/.venv-lammps/bin/python benchmarks/lammps_collide.py --model spec --json out.json
    python3 benchmarks/lammps_collide.py --model dmt --gamma 0.05 --A 3e-10 --dt 1e-12

Two LAMMPS models of docs/model.md §2.1 (force on i along n, overlap delta, rate delta_dot)::

    granmech:  F_n = max{0, (4/3) M sqrt(R_red delta) (delta + A delta_dot)} - 4 pi R_red gamma

``--model spec`` (exact granmech law, the cross-check model)
    ``pair_style hybrid/overlay granular table``:
    ``hertz/material E eta_n0 nu`` + ``damping viscoelastic`` + ``limit_damping``
    gives max{0, Hertz + damping}; the constant DMT pull-off -f_adh for r < R_i+R_j
    comes from a ``table`` of constant force (energy f_adh (r - rc), rc = R_i + R_j);
    ``lepton`` with "fa*(r-rc)" gives the same numbers, ~200x slower.
    (``limit_damping`` is refused by LAMMPS together with a cohesive normal model,
    and on ``dmt`` it would also clip the adhesion, hence the split.)
``--model dmt`` (closest single built-in, as in the issue)
    ``dmt E eta_n0 nu gamma`` + ``damping viscoelastic``: the same terms but the
    damping is *not* clipped, F_n = (4/3)M a (delta + A delta_dot) - f_adh: where
    delta + A delta_dot < 0 (the end of every rebound) LAMMPS pulls harder.

Parameter mapping (checked in the LAMMPS source, GRANULAR/gran_sub_mod_*.cpp):

* Hertz: LAMMPS k = (4/3) E_eff, E_eff = mix_stiffnessE(E,E,nu,nu)
  = 1/((1-nu^2)/E + (1-nu^2)/E) = E/(2(1-nu^2)) = granmech's M, and F = k a delta,
  a = sqrt(R_eff delta), R_eff = R_i R_j/(R_i+R_j) = R_red.  So pass E = Y, nu.
* Adhesion: LAMMPS dmt F_pulloff = 4 pi cohesion R_eff, so cohesion = granmech's gamma
  (0.05 J/m^2) gives f_adh = 4 pi R_red gamma exactly.  (LAMMPS calls cohesion the
  "surface energy"; granmech's gamma is twice the specific surface energy; the
  formulas are the same, only the names differ.)
* Damping: LAMMPS viscoelastic F_damp = -eta_n0 * m_eff * a * v_nn, v_nn = (v_i-v_j).n
  = -delta_dot, m_eff = m_i m_j/(m_i+m_j).  granmech: (4/3) M a A delta_dot.  So
  eta_n0 = (4/3) M A / m_eff  [1/(m s)], per type pair (m_eff is a pair property).

Measured: restitution = outgoing / incoming relative normal speed; contact time =
first touch to separation, each crossing of delta = 0 located by linear
interpolation between the two steps around it; max overlap; stuck (the pair
does not separate: in contact with negative energy, which damping can only
lower).  Sticking velocity: bisection on v.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.environ.get("LAMMPS_VENV", os.path.join(HERE, ".venv-lammps"))


def _reexec_in_venv() -> None:
    """Make sure we run in the LAMMPS venv with its lib/ on LD_LIBRARY_PATH."""
    lib = os.path.join(VENV, "lib")
    py = os.path.join(VENV, "bin", "python")
    in_venv = os.path.realpath(sys.prefix) == os.path.realpath(VENV)
    has_lib = lib in os.environ.get("LD_LIBRARY_PATH", "").split(":")
    if in_venv and has_lib:
        return
    if not os.path.exists(py):
        sys.exit(f"LAMMPS venv not found at {VENV}: run bash benchmarks/lammps_setup.sh")
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    os.execve(py, [py, os.path.abspath(__file__)] + sys.argv[1:], env)


# --------------------------------------------------------------------- model
class Grain:
    """docs/model.md §1 silica defaults, SI."""

    def __init__(self, radius=0.76e-6, density=2000.0, youngs_modulus=54e9, poisson_ratio=0.17,
                 gamma=0.05, A=3e-10):
        self.radius, self.density = radius, density
        self.youngs_modulus, self.poisson_ratio = youngs_modulus, poisson_ratio
        self.gamma, self.A = gamma, A

    @property
    def mass(self):
        return self.density * 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def m_eff(self):
        return 0.5 * self.mass

    @property
    def R_red(self):
        return 0.5 * self.radius

    @property
    def M(self):
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio**2))

    @property
    def f_adh(self):
        return 4.0 * math.pi * self.R_red * self.gamma

    @property
    def eta_n0(self):
        """LAMMPS viscoelastic damping coefficient giving granmech's (4/3) M a A delta_dot."""
        return 4.0 / 3.0 * self.M * self.A / self.m_eff

    def hertz_time(self, v):
        c = 2.0 * 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9) * (15.0 / 16.0) ** 0.4
        return c * (self.m_eff**2 / (self.R_red * self.M**2 * v)) ** 0.2

    def energy(self, delta, delta_dot):
        u = 8.0 / 15.0 * self.M * math.sqrt(self.R_red) * max(delta, 0.0) ** 2.5 - self.f_adh * delta
        return 0.5 * self.m_eff * delta_dot**2 + u


def adhesion_table(path: str, f_adh: float, rc: float, r_lo: float, n: int = 101,
                   keyword: str = "ADH") -> None:
    """Write a pair_style table file with the constant DMT pull-off force -f_adh for
    r_lo <= r < rc (energy f_adh (r - rc)); linear interpolation of a constant
    table returns the constant exactly."""
    with open(path, "w") as fh:
        fh.write(f"# constant DMT adhesion, f_adh = {f_adh!r} N for r < {rc!r} m\n{keyword}\n")
        fh.write(f"N {n} R {r_lo!r} {rc!r}\n\n")
        for i in range(n):
            r = r_lo + (rc - r_lo) * i / (n - 1)
            fh.write(f"{i + 1} {r!r} {f_adh * (r - rc)!r} {-f_adh!r}\n")


def pair_commands(g: Grain, model: str, workdir: str, adhesion: str = "table") -> list[str]:
    """pair_style / pair_coeff lines for one atom type of grains.

    model 'spec': granular hertz/material + viscoelastic + limit_damping, plus the
    constant pull-off from pair_style table (hybrid/overlay).  (pair_style lepton
    with "fa*(r-rc)", adhesion='lepton', is exact but ~200x slower per pair (measured); the
    table, which LAMMPS stores as f/r interpolated linearly in r^2, reproduces the
    constant to ~5e-8 relative.)
    model 'dmt': the built-in dmt normal model (damping not clipped).
    """
    E, nu, eta = g.youngs_modulus, g.poisson_ratio, g.eta_n0
    rc = 2.0 * g.radius
    nofric = "tangential linear_nohistory 0.0 0.0"
    if model == "spec" and adhesion == "lepton":
        return [f"pair_style hybrid/overlay granular lepton {rc!r}",
                f"pair_coeff 1 1 granular hertz/material {E!r} {eta!r} {nu!r} "
                f"damping viscoelastic {nofric} limit_damping",
                f'pair_coeff 1 1 lepton "fa*(r-rc);fa={g.f_adh!r};rc={rc!r}" {rc!r}']
    if model == "spec":
        table = os.path.join(workdir, "adhesion.table")
        adhesion_table(table, g.f_adh, rc, 0.5 * rc)
        return ["pair_style hybrid/overlay granular table linear 1000",
                f"pair_coeff 1 1 granular hertz/material {E!r} {eta!r} {nu!r} "
                f"damping viscoelastic {nofric} limit_damping",
                f"pair_coeff 1 1 table {table} ADH {rc!r}"]
    if model == "dmt":
        return ["pair_style granular",
                f"pair_coeff 1 1 dmt {E!r} {eta!r} {nu!r} {g.gamma!r} damping viscoelastic {nofric}"]
    raise ValueError(f"model must be 'spec' or 'dmt', got {model!r}")


# ------------------------------------------------------------------ one run
def collide(g: Grain, v: float, dt: float = 1e-12, model: str = "spec", t_max_factor: float = 12.0,
            gap_steps: float = 5.37, samples_per_tc: int = 400, adhesion: str = "table") -> dict:
    """Head-on collision at relative speed v [m/s]; returns restitution, contact_time, ...

    No per-step trace is needed for the interpolated crossing times: before the
    touch no force acts, so the line through the two steps around the touch is
    the free flight, crossing delta = 0 at t_in = gap/v; after separation
    likewise (the first step with delta <= 0 has zero force, so the velocity
    from the last contact half step on is the final one), so the interpolated
    separation time is t_K + delta_K / w_final from any step K after it.
    max_overlap is sampled every t_c/samples_per_tc (relative error ~1e-5).
    """
    from lammps import lammps

    R = g.radius
    gap = gap_steps * v * dt                 # touch after ~5 steps
    x0 = R + 0.5 * gap
    L = 40.0 * R
    workdir = tempfile.mkdtemp(prefix="lmpcol_")
    lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        cmds = [
            "units si", "atom_style sphere", "atom_modify map array", "dimension 3",
            "boundary f f f", "comm_modify vel yes",
            f"region box block {-L!r} {L!r} {-L!r} {L!r} {-L!r} {L!r}",
            "create_box 1 box",
            f"create_atoms 1 single {-x0!r} 0.0 0.0",
            f"create_atoms 1 single {x0!r} 0.0 0.0",
            f"set type 1 diameter {2.0 * R!r}",
            f"set type 1 density {g.density!r}",
            f"set atom 1 vx {0.5 * v!r}",
            f"set atom 2 vx {-0.5 * v!r}",
            *pair_commands(g, model, workdir, adhesion),
            f"neighbor {0.3 * R!r} bin", "neigh_modify every 1 delay 0 check yes",
            "fix integ all nve/sphere",
            f"timestep {dt!r}",
            "variable d equal x[2]-x[1]",
            "variable w equal vx[2]-vx[1]",
            "thermo 0",
            "run 0",
        ]
        lmp.commands_list(cmds)
        mass = lmp.extract_atom("rmass")[0]
        d0 = lmp.extract_variable("d", None, 0)
        w0 = lmp.extract_variable("w", None, 0)
        gap = d0 - 2.0 * R                  # the gap LAMMPS really has
        tc = g.hertz_time(v)
        chunk = max(20, int(tc / samples_per_tc / dt))
        n_max = int(t_max_factor * tc / dt) + int(2 * gap_steps) + 10
        done, stuck, nsteps, dmax = False, False, 0, -gap
        while nsteps < n_max:
            lmp.command(f"run {chunk} pre no post no")
            nsteps += chunk
            d = lmp.extract_variable("d", None, 0)
            w = lmp.extract_variable("w", None, 0)
            delta = 2.0 * R - d
            dmax = max(dmax, delta)
            if delta < 0 and w > 0:
                done = True
                break
            if delta > 0 and g.energy(delta, -w) < 0:
                stuck = True
                break
    finally:
        lmp.close()
        shutil.rmtree(workdir, ignore_errors=True)
    out = {"v": v, "dt": dt, "model": model, "mass": mass, "max_overlap": dmax, "steps": nsteps}
    if stuck:
        out.update(restitution=0.0, contact_time=math.inf, stuck=True)
        return out
    if not done:
        raise RuntimeError(f"v={v}: no separation and no bound state after {nsteps} steps")
    t_in = gap / (-w0)
    t_out = nsteps * dt + delta / w
    out.update(restitution=w / (-w0), contact_time=t_out - t_in, stuck=False)
    return out


def sticking_velocity(g: Grain, dt: float = 1e-12, model: str = "spec", v_lo: float = 0.01,
                      v_hi: float = 5.0, rel: float = 1e-5) -> float:
    """Largest relative speed at which the pair sticks, by bisection (relative tolerance rel)."""
    if g.gamma == 0.0:
        return 0.0
    if not collide(g, v_lo, dt, model)["stuck"]:
        return 0.0
    while collide(g, v_hi, dt, model)["stuck"]:
        v_lo, v_hi = v_hi, 2.0 * v_hi
    while v_hi - v_lo > rel * v_hi:
        vm = 0.5 * (v_lo + v_hi)
        if collide(g, vm, dt, model)["stuck"]:
            v_lo = vm
        else:
            v_hi = vm
    return 0.5 * (v_lo + v_hi)


SPEEDS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)


def run_table(g: Grain, speeds=SPEEDS, dt=1e-12, model="spec", sticking=True, rel=1e-5) -> dict:
    res = {"model": model, "dt": dt, "grain": dict(g.__dict__), "eta_n0": g.eta_n0,
           "f_adh": g.f_adh, "collisions": {}}
    for v in speeds:
        r = collide(g, v, dt, model)
        res["collisions"][repr(v)] = {k: r[k] for k in ("restitution", "contact_time", "stuck",
                                                        "max_overlap")}
    if sticking:
        res["sticking_velocity"] = sticking_velocity(g, dt, model, rel=rel)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=("spec", "dmt"), default="spec")
    ap.add_argument("--gamma", type=float, default=0.05, help="J/m^2 (granmech gamma = LAMMPS cohesion)")
    ap.add_argument("--A", type=float, default=3e-10, help="viscoelastic time [s]")
    ap.add_argument("--dt", type=float, default=1e-12, help="time step [s]")
    ap.add_argument("--speeds", type=float, nargs="*", default=list(SPEEDS))
    ap.add_argument("--no-sticking", action="store_true")
    ap.add_argument("--rel", type=float, default=1e-5, help="bisection tolerance (relative)")
    ap.add_argument("--json", help="write the result here")
    a = ap.parse_args(argv)
    g = Grain(gamma=a.gamma, A=a.A)
    res = run_table(g, a.speeds, a.dt, a.model, sticking=not a.no_sticking, rel=a.rel)
    text = json.dumps(res, indent=1)
    if a.json:
        with open(a.json, "w") as fh:
            fh.write(text + "\n")
    print(text)


if __name__ == "__main__":
    _reexec_in_venv()
    main()
