"""The impact experiment: a rigid sphere shot into a porous target (docs/model.md §4).

The projectile is a solid sphere of radius 3R and mass 27 m (the grain
material's density; no internal structure) with silica contact properties.  It
starts with its lowest point ``gap_R`` (default 0.5 R) above the highest grain,
at the impact point (box centre plus an offset), moving straight down at v.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .config import ImpactConfig
from .integrator import Simulation
from .io import (atomic_h5, load_target, open_run, read_box, read_dict_attrs, read_material,
                 write_box, write_dict_attrs, write_frame, write_header, write_material)
from .material import Material, ParameterError
from .state import ARRAY_FIELDS, PROJECTILE, State

#: projectile radius in grain radii (docs/model.md §4)
PROJECTILE_RADIUS_R = 3.0


def add_projectile(state: State, material: Material, v: float, offset_R=(0.0, 0.0),
                   gap_R: float = 0.5, radius_R: float = PROJECTILE_RADIUS_R) -> State:
    """A new state: the target's grains plus the projectile (last body).

    v : impact speed [m/s] (> 0, the projectile moves towards -z)
    offset_R : lateral offset (x, y) of the impact point from the box centre [R]
    gap_R : height of the projectile's lowest point above the highest grain top [R]
    radius_R : projectile radius [R]
    """
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ParameterError(f"impact speed v must be a positive speed in m/s, got {v!r}")
    R = material.radius
    box = state.box
    ox, oy = (float(o) for o in offset_R)
    if abs(ox) * R > box.lx / 2 or abs(oy) * R > box.ly / 2:
        raise ParameterError(f"offset ({ox:g}, {oy:g}) R lies outside the box "
                             f"(half-width {box.lx / 2 / R:g} x {box.ly / 2 / R:g} R)")
    if not (gap_R >= 0 and math.isfinite(gap_R)):
        raise ParameterError(f"gap must be a length >= 0 in R, got {gap_R!r}")
    rp = radius_R * R
    mp = material.mass(rp)
    top = float(np.max(state.x[:, 2] + state.radius)) if state.n else box.zhi
    xp = np.array([[(box.lx / 2 + ox * R) % box.lx, (box.ly / 2 + oy * R) % box.ly, top + gap_R * R + rp]])
    next_id = int(state.ids.max()) + 1 if state.n else 1
    return State(
        x=np.vstack([state.x, xp]), v=np.vstack([state.v, [[0.0, 0.0, -float(v)]]]),
        omega=np.vstack([state.omega, np.zeros((1, 3))]),
        radius=np.append(state.radius, rp), mass=np.append(state.mass, mp),
        inertia=np.append(state.inertia, 0.4 * mp * rp * rp),
        ids=np.append(state.ids, next_id), types=np.append(state.types, PROJECTILE),
        box=box, image=np.vstack([state.image, np.zeros((1, 2), np.int32)]),
        time=state.time, step=state.step)


# =========================================================================
# the experiment
# =========================================================================

#: columns of the projectile time series (SI)
SERIES = ("t", "x", "y", "z", "vx", "vy", "vz", "ke")
#: columns of the energy ledger (SI, J except t)
LEDGER = ("t", "ke_trans", "ke_rot", "e_elastic", "e_adhesive", "e_gravity", "w_normal", "w_slide",
          "w_roll", "w_twist", "total", "ke_projectile")


def draw_offset(radius_R: float, seed: int) -> tuple[float, float]:
    """An offset uniform in a disc of radius ``radius_R`` [R] (numpy PCG64(seed))."""
    rng = np.random.Generator(np.random.PCG64(seed))
    r = radius_R * math.sqrt(rng.random())
    a = 2 * math.pi * rng.random()
    return (r * math.cos(a), r * math.sin(a))


class ImpactRun:
    """One impact: target + projectile, run to the stop and beyond, with checkpoints.

    The run file (HDF5, written atomically at every checkpoint and at the end)
    holds /config, /material, /box, /target (the source target's params and
    checks), /frames (snapshots), /projectile (time series), /ledger, /result
    and /checkpoint (everything needed to continue bit for bit).

    End of a run (docs/model.md §4): the stopping phase ends at the first of
    (a) the projectile's kinetic energy below ``E_th`` and (b) the plateau
    criterion, the projectile's centre depth changing by less than
    ``plateau_depth_R`` over ``plateau_window``; both times and depths are
    recorded.  The run then goes on for ``t_after_stop`` (so that the crater
    and the ejecta can be measured), or ends at ``t_max`` (then ``stopped`` is
    False).
    """

    def __init__(self, state: State, material: Material, config: ImpactConfig, out: Path,
                 target_meta: dict | None = None, overwrite: bool = False):
        self.config = config
        self.material = material
        self.out = Path(out)
        self.overwrite = overwrite
        self.target_meta = target_meta or {}
        R = material.radius
        self.R = R
        self.z_surface = state.box.zhi
        grains = state.types == 1
        held = None
        if config.hold_bottom_R > 0 and grains.any():
            zmin = float(state.x[grains, 2].min())
            held = grains & (state.x[:, 2] < zmin + config.hold_bottom_R * R)
        self.sim = Simulation(state, material, dt=config.dt or None, skin=config.skin_R * R,
                              quiet_skin=config.quiet_skin_R * R,
                              skin_large=config.skin_large_R * R, gravity=config.gravity,
                              v_max=max(30.0, 2.0 * config.v), held=held)
        self.series = {k: [] for k in SERIES}
        self.ledger = {k: [] for k in LEDGER}
        self.frames_pending: list[State] = []
        self.frames_written = 0
        self.frame_times: list[float] = []
        self.result = {"stopped": False, "stop_criterion": None, "t_stop": None, "t_stop_eth": None,
                       "t_stop_plateau": None, "depth_eth_R": None, "depth_tip_eth_R": None,
                       "depth_plateau_R": None, "depth_tip_plateau_R": None,
                       "penetration_depth_R": None, "penetration_depth_tip_R": None,
                       "t_end": None, "end_reason": None, "bottom_warning": False,
                       "wall_s": 0.0, "steps": 0}
        self.z_bottom = float(np.min(state.x[state.types == 1, 2])) if np.any(state.types == 1) else 0.0
        self.e_projectile0 = None
        self.next_frame_t = 0.0

    # --------------------------------------------------------------- helpers
    @property
    def state(self) -> State:
        return self.sim.state

    def _p(self) -> int:
        """Index of the projectile (large bodies are kept last)."""
        return int(self.sim.nlist.large_ids[0])

    def depth_R(self, z: float) -> tuple[float, float]:
        """Depth of the projectile centre and tip below the original surface [R]."""
        rp = self.config.projectile_radius_R * self.R
        return (self.z_surface - z) / self.R, (self.z_surface - (z - rp)) / self.R

    def _sample(self) -> None:
        s, p = self.state, self._p()
        ke = 0.5 * s.mass[p] * float(s.v[p] @ s.v[p])
        ux = s.x[p, 0] + s.image[p, 0] * s.box.lx
        uy = s.x[p, 1] + s.image[p, 1] * s.box.ly
        for k, val in zip(SERIES, (s.time, ux, uy, s.x[p, 2], s.v[p, 0], s.v[p, 1], s.v[p, 2], ke)):
            self.series[k].append(float(val))

    def _sample_ledger(self) -> dict:
        e = self.sim.check_energy(self.e_projectile0, self.config.energy_tolerance)
        e["t"] = self.state.time
        e["ke_projectile"] = self.series["ke"][-1]
        for k in LEDGER:
            self.ledger[k].append(float(e[k]))
        return e

    def _frame(self) -> None:
        self.frames_pending.append(self.state.copy())
        self.frame_times.append(self.state.time)

    def _check_stop(self) -> None:
        cfg, res, ser = self.config, self.result, self.series
        t, z, ke = ser["t"][-1], ser["z"][-1], ser["ke"][-1]
        d, dt_ = self.depth_R(z)
        if res["t_stop_eth"] is None and ke < cfg.E_th:
            res["t_stop_eth"], res["depth_eth_R"], res["depth_tip_eth_R"] = t, d, dt_
        if res["t_stop_plateau"] is None and t >= cfg.plateau_window and d > 0:
            # depth one window ago (series sampled at a fixed cadence)
            k = max(0, len(ser["t"]) - 1 - int(round(cfg.plateau_window / (ser["t"][-1] - ser["t"][-2]))))
            if abs(d - self.depth_R(ser["z"][k])[0]) < cfg.plateau_depth_R:
                res["t_stop_plateau"], res["depth_plateau_R"], res["depth_tip_plateau_R"] = t, d, dt_
        if not res["stopped"]:
            for crit in ("eth", "plateau"):
                if res[f"t_stop_{crit}"] is not None:
                    res["stopped"] = True
                    res["stop_criterion"] = "E_th" if crit == "eth" else "plateau"
                    res["t_stop"] = res[f"t_stop_{crit}"]
                    res["penetration_depth_R"] = res[f"depth_{crit}_R"]
                    res["penetration_depth_tip_R"] = res[f"depth_tip_{crit}_R"]
                    break
        tip_z = z - cfg.projectile_radius_R * self.R
        if not res["bottom_warning"] and tip_z - self.z_bottom < cfg.bottom_warning_R * self.R:
            res["bottom_warning"] = True
            warnings.warn(f"the projectile tip is within {cfg.bottom_warning_R:g} R of the target's "
                          f"bottom at t = {t:.3g} s: the result feels the bottom; use a deeper target "
                          f"(granmech target --height)", stacklevel=2)

    def _done(self) -> str | None:
        res, t = self.result, self.state.time
        if res["stopped"] and t >= res["t_stop"] + self.config.t_after_stop - 0.5 * self.sim.dt:
            return "settled after stop"
        if t >= self.config.t_max - 0.5 * self.sim.dt:
            return "t_max"
        return None

    # ----------------------------------------------------------------- run
    def start(self) -> None:
        """Record the initial samples and frame."""
        self._sample()
        self.e_projectile0 = self.series["ke"][0]
        self._sample_ledger()
        self._frame()
        self.next_frame_t = self.config.frame_every

    def run(self, progress=None, kill_after_steps: int | None = None) -> dict:
        """Run to the end criterion; ``progress(run)`` is called after each chunk.

        ``kill_after_steps``: for tests, stop (as if killed) after writing the
        checkpoint that follows this many steps.
        """
        cfg, sim = self.config, self.sim
        if self.e_projectile0 is None:
            self.start()
        t_wall0 = time.perf_counter()
        wall_ck = time.perf_counter()
        steps_since_ck = 0
        wall_before = self.result["wall_s"]
        while True:
            reason = self._done()
            if reason is not None:
                break
            n = cfg.sample_every
            sim.run(n)
            steps_since_ck += n
            self._sample()
            self._check_stop()
            if sim.state.step % cfg.ledger_every < n:
                self._sample_ledger()
            if sim.state.time >= self.next_frame_t - 0.5 * sim.dt:
                self._frame()
                self.next_frame_t += cfg.frame_every
            self.result["wall_s"] = wall_before + time.perf_counter() - t_wall0
            if progress is not None:
                progress(self)
            if steps_since_ck >= cfg.checkpoint_every_steps or \
                    time.perf_counter() - wall_ck >= cfg.checkpoint_every_wall:
                self.write(final=False)
                steps_since_ck = 0
                wall_ck = time.perf_counter()
                if kill_after_steps is not None and sim.state.step >= kill_after_steps:
                    return self.result
        res = self.result
        res["t_end"], res["end_reason"], res["steps"] = self.state.time, reason, self.state.step
        res["wall_s"] = wall_before + time.perf_counter() - t_wall0
        self._sample_ledger()
        if not self.frame_times or self.frame_times[-1] != self.state.time:
            self._frame()
        self.write(final=True)
        return res

    # ------------------------------------------------------------- file I/O
    def write(self, final: bool) -> None:
        """Write the whole run file atomically (frames so far, series, checkpoint)."""
        previous = self.out if (self.frames_written and self.out.exists()) else None
        with atomic_h5(self.out, overwrite=True if previous or self.overwrite else False) as f:
            write_header(f, "impact")
            f.attrs["complete"] = bool(final)
            write_material(f, self.material)
            write_box(f, self.state.box)
            cg = f.create_group("config")
            cg.attrs["json"] = self.config.to_json()
            cg.attrs["code_version"] = __version__
            cg.attrs["dt"] = self.sim.dt
            cg.attrs["z_surface"] = self.z_surface
            cg.attrs["timestep_report"] = json.dumps(self.sim.timestep_report or {})
            tg = f.create_group("target")
            write_dict_attrs(tg, {k: v for k, v in self.target_meta.items()}, nested="json")
            if previous is not None:
                with h5py.File(previous, "r") as old:
                    if "frames" in old:
                        old.copy(old["frames"], f, "frames")
            for st in self.frames_pending:
                write_frame(f, st)
            for name, cols in (("projectile", self.series), ("ledger", self.ledger)):
                g = f.create_group(name)
                for k, vals in cols.items():
                    g.create_dataset(k, data=np.asarray(vals, dtype=np.float64))
                g.attrs["units"] = json.dumps({k: ("s" if k == "t" else "m" if k in "xyz" else
                                                   "m/s" if k.startswith("v") else "J") for k in cols})
            rg = f.create_group("result")
            write_dict_attrs(rg, {**self.result, "E_projectile0": self.e_projectile0,
                                  "z_surface": self.z_surface, "R": self.R,
                                  "projectile_radius": self.config.projectile_radius_R * self.R,
                                  "projectile_mass": float(self.state.mass[self._p()]),
                                  "v0": self.config.v, "frame_times": list(self.frame_times)})
            self._write_checkpoint(f.create_group("checkpoint"))
        self.frames_written += len(self.frames_pending)
        self.frames_pending = []

    def _write_checkpoint(self, g) -> None:
        sim, s, nl = self.sim, self.state, self.sim.nlist
        for name in ARRAY_FIELDS:
            g.create_dataset(name, data=getattr(s, name))
        g.create_dataset("F", data=sim.F)
        g.create_dataset("T", data=sim.T)
        g.create_dataset("D", data=sim.D)
        g.create_dataset("held", data=sim.held())
        g.create_dataset("work", data=sim.work)
        g.create_dataset("x_ref", data=nl.x_ref)
        g.create_dataset("half_skin", data=nl.half_skin)
        g.create_dataset("x_large_build", data=nl.x_large_build if nl.x_large_build is not None
                         else nl.x_ref)
        g.attrs["time"] = s.time
        g.attrs["step"] = s.step
        g.attrs["builds"] = nl.stats.builds
        g.attrs["large_builds"] = nl.stats.large_builds
        g.attrs["d_small_at_large_build"] = sim._d_small_at_large_build
        g.attrs["e0"] = sim.e0 if sim.e0 is not None else math.nan
        g.attrs["next_frame_t"] = self.next_frame_t
        g.attrs["e_projectile0"] = self.e_projectile0

    @classmethod
    def resume(cls, path: str | Path) -> "ImpactRun":
        """Continue a run from the checkpoint in its file (bit-identical continuation)."""
        path = Path(path)
        with open_run(path, kind="impact") as f:
            if "checkpoint" not in f:
                raise ValueError(f"'{path}' holds no checkpoint to resume from")
            if f.attrs.get("complete", False):
                raise ValueError(f"'{path}' is a finished run; nothing to resume")
            cfg = ImpactConfig.from_dict(json.loads(f["config"].attrs["json"]))
            mat = read_material(f)
            box = read_box(f)
            g = f["checkpoint"]
            arrays = {name: g[name][()] for name in ARRAY_FIELDS}
            state = State(box=box, time=float(g.attrs["time"]), step=int(g.attrs["step"]), **arrays)
            meta = read_dict_attrs(f["target"])
            series = {k: list(f["projectile"][k][()]) for k in SERIES}
            ledger = {k: list(f["ledger"][k][()]) for k in LEDGER}
            result = read_dict_attrs(f["result"])
            F, T, D, work = g["F"][()], g["T"][()], g["D"][()], g["work"][()]
            held = g["held"][()]
            x_ref, x_large = g["x_ref"][()], g["x_large_build"][()]
            half_skin = g["half_skin"][()] if "half_skin" in g else None
            attrs = dict(g.attrs)
            n_frames = len(f["frames"]) if "frames" in f else 0
        run = cls.__new__(cls)
        run.config, run.material, run.out, run.overwrite = cfg, mat, path, True
        run.target_meta, run.R = meta, mat.radius
        run.z_surface = float(result.pop("z_surface"))
        run.frame_times = list(result.pop("frame_times"))
        for k in ("E_projectile0", "R", "projectile_radius", "projectile_mass", "v0"):
            result.pop(k, None)
        run.result = result
        run.series, run.ledger = series, ledger
        run.frames_pending, run.frames_written = [], n_frames
        run.z_bottom = float(np.min(x_ref[state.types == 1, 2]))
        run.e_projectile0 = float(attrs["e_projectile0"])
        run.next_frame_t = float(attrs["next_frame_t"])
        sim = Simulation.restore(state, mat, dt=float(_read_dt(path)), v_max=max(30.0, 2.0 * cfg.v),
                                 skin=cfg.skin_R * mat.radius, quiet_skin=cfg.quiet_skin_R * mat.radius,
                                 skin_large=cfg.skin_large_R * mat.radius, gravity=cfg.gravity,
                                 x_ref=x_ref, x_large_build=x_large, half_skin=half_skin,
                                 F=F, T=T, D=D, work=work,
                                 builds=int(attrs["builds"]), large_builds=int(attrs["large_builds"]),
                                 d_small_at_large_build=float(attrs["d_small_at_large_build"]),
                                 held=held if held.any() else None)
        sim.e0 = None if math.isnan(attrs["e0"]) else float(attrs["e0"])
        run.sim = sim
        return run


def _read_dt(path: Path) -> float:
    with h5py.File(path, "r") as f:
        return float(f["config"].attrs["dt"])


def setup_impact(target_path: str | Path, config: ImpactConfig, out: str | Path,
                 overwrite: bool = False) -> ImpactRun:
    """Load a target file, place the projectile, check everything before computing."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; pass --overwrite to replace it (or --resume to continue it)")
    if not out.parent.exists():
        raise FileNotFoundError(f"output directory '{out.parent}' does not exist")
    state, tmat, params, checks = load_target(target_path)
    mat = config.material_for(tmat)
    offset = config.offset_R
    if config.random_offset_R > 0:
        offset = draw_offset(config.random_offset_R, config.seed)
        config.offset_R = offset
    full = add_projectile(state, mat, config.v, offset_R=offset, gap_R=config.gap_R,
                          radius_R=config.projectile_radius_R)
    meta = {"source": str(target_path), "params": params,
            "checks": {k: v for k, v in checks.items() if np.isscalar(v) or v is None}}
    return ImpactRun(full, mat, config, out, target_meta=meta, overwrite=overwrite)


def summary_lines(run: ImpactRun) -> list[str]:
    """Human-readable summary: depth, stopping time, where the energy went, residual."""
    res, led = run.result, run.ledger
    e0 = run.e_projectile0
    out = []
    if res["stopped"]:
        out.append(f"stopped ({res['stop_criterion']}) at t = {res['t_stop'] * 1e6:.3f} us, depth "
                   f"{res['penetration_depth_R']:.2f} R (centre), {res['penetration_depth_tip_R']:.2f} R (tip)")
        for crit, key in (("E_th", "eth"), ("plateau", "plateau")):
            if res[f"t_stop_{key}"] is not None:
                out.append(f"  {crit:8s} t = {res[f't_stop_{key}'] * 1e6:.3f} us, depth {res[f'depth_{key}_R']:.2f} R")
            else:
                out.append(f"  {crit:8s} not reached")
    else:
        out.append(f"not stopped by t = {run.state.time * 1e6:.3f} us (t_max)")
    last = {k: v[-1] for k, v in led.items()}
    first = {k: v[0] for k, v in led.items()}

    def share(x):
        return f"{x:11.4e} J  {x / e0:7.2%}"

    ke_target = last["ke_trans"] + last["ke_rot"] - last["ke_projectile"]
    out.append(f"projectile energy at impact {e0:.4e} J; at t = {last['t'] * 1e6:.3f} us it is in")
    out.append(f"  projectile kinetic      {share(last['ke_projectile'])}")
    out.append(f"  target kinetic          {share(ke_target - (first['ke_trans'] + first['ke_rot'] - first['ke_projectile']))}")
    out.append(f"  elastic (Hertz)         {share(last['e_elastic'] - first['e_elastic'])}")
    out.append(f"  surface (adhesion)      {share(last['e_adhesive'] - first['e_adhesive'])}")
    for ch in ("normal", "slide", "roll", "twist"):
        out.append(f"  dissipated, {ch:11s} {share(last[f'w_{ch}'] - first[f'w_{ch}'])}")
    resid = (last["total"] - first["total"]) / e0
    out.append(f"energy-balance residual {resid:.3e} (relative to the projectile energy)")
    out.append(f"{res['steps']} steps, dt = {run.sim.dt:.4g} s, wall {res['wall_s']:.1f} s "
               f"({run.state.n * res['steps'] / max(res['wall_s'], 1e-9):.3g} grain-steps/s)")
    return out
