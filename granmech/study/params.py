"""The parameters a sweep knows, and the validation of their values.

An impact sweep knows the target parameters, the impact parameters (the fields
of :class:`~granmech.config.ImpactConfig`) and ``repeat``; a collision sweep the
aggregate parameters, the collision parameters (the fields of
:class:`~granmech.aggregate_collision.CollisionConfig`) and ``repeat``.  Their
meaning and units are in docs/study.md, "Sweep files".  Every check raises
:class:`~granmech.material.ParameterError` with a message that names where
(file, block) and the parameter.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from ..config import KEYS as IMPACT_KEYS
from ..aggregate_collision import KEYS as COLLISION_KEYS
from ..aggregate_collision import CollisionConfig
from ..config import ImpactConfig
from ..material import Material, ParameterError
from .keys import target_material

#: Target parameters and their defaults (``height_R`` None = ``side_R``).
TARGET_DEFAULTS: dict[str, Any] = {
    "phi": None, "side_R": 93.0, "height_R": None, "target_seed": 0, "gamma": Material().gamma,
    "surface_correction": "mirror", "max_tries": 100, "local_radius_R": 5.0,
}
#: Units of the target parameters (for messages).
TARGET_UNITS = {"phi": "-", "side_R": "R", "height_R": "R (default: side_R)", "target_seed": "-",
                "gamma": "J/m^2", "surface_correction": "mode", "max_tries": "-", "local_radius_R": "R"}
TARGET_PARAMS = tuple(TARGET_DEFAULTS)
#: Impact parameters: the fields of ImpactConfig (``material`` only in [fixed]).
IMPACT_PARAMS = tuple(f.name for f in dataclasses.fields(ImpactConfig))
#: Sweep-level keywords of a grid block.
SWEEP_PARAMS = ("repeat",)
KNOWN_PARAMS = TARGET_PARAMS + IMPACT_PARAMS + SWEEP_PARAMS

#: Aggregate parameters of a collision sweep and their defaults.  Both aggregates come from
#: one builder call each: aggregate 0 with ``aggregate_seed``, aggregate 1 with
#: ``aggregate_seed + 1``.  The size is ``n`` (bpca, bam1, bam2), ``k`` (bcca: 2^k grains)
#: or ``radius_R`` and ``phi`` (sphere).
AGGREGATE_DEFAULTS: dict[str, Any] = {
    "builder": "sphere", "n": None, "k": None, "radius_R": None, "phi": None, "aggregate_seed": 0,
    "gamma": Material().gamma,
}
AGGREGATE_UNITS = {"builder": "sphere | bpca | bcca | bam1 | bam2", "n": "grains", "k": "2^k grains",
                   "radius_R": "R", "phi": "-", "aggregate_seed": "-", "gamma": "J/m^2"}
AGGREGATE_PARAMS = tuple(AGGREGATE_DEFAULTS)
#: Collision parameters: the fields of CollisionConfig (``material`` only in [fixed]).
COLLISION_PARAMS = tuple(f.name for f in dataclasses.fields(CollisionConfig))
#: The parameters of each sweep kind.
KIND_PARAMS = {"impact": KNOWN_PARAMS, "collision": AGGREGATE_PARAMS + COLLISION_PARAMS + SWEEP_PARAMS}


def known_list(kind: str = "impact") -> str:
    """Every known parameter of a sweep kind with its unit, for error messages."""
    if kind == "collision":
        a = ", ".join(f"{k} [{AGGREGATE_UNITS[k]}]" for k in AGGREGATE_PARAMS)
        c = ", ".join(f"{k} [{COLLISION_KEYS[k][0]}]" for k in COLLISION_KEYS)
        return f"aggregate: {a}; collision: {c}, material (table, [fixed] only); repeat (number of repeats)"
    t = ", ".join(f"{k} [{TARGET_UNITS[k]}]" for k in TARGET_PARAMS)
    i = ", ".join(f"{k} [{IMPACT_KEYS[k][0]}]" for k in IMPACT_KEYS)
    return f"target: {t}; impact: {i}, material (table, [fixed] only); repeat (number of repeats)"


def check_names(names: Iterable[str], where: str, grid: bool, kind: str = "impact") -> None:
    """Refuse names unknown to the sweep ``kind``, and ``material`` in a grid (``grid=True``)."""
    unknown = [k for k in names if k not in KIND_PARAMS[kind]]
    if unknown:
        raise ParameterError(f"{where}: unknown parameter(s) {unknown} of a {kind} sweep; known: "
                             f"{known_list(kind)}")
    if grid and "material" in names:
        raise ParameterError(f"{where}: 'material' (a table of material overrides) belongs in [fixed], "
                             f"not in the grid")


def as_list(name: str, value: Any, where: str) -> list:
    """A grid parameter's values as a non-empty list (a scalar is one value)."""
    if isinstance(value, Mapping):
        raise ParameterError(f"{where}: grid parameter '{name}' must be a list of values (or one value), "
                             f"got a table")
    vals = list(value) if isinstance(value, (list, tuple)) else [value]
    if not vals:
        raise ParameterError(f"{where}: grid parameter '{name}' has an empty list of values: the grid is empty")
    return vals


def validate_target(t: dict, where: str) -> dict:
    """Every target parameter, defaults filled in, checked and normalised (``height_R`` resolved)."""
    from ..target import PHI_MAX, n_grains_for, surface_mode, validate_params

    t = {**TARGET_DEFAULTS, **t}
    if t["phi"] is None:
        raise ParameterError(f"{where}: the filling factor phi (dimensionless) must be given in [grid] or "
                             f"[fixed]")
    if isinstance(t["phi"], (int, float)) and not isinstance(t["phi"], bool) and t["phi"] > PHI_MAX:
        raise ParameterError(f"{where}: impossible filling factor phi = {t['phi']:g}: the target builder "
                             f"reaches at most PHI_MAX = {PHI_MAX} (tree growth stalls near 0.38-0.40, "
                             f"docs/target.md)")
    try:
        phi, side, height, seed, tries, rloc = validate_params(t["phi"], t["side_R"], t["height_R"],
                                                               t["target_seed"], t["max_tries"],
                                                               t["local_radius_R"])
        mode = surface_mode(t["surface_correction"])
        mat = Material(gamma=t["gamma"])
    except ParameterError as e:
        msg = str(e).replace("seed must", "target_seed must", 1)
        raise ParameterError(f"{where}: {msg}") from None
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{where}: invalid target parameter: {e}") from None
    if n_grains_for(mat, phi, side, height) < 2:
        raise ParameterError(f"{where}: phi = {phi:g} gives fewer than 2 grains in a {side:g} x {side:g} x "
                             f"{height:g} R^3 volume")
    return {"phi": phi, "side_R": side, "height_R": height, "target_seed": seed, "gamma": float(mat.gamma),
            "surface_correction": mode, "max_tries": tries, "local_radius_R": rloc}


def validate_impact(impact: dict, target: dict, where: str) -> dict:
    """``ImpactConfig.to_dict()`` of the impact parameters, checked against the target's box."""
    mat = dict(impact.get("material", {}) or {})
    if "gamma" in mat:
        raise ParameterError(f"{where}: gamma is a target parameter (a target is built for one gamma, "
                             f"docs/model.md §3): give gamma [J/m^2] in [grid] or [fixed], not in the "
                             f"material table")
    if "radius" in mat:
        raise ParameterError(f"{where}: the grain radius cannot be changed by a run (it is the target's)")
    try:
        cfg = ImpactConfig.from_dict(impact)
        run_mat = cfg.material_for(target_material(target))
        run_mat.delta_equ()
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{where}: invalid impact parameter: {e}") from None
    if cfg.projectile_file:
        raise ParameterError(f"{where}: projectile_file is not a sweep parameter: a sweep's key would name the "
                             f"file, not its content; run an aggregate projectile with granmech impact "
                             f"--projectile (or Impact(..., projectile_file=...))")
    half = 0.5 * target["side_R"]
    ox, oy = cfg.offset_R
    if max(abs(ox), abs(oy)) > half:
        raise ParameterError(f"{where}: offset_R = ({ox:g}, {oy:g}) R lies outside the box (half-width "
                             f"{half:g} R)")
    if cfg.random_offset_R > half:
        raise ParameterError(f"{where}: random_offset_R = {cfg.random_offset_R:g} R exceeds the box's "
                             f"half-width {half:g} R")
    if cfg.projectile_radius_R >= half:
        raise ParameterError(f"{where}: projectile_radius_R = {cfg.projectile_radius_R:g} R does not fit in a "
                             f"box of side {target['side_R']:g} R")
    return cfg.to_dict()


def _int_param(a: dict, name: str, lo: int, hi: int, where: str) -> None:
    v = a[name]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ParameterError(f"{where}: {name} must be an integer in [{lo}, {hi}] ({AGGREGATE_UNITS[name]}), "
                             f"got {v!r}")


def validate_aggregate(a: dict, where: str) -> dict:
    """Every aggregate parameter, defaults filled in and checked; the sizes the builder does
    not use must be left out (they stay None)."""
    from ..aggregate import BUILDER_SIZES
    from ..aggregate.sphere import MIN_RADIUS_R, PHI_MAX

    a = {**AGGREGATE_DEFAULTS, **a}
    builder = a["builder"]
    if builder not in BUILDER_SIZES:
        raise ParameterError(f"{where}: unknown builder {builder!r}; one of {', '.join(BUILDER_SIZES)}")
    need = BUILDER_SIZES[builder]
    for name in ("n", "k", "radius_R", "phi"):
        if name in need and a[name] is None:
            raise ParameterError(f"{where}: builder {builder} needs {name} [{AGGREGATE_UNITS[name]}]")
        if name not in need and a[name] is not None:
            raise ParameterError(f"{where}: builder {builder} takes {', '.join(need)}, not {name}")
    if "n" in need:
        _int_param(a, "n", 2, 10_000_000, where)
    if "k" in need:
        _int_param(a, "k", 1, 24, where)
    if builder == "sphere":
        for name, lo, hi in (("radius_R", MIN_RADIUS_R, 1e4), ("phi", 0.0, PHI_MAX)):
            v = a[name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi or v == 0:
                raise ParameterError(f"{where}: {name} must lie in [{lo:g}, {hi:g}] ({AGGREGATE_UNITS[name]}), "
                                     f"got {v!r}")
            a[name] = float(v)
    _int_param(a, "aggregate_seed", 0, 2 ** 62, where)
    try:
        a["gamma"] = float(Material(gamma=a["gamma"]).gamma)
    except (ParameterError, TypeError, ValueError) as e:
        raise ParameterError(f"{where}: {e}") from None
    return a


def validate_collision(collision: dict, aggregate: dict, where: str) -> dict:
    """``CollisionConfig.to_dict()`` of the collision parameters, checked against the aggregates' material."""
    try:
        cfg = CollisionConfig.from_dict(collision)
        cfg.material_for(Material(gamma=aggregate["gamma"])).delta_equ()
    except ParameterError as e:
        raise ParameterError(f"{where}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{where}: invalid collision parameter: {e}") from None
    return cfg.to_dict()
