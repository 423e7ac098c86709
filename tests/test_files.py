import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from src.files import atomic_write, strict_json


def test_atomic_write_replaces_whole_files_with_ordinary_permissions(tmp_path):
    path = tmp_path / "sub" / "out.txt"
    atomic_write(path, lambda f: f.write(b"first"))
    atomic_write(path, lambda f: f.write(b"second"))
    assert path.read_bytes() == b"second"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in path.parent.iterdir()] == ["out.txt"]  # no temporary left


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.txt"
    atomic_write(path, lambda f: f.write(b"kept"))

    def fail(f):
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"kept"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_strict_json_writes_non_finite_numbers_as_null():
    data = {"a": float("nan"), "b": [np.inf, -np.inf, 1.5], "c": np.float64("nan"), "d": 2}
    data["e"], data["f"] = np.array([1.0, np.nan]), Path("/x")
    text = strict_json(data, indent=None)

    def refuse(constant):
        raise AssertionError(constant)

    back = json.loads(text, parse_constant=refuse)
    assert back == {
        **{"a": None, "b": [None, None, 1.5], "c": None},
        **{"d": 2, "e": [1.0, None], "f": "/x"},
    }
