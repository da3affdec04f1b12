"""Small shared utilities: user errors, atomic I/O, seeding."""
from .errors import EXIT_USER_ERROR, MissingFileError, UserError, report_user_errors
from .io import OutputError, atomic_path, safe_name, save_npz_atomic, write_json_atomic, write_text_atomic

__all__ = [
    "EXIT_USER_ERROR",
    "MissingFileError",
    "UserError",
    "report_user_errors",
    "OutputError",
    "atomic_path",
    "safe_name",
    "save_npz_atomic",
    "write_json_atomic",
    "write_text_atomic",
]
