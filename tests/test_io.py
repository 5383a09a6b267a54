"""cdpr_ws.io: atomic writes, modes, JSON of numpy values."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cdpr_ws import io as cdpr_io


class Boom(Exception):
    pass


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield 0o027
    os.umask(old)


@pytest.mark.parametrize("mode", ["w", "wb"])
def test_writer_raising_midway_leaves_old_file(tmp_path, mode):
    path = tmp_path / "out.txt"
    path.write_text("old content\n")
    chunk = "new" if mode == "w" else b"new"
    with pytest.raises(Boom), cdpr_io.atomic_open(path, mode) as fh:
        fh.write(chunk * 10000)
        fh.flush()  # the partial content is on disk, in the temporary file
        raise Boom
    assert path.read_text() == "old content\n"
    assert _names(tmp_path) == ["out.txt"]


def test_keyboard_interrupt_also_cleans_up(tmp_path):
    path = tmp_path / "a.json"
    with pytest.raises(KeyboardInterrupt), cdpr_io.atomic_open(path) as fh:
        fh.write("{")
        raise KeyboardInterrupt
    assert _names(tmp_path) == []


def test_atomic_path_failure_and_success(tmp_path):
    path = tmp_path / "fig.png"
    path.write_bytes(b"old")
    with pytest.raises(Boom), cdpr_io.atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp != path
        tmp.write_bytes(b"partial")
        raise Boom
    assert path.read_bytes() == b"old"
    assert _names(tmp_path) == ["fig.png"]
    with cdpr_io.atomic_path(path) as tmp:
        tmp.unlink()  # a writer that re-creates the file
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new"
    assert _names(tmp_path) == ["fig.png"]


def test_success_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "x.bin"
    path.write_bytes(b"0" * 100)
    assert cdpr_io.write_bytes(path, b"12") == path
    assert path.read_bytes() == b"12"
    cdpr_io.write_text(tmp_path / "t.txt", "é\n")
    assert (tmp_path / "t.txt").read_bytes() == "é\n".encode()
    assert _names(tmp_path) == ["t.txt", "x.bin"]


def test_missing_folder_raises_oserror_naming_nothing_written(tmp_path):
    with pytest.raises(FileNotFoundError):
        cdpr_io.write_text(tmp_path / "no" / "x.txt", "a")
    assert _names(tmp_path) == []


def test_bad_mode_rejected(tmp_path):
    with pytest.raises(ValueError, match="mode"), cdpr_io.atomic_open(tmp_path / "a", "a"):
        pass


@pytest.mark.parametrize("writer", ["text", "path", "group"])
def test_mode_honours_umask(tmp_path, umask_027, writer):
    path = tmp_path / "f.dat"
    if writer == "text":
        cdpr_io.write_text(path, "a")
    elif writer == "path":
        with cdpr_io.atomic_path(path) as tmp:
            os.chmod(tmp, 0o600)  # like a writer using mkstemp
    else:
        with cdpr_io.AtomicGroup() as group, group.open(path) as fh:
            fh.write(b"a")
    assert path.stat().st_mode & 0o777 == 0o640  # 0666 & ~027
    assert cdpr_io.default_mode() == 0o640


def test_fsync_called_per_file(tmp_path, monkeypatch):
    calls = []
    real = os.fsync

    def counting(fd):
        calls.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", counting)
    cdpr_io.write_text(tmp_path / "a", "x")
    assert len(calls) == 1
    with cdpr_io.atomic_path(tmp_path / "b") as tmp:
        tmp.write_bytes(b"y")
    assert len(calls) == 2
    with cdpr_io.AtomicGroup() as group:
        for name in ("c", "d", "e"):
            with group.open(tmp_path / name) as fh:
                fh.write(b"z")
    assert len(calls) == 5


def test_group_renames_only_when_all_complete(tmp_path):
    (tmp_path / "a").write_text("old a")
    with pytest.raises(Boom), cdpr_io.AtomicGroup() as group:
        with group.open(tmp_path / "a", "w") as fh:
            fh.write("new a")
        with group.open(tmp_path / "b", "w") as fh:
            fh.write("new b")
        raise Boom  # e.g. Ctrl-C while the third file is being built
    assert _names(tmp_path) == ["a"]
    assert (tmp_path / "a").read_text() == "old a"
    with cdpr_io.AtomicGroup() as group:
        with group.open(tmp_path / "a", "w") as fh:
            fh.write("new a")
        assert (tmp_path / "a").read_text() == "old a"  # not renamed before the end
        with group.open(tmp_path / "b", "w") as fh:
            fh.write("new b")
    assert group.written == [tmp_path / "a", tmp_path / "b"]
    assert (tmp_path / "a").read_text() == "new a"
    assert _names(tmp_path) == ["a", "b"]


def test_group_failed_rename_removes_remaining_temps(tmp_path):
    (tmp_path / "adir").mkdir()
    (tmp_path / "adir" / "x").write_text("keep")  # a non-empty directory cannot be replaced
    with pytest.raises(OSError), cdpr_io.AtomicGroup() as group:
        with group.open(tmp_path / "first", "w") as fh:
            fh.write("1")
        with group.open(tmp_path / "adir", "w") as fh:
            fh.write("2")
        with group.open(tmp_path / "last", "w") as fh:
            fh.write("3")
    assert _names(tmp_path) == ["adir", "first"]
    assert group.written == [tmp_path / "first"]


def test_json_numpy_and_non_finite():
    obj = {
        1: np.float32(0.5),
        "i": np.int64(7),
        "b": np.bool_(True),
        "arr": np.array([[1.0, np.nan], [np.inf, -np.inf]]),
        "t": (np.uint8(3), float("nan")),
        "ints": np.arange(3),
    }
    text = cdpr_io.dumps_json(obj, indent=None)
    assert text.endswith("\n")
    assert json.loads(text) == {
        "1": 0.5,
        "i": 7,
        "b": True,
        "arr": [[1.0, None], [None, None]],
        "t": [3, None],
        "ints": [0, 1, 2],
    }
    assert "NaN" not in text and "Infinity" not in text
    assert type(cdpr_io.to_jsonable(np.bool_(False))) is bool


def test_json_rejects_unknown_types(tmp_path):
    with pytest.raises(TypeError):
        cdpr_io.dumps_json({"s": {1, 2}})
    with pytest.raises(TypeError):
        cdpr_io.write_json(tmp_path / "x.json", {"o": object()})
    assert _names(tmp_path) == []


@given(
    st.lists(
        st.floats(allow_nan=True, allow_infinity=True, width=64) | st.integers(-(2**60), 2**60)
    )
)
def test_json_roundtrip_numpy_scalars(values):
    numpy_values = [np.float64(v) if isinstance(v, float) else np.int64(v) for v in values]
    back = json.loads(cdpr_io.dumps_json(numpy_values))
    for v, b in zip(values, back, strict=True):
        if isinstance(v, float) and not math.isfinite(v):
            assert b is None
        else:
            assert b == v
