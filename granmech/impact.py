"""The impact experiment: a projectile shot into a porous target (docs/model.md §4).

The projectile is a solid sphere of radius 3R and mass 27 m (the grain
material's density; no internal structure) with silica contact properties, or an
aggregate of grains (``projectile_file``: a porous projectile that can break up).  It
starts with its lowest point ``gap_R`` (default 0.5 R) above the highest grain,
moving at v along a path at ``incidence_deg`` from the normal (default 0: straight
down) that brings its lowest point onto the plane of the highest grain top right
above the impact point (box centre plus an offset).  The run follows the
projectile's centre of mass (of a sphere: its centre).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np

from .config import ImpactConfig
from .engine import Simulation
from .io import LEDGER, SERIES, Checkpoint, RunRecord, load_target, read_run
from .material import Material, ParameterError
from .runloop import RunLoop, check_output
from .state import PROJECTILE, PROJECTILE_GRAIN, State

#: projectile radius in grain radii (docs/model.md §4)
PROJECTILE_RADIUS_R = 3.0


def path_direction(incidence_deg: float) -> np.ndarray:
    """Unit vector of the projectile's path: (sin a, 0, -cos a) for the angle a from the normal."""
    a = math.radians(incidence_deg)
    return np.array([math.sin(a), 0.0, -math.cos(a)])


def _start_point(state: State, material: Material, offset_R, gap_R: float, lowest_R: float,
                 incidence_deg: float) -> np.ndarray:
    """The start of the projectile's centre (of mass) [m]: its lowest point (``lowest_R`` R below
    the centre) ``gap_R`` R above the highest grain top, on the path that brings that point onto
    the top's plane right above the impact point (box centre + offset)."""
    R = material.radius
    box = state.box
    ox, oy = (float(o) for o in offset_R)
    if abs(ox) * R > box.lx / 2 or abs(oy) * R > box.ly / 2:
        raise ParameterError(f"offset ({ox:g}, {oy:g}) R lies outside the box "
                             f"(half-width {box.lx / 2 / R:g} x {box.ly / 2 / R:g} R)")
    if not (gap_R >= 0 and math.isfinite(gap_R)):
        raise ParameterError(f"gap must be a length >= 0 in R, got {gap_R!r}")
    top = float(np.max(state.x[:, 2] + state.radius)) if state.n else box.zhi
    back = gap_R * R * math.tan(math.radians(incidence_deg))
    return np.array([(box.lx / 2 + ox * R - back) % box.lx, (box.ly / 2 + oy * R) % box.ly,
                     top + gap_R * R + lowest_R * R])


def _check_speed(v) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ParameterError(f"impact speed v must be a positive speed in m/s, got {v!r}")
    return float(v)


def _with_bodies(state: State, x, v, radius, mass, types, image=None) -> State:
    """The state with the bodies appended (at rest in rotation, ids after the last; ``image``:
    their periodic image counts, default 0)."""
    n = len(x)
    image = np.zeros((n, 2), np.int32) if image is None else image
    next_id = int(state.ids.max()) + 1 if state.n else 1
    return State(
        x=np.vstack([state.x, x]), v=np.vstack([state.v, v]), omega=np.vstack([state.omega, np.zeros((n, 3))]),
        radius=np.append(state.radius, radius), mass=np.append(state.mass, mass),
        inertia=np.append(state.inertia, 0.4 * mass * radius * radius),
        ids=np.append(state.ids, np.arange(next_id, next_id + n)), types=np.append(state.types, types),
        box=state.box, image=np.vstack([state.image, image]), time=state.time, step=state.step)


def add_projectile(state: State, material: Material, v: float, offset_R=(0.0, 0.0),
                   gap_R: float = 0.5, radius_R: float = PROJECTILE_RADIUS_R,
                   incidence_deg: float = 0.0) -> State:
    """A new state: the target's grains plus the solid projectile (last body).

    v : impact speed [m/s] (> 0, along :func:`path_direction`)
    offset_R : lateral offset (x, y) of the impact point from the box centre [R]
    gap_R : height of the projectile's lowest point above the highest grain top [R]
    radius_R : projectile radius [R]
    incidence_deg : angle of the path from the normal [deg] (0 = straight down)
    """
    v = _check_speed(v)
    rp = radius_R * material.radius
    mp = material.mass(rp)
    xp = _start_point(state, material, offset_R, gap_R, radius_R, incidence_deg)
    return _with_bodies(state, xp[None, :], (v * path_direction(incidence_deg))[None, :], np.array([rp]),
                        np.array([mp]), np.array([PROJECTILE], np.int32))


def add_aggregate_projectile(state: State, material: Material, aggregate, v: float, offset_R=(0.0, 0.0),
                             gap_R: float = 0.5, incidence_deg: float = 0.0,
                             rotation: np.ndarray | None = None) -> State:
    """A new state: the target's grains plus the grains of ``aggregate`` (type 3, ids after the
    target's), turned by ``rotation`` (3 x 3; None = as given), all moving at v along the path
    (:func:`add_projectile` for the placement; the lowest grain's bottom is the lowest point)."""
    v = _check_speed(v)
    if aggregate.material.radius != material.radius or aggregate.material.gamma != material.gamma:
        raise ParameterError(f"the projectile aggregate's grains (R = {aggregate.material.radius:g} m, gamma = "
                             f"{aggregate.material.gamma:g} J/m^2) differ from the target's (R = "
                             f"{material.radius:g} m, gamma = {material.gamma:g} J/m^2)")
    R = material.radius
    x = aggregate.positions - aggregate.positions.mean(axis=0)
    if rotation is not None:
        x = x @ np.asarray(rotation, dtype=np.float64).T
    lowest_R = float(-x[:, 2].min()) / R + 1.0
    x = x + _start_point(state, material, offset_R, gap_R, lowest_R, incidence_deg)
    # grains beyond a periodic face are wrapped into the box and keep their image count, so
    # that the unwrapped aggregate stays whole
    lengths = np.array([state.box.lx, state.box.ly])
    image = np.floor(x[:, :2] / lengths).astype(np.int32)
    x[:, :2] -= image * lengths
    n = len(x)
    return _with_bodies(state, x, np.tile(v * path_direction(incidence_deg), (n, 1)), np.full(n, R),
                        np.full(n, material.mass(R)), np.full(n, PROJECTILE_GRAIN, np.int32), image=image)


def projectile_rotation(seed: int) -> np.ndarray:
    """The rotation of an aggregate projectile for ``seed``: uniform on SO(3), from the first
    stream spawned by ``numpy.random.SeedSequence(seed)`` (the offset draws use PCG64(seed) itself)."""
    from .aggregate.ballistic import random_rotation

    return random_rotation(np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(1)[0])))


# =========================================================================
# the experiment
# =========================================================================

def draw_offset(radius_R: float, seed: int) -> tuple[float, float]:
    """An offset uniform in a disc of radius ``radius_R`` [R] (numpy PCG64(seed))."""
    rng = np.random.Generator(np.random.PCG64(seed))
    r = radius_R * math.sqrt(rng.random())
    a = 2 * math.pi * rng.random()
    return (r * math.cos(a), r * math.sin(a))


def projectile_radius(state: State, config: ImpactConfig, R: float) -> float:
    """The projectile's radius [m]: of the solid sphere, or of an aggregate its outer radius (the
    largest distance of a grain centre from the centre of mass, plus R) in ``state``."""
    if not config.projectile_file:
        return config.projectile_radius_R * R
    sel = state.types == PROJECTILE_GRAIN
    x = state.x[sel].copy()
    x[:, :2] += state.image[sel] * np.array([state.box.lx, state.box.ly])
    x = x - x.mean(axis=0)
    return float(np.sqrt(np.einsum("ij,ij->i", x, x)).max()) + R


class ImpactRun(RunLoop):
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
                       "wall_s": 0.0, "cpu_s": 0.0, "steps": 0}
        self.z_bottom = float(np.min(state.x[state.types == 1, 2])) if np.any(state.types == 1) else 0.0
        self.e_projectile0 = None
        self.next_frame_t = 0.0
        self.projectile_radius = projectile_radius(state, config, R)

    # --------------------------------------------------------------- helpers
    def _p(self) -> int:
        """Index of the solid projectile (large bodies are kept last)."""
        return int(self.sim.nlist.large_ids[0])

    @property
    def aggregate_projectile(self) -> bool:
        """The projectile is an aggregate of grains (type 3), not one solid body."""
        return bool(self.config.projectile_file)

    def depth_R(self, z: float) -> tuple[float, float]:
        """Depth of the projectile centre (of mass) and of its tip, the centre less the projectile
        radius (of an aggregate: its outer radius at the start), below the original surface [R]."""
        return (self.z_surface - z) / self.R, (self.z_surface - (z - self.projectile_radius)) / self.R

    def projectile_motion(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(centre of mass, unwrapped [m]; its velocity [m/s]; kinetic energy of that motion,
        M |V|^2 / 2 [J]; mass M [kg]) of the projectile's bodies."""
        s = self.state
        if not self.aggregate_projectile:
            p = self._p()
            ux = s.x[p, 0] + s.image[p, 0] * s.box.lx
            uy = s.x[p, 1] + s.image[p, 1] * s.box.ly
            return np.array([ux, uy, s.x[p, 2]]), s.v[p].copy(), 0.5 * s.mass[p] * float(s.v[p] @ s.v[p]), \
                float(s.mass[p])
        sel = s.types == PROJECTILE_GRAIN
        m = s.mass[sel]
        M = float(m.sum())
        u = s.x[sel].copy()
        u[:, 0] += s.image[sel, 0] * s.box.lx
        u[:, 1] += s.image[sel, 1] * s.box.ly
        xc = (m[:, None] * u).sum(axis=0) / M
        vc = (m[:, None] * s.v[sel]).sum(axis=0) / M
        return xc, vc, 0.5 * M * float(vc @ vc), M

    def _sample(self) -> None:
        s = self.state
        xc, vc, ke, _ = self.projectile_motion()
        for k, val in zip(SERIES, (s.time, xc[0], xc[1], xc[2], vc[0], vc[1], vc[2], ke)):
            self.series[k].append(float(val))

    def _sample_ledger(self) -> dict:
        e = self.sim.check_energy(self.e_projectile0, self.config.energy_tolerance)
        e["t"] = self.state.time
        e["ke_projectile"] = self.series["ke"][-1]
        for k in LEDGER:
            self.ledger[k].append(float(e[k]))
        return e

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
        tip_z = z - self.projectile_radius
        if not res["bottom_warning"] and tip_z - self.z_bottom < cfg.bottom_warning_R * self.R:
            res["bottom_warning"] = True
            warnings.warn(f"the projectile tip is within {cfg.bottom_warning_R:g} R of the target's "
                          f"bottom at t = {t:.3g} s: the result feels the bottom; use a deeper target "
                          f"(build_target(..., height_R=...), CLI granmech target --height)", stacklevel=2)

    def _extra_frame_due(self) -> bool:
        """A frame of ``frames_after_stop`` is due now and not yet taken."""
        res, t, half = self.result, self.state.time, 0.5 * self.sim.dt
        if not res["stopped"]:
            return False
        last = self.frame_times[-1] if self.frame_times else -math.inf
        return any(last < res["t_stop"] + tau - half <= t for tau in self.config.frames_after_stop)

    def _done(self) -> str | None:
        res, t = self.result, self.state.time
        if res["stopped"] and t >= res["t_stop"] + self.config.t_settle - 0.5 * self.sim.dt:
            return "settled after stop"
        if t >= self.config.t_max - 0.5 * self.sim.dt:
            return "t_max"
        return None

    # ----------------------------------------------------------------- run
    def started(self) -> bool:
        return self.e_projectile0 is not None

    def _after_sample(self) -> None:
        self._check_stop()

    def start(self) -> None:
        """Record the initial samples and frame."""
        self._sample()
        self.e_projectile0 = self.series["ke"][0]
        self._sample_ledger()
        self._frame()
        self.next_frame_t = self.config.frame_every

    # ------------------------------------------------------------- file I/O
    def record(self, final: bool) -> RunRecord:
        """The run as the file stores it (frames aside)."""
        sim = self.sim
        ck = self.checkpoint(e_projectile0=self.e_projectile0, z_bottom=self.z_bottom)
        extras = {"E_projectile0": self.e_projectile0, "z_surface": self.z_surface, "R": self.R,
                  "projectile_radius": self.projectile_radius,
                  "projectile_mass": self.projectile_motion()[3], "v0": self.config.v}
        return RunRecord(config_json=self.config.to_json(), material=self.material, box=self.state.box,
                         dt=sim.dt, z_surface=self.z_surface, timestep_report=sim.timestep_report or {},
                         target_meta=self.target_meta, series=self.series, ledger=self.ledger,
                         result=self.result, extras=extras, complete=final, checkpoint=ck,
                         n_frames=self.frames_written, frame_times=self.frame_times)

    @classmethod
    def resume(cls, path: str | Path, **changes) -> "ImpactRun":
        """Continue a run from the checkpoint in its file (bit-identical continuation).

        changes : other values of the recording fields (``config.EXTENDABLE``: t_after_stop,
            t_max [s], frames_after_stop [s], ...) to take a finished run further; they are
            stored in the run's configuration and listed in its result's ``continued_with``.
        """
        path = Path(path)
        rec = read_run(path, finished=bool(changes))
        ck = rec.checkpoint
        cfg = ImpactConfig.from_dict(json.loads(rec.config_json))
        if changes:
            new = cfg.extended(**changes)
            res, t = rec.result, ck.state.time
            late = [tau for tau in new.frames_after_stop if res["stopped"]
                    and res["t_stop"] + tau < t - 0.5 * rec.dt and tau not in cfg.frames_after_stop]
            if late:
                raise ParameterError(f"frames_after_stop {late} s: the run is at t = {t:.4g} s, already past "
                                     f"stop ({res['t_stop']:.4g} s) + those times; frames can be added "
                                     f"ahead of the run only")
            old, cfg = cfg.to_dict(), new
            moved = [f"{k}: {old[k]} -> {v}" for k, v in new.to_dict().items() if old[k] != v]
            rec.result["continued_with"] = "; ".join(filter(None, [rec.result.get("continued_with"), *moved]))
        mat = rec.material
        run = cls.__new__(cls)
        run.config, run.material, run.out, run.overwrite = cfg, mat, path, True
        run.target_meta, run.R = rec.target_meta, mat.radius
        run.z_surface = rec.z_surface
        run.frame_times = list(rec.frame_times)
        run.result = rec.result
        run.series, run.ledger = rec.series, rec.ledger
        run.frames_pending, run.frames_written = [], rec.n_frames
        run.z_bottom = ck.z_bottom
        run.e_projectile0 = ck.e_projectile0
        run.next_frame_t = ck.next_frame_t
        run.projectile_radius = float(rec.extras["projectile_radius"])
        run.sim = restore_simulation(ck, mat, cfg, rec.dt)
        return run


def restore_simulation(checkpoint: Checkpoint, material: Material, config: ImpactConfig, dt: float,
                       ledger: bool = True) -> Simulation:
    """The engine of an impact run at its checkpoint, continuing bit for bit (as
    :meth:`ImpactRun.resume` continues it); ``ledger=False`` without the energy ledger
    (the same trajectory, for timing).  dt [s] is the run's time step (``RunRecord.dt``).
    The checkpoint's state is advanced in place by the simulation."""
    ck, R = checkpoint, material.radius
    sim = Simulation.restore(ck.state, material, dt=dt, v_max=max(30.0, 2.0 * config.v),
                             skin=config.skin_R * R, quiet_skin=config.quiet_skin_R * R,
                             skin_large=config.skin_large_R * R, gravity=config.gravity,
                             x_ref=ck.x_ref, x_large_build=ck.x_large_build, half_skin=ck.half_skin,
                             F=ck.F, T=ck.T, D=ck.D, work=ck.work,
                             builds=ck.builds, large_builds=ck.large_builds,
                             d_small_at_large_build=ck.d_small_at_large_build,
                             held=ck.held if ck.held.any() else None, ledger=ledger)
    sim.e0 = ck.e0
    return sim


def setup_impact(target, config: ImpactConfig, out: str | Path, overwrite: bool = False) -> ImpactRun:
    """Place the projectile on a target and check everything before computing.

    target : a target file [path] or a built :class:`~granmech.target.Target`
    config : the run configuration (not changed; a random offset is drawn into a copy)
    out : the run file to write
    """
    out = check_output(out, overwrite, "overwrite=True, CLI --overwrite", "ImpactRun.resume, CLI --resume")
    if isinstance(target, (str, Path)):
        state, tmat, params, checks = load_target(target)
        source = str(target)
    elif hasattr(target, "to_state") and hasattr(target, "material"):
        state, tmat, params, checks = target.to_state(), target.material, target.params, target.checks
        source = str(getattr(target, "path", None) or "(built in memory)")
    else:
        raise TypeError(f"target must be a target file or a Target, got {type(target).__name__}")
    mat = config.material_for(tmat)
    if config.random_offset_R > 0:
        config = dataclasses.replace(config, offset_R=draw_offset(config.random_offset_R, config.seed))
    meta = {"source": source, "params": params,
            "checks": {k: v for k, v in checks.items() if np.isscalar(v) or v is None}}
    if config.projectile_file:
        from .aggregate import Aggregate

        if not Path(config.projectile_file).is_file():
            raise FileNotFoundError(f"projectile_file '{config.projectile_file}' does not exist (an aggregate "
                                    f"file: granmech aggregate ... -o FILE)")
        agg = Aggregate.load(config.projectile_file)
        rot = projectile_rotation(config.seed)
        full = add_aggregate_projectile(state, mat, agg, config.v, offset_R=config.offset_R, gap_R=config.gap_R,
                                        incidence_deg=config.incidence_deg, rotation=rot)
        meta["projectile"] = {"source": str(config.projectile_file), "builder": agg.builder, "n": agg.n,
                              "params": agg.params, "rotation": rot.tolist(),
                              "checks": {k: v for k, v in agg.checks.items() if np.isscalar(v) or v is None}}
    else:
        full = add_projectile(state, mat, config.v, offset_R=config.offset_R, gap_R=config.gap_R,
                              radius_R=config.projectile_radius_R, incidence_deg=config.incidence_deg)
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
