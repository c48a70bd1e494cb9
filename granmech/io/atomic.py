"""Atomic writes: a file appears under its final name only when complete (temporary + fsync + rename)."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

import h5py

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
        raise FileExistsError(f"output file '{path}' already exists; pass overwrite=True "
                              f"(CLI --overwrite) to replace it")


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
                raise FileExistsError(f"output file '{path}' already exists; pass overwrite=True "
                                      f"(CLI --overwrite) to replace it") from None
            except OSError:  # file system without hard links
                if path.exists():
                    raise FileExistsError(f"output file '{path}' already exists; pass overwrite=True "
                                          f"(CLI --overwrite) to replace it") from None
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
