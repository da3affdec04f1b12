"""The data-only unpickler: plain data of every protocol reads back; anything that could run code is refused."""
from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import scipy.sparse

from glamr.utils.errors import UserError
from glamr.utils.safe_pickle import UnsafePickleError, load_pickle, loads_pickle


@pytest.mark.parametrize("protocol", [0, 2, 4, 5])
def test_plain_data_round_trips(protocol):
    d = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": [1, "x", (2.5, None)], "c": np.int64(7),
         "s": {"set"}, "o": np.array(["m", "f"], dtype=object), "by": b"\x00\xff",
         "J": scipy.sparse.csc_matrix(np.array([[0.0, 1.0], [2.0, 0.0]])),
         "R": scipy.sparse.csr_matrix(np.array([[0.0, 1.0, 3.0], [2.0, 0.0, 0.0]]))}
    r = loads_pickle(pickle.dumps(d, protocol=protocol))
    assert r["a"].dtype == np.float32 and np.array_equal(r["a"], d["a"])
    assert r["b"] == [1, "x", (2.5, None)] and r["c"] == 7 and r["s"] == {"set"} and r["by"] == b"\x00\xff"
    assert r["o"].tolist() == ["m", "f"]
    assert isinstance(r["J"], np.ndarray) and r["J"].tolist() == [[0.0, 1.0], [2.0, 0.0]]
    assert r["R"].tolist() == [[0.0, 1.0, 3.0], [2.0, 0.0, 0.0]]


class _System:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


class _Eval:
    def __reduce__(self):
        return (eval, ("1 + 1",))


@pytest.mark.parametrize("payload, name", [(_System(), r"(posix|os)\.system"),
                                           (_Eval(), r"(__builtin__|builtins)\.eval"), (np.dtype, None)])
def test_code_and_foreign_classes_are_refused(tmp_path, payload, name):
    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps({"k": [payload]}, protocol=2))
    if name is None:  # a class object itself is fine only when allow-listed (numpy.dtype is)
        assert load_pickle(path)["k"] == [np.dtype]
        return
    with pytest.raises(UnsafePickleError, match=rf"x.pkl: refused to load: the pickle asks for {name}") as e:
        load_pickle(path)
    assert "\n" not in str(e.value)


def test_unreadable_files_are_one_line(tmp_path):
    (tmp_path / "t.pkl").write_bytes(pickle.dumps({"a": 1})[:-3])
    with pytest.raises(UserError, match=r"t.pkl: not a readable pickle"):
        load_pickle(tmp_path / "t.pkl")
    with pytest.raises(UserError, match=r"none.pkl: cannot read"):
        load_pickle(tmp_path / "none.pkl")
