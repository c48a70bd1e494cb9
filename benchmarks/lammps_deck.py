#!/usr/bin/env python3
"""LAMMPS data file + input deck for a granmech configuration, and a timed run.

The peer benchmark of issue 7: the same bodies (grains, type 1, and the
radius-3R projectile, type 2) in LAMMPS from PyPI with the closest built-in
model to docs/model.md §2, run on 2 MPI ranks; the log's loop time and time breakdown
give LAMMPS' throughput in grain-steps/s (bodies x steps / loop time, the
projectile counted as a body as granmech's ``grain_steps_per_s`` does).

Runs under the main python (numpy); LAMMPS itself is started as
``<venv>/bin/mpirun -np 2 -bind-to core <venv>/bin/lmp`` with ``LD_LIBRARY_PATH=<venv>/lib``
(``bash benchmarks/lammps_setup.sh`` makes the venv).  Self-test on a packing
made here (jittered, diluted simple-cubic lattice at phi ~ 0.27, contacts at
delta_equ)::

    python3 benchmarks/lammps_deck.py --n 5000 --steps 2000 --np 2
    python3 benchmarks/lammps_deck.py --n 3000 --steps 100 --neighbor bin,multi   # same physics?

The deck is tuned as for a production run: ``neighbor <skin> multi`` with one
collection per radius (``neigh_modify collection/type``; pair_style granular
gives each type the cut-off of its radius, so the grains' bins and stencils
are not those of the radius-3R projectile), ``comm_modify mode multi``,
``processors * * 1`` (a slab is cut in x and y only), ranks pinned with
``mpirun -bind-to core`` (MPICH hydra), bodies held fixed (a support) left out
of ``fix nve/sphere``.  :func:`parse_log` reads the timer breakdown, the
neighbour-list styles LAMMPS chose ("Neighbor list info"), the processor grid,
the version and the first and last kinetic energies.  A state read from a data
file (a granmech checkpoint at t > 0 included) starts LAMMPS' rolling and
twisting springs, its only contact history, at zero; granmech's laws keep none.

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
#: processors grid of the tuned deck: a slab target is cut in x and y only, so
#: that no rank holds the whole impact zone (the top of the slab) alone
DEFAULT_GRID = "* * 1"
#: neighbour style of the tuned deck: bins per collection of equal radii, so the
#: radius-3R projectile does not set the bin size and stencil of every grain
DEFAULT_NEIGHBOR = "multi"
#: process binding of MPICH's hydra launcher (``mpirun -bind-to``); "none": unbound
DEFAULT_BIND = "core"
DATA_FILE, INPUT_FILE, LOG_FILE = "data.granmech", "in.granmech", "log.lammps"


def lammps_types(types) -> tuple[np.ndarray, np.ndarray]:
    """(the granmech types present, sorted; every body's LAMMPS type 1..K).  LAMMPS
    needs every type from 1 to K to hold bodies, since each needs its pair
    coefficients, so granmech types 1, 3 become LAMMPS types 1, 2."""
    t = np.asarray(types, dtype=np.int64)
    present = np.unique(t)
    return present, np.searchsorted(present, t) + 1


def type_kinds(radii, masses, types) -> dict:
    """{LAMMPS type: (radius [m], mass [kg])}; refuses a type whose bodies differ
    (the pair coefficients are per type pair)."""
    r = np.asarray(radii, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)
    _, lt = lammps_types(types)
    kinds = {}
    for ty in np.unique(lt):
        sel = lt == ty
        rr, mm = float(r[sel][0]), float(m[sel][0])
        if not (np.allclose(r[sel], rr, rtol=1e-12) and np.allclose(m[sel], mm, rtol=1e-12)):
            raise ValueError(f"type {ty}: all bodies of a type must have one radius and mass "
                             "(the pair coefficients are per type pair)")
        kinds[int(ty)] = (rr, mm)
    return kinds


def radius_collections(kinds: dict) -> list[list[int]]:
    """The LAMMPS types grouped by equal radius, smallest first: the collections of
    ``neighbor multi`` (pair_style granular sets each type's cut-off from its radius)."""
    groups: list[tuple[float, list[int]]] = []
    for ty, (rr, _) in sorted(kinds.items(), key=lambda kv: kv[1][0]):
        if groups and math.isclose(groups[-1][0], rr, rel_tol=1e-12):
            groups[-1][1].append(ty)
        else:
            groups.append((rr, [ty]))
    return [tys for _, tys in groups]


def _extent(lo: float, hi: float, coord: np.ndarray, r: np.ndarray, margin: float) -> tuple[float, float]:
    """[lo, hi] widened to hold every sphere plus ``margin`` [m] (an open direction)."""
    return min(lo, float((coord - r).min()) - margin), max(hi, float((coord + r).max()) + margin)


def held_first(n: int, held=None) -> np.ndarray:
    """The order in which the data file lists the bodies: held ones first (LAMMPS
    ids 1..n_held, one ``group ... id 1:n_held`` in the deck), else as given."""
    if held is None:
        return np.arange(n)
    held = np.asarray(held, dtype=bool)
    if held.shape != (n,):
        raise ValueError(f"held must be a boolean mask of the {n} bodies")
    return np.argsort(~held, kind="stable")


def write_data(path: str, positions, radii, masses, types, velocities, lx: float, ly: float,
               zlo: float, zhi: float, omega=None, z_margin: float | None = None, held=None,
               periodic=(True, True)) -> dict:
    """LAMMPS data file, atom_style sphere (``id type diameter density x y z``), with
    velocities and angular velocities (``id vx vy vz wx wy wz``, m/s and rad/s).

    Periodic x, y are wrapped into [0, lx), [0, ly); z (and an open x or y) spans
    [zlo, zhi] widened to hold every sphere plus ``z_margin`` (default 10 R_max),
    so that nothing is lost through the fixed faces.  Bodies in ``held`` (mask)
    come first; ``order`` in the returned dict maps data-file position k (LAMMPS
    id k + 1) to the index of the body in the arrays given."""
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
    margin = 10.0 * float(r.max()) if z_margin is None else z_margin
    bounds = []
    for k, (L, per) in enumerate(zip((lx, ly), periodic)):
        if per:
            x[:, k] = np.mod(x[:, k], L)
            x[:, k][x[:, k] >= L] = 0.0
            bounds.append((0.0, float(L)))
        else:
            bounds.append(_extent(0.0, float(L), x[:, k], r, margin))
    bounds.append(_extent(zlo, zhi, x[:, 2], r, margin))
    present, lt = lammps_types(t)
    order = held_first(n, held)
    n_held = 0 if held is None else int(np.count_nonzero(held))
    dens = m / (4.0 / 3.0 * math.pi * r**3)
    with open(path, "w") as fh:
        fh.write("granmech configuration (SI), atom_style sphere\n\n")
        fh.write(f"{n} atoms\n{len(present)} atom types\n\n")
        for (lo, hi), ax in zip(bounds, "xyz"):
            fh.write(f"{lo:.17g} {hi:.17g} {ax}lo {ax}hi\n")
        fh.write("\nAtoms # sphere\n\n")
        for i, k in enumerate(order):
            fh.write("%d %d %.17g %.17g %.17g %.17g %.17g\n"
                     % (i + 1, lt[k], 2.0 * r[k], dens[k], x[k, 0], x[k, 1], x[k, 2]))
        fh.write("\nVelocities\n\n")
        for i, k in enumerate(order):
            fh.write("%d %.17g %.17g %.17g %.17g %.17g %.17g\n"
                     % (i + 1, v[k, 0], v[k, 1], v[k, 2], w[k, 0], w[k, 1], w[k, 2]))
    return {"n": n, "ntypes": len(present), "granmech_types": present.tolist(), "n_held": n_held,
            "bounds": bounds, "zlo": bounds[2][0], "zhi": bounds[2][1], "order": order}


def read_data(path: str) -> dict:
    """A data file of :func:`write_data` read back, by LAMMPS id: ``ids``, ``types``,
    ``diameter`` [m], ``density`` [kg/m^3], ``x`` (N,3) [m], ``v`` [m/s], ``omega``
    [rad/s], and ``bounds`` ((lo, hi) per axis [m])."""
    lines = open(path).read().splitlines()
    bounds = [tuple(float(w) for w in ln.split()[:2]) for ln in lines
              if ln.split()[2:3] in (["xlo"], ["ylo"], ["zlo"])]

    def section(name: str, ncol: int) -> np.ndarray:
        k = next(i for i, ln in enumerate(lines) if ln.split()[:1] == [name])
        rows = []
        for ln in lines[k + 2:]:
            if not ln.strip():
                break
            rows.append([float(w) for w in ln.split()[:ncol]])
        a = np.array(rows)
        return a[np.argsort(a[:, 0])]

    atoms, vel = section("Atoms", 7), section("Velocities", 7)
    return {"ids": atoms[:, 0].astype(int), "types": atoms[:, 1].astype(int), "diameter": atoms[:, 2],
            "density": atoms[:, 3], "x": atoms[:, 4:7], "v": vel[:, 1:4], "omega": vel[:, 4:7],
            "bounds": bounds}


def neighbor_lines(style: str, skin: float, collections: list[list[int]]) -> list[str]:
    """``neighbor``/``neigh_modify`` (and, for multi, ``comm_modify mode multi``) lines:
    a rebuild is checked every step, as granmech does (half the skin crossed)."""
    check = "neigh_modify every 1 delay 0 check yes"
    if style == "bin":
        return [f"neighbor {skin:.17g} bin", check]
    if style != "multi":
        raise ValueError(f"neighbor style must be 'bin' or 'multi', got {style!r}")
    lists = " ".join(",".join(str(t) for t in c) for c in collections)
    return [f"neighbor {skin:.17g} multi", f"{check} collection/type {len(collections)} {lists}",
            "comm_modify mode multi vel yes"]


def integration_lines(n_held: int, gravity: float) -> list[str]:
    """``fix nve/sphere`` on the moving bodies; held ones (ids 1..n_held) feel forces
    but are not integrated (granmech: zero inverse mass); gravity [m/s^2] along z."""
    if n_held:
        lines = [f"group held id 1:{n_held}", "group mobile subtract all held"]
        moving = "mobile"
    else:
        lines, moving = [], "all"
    lines.append(f"fix integ {moving} nve/sphere")
    if gravity:
        lines.append(f"fix grav {moving} gravity {abs(gravity):.17g} vector 0 0 {int(math.copysign(1, gravity))}")
    return lines


def write_input(path: str, data_file: str, mat: Silica, radii, masses, types, steps: int,
                dt: float = 1e-10, skin: float | None = None, neighbor_style: str = DEFAULT_NEIGHBOR,
                thermo: int | None = None, zboundary: str = "f", processors: str | None = DEFAULT_GRID,
                n_held: int = 0, gravity: float = 0.0, periodic=(True, True),
                final_dump: str | None = None) -> dict:
    """The input deck: the closest built-in model (module docstring), ``fix nve/sphere``,
    ``boundary p p f``, ``timestep dt`` [s], ``run steps``.

    skin : neighbour skin [m] (default 0.15 R_min); neighbor_style : 'multi' (bins per
        collection of equal radii, :func:`radius_collections`) or 'bin' (one bin size,
        set by the largest cut-off); processors : the ``processors`` grid, e.g. '* * 1'
        (None: LAMMPS' choice, which splits a cubic box in z on 2 ranks);
    n_held : the first n_held ids are held fixed; gravity : along z [m/s^2];
    thermo : thermo output every this many steps (default: first and last step only;
        translational and rotational kinetic energy [J] printed with 16 digits);
    final_dump : a file for ``id x y z vx vy vz`` of every body after the run (SI, by id)."""
    kinds = type_kinds(radii, masses, types)
    R = min(rr for rr, _ in kinds.values())
    skin = 0.15 * R if skin is None else float(skin)
    lines = [
        "# granmech peer benchmark: closest LAMMPS built-in model to docs/model.md §2 (see lammps_deck.py)",
        "units si", "atom_style sphere", "dimension 3",
        "boundary " + " ".join("p" if p else "f" for p in periodic) + f" {zboundary}",
        "comm_modify vel yes",
        *([f"processors {processors}"] if processors else []),
        f"read_data {data_file}",
        "pair_style granular",
    ]
    params = {}
    tys = sorted(kinds)
    for a in tys:
        for b in tys[tys.index(a):]:
            p = pair_parameters(mat, kinds[a][0], kinds[b][0], kinds[a][1], kinds[b][1])
            params[f"{a}-{b}"] = p
            lines.append(pair_coeff_line(a, b, p))
    collections = radius_collections(kinds)
    lines += neighbor_lines(neighbor_style, skin, collections)
    lines += integration_lines(n_held, gravity)
    lines += [
        f"timestep {float(dt):.17g}",
        "compute erot all erotate/sphere",
        "thermo_style custom step atoms ke c_erot cpu",
        "thermo_modify lost warn norm no flush yes format float %.16g",
        f"thermo {int(thermo or steps)}",
        f"run {int(steps)}",
        *([f"write_dump all custom {final_dump} id x y z vx vy vz modify sort id format float %.17g"]
          if final_dump else []),
    ]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return {"pair_parameters": params, "skin": skin, "neighbor_style": neighbor_style,
            "collections": collections, "processors": processors, "n_held": n_held, "gravity": gravity}


def write_deck(workdir: str, positions, radii, masses, types, velocities, lx, ly, zlo, zhi,
               steps: int, mat: Silica | None = None, omega=None, held=None, periodic=(True, True),
               **kw) -> dict:
    """data.granmech + in.granmech in workdir (``held``: mask of bodies held fixed;
    further keywords go to :func:`write_input`); returns what was written."""
    mat = mat or default_material()
    os.makedirs(workdir, exist_ok=True)
    info = write_data(os.path.join(workdir, DATA_FILE), positions, radii, masses, types,
                      velocities, lx, ly, zlo, zhi, omega=omega, held=held, periodic=periodic)
    info.update(write_input(os.path.join(workdir, INPUT_FILE), DATA_FILE, mat, radii, masses, types,
                            steps, n_held=info["n_held"], periodic=periodic, **kw))
    info["workdir"] = workdir
    return info


# ------------------------------------------------------------------ running
def lammps_env() -> dict:
    env = dict(os.environ)
    lib = os.path.join(VENV, "lib")
    env["LD_LIBRARY_PATH"] = lib + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def mpirun_command(np_ranks: int, bind: str | None = DEFAULT_BIND) -> list[str]:
    """``<venv>/bin/mpirun -np N [-bind-to B]`` (MPICH hydra; B 'core' pins each rank
    to one core, None or 'none' leaves the ranks to the kernel's scheduler)."""
    cmd = [os.path.join(VENV, "bin", "mpirun"), "-np", str(int(np_ranks))]
    if bind and bind != "none":
        cmd += ["-bind-to", bind]
    return cmd


def lammps_command(np_ranks: int = 2, bind: str | None = DEFAULT_BIND, input_file: str = INPUT_FILE) -> list[str]:
    """The command line of one LAMMPS run of ``input_file`` (log to log.lammps)."""
    lmp = os.path.join(VENV, "bin", "lmp")
    return mpirun_command(np_ranks, bind) + [lmp, "-in", input_file, "-log", LOG_FILE, "-nocite",
                                             "-screen", "none"]


def binding_probe(np_ranks: int = 2, bind: str | None = DEFAULT_BIND) -> dict:
    """Where mpirun puts its ranks: each rank's ``Cpus_allowed_list`` (one core per
    rank when bound), or the error; checks that ``-bind-to`` works on this machine."""
    cmd = mpirun_command(np_ranks, bind) + ["grep", "Cpus_allowed_list", "/proc/self/status"]
    try:
        p = subprocess.run(cmd, env=lammps_env(), capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"bind": bind, "ok": False, "error": str(exc)}
    cpus = sorted(ln.split(":", 1)[1].strip() for ln in p.stdout.splitlines() if ":" in ln)
    return {"bind": bind, "ok": p.returncode == 0 and len(cpus) == np_ranks, "ranks_cpus": cpus,
            **({"error": p.stderr[-500:]} if p.returncode else {})}


def run_deck(workdir: str, np_ranks: int = 2, timeout: float | None = None,
             bind: str | None = DEFAULT_BIND, input_file: str = INPUT_FILE) -> dict:
    """Run ``input_file`` in workdir on np_ranks MPI ranks (bound with ``-bind-to bind``);
    parse log.lammps (:func:`parse_log`)."""
    if not os.path.exists(os.path.join(VENV, "bin", "lmp")):
        raise SystemExit(f"no LAMMPS venv at {VENV}: run  bash benchmarks/lammps_setup.sh")
    cmd = lammps_command(np_ranks, bind, input_file)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=workdir, env=lammps_env(), capture_output=True, text=True,
                          timeout=timeout)
    wall = time.perf_counter() - t0
    log_path = os.path.join(workdir, LOG_FILE)
    text = open(log_path).read() if os.path.exists(log_path) else ""
    if proc.returncode != 0:
        tail = (text[-3000:] or proc.stderr[-3000:] or proc.stdout[-3000:])
        raise RuntimeError(f"LAMMPS failed (rc {proc.returncode}):\n{tail}")
    res = parse_log(text)
    res["wall_s_total"] = wall
    res["command"] = " ".join(cmd)
    res["bind"] = bind
    return res


_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_ROW = re.compile(r"^(Pair|Bond|Kspace|Neigh|Comm|Output|Modify|Other)\s*\|(.*)$")
_VERSION = re.compile(r"^LAMMPS \((.+?)\)", re.M)
_GRID = re.compile(r"(\d+) by (\d+) by (\d+) MPI processor grid")
#: what the "Neighbor list info" block says about the pair list (multi: bin "multi")
_NEIGH_INFO = {"pair_build": r"pair build: (\S+)", "stencil": r"stencil: (\S+)", "bin": r"bin: (\S+)",
               "master_cutoff_m": r"master list distance cutoff = (\S+)",
               "ghost_cutoff_m": r"ghost atom cutoff = (\S+)", "binsize_m": r"binsize = ([^,\s]+)"}


def _search(pattern: str, text: str, cast=str):
    m = re.search(pattern, text)
    return cast(m.group(1)) if m else None


def parse_time_split(text: str) -> dict:
    """The "MPI task timing breakdown" after a Loop line: per section (Pair, Neigh,
    Comm, Output, Modify, Other) min/avg/max seconds and % of the loop time."""
    split = {}
    for line in text.splitlines():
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
    return split


def parse_neighbor_info(text: str) -> dict:
    """The pair list's build, stencil and bin styles and cut-offs [m] from the
    "Neighbor list info" block (the one before the last run's thermo output)."""
    k = text.rfind("Neighbor list info")
    block = text[k:text.find("Per MPI rank memory", k)] if k >= 0 else ""
    out = {key: _search(pat, block) for key, pat in _NEIGH_INFO.items()}
    for key in ("master_cutoff_m", "ghost_cutoff_m", "binsize_m"):
        out[key] = float(out[key]) if out[key] else None
    return out


def parse_thermo(text: str) -> list[dict]:
    """The thermo rows of the last run (before its Loop line), [{column: value}]."""
    body = text[:text.rfind("Loop time of")]
    k = max(body.rfind("\n   Step "), body.rfind("\nStep "))
    if k < 0:
        return []
    head, *rows = body[k:].strip().splitlines()
    cols, out = head.split(), []
    for row in rows:
        try:
            out.append({c: float(v) for c, v in zip(cols, row.split(), strict=True)})
        except ValueError:          # a warning line between the rows
            continue
    return out


def parse_log(text: str) -> dict:
    """Loop time, steps, atoms, the MPI task timing breakdown, grain-steps/s, the
    version, processor grid, neighbour-list styles and counts and the last thermo
    and first thermo rows (``ke_final``, ``erot_final``: translational and rotational
    kinetic energy [J]) of the last run in a LAMMPS log."""
    loops = list(_LOOP.finditer(text))
    if not loops:
        raise ValueError("no 'Loop time' line in the LAMMPS log")
    m = loops[-1]
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    after = text[m.end():]
    cpu = re.search(r"([0-9.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads", after)
    lost = re.findall(r"Lost atoms: original (\d+) current (\d+)", text)
    grid, version = _GRID.search(text), _VERSION.search(text)
    thermo = parse_thermo(text) or [{}]
    res = {"loop_time_s": loop, "procs": procs, "steps": steps, "atoms": atoms,
           "grain_steps_per_s": atoms * steps / loop if loop > 0 else math.inf,
           "time_split": parse_time_split(after),
           "cpu_use_percent": float(cpu.group(1)) if cpu else None,
           "neighbor_builds": _search(r"Neighbor list builds = (\d+)", after, int),
           "dangerous_builds": _search(r"Dangerous builds = (\d+)", after, int),
           "total_neighbors": _search(r"Total # of neighbors = (\d+)", after, int),
           "neighbors_per_atom": _search(r"Ave neighs/atom = ([0-9.eE+-]+)", after, float),
           "lammps_version": version.group(1) if version else None,
           "processor_grid": [int(g) for g in grid.groups()] if grid else None,
           "neighbor_info": parse_neighbor_info(text[:m.start()]),
           "thermo_first": thermo[0], "thermo_last": thermo[-1],
           "ke_final": thermo[-1].get("KinEng"), "erot_final": thermo[-1].get("c_erot")}
    if lost:
        res["lost_atoms"] = int(lost[-1][0]) - int(lost[-1][1])
    return res


def run_lammps(positions, radii, masses, types, velocities, lx, ly, zlo, zhi, steps: int,
               workdir: str, mat: Silica | None = None, np_ranks: int = 2, omega=None,
               timeout: float | None = None, bind: str | None = DEFAULT_BIND, **kw) -> dict:
    """Write the deck for this configuration and run it; returns the parsed timing."""
    info = write_deck(workdir, positions, radii, masses, types, velocities, lx, ly, zlo, zhi,
                      steps, mat=mat, omega=omega, **kw)
    res = run_deck(workdir, np_ranks=np_ranks, timeout=timeout, bind=bind)
    res["deck"] = {k: v for k, v in info.items() if k not in ("pair_parameters", "order")}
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


def compare_runs(runs: dict) -> dict:
    """Physics of runs of one state with different settings (e.g. bin vs multi):
    relative difference of the final kinetic energy and of the neighbour count
    against the first run (they should agree: the settings change speed only)."""
    (ref_name, ref), *others = runs.items()
    out = {}
    for name, r in others:
        out[f"{name} vs {ref_name}"] = {
            "ke_final_rel_diff": abs(r["ke_final"] - ref["ke_final"]) / abs(ref["ke_final"]),
            "total_neighbors": (ref["total_neighbors"], r["total_neighbors"]),
            "neighbors_rel_diff": abs(r["total_neighbors"] - ref["total_neighbors"]) / max(ref["total_neighbors"], 1)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--phi", type=float, default=0.27)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--np", type=int, default=2, dest="np_ranks")
    ap.add_argument("--dt", type=float, default=1e-10)
    ap.add_argument("--skin", type=float, default=0.15, help="neighbour skin [R]")
    ap.add_argument("--neighbor", default=DEFAULT_NEIGHBOR,
                    help="'bin', 'multi' or both ('bin,multi'): each is run, and their final kinetic "
                         "energies and neighbour counts compared")
    ap.add_argument("--processors", default=DEFAULT_GRID, help="processors grid, e.g. '2 1 1' ('' : LAMMPS' choice)")
    ap.add_argument("--bind", default=DEFAULT_BIND, help="mpirun -bind-to value ('none': no binding)")
    ap.add_argument("--workdir", default=os.path.join(HERE, "_lammps_runs", "selftest"))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    mat = default_material()
    pk = lattice_packing(a.n, a.phi)
    print(f"packing: {a.n} grains + projectile, phi = {pk['phi']:.3f}, "
          f"side = {pk['lx'] / mat.radius:.1f} R, coordination {pk['coordination']:.2f}")
    bodies = {k: pk[k] for k in ("positions", "radii", "masses", "types", "velocities", "lx", "ly", "zlo", "zhi")}
    runs = {}
    for style in a.neighbor.split(","):
        res = run_lammps(**bodies, steps=a.steps, workdir=os.path.join(a.workdir, style),
                         np_ranks=a.np_ranks, dt=a.dt, neighbor_style=style, skin=a.skin * mat.radius,
                         processors=a.processors or None, bind=a.bind)
        runs[style] = res
        split = ", ".join(f"{k} {v['percent']:.1f}%" for k, v in res["time_split"].items())
        ni = res["neighbor_info"]
        print(f"LAMMPS {res['procs']} ranks (grid {res['processor_grid']}, bind {a.bind}), {style} "
              f"(pair build {ni['pair_build']}, bin {ni['bin']}), {res['steps']} steps, {res['atoms']} atoms: "
              f"loop {res['loop_time_s']:.3f} s, {res['grain_steps_per_s']:.3e} grain-steps/s, "
              f"CPU use {res['cpu_use_percent']}%; {split}; {res['total_neighbors']} neighbours, "
              f"{res['neighbor_builds']} builds, final KE {res['ke_final']:.16g} J")
    comparison = compare_runs(runs) if len(runs) > 1 else {}
    for name, c in comparison.items():
        print(f"{name}: final KE differs by {c['ke_final_rel_diff']:.2e} (relative), neighbours "
              f"{c['total_neighbors'][0]} / {c['total_neighbors'][1]}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"runs": runs, "comparison": comparison}, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
