"""Sweeps: many independent impact runs fanned out on Dask distributed (docs/model.md §6).

A sweep is a set of *points*; each point is one porous target (built once and
cached) plus one impact run on it plus its analysis.  The points come from a
TOML file (or :class:`SweepSpec` built in Python, as :mod:`granmech.paper`
does)::

    [sweep]                      # optional
    name = "speeds"
    run_figures = false          # per-run analysis figures (default: none)

    [fixed]                      # constant values, shared by every block
    side_R = 40                  # R
    t_max = 30e-6                # s

    [grid]                       # full cartesian product of the lists
    phi = [0.191, 0.267, 0.347]  # a scalar is one value
    v = [1, 4, 30]               # m/s
    repeat = 1                   # repeats: impact seeds 0 .. repeat-1

Several blocks, each its own cartesian product (with an optional ``name`` and
an optional ``fixed`` table of its own), are written as an array of tables::

    [[grid]]
    name = "repeats"
    phi = 0.267
    v = 30
    repeat = 9
    [grid.fixed]
    random_offset_R = 3          # R: offsets drawn in a disc, seed = repeat index

Parameters
----------
* target (:data:`TARGET_PARAMS`): ``phi`` [-] (required), ``side_R`` [R]
  (default 93), ``height_R`` [R] (default = side_R), ``target_seed`` [-]
  (default 0), ``gamma`` [J/m^2] (default 0.05; a target is built for one
  gamma, docs/model.md §3, so gamma is a *target* parameter), ``surface_correction``,
  ``max_tries``, ``local_radius_R`` (:func:`granmech.target.build_target`);
* impact: every key of :class:`granmech.config.ImpactConfig` (``v`` [m/s],
  ``random_offset_R`` [R], ``t_max`` [s], ...), and ``material`` (a table of
  material overrides other than gamma and radius) in ``[fixed]`` only;
* ``repeat`` = n: the point is repeated n times with the impact ``seed``
  0 .. n-1 (the seed of the random offset, ``random_offset_R``); the index is
  the ``repeat`` column.  ``repeat`` and ``seed`` exclude each other.

Everything is validated before any run starts (:meth:`SweepSpec.points`):
unknown parameters, an empty grid or an empty list, a parameter in both
``[grid]`` and ``[fixed]``, a filling factor above the builder's limit
(:data:`granmech.target.PHI_MAX`), any value the target builder, the material
or :class:`ImpactConfig` refuses, an offset that does not fit in the box ->
:class:`~granmech.material.ParameterError` naming the block and the parameter.

Keys and layout
---------------
Each point's outputs live under a key derived from its full configuration:
the first 16 hex digits of the SHA-256 of the canonical JSON (sorted keys, no
spaces) of ``{"key_version", "format_version", "material", "target",
"impact"}`` -- the full material (every field, the run's overrides applied),
every target parameter and every ImpactConfig field *with its default filled
in*.  The file-format version (:data:`granmech.io.FORMAT_VERSION`) and
:data:`KEY_VERSION` are part of it; the **code version is not**: a granmech
upgrade that does not change a configuration reuses its finished runs (use a
new output directory to recompute everything with new code).  Targets have
their own key over (material, target parameters)::

    DIR/spec.json                   the resolved sweep (every point, its key)
    DIR/targets/<target-key>.h5     one per (phi, side, height, seed, gamma, ...)
    DIR/runs/<key>/config.json      the point's full configuration
    DIR/runs/<key>/run.h5           the impact run (checkpoints inside)
    DIR/runs/<key>/analysis.json    the analysis row, written atomically last
    DIR/runs/<key>/attempts.log     one line per start / resume / analysis / done
    DIR/results.csv, results.parquet  one row per point

Exactly once
------------
:func:`run_point` is the task: an existing ``analysis.json`` is returned as is
(``status = "cached"``); an incomplete ``run.h5`` is continued from its last
checkpoint (``ImpactRun.resume``, ``"resumed"``); a complete one is only
analysed (``"analysed"``); otherwise the target is built or reused and the run
starts (``"ran"``).  Every file appears atomically (temporary name, rename).
The work on one point and the build of one target are serialised by an
advisory lock (``fcntl.flock`` on a lock file next to them; the OS releases it
when a process dies), so two workers -- or a retried task whose first worker
is still alive -- never compute the same point or build the same target at
once; the second waits, then finds the result.  A killed worker's task is
resubmitted by Dask (``retries=2`` and the scheduler's own ``allowed-failures``
for lost workers) and resumes from the checkpoint.  Runs are deterministic
(fixed seeds; results bit-identical for any thread count), so a retried point
gives the same row.

Threads: a local cluster has ``workers`` processes with one Dask thread each
and ``cores // workers`` numba threads (``NUMBA_NUM_THREADS`` in the worker
environment and ``numba.set_num_threads`` in the task).  With
``scheduler=ADDRESS`` the workers are the cluster's (dask-jobqueue,
Kubernetes, ``dask worker``); they need granmech installed and ``DIR`` on a
file system they share with the client.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import itertools
import json
import logging
import math
import os
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import __version__
from .config import KEYS as IMPACT_KEYS
from .config import ImpactConfig
from .io import FORMAT_VERSION, atomic_output
from .material import Material, ParameterError

__all__ = [
    "KEY_VERSION", "TARGET_PARAMS", "TARGET_DEFAULTS", "IMPACT_PARAMS", "Block", "SweepSpec", "Point",
    "canonical_json", "target_key", "run_key", "ensure_target", "run_point", "load_record", "record_row",
    "run_sweep", "write_results", "results_table", "local_cluster_size",
]

#: Version of the key derivation (bump when the canonical configuration changes meaning).
KEY_VERSION = 1
#: Hex digits of the SHA-256 kept in a key (64 bits).
KEY_LENGTH = 16

#: Target parameters, their defaults and units.
TARGET_DEFAULTS: dict[str, Any] = {
    "phi": None, "side_R": 93.0, "height_R": None, "target_seed": 0, "gamma": Material().gamma,
    "surface_correction": "mirror", "max_tries": 100, "local_radius_R": 5.0,
}
TARGET_UNITS = {"phi": "-", "side_R": "R", "height_R": "R (default: side_R)", "target_seed": "-",
                "gamma": "J/m^2", "surface_correction": "mode", "max_tries": "-", "local_radius_R": "R"}
TARGET_PARAMS = tuple(TARGET_DEFAULTS)
#: Impact parameters: the fields of ImpactConfig (``material`` only in [fixed]).
IMPACT_PARAMS = tuple(f.name for f in dataclasses.fields(ImpactConfig))
#: Sweep-level keywords of a grid block.
SPECIAL = ("repeat",)
KNOWN_PARAMS = TARGET_PARAMS + IMPACT_PARAMS + SPECIAL


def _known_list() -> str:
    t = ", ".join(f"{k} [{TARGET_UNITS[k]}]" for k in TARGET_PARAMS)
    i = ", ".join(f"{k} [{IMPACT_KEYS[k][0]}]" for k in IMPACT_KEYS)
    return f"target: {t}; impact: {i}, material (table, [fixed] only); repeat (number of repeats)"


# =========================================================================
# keys
# =========================================================================

def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no spaces; floats as Python's shortest repr; NaN refused."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _hash(obj: Any) -> str:
    return hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()[:KEY_LENGTH]


def _target_material(target: Mapping[str, Any]) -> Material:
    return Material(gamma=float(target["gamma"]))


def target_config(target: Mapping[str, Any]) -> dict:
    """The canonical description of a target: key version, format version, material, parameters."""
    return {"key_version": KEY_VERSION, "format_version": FORMAT_VERSION, "kind": "target",
            "material": _target_material(target).to_dict(), "target": dict(target)}


def run_config(target: Mapping[str, Any], impact: Mapping[str, Any]) -> dict:
    """The canonical description of a run: target + the full ImpactConfig + the run's material."""
    cfg = ImpactConfig.from_dict(dict(impact))
    mat = cfg.material_for(_target_material(target))
    return {"key_version": KEY_VERSION, "format_version": FORMAT_VERSION, "kind": "impact",
            "material": mat.to_dict(), "target": dict(target), "impact": cfg.to_dict()}


def target_key(target: Mapping[str, Any]) -> str:
    """Short hash of :func:`target_config` (16 hex digits)."""
    return _hash(target_config(target))


def run_key(target: Mapping[str, Any], impact: Mapping[str, Any]) -> str:
    """Short hash of :func:`run_config` (16 hex digits)."""
    return _hash(run_config(target, impact))


# =========================================================================
# the sweep specification
# =========================================================================

@dataclass
class Block:
    """One cartesian product: ``grid`` (name -> list of values) and ``fixed`` values."""

    name: str
    grid: dict[str, list]
    fixed: dict[str, Any] = field(default_factory=dict)


@dataclass
class Point:
    """One run of a sweep: target parameters, the ImpactConfig dict, keys, labels.

    ``target``: every target parameter (defaults filled in; height_R resolved);
    ``impact``: ``ImpactConfig.to_dict()``; ``key`` / ``target_key``: see the
    module docstring; ``block``: the name of the first block that produced it
    (``blocks``: all of them, when two blocks give the same configuration);
    ``repeat``: the repeat index (0 when not repeated).
    """

    key: str
    target_key: str
    block: str
    repeat: int
    target: dict
    impact: dict
    blocks: tuple = ()

    def config(self) -> dict:
        """The full configuration whose hash is the key."""
        return run_config(self.target, self.impact)

    def columns(self) -> dict:
        """The configuration columns of the results table."""
        cols: dict[str, Any] = {"key": self.key, "target_key": self.target_key, "block": self.block,
                                "blocks": ";".join(self.blocks or (self.block,)), "repeat": self.repeat}
        cols.update(self.target)
        for k, v in self.impact.items():
            if k == "offset_R":
                cols["offset_x_R"], cols["offset_y_R"] = float(v[0]), float(v[1])
            elif k == "material":
                for mk, mv in sorted(v.items()):
                    cols[f"material_{mk}"] = mv
            else:
                cols[k] = v
        return cols


def _as_list(name: str, value: Any, where: str) -> list:
    if isinstance(value, Mapping):
        raise ParameterError(f"{where}: grid parameter '{name}' must be a list of values (or one value), "
                             f"got a table")
    vals = list(value) if isinstance(value, (list, tuple)) else [value]
    if not vals:
        raise ParameterError(f"{where}: grid parameter '{name}' has an empty list of values: the grid is empty")
    return vals


def _check_names(names, where: str, grid: bool) -> None:
    unknown = [k for k in names if k not in KNOWN_PARAMS]
    if unknown:
        raise ParameterError(f"{where}: unknown parameter(s) {unknown}; known: {_known_list()}")
    if grid and "material" in names:
        raise ParameterError(f"{where}: 'material' (a table of material overrides) belongs in [fixed], "
                             f"not in the grid")


@dataclass
class SweepSpec:
    """A sweep: blocks of cartesian products (see the module docstring).

    name : a label (the results table and the report use it)
    run_figures : write every run's analysis figures into ``runs/<key>/figures``
    """

    blocks: list[Block]
    name: str = "sweep"
    run_figures: bool = False
    source: str | None = None

    # ---------------------------------------------------------------- parsing
    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str | None = None) -> "SweepSpec":
        """Parse the TOML structure (``sweep``, ``fixed``, ``grid`` tables); see the module docstring."""
        where = source or "sweep"
        unknown_top = sorted(set(d) - {"sweep", "fixed", "grid"})
        if unknown_top:
            raise ParameterError(f"{where}: unknown table(s) {unknown_top}; a sweep file has [sweep], "
                                 f"[fixed] and [grid] (or [[grid]] blocks)")
        meta = d.get("sweep", {})
        if not isinstance(meta, Mapping):
            raise ParameterError(f"{where}: [sweep] must be a table")
        bad_meta = sorted(set(meta) - {"name", "run_figures"})
        if bad_meta:
            raise ParameterError(f"{where}: unknown [sweep] key(s) {bad_meta}; known: name, run_figures")
        fixed = d.get("fixed", {})
        if not isinstance(fixed, Mapping):
            raise ParameterError(f"{where}: [fixed] must be a table of parameter = value")
        _check_names(fixed, f"{where} [fixed]", grid=False)
        raw = d.get("grid")
        if raw is None:
            raise ParameterError(f"{where}: no [grid] table: the grid is empty (give at least one parameter "
                                 f"with its list of values)")
        tables = [raw] if isinstance(raw, Mapping) else list(raw)
        if not tables:
            raise ParameterError(f"{where}: [[grid]] holds no block: the grid is empty")
        blocks = []
        for i, tb in enumerate(tables):
            if not isinstance(tb, Mapping):
                raise ParameterError(f"{where}: grid block {i} must be a table")
            tb = dict(tb)
            name = str(tb.pop("name", "main" if len(tables) == 1 else f"block{i}"))
            bfixed = tb.pop("fixed", {})
            if not isinstance(bfixed, Mapping):
                raise ParameterError(f"{where}: [grid.fixed] of block '{name}' must be a table")
            bw = f"{where} [grid '{name}']"
            if not tb:
                raise ParameterError(f"{bw}: the grid is empty (no parameter with a list of values)")
            _check_names(tb, bw, grid=True)
            _check_names(bfixed, f"{bw} fixed", grid=False)
            both = sorted(set(tb) & (set(bfixed) | set(fixed)))
            if both:
                raise ParameterError(f"{bw}: parameter(s) {both} given both in the grid and as fixed values")
            merged_fixed = {**fixed, **bfixed}
            blocks.append(Block(name=name, grid={k: _as_list(k, v, bw) for k, v in tb.items()},
                                fixed=merged_fixed))
        return cls(blocks=blocks, name=str(meta.get("name", Path(source).stem if source else "sweep")),
                   run_figures=bool(meta.get("run_figures", False)), source=source)

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> "SweepSpec":
        """Read a sweep file (TOML); nothing is validated beyond the layout until :meth:`points`."""
        from .config import read_toml

        return cls.from_dict(read_toml(path, "sweep file"), source=str(path))

    @classmethod
    def load(cls, spec: "SweepSpec | str | os.PathLike | Mapping") -> "SweepSpec":
        if isinstance(spec, SweepSpec):
            return spec
        if isinstance(spec, Mapping):
            return cls.from_dict(spec)
        return cls.from_toml(spec)

    def to_dict(self) -> dict:
        """The TOML structure back (``[[grid]]`` blocks with their own ``fixed``)."""
        return {"sweep": {"name": self.name, "run_figures": self.run_figures},
                "grid": [{"name": b.name, **b.grid, "fixed": dict(b.fixed)} for b in self.blocks]}

    # ----------------------------------------------------------------- points
    def points(self) -> list[Point]:
        """Every point of the sweep, validated, in block and grid order, without duplicates.

        Raises :class:`ParameterError` before anything is computed when any
        point is invalid (the message names the block and the parameter).
        """
        out: dict[str, Point] = {}
        for block in self.blocks:
            names = list(block.grid)
            for combo in itertools.product(*(block.grid[k] for k in names)):
                values = {**block.fixed, **dict(zip(names, combo))}
                for p in _expand(values, block.name, self.source or self.name):
                    if p.key in out:
                        old = out[p.key]
                        if block.name not in old.blocks:
                            old.blocks = old.blocks + (block.name,)
                    else:
                        out[p.key] = p
        if not out:
            raise ParameterError(f"{self.source or self.name}: the sweep has no point")
        return list(out.values())


def _expand(values: dict, block: str, where: str) -> list[Point]:
    """One grid combination -> its points (one per repeat), validated."""
    bw = f"{where} [grid '{block}']"
    values = dict(values)
    repeat = values.pop("repeat", None)
    if repeat is None:
        seeds = [None]
    else:
        if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
            raise ParameterError(f"{bw}: repeat must be an integer >= 1 (number of repeated impacts), "
                                 f"got {repeat!r}")
        if "seed" in values:
            raise ParameterError(f"{bw}: give either repeat (seeds 0 .. repeat-1) or seed, not both")
        seeds = list(range(repeat))
    target = {k: values.pop(k) for k in TARGET_PARAMS if k in values}
    target = _validate_target(target, bw)
    points = []
    for i, seed in enumerate(seeds):
        impact = dict(values)
        if seed is not None:
            impact["seed"] = seed
        cfg = _validate_impact(impact, target, bw)
        tk = target_key(target)
        rk = run_key(target, cfg)
        points.append(Point(key=rk, target_key=tk, block=block, repeat=i, target=target, impact=cfg,
                            blocks=(block,)))
    return points


def _validate_target(t: dict, where: str) -> dict:
    from .target import PHI_MAX, surface_mode, validate_params, n_grains_for

    t = {**TARGET_DEFAULTS, **t}
    if t["phi"] is None:
        raise ParameterError(f"{where}: the filling factor phi (dimensionless) must be given in [grid] or "
                             f"[fixed]")
    if isinstance(t["phi"], (int, float)) and not isinstance(t["phi"], bool) and t["phi"] > PHI_MAX:
        raise ParameterError(f"{where}: impossible filling factor phi = {t['phi']:g}: the target builder "
                             f"reaches at most PHI_MAX = {PHI_MAX} (tree growth stalls near 0.38-0.40, "
                             f"docs/target.md)")
    try:
        phi, side, height, seed, tries, rloc = validate_params(t["phi"], t["side_R"], t["height_R"], t["target_seed"],
                                                         t["max_tries"], t["local_radius_R"])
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


def _validate_impact(impact: dict, target: dict, where: str) -> dict:
    mat = dict(impact.get("material", {}) or {})
    if "gamma" in mat:
        raise ParameterError(f"{where}: gamma is a target parameter (a target is built for one gamma, docs/model.md §3): "
                             f"give gamma [J/m^2] in [grid] or [fixed], not in the material table")
    if "radius" in mat:
        raise ParameterError(f"{where}: the grain radius cannot be changed by a run (it is the target's)")
    try:
        cfg = ImpactConfig.from_dict(impact)
        run_mat = cfg.material_for(_target_material(target))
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


# =========================================================================
# files
# =========================================================================

def target_path(out_dir: str | os.PathLike, point: Point) -> Path:
    return Path(out_dir) / "targets" / f"{point.target_key}.h5"


def run_dir(out_dir: str | os.PathLike, point: Point) -> Path:
    return Path(out_dir) / "runs" / point.key


def _write_json(path: Path, obj: Any, overwrite: bool = True) -> None:
    text = json.dumps(obj, indent=1, sort_keys=False, default=_json_default)
    with atomic_output(path, overwrite=overwrite) as tmp:
        tmp.write_text(text + "\n")


def _json_default(o):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@contextlib.contextmanager
def _file_lock(path: Path):
    """An exclusive advisory lock (fcntl.flock) on ``path``; released when the holder dies.

    On platforms without fcntl the block runs unlocked (a single machine with
    one worker per point is then still safe: Dask runs one task per key).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _log_attempt(d: Path, event: str) -> None:
    line = (f"{_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')} {event} "
            f"host={socket.gethostname()} pid={os.getpid()}\n")
    with open(d / "attempts.log", "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def ensure_target(point: Point, out_dir: str | os.PathLike) -> Path:
    """The point's target file: reused when it exists, else built once (locked, atomic)."""
    from .io import save_target
    from .target import build_target

    path = target_path(out_dir, point)
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with _file_lock(path.parent / f".{point.target_key}.lock"):
        if path.exists():
            return path
        t = point.target
        mat = _target_material(t)
        tg = build_target(mat, t["phi"], side_R=t["side_R"], height_R=t["height_R"], seed=t["target_seed"],
                          surface_correction=t["surface_correction"], max_tries=t["max_tries"],
                          local_radius_R=t["local_radius_R"])
        params = {**tg.params, "study_target_key": point.target_key}
        save_target(path, tg.to_state(), mat, params, tg.checks, overwrite=False)
        _write_json(path.with_suffix(".json"), target_config(t))
    return path


def load_record(d: str | os.PathLike) -> dict:
    """The record written by :func:`run_point` (``runs/<key>/analysis.json``)."""
    with open(Path(d) / "analysis.json", encoding="utf-8") as fh:
        return json.load(fh)


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def record_row(rec: Mapping[str, Any], status: str | None = None) -> dict:
    """A flat results-table row: configuration columns, then every analysis key.

    Scalars are kept; lists and dicts are JSON-encoded (``reasons``, ``impact_axis``,
    ``figures``, ``run_warnings``); an analysis key equal to a configuration
    column gets the prefix ``analysis_``.
    """
    row: dict[str, Any] = dict(rec["columns"])
    row["status"] = status or rec.get("status")
    row["run_dir"] = f"runs/{rec['key']}"
    for k in ("offset_used_x_R", "offset_used_y_R", "task_wall_s", "task_cpu_s", "threads", "host",
              "code_version"):
        row[k] = rec.get(k)
    row["run_warnings"] = json.dumps(rec.get("run_warnings", []))
    row["error"] = rec.get("error")
    for k, v in (rec.get("analysis") or {}).items():
        name = f"analysis_{k}" if k in row else k
        row[name] = v if _scalar(v) else json.dumps(v, default=_json_default)
    return row


def _failed_row(point: Point, exc: BaseException) -> dict:
    rec = {"key": point.key, "columns": point.columns(), "status": "failed",
           "error": f"{type(exc).__name__}: {exc}"}
    return record_row(rec)


def _run_file_state(path: Path) -> str:
    """'complete', 'incomplete' or 'unreadable' for an existing run file."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return "complete" if bool(f.attrs.get("complete", False)) else "incomplete"
    except OSError:
        return "unreadable"


def _used_offset(path: Path) -> tuple:
    import h5py

    with h5py.File(path, "r") as f:
        off = json.loads(f["config"].attrs["json"]).get("offset_R", [None, None])
    return float(off[0]), float(off[1])


def run_point(point: Point, out_dir: str | os.PathLike, *, threads: int | None = None,
              run_figures: bool = False, progress: Callable | None = None) -> dict:
    """The task of one point: skip, resume, or build + run + analyse; returns the table row.

    ``threads``: numba threads for this task (``numba.set_num_threads``; None =
    leave the process default). ``run_figures``: the run's analysis figures in
    ``runs/<key>/figures``. ``progress``: passed to :meth:`ImpactRun.run`
    (called with the run after every sample). The row's ``status`` is
    ``cached``, ``ran``, ``resumed`` or ``analysed`` (module docstring).
    """
    from .analysis.runfile import analyze_run
    from .impact import ImpactRun, setup_impact

    out_dir = Path(out_dir)
    d = run_dir(out_dir, point)
    aj = d / "analysis.json"
    if aj.exists():
        return record_row(load_record(d), status="cached")
    d.mkdir(parents=True, exist_ok=True)
    with _file_lock(d / ".lock"):
        if aj.exists():  # another task finished it while we waited
            return record_row(load_record(d), status="cached")
        config = point.config()
        cj = d / "config.json"
        if cj.exists():
            with open(cj, encoding="utf-8") as fh:
                old = json.load(fh)
            if canonical_json(old) != canonical_json(config):
                raise RuntimeError(f"{cj} holds another configuration than key {point.key}: a key collision "
                                   f"or a changed key derivation; use a new output directory")
        else:
            _write_json(cj, config, overwrite=False)
        if threads:
            import numba

            numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
        t0, c0 = time.perf_counter(), time.process_time()
        rp = d / "run.h5"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            run = None
            status = "ran"
            if rp.exists():
                state = _run_file_state(rp)
                if state == "complete":
                    status = "analysed"
                elif state == "incomplete":
                    try:
                        run = ImpactRun.resume(rp)
                        status = "resumed"
                    except (ValueError, KeyError, OSError) as exc:
                        _log_attempt(d, f"resume-failed ({type(exc).__name__}: {exc}); restarting")
                        rp.unlink()
                else:
                    _log_attempt(d, "unreadable run.h5; restarting")
                    rp.unlink()
            if not rp.exists():
                tpath = ensure_target(point, out_dir)
                run = setup_impact(tpath, ImpactConfig.from_dict(point.impact), rp)
                status = "ran"
            _log_attempt(d, {"ran": "start", "resumed": "resume", "analysed": "analyse"}[status])
            if run is not None:
                run.run(progress=progress)
            analysis = analyze_run(rp, figures_dir=(d / "figures") if run_figures else None)
        import numba

        ox, oy = _used_offset(rp)
        rec = {
            "key": point.key, "target_key": point.target_key, "status": status, "columns": point.columns(),
            "config": config, "offset_used_x_R": ox, "offset_used_y_R": oy,
            "task_wall_s": time.perf_counter() - t0, "task_cpu_s": time.process_time() - c0,
            "threads": numba.get_num_threads(), "host": socket.gethostname(), "pid": os.getpid(),
            "code_version": __version__,
            "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "run_warnings": sorted({str(w.message) for w in caught}),
            "analysis": analysis,
        }
        _write_json(aj, rec, overwrite=False)
        _log_attempt(d, "done")
    return record_row(rec)


# =========================================================================
# the table
# =========================================================================

def _arrow_safe(df):
    """Object columns with mixed Python types (e.g. str and float) as strings, for Parquet."""
    df = df.copy()
    for c in df.columns:
        if df[c].dtype == object:
            types = {type(v) for v in df[c] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(types) > 1 and not types <= {int, float}:
                df[c] = [None if v is None or (isinstance(v, float) and math.isnan(v)) else str(v)
                         for v in df[c]]
    return df


def results_table(rows: list[dict]):
    """A pandas DataFrame of rows (columns in first-seen order)."""
    import pandas as pd

    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    return pd.DataFrame([{k: r.get(k) for k in cols} for r in rows], columns=list(cols))


def write_results(df, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """``results.csv`` and ``results.parquet`` in ``out_dir``, each written atomically."""
    out_dir = Path(out_dir)
    csv, pq = out_dir / "results.csv", out_dir / "results.parquet"
    with atomic_output(csv, overwrite=True) as tmp:
        df.to_csv(tmp, index=False)
    with atomic_output(pq, overwrite=True) as tmp:
        _arrow_safe(df).to_parquet(tmp, index=False)
    return csv, pq


# =========================================================================
# running
# =========================================================================

def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def local_cluster_size(n_tasks: int, workers: int | None = None, threads_per_worker: int | None = None,
                       cores: int | None = None) -> tuple[int, int]:
    """(workers, numba threads per worker) of a local cluster: by default one worker
    per core (at most one per task), the cores shared out as numba threads."""
    cores = cores or _cores()
    if workers is not None and workers < 1:
        raise ParameterError(f"workers must be >= 1, got {workers}")
    if threads_per_worker is not None and threads_per_worker < 1:
        raise ParameterError(f"threads per worker must be >= 1, got {threads_per_worker}")
    w = workers or max(1, min(cores, n_tasks))
    t = threads_per_worker or max(1, cores // w)
    return w, t


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int, threads: int | None):
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    env = {"NUMBA_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE")}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the dashboard's missing bokeh
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               env=env, silence_logs=logging.ERROR)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def run_sweep(spec: "SweepSpec | str | os.PathLike", out_dir: str | os.PathLike, scheduler: str | None = None,
              workers: int | None = None, threads_per_worker: int | None = None, progress: bool = True,
              task: Callable | None = None, task_kwargs: Mapping[str, Any] | None = None):
    """Run every missing point of a sweep on Dask and write the results table.

    spec : a :class:`SweepSpec` or the path of a sweep TOML file (validated first:
        nothing runs when any point is invalid)
    out_dir : the sweep directory (created; on a cluster, a path every worker sees)
    scheduler : address of an existing Dask scheduler (``tcp://host:8786``); default:
        a local cluster of ``workers`` processes x 1 Dask thread
    workers, threads_per_worker : local cluster size (:func:`local_cluster_size`);
        with a scheduler, ``threads_per_worker`` sets the numba threads of each task
    progress : a progress bar over the whole sweep (stderr)
    task : the task function (default :func:`run_point`; same signature) -- a hook for tests
    task_kwargs : extra keyword arguments of the task (e.g. ``progress``)

    Returns the results DataFrame (one row per point, in the sweep's order),
    also written as ``results.csv`` and ``results.parquet``.  Points whose task
    failed (after the retries) have ``status = "failed"`` and ``error``.
    """
    from tqdm import tqdm

    spec = SweepSpec.load(spec)
    points = spec.points()  # validates everything before anything runs
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "targets").mkdir(exist_ok=True)
    _write_json(out / "spec.json", {"spec": spec.to_dict(), "source": spec.source,
                                    "points": [{"key": p.key, "target_key": p.target_key, "block": p.block,
                                                "blocks": list(p.blocks), "repeat": p.repeat,
                                                "target": p.target, "impact": p.impact} for p in points]})
    rows: dict[str, dict] = {}
    missing = []
    for p in points:
        d = run_dir(out, p)
        if (d / "analysis.json").exists():
            rows[p.key] = record_row(load_record(d), status="cached")
        else:
            missing.append(p)
    t0 = time.perf_counter()
    if missing:
        fn = task or run_point
        kw = dict(task_kwargs or {})
        w, t = local_cluster_size(len(missing), workers, threads_per_worker)
        if scheduler is not None:
            t = threads_per_worker
        bar = tqdm(total=len(points), initial=len(points) - len(missing), unit="run", desc=spec.name,
                   file=sys.stderr, disable=not progress, dynamic_ncols=True)
        try:
            from distributed import as_completed

            with _client(scheduler, w, t) as client:
                futures = {client.submit(fn, p, str(out), threads=t, run_figures=spec.run_figures, **kw,
                                         pure=False, retries=2, key=f"run-{p.key}"): p for p in missing}
                for fut in as_completed(futures):
                    p = futures[fut]
                    try:
                        rows[p.key] = fut.result()
                    except Exception as exc:  # noqa: BLE001 - record and go on with the others
                        rows[p.key] = _failed_row(p, exc)
                        rows[p.key]["traceback"] = "".join(traceback.format_exception(exc))[-4000:]
                    bar.update(1)
                    bar.set_postfix_str(f"{p.block} {p.key[:8]} {rows[p.key]['status']}")
        finally:
            bar.close()
    df = results_table([rows[p.key] for p in points])
    df.attrs["wall_s"] = time.perf_counter() - t0
    write_results(df, out)
    return df
