"""Run files of the experiments: the one reader and writer of their layout (docs/file-format.md).

An impact run file holds /config, /material, /box, /target (the source target's
parameters and checks), /frames, /projectile (time series), /ledger (energy
ledger), /result and, while the run can go on, /checkpoint (everything needed to
continue bit for bit).  It is rewritten atomically at every checkpoint.

A collision run file (kind "collision", docs/collisions.md) has the same layout
with /aggregates in place of /target and /series (cluster statistics) in place of
/projectile (:data:`KIND_GROUPS`); its series and ledger columns are read from the
file.  Impact files are written and read exactly as before.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..material import Material
from ..state import ARRAY_FIELDS, Box, State
from .atomic import atomic_h5
from .layout import (FormatError, open_run, read_box, read_frame, read_material, write_box, write_frame,
                     write_header, write_material)
from .values import read_dict_attrs, write_dict_attrs

#: columns of the projectile time series (SI)
SERIES = ("t", "x", "y", "z", "vx", "vy", "vz", "ke")
#: columns of the energy ledger (SI, J except t)
LEDGER = ("t", "ke_trans", "ke_rot", "e_elastic", "e_adhesive", "e_gravity", "w_normal", "w_slide",
          "w_roll", "w_twist", "total", "ke_projectile")
#: /result entries that describe the run's geometry rather than its outcome
RESULT_EXTRAS = ("E_projectile0", "z_surface", "R", "projectile_radius", "projectile_mass", "v0", "frame_times")
#: /result entries of a collision run that describe its set-up rather than its outcome
COLLISION_EXTRAS = ("E_kinetic0", "R", "v0", "b", "impact_parameter", "r_outer_0", "r_outer_1", "gap",
                    "t_pass", "n_grains_0", "n_grains_1", "mass_0", "mass_1", "rotation_0", "rotation_1",
                    "partner_radius", "frame_times")
#: run kind -> (time-series group, source-metadata group, /result extras)
KIND_GROUPS = {"impact": ("projectile", "target", RESULT_EXTRAS),
               "collision": ("series", "aggregates", COLLISION_EXTRAS)}
#: oldest layout version whose checkpoints this code resumes (version 2 added z_bottom)
RESUMABLE_VERSION = 2


@dataclass
class Checkpoint:
    """The engine's and the experiment's state between two steps (SI)."""

    state: State
    F: np.ndarray
    T: np.ndarray
    D: np.ndarray
    held: np.ndarray
    work: np.ndarray
    x_ref: np.ndarray
    half_skin: np.ndarray
    x_large_build: np.ndarray
    builds: int
    large_builds: int
    d_small_at_large_build: float
    e0: float | None
    next_frame_t: float
    e_projectile0: float | None = None     # impacts only (None: not stored)
    z_bottom: float | None = None          # impacts only (None: not stored)


@dataclass
class RunRecord:
    """Everything of a run file except its frames.

    config_json : the effective configuration (JSON of ImpactConfig or CollisionConfig)
    dt : time step [s]; z_surface : original target surface [m] (None: not stored)
    target_meta : the source's metadata (/target of an impact, /aggregates of a collision)
    result : the run's result (stop, depths, end, wall_s, cpu_s, steps)
    extras : geometry of the run (RESULT_EXTRAS: E_projectile0 [J], z_surface [m], ...)
    kind : the file's kind ("impact" or "collision"; its groups: :data:`KIND_GROUPS`)
    units : units of series and ledger columns where the name does not tell them
    """

    config_json: str
    material: Material
    box: Box
    dt: float
    z_surface: float
    timestep_report: dict
    target_meta: dict
    series: dict
    ledger: dict
    result: dict
    extras: dict
    complete: bool = False
    checkpoint: Checkpoint | None = None
    n_frames: int = 0
    frame_times: list = field(default_factory=list)
    kind: str = "impact"
    units: dict = field(default_factory=dict)


def _units(cols, given=None) -> str:
    given = given or {}
    return json.dumps({k: given.get(k) or ("s" if k == "t" else "m" if k in "xyz" else
                                           "m/s" if k.startswith("v") else "J") for k in cols})


def _groups(kind: str) -> tuple:
    if kind not in KIND_GROUPS:
        raise ValueError(f"no run-file layout for kind {kind!r}; known: {', '.join(KIND_GROUPS)}")
    return KIND_GROUPS[kind]


def _columns(g: h5py.Group, known: tuple = ()) -> dict:
    """The columns of a series group as lists: the ``known`` ones in their order (none given:
    the order they were written in, that of the group's ``units``), then any others."""
    known = tuple(known) or tuple(json.loads(g.attrs.get("units", "{}")))
    names = [k for k in known if k in g] + [k for k in g if k not in known]
    return {k: list(g[k][()]) for k in names}


def _write_checkpoint(g: h5py.Group, ck: Checkpoint) -> None:
    for name in ARRAY_FIELDS:
        g.create_dataset(name, data=getattr(ck.state, name))
    for name in ("F", "T", "D", "held", "work", "x_ref", "half_skin", "x_large_build"):
        g.create_dataset(name, data=getattr(ck, name))
    g.attrs["time"] = ck.state.time
    g.attrs["step"] = ck.state.step
    g.attrs["builds"] = ck.builds
    g.attrs["large_builds"] = ck.large_builds
    g.attrs["d_small_at_large_build"] = ck.d_small_at_large_build
    g.attrs["e0"] = ck.e0 if ck.e0 is not None else math.nan
    g.attrs["next_frame_t"] = ck.next_frame_t
    for name in ("e_projectile0", "z_bottom"):
        if getattr(ck, name) is not None:
            g.attrs[name] = getattr(ck, name)


def write_run(path: str | os.PathLike, rec: RunRecord, new_frames: list[State],
              overwrite: bool = False) -> None:
    """Write the whole run file atomically: the frames already in ``path`` (if it
    exists and ``rec.n_frames`` > 0), then ``new_frames``, series, ledger, result
    and checkpoint."""
    path = Path(path)
    series_group, meta_group, _ = _groups(rec.kind)
    previous = path if (rec.n_frames and path.exists()) else None
    with atomic_h5(path, overwrite=bool(previous) or overwrite) as f:
        write_header(f, rec.kind)
        f.attrs["complete"] = bool(rec.complete)
        write_material(f, rec.material)
        write_box(f, rec.box)
        cg = f.create_group("config")
        cg.attrs["json"] = rec.config_json
        cg.attrs["code_version"] = __version__
        cg.attrs["dt"] = rec.dt
        if rec.z_surface is not None:
            cg.attrs["z_surface"] = rec.z_surface
        cg.attrs["timestep_report"] = json.dumps(rec.timestep_report or {})
        write_dict_attrs(f.create_group(meta_group), dict(rec.target_meta), nested="json")
        if previous is not None:
            with h5py.File(previous, "r") as old:
                if "frames" in old:
                    old.copy(old["frames"], f, "frames")
        for st in new_frames:
            write_frame(f, st)
        for name, cols in ((series_group, rec.series), ("ledger", rec.ledger)):
            g = f.create_group(name)
            for k, vals in cols.items():
                g.create_dataset(k, data=np.asarray(vals, dtype=np.float64))
            g.attrs["units"] = _units(cols, rec.units)
        write_dict_attrs(f.create_group("result"), {**rec.result, **rec.extras,
                                                    "frame_times": list(rec.frame_times)})
        if rec.checkpoint is not None:
            _write_checkpoint(f.create_group("checkpoint"), rec.checkpoint)


def _read_checkpoint(g: h5py.Group, box: Box) -> Checkpoint:
    arrays = {name: g[name][()] for name in ARRAY_FIELDS}
    state = State(box=box, time=float(g.attrs["time"]), step=int(g.attrs["step"]), **arrays)
    a = g.attrs
    e0 = float(a["e0"])
    return Checkpoint(state=state, **{k: g[k][()] for k in ("F", "T", "D", "held", "work", "x_ref",
                                                             "half_skin", "x_large_build")},
                      builds=int(a["builds"]), large_builds=int(a["large_builds"]),
                      d_small_at_large_build=float(a["d_small_at_large_build"]),
                      e0=None if math.isnan(e0) else e0, next_frame_t=float(a["next_frame_t"]),
                      e_projectile0=float(a["e_projectile0"]) if "e_projectile0" in a else None,
                      z_bottom=float(a["z_bottom"]) if "z_bottom" in a else None)


def read_run(path: str | os.PathLike, finished: bool = False, kind: str = "impact") -> RunRecord:
    """A run file to continue: its record with the checkpoint (refuses a file without
    checkpoint, checkpoints of layout versions before 2, and a finished run unless
    ``finished``: one to take further).  ``kind``: "impact" or "collision"."""
    path = Path(path)
    series_group, meta_group, result_extras = _groups(kind)
    known = (SERIES, LEDGER) if kind == "impact" else ((), ())
    with open_run(path, kind=kind) as f:
        if "checkpoint" not in f:
            raise ValueError(f"'{path}' holds no checkpoint to resume from")
        if f.attrs.get("complete", False) and not finished:
            raise ValueError(f"'{path}' is a finished run; nothing to resume (to take it further, give "
                             f"a longer t_after_stop or t_max, or frames_after_stop)")
        version = int(f.attrs["format_version"])
        if version < RESUMABLE_VERSION:
            raise FormatError(f"'{path}' was written in granmech file format version {version}; its "
                              f"checkpoint lacks fields that version {RESUMABLE_VERSION} and later store, so "
                              f"this granmech cannot resume it (its analysis still works); rerun the impact")
        box = read_box(f)
        cg = f["config"].attrs
        result = read_dict_attrs(f["result"])
        extras = {k: result.pop(k) for k in result_extras if k in result}
        frame_times = list(extras.pop("frame_times", []))
        units = {**json.loads(f[series_group].attrs.get("units", "{}")),
                 **json.loads(f["ledger"].attrs.get("units", "{}"))}
        return RunRecord(
            config_json=cg["json"], material=read_material(f), box=box, dt=float(cg["dt"]),
            z_surface=float(cg["z_surface"]) if "z_surface" in cg else None,
            timestep_report=json.loads(cg.get("timestep_report", "{}")),
            target_meta=read_dict_attrs(f[meta_group]),
            series=_columns(f[series_group], known[0]),
            ledger=_columns(f["ledger"], known[1]),
            result=result, extras=extras, complete=False,
            checkpoint=_read_checkpoint(f["checkpoint"], box),
            n_frames=len(f["frames"]) if "frames" in f else 0, frame_times=frame_times,
            kind=kind, units={} if kind == "impact" else units)


def load_run(path: str | os.PathLike, kind: str = "impact") -> dict:
    """The arrays and metadata an analysis needs (SI): projectile (of a collision: series),
    ledger, result, config (dict), material, box, first and last frame, complete; a
    collision also gives its /aggregates as ``aggregates``."""
    path = Path(path)
    series_group, meta_group, _ = _groups(kind)
    with open_run(path, kind=kind) as f:
        for grp in (series_group, "ledger", "result", "config", "frames"):
            if grp not in f:
                raise ValueError(f"'{path}' is an {kind} run without /{grp}: the file is incomplete")
        out: dict[str, Any] = {
            series_group: {k: f[series_group][k][()] for k in f[series_group]},
            "ledger": {k: f["ledger"][k][()] for k in f["ledger"]},
            "result": read_dict_attrs(f["result"]),
            "config": json.loads(f["config"].attrs["json"]),
            "material": read_material(f), "box": read_box(f),
            "complete": bool(f.attrs.get("complete", False)),
            "first": read_frame(f, "first"), "last": read_frame(f, "last"),
        }
        if kind != "impact":
            out[meta_group] = read_dict_attrs(f[meta_group])
    return out


def read_config(path: str | os.PathLike, kind: str = "impact") -> dict:
    """The effective configuration stored in a run file (/config JSON) of that ``kind``."""
    with open_run(path, kind=kind) as f:
        return json.loads(f["config"].attrs["json"])


def run_state(path: str | os.PathLike) -> str:
    """'complete', 'incomplete' or 'unreadable' for an existing run file."""
    try:
        with h5py.File(path, "r") as f:
            return "complete" if bool(f.attrs.get("complete", False)) else "incomplete"
    except OSError:
        return "unreadable"
