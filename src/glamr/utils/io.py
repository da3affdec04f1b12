"""Atomic writes: a reader never sees a half-written file, a crash leaves no partial output.

Files get the mode an ordinary ``open`` would give them (0666 less the umask), not ``mkstemp``'s 0600. A
write that the system refuses (read-only folder, full disk, a file where a folder should be) raises
:class:`OutputError`, one line naming the path, and leaves the destination as it was.
"""
from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .errors import UserError

__all__ = ["OutputError", "atomic_path", "unfinished_writes", "save_npz_atomic", "write_text_atomic",
           "write_json_atomic", "ensure_writable_dir", "file_mode", "safe_name", "check_safe_name", "locked"]


class OutputError(UserError):
    """An output that cannot be written; the message names the path and what to do."""

    def __init__(self, path: Any, err: OSError, key: str | None = None) -> None:
        what = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
                errno.EACCES: "permission denied", errno.EPERM: "permission denied",
                errno.EROFS: "the file system is read-only", errno.ENOTDIR: "a parent of it is a file",
                errno.EEXIST: "a file is in the way of the folder", errno.EISDIR: "it is a folder"
                }.get(err.errno or 0, err.strerror or str(err))
        hint = f"set {key}=... to a writable folder" if key else "choose a writable folder with free space"
        super().__init__(f"cannot write {path}: {what}; {hint}")
        self.path, self.key, self.errno = path, key, err.errno

    def with_key(self, key: str) -> "OutputError":
        err = OSError(self.errno, os.strerror(self.errno or 0))
        return OutputError(self.path, err, key)


@contextlib.contextmanager
def output_key(key: str) -> Iterator[None]:
    """Inside the block, an :class:`OutputError` names the config key that chose the path."""
    try:
        yield
    except OutputError as e:
        if e.key:
            raise
        raise e.with_key(key) from None


def file_mode() -> int:
    """0666 less the process umask: the mode ``open(path, "w")`` gives a new file."""
    try:  # Linux: read it without changing it (os.umask sets and returns, racy with threads)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return 0o666 & ~int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _mkdir(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as e:
        raise OutputError(path, OSError(errno.ENOTDIR if isinstance(e, NotADirectoryError) else errno.EEXIST,
                                        str(e))) from None
    except OSError as e:
        raise OutputError(path, e) from None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; it replaces ``path`` only if the block succeeds."""
    path = Path(path)
    _mkdir(path.parent)
    if path.is_dir():
        raise OutputError(path, OSError(errno.EISDIR, "is a directory"))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix or ".tmp",
                                   dir=path.parent)
    except OSError as e:
        raise OutputError(path, e) from None
    try:
        os.fchmod(fd, file_mode())
    finally:
        os.close(fd)
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
            _fsync(tmp_path)
            os.replace(tmp_path, path)
        except OSError as e:
            raise OutputError(path, e) from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def unfinished_writes(path: str | os.PathLike, suffix: str | None = None) -> list[Path]:
    """The temporary files :func:`atomic_path` (same ``suffix``) leaves beside ``path`` when its process is
    killed before the rename: to be removed by whoever now owns ``path``."""
    path = Path(path)
    tail = suffix or path.suffix or ".tmp"
    return sorted(path.parent.glob(f".{glob.escape(path.name)}.*{glob.escape(tail)}"))


def _fsync(path: Path) -> None:
    """Data on disk before the rename (a crash then leaves the old file or the new one, never an empty one)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def ensure_writable_dir(path: str | os.PathLike, key: str) -> Path:
    """Create ``path`` if needed and check that a file can be written in it, before any work is done
    (an :class:`OutputError` naming ``key`` otherwise)."""
    path = Path(path)
    with output_key(key):
        _mkdir(path)
        try:
            fd, tmp = tempfile.mkstemp(prefix=".glamr-write-test.", dir=path)
        except OSError as e:
            raise OutputError(path, e) from None
        os.close(fd)
        os.unlink(tmp)
    return path


def save_npz_atomic(path: str | os.PathLike, **arrays: Any) -> Path:
    """``np.savez_compressed`` to ``path`` atomically."""
    path = Path(path)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ------------------------------------------------------------------------------------------- file names
_SAFE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,119}")


def safe_name(name: Any) -> str:
    """A file name (no folder part) for a sequence, person or method name taken from data.

    A name of letters, digits and ``. _ + -`` (not starting with a dot or a dash, at most 120 characters)
    is kept as it is, so the usual dataset names are their own file names. Anything else (``../../x``,
    ``a/b``, spaces, non-ASCII, an empty name) becomes its safe characters joined by ``_`` plus 8 hex digits
    of the name's SHA-1, so two different names never share a file.
    """
    s = str(name)
    if _SAFE.fullmatch(s) and s not in (".", ".."):
        return s
    stem = re.sub(r"[^A-Za-z0-9._+-]+", "_", s).strip("._-")[:100] or "unnamed"
    return f"{stem}-{hashlib.sha1(s.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"


def check_safe_name(folder: str | os.PathLike, name: str) -> Path:
    """``folder / name``, checked to be a direct child of ``folder`` (raises ValueError otherwise)."""
    folder = Path(folder)
    out = folder / name
    if Path(name).name != name or name in ("", ".", "..") or out.resolve().parent != folder.resolve():
        raise ValueError(f"{name!r} is not a plain file name inside {folder}")
    return out


@contextlib.contextmanager
def locked(path: str | os.PathLike) -> Iterator[None]:
    """An exclusive advisory lock (``flock``) on ``path`` (created if needed) for the block: processes
    that read-modify-write one shared file take turns. The lock goes with the process if it dies."""
    import fcntl

    path = Path(path)
    _mkdir(path.parent)
    with open(path, "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
