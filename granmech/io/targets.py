"""Target files: a built porous target with its builder parameters and checks."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..material import Material
from ..state import State
from .atomic import atomic_h5
from .layout import FormatError, open_run, read_frame, read_material, write_box, write_frame, write_header, write_material
from .values import read_dict_attrs, write_dict_attrs

# =========================================================================
# targets
# =========================================================================

def save_target(path: str | os.PathLike, state: State, material: Material,
                params: Mapping[str, Any], checks: Mapping[str, Any], overwrite: bool = False) -> Path:
    """Write a target file atomically: header kind="target", /material, /box,
    /target (params as attrs, nested dicts and lists as JSON, arrays as
    datasets), /target/checks (:func:`write_dict_attrs`), frame 0 = ``state``.
    """
    path = Path(path)
    if "checks" in params:
        raise ValueError("'checks' cannot be a builder parameter name (it is the /target/checks group)")
    with atomic_h5(path, overwrite=overwrite) as f:
        write_header(f, "target")
        write_material(f, material)
        write_box(f, state.box)
        tg = f.create_group("target", track_order=True)
        write_dict_attrs(tg, params, nested="json")
        write_dict_attrs(tg.create_group("checks", track_order=True), checks, nested="group")
        write_frame(f, state, 0)
    return path


def load_target(path: str | os.PathLike) -> tuple[State, Material, dict, dict]:
    """Read a target file: (state of the last frame, material, params, checks).

    Raises ``FileNotFoundError`` (missing file) or :class:`FormatError`, a
    ``ValueError`` (not HDF5, not granmech, not a target, incomplete), with a
    message that names the file and says what was expected.
    """
    with open_run(path, kind="target") as f:
        for grp in ("material", "box", "target", "frames"):
            if grp not in f:
                raise FormatError(f"'{path}' is a granmech target file without /{grp}; the file is incomplete")
        state = read_frame(f, "last")
        material = read_material(f)
        tg = f["target"]
        params = read_dict_attrs(tg, exclude=("checks",))
        checks = read_dict_attrs(tg["checks"]) if "checks" in tg else {}
    return state, material, params, checks
