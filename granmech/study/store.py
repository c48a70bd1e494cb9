"""The files of a sweep directory: paths, atomic JSON, the lock, attempt logs, records.

The layout (``spec.json``, ``targets/``, ``runs/<key>/``, the results table)
is in docs/study.md, "Keys, files, exactly once".  Every file appears under
its name by an atomic rename (:func:`granmech.io.atomic_output`).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..io import atomic_output
from .keys import canonical_json
from .spec import Point, SweepSpec


def target_path(out_dir: str | os.PathLike, point: Point) -> Path:
    """``DIR/targets/<target-key>.h5``: the point's target file."""
    return Path(out_dir) / "targets" / f"{point.target_key}.h5"


def aggregate_paths(out_dir: str | os.PathLike, point: Point) -> tuple[Path, Path]:
    """``DIR/aggregates/<pair-key>_0.h5`` and ``_1.h5``: the two aggregates of a collision point."""
    d = Path(out_dir) / "aggregates"
    return d / f"{point.target_key}_0.h5", d / f"{point.target_key}_1.h5"


def run_dir(out_dir: str | os.PathLike, point: Point) -> Path:
    """``DIR/runs/<key>``: the directory of the point's run, configuration, analysis and log."""
    return Path(out_dir) / "runs" / point.key


def json_default(o: Any) -> Any:
    """``json.dumps`` fallback: numpy scalars and arrays as Python values, paths as strings."""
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


def write_json(path: Path, obj: Any, overwrite: bool = True) -> None:
    """Write ``obj`` as indented JSON, atomically (``overwrite=False``: refuse an existing file)."""
    text = json.dumps(obj, indent=1, sort_keys=False, default=json_default)
    with atomic_output(path, overwrite=overwrite) as tmp:
        tmp.write_text(text + "\n")


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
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


def now_utc() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def log_attempt(d: Path, event: str) -> None:
    """Append ``<UTC time> <event> host=... pid=...`` to ``d/attempts.log`` (fsynced)."""
    line = f"{now_utc()} {event} host={socket.gethostname()} pid={os.getpid()}\n"
    with open(d / "attempts.log", "a", encoding="utf-8") as fh:
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())


def load_record(d: str | os.PathLike) -> dict:
    """The record written by :func:`~granmech.study.run_point` (``runs/<key>/analysis.json``)."""
    with open(Path(d) / "analysis.json", encoding="utf-8") as fh:
        return json.load(fh)


def ensure_config(d: Path, point: Point) -> dict:
    """The point's full configuration, written to ``d/config.json`` unless there already.

    An existing ``config.json`` that holds another configuration (a key
    collision or a changed key derivation) raises RuntimeError.
    """
    config = point.config()
    cj = d / "config.json"
    if cj.exists():
        with open(cj, encoding="utf-8") as fh:
            old = json.load(fh)
        if canonical_json(old) != canonical_json(config):
            raise RuntimeError(f"{cj} holds another configuration than key {point.key}: a key collision "
                               f"or a changed key derivation; use a new output directory")
    else:
        write_json(cj, config, overwrite=False)
    return config


def prepare_sweep_dir(out_dir: str | os.PathLike, spec: SweepSpec, points: list[Point]) -> Path:
    """Create ``DIR``, ``DIR/runs``, ``DIR/targets`` (of a collision sweep: ``DIR/aggregates``)
    and (re)write ``DIR/spec.json``; the absolute DIR."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    bodies, run = ("aggregate", "collision") if spec.kind == "collision" else ("target", "impact")
    (out / ("aggregates" if spec.kind == "collision" else "targets")).mkdir(exist_ok=True)
    write_json(out / "spec.json", {"spec": spec.to_dict(), "source": spec.source, "kind": spec.kind,
                                   "points": [{"key": p.key, f"{bodies}_key": p.target_key, "block": p.block,
                                               "blocks": list(p.blocks), "repeat": p.repeat,
                                               bodies: p.target, run: p.impact} for p in points]})
    return out
