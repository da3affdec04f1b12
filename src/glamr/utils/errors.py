"""User-facing errors: one clear line, exit status 2, no traceback (unless HYDRA_FULL_ERROR=1)."""
from __future__ import annotations

import functools
import os
import sys
from typing import Any, Callable, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

EXIT_USER_ERROR = 2


class UserError(Exception):
    """A problem the user can fix (a missing file, a bad config value); its message is the whole story."""


class MissingFileError(UserError):
    """A data or model file that the configuration points at does not exist."""

    def __init__(self, path: Any, key: str, what: str) -> None:
        super().__init__(f"{path} not found: set {key}=... to {what}")
        self.path, self.key = path, key


def report_user_errors(fn: F) -> F:
    """Decorator for entry points: a ``UserError`` prints one line on stderr and exits with status 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except UserError as e:
            if os.environ.get("HYDRA_FULL_ERROR") == "1":
                raise
            print(f"error: {e}", file=sys.stderr)
            sys.exit(EXIT_USER_ERROR)

    return wrapper  # type: ignore[return-value]
