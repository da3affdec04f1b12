"""Claim files: concurrent runs on one results folder split the work instead of doing it twice.

Before computing ``<results>/<method>/<sequence>.npz`` a run creates ``.<sequence>.claim`` beside it
(``O_CREAT | O_EXCL``: one run wins) and removes it when the result is written or the run stops. A claim
left by a run that died (``kill -9``, a lost node) is not held forever: on the same host it is free once its
process is gone; from another host once its file is older than ``stale_s`` seconds. The run that takes a claim
over also removes the dead holder's unfinished atomic write of that result (:func:`glamr.utils.io.unfinished_writes`).
"""
from __future__ import annotations

import json
import os
import socket
import time
import uuid
from pathlib import Path

__all__ = ["Claims"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


class Claims:
    """The claims of one run (a random token tells its claims from another run's in the same process)."""

    def __init__(self, stale_s: float) -> None:
        self.stale_s = float(stale_s)
        self.host, self.pid, self.token = socket.gethostname(), os.getpid(), uuid.uuid4().hex
        self.held: set[Path] = set()

    def _holder_gone(self, path: Path) -> bool:
        try:
            age = time.time() - path.stat().st_mtime
            info = json.loads(path.read_text() or "{}")
        except FileNotFoundError:
            return True
        except (OSError, ValueError):
            info = {}
            age = 0.0
        if info.get("host") == self.host and isinstance(info.get("pid"), int):
            if info.get("token") != self.token and not _alive(info["pid"]):
                return True
        return age > self.stale_s

    def acquire(self, path: str | os.PathLike) -> bool:
        """Claim ``path``; False when another live run holds it."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)
            except FileExistsError:
                if not self._holder_gone(path):
                    return False
                try:  # only one of several runs taking over a dead claim wins the rename
                    os.replace(path, path.with_name(f"{path.name}.{self.token}.stale"))
                    os.unlink(path.with_name(f"{path.name}.{self.token}.stale"))
                except FileNotFoundError:
                    pass
                continue
            with os.fdopen(fd, "w") as f:
                json.dump({"host": self.host, "pid": self.pid, "token": self.token, "time": time.time()}, f)
            self.held.add(path)
            return True
        return False

    def release(self, path: str | os.PathLike) -> None:
        path = Path(path)
        if path in self.held:
            self.held.discard(path)
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass

    def release_all(self) -> None:
        for p in list(self.held):
            self.release(p)
