#!/usr/bin/env python3
"""LAMMPS data file + input deck for a granmech configuration, and a timed run.

The peer benchmark of issue 7: the same bodies (grains, type 1, and the
radius-3R projectile, type 2) in LAMMPS from PyPI with the closest built-in
model to docs/model.md §2, run on 2 MPI ranks; the log's loop time and time breakdown
give LAMMPS' throughput in grain-steps/s (bodies x steps / loop time, the
projectile counted as a body as granmech's ``grain_steps_per_s`` does).

Runs under the main python (numpy); LAMMPS itself is started as
``<venv>/bin/mpirun -np 2 <venv>/bin/lmp`` with ``LD_LIBRARY_PATH=<venv>/lib``
(``bash benchmarks/lammps_setup.sh`` makes the venv).  Self-test on a packing
made here (jittered, diluted simple-cubic lattice at phi ~ 0.27, contacts at
delta_equ)::

    python3 benchmarks/lammps_deck.py --n 5000 --steps 2000 --np 2

Model mapping (docs/model.md §2 -> ``pair_style granular``; per type pair, with that
pair's R_red and m_eff; checked in LAMMPS' GRANULAR/gran_sub_mod_*.cpp)
------------------------------------------------------------------------
normal  ``dmt E=Y eta_n0 nu cohesion=gamma``, ``damping viscoelastic``:
    Hertz (4/3) E_eff a delta with E_eff = E/(2(1-nu^2)) = M, pull-off
    4 pi gamma R_eff = f_adh; damping eta_n0 m_eff a delta_dot equals granmech's
    (4/3) M a A delta_dot for eta_n0 = (4/3) M A / m_eff.  Exact, except that
    LAMMPS does not clip Hertz + damping at zero (``limit_damping`` is refused
    with a cohesive model), so at the end of each rebound, where
    delta + A delta_dot < 0, LAMMPS pulls harder than granmech (restitution 0.3-2 %
    lower, see README).
sliding ``tangential linear_nohistory x_gamma_t mu_s``: |F_t| =
    min(mu_s Fncrit, x_gamma_t eta_n0 m_eff a |v_t|), Fncrit = Hertz + f_adh
    (DMT), v_t with the same rotation terms as granmech.  granmech: min(G pi a^2/2,
    eta_slide |v_t|).  Matched at delta_equ (Fncrit = 2 f_adh):
    mu_s = G pi a_equ^2/2 / (2 f_adh) (= 13.8 for silica grain pairs),
    x_gamma_t = eta_slide / (eta_n0 m_eff a_equ).  Elsewhere the LAMMPS
    threshold is (Hertz + f_adh) mu_s instead of ~delta, and its viscous
    coefficient grows as a = sqrt(R_red delta) instead of being constant.
    LAMMPS' contact point for the torque is R_i - delta/2 from i (the same
    as granmech's a_i for equal radii; also angular-momentum conserving), and its
    v_t uses the lever arms R_i, R_j (granmech: a_i, a_j; O(delta/R)).
rolling ``rolling sds k_r gamma_r mu_r``: torque R_eff n x F_r, F_r =
    -k_r xi_r - gamma_r v_rl capped at mu_r Fncrit, v_rl = R_eff (w_i - w_j) x n
    (the same rolling velocity as granmech).  granmech: min(2 f_adh xi, eta_roll
    |w_r|), no spring.  gamma_r = eta_roll / R_eff^2, mu_r = xi / R_eff (cap =
    2 f_adh xi at delta_equ).  LAMMPS needs k_r > 0 (it divides by it):
    k_r = 2 f_adh / R_eff, the Dominik & Tielens picture in which the torque
    reaches its cap after a rolling displacement xi.
twisting ``twisting sds k_t gamma_t mu_t``: torque -k_t theta - gamma_t w_tw
    capped at mu_t Fncrit.  granmech: min(G a^3/(3 pi), eta_twist |w_tw|).
    gamma_t = eta_twist, mu_t = G a_equ^3/(3 pi) / (2 f_adh), k_t (> 0
    needed) = cap / (xi / a_equ), i.e. the cap is reached when the rim of the
    contact has slipped by xi.  (``twisting marshall`` derives its spring from
    the tangential model's k, which ``linear_nohistory`` does not have, so it
    cannot be used here.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
VENV = os.environ.get("LAMMPS_VENV", os.path.join(HERE, ".venv-lammps"))


@dataclass(frozen=True)
class Silica:
    """The material numbers the deck needs (SI), taken from a granmech Material
    (:func:`material_from_granmech`; :func:`default_material` for the defaults)."""

    radius: float
    density: float
    youngs_modulus: float
    poisson_ratio: float
    gamma: float
    xi: float
    A: float
    eta_slide: float
    eta_roll: float
    eta_twist: float

    @property
    def M(self):
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio**2))

    @property
    def G(self):
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


def material_from_granmech(mat) -> Silica:
    """A :class:`Silica` from a granmech.material.Material (duck-typed)."""
    return Silica(**{k: getattr(mat, k) for k in Silica.__dataclass_fields__})


def default_material() -> Silica:
    """granmech's default material (docs/model.md §1 and its friction regularisation)."""
    from granmech.material import Material

    return material_from_granmech(Material())


def pair_parameters(mat: Silica, ri: float, rj: float, mi: float, mj: float) -> dict:
    """The pair_style granular coefficients of one type pair (see module docstring)."""
    R_red = ri * rj / (ri + rj)
    m_eff = mi * mj / (mi + mj)
    M, G = mat.M, mat.G
    f_adh = 4.0 * math.pi * R_red * mat.gamma
    d_equ = (9.0 * math.pi**2 * mat.gamma**2 * R_red / M**2) ** (1.0 / 3.0)
    a_equ = math.sqrt(R_red * d_equ)
    fncrit_equ = 2.0 * f_adh          # Hertz(d_equ) = f_adh, Fncrit = Hertz + f_adh
    eta_n0 = 4.0 / 3.0 * M * mat.A / m_eff
    slide_cap = G * math.pi * a_equ**2 / 2.0
    twist_cap = G * a_equ**3 / (3.0 * math.pi)
    mu_s = slide_cap / fncrit_equ
    x_gamma_t = mat.eta_slide / (eta_n0 * m_eff * a_equ) if eta_n0 > 0 else 0.0
    mu_r = mat.xi / R_red
    p = {
        "R_red": R_red, "m_eff": m_eff, "f_adh": f_adh, "delta_equ": d_equ, "a_equ": a_equ,
        "E": mat.youngs_modulus, "nu": mat.poisson_ratio, "cohesion": mat.gamma, "eta_n0": eta_n0,
        "x_gamma_t": x_gamma_t, "mu_s": mu_s,
        "k_roll": mu_r * fncrit_equ / mat.xi, "gamma_roll": mat.eta_roll / R_red**2, "mu_roll": mu_r,
        "k_twist": twist_cap / (mat.xi / a_equ), "gamma_twist": mat.eta_twist,
        "mu_twist": twist_cap / fncrit_equ,
    }
    return p


def pair_coeff_line(i: int, j: int, p: dict) -> str:
    g = lambda x: f"{x:.12g}"  # noqa: E731
    return (f"pair_coeff {i} {j} dmt {g(p['E'])} {g(p['eta_n0'])} {g(p['nu'])} {g(p['cohesion'])} "
            f"damping viscoelastic "
            f"tangential linear_nohistory {g(p['x_gamma_t'])} {g(p['mu_s'])} "
            f"rolling sds {g(p['k_roll'])} {g(p['gamma_roll'])} {g(p['mu_roll'])} "
            f"twisting sds {g(p['k_twist'])} {g(p['gamma_twist'])} {g(p['mu_twist'])}")


# ------------------------------------------------------------------ writing
def write_data(path: str, positions, radii, masses, types, velocities, lx: float, ly: float,
               zlo: float, zhi: float, omega=None, z_margin: float | None = None) -> dict:
    """LAMMPS data file, atom_style sphere (``id type diameter density x y z``), with
    velocities (``id vx vy vz wx wy wz``).  x, y are wrapped into [0, lx), [0, ly);
    the z extent is [zlo, zhi] widened to hold every centre plus ``z_margin``
    (default 10 R_max) so that nothing is lost through the fixed z faces."""
    x = np.asarray(positions, dtype=np.float64).copy()
    r = np.asarray(radii, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)
    t = np.asarray(types, dtype=np.int64)
    v = np.asarray(velocities, dtype=np.float64)
    w = np.zeros_like(v) if omega is None else np.asarray(omega, dtype=np.float64)
    n = len(x)
    if not (x.shape == (n, 3) and v.shape == (n, 3) and w.shape == (n, 3) and r.shape == (n,)
            and m.shape == (n,) and t.shape == (n,)):
        raise ValueError("positions/velocities/omega must be (N,3), radii/masses/types (N,)")
    if np.any(r <= 0) or np.any(m <= 0) or np.any(t < 1):
        raise ValueError("radii and masses must be > 0 and types >= 1")
    x[:, 0] = np.mod(x[:, 0], lx)
    x[:, 1] = np.mod(x[:, 1], ly)
    x[:, 0][x[:, 0] >= lx] = 0.0
    x[:, 1][x[:, 1] >= ly] = 0.0
    margin = 10.0 * float(r.max()) if z_margin is None else z_margin
    zlo_b = min(zlo, float((x[:, 2] - r).min()) - margin)
    zhi_b = max(zhi, float((x[:, 2] + r).max()) + margin)
    dens = m / (4.0 / 3.0 * math.pi * r**3)
    ntypes = int(t.max())
    with open(path, "w") as fh:
        fh.write("granmech configuration (SI), atom_style sphere\n\n")
        fh.write(f"{n} atoms\n{ntypes} atom types\n\n")
        fh.write("0.0 %.17g xlo xhi\n0.0 %.17g ylo yhi\n%.17g %.17g zlo zhi\n\n"
                 % (lx, ly, zlo_b, zhi_b))
        fh.write("Atoms # sphere\n\n")
        for k in range(n):
            fh.write("%d %d %.17g %.17g %.17g %.17g %.17g\n"
                     % (k + 1, t[k], 2.0 * r[k], dens[k], x[k, 0], x[k, 1], x[k, 2]))
        fh.write("\nVelocities\n\n")
        for k in range(n):
            fh.write("%d %.17g %.17g %.17g %.17g %.17g %.17g\n"
                     % (k + 1, v[k, 0], v[k, 1], v[k, 2], w[k, 0], w[k, 1], w[k, 2]))
    return {"n": n, "ntypes": ntypes, "zlo": zlo_b, "zhi": zhi_b}


def write_input(path: str, data_file: str, mat: Silica, radii, masses, types, steps: int,
                dt: float = 1e-10, skin: float | None = None, neighbor_style: str = "bin",
                thermo: int = 500, zboundary: str = "f", processors: str | None = None) -> dict:
    """The input deck: the closest built-in model (module docstring), ``fix nve/sphere``,
    ``boundary p p f``, neighbour skin 0.15 R, ``timestep dt``, ``run steps``.
    neighbor_style: 'bin' or 'multi' (collections by type, for the big projectile).
    processors: e.g. '2 1 1' for the LAMMPS processors command (default: LAMMPS' choice,
    which for a cubic box on 2 ranks splits in z)."""
    r = np.asarray(radii, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)
    t = np.asarray(types, dtype=np.int64)
    kinds = {}
    for ty in np.unique(t):
        sel = t == ty
        rr, mm = float(r[sel][0]), float(m[sel][0])
        if not (np.allclose(r[sel], rr, rtol=1e-12) and np.allclose(m[sel], mm, rtol=1e-12)):
            raise ValueError(f"type {ty}: all bodies of a type must have one radius and mass "
                             "(the pair coefficients are per type pair)")
        kinds[int(ty)] = (rr, mm)
    R = min(rr for rr, _ in kinds.values())
    skin = 0.15 * R if skin is None else skin
    lines = [
        "# granmech peer benchmark: closest LAMMPS built-in model to docs/model.md §2 (see lammps_deck.py)",
        "units si", "atom_style sphere", "dimension 3", f"boundary p p {zboundary}",
        "comm_modify vel yes",
        *([f"processors {processors}"] if processors else []),
        f"read_data {data_file}",
        "pair_style granular",
    ]
    params = {}
    tys = sorted(kinds)
    for a in tys:
        for b in tys:
            if b < a:
                continue
            p = pair_parameters(mat, kinds[a][0], kinds[b][0], kinds[a][1], kinds[b][1])
            params[f"{a}-{b}"] = p
            lines.append(pair_coeff_line(a, b, p))
    if neighbor_style == "multi":
        lines.append(f"neighbor {float(skin):.17g} multi")
        lines.append("neigh_modify every 1 delay 0 check yes collection/type "
                     f"{len(tys)} " + " ".join(str(x) for x in tys))
        lines.append("comm_modify mode multi vel yes")
    else:
        lines.append(f"neighbor {float(skin):.17g} bin")
        lines.append("neigh_modify every 1 delay 0 check yes")
    lines += [
        "fix integ all nve/sphere",
        f"timestep {float(dt):.17g}",
        "thermo_style custom step atoms ke cpu",
        "thermo_modify lost warn norm no flush yes",
        f"thermo {thermo}",
        f"run {int(steps)}",
    ]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return {"pair_parameters": params, "skin": skin, "neighbor_style": neighbor_style}


def write_deck(workdir: str, positions, radii, masses, types, velocities, lx, ly, zlo, zhi,
               steps: int, mat: Silica | None = None, omega=None, **kw) -> dict:
    """data.granmech + in.granmech in workdir; returns what was written."""
    mat = mat or default_material()
    os.makedirs(workdir, exist_ok=True)
    info = write_data(os.path.join(workdir, "data.granmech"), positions, radii, masses, types,
                      velocities, lx, ly, zlo, zhi, omega=omega)
    info.update(write_input(os.path.join(workdir, "in.granmech"), "data.granmech", mat, radii,
                            masses, types, steps, **kw))
    info["workdir"] = workdir
    return info


# ------------------------------------------------------------------ running
def lammps_env() -> dict:
    env = dict(os.environ)
    lib = os.path.join(VENV, "lib")
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def run_deck(workdir: str, np_ranks: int = 2, timeout: float | None = None) -> dict:
    """Run in.granmech in workdir on np_ranks MPI ranks; parse log.lammps."""
    lmp = os.path.join(VENV, "bin", "lmp")
    if not os.path.exists(lmp):
        raise SystemExit(f"no LAMMPS venv at {VENV}: run  bash benchmarks/lammps_setup.sh")
    cmd = [lmp, "-in", "in.granmech", "-log", "log.lammps", "-nocite", "-screen", "none"]
    if np_ranks > 1:
        cmd = [os.path.join(VENV, "bin", "mpirun"), "-np", str(np_ranks)] + cmd
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=workdir, env=lammps_env(), capture_output=True, text=True,
                          timeout=timeout)
    wall = time.perf_counter() - t0
    log_path = os.path.join(workdir, "log.lammps")
    text = open(log_path).read() if os.path.exists(log_path) else ""
    if proc.returncode != 0:
        tail = (text[-3000:] or proc.stderr[-3000:] or proc.stdout[-3000:])
        raise RuntimeError(f"LAMMPS failed (rc {proc.returncode}):\n{tail}")
    res = parse_log(text)
    res["wall_s_total"] = wall
    res["command"] = " ".join(cmd)
    return res


_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_ROW = re.compile(r"^(Pair|Bond|Kspace|Neigh|Comm|Output|Modify|Other)\s*\|(.*)$")


def parse_log(text: str) -> dict:
    """Loop time, steps, atoms, the MPI task timing breakdown (avg seconds and %
    of total per section) and grain-steps/s of the last run in a LAMMPS log."""
    loops = list(_LOOP.finditer(text))
    if not loops:
        raise ValueError("no 'Loop time' line in the LAMMPS log")
    m = loops[-1]
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    split = {}
    for line in text[m.end():].splitlines():
        mm = _ROW.match(line.strip())
        if mm:
            cols = [c.strip() for c in mm.group(2).split("|")]
            nums = [c for c in cols if c]
            if mm.group(1) == "Other":
                split["Other"] = {"avg_s": float(nums[0]), "percent": float(nums[-1])}
            else:
                split[mm.group(1)] = {"min_s": float(cols[0]), "avg_s": float(cols[1]),
                                      "max_s": float(cols[2]), "percent": float(cols[4])}
        elif split and line.startswith("Nlocal"):
            break
    cpu = re.search(r"([0-9.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads", text[m.end():])
    lost = re.findall(r"Lost atoms: original (\d+) current (\d+)", text)
    neigh = re.search(r"Neighbor list builds = (\d+)", text[m.end():])
    dang = re.search(r"Dangerous builds = (\d+)", text[m.end():])
    res = {"loop_time_s": loop, "procs": procs, "steps": steps, "atoms": atoms,
           "grain_steps_per_s": atoms * steps / loop if loop > 0 else math.inf,
           "time_split": split,
           "cpu_use_percent": float(cpu.group(1)) if cpu else None,
           "neighbor_builds": int(neigh.group(1)) if neigh else None,
           "dangerous_builds": int(dang.group(1)) if dang else None}
    if lost:
        res["lost_atoms"] = int(lost[-1][0]) - int(lost[-1][1])
    return res


def run_lammps(positions, radii, masses, types, velocities, lx, ly, zlo, zhi, steps: int,
               workdir: str, mat: Silica | None = None, np_ranks: int = 2, omega=None,
               timeout: float | None = None, **kw) -> dict:
    """Write the deck for this configuration and run it; returns the parsed timing."""
    info = write_deck(workdir, positions, radii, masses, types, velocities, lx, ly, zlo, zhi,
                      steps, mat=mat, omega=omega, **kw)
    res = run_deck(workdir, np_ranks=np_ranks, timeout=timeout)
    res["deck"] = {k: v for k, v in info.items() if k != "pair_parameters"}
    res["pair_parameters"] = info["pair_parameters"]
    return res


# ------------------------------------------------------------- test packing
def lattice_packing(n: int = 5000, phi: float = 0.27, mat: Silica | None = None, seed: int = 1,
                    jitter: float = 0.1, projectile: bool = True, v: float = 30.0) -> dict:
    """A porous-ish packing for the self-test: a simple-cubic lattice of spacing
    2R - delta_equ (neighbours touch at the equilibrium overlap) diluted at random
    to phi (the lattice alone is phi = 0.52 at this spacing), each centre jittered
    by +-jitter*delta_equ, in a periodic box of side L = (n V_grain / phi)^(1/3);
    plus (optionally) the radius-3R, mass-27m projectile 0.5 R above the top,
    moving down at v."""
    mat = mat or default_material()
    R = mat.radius
    rng = np.random.default_rng(seed)
    M = mat.M
    d_equ = (9.0 * math.pi**2 * mat.gamma**2 * (R / 2) / M**2) ** (1.0 / 3.0)
    a = 2.0 * R - d_equ
    vg = 4.0 / 3.0 * math.pi * R**3
    L = (n * vg / phi) ** (1.0 / 3.0)
    k = max(2, int(round(L / a)))
    L = float(L)
    L = k * a                                   # periodic lattice fits the box exactly
    sites = np.stack(np.meshgrid(np.arange(k), np.arange(k), np.arange(k), indexing="ij"),
                     axis=-1).reshape(-1, 3)
    if n > len(sites):
        raise ValueError(f"phi = {phi} too high for the lattice (at most {len(sites)} sites)")
    keep = rng.choice(len(sites), size=n, replace=False)
    x = (sites[keep] + 0.5) * a
    x += rng.uniform(-jitter * d_equ, jitter * d_equ, size=x.shape)
    mass = mat.density * vg
    pos, rad, mas, typ = [x], [np.full(n, R)], [np.full(n, mass)], [np.ones(n, dtype=int)]
    vel = [np.zeros((n, 3))]
    if projectile:
        rp = 3.0 * R
        top = float(x[:, 2].max()) + R
        pos.append(np.array([[0.5 * L, 0.5 * L, top + 0.5 * R + rp]]))
        rad.append(np.array([rp])); mas.append(np.array([27.0 * mass]))
        typ.append(np.array([2])); vel.append(np.array([[0.0, 0.0, -v]]))
    return {"positions": np.concatenate(pos), "radii": np.concatenate(rad),
            "masses": np.concatenate(mas), "types": np.concatenate(typ),
            "velocities": np.concatenate(vel), "lx": L, "ly": L, "zlo": 0.0, "zhi": L,
            "phi": n * vg / L**3, "coordination": _coordination(x, L, 2.0 * R)}


def _coordination(x, L, cut):
    from scipy.spatial import cKDTree
    tree = cKDTree(np.mod(x, L), boxsize=[L, L, L * 10])
    pairs = tree.query_pairs(cut, output_type="ndarray")
    return 2.0 * len(pairs) / len(x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--phi", type=float, default=0.27)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--np", type=int, default=2, dest="np_ranks")
    ap.add_argument("--dt", type=float, default=1e-10)
    ap.add_argument("--neighbor", choices=("bin", "multi"), default="bin")
    ap.add_argument("--processors", default=None, help="e.g. '2 1 1'")
    ap.add_argument("--workdir", default=os.path.join(HERE, "_lammps_runs", "selftest"))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    pk = lattice_packing(a.n, a.phi)
    print(f"packing: {a.n} grains + projectile, phi = {pk['phi']:.3f}, "
          f"side = {pk['lx'] / default_material().radius:.1f} R, coordination {pk['coordination']:.2f}")
    res = run_lammps(pk["positions"], pk["radii"], pk["masses"], pk["types"], pk["velocities"],
                     pk["lx"], pk["ly"], pk["zlo"], pk["zhi"], a.steps, a.workdir,
                     np_ranks=a.np_ranks, dt=a.dt, neighbor_style=a.neighbor,
                     processors=a.processors)
    split = ", ".join(f"{k} {v['percent']:.1f}%" for k, v in res["time_split"].items())
    print(f"LAMMPS {res['procs']} ranks, {res['steps']} steps, {res['atoms']} atoms: "
          f"loop {res['loop_time_s']:.3f} s, {res['grain_steps_per_s']:.3e} grain-steps/s; {split}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
