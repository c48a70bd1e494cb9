"""What a granmech file holds, as a JSON-serialisable dict (`granmech info`)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..state import GRAIN, PROJECTILE, PROJECTILE_GRAIN
from .layout import frame_names, frame_steps, frame_times, frames_group, open_run
from .values import jsonable, list_as_array, py_value, read_dict_attrs

# =========================================================================
# summary
# =========================================================================

def _scalars_only(d: Mapping[str, Any]) -> tuple[dict, dict]:
    """Split a dict into scalar entries (recursing into dicts) and array entries (name -> shape)."""
    scalars: dict[str, Any] = {}
    arrays: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            s, a = _scalars_only(v)
            if s:
                scalars[k] = s
            arrays.update({f"{k}/{ak}": av for ak, av in a.items()})
        elif isinstance(v, np.ndarray) and v.ndim > 0:
            arrays[k] = {"shape": list(v.shape), "dtype": v.dtype.str}
        elif isinstance(v, (list, tuple)) and not isinstance(v, str):
            arrays[k] = {"shape": list(np.shape(v)) if list_as_array(v) is not None else [len(v)],
                         "dtype": "list"}
        else:
            scalars[k] = jsonable(v)
    return scalars, arrays


def file_info(path: str | os.PathLike) -> dict:
    """Everything ``granmech info`` shows, as a JSON-serialisable dict.

    Keys: path, format, format_version, kind, code_version, created, groups,
    n_frames, frame_times [s], frame_steps, n_bodies (last frame), n_by_type,
    time [s] and step of the last frame, material (SI), material_units, box
    [m] (+ boundary); for a target or an aggregate also params (builder parameters, arrays as
    lists), checks (scalar checks, nested dicts kept) and check_arrays
    (name -> shape, dtype); for an impact run config (parsed /config JSON)
    when present.  NaN/inf floats are kept as floats (``json.dumps`` writes
    them as NaN/Infinity).
    """
    with open_run(path) as f:
        info: dict[str, Any] = {
            "path": str(path),
            "format": py_value(f.attrs["format"]),
            "format_version": int(f.attrs["format_version"]),
            "kind": py_value(f.attrs.get("kind")),
            "code_version": py_value(f.attrs.get("code_version")),
            "created": py_value(f.attrs.get("created")),
            "groups": sorted(f.keys()),
        }
        names = frame_names(f)
        info["n_frames"] = len(names)
        info["frame_times"] = frame_times(f).tolist()
        info["frame_steps"] = frame_steps(f)
        if names:
            last = frames_group(f)[names[-1]]
            types = np.asarray(last["types"][()])
            info["n_bodies"] = int(len(types))
            info["n_by_type"] = {"grain": int(np.count_nonzero(types == GRAIN)),
                                 "projectile": int(np.count_nonzero(types == PROJECTILE))}
            if np.any(types == PROJECTILE_GRAIN):
                info["n_by_type"]["projectile_grain"] = int(np.count_nonzero(types == PROJECTILE_GRAIN))
            other = int(len(types) - sum(info["n_by_type"].values()))
            if other:
                info["n_by_type"]["other"] = other
            info["time"] = float(last.attrs["time"])
            info["step"] = int(last.attrs["step"])
        else:
            info["n_bodies"] = 0
            info["n_by_type"] = {"grain": 0, "projectile": 0}
        if "material" in f:
            info["material"] = {k: py_value(v) for k, v in f["material"].attrs.items() if k != "units"}
            info["material_units"] = json.loads(py_value(f["material"].attrs.get("units", "{}")))
        if "box" in f:
            info["box"] = {k: py_value(v) for k, v in f["box"].attrs.items() if k != "units"}
        for group in ("target", "aggregate"):
            if group not in f:
                continue
            tg = f[group]
            info["params"] = jsonable(read_dict_attrs(tg, exclude=("checks",)))
            if "checks" in tg:
                scalars, arrays = _scalars_only(read_dict_attrs(tg["checks"]))
                info["checks"] = scalars
                info["check_arrays"] = arrays
            else:
                info["checks"], info["check_arrays"] = {}, {}
        if "config" in f and "json" in f["config"].attrs:
            info["config"] = json.loads(py_value(f["config"].attrs["json"]))
    return jsonable(info)
