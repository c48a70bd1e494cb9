"""The canonical configuration of a target and of a run, and their keys.

A key is the first :data:`KEY_LENGTH` hex digits of the SHA-256 of the
canonical JSON of the full configuration (docs/study.md, "Keys, files,
exactly once").
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

from ..config import ImpactConfig
from ..material import Material

#: Version of the key derivation (bump when the canonical configuration changes meaning).
KEY_VERSION = 1
#: The file-layout generation a key names: raised only when a layout change alters what a
#: stored run or target means, so that the study does not reuse it.  File format version 2
#: only added fields (a checkpoint's z_bottom, a run's cpu_s): its runs and version 1's
#: hold the same results, and keep their keys.
KEYED_LAYOUT = 1
#: ImpactConfig fields added since key version 1, with their defaults: a run configuration
#: leaves them out while they hold the default, so that the runs made before the field
#: existed keep their keys (a field added with a default that reproduces the earlier runs).
ADDED_FIELDS = {"frames_after_stop": [], "projectile_file": "", "incidence_deg": 0.0}
#: Hex digits of the SHA-256 kept in a key (64 bits).
KEY_LENGTH = 16


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no spaces; floats as Python's shortest repr; NaN refused."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def short_hash(obj: Any) -> str:
    """The first :data:`KEY_LENGTH` hex digits of the SHA-256 of :func:`canonical_json` of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()[:KEY_LENGTH]


def target_material(target: Mapping[str, Any]) -> Material:
    """The material a target is built with: the defaults with the target's ``gamma`` [J/m^2]."""
    return Material(gamma=float(target["gamma"]))


def target_config(target: Mapping[str, Any]) -> dict:
    """The canonical description of a target: key version, keyed layout, material, parameters."""
    return {"key_version": KEY_VERSION, "format_version": KEYED_LAYOUT, "kind": "target",
            "material": target_material(target).to_dict(), "target": dict(target)}


def run_config(target: Mapping[str, Any], impact: Mapping[str, Any]) -> dict:
    """The canonical description of a run: target + the full ImpactConfig (less the
    :data:`ADDED_FIELDS` at their defaults) + the run's material."""
    cfg = ImpactConfig.from_dict(dict(impact))
    mat = cfg.material_for(target_material(target))
    fields = {k: v for k, v in cfg.to_dict().items() if ADDED_FIELDS.get(k, ...) != v}
    return {"key_version": KEY_VERSION, "format_version": KEYED_LAYOUT, "kind": "impact",
            "material": mat.to_dict(), "target": dict(target), "impact": fields}


def aggregate_config(aggregate: Mapping[str, Any]) -> dict:
    """The canonical description of a collision's two aggregates: key version, keyed layout,
    material, the builder's parameters."""
    return {"key_version": KEY_VERSION, "format_version": KEYED_LAYOUT, "kind": "aggregates",
            "material": Material(gamma=float(aggregate["gamma"])).to_dict(), "aggregate": dict(aggregate)}


def collision_run_config(aggregate: Mapping[str, Any], collision: Mapping[str, Any]) -> dict:
    """The canonical description of a collision run: the aggregates' parameters + the full
    CollisionConfig + the run's material."""
    from ..aggregate_collision import CollisionConfig

    cfg = CollisionConfig.from_dict(dict(collision))
    mat = cfg.material_for(Material(gamma=float(aggregate["gamma"])))
    return {"key_version": KEY_VERSION, "format_version": KEYED_LAYOUT, "kind": "collision",
            "material": mat.to_dict(), "aggregate": dict(aggregate), "collision": cfg.to_dict()}


def target_key(target: Mapping[str, Any]) -> str:
    """Short hash of :func:`target_config` (16 hex digits)."""
    return short_hash(target_config(target))


def run_key(target: Mapping[str, Any], impact: Mapping[str, Any]) -> str:
    """Short hash of :func:`run_config` (16 hex digits)."""
    return short_hash(run_config(target, impact))


def aggregate_key(aggregate: Mapping[str, Any]) -> str:
    """Short hash of :func:`aggregate_config` (16 hex digits): the key of a pair of aggregates."""
    return short_hash(aggregate_config(aggregate))


def collision_key(aggregate: Mapping[str, Any], collision: Mapping[str, Any]) -> str:
    """Short hash of :func:`collision_run_config` (16 hex digits)."""
    return short_hash(collision_run_config(aggregate, collision))
