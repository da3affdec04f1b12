"""Console hygiene: native libraries' log lines that tell a user nothing (MediaPipe / TFLite / absl)."""
from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
from typing import Iterator

__all__ = ["NATIVE_NOISE", "filtered_stderr"]

#: lines MediaPipe's C++ side writes to the process's stderr on every run: absl/glog records
#: (``W0000 00:00:...``, ``I0000 ...``), absl's pre-initialisation notice and TFLite's delegate notice
NATIVE_NOISE = re.compile(r"^(?:[IWE]\d{4} [\d:.]+ +\d+ |WARNING: All log messages before absl::"
                          r"|INFO: Created TensorFlow Lite )")


@contextlib.contextmanager
def filtered_stderr(noise: re.Pattern[str] = NATIVE_NOISE) -> Iterator[None]:
    """Inside the block, file descriptor 2 (where C/C++ libraries write) runs through a pipe; a thread
    passes every line on to the real stderr at once except those matching ``noise``. Progress bars
    (``\\r``-updated) go through unchanged. Nothing is filtered when stderr cannot be duplicated."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    r, w = os.pipe()
    os.dup2(w, 2)
    os.close(w)

    def pump() -> None:
        pending = b""
        with os.fdopen(r, "rb", buffering=0) as src:
            while True:
                chunk = src.read(65536)
                if not chunk:
                    break
                pending += chunk
                out = []
                while True:
                    m = re.search(rb"[\r\n]", pending)
                    if m is None:
                        break
                    seg, pending = pending[: m.end()], pending[m.end():]
                    if not noise.match(seg.decode("utf-8", "replace")):
                        out.append(seg)
                # a partial segment is passed on unless it may be the start of a noise line
                if pending and not re.match(rb"^(?:[IWE]\d{0,4}|WARNING|INFO)", pending[:8]):
                    out.append(pending)
                    pending = b""
                if out:
                    os.write(saved, b"".join(out))
            if pending and not noise.match(pending.decode("utf-8", "replace")):
                os.write(saved, pending)

    t = threading.Thread(target=pump, name="glamr-stderr-filter", daemon=True)
    t.start()
    try:
        yield
    finally:
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        os.dup2(saved, 2)  # closes the pipe's last write end: the thread reads to the end and stops
        t.join(timeout=5)
        os.close(saved)
