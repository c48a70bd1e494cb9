"""The aggregate-aggregate collision experiment (docs/collisions.md, "The collision experiment").

Two dust aggregates (:class:`~granmech.aggregate.Aggregate`, or aggregate files), each
turned by a seeded uniform random rotation, are placed in their centre-of-mass frame
along x with a surface gap ``gap_R`` R along the line of motion and an offset
b (r_0 + r_1) in y, r_k being the outer radius of aggregate k (the largest distance of
a grain centre from its centre of mass, plus R).  Aggregate 0 moves at
+v M_1/(M_0 + M_1), aggregate 1 at -v M_0/(M_0 + M_1) along x, no spin, in a box with
no periodic direction (:meth:`granmech.state.Box.open`).

The run samples, every ``sample_every`` steps, the contact clusters (gap below
``contact_gap_R`` R, no periodic images): their number, the grain counts of the two
largest, the clusters that hold grains of both aggregates, the kinetic energy and the
momentum passed between the aggregates.  The first contact is the first sample with a
contact between grains of different origin, or with momentum passed between them (a
contact in between: at tens of m/s a graze can begin and end within one sample).  It
ends when, a window after the first contact (or after t_pass = (gap + 2 (r_0 + r_1)) / v,
the time the bodies need to pass each other ballistically, if that comes first),
(n_clusters, largest, second) have not changed over the window ("settled"), or at
``t_max`` ("t_max").  The window is ``window``, or ``window_crossings`` crossing times
(r_0 + r_1) / v if that is longer; with ``settle_fraction`` f > 0 the rule follows only the
two largest clusters, each allowed to move by f N.  The run file (kind
"collision") holds everything; a run killed at any time continues bit for bit.

The second body may be a :class:`SolidSphere` instead of an aggregate (outcome:
:func:`sphere_outcome`).

Engine level: :class:`CollisionConfig`, :func:`setup_collision`, :class:`CollisionRun`.
User level: :class:`AggregateCollision`, :class:`SolidSphere`, :func:`analyze_collision`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .aggregate import Aggregate
from .analysis.collision import CollisionOutcome, before_after_figure
from .analysis.ejecta import contact_clusters
from .analysis.figures import save
from .config import Validated
from .engine import Simulation
from .io import RunRecord, load_run, open_run, read_run
from .io.values import py_value
from .material import Material, ParameterError
from .runloop import Experiment, RunLoop, check_output
from .state import GRAIN, PROJECTILE, Box, State
from .timestep import V_MAX_DEFAULT, default_timestep

#: columns of the cluster series: name -> unit
SERIES_UNITS = {"t": "s", "n_clusters": "-", "largest": "grains", "second": "grains", "n_mixed": "-",
                "ke": "J", "p_transfer": "kg*m/s"}
SERIES = tuple(SERIES_UNITS)
#: columns of the energy ledger (J except t)
LEDGER = ("t", "ke_trans", "ke_rot", "e_elastic", "e_adhesive", "e_gravity", "w_normal", "w_slide",
          "w_roll", "w_twist", "total")
#: empty space around the bodies in the nominal extent of the open box [R]
BOX_MARGIN_R = 2.0
#: momentum passed between the aggregates, relative to M_0 |u_0|, above which they have met
#: (far above the round-off of the pairwise internal forces, far below one grain's touch)
TRANSFER_TOL = 1e-9

# =========================================================================
# configuration
# =========================================================================

#: key -> (unit, help)
KEYS = {
    "v": ("m/s", "relative speed of the two aggregates' centres of mass (> 0)"),
    "b": ("(r_0 + r_1)", "impact parameter as a fraction of the sum of the outer radii (0 <= b <= 1)"),
    "seed": ("-", "seed of the two random orientations (uniform rotations, PCG64)"),
    "rotate": ("-", "turn the aggregates by their random rotations (False: as given)"),
    "gap_R": ("R", "initial surface gap along the line of motion"),
    "dt": ("s", "time step (0 = default from the contact time scales at v_max = max(30 m/s, 2 v))"),
    "skin_R": ("R", "Verlet skin of the moving grains"),
    "quiet_skin_R": ("R", "skin of the grains away from any motion (<= skin_R)"),
    "t_max": ("s", "hard cap of simulated time"),
    "window": ("s", "end rule: (n_clusters, largest, second) unchanged over this time, counted from the "
                    "first contact (or t_pass)"),
    "window_crossings": ("(r_0 + r_1) / v", "end rule: the window is at least this many crossing times "
                                            "(r_0 + r_1) / v (0 = window alone)"),
    "settle_fraction": ("N", "end rule: 0 = (n_clusters, largest, second) exactly unchanged; > 0 = largest "
                             "and second each within this fraction of all grains of their values at the "
                             "last change"),
    "sample_every": ("steps", "cadence of the cluster statistics (and of the end rule)"),
    "ledger_every": ("steps", "energy ledger cadence"),
    "frame_every": ("s", "snapshot cadence of all grains (first and last always)"),
    "checkpoint_every_steps": ("steps", "checkpoint cadence in steps"),
    "checkpoint_every_wall": ("s", "checkpoint cadence in wall-clock seconds"),
    "energy_tolerance": ("-", "stop when the ledger drifts by more than this x the initial kinetic energy"),
    "contact_gap_R": ("R", "grains with a gap below this touch (clusters, first contact)"),
}


@dataclass
class CollisionConfig(Validated):
    """All parameters of an aggregate collision, validated on construction (a bad value:
    ParameterError naming the field and its unit); from keywords, :meth:`from_dict` or
    :meth:`from_toml`."""

    KEYS = KEYS

    v: float = 1.0
    b: float = 0.0
    seed: int = 0
    rotate: bool = True
    gap_R: float = 1.0
    dt: float = 0.0
    skin_R: float = 0.4
    quiet_skin_R: float = 0.02
    t_max: float = 30e-6
    window: float = 2e-6
    window_crossings: float = 0.0
    settle_fraction: float = 0.0
    sample_every: int = 500
    ledger_every: int = 5000
    frame_every: float = 5e-6
    checkpoint_every_steps: int = 50_000
    checkpoint_every_wall: float = 300.0
    energy_tolerance: float = 0.05
    contact_gap_R: float = 0.01
    material: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        num = self._num
        num("v", 0.0, 1e4, lo_open=True)
        num("b", 0.0, 1.0)
        num("seed", 0, integer=True)
        if not isinstance(self.rotate, (bool, np.bool_)):
            raise ParameterError(f"rotate must be true or false (-), got {self.rotate!r}")
        self.rotate = bool(self.rotate)
        num("gap_R", 0.0)
        num("dt", 0.0)
        num("skin_R", 0.0, 2.0, lo_open=True)
        num("quiet_skin_R", 0.0, self.skin_R, lo_open=True)
        num("t_max", 0.0, lo_open=True)
        num("window", 0.0, lo_open=True)
        num("window_crossings", 0.0)
        num("settle_fraction", 0.0, 1.0)
        num("sample_every", 1, integer=True)
        num("ledger_every", 1, integer=True)
        num("frame_every", 0.0, lo_open=True)
        num("checkpoint_every_steps", 1, integer=True)
        num("checkpoint_every_wall", 0.0, lo_open=True)
        num("energy_tolerance", 0.0, lo_open=True)
        num("contact_gap_R", 0.0)
        self._check_material()

    @property
    def v_max(self) -> float:
        """The largest relative speed the step must resolve [m/s]: max(30, 2 v), as an impact."""
        return max(V_MAX_DEFAULT, 2.0 * self.v)

    def material_for(self, material: Material) -> Material:
        """The run's material: the aggregates', with the [material] overrides (gamma and the
        radius must stay: the aggregates' contacts sit at that gamma's delta_equ)."""
        for name, unit in (("gamma", "J/m^2"), ("radius", "m")):
            if name in self.material and self.material[name] != getattr(material, name):
                raise ParameterError(f"material {name} = {self.material[name]:g} {unit} differs from the "
                                     f"aggregates' {getattr(material, name):g} {unit}: they were built for it; "
                                     f"build the aggregates with that material instead")
        return material.replace(**self.material) if self.material else material


CollisionConfig.__doc__ += "\n\n    Fields [unit] = default: meaning\n\n" + CollisionConfig.field_table(
    "overrides of the aggregates' material (Material fields and crossover rates)") + "\n"


def collision_config(config: CollisionConfig | str | Path | dict | None = None, **options: Any) -> CollisionConfig:
    """A :class:`CollisionConfig` from a config, a TOML file or a dict, ``options`` overriding."""
    options = {k: v for k, v in options.items() if v is not None}
    if config is None:
        return CollisionConfig.from_dict(options)
    if isinstance(config, CollisionConfig):
        return CollisionConfig.from_dict({**config.to_dict(), **options})
    if isinstance(config, (str, Path)):
        return CollisionConfig.from_toml(config, options)
    if isinstance(config, dict):
        return CollisionConfig.from_dict({**config, **options})
    raise TypeError(f"config must be a CollisionConfig, a TOML path or a dict, got {type(config).__name__}")


# =========================================================================
# the set-up
# =========================================================================

def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation matrix (3, 3): the unit quaternion of four normal
    deviates (uniform on the 3-sphere, hence Haar-uniform on SO(3))."""
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def orientations(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The rotations of aggregates 0 and 1 for ``seed`` (numpy PCG64(seed), in that order)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    return random_rotation(rng), random_rotation(rng)


def outer_radius(x: np.ndarray, R: float) -> float:
    """Largest distance of a grain centre from the centre of mass (the mean of x) plus R [m]."""
    d = x - x.mean(axis=0)
    return float(np.sqrt(np.einsum("ij,ij->i", d, d)).max()) + R


def approach_distance(x0: np.ndarray, x1: np.ndarray, R: float, contact: float | None = None) -> float | None:
    """How far [m] body 1 (centres x1) must move along -x, rigidly, until a body of it
    touches one of body 0 (centre distance d = ``contact``, default 2R): min over the pairs
    whose centres are less than d apart across x of (x1 - x0) - sqrt(d^2 - rho^2).  None when
    no pair meets (the bodies miss each other)."""
    d, d2 = (2.0 * R, 4.0 * R * R) if contact is None else (contact, contact * contact)
    t0, t1 = cKDTree(x0[:, 1:]), cKDTree(x1[:, 1:])
    m = t0.sparse_distance_matrix(t1, d, output_type="ndarray")
    if len(m) == 0:
        return None
    i, j = m["i"], m["j"]
    rho2 = np.sum((x1[j, 1:] - x0[i, 1:]) ** 2, axis=1)
    return float(np.min(x1[j, 0] - x0[i, 0] - np.sqrt(np.maximum(d2 - rho2, 0.0))))


def place_aggregates(x0: np.ndarray, x1: np.ndarray, R: float, v: float, b: float, gap: float,
                     R1: float | None = None, weights: tuple | None = None) -> dict:
    """Two bodies (centres x0, x1 [m], turned as they will fly) in their centre-of-mass frame:
    body 1 at +x of body 0, offset b (r_0 + r_1) in y, a surface gap ``gap`` [m] along x
    (:func:`approach_distance`; bodies that miss: their x extents R + R1 + gap apart), the
    centre of mass at the origin; velocities +v W_1/W and -v W_0/W along x.  Body 0 is made of
    grains of radius R [m], body 1 of bodies of radius R1 (default R; a solid sphere: one body).
    ``weights`` (W_0, W_1): the bodies' masses (default the counts N_0, N_1: equal grains).

    Returns x (N, 3), v (N, 3) [m/s], the outer radii r_0, r_1 [m], the offset [m]."""
    R1 = R if R1 is None else R1
    p = x0 - x0.mean(axis=0)
    q = x1 - x1.mean(axis=0)
    n0, n1 = len(p), len(q)
    w0, w1 = (n0, n1) if weights is None else weights
    r0, r1 = outer_radius(p, R), outer_radius(q, R1)
    Y = b * (r0 + r1)
    q_y = q + np.array([0.0, Y, 0.0])
    s = approach_distance(p, q_y, R, None if R1 == R else R + R1)
    X = gap - s if s is not None else gap + (R + R1) + float(p[:, 0].max() - q[:, 0].min())
    D = np.array([X, Y, 0.0])
    c0, c1 = -(w1 / (w0 + w1)) * D, (w0 / (w0 + w1)) * D
    u0, u1 = v * w1 / (w0 + w1), -v * w0 / (w0 + w1)
    vel = np.zeros((n0 + n1, 3))
    vel[:n0, 0], vel[n0:, 0] = u0, u1
    return {"x": np.vstack([p + c0, q + c1]), "v": vel, "r_outer_0": r0, "r_outer_1": r1,
            "impact_parameter": Y}


@dataclass(frozen=True)
class SolidSphere:
    """A solid sphere as the second body of a collision: radius ``radius_R`` R (>= 1), of the
    aggregate's material (its density and contact law, no internal structure)."""

    radius_R: float

    def __post_init__(self) -> None:
        r = self.radius_R
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r < 1.0:
            raise ParameterError(f"the solid sphere's radius_R must be a number >= 1 (R), got {r!r}")


def as_aggregate(a, name: str) -> tuple[Aggregate, str]:
    """(Aggregate, source) from an Aggregate or an aggregate file."""
    if isinstance(a, (str, Path)):
        return Aggregate.load(a), str(a)
    if isinstance(a, Aggregate):
        return a, str(a.path or "(built in memory)")
    raise TypeError(f"{name} must be an Aggregate or an aggregate file, got {type(a).__name__}")


def _meta(k: int, agg: Aggregate, source: str) -> dict:
    checks = {key: val for key, val in agg.checks.items() if np.isscalar(val) or val is None}
    return {f"source_{k}": source, f"builder_{k}": agg.builder, f"params_{k}": dict(agg.params),
            f"checks_{k}": checks}


def setup_collision(a, b, config: CollisionConfig, out: str | Path, overwrite: bool = False) -> "CollisionRun":
    """Place two aggregates (Aggregate or aggregate file each) and check everything before computing."""
    out = check_output(out, overwrite, "overwrite=True", "CollisionRun.resume")
    a0, src0 = as_aggregate(a, "the first aggregate")
    sphere = b if isinstance(b, SolidSphere) else None
    if sphere is None:
        a1, src1 = as_aggregate(b, "the second aggregate")
        if a0.material != a1.material:
            differ = [f.name for f in dataclasses.fields(Material)
                      if getattr(a0.material, f.name) != getattr(a1.material, f.name)]
            raise ParameterError(f"the two aggregates are of different materials ({', '.join(differ)} differ); "
                                 f"build them with one Material")
    mat = config.material_for(a0.material)
    R = mat.radius
    rot0, rot1 = orientations(config.seed) if config.rotate else (np.eye(3), np.eye(3))
    x0 = np.asarray(a0.positions, dtype=np.float64) @ rot0.T
    n0 = a0.n
    if sphere is None:
        x1 = np.asarray(a1.positions, dtype=np.float64) @ rot1.T
        n1, radius, types, R1, weights = a1.n, R, GRAIN, R, None
    else:
        R1 = sphere.radius_R * R
        x1, n1 = np.zeros((1, 3)), 1
        radius = np.append(np.full(n0, R), R1)
        types = np.append(np.full(n0, GRAIN, np.int32), PROJECTILE)
        weights = (n0 * mat.mass(R), mat.mass(R1))
    pl = place_aggregates(x0, x1, R, config.v, config.b, config.gap_R * R, R1=R1, weights=weights)
    box = Box.open(pl["x"], radius, BOX_MARGIN_R * R)
    state = State.from_spheres(pl["x"], radius, mat, box, v=pl["v"], types=types, ids=np.arange(1, n0 + n1 + 1))
    m = state.mass
    r0, r1 = pl["r_outer_0"], pl["r_outer_1"]
    setup = {"R": R, "v0": config.v, "b": config.b, "impact_parameter": pl["impact_parameter"],
             "r_outer_0": r0, "r_outer_1": r1, "gap": config.gap_R * R,
             "t_pass": (config.gap_R * R + 2.0 * (r0 + r1)) / config.v,
             "n_grains_0": int(n0), "n_grains_1": int(n1),
             "mass_0": float(m[:n0].sum()), "mass_1": float(m[n0:].sum()),
             "rotation_0": rot0.tolist(), "rotation_1": rot1.tolist()}
    if sphere is None:
        meta = {**_meta(0, a0, src0), **_meta(1, a1, src1)}
    else:
        setup["partner_radius"] = R1
        meta = {**_meta(0, a0, src0), "source_1": "(solid sphere)", "builder_1": "solid_sphere",
                "params_1": {"radius_R": float(sphere.radius_R)},
                "checks_1": {"n_grains": 1, "radius_R": float(sphere.radius_R), "mass": float(m[n0])}}
    return CollisionRun(state, mat, config, out, setup, meta, overwrite=overwrite)


# =========================================================================
# the run
# =========================================================================

def clusters(x: np.ndarray, radius: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """(labels, sizes) of the contact clusters (gap below ``tol`` [m]) in free space:
    :func:`~granmech.analysis.ejecta.contact_clusters` in a period longer than the extent plus
    twice the reach, so that no pair is formed across it."""
    p = x - x.min(axis=0)
    reach = 2.0 * float(radius.max()) + tol
    ext = p.max(axis=0)
    lx, ly = (float(ext[k]) + 2.0 * reach + 1e-9 * float(ext.max() + reach) for k in (0, 1))
    return contact_clusters(p, radius, lx, ly, tol)


class CollisionRun(RunLoop):
    """One aggregate collision: set up by :func:`setup_collision`, run to the end rule, with
    checkpoints (module docstring).  The run file (HDF5, written atomically at every checkpoint
    and at the end) holds /config, /material, /box, /aggregates, /frames, /series, /ledger,
    /result and /checkpoint."""

    def __init__(self, state: State, material: Material, config: CollisionConfig, out: Path,
                 setup: dict, meta: dict, overwrite: bool = False):
        self.config, self.material, self.out, self.overwrite = config, material, Path(out), overwrite
        self.setup, self.meta, self.R = setup, meta, material.radius
        R = material.radius
        self.sim = Simulation(state, material, dt=config.dt or default_timestep(material, config.v_max),
                              skin=config.skin_R * R, quiet_skin=config.quiet_skin_R * R, v_max=config.v_max)
        self.series = {k: [] for k in SERIES}
        self.ledger = {k: [] for k in LEDGER}
        self.frames_pending: list[State] = []
        self.frames_written = 0
        self.frame_times: list[float] = []
        self.result = {"end_reason": None, "settled": False, "t_end": None, "t_first_contact": None,
                       "t_last_change": 0.0, "n_clusters": None, "largest": None, "second": None,
                       "wall_s": 0.0, "cpu_s": 0.0, "steps": 0}
        self.e_kinetic0 = None
        self.next_frame_t = 0.0

    def origin(self) -> np.ndarray:
        """0/1 per body of the state now: the aggregate it came from (by id)."""
        return (self.state.ids > self.setup["n_grains_0"]).astype(np.int64)

    # ----------------------------------------------------------- sampling
    def momentum_transfer(self) -> float:
        """|P_0 - P_0(start)| [kg m/s]: the momentum that has passed into aggregate 0 (its grains
        by id) from aggregate 1; the forces inside an aggregate are pairwise and leave it unchanged."""
        s = self.state
        p0 = (s.mass[:, None] * s.v)[self.origin() == 0].sum(axis=0)
        p0[0] -= self.initial_momentum_0()
        return float(np.linalg.norm(p0))

    def initial_momentum_0(self) -> float:
        """Body 0's momentum along x at the start [kg m/s]: M_0 v W_1 / (W_0 + W_1), the weights
        the grain counts (two aggregates) or the masses (a solid sphere partner)."""
        st = self.setup
        if "partner_radius" in st:
            return st["mass_0"] * st["v0"] * st["mass_1"] / (st["mass_0"] + st["mass_1"])
        return st["mass_0"] * st["v0"] * st["n_grains_1"] / (st["n_grains_0"] + st["n_grains_1"])

    def _changed(self, now: tuple) -> bool:
        """Whether (n_clusters, largest, second) counts as changed for the end rule: any change
        since the last sample, or with ``settle_fraction`` f > 0, largest or second moved by
        more than f N from its value at the last change."""
        ser, f = self.series, self.config.settle_fraction
        if f == 0.0:
            return now != (ser["n_clusters"][-1], ser["largest"][-1], ser["second"][-1])
        i = ser["t"].index(self.result["t_last_change"])
        tol = f * len(self.state.ids)
        return abs(now[1] - ser["largest"][i]) > tol or abs(now[2] - ser["second"][i]) > tol

    def _sample(self) -> None:
        s, ser, res = self.state, self.series, self.result
        labels, sizes = clusters(s.x, s.radius, self.config.contact_gap_R * self.R)
        from1 = np.bincount(labels, weights=self.origin(), minlength=len(sizes))
        n_mixed = int(np.count_nonzero((from1 > 0) & (from1 < sizes)))
        top = np.sort(sizes)[::-1]
        now = (len(sizes), int(top[0]), int(top[1]) if len(top) > 1 else 0)
        if ser["t"] and self._changed(now):
            res["t_last_change"] = s.time
        dp = self.momentum_transfer()
        p_ref = self.initial_momentum_0()
        if res["t_first_contact"] is None and (n_mixed or dp > TRANSFER_TOL * p_ref):
            res["t_first_contact"] = s.time
        res["n_clusters"], res["largest"], res["second"] = now
        et, er = s.kinetic_energy()
        for k, val in zip(SERIES, (s.time, *now, n_mixed, et + er, dp)):
            ser[k].append(float(val))

    def _sample_ledger(self) -> None:
        e = self.sim.check_energy(self.e_kinetic0, self.config.energy_tolerance)
        e["t"] = self.state.time
        for k in LEDGER:
            self.ledger[k].append(float(e[k]))

    @property
    def window(self) -> float:
        """The end rule's window [s]: max(window, window_crossings (r_0 + r_1) / v)."""
        st = self.setup
        return max(self.config.window, self.config.window_crossings * (st["r_outer_0"] + st["r_outer_1"]) / st["v0"])

    def _done(self) -> str | None:
        cfg, res, t, half = self.config, self.result, self.state.time, 0.5 * self.sim.dt
        t0 = min(self.setup["t_pass"], math.inf if res["t_first_contact"] is None else res["t_first_contact"])
        window = self.window
        if t - t0 >= window - half and t - res["t_last_change"] >= window - half:
            return "settled"
        if t >= cfg.t_max - half:
            return "t_max"
        return None

    # ---------------------------------------------------------------- run
    def started(self) -> bool:
        return self.e_kinetic0 is not None

    def _finish(self, reason: str) -> None:
        self.result["settled"] = reason == "settled"

    def start(self) -> None:
        """Record the initial samples and frame."""
        et, er = self.state.kinetic_energy()
        self.e_kinetic0 = et + er
        self._sample()
        self._sample_ledger()
        self._frame()
        self.next_frame_t = self.config.frame_every

    # ------------------------------------------------------------ file I/O
    def record(self, final: bool) -> RunRecord:
        """The run as the file stores it (frames aside)."""
        sim = self.sim
        ck = self.checkpoint()
        extras = {"E_kinetic0": self.e_kinetic0, **self.setup}
        return RunRecord(config_json=self.config.to_json(), material=self.material, box=self.state.box,
                         dt=sim.dt, z_surface=None, timestep_report=sim.timestep_report or {},
                         target_meta=self.meta, series=self.series, ledger=self.ledger, result=self.result,
                         extras=extras, complete=final, checkpoint=ck, n_frames=self.frames_written,
                         frame_times=self.frame_times, kind="collision", units=SERIES_UNITS)

    @classmethod
    def resume(cls, path: str | Path) -> "CollisionRun":
        """Continue a run from the checkpoint in its file (bit-identical continuation)."""
        path = Path(path)
        with open_run(path, kind="collision") as f:
            if f.attrs.get("complete", False):
                raise ValueError(f"'{path}' is a finished collision run ({py_value(f['result'].attrs['end_reason'])} "
                                 f"at t = {float(f['result'].attrs['t_end']):.4g} s); nothing to resume")
        rec = read_run(path, kind="collision")
        ck, mat = rec.checkpoint, rec.material
        cfg = CollisionConfig.from_dict(json.loads(rec.config_json))
        run = cls.__new__(cls)
        run.config, run.material, run.out, run.overwrite = cfg, mat, path, True
        run.R, run.meta = mat.radius, rec.target_meta
        run.setup = {k: v for k, v in rec.extras.items() if k != "E_kinetic0"}
        run.e_kinetic0 = rec.extras["E_kinetic0"]
        run.frame_times = list(rec.frame_times)
        run.result, run.series, run.ledger = rec.result, rec.series, rec.ledger
        run.frames_pending, run.frames_written = [], rec.n_frames
        run.next_frame_t = ck.next_frame_t
        R = mat.radius
        sim = Simulation.restore(ck.state, mat, dt=rec.dt, v_max=cfg.v_max, skin=cfg.skin_R * R,
                                 quiet_skin=cfg.quiet_skin_R * R, x_ref=ck.x_ref,
                                 x_large_build=ck.x_large_build, half_skin=ck.half_skin,
                                 F=ck.F, T=ck.T, D=ck.D, work=ck.work, builds=ck.builds,
                                 large_builds=ck.large_builds,
                                 d_small_at_large_build=ck.d_small_at_large_build)
        sim.e0 = ck.e0
        run.sim = sim
        return run


def summary_lines(run: CollisionRun) -> list[str]:
    """Human-readable summary: end, first contact, clusters, ledger residual, speed of the run."""
    res, st, led = run.result, run.setup, run.ledger
    tfc = res["t_first_contact"]
    out = [f"{st['n_grains_0']} + {st['n_grains_1']} grains, v = {st['v0']:g} m/s, b = {st['b']:g} "
           f"(offset {st['impact_parameter'] / run.R:.2f} R), t_pass = {st['t_pass'] * 1e6:.3f} us",
           "first contact " + (f"at t = {tfc * 1e6:.3f} us" if tfc is not None else "never"),
           f"at t = {run.state.time * 1e6:.3f} us: {res['n_clusters']} clusters, largest {res['largest']}, "
           f"second {res['second']} grains" + (f" ({res['end_reason']})" if res["end_reason"] else "")]
    if led["total"]:
        out.append(f"energy-balance residual {(led['total'][-1] - led['total'][0]) / run.e_kinetic0:.3e} "
                   f"(relative to the initial kinetic energy {run.e_kinetic0:.4e} J)")
    if res["wall_s"] > 0:
        out.append(f"{run.state.step} steps, dt = {run.sim.dt:.4g} s, wall {res['wall_s']:.1f} s "
                   f"({run.state.n * run.state.step / res['wall_s']:.3g} grain-steps/s)")
    return out


# =========================================================================
# user level
# =========================================================================

def collision_status(run: "CollisionRun") -> str:
    """The cluster counts for the progress bar."""
    res = run.result
    return f"clusters={res['n_clusters']} largest={res['largest']} second={res['second']}"


class AggregateCollision(Experiment):
    """Two aggregates collided at relative speed v with impact parameter b_frac (r_0 + r_1).

    a, b : :class:`~granmech.aggregate.Aggregate` objects or aggregate files
    v : relative speed [m/s]; b_frac : impact parameter [fraction of r_0 + r_1]; seed : orientations
    out : the run file; None writes it into a new temporary directory (see :attr:`out`)
    config : a CollisionConfig, a TOML file or a dict; ``options`` override it (any
        CollisionConfig field: ``t_max`` [s], ``gap_R`` [R], ``material={...}``, ...)

    >>> c = AggregateCollision(a, b, v=1.0, b_frac=0.5, seed=3, t_max=10e-6)   # doctest: +SKIP
    >>> c.run(progress=True); out = c.analyze(figures="figs")                 # doctest: +SKIP

    ``run``, ``summary``, ``out``, ``config``, ``state``, ``result`` and ``experiment`` (the
    :class:`CollisionRun`): :class:`~granmech.runloop.Experiment`.
    """

    BAR = "collision"
    _status = staticmethod(collision_status)
    _summary = staticmethod(summary_lines)

    def __init__(self, a, b, v: float | None = None, b_frac: float | None = None, seed: int | None = None, *,
                 out: str | Path | None = None, config: CollisionConfig | str | Path | dict | None = None,
                 overwrite: bool = False, **options: Any):
        if v is None and config is None and "v" not in options:
            raise ParameterError("give the relative speed v [m/s] (or a config that sets it)")
        cfg = collision_config(config, v=v, b=b_frac, seed=seed, **options)
        if out is None:
            out = Path(tempfile.mkdtemp(prefix="granmech-collision-")) / "run.h5"
        self._run = setup_collision(a, b, cfg, out, overwrite=overwrite)

    @classmethod
    def resume(cls, path: str | Path) -> "AggregateCollision":
        """The run in ``path`` continued from its last checkpoint (call :meth:`run`)."""
        self = cls.__new__(cls)
        self._run = CollisionRun.resume(path)
        return self

    def analyze(self, figures: str | Path | None = None) -> dict:
        """:func:`analyze_collision` of the run file."""
        return analyze_collision(self.out, figures=figures)

    def __repr__(self) -> str:
        return f"AggregateCollision(v={self.config.v} m/s, b={self.config.b}, out='{self.out}', t={self.state.time:.3g} s)"


#: The outcome classes of an aggregate against a solid sphere.
SPHERE_CLASSES = ("sticking", "bouncing", "fragmentation")


def sphere_outcome(final, n0: int, R: float, contact_gap_R: float = 0.01, stick_fraction: float = 0.5,
                   bounce_fraction: float = 0.75) -> dict:
    """The outcome of an aggregate (ids 1..n0) against a solid sphere (id n0 + 1) in a frame.

    Clusters by contact (gap < contact_gap_R R) in free space.  ``sphere_collision_class``:
    "sticking" when the sphere's cluster holds more than ``stick_fraction`` of the aggregate's
    grains, else "bouncing" when one cluster without the sphere holds more than
    ``bounce_fraction`` of them, else "fragmentation".  Also the fractions, the number of
    fragments of the aggregate away from the sphere, the speeds [m/s] of the sphere and of that
    largest free remnant (centre of mass), and their relative speed."""
    x, radius, ids = np.asarray(final.x), np.asarray(final.radius), np.asarray(final.ids)
    v = np.asarray(final.v)
    labels, sizes = clusters(x, radius, contact_gap_R * R)
    agg = ids <= n0
    isph = int(np.flatnonzero(ids == n0 + 1)[0])
    ls = labels[isph]
    on = float(np.count_nonzero(agg & (labels == ls))) / n0
    free = agg & (labels != ls)
    counts = np.bincount(labels[free], minlength=len(sizes))
    big = int(np.argmax(counts)) if free.any() else None
    free_fraction = float(counts[big]) / n0 if big is not None else 0.0
    cls = "sticking" if on > stick_fraction else "bouncing" if free_fraction > bounce_fraction else "fragmentation"
    out = {"sphere_collision_class": cls, "sphere_aggregate_on_sphere_fraction": on,
           "sphere_aggregate_largest_free_fraction": free_fraction,
           "sphere_aggregate_n_free_fragments": int(np.count_nonzero(counts)),
           "sphere_speed": float(np.linalg.norm(v[isph]))}
    if big is not None:
        sel = labels == big
        m = np.asarray(final.mass)[sel] if getattr(final, "mass", None) is not None else radius[sel] ** 3
        vc = (m[:, None] * v[sel]).sum(axis=0) / m.sum()
        out["sphere_remnant_speed"] = float(np.linalg.norm(vc))
        out["sphere_relative_speed"] = float(np.linalg.norm(vc - v[isph]))
    else:
        out["sphere_remnant_speed"] = out["sphere_relative_speed"] = None
    return out


def analyze_collision(path: str | Path, figures: str | Path | None = None) -> dict:
    """The outcome of a collision run file: :class:`~granmech.analysis.collision.CollisionOutcome`
    of its last frame (origin from the ids, phi_initial from the aggregates' checks phi_c,
    v_rel_initial = v), plus the run's result and set-up; with ``figures`` (a directory) the
    outcome figure (collision_outcome.png) and the before/after projection (collision_before_after.png)."""
    run = load_run(path, kind="collision")
    res, cfg, meta = run["result"], run["config"], run["aggregates"]
    n0, R = int(res["n_grains_0"]), float(res["R"])
    last = run["last"]
    if res.get("partner_radius") is not None:
        out = {**{k: v for k, v in res.items() if k != "frame_times"}, "complete": run["complete"],
               **sphere_outcome(last, n0, R, cfg["contact_gap_R"])}
        out["sphere_restitution"] = None if out["sphere_relative_speed"] is None else \
            out["sphere_relative_speed"] / float(cfg["v"])
        if figures is not None:
            d = Path(figures)
            d.mkdir(parents=True, exist_ok=True)
            save(before_after_figure(run["first"], last, n0, R), d / "collision_before_after.png")
        return out
    phi = tuple(meta.get(f"checks_{k}", {}).get("phi_c") for k in (0, 1))
    co = CollisionOutcome(R, contact_gap_R=cfg["contact_gap_R"], phi_initial=phi, v_rel_initial=cfg["v"],
                          density=run["material"].density)
    co.compute(last, (last.ids > n0).astype(np.int64), lx=None, ly=None)
    out = {**{k: v for k, v in res.items() if k != "frame_times"}, "complete": run["complete"], **co.results()}
    if figures is not None:
        d = Path(figures)
        d.mkdir(parents=True, exist_ok=True)
        save(co.figure(plane="xy"), d / "collision_outcome.png")
        save(before_after_figure(run["first"], last, n0, R), d / "collision_before_after.png")
    return out
