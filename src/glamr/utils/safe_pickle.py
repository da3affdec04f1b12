"""Reading the pickle-based data formats (3DPW, HybrIK, SMPL, H36M) without running code from the file.

A pickle may name any importable callable and have it called while loading (``__reduce__``), so a plain
``pickle.load`` of a downloaded file runs whatever the file says. :func:`load_pickle` unpickles through an
allow-list: numpy arrays, dtypes and scalars, the builtin containers (dict, list, tuple, set, str, bytes,
numbers, None), and two stand-ins for the classes that the official files hold:

- ``chumpy.ch.Ch`` (the SMPL site's ``basicmodel_*.pkl`` store ``v_template``, ``shapedirs``, ... as chumpy
  arrays): read as the numpy array it wraps (its ``x``), chumpy is neither needed nor imported;
- scipy sparse matrices (SMPL's ``J_regressor``): read as a dense numpy array.

Any other global (a function, a class, a module attribute) stops the load with :class:`UnsafePickleError`
before it is imported or called; the message names the file and the global.
"""
from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UserError

__all__ = ["load_pickle", "loads_pickle", "UnsafePickleError", "ChumpyArray", "SparseMatrix", "to_numpy"]


class UnsafePickleError(UserError):
    """A pickle that names a global outside the allow-list (it would run code or needs a foreign class)."""


class ChumpyArray:
    """Stand-in for ``chumpy.ch.Ch``: keeps the pickled state; :meth:`array` is the wrapped numpy array."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        self.state = dict(state) if isinstance(state, dict) else {"x": state}

    def array(self) -> np.ndarray:
        if "x" not in self.state:
            raise ValueError("a chumpy expression, not a plain chumpy array (no 'x' in its state)")
        return np.asarray(self.state["x"])


class SparseMatrix:
    """Stand-in for scipy's sparse matrices (csc, csr, coo); :meth:`array` is the dense numpy array."""

    fmt = "csc"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.state: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        self.state = dict(state) if isinstance(state, dict) else {}

    def array(self) -> np.ndarray:
        s = self.state
        shape = tuple(int(v) for v in s.get("_shape", s.get("shape", ())))
        if len(shape) != 2:
            raise ValueError("a sparse matrix without a 2-D shape")
        out = np.zeros(shape, dtype=np.float64)
        data = np.asarray(s.get("data", []), dtype=np.float64)
        if self.fmt == "coo":
            rows, cols = np.asarray(s["row"], np.int64), np.asarray(s["col"], np.int64)
            np.add.at(out, (rows, cols), data)
            return out
        indices, indptr = np.asarray(s["indices"], np.int64), np.asarray(s["indptr"], np.int64)
        major = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
        if self.fmt == "csc":  # indptr over columns, indices are rows
            np.add.at(out, (indices, major), data)
        else:
            np.add.at(out, (major, indices), data)
        return out


class _CSC(SparseMatrix):
    fmt = "csc"


class _CSR(SparseMatrix):
    fmt = "csr"


class _COO(SparseMatrix):
    fmt = "coo"


def _numpy_global(name: str) -> Any:
    # numpy >= 2 writes numpy._core.*, numpy 1.x numpy.core.*: both spellings resolve to the same objects
    import importlib

    if name in ("ndarray", "dtype"):
        return getattr(np, name)
    sub = "numeric" if name == "_frombuffer" else "multiarray"
    for base in ("numpy._core", "numpy.core"):
        try:
            return getattr(importlib.import_module(f"{base}.{sub}"), name)
        except (ImportError, AttributeError):
            continue
    raise pickle.UnpicklingError(f"numpy has no {name}")


_NUMPY = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
}
_BUILTINS = {"object", "set", "frozenset", "complex", "slice", "bytearray", "list", "dict", "tuple", "str",
             "bytes", "int", "float", "bool"}
_SPARSE = {"csc_matrix": _CSC, "csr_matrix": _CSR, "coo_matrix": _COO,
           "csc_array": _CSC, "csr_array": _CSR, "coo_array": _COO}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` only returns allow-listed data types (never a callable that acts)."""

    def __init__(self, file: Any, where: str, **kwargs: Any) -> None:
        super().__init__(file, **kwargs)
        self.where = where

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY:
            return _numpy_global(name)
        if module in ("builtins", "__builtin__") and name in _BUILTINS:
            import builtins

            return getattr(builtins, name)
        if module in ("copyreg", "copy_reg") and name == "_reconstructor":
            import copyreg

            return copyreg._reconstructor  # builds an object of an allow-listed class (found here too)
        if (module, name) == ("_codecs", "encode"):  # how protocols 0-2 write bytes: str -> bytes, no effects
            import codecs

            return codecs.encode
        if module in ("collections",) and name == "OrderedDict":
            import collections

            return collections.OrderedDict
        if module == "chumpy.ch" and name == "Ch" or module == "chumpy" and name == "Ch":
            return ChumpyArray
        if module.startswith("scipy.sparse") and name in _SPARSE:
            return _SPARSE[name]
        raise UnsafePickleError(
            f"{self.where}: refused to load: the pickle asks for {module}.{name}, which is not plain data "
            "(numpy arrays, dicts, lists, strings, numbers); a pickle can run code, so glamr reads only data "
            "types; re-save the file with plain numpy arrays if you trust it")


def to_numpy(obj: Any) -> Any:
    """``obj`` with every chumpy / sparse stand-in replaced by its numpy array (through dicts, lists, tuples)."""
    if isinstance(obj, (ChumpyArray, SparseMatrix)):
        return obj.array()
    if isinstance(obj, dict):
        return {k: to_numpy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [to_numpy(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(to_numpy(v) for v in obj)
    return obj


def loads_pickle(data: bytes, where: str = "<bytes>") -> Any:
    """:func:`load_pickle` of bytes already in memory."""
    return _load(io.BytesIO(data), where)


def _load(f: Any, where: str) -> Any:
    try:
        obj = RestrictedUnpickler(f, where, encoding="latin1").load()
        return to_numpy(obj)
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, KeyError, AttributeError, IndexError,
            ImportError, MemoryError, OverflowError, UnicodeDecodeError) as e:
        raise UserError(f"{where}: not a readable pickle ({type(e).__name__}: {e}); "
                        "download the file again or check the path") from None


def load_pickle(path: str | os.PathLike) -> Any:
    """Unpickle ``path`` (Python 2 pickles too: ``latin1``) through the allow-list; stand-ins become numpy."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return _load(f, str(path))
    except (FileNotFoundError, IsADirectoryError, PermissionError) as e:
        raise UserError(f"{path}: cannot read ({e.strerror}); check the path") from None
