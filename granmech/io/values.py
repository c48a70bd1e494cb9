"""Dictionaries <-> HDF5 attributes, datasets and groups, exactly round-tripped."""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Mapping
from typing import Any

import h5py
import numpy as np


class FormatError(ValueError):
    """A file is not what was expected (not HDF5, not granmech, wrong kind, ...)."""


#: Name of the group attribute in which :func:`write_dict_attrs` records the
#: Python type of every entry (JSON object, insertion order = dict order).
TYPES_ATTR = "__types__"
#: Attribute value that stands for ``None``.
NULL_MARKER = "null"


# =========================================================================
# dictionaries <-> attributes / datasets / groups
# =========================================================================

def py_value(value: Any) -> Any:
    """HDF5 attribute or dataset value -> plain Python (JSON-serialisable where possible)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "SO":
            return [py_value(v) for v in value.tolist()]
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def jsonable(obj: Any) -> Any:
    """Recursively convert numpy scalars/arrays (and tuples) for json.dumps."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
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


def list_as_array(value: list | tuple) -> np.ndarray | None:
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


def check_key(key: Any) -> str:
    """``key`` if it can name an HDF5 attribute or member, else TypeError/ValueError."""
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
        check_key(key)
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
            if nested == "json" or list_as_array(value) is None:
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
    types: dict[str, str] = json.loads(py_value(group.attrs[TYPES_ATTR])) if TYPES_ATTR in group.attrs else {}
    for key, value in d.items():
        key = check_key(key)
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
            arr = list_as_array(value) if nested == "group" else None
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
        return py_value(group.attrs[key])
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
        return np.array(ds.asstr()[()], dtype=np.dtype(py_value(ds.attrs["numpy_dtype"])))
    raw = group.attrs[key]
    if tag == "none":
        return None
    if tag == "bool":
        return bool(raw)
    if tag == "int":
        return int(raw)
    if tag == "bigint":
        return int(py_value(raw))
    if tag == "float":
        return float(raw)
    if tag == "str":
        return py_value(raw)
    if tag.startswith("np."):
        return np.dtype(tag[3:]).type(raw)
    if tag in ("json_list", "json_dict"):
        return json.loads(py_value(raw))
    if tag == "json_tuple":
        return tuple(json.loads(py_value(raw)))
    raise FormatError(f"unknown stored type {tag!r} for '{key}' in {group.name} of '{group.file.filename}'")


def read_dict_attrs(group: h5py.Group, exclude: Iterable[str] = ()) -> dict:
    """Read back what :func:`write_dict_attrs` stored (any group: attrs, datasets, subgroups).

    Entries listed in ``__types__`` come back with their exact Python type, in
    the order they were written; other attributes, datasets and subgroups (a
    group written by another tool) follow, converted to plain Python values,
    numpy arrays and dicts.  ``exclude`` names entries to skip.
    """
    exclude = set(exclude)
    types: dict[str, str] = json.loads(py_value(group.attrs[TYPES_ATTR])) if TYPES_ATTR in group.attrs else {}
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
