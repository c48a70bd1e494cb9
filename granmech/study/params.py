"""The parameters a sweep knows, and the validation of their values.

Target parameters, impact parameters (the fields of
:class:`~granmech.config.ImpactConfig`) and ``repeat``; their meaning and units
are in docs/study.md, "Sweep files".  Every check raises
:class:`~granmech.material.ParameterError` with a message that names where
(file, block) and the parameter.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from ..config import KEYS as IMPACT_KEYS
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


def known_list() -> str:
    """Every known parameter with its unit, for error messages."""
    t = ", ".join(f"{k} [{TARGET_UNITS[k]}]" for k in TARGET_PARAMS)
    i = ", ".join(f"{k} [{IMPACT_KEYS[k][0]}]" for k in IMPACT_KEYS)
    return f"target: {t}; impact: {i}, material (table, [fixed] only); repeat (number of repeats)"


def check_names(names: Iterable[str], where: str, grid: bool) -> None:
    """Refuse unknown parameter names, and ``material`` in a grid (``grid=True``)."""
    unknown = [k for k in names if k not in KNOWN_PARAMS]
    if unknown:
        raise ParameterError(f"{where}: unknown parameter(s) {unknown}; known: {known_list()}")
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
