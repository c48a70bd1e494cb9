"""Validated configuration of an impact run (flags or a TOML file; docs/model.md §4).

Every key has a type, a unit, a default and a range.  A TOML file holds the
keys at top level and, optionally, a ``[material]`` table overriding fields of
the target's material (A, the friction viscosities or their crossover rates
v_slide_star [m/s], omega_roll_star, omega_twist_star [rad/s]; gamma must equal the
target's: a target is built for one gamma, docs/model.md §3).  Unknown keys and
out-of-range values are errors whose message names the key and its unit.

Example ``run.toml``::

    v = 30.0            # m/s
    offset_R = [0, 0]   # R
    t_max = 60e-6       # s
    [material]
    A = 3e-10           # s
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .material import CROSSOVERS, Material, ParameterError

def read_toml(path: str | Path, what: str) -> dict:
    """The table of a TOML file; clear errors for a missing or malformed file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} '{path}' not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{what} '{path}' is not valid TOML: {e}") from None


class Validated:
    """What the run configurations share: each field's check with its unit (``KEYS``:
    name -> (unit, help)), the material overrides, dict / JSON / TOML round trips and the
    field table of the docstring.  Subclasses are dataclasses; ``TUPLES`` names the fields
    kept as tuples (lists in JSON)."""

    KEYS: dict = {}
    TUPLES: tuple = ()

    def _num(self, name, lo=None, hi=None, lo_open=False, integer=False) -> None:
        """Check the number ``name`` against its range; store it as float (or int)."""
        val = getattr(self, name)
        unit = self.KEYS[name][0]
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ParameterError(f"{name} must be a number in {unit}, got {val!r}")
        if integer and int(val) != val:
            raise ParameterError(f"{name} must be an integer ({unit}), got {val!r}")
        if not math.isfinite(val):
            raise ParameterError(f"{name} must be finite ({unit}), got {val!r}")
        if lo is not None and (val < lo or (lo_open and val == lo)):
            op = ">" if lo_open else ">="
            raise ParameterError(f"{name} must be {op} {lo:g} {unit}, got {val:g} {unit}")
        if hi is not None and val > hi:
            raise ParameterError(f"{name} must be <= {hi:g} {unit}, got {val:g} {unit}")
        setattr(self, name, int(val) if integer else float(val))

    def _check_material(self) -> None:
        if not isinstance(self.material, dict):
            raise ParameterError("[material] must be a table of material fields")
        unknown = set(self.material) - set(Material.UNITS) - set(CROSSOVERS)
        if unknown:
            raise ParameterError(f"unknown material key(s) {sorted(unknown)}; known: {[*Material.UNITS, *CROSSOVERS]}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for name in self.TUPLES:
            d[name] = list(d[name])
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict):
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ParameterError(f"unknown configuration key(s) {unknown}; known keys: "
                                 + ", ".join(f"{k} [{cls.KEYS[k][0]}]" for k in cls.KEYS) + ", [material]")
        d = dict(d)
        for name in cls.TUPLES:
            if name in d:
                d[name] = tuple(d[name])
        return cls(**d)

    @classmethod
    def from_toml(cls, path: str | Path, overrides: dict | None = None):
        d = read_toml(path, "configuration file")
        d.update(overrides or {})
        return cls.from_dict(d)

    @classmethod
    def field_table(cls, material_line: str) -> str:
        """``name [unit] = default: help`` for every field (for the class docstring)."""
        defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
        rows = [f"    {k} [{unit}] = {defaults[k]!r}: {text}" for k, (unit, text) in cls.KEYS.items()]
        rows.append(f"    material = {{}}: {material_line}")
        return "\n".join(rows)


#: Largest angle of incidence accepted [deg]: a grazing path would travel many boxes before it hits.
MAX_INCIDENCE_DEG = 80.0

#: key -> (unit, help)
KEYS = {
    "v": ("m/s", "impact speed (> 0)"),
    "offset_R": ("R", "lateral offset (x, y) of the impact point from the box centre"),
    "random_offset_R": ("R", "if > 0: draw the offset uniformly in a disc of this radius from `seed`"),
    "seed": ("-", "seed of the random offset"),
    "gap_R": ("R", "height of the projectile's lowest point above the highest grain"),
    "projectile_radius_R": ("R", "projectile radius (paper: 3); of the solid sphere only"),
    "projectile_file": ("path", "an aggregate file (granmech aggregate) as the projectile, turned by a "
                                "uniform random rotation from `seed`; empty = the solid sphere"),
    "incidence_deg": ("deg", "angle of the path from the surface normal (0 = vertical), tilted towards +x"),
    "dt": ("s", "time step (0 = default from the contact time scales)"),
    "skin_R": ("R", "Verlet skin of the grain list (of the grains near motion)"),
    "quiet_skin_R": ("R", "skin of the grains away from any motion (<= skin_R; = skin_R: one skin for all)"),
    "skin_large_R": ("R", "skin of the projectile's candidate list"),
    "gravity": ("m/s^2", "acceleration along z (negative = down; 0 = none, as in the paper)"),
    "hold_bottom_R": ("R", "hold fixed the grains whose centre lies within this height above the lowest "
                           "grain (0 = a free target, as in the paper)"),
    "E_th": ("J", "stopping threshold of the projectile's kinetic energy (paper: 1e-16)"),
    "plateau_depth_R": ("R", "plateau criterion: depth change below this ..."),
    "plateau_window": ("s", "... over this time window"),
    "t_after_stop": ("s", "simulated time after the stop (crater and ejecta settle)"),
    "t_max": ("s", "hard cap of simulated time"),
    "sample_every": ("steps", "projectile time series cadence"),
    "ledger_every": ("steps", "energy ledger cadence"),
    "frame_every": ("s", "snapshot cadence of all grains (first and last always)"),
    "frames_after_stop": ("s", "more snapshots at these times after the stop; the run goes on to the "
                               "latest of them and t_after_stop"),
    "checkpoint_every_steps": ("steps", "checkpoint cadence in steps"),
    "checkpoint_every_wall": ("s", "checkpoint cadence in wall-clock seconds"),
    "bottom_warning_R": ("R", "warn when the projectile tip comes this close to the lowest grain"),
    "energy_tolerance": ("-", "stop when the ledger drifts by more than this x the projectile energy"),
}


@dataclass
class ImpactConfig(Validated):
    """All parameters of an impact run, validated on construction (a bad value: ParameterError
    with its unit); from keywords, :meth:`from_dict` or :meth:`from_toml`."""

    KEYS = KEYS
    TUPLES = ("offset_R", "frames_after_stop")

    v: float = 5.0
    offset_R: tuple = (0.0, 0.0)
    random_offset_R: float = 0.0
    seed: int = 0
    gap_R: float = 0.5
    projectile_radius_R: float = 3.0
    projectile_file: str = ""
    incidence_deg: float = 0.0
    dt: float = 0.0
    skin_R: float = 0.4
    quiet_skin_R: float = 0.02
    skin_large_R: float = 1.0
    gravity: float = 0.0
    hold_bottom_R: float = 0.0
    E_th: float = 1.0e-16
    plateau_depth_R: float = 0.2
    plateau_window: float = 2.0e-6
    t_after_stop: float = 2.0e-6
    t_max: float = 60e-6
    sample_every: int = 10
    ledger_every: int = 500
    frame_every: float = 5e-6
    frames_after_stop: tuple = ()
    checkpoint_every_steps: int = 50_000
    checkpoint_every_wall: float = 300.0
    bottom_warning_R: float = 5.0
    energy_tolerance: float = 0.05
    material: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        num = self._num
        num("v", 0.0, 1e4, lo_open=True)
        try:
            ox, oy = (float(o) for o in self.offset_R)
        except (TypeError, ValueError):
            raise ParameterError(f"offset_R must be two numbers (x, y) in R, got {self.offset_R!r}") from None
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ParameterError(f"offset_R must be finite (R), got {self.offset_R!r}")
        self.offset_R = (ox, oy)
        num("random_offset_R", 0.0)
        num("seed", 0, integer=True)
        num("gap_R", 0.0)
        num("projectile_radius_R", 1.0)
        if not isinstance(self.projectile_file, (str, Path)):
            raise ParameterError(f"projectile_file must be the path of an aggregate file (or empty), "
                                 f"got {self.projectile_file!r}")
        self.projectile_file = str(self.projectile_file)
        num("incidence_deg", 0.0, MAX_INCIDENCE_DEG)
        num("dt", 0.0)
        num("skin_R", 0.0, 2.0, lo_open=True)
        num("quiet_skin_R", 0.0, self.skin_R, lo_open=True)
        num("skin_large_R", 0.0, 20.0, lo_open=True)
        num("gravity", -1e6, 1e6)
        num("hold_bottom_R", 0.0)
        num("E_th", 0.0, lo_open=True)
        num("plateau_depth_R", 0.0, lo_open=True)
        num("plateau_window", 0.0, lo_open=True)
        num("t_after_stop", 0.0)
        num("t_max", 0.0, lo_open=True)
        num("sample_every", 1, integer=True)
        num("ledger_every", 1, integer=True)
        num("frame_every", 0.0, lo_open=True)
        try:
            times = tuple(float(t) for t in self.frames_after_stop)
        except (TypeError, ValueError):
            raise ParameterError(f"frames_after_stop must be a list of times in s, "
                                 f"got {self.frames_after_stop!r}") from None
        if any(not math.isfinite(t) or t < 0 for t in times):
            raise ParameterError(f"frames_after_stop must be finite times >= 0 s, got {list(times)}")
        self.frames_after_stop = tuple(sorted(set(times)))
        num("checkpoint_every_steps", 1, integer=True)
        num("checkpoint_every_wall", 0.0, lo_open=True)
        num("bottom_warning_R", 0.0)
        num("energy_tolerance", 0.0, lo_open=True)
        self._check_material()

    @property
    def t_settle(self) -> float:
        """How long the run goes on after the stop [s]: t_after_stop or the latest frame after it."""
        return max((self.t_after_stop, *self.frames_after_stop))

    def extended(self, **changes) -> "ImpactConfig":
        """This configuration with longer recording (:data:`EXTENDABLE` fields only), for a
        run continued beyond its end; any other field is refused by name."""
        bad = sorted(set(changes) - set(EXTENDABLE))
        if bad:
            raise ParameterError(f"a run can be continued with other {', '.join(EXTENDABLE)} only; "
                                 f"{', '.join(bad)} would change its physics (start a new run)")
        return ImpactConfig.from_dict({**self.to_dict(), **changes})

    def material_for(self, target_material: Material) -> Material:
        """The run's material: the target's, with the [material] overrides."""
        if "gamma" in self.material and self.material["gamma"] != target_material.gamma:
            raise ParameterError(
                f"material gamma = {self.material['gamma']:g} J/m^2 differs from the target's "
                f"{target_material.gamma:g} J/m^2: a target is built for one gamma (its contacts sit "
                f"at that gamma's delta_equ); build a target for that gamma instead "
                f"(build_target with Material(gamma=...), CLI granmech target --gamma)")
        if "radius" in self.material and self.material["radius"] != target_material.radius:
            raise ParameterError("material radius must equal the target's grain radius (m)")
        return target_material.replace(**self.material) if self.material else target_material


#: Fields that change only how long a run goes on and what it records, not its trajectory:
#: a run may be continued with other values (:meth:`ImpactConfig.extended`).
EXTENDABLE = ("t_after_stop", "t_max", "frame_every", "frames_after_stop", "checkpoint_every_steps",
              "checkpoint_every_wall")


ImpactConfig.__doc__ = (ImpactConfig.__doc__ or "") + "\n\n    Fields [unit] = default: meaning\n\n" + \
    ImpactConfig.field_table("overrides of the target's material (Material fields and crossover rates)") + "\n"
