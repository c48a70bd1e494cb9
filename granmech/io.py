"""Run files (HDF5) and LAMMPS dump export.

One HDF5 layout serves every granmech run file -- porous targets now, impact
runs later.  The layout is documented in ``docs/file-format.md``; in short::

    /            attrs format="granmech", format_version, kind, code_version, created
    /material    attrs: every field of Material [SI], attr "units" (JSON)
    /box         attrs lx, ly, zlo, zhi [m], boundary="pp pp ff", attr "units" (JSON)
    /target      attrs: builder parameters; group "checks" (scalars attrs, arrays datasets)
    /frames/NNNNNN   datasets x, v, omega, radius, mass, inertia, ids, types, image;
                     attrs time [s], step
    /config      (impact runs) attrs "json": the full effective configuration

Everything is SI.  Every file is written atomically (:func:`atomic_output`):
a run that fails or is interrupted leaves either the previous file or nothing,
never a half-written file under the final name.

The LAMMPS text dump (:func:`export_lammps_dump`) is what OVITO and ParaView
read; :func:`read_lammps_dump` is an independent reader used to check it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import secrets
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from . import __version__
from .material import Material
from .state import Box, State, GRAIN, PROJECTILE

__all__ = [
    "FORMAT", "FORMAT_VERSION", "FRAME_UNITS", "FormatError",
    "atomic_output", "atomic_h5", "open_run", "write_header",
    "write_dict_attrs", "read_dict_attrs",
    "write_material", "read_material", "write_box", "read_box",
    "write_frame", "read_frame", "iter_frames", "n_frames", "frame_times", "frame_names",
    "save_target", "load_target", "file_info",
    "export_lammps_dump", "export_lammps_dump_frames", "export_run_to_lammps", "read_lammps_dump",
]

#: Value of the root attribute ``format``.
FORMAT = "granmech"
#: Layout version written by this code; files with a larger version are refused.
FORMAT_VERSION = 1
#: Run kinds known to this layout.
KINDS = ("target", "impact")
#: The only boundary the engine knows (periodic x, y; open z), LAMMPS notation.
BOUNDARY = "pp pp ff"

#: Datasets of one frame: name -> (dtype, trailing shape, unit).
FRAME_DATASETS: dict[str, tuple[str, tuple[int, ...], str]] = {
    "x": ("f8", (3,), "m"),
    "v": ("f8", (3,), "m/s"),
    "omega": ("f8", (3,), "rad/s"),
    "radius": ("f8", (), "m"),
    "mass": ("f8", (), "kg"),
    "inertia": ("f8", (), "kg*m^2"),
    "ids": ("i8", (), "-"),
    "types": ("i4", (), "-"),
    "image": ("i4", (2,), "-"),
}
FRAME_UNITS = {k: u for k, (_, _, u) in FRAME_DATASETS.items()}
BOX_UNITS = {"lx": "m", "ly": "m", "zlo": "m", "zhi": "m"}

#: Name of the group attribute in which :func:`write_dict_attrs` records the
#: Python type of every entry (JSON object, insertion order = dict order).
TYPES_ATTR = "__types__"
#: Attribute value that stands for ``None``.
NULL_MARKER = "null"


class FormatError(ValueError):
    """A file is not what was expected (not HDF5, not granmech, wrong kind, ...)."""


# =========================================================================
# atomic writing
# =========================================================================

def _fsync_path(path: str | os.PathLike, directory: bool = False) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        if directory:  # some platforms cannot open directories; best effort
            return
        raise
    try:
        os.fsync(fd)
    except OSError:
        if not directory:
            raise
    finally:
        os.close(fd)


def _check_target_path(path: Path, overwrite: bool) -> None:
    if path.is_dir():
        raise IsADirectoryError(f"output path '{path}' is a directory, expected a file name")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"cannot write '{path}': directory '{path.parent}' does not exist")
    if path.exists() and not overwrite:
        raise FileExistsError(f"output file '{path}' already exists; pass --overwrite "
                              f"(overwrite=True) to replace it")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Write a file atomically: yield a temporary path next to ``path``.

    The caller writes the complete file to the yielded path (and closes it).
    When the ``with`` block ends normally the temporary file is fsynced and
    moved to ``path`` in one step (``os.replace``, or ``os.link`` when
    ``overwrite`` is false, so that a file created meanwhile is not clobbered);
    readers see either the old file or the new one, never a partial file.  When
    the block raises, the temporary file is removed and ``path`` is untouched.

    The temporary name is ``.<name>.tmp-<host>-<pid>-<random>`` in the same
    directory (same file system, so the rename is atomic).  The directory must
    exist.  Temporary files of ``path`` left by a process of this host that no
    longer runs (a writer killed with SIGKILL) are removed first; those of
    other hosts (a shared file system) are left alone.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false (checked before the block
        runs, so no work is wasted, and again at the rename).
    """
    path = Path(path)
    _check_target_path(path, overwrite)
    _remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{_HOST}-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"nothing was written to the temporary file '{tmp}' for '{path}'")
        _fsync_path(tmp)
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)  # fails if path appeared meanwhile
            except FileExistsError:
                raise FileExistsError(f"output file '{path}' already exists; pass --overwrite "
                                      f"(overwrite=True) to replace it") from None
            except OSError:  # file system without hard links
                if path.exists():
                    raise FileExistsError(f"output file '{path}' already exists; pass --overwrite "
                                          f"(overwrite=True) to replace it") from None
                os.replace(tmp, path)
            else:
                os.unlink(tmp)
        _fsync_path(path.parent, directory=True)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


#: this host's name as it appears in temporary file names (no dashes)
_HOST = (os.uname().nodename or "host").replace("-", "_").replace(os.sep, "_")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def _remove_stale_temporaries(path: Path) -> None:
    """Remove ``.<name>.tmp-<host>-<pid>-*`` files of dead writers on this host."""
    prefix = f".{path.name}.tmp-{_HOST}-"
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return
    for p in entries:
        if not p.name.startswith(prefix):
            continue
        pid = p.name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            with contextlib.suppress(OSError):
                p.unlink()


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike, overwrite: bool = False) -> Iterator[h5py.File]:
    """Open a new HDF5 file for writing that appears at ``path`` only when complete.

    Yields an ``h5py.File`` open on the temporary file of :func:`atomic_output`;
    the file is closed, fsynced and renamed when the block ends, removed when it
    raises.
    """
    with atomic_output(path, overwrite=overwrite) as tmp:
        f = h5py.File(tmp, "w", track_order=True)
        try:
            yield f
        finally:
            f.close()


def write_header(f: h5py.File, kind: str) -> None:
    """Root attributes: format, format_version, kind, code_version, created (UTC ISO 8601)."""
    if kind not in KINDS:
        raise ValueError(f"unknown run kind {kind!r}; known: {', '.join(KINDS)}")
    root = f.file if isinstance(f, h5py.Group) else f
    root.attrs["format"] = FORMAT
    root.attrs["format_version"] = np.int64(FORMAT_VERSION)
    root.attrs["kind"] = kind
    root.attrs["code_version"] = __version__
    root.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# =========================================================================
# opening and validating
# =========================================================================

_EXPECT = {None: "a granmech run file", "target": "a granmech target file (written by `granmech target`)",
           "impact": "a granmech impact run file"}


def _check_root(f: h5py.File, name: str, kind: str | None) -> None:
    expect = _EXPECT.get(kind, f"a granmech {kind} file")
    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT:
        raise FormatError(f"'{name}' is an HDF5 file but not a granmech file "
                          f"(root attribute format={fmt!r}, expected {FORMAT!r}); expected {expect}")
    version = f.attrs.get("format_version")
    try:
        version = int(version)
    except (TypeError, ValueError):
        raise FormatError(f"'{name}' has no valid format_version attribute; expected {expect}") from None
    if version > FORMAT_VERSION:
        raise FormatError(f"'{name}' uses granmech file format version {version}, this granmech "
                          f"({__version__}) reads up to version {FORMAT_VERSION}; upgrade granmech")
    if version < 1:
        raise FormatError(f"'{name}' has an invalid format_version {version}; expected {expect}")
    found = _py(f.attrs.get("kind"))
    if kind is not None and found != kind:
        raise FormatError(f"'{name}' is a granmech {found!r} file, not a {kind!r} file; expected {expect}")


@contextlib.contextmanager
def open_run(path: str | os.PathLike, kind: str | None = None) -> Iterator[h5py.File]:
    """Open a granmech run file read-only after checking what it is.

    Raises ``FileNotFoundError`` for a missing file and :class:`FormatError`
    (a ``ValueError``) for a directory, a file that is not HDF5, an HDF5 file
    without the granmech header, a newer format version, or another ``kind``.
    Every message names the file and what was expected.
    """
    path = Path(path)
    expect = _EXPECT.get(kind, f"a granmech {kind} file")
    if not path.exists():
        raise FileNotFoundError(f"file '{path}' does not exist; expected {expect}")
    if path.is_dir():
        raise FormatError(f"'{path}' is a directory; expected {expect}")
    if not h5py.is_hdf5(path):
        raise FormatError(f"'{path}' is not an HDF5 file; expected {expect}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise FormatError(f"'{path}' cannot be opened as HDF5 ({exc}); expected {expect}") from None
    try:
        _check_root(f, str(path), kind)
        yield f
    finally:
        f.close()


@contextlib.contextmanager
def _as_file(path_or_file: str | os.PathLike | h5py.Group, kind: str | None = None) -> Iterator[h5py.Group]:
    if isinstance(path_or_file, h5py.Group):
        yield path_or_file
    else:
        with open_run(path_or_file, kind) as f:
            yield f


# =========================================================================
# dictionaries <-> attributes / datasets / groups
# =========================================================================

def _py(value: Any) -> Any:
    """HDF5 attribute or dataset value -> plain Python (JSON-serialisable where possible)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "SO":
            return [_py(v) for v in value.tolist()]
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _jsonable(obj: Any) -> Any:
    """Recursively convert numpy scalars/arrays (and tuples) for json.dumps."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, bytes):
        return obj.decode("utf-8")
    return obj


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot store a {type(obj).__name__} in a granmech file: {obj!r}")


def _dumps(obj: Any) -> str:
    _check_json_keys(obj)
    return json.dumps(obj, default=_json_default, allow_nan=True)


def _check_json_keys(obj: Any, where: str = "") -> None:
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"dictionary keys must be strings, got {k!r} at '{where or '/'}'")
            _check_json_keys(v, f"{where}/{k}")
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _check_json_keys(v, where)


def _same(a: Any, b: Any) -> bool:
    """Equal in value and Python type, recursively (NaN equals NaN)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def _list_as_array(value: list | tuple) -> np.ndarray | None:
    """The numeric array that gives back exactly ``value`` with .tolist(), or None."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            arr = np.asarray(value)
    except (ValueError, TypeError):
        return None
    if arr.dtype.kind not in "biuf":
        if len(value) == 0:
            arr = np.zeros(0)
        else:
            return None
    back = arr.tolist()
    if isinstance(value, tuple):
        back = tuple(back)
    return arr if _same(value, back) else None


def _check_key(key: Any) -> str:
    if not isinstance(key, str):
        raise TypeError(f"dictionary keys must be strings to be stored in HDF5, got {key!r}")
    if not key or "/" in key or key in (".", TYPES_ATTR):
        raise ValueError(f"invalid key {key!r} for HDF5 storage (empty, contains '/', or reserved)")
    return key


def _delete(group: h5py.Group, key: str) -> None:
    if key in group.attrs:
        del group.attrs[key]
    if key in group:
        del group[key]


def _check_storable(d: Mapping[str, Any], nested: str, where: str) -> None:
    """Raise TypeError/ValueError for any entry :func:`write_dict_attrs` cannot store."""
    for key, value in d.items():
        _check_key(key)
        at = f"{where.rstrip('/')}/{key}"
        if value is None or isinstance(value, (bool, int, float, str)):
            continue
        if isinstance(value, np.generic):
            if value.dtype.kind in "OUSV":
                raise TypeError(f"cannot store numpy scalar of dtype {value.dtype} at '{at}'")
        elif isinstance(value, np.ndarray):
            if value.dtype.kind in "OV":
                raise TypeError(f"cannot store an array of dtype {value.dtype} at '{at}'; convert it first")
        elif isinstance(value, (list, tuple)):
            if nested == "json" or _list_as_array(value) is None:
                _dumps(value)
        elif isinstance(value, Mapping):
            if nested == "group":
                _check_storable(value, nested, at)
            else:
                _dumps(dict(value))
        else:
            raise TypeError(f"cannot store a {type(value).__name__} at '{at}' in HDF5: {value!r}")


def write_dict_attrs(group: h5py.Group, d: Mapping[str, Any], nested: str = "group") -> None:
    """Store a dictionary in an HDF5 group so that :func:`read_dict_attrs` gives it back exactly.

    * ``bool``, ``int``, ``float``, ``str``, numpy scalars -> attributes
      (an int beyond int64 is stored as its decimal string);
    * ``None`` -> the attribute value ``"null"`` (the JSON null marker);
    * numpy arrays -> datasets (dtype and shape kept; unicode arrays as UTF-8);
    * lists and tuples -> datasets when they are rectangular and of one numeric
      or bool type (``.tolist()`` gives them back exactly), otherwise a JSON
      string attribute (a tuple nested in JSON comes back as a list);
    * nested dicts -> subgroups (``nested="group"``) or JSON string
      attributes (``nested="json"``, used for the builder parameters; lists
      and tuples are then JSON string attributes too, arrays stay datasets).

    The Python type of each entry is recorded in the group attribute
    ``__types__`` (a JSON object in the dict's order), which is what makes the
    round trip exact.  Keys must be non-empty strings without ``/``.  Existing
    entries of the same name are replaced; other entries are kept.
    """
    if nested not in ("group", "json"):
        raise ValueError(f"nested must be 'group' or 'json', got {nested!r}")
    _check_storable(d, nested, group.name)  # fail before anything is changed
    types: dict[str, str] = json.loads(_py(group.attrs[TYPES_ATTR])) if TYPES_ATTR in group.attrs else {}
    for key, value in d.items():
        key = _check_key(key)
        _delete(group, key)  # a replaced key keeps its place in the order (dict.update semantics)
        if value is None:
            group.attrs[key] = NULL_MARKER
            tag = "none"
        elif isinstance(value, bool):
            group.attrs[key] = np.bool_(value)
            tag = "bool"
        elif isinstance(value, int):
            if -2**63 <= value < 2**63:
                group.attrs[key] = np.int64(value)
                tag = "int"
            else:
                group.attrs[key] = str(value)
                tag = "bigint"
        elif isinstance(value, float):
            group.attrs[key] = np.float64(value)
            tag = "float"
        elif isinstance(value, str):
            group.attrs[key] = value
            tag = "str"
        elif isinstance(value, np.generic):
            if value.dtype.kind in "OUSV":
                raise TypeError(f"cannot store numpy scalar of dtype {value.dtype} under '{key}'")
            group.attrs[key] = value
            tag = "np." + value.dtype.str
        elif isinstance(value, np.ndarray):
            if value.dtype.kind == "O":
                raise TypeError(f"cannot store an object array under '{key}'; convert it first")
            if value.dtype.kind == "U":
                ds = group.create_dataset(key, data=value.astype(object), dtype=h5py.string_dtype())
                ds.attrs["numpy_dtype"] = value.dtype.str
                tag = "ndarray_str"
            else:
                group.create_dataset(key, data=value)
                tag = "ndarray"
        elif isinstance(value, (list, tuple)):
            kind = "list" if isinstance(value, list) else "tuple"
            arr = _list_as_array(value) if nested == "group" else None
            if arr is not None:
                ds = group.create_dataset(key, data=arr)
                ds.attrs["pytype"] = kind
                tag = kind
            else:
                group.attrs[key] = _dumps(value)
                tag = "json_" + kind
        elif isinstance(value, Mapping):
            if nested == "group":
                write_dict_attrs(group.create_group(key, track_order=True), value, nested="group")
                tag = "dict"
            else:
                group.attrs[key] = _dumps(dict(value))
                tag = "json_dict"
        else:
            raise TypeError(f"cannot store a {type(value).__name__} under '{key}' in HDF5: {value!r}")
        types[key] = tag
    group.attrs[TYPES_ATTR] = json.dumps(types)


def _read_entry(group: h5py.Group, key: str, tag: str | None) -> Any:
    if tag is None:  # written by something else: best effort
        if key in group:
            obj = group[key]
            if isinstance(obj, h5py.Group):
                return read_dict_attrs(obj)
            return np.asarray(obj[()])
        return _py(group.attrs[key])
    if tag == "dict":
        return read_dict_attrs(group[key])
    if tag in ("ndarray", "list", "tuple"):
        arr = np.asarray(group[key][()])
        if tag == "ndarray":
            return arr
        out = arr.tolist()
        return out if tag == "list" else tuple(out)
    if tag == "ndarray_str":
        ds = group[key]
        return np.array(ds.asstr()[()], dtype=np.dtype(_py(ds.attrs["numpy_dtype"])))
    raw = group.attrs[key]
    if tag == "none":
        return None
    if tag == "bool":
        return bool(raw)
    if tag == "int":
        return int(raw)
    if tag == "bigint":
        return int(_py(raw))
    if tag == "float":
        return float(raw)
    if tag == "str":
        return _py(raw)
    if tag.startswith("np."):
        return np.dtype(tag[3:]).type(raw)
    if tag in ("json_list", "json_dict"):
        return json.loads(_py(raw))
    if tag == "json_tuple":
        return tuple(json.loads(_py(raw)))
    raise FormatError(f"unknown stored type {tag!r} for '{key}' in {group.name} of '{group.file.filename}'")


def read_dict_attrs(group: h5py.Group, exclude: Iterable[str] = ()) -> dict:
    """Read back what :func:`write_dict_attrs` stored (any group: attrs, datasets, subgroups).

    Entries listed in ``__types__`` come back with their exact Python type, in
    the order they were written; other attributes, datasets and subgroups (a
    group written by another tool) follow, converted to plain Python values,
    numpy arrays and dicts.  ``exclude`` names entries to skip.
    """
    exclude = set(exclude)
    types: dict[str, str] = json.loads(_py(group.attrs[TYPES_ATTR])) if TYPES_ATTR in group.attrs else {}
    out: dict[str, Any] = {}
    for key, tag in types.items():
        if key in exclude:
            continue
        if key not in group.attrs and key not in group:
            raise FormatError(f"entry '{key}' listed in {group.name} of '{group.file.filename}' is missing")
        out[key] = _read_entry(group, key, tag)
    for key in list(group.attrs) + list(group):
        if key == TYPES_ATTR or key in exclude or key in out:
            continue
        out[key] = _read_entry(group, key, None)
    return out


# =========================================================================
# material, box
# =========================================================================

def write_material(f: h5py.Group, material: Material) -> None:
    """Group /material: every field of ``material`` as an f8 attribute [SI], attr "units" (JSON)."""
    g = f["material"] if "material" in f else f.create_group("material", track_order=True)
    for k, v in material.to_dict().items():
        g.attrs[k] = np.float64(v)
    g.attrs["units"] = json.dumps(dict(Material.UNITS))


def read_material(f: h5py.Group) -> Material:
    """The :class:`Material` of /material.

    A field absent from the file (a file written before the field existed)
    takes its default with a warning; an attribute unknown to this code is
    ignored with a warning.
    """
    name = f.file.filename
    if "material" not in f:
        raise FormatError(f"'{name}' has no /material group")
    attrs = f["material"].attrs
    fields = Material().to_dict()
    kwargs = {}
    missing = []
    for k in fields:
        if k in attrs:
            kwargs[k] = float(attrs[k])
        else:
            missing.append(k)
    if missing:
        warnings.warn(f"'{name}': /material lacks {', '.join(missing)}; using the defaults", stacklevel=2)
    unknown = sorted(set(attrs) - set(fields) - {"units"})
    if unknown:
        warnings.warn(f"'{name}': /material has fields unknown to this granmech ({', '.join(unknown)}); "
                      f"ignored", stacklevel=2)
    return Material(**kwargs)


def write_box(f: h5py.Group, box: Box) -> None:
    """Group /box: attrs lx, ly, zlo, zhi [m], boundary="pp pp ff", units (JSON)."""
    g = f["box"] if "box" in f else f.create_group("box", track_order=True)
    for k, v in box.to_dict().items():
        g.attrs[k] = np.float64(v)
    g.attrs["boundary"] = BOUNDARY
    g.attrs["units"] = json.dumps(BOX_UNITS)


def read_box(f: h5py.Group) -> Box:
    """The :class:`Box` of /box."""
    name = f.file.filename
    if "box" not in f:
        raise FormatError(f"'{name}' has no /box group")
    a = f["box"].attrs
    boundary = _py(a.get("boundary", BOUNDARY))
    if boundary != BOUNDARY:
        raise FormatError(f"'{name}': boundary {boundary!r} is not supported (only {BOUNDARY!r})")
    try:
        return Box(lx=float(a["lx"]), ly=float(a["ly"]), zlo=float(a["zlo"]), zhi=float(a["zhi"]))
    except KeyError as exc:
        raise FormatError(f"'{name}': /box lacks attribute {exc}") from None


def _box_equal(a: Box, b: Box) -> bool:
    return a.to_dict() == b.to_dict()


# =========================================================================
# frames
# =========================================================================

def _root(g: h5py.Group) -> h5py.Group:
    return g.file["/"]


def _frames_group(g: h5py.Group, create: bool = False) -> h5py.Group | None:
    if g.name.rstrip("/").split("/")[-1] == "frames":
        return g
    root = _root(g)
    if "frames" in root:
        return root["frames"]
    if create:
        return root.create_group("frames", track_order=True)
    return None


def frame_names(f: h5py.Group) -> list[str]:
    """Names of the frame groups under /frames, in index order."""
    fr = _frames_group(f)
    if fr is None:
        return []
    return sorted((k for k in fr if k.isdigit()), key=int)


def write_frame(f: h5py.Group, state: State, index: int | None = None,
                attrs: Mapping[str, Any] | None = None, compression: str | None = None) -> str:
    """Write ``state`` as frame ``index`` under /frames (next free index when None).

    Writes /box from ``state.box`` if the file has none; a state whose box
    differs from /box is refused (one box per file).  ``attrs``: extra scalar
    attributes of the frame group (e.g. ``label="stopped"``).  ``compression``:
    an h5py filter name ("gzip", lossless) or None.  Returns the group's path.
    """
    root = _root(f)
    if "box" in root:
        stored = read_box(root)
        if not _box_equal(stored, state.box):
            raise ValueError(f"state box {state.box} differs from the file's /box {stored} "
                             f"in '{root.file.filename}'")
    else:
        write_box(root, state.box)
    fr = _frames_group(f, create=True)
    names = frame_names(fr)
    if index is None:
        index = int(names[-1]) + 1 if names else 0
    index = int(index)
    if index < 0:
        raise ValueError(f"frame index must be >= 0, got {index}")
    name = f"{index:06d}"
    if name in fr:
        raise ValueError(f"frame {name} already exists in '{root.file.filename}'")
    g = fr.create_group(name)
    n = state.n
    for key, (dtype, shape, unit) in FRAME_DATASETS.items():
        arr = np.ascontiguousarray(getattr(state, key), dtype=dtype).reshape((n,) + shape)
        ds = g.create_dataset(key, data=arr, compression=compression if n else None)
        ds.attrs["unit"] = unit
    g.attrs["time"] = np.float64(state.time)
    g.attrs["step"] = np.int64(state.step)
    g.attrs["n_bodies"] = np.int64(n)
    g.attrs["units"] = json.dumps({"time": "s", "step": "-", "n_bodies": "-"})
    for k, v in (attrs or {}).items():
        if k in ("time", "step", "n_bodies", "units"):
            raise ValueError(f"frame attribute {k!r} is reserved")
        g.attrs[_check_key(k)] = v
    return g.name


def _select_frame(f: h5py.Group, frame: int | str) -> h5py.Group:
    names = frame_names(f)
    fname = f.file.filename
    if not names:
        raise FormatError(f"'{fname}' holds no frames")
    if isinstance(frame, str):
        if frame == "last":
            pos = -1
        elif frame == "first":
            pos = 0
        elif frame.isdigit() and frame.zfill(6) in names:  # a frame name
            return _frames_group(f)[frame.zfill(6)]
        else:
            raise ValueError(f"frame must be 'last', 'first' or an int, got {frame!r}")
    else:
        pos = int(frame)
    if not -len(names) <= pos < len(names):
        raise IndexError(f"frame {frame} out of range: '{fname}' holds {len(names)} frame(s)")
    return _frames_group(f)[names[pos]]


def _state_from_group(g: h5py.Group, box: Box) -> State:
    arrays = {}
    for key, (dtype, _, _) in FRAME_DATASETS.items():
        if key not in g:
            raise FormatError(f"frame {g.name} of '{g.file.filename}' lacks dataset '{key}'")
        arrays[key] = np.asarray(g[key][()], dtype=dtype)
    return State(box=box, time=float(g.attrs["time"]), step=int(g.attrs["step"]), **arrays)


def read_frame(path_or_file: str | os.PathLike | h5py.Group, frame: int | str = "last") -> State:
    """One frame as a :class:`State` (box from /box).

    ``frame``: "last", "first", or a position among the stored frames
    (negative counts from the end, -1 = last).
    """
    with _as_file(path_or_file) as f:
        root = _root(f)
        return _state_from_group(_select_frame(root, frame), read_box(root))


def iter_frames(path_or_file: str | os.PathLike | h5py.Group) -> Iterator[State]:
    """Every frame in order, one :class:`State` at a time."""
    with _as_file(path_or_file) as f:
        root = _root(f)
        box = read_box(root)
        fr = _frames_group(root)
        for name in frame_names(root):
            yield _state_from_group(fr[name], box)


def n_frames(path_or_file: str | os.PathLike | h5py.Group) -> int:
    """Number of frames under /frames."""
    with _as_file(path_or_file) as f:
        return len(frame_names(f))


def frame_times(path_or_file: str | os.PathLike | h5py.Group) -> np.ndarray:
    """Times [s] of the frames, in order."""
    with _as_file(path_or_file) as f:
        fr = _frames_group(f)
        return np.array([float(fr[n].attrs["time"]) for n in frame_names(f)], dtype=np.float64)


def _frame_steps(f: h5py.Group) -> list[int]:
    fr = _frames_group(f)
    return [int(fr[n].attrs["step"]) for n in frame_names(f)]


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
            arrays[k] = {"shape": list(np.shape(v)) if _list_as_array(v) is not None else [len(v)],
                         "dtype": "list"}
        else:
            scalars[k] = _jsonable(v)
    return scalars, arrays


def file_info(path: str | os.PathLike) -> dict:
    """Everything ``granmech info`` shows, as a JSON-serialisable dict.

    Keys: path, format, format_version, kind, code_version, created, groups,
    n_frames, frame_times [s], frame_steps, n_bodies (last frame), n_by_type,
    time [s] and step of the last frame, material (SI), material_units, box
    [m] (+ boundary); for a target also params (builder parameters, arrays as
    lists), checks (scalar checks, nested dicts kept) and check_arrays
    (name -> shape, dtype); for an impact run config (parsed /config JSON)
    when present.  NaN/inf floats are kept as floats (``json.dumps`` writes
    them as NaN/Infinity).
    """
    with open_run(path) as f:
        info: dict[str, Any] = {
            "path": str(path),
            "format": _py(f.attrs["format"]),
            "format_version": int(f.attrs["format_version"]),
            "kind": _py(f.attrs.get("kind")),
            "code_version": _py(f.attrs.get("code_version")),
            "created": _py(f.attrs.get("created")),
            "groups": sorted(f.keys()),
        }
        names = frame_names(f)
        info["n_frames"] = len(names)
        info["frame_times"] = frame_times(f).tolist()
        info["frame_steps"] = _frame_steps(f)
        if names:
            last = _frames_group(f)[names[-1]]
            types = np.asarray(last["types"][()])
            info["n_bodies"] = int(len(types))
            info["n_by_type"] = {"grain": int(np.count_nonzero(types == GRAIN)),
                                 "projectile": int(np.count_nonzero(types == PROJECTILE))}
            other = int(len(types) - info["n_by_type"]["grain"] - info["n_by_type"]["projectile"])
            if other:
                info["n_by_type"]["other"] = other
            info["time"] = float(last.attrs["time"])
            info["step"] = int(last.attrs["step"])
        else:
            info["n_bodies"] = 0
            info["n_by_type"] = {"grain": 0, "projectile": 0}
        if "material" in f:
            info["material"] = {k: _py(v) for k, v in f["material"].attrs.items() if k != "units"}
            info["material_units"] = json.loads(_py(f["material"].attrs.get("units", "{}")))
        if "box" in f:
            info["box"] = {k: _py(v) for k, v in f["box"].attrs.items() if k != "units"}
        if "target" in f:
            tg = f["target"]
            info["params"] = _jsonable(read_dict_attrs(tg, exclude=("checks",)))
            if "checks" in tg:
                scalars, arrays = _scalars_only(read_dict_attrs(tg["checks"]))
                info["checks"] = scalars
                info["check_arrays"] = arrays
            else:
                info["checks"], info["check_arrays"] = {}, {}
        if "config" in f and "json" in f["config"].attrs:
            info["config"] = json.loads(_py(f["config"].attrs["json"]))
    return _jsonable(info)


# =========================================================================
# LAMMPS dump
# =========================================================================

#: Columns of the dump, in order; names as LAMMPS writes them (OVITO maps them
#: to Particle Identifier, Particle Type, Radius, Position, Velocity, Angular Velocity).
DUMP_COLUMNS = ("id", "type", "radius", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")
#: Columns read as integers by :func:`read_lammps_dump`.
INT_COLUMNS = frozenset({"id", "type", "mol", "proc", "procp1", "ix", "iy", "iz", "element_id"})


def dump_z_bounds(state: State) -> tuple[float, float]:
    """z bounds of the dump: min(zlo, min(z - r)) .. max(zhi, max(z + r)) [m]."""
    zlo, zhi = state.box.zlo, state.box.zhi
    if state.n:
        zlo = min(zlo, float(np.min(state.x[:, 2] - state.radius)))
        zhi = max(zhi, float(np.max(state.x[:, 2] + state.radius)))
    return zlo, zhi


def _dump_frame_text(state: State, timestep: int, extra: Mapping[str, np.ndarray] | None) -> str:
    n = state.n
    names = list(DUMP_COLUMNS)
    floats = [state.radius[:, None], state.x, state.v, state.omega]
    if extra:
        for k, arr in extra.items():
            if not k or any(c.isspace() for c in k) or k in names:
                raise ValueError(f"invalid or duplicate dump column name {k!r}")
            a = np.asarray(arr, dtype=np.float64).reshape(n, -1)
            if a.shape[1] != 1:
                raise ValueError(f"extra dump column {k!r} must have one value per body")
            names.append(k)
            floats.append(a)
    fl = np.hstack(floats).tolist() if n else []
    ids = state.ids.tolist()
    types = state.types.tolist()
    zlo, zhi = dump_z_bounds(state)
    r = repr  # float.__repr__: shortest string that reads back to the same double
    head = [
        "ITEM: TIMESTEP", str(int(timestep)),
        "ITEM: NUMBER OF ATOMS", str(n),
        f"ITEM: BOX BOUNDS {BOUNDARY}",
        f"{r(0.0)} {r(float(state.box.lx))}",
        f"{r(0.0)} {r(float(state.box.ly))}",
        f"{r(zlo)} {r(zhi)}",
        "ITEM: ATOMS " + " ".join(names),
    ]
    body = [f"{i} {t} " + " ".join(map(r, row)) for i, t, row in zip(ids, types, fl)]
    return "\n".join(head + body) + "\n"


def export_lammps_dump_frames(states: Iterable[State], path: str | os.PathLike,
                              timesteps: Iterable[int] | None = None, overwrite: bool = False,
                              extra: Iterable[Mapping[str, np.ndarray] | None] | None = None) -> int:
    """Write several states as consecutive frames of one LAMMPS text dump, atomically.

    ``timesteps`` default to each state's ``step``.  ``extra``: per frame, an
    optional dict of additional per-body columns (name -> (N,) array), appended
    after the standard columns.  Returns the number of frames written.
    """
    ts_iter = iter(timesteps) if timesteps is not None else None
    ex_iter = iter(extra) if extra is not None else None
    count = 0
    with atomic_output(path, overwrite=overwrite) as tmp:
        with open(tmp, "w", encoding="ascii", newline="\n") as fh:
            for state in states:
                ts = next(ts_iter) if ts_iter is not None else state.step
                ex = next(ex_iter) if ex_iter is not None else None
                fh.write(_dump_frame_text(state, ts, ex))
                count += 1
    return count


def export_lammps_dump(state: State, path: str | os.PathLike, timestep: int | None = None,
                       overwrite: bool = False, extra: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write one state as a LAMMPS text dump that OVITO reads, atomically.

    Layout (SI: m, m/s, rad/s)::

        ITEM: TIMESTEP
        <timestep>                      (default: state.step)
        ITEM: NUMBER OF ATOMS
        <N>
        ITEM: BOX BOUNDS pp pp ff
        0 lx
        0 ly
        zlo' zhi'                       (box z bounds widened to hold every sphere)
        ITEM: ATOMS id type radius x y z vx vy vz omegax omegay omegaz [extra...]
        ...

    Floats are written with ``repr`` (shortest exact form), so reading them
    back gives the same doubles bit for bit.
    """
    export_lammps_dump_frames([state], path, timesteps=None if timestep is None else [timestep],
                              overwrite=overwrite, extra=None if extra is None else [extra])
    return Path(path)


def export_run_to_lammps(h5path: str | os.PathLike, dump_path: str | os.PathLike,
                         frames: Iterable[int] | str = "all", overwrite: bool = False) -> int:
    """Export frames of a granmech run file to a LAMMPS dump ("all", "last", or positions)."""
    with open_run(h5path) as f:
        if frames == "all":
            states: Iterable[State] = iter_frames(f)
        elif isinstance(frames, str):
            states = [read_frame(f, frames)]
        else:
            states = (read_frame(f, i) for i in frames)
        return export_lammps_dump_frames(states, dump_path, overwrite=overwrite)


def read_lammps_dump(path: str | os.PathLike) -> list[dict]:
    """Parse a LAMMPS text dump (any column set, orthogonal or triclinic box).

    Returns one dict per frame: ``timestep`` (int), ``n_atoms`` (int),
    ``boundary`` (list of 3 strings, e.g. ["pp", "pp", "ff"]), ``box_bounds``
    ((3, 2) or, triclinic, (3, 3) float array), ``box_tilt`` (list of names
    or None), ``columns`` (name -> array; the names from the ITEM: ATOMS
    header; id/type/ix.. as int64, the rest float64 parsed with Python's
    correctly rounded ``float``), and ``time`` when the dump has ITEM: TIME.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"dump file '{path}' does not exist")
    with open(path, encoding="ascii", errors="strict") as fh:
        lines = fh.read().splitlines()
    frames: list[dict] = []
    cur: dict | None = None
    i = 0
    nl = len(lines)

    def need(k: int, what: str) -> None:
        if i + k > nl:
            raise FormatError(f"'{path}': file ends inside {what} (line {i + 1})")

    while i < nl:
        line = lines[i].strip()
        i += 1
        if not line:
            continue
        if not line.startswith("ITEM:"):
            raise FormatError(f"'{path}' line {i}: expected an 'ITEM:' line, got {line[:60]!r}")
        item = line[5:].strip()
        if item == "TIMESTEP":
            need(1, "ITEM: TIMESTEP")
            cur = {"timestep": int(lines[i].split()[0]), "n_atoms": None, "boundary": None,
                   "box_bounds": None, "box_tilt": None, "columns": {}}
            frames.append(cur)
            i += 1
        elif cur is None:
            raise FormatError(f"'{path}' line {i}: {line!r} before the first ITEM: TIMESTEP")
        elif item == "TIME":
            need(1, "ITEM: TIME")
            cur["time"] = float(lines[i].split()[0])
            i += 1
        elif item == "NUMBER OF ATOMS":
            need(1, "ITEM: NUMBER OF ATOMS")
            cur["n_atoms"] = int(lines[i].split()[0])
            i += 1
        elif item.startswith("BOX BOUNDS"):
            words = item.split()[2:]
            tilt = [w for w in words if w in ("xy", "xz", "yz")]
            cur["boundary"] = [w for w in words if w not in ("xy", "xz", "yz")] or ["pp", "pp", "pp"]
            cur["box_tilt"] = tilt or None
            need(3, "ITEM: BOX BOUNDS")
            cur["box_bounds"] = np.array([[float(t) for t in lines[i + k].split()] for k in range(3)])
            i += 3
        elif item.startswith("ATOMS"):
            names = item.split()[1:]
            n = cur["n_atoms"]
            if n is None:
                raise FormatError(f"'{path}' line {i}: ITEM: ATOMS before ITEM: NUMBER OF ATOMS")
            need(n, f"the {n} atom lines of timestep {cur['timestep']}")
            rows = [lines[i + k].split() for k in range(n)]
            i += n
            for k, row in enumerate(rows):
                if len(row) != len(names):
                    raise FormatError(f"'{path}' line {i - n + k + 1}: {len(row)} values, "
                                      f"header names {len(names)} columns")
            cols = list(zip(*rows)) if n else [() for _ in names]
            for name, col in zip(names, cols):
                if name in INT_COLUMNS:
                    cur["columns"][name] = np.array([int(t) for t in col], dtype=np.int64)
                else:
                    cur["columns"][name] = np.array([float(t) for t in col], dtype=np.float64)
        else:  # unknown item (e.g. ITEM: UNITS): keep its value lines until the next ITEM
            vals = []
            while i < nl and not lines[i].startswith("ITEM:"):
                vals.append(lines[i])
                i += 1
            cur.setdefault("other", {})[item] = vals
    return frames
