"""The command line: parses, calls the library, prints.  No logic of its own.

Errors in the input (a :class:`~granmech.material.ParameterError`, a missing or
wrong file, an existing output) end the command with exit status 2 and a
one-line message naming the parameter and its unit.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Optional

import typer

from . import __version__
from .material import Material, ParameterError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="granmech: mechanics of adhesive micrometre grains and the impact workflow.")


def _fail(msg: str, code: int = 2):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def _guard(fn):
    """Turn the library's input errors into a clear message and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (ParameterError, FileExistsError, FileNotFoundError, ValueError) as e:
            _fail(str(e))

    return wrapper


def _json(obj) -> str:
    def default(o):
        import numpy as np

        if isinstance(o, np.integer):
            return int(o)
        if isinstance(o, np.floating):
            return float(o)
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.bool_):
            return bool(o)
        return str(o)

    def clean(o):
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return o

    return json.dumps(clean(json.loads(json.dumps(obj, default=default))), indent=2)


# options shared by the commands that take a material
GammaOpt = typer.Option(None, "--gamma", help="adhesion parameter gamma [J/m^2] (default 0.05)")
AOpt = typer.Option(None, "--A", help="viscoelastic dissipation time A [s] (default 3e-10)")
EtaSOpt = typer.Option(None, "--eta-slide", help="sliding regularisation eta_s [kg/s]")
EtaROpt = typer.Option(None, "--eta-roll", help="rolling regularisation eta_r [N m s]")
EtaTOpt = typer.Option(None, "--eta-twist", help="twisting regularisation eta_t [N m s]")
RadiusOpt = typer.Option(None, "--radius", help="grain radius R [m] (default 0.76e-6)")
VSlideOpt = typer.Option(None, "--v-slide-star",
                         help="sliding crossover speed at delta_equ [m/s] (sets eta_slide; default 6.6)")
WRollOpt = typer.Option(None, "--omega-roll-star",
                        help="rolling crossover rate [rad/s] (sets eta_roll; default 212)")
WTwistOpt = typer.Option(None, "--omega-twist-star",
                         help="twisting crossover rate at delta_equ [rad/s] (sets eta_twist; default 1.3e4)")


def _friction(eta_slide=None, eta_roll=None, eta_twist=None, v_slide_star=None,
              omega_roll_star=None, omega_twist_star=None) -> dict:
    """The friction options that were given, as Material.replace keys."""
    return {k: v for k, v in dict(eta_slide=eta_slide, eta_roll=eta_roll, eta_twist=eta_twist,
                                  v_slide_star=v_slide_star, omega_roll_star=omega_roll_star,
                                  omega_twist_star=omega_twist_star).items() if v is not None}


def _material(gamma=None, A=None, radius=None, **friction) -> Material:
    changes = {k: v for k, v in dict(gamma=gamma, A=A, radius=radius).items() if v is not None}
    return Material().replace(**changes, **_friction(**friction))


@app.command()
def version():
    """Print the version."""
    typer.echo(__version__)


@app.command()
@_guard
def materials(json_out: bool = typer.Option(False, "--json", help="print JSON (SI units)"),
              gamma: Optional[float] = GammaOpt, A: Optional[float] = AOpt,
              eta_slide: Optional[float] = EtaSOpt, eta_roll: Optional[float] = EtaROpt,
              eta_twist: Optional[float] = EtaTOpt, radius: Optional[float] = RadiusOpt,
              v_slide_star: Optional[float] = VSlideOpt, omega_roll_star: Optional[float] = WRollOpt,
              omega_twist_star: Optional[float] = WTwistOpt,
              dt: Optional[float] = typer.Option(None, "--dt", help="time step to evaluate [s]")):
    """Material parameters and every derived quantity (SI)."""
    from .timestep import check_timestep, format_report, material_report

    mat = _material(gamma, A, radius, eta_slide=eta_slide, eta_roll=eta_roll, eta_twist=eta_twist,
                    v_slide_star=v_slide_star, omega_roll_star=omega_roll_star,
                    omega_twist_star=omega_twist_star)
    d = {**mat.to_dict(), **material_report(mat, dt)}
    if json_out:
        typer.echo(_json(d))
        return
    units = {"grain_mass": "kg", "grain_inertia": "kg m^2", "reduced_radius": "m", "reduced_modulus": "Pa",
             "shear_modulus": "Pa", "f_adh": "N", "delta_equ": "m", "contact_radius_equ": "m",
             "E_break": "J", "E_break_total": "J", "rolling_torque": "N m", "E_roll_90": "J",
             "sliding_force_equ": "N", "twisting_torque_equ": "N m", "contact_period_equ": "s",
             "hertz_time_1mps": "s", "hertz_time_30mps": "s", "dt_default": "s",
             "crossover_sliding_m_per_s": "m/s", "crossover_rolling_rad_per_s": "rad/s",
             "crossover_twisting_rad_per_s": "rad/s", "v_slide_star": "m/s", "omega_roll_star": "rad/s",
             "omega_twist_star": "rad/s", **Material.UNITS}
    for k, v in d.items():
        typer.echo(f"{k:32s} {v:.6g} {units.get(k, '')}")
    typer.echo("")
    typer.echo(format_report(check_timestep(mat, d["dt_default"] if dt is None else dt)))


@app.command()
@_guard
def collide(v: Optional[float] = typer.Option(None, "--v", help="relative speed [m/s]"),
            impact_parameter: float = typer.Option(0.0, "--impact-parameter",
                                                   help="impact parameter [R]"),
            projectile: bool = typer.Option(False, "--projectile",
                                            help="grain hits the radius-3R projectile"),
            scan: bool = typer.Option(False, "--scan", help="restitution against speed, sticking velocity"),
            dt: Optional[float] = typer.Option(None, "--dt", help="time step [s] (default: t_c/400)"),
            json_out: bool = typer.Option(False, "--json", help="print JSON (SI units)"),
            gamma: Optional[float] = GammaOpt, A: Optional[float] = AOpt,
            eta_slide: Optional[float] = EtaSOpt, eta_roll: Optional[float] = EtaROpt,
            eta_twist: Optional[float] = EtaTOpt, v_slide_star: Optional[float] = VSlideOpt,
            omega_roll_star: Optional[float] = WRollOpt, omega_twist_star: Optional[float] = WTwistOpt):
    """A two-body collision: restitution, contact time, sticking."""
    from . import collide as col

    mat = _material(gamma, A, eta_slide=eta_slide, eta_roll=eta_roll, eta_twist=eta_twist,
                    v_slide_star=v_slide_star, omega_roll_star=omega_roll_star,
                    omega_twist_star=omega_twist_star)
    if scan:
        res = col.scan(mat, projectile=projectile)
        if json_out:
            typer.echo(_json(res))
            return
        typer.echo(f"{'v [m/s]':>10s} {'restitution':>12s} {'stuck':>6s} {'t_contact [s]':>14s}")
        for r in res["rows"]:
            tc = "-" if r["contact_time"] is None else f"{r['contact_time']:.4e}"
            typer.echo(f"{r['v']:10.4g} {r['restitution']:12.5f} {str(r['stuck']):>6s} {tc:>14s}")
        vs = res["sticking_velocity"]
        typer.echo(f"sticking velocity: {'none' if vs is None else f'{vs:.4g} m/s'}")
        return
    if v is None:
        _fail("--v (relative speed in m/s) is required unless --scan is given")
    res = col.collide(mat, v, impact_parameter=impact_parameter * mat.radius, projectile=projectile, dt=dt)
    if json_out:
        typer.echo(_json(res))
        return
    for k, val in res.items():
        typer.echo(f"{k:26s} {val}")


@app.command()
@_guard
def bench(n: Optional[int] = typer.Option(None, "--n", help="number of grains (sets the side)"),
          phi: float = typer.Option(0.267, "--phi", help="filling factor of the target"),
          side: Optional[float] = typer.Option(None, "--side", help="target side [R] (overrides --n)"),
          steps: int = typer.Option(2000, "--steps", help="timed steps"),
          threads: Optional[int] = typer.Option(None, "--threads", help="numba threads"),
          v: float = typer.Option(30.0, "--v", help="projectile speed [m/s]"),
          no_ledger: bool = typer.Option(False, "--no-ledger",
                                         help="without the energy ledger (no work booked)"),
          json_out: bool = typer.Option(False, "--json", help="print JSON")):
    """Grain-steps per second on the impact workload (real target, projectile at v)."""
    from .bench import run_bench

    if steps < 1:
        _fail("--steps must be >= 1")
    if n is not None and n < 10:
        _fail("--n must be >= 10 grains")
    res = run_bench(phi=phi, side_R=side, n=n, steps=steps, threads=threads, v=v, ledger=not no_ledger)
    if json_out:
        typer.echo(_json(res))
        return
    typer.echo(f"{res['n_bodies']} bodies, {res['steps']} steps, {res['threads']} threads, "
               f"ledger {'on' if res['ledger'] else 'off'}: {res['grain_steps_per_s']:.3e} grain-steps/s")
    ts = res["time_split"]
    typer.echo(f"time split: forces {ts['forces']:.0%}, neighbours {ts['neighbours']:.0%}, "
               f"integration {ts['integration']:.0%}, other {ts['other']:.0%}; "
               f"{res['list_builds']} list builds")


@app.command()
@_guard
def target(phi: float = typer.Option(..., "--phi", help="filling factor (paper: 0.191-0.347)"),
           side: float = typer.Option(93.0, "--side", help="side L of the volume [R]"),
           height: Optional[float] = typer.Option(None, "--height", help="height Lz [R] (default: side)"),
           seed: int = typer.Option(0, "--seed", help="random seed (integer >= 0)"),
           surface_correction: str = typer.Option("mirror", "--surface-correction",
                                                  help="mirror | fraction | fraction_volume | none"),
           max_tries: int = typer.Option(100, "--max-tries", help="directions tried per parent"),
           gamma: Optional[float] = GammaOpt, radius: Optional[float] = RadiusOpt,
           out: Path = typer.Option(..., "-o", "--output", help="output HDF5 file"),
           overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing file"),
           settle: int = typer.Option(0, "--settle", help="steps of the settling check (0 = none)"),
           quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
           json_out: bool = typer.Option(False, "--json", help="print the checks as JSON")):
    """Build a porous target (docs/model.md §3) and write it to an HDF5 file."""
    from tqdm import tqdm

    from .target import build_target, describe, n_grains_for

    if out.exists() and not overwrite:
        _fail(f"{out} exists; pass --overwrite to replace it")
    mat = _material(gamma=gamma, radius=radius)
    sc = {"none": False, "off": False}.get(surface_correction, surface_correction)
    bar = None
    if not quiet:
        bar = tqdm(total=n_grains_for(mat, phi, side, height), unit="grain", desc="target",
                   file=sys.stderr, dynamic_ncols=True)

    def progress(k, total):
        if bar is not None:
            bar.total = total
            bar.n = k
            bar.refresh()

    try:
        tg = build_target(mat, phi, side_R=side, height_R=height, seed=seed, surface_correction=sc,
                          max_tries=max_tries, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if settle < 0:
        _fail("--settle must be >= 0 steps")
    if settle:
        from .target import settle_check

        tg.checks.update(settle_check(tg.to_state(), mat, steps=settle))
    tg.save(out, overwrite=overwrite)
    if json_out:
        typer.echo(_json(tg.checks))
    else:
        typer.echo(describe(tg.checks))
        if settle:
            c = tg.checks
            typer.echo(f"settling ({settle} steps, {c['settle_time']:.3g} s): max speed {c['settle_max_speed']:.3g} "
                       f"m/s (half-step {c['settle_max_half_step_speed']:.3g}), max omega "
                       f"{c['settle_max_omega']:.3g} rad/s, max KE {c['settle_max_ke']:.3g} J")
        typer.echo(f"built in {tg.build_time_s:.2f} s; written to {out}")


@app.command()
@_guard
def aggregate(builder: str = typer.Argument(..., help="bpca | bcca | bam1 | bam2 | sphere"),
              n: Optional[int] = typer.Option(None, "--n", help="grains (bpca, bam1, bam2)"),
              k: Optional[int] = typer.Option(None, "--k", help="bcca: 2^k grains"),
              radius_R: Optional[float] = typer.Option(None, "--radius", help="sphere: its radius [R]"),
              phi: Optional[float] = typer.Option(None, "--phi", help="sphere: its filling factor"),
              seed: int = typer.Option(0, "--seed", help="random seed (integer >= 0)"),
              gamma: Optional[float] = GammaOpt,
              out: Path = typer.Option(..., "-o", "--output", help="output HDF5 file"),
              overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing file"),
              settle: int = typer.Option(0, "--settle", help="steps of the settling check (0 = none)"),
              json_out: bool = typer.Option(False, "--json", help="print the checks as JSON")):
    """Build a dust aggregate (docs/aggregates.md) and write it to an HDF5 file."""
    from . import aggregate as ag

    if out.exists() and not overwrite:
        _fail(f"{out} exists; pass --overwrite to replace it")
    mat = _material(gamma=gamma)
    flags = {"n": "--n", "k": "--k", "radius_R": "--radius", "phi": "--phi"}
    if builder not in ag.BUILDER_SIZES:
        _fail(f"unknown builder {builder!r}; one of {', '.join(ag.BUILDER_SIZES)}")
    sizes = {"n": n, "k": k, "radius_R": radius_R, "phi": phi}
    if any(sizes[name] is None for name in ag.BUILDER_SIZES[builder]):
        _fail(f"{builder} needs {' and '.join(flags[name] for name in ag.BUILDER_SIZES[builder])}")
    if settle < 0:
        _fail("--settle must be >= 0 steps")
    agg = ag.build_aggregate(builder, mat, seed, **{name: sizes[name] for name in ag.BUILDER_SIZES[builder]})
    if settle:
        from .target import settle_check

        agg.checks.update(settle_check(agg.to_state(), mat, steps=settle))
    agg.save(out, overwrite=overwrite)
    if json_out:
        typer.echo(_json(agg.checks))
        return
    typer.echo(ag.describe(agg.checks))
    if settle:
        c = agg.checks
        typer.echo(f"settling ({settle} steps): max speed {c['settle_max_speed']:.3g} m/s, max omega "
                   f"{c['settle_max_omega']:.3g} rad/s")
    typer.echo(f"built in {agg.build_time_s:.2f} s; written to {out}")


@app.command()
@_guard
def info(file: Path = typer.Argument(..., help="a granmech HDF5 file"),
         json_out: bool = typer.Option(False, "--json", help="print JSON")):
    """What a file holds; for a target or an aggregate, its checks."""
    from .io import file_info

    d = file_info(file)
    if d.get("kind") == "aggregate":
        ch = d.get("checks", {})
        d = {"n_grains": ch.get("n_grains"), "radius_of_gyration_R": ch.get("radius_of_gyration_R"),
             "phi_c": ch.get("phi_c"), "mean_coordination": ch.get("coordination_mean"), **d}
    if d.get("kind") == "target":
        ch, par = d.get("checks", {}), d.get("params", {})
        d = {"n_grains": ch.get("n_grains"), "filling_factor": ch.get("filling_factor"),
             "side": par.get("side_R"), "side_unit": "R", "height": par.get("height_R"),
             "max_overlap": ch.get("max_overlap"), "mean_coordination": ch.get("coordination_mean"),
             "n_blocked": ch.get("n_blocked"), **d}
    if json_out:
        typer.echo(_json(d))
        return
    for k, v in d.items():
        if isinstance(v, dict):
            typer.echo(f"{k}:")
            for k2, v2 in v.items():
                typer.echo(f"  {k2:30s} {v2}")
        else:
            typer.echo(f"{k:32s} {v}")


@app.command()
@_guard
def export(file: Path = typer.Argument(..., help="a granmech HDF5 file"),
           frame: str = typer.Option("last", "--frame", help="frame index, 'first', 'last' or 'all'"),
           fmt: str = typer.Option("lammps-dump", "--format", help="lammps-dump"),
           out: Path = typer.Option(..., "-o", "--output", help="output file"),
           overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing file")):
    """Export frames as a LAMMPS text dump that OVITO reads."""
    from .io import export_run_to_lammps

    if fmt != "lammps-dump":
        _fail(f"unknown --format {fmt!r}; available: lammps-dump")
    if frame in ("last", "all", "first"):
        frames = frame if frame != "first" else [0]
    else:
        try:
            frames = [int(frame)]
        except ValueError:
            _fail(f"--frame must be an integer, 'first', 'last' or 'all', got {frame!r}")
    n = export_run_to_lammps(file, out, frames=frames, overwrite=overwrite)
    typer.echo(f"wrote {n} frame(s) to {out}")


def _run_impact(run, quiet: bool):
    run.run(progress=not quiet)
    return run.summary().splitlines()


@app.command()
@_guard
def impact(target_file: Optional[Path] = typer.Argument(None, help="target HDF5 file"),
           v: Optional[float] = typer.Option(None, "--v", help="impact speed [m/s]"),
           out: Optional[Path] = typer.Option(None, "-o", "--output", help="run HDF5 file"),
           config: Optional[Path] = typer.Option(None, "--config", help="TOML configuration file"),
           offset: Optional[str] = typer.Option(None, "--offset", help="impact point offset X,Y [R]"),
           random_offset: Optional[float] = typer.Option(None, "--random-offset",
                                                         help="random offset within this radius [R]"),
           seed: Optional[int] = typer.Option(None, "--seed",
                                              help="seed of the random offset and of an aggregate projectile's "
                                                   "orientation"),
           projectile: Optional[Path] = typer.Option(None, "--projectile",
                                                     help="an aggregate file as the projectile (default: the "
                                                          "solid sphere)"),
           incidence: Optional[float] = typer.Option(None, "--incidence",
                                                     help="angle of the path from the normal [deg] (0 = vertical)"),
           dt: Optional[float] = typer.Option(None, "--dt", help="time step [s] (default from time scales)"),
           t_max: Optional[float] = typer.Option(None, "--t-max", help="hard cap of simulated time [s]"),
           E_th: Optional[float] = typer.Option(None, "--E-th", help="stopping energy threshold [J]"),
           frame_every: Optional[float] = typer.Option(None, "--frame-every", help="snapshot cadence [s]"),
           t_after_stop: Optional[float] = typer.Option(None, "--t-after-stop",
                                                        help="simulated time after the stop [s]"),
           frames_after_stop: Optional[str] = typer.Option(None, "--frames-after-stop",
                                                           help="more snapshots at T1,T2,... after the stop [s]"),
           A: Optional[float] = AOpt, eta_slide: Optional[float] = EtaSOpt,
           eta_roll: Optional[float] = EtaROpt, eta_twist: Optional[float] = EtaTOpt,
           v_slide_star: Optional[float] = VSlideOpt, omega_roll_star: Optional[float] = WRollOpt,
           omega_twist_star: Optional[float] = WTwistOpt,
           resume: Optional[Path] = typer.Option(None, "--resume", help="continue a killed run"),
           overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing run file"),
           quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
           json_out: bool = typer.Option(False, "--json", help="print the result as JSON")):
    """Shoot the projectile into a target (docs/model.md §4): to the stop and beyond."""
    from .experiments import Impact

    times = None
    if frames_after_stop is not None:
        try:
            times = tuple(float(t) for t in frames_after_stop.split(",") if t.strip())
        except ValueError:
            _fail(f"--frames-after-stop must be times in s separated by commas, got {frames_after_stop!r}")
    longer = {k: val for k, val in (("t_max", t_max), ("frame_every", frame_every), ("t_after_stop", t_after_stop),
                                    ("frames_after_stop", times)) if val is not None}
    if resume is not None:
        physics = [flag for flag, val in (("TARGET", target_file), ("--v", v), ("--config", config),
                                          ("--offset", offset), ("--random-offset", random_offset),
                                          ("--seed", seed), ("--projectile", projectile),
                                          ("--incidence", incidence), ("--dt", dt), ("--E-th", E_th), ("--A", A),
                                          ("--eta-slide", eta_slide), ("--eta-roll", eta_roll),
                                          ("--eta-twist", eta_twist), ("--v-slide-star", v_slide_star),
                                          ("--omega-roll-star", omega_roll_star),
                                          ("--omega-twist-star", omega_twist_star)) if val is not None]
        if physics:
            _fail(f"--resume continues a run as it was configured; {', '.join(physics)} would change it "
                  f"(only --t-max, --t-after-stop, --frames-after-stop, --frame-every may be given)")
        run = Impact.resume(resume, **longer)
    else:
        if target_file is None:
            _fail("a TARGET file is required (or --resume RUN)")
        if out is None:
            _fail("-o/--output (the run file) is required")
        over = {}
        if offset is not None:
            try:
                over["offset_R"] = tuple(float(t) for t in offset.split(","))
            except ValueError:
                _fail(f"--offset must be X,Y in R, got {offset!r}")
            if len(over["offset_R"]) != 2:
                _fail(f"--offset must be X,Y in R, got {offset!r}")
        for key, val in (("random_offset_R", random_offset), ("seed", seed), ("dt", dt), ("E_th", E_th),
                         ("projectile_file", None if projectile is None else str(projectile)),
                         ("incidence_deg", incidence)):
            if val is not None:
                over[key] = val
        over.update(longer)
        mat_over = _friction(eta_slide, eta_roll, eta_twist, v_slide_star, omega_roll_star,
                             omega_twist_star)
        if A is not None:
            mat_over["A"] = A
        if config is None and v is None:
            _fail("--v (impact speed in m/s) is required (or --config with v)")
        if mat_over:
            from .experiments import impact_config

            base = impact_config(config, v=v, **over)
            over["material"] = {**base.material, **mat_over}
        run = Impact(target_file, v=v, out=out, config=config, overwrite=overwrite, **over)
    if not quiet:
        from .timestep import format_report

        typer.echo(format_report(run.experiment.sim.timestep_report), err=True)
    lines = _run_impact(run, quiet)
    if json_out:
        typer.echo(_json(run.result))
    else:
        typer.echo("\n".join(lines))
        typer.echo(f"written to {run.out}")


@app.command("collide-aggregates")
@_guard
def collide_aggregates(first: Optional[Path] = typer.Argument(None, help="aggregate HDF5 file (granmech aggregate)"),
                       second: Optional[Path] = typer.Argument(None, help="the other aggregate file (or --sphere)"),
                       sphere: Optional[float] = typer.Option(None, "--sphere",
                                                              help="a solid sphere of this radius [R] as the "
                                                                   "second body"),
                       v: Optional[float] = typer.Option(None, "--v", help="relative speed [m/s]"),
                       b: Optional[float] = typer.Option(None, "--b",
                                                         help="impact parameter / (r1 + r2), 0..1 (default 0)"),
                       seed: Optional[int] = typer.Option(None, "--seed",
                                                          help="seed of the random orientations (default 0)"),
                       t_max: Optional[float] = typer.Option(None, "--t-max", help="hard cap of simulated time [s]"),
                       window: Optional[float] = typer.Option(None, "--window",
                                                              help="end rule: clusters unchanged over this time [s]"),
                       window_crossings: Optional[float] = typer.Option(
                           None, "--window-crossings", help="end rule: the window is at least this many crossing "
                                                            "times (r1 + r2) / v"),
                       settle_fraction: Optional[float] = typer.Option(
                           None, "--settle-fraction", help="end rule: follow the two largest clusters, each "
                                                           "within this fraction of all grains"),
                       out: Optional[Path] = typer.Option(None, "-o", "--output", help="run HDF5 file"),
                       resume: Optional[Path] = typer.Option(None, "--resume", help="continue a killed run"),
                       overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing run file"),
                       quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar"),
                       json_out: bool = typer.Option(False, "--json", help="print the outcome as JSON")):
    """Collide two aggregates (docs/collisions.md) at relative speed v and impact parameter b."""
    from .aggregate_collision import AggregateCollision

    if resume is not None:
        given = [flag for flag, val in (("A", first), ("B", second), ("--sphere", sphere), ("--v", v), ("--b", b),
                                        ("--seed", seed),
                                        ("--t-max", t_max), ("--window", window),
                                        ("--window-crossings", window_crossings),
                                        ("--settle-fraction", settle_fraction)) if val is not None]
        if given:
            _fail(f"--resume continues a collision as it was configured; {', '.join(given)} would change it")
        run = AggregateCollision.resume(resume)
    else:
        if sphere is not None and second is not None:
            _fail("give the second body either as an aggregate file B or as --sphere RADIUS, not both")
        if first is None or (second is None and sphere is None):
            _fail("two aggregate files are required (or an aggregate file and --sphere RADIUS, or --resume RUN)")
        if v is None:
            _fail("--v (relative speed in m/s) is required")
        if out is None:
            _fail("-o/--output (the run file) is required")
        opts = {k: val for k, val in (("t_max", t_max), ("window", window), ("window_crossings", window_crossings),
                                      ("settle_fraction", settle_fraction)) if val is not None}
        from .aggregate_collision import SolidSphere

        partner = SolidSphere(sphere) if sphere is not None else second
        run = AggregateCollision(first, partner, v=v, b_frac=0.0 if b is None else b,
                                 seed=0 if seed is None else seed, out=out, overwrite=overwrite, **opts)
    run.run(progress=not quiet)
    res = run.analyze()
    if json_out:
        typer.echo(_json(res))
        return
    typer.echo(run.summary())
    if "sphere_collision_class" in res:
        typer.echo(f"outcome: {res['sphere_collision_class']} (on the sphere "
                   f"{res['sphere_aggregate_on_sphere_fraction']:.3f}, largest free remnant "
                   f"{res['sphere_aggregate_largest_free_fraction']:.3f} of the aggregate)")
    else:
        typer.echo(f"outcome: {res['collision_class']} (largest {res['collision_largest_n_grains']} grains, "
                   f"{res['collision_n_fragments']} fragments)")
    typer.echo(f"written to {run.out}")


@app.command()
@_guard
def demo(out_dir: Path = typer.Option(Path("granmech-demo"), "-o", "--output", help="output directory"),
         v: float = typer.Option(5.0, "--v", help="impact speed [m/s]"),
         side: float = typer.Option(30.0, "--side", help="target side [R]"),
         phi: float = typer.Option(0.267, "--phi", help="filling factor"),
         seed: int = typer.Option(1, "--seed", help="target seed"),
         quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bars")):
    """A small target, one impact, the summary (and the figures of the run)."""
    from .experiments import Impact
    from .target import build_target, describe

    out_dir.mkdir(parents=True, exist_ok=True)
    typer.echo(f"building a {side:g} R target at phi = {phi:g} ...")
    tg = build_target(Material(), phi, side_R=side, seed=seed)
    tpath = tg.save(out_dir / "target.h5", overwrite=True)
    typer.echo(describe(tg.checks))
    run = Impact(tg, v=v, out=out_dir / "run.h5", overwrite=True, t_max=30e-6, plateau_depth_R=0.25,
                 plateau_window=2e-6, t_after_stop=1e-6, frame_every=2e-6)
    typer.echo(f"impact at {v:g} m/s, dt = {run.experiment.sim.dt:.4g} s ...")
    lines = _run_impact(run, quiet)
    typer.echo("\n".join(lines))
    res = run.analyze(figures=out_dir / "figures")
    typer.echo("analysis:")
    for k in ("poncelet_alpha", "m_over_f", "crater_diameter_R", "crater_depth_R", "compaction_max",
              "compaction_width_R", "ejecta_yield"):
        v = res.get(k)
        typer.echo(f"  {k:24s} {v if v is not None else 'null (' + res.reasons.get(k, '') + ')'}")
    typer.echo(f"files: {tpath}, {run.out}; figures: {', '.join(str(p) for p in res.figures)}")


@app.command()
@_guard
def analyze(run_file: Path = typer.Argument(..., help="an impact or collision run HDF5 file"),
            json_out: bool = typer.Option(False, "--json", help="print JSON (SI unless the key says _R)"),
            figures: Optional[Path] = typer.Option(None, "--figures", help="write the figures into DIR")):
    """Every analysis of one impact (stopping law, penetration, crater, compaction, ejecta, energy)
    or the outcome of one aggregate collision."""
    from .io import file_info

    if file_info(run_file).get("kind") == "collision":
        from .aggregate_collision import analyze_collision

        res = analyze_collision(run_file, figures=figures)
    else:
        from .experiments import analyze as analyze_file

        res = analyze_file(run_file, figures=figures).to_dict()
    if json_out:
        typer.echo(_json(res))
        return
    reasons = res.get("reasons", {})
    for k, v in res.items():
        if k in ("reasons", "figures"):
            continue
        note = f"   ({reasons[k]})" if v is None and k in reasons else ""
        typer.echo(f"{k:34s} {v}{note}")
    for fig in res.get("figures", []):
        typer.echo(f"figure: {fig}")


@app.command()
@_guard
def sweep(sweep_file: Path = typer.Argument(..., help="sweep TOML file (grid and fixed tables; see docs/study.md)"),
          scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                                  help="address of a Dask scheduler (default: a local cluster)"),
          workers: Optional[int] = typer.Option(None, "--workers", help="local workers (default: one per core)"),
          threads: Optional[int] = typer.Option(None, "--threads",
                                                help="numba threads per worker (default: cores // workers; "
                                                     "serial: the process's setting)"),
          out: Path = typer.Option(Path("sweep"), "-o", "--output", help="sweep directory"),
          executor: str = typer.Option("dask", "--executor",
                                       help="dask (a Dask cluster) | serial (one point after the other in "
                                            "this process, no Dask)"),
          quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar")):
    """Run every missing point of a sweep (on Dask, or serially); write results.csv and results.parquet."""
    from .study import SweepSpec, check_executor, run_sweep

    check_executor(executor, scheduler, workers, threads)
    spec = SweepSpec.from_toml(sweep_file)
    n = len(spec.points())
    typer.echo(f"sweep '{spec.name}': {n} point(s) -> {out} ({executor})", err=True)
    df = run_sweep(spec, out, scheduler=scheduler, workers=workers, threads_per_worker=threads,
                   progress=not quiet, executor=executor)
    counts = df["status"].value_counts().to_dict()
    typer.echo(f"{len(df)} rows ({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))}) in "
               f"{df.attrs.get('wall_s', 0.0):.1f} s; table: {out / 'results.csv'}, {out / 'results.parquet'}")
    if counts.get("failed"):
        for _, r in df[df["status"] == "failed"].iterrows():
            typer.echo(f"failed: {r['key']} ({r['block']}): {r['error']}", err=True)
        raise typer.Exit(1)


@app.command()
@_guard
def paper(scale: str = typer.Option("tiny", "--scale", help="tiny | reduced | full"),
          out: Optional[Path] = typer.Option(None, "-o", "--output", help="directory (default paper-SCALE)"),
          scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                                  help="address of a Dask scheduler (default: a local cluster)"),
          workers: Optional[int] = typer.Option(None, "--workers", help="local workers (default: one per core)"),
          threads: Optional[int] = typer.Option(None, "--threads",
                                                help="numba threads per worker (default: cores // workers)"),
          executor: str = typer.Option("dask", "--executor", help="dask | serial (one run after the other here)"),
          quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress bar")):
    """The reference study (Ringl et al. 2012): the sweep, figures fig01-fig11 and report.md."""
    from .paper import run_paper
    from .study import check_executor

    check_executor(executor, scheduler=scheduler, workers=workers, threads_per_worker=threads)
    out = out if out is not None else Path(f"paper-{scale}")
    res = run_paper(scale, out, scheduler=scheduler, workers=workers, threads_per_worker=threads,
                    progress=not quiet, executor=executor)
    typer.echo(f"{res['n_runs']} runs ({res['n_failed']} failed), sweep {res['sweep_wall_s']:.1f} s, "
               f"figures {res['figures_wall_s']:.1f} s, total {res['wall_s']:.1f} s")
    typer.echo(f"report: {res['report']}")
    for name, reason in res.get("figure_notes", {}).items():
        typer.echo(f"  {name}: {reason}")
    if res["n_failed"]:
        raise typer.Exit(1)


def main():  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
