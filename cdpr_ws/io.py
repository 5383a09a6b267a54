"""File output for the whole package: atomic writes, JSON of numpy values, file modes.

Every file cdpr_ws writes goes through this module, so that a reader never sees a half
written file and an interrupted run (an exception, Ctrl-C) leaves the previous file as
it was.

**Atomic write.** The content goes to a temporary file in the target's folder (named
``.<name>.<random>.tmp``, so it is hidden and on the same file system), is flushed and
``os.fsync``-ed, and only then renamed over the target with ``os.replace``. On any
exception (``BaseException``: Ctrl-C too) the temporary file is removed, the target is
untouched and the exception propagates. Errors are plain ``OSError`` (with the file
name); callers turn them into the :class:`~cdpr_ws.errors.CdprError` that names their
own argument or file.

- :func:`atomic_open`: a context manager yielding a file object (``"w"`` or ``"wb"``);
- :func:`write_text`, :func:`write_bytes`, :func:`write_json`: one-call variants;
- :func:`atomic_path`: yields a temporary *path*, for writers that want a file name
  (matplotlib's ``savefig``, Pillow's GIF writer); the temporary name ends in the
  target's suffix, because such writers pick the format from it;
- :class:`AtomicGroup`: several files, all written to temporary names first and renamed
  into place (in the order written) only once every one is complete.

**Mode.** A written file gets the mode a plain ``open()`` would give it,
``0o666 & ~umask`` (:func:`default_mode`), not ``tempfile.mkstemp``'s 0600.

**JSON.** :func:`to_jsonable` is the one sanitiser: numpy arrays become lists, numpy
booleans, integers and floats become Python ones, tuples become lists, dict keys become
strings, and every non-finite float (NaN, +inf, -inf) becomes ``null``. :func:`dumps_json`
then serialises with ``allow_nan=False``, so the output is strict JSON (RFC 8259) that any
parser reads; a value of another type (a set, an object) raises ``TypeError``.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import math
import os
import secrets
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

__all__ = [
    "AtomicGroup",
    "atomic_open",
    "atomic_path",
    "csv_table",
    "default_mode",
    "dumps_json",
    "to_jsonable",
    "write_bytes",
    "write_json",
    "write_text",
]

_MODES = ("w", "wb")


def default_mode() -> int:
    """The mode a plain ``open()`` gives a new file: ``0o666 & ~umask``."""
    return 0o666 & ~_umask()


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask is process-wide, not thread-safe)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _temp_name(path: Path, suffix: str = "") -> Path:
    folder = path.parent if str(path.parent) else Path(".")
    return folder / f".{path.name}.{secrets.token_hex(6)}.tmp{suffix}"


def _create(tmp: Path) -> int:
    """Create ``tmp`` (never an existing file: O_EXCL) with mode 0o666, which the kernel
    reduces by the umask exactly as for a plain open()."""
    return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)


def _unlink_quietly(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class AtomicGroup:
    """Several files written atomically together: all temporary first, then renamed.

    Use as a context manager; open each file with :meth:`open`. A file is complete
    (flushed, fsync-ed) when its ``open`` block ends. When the group's block ends
    without an exception every temporary file is renamed onto its target, in the order
    they were opened (put the file that marks a set complete last); on an exception
    every temporary file is removed and no target is touched. ``written`` lists the
    targets renamed so far.
    """

    def __init__(self) -> None:
        self._temps: list[tuple[Path, Path]] = []
        self.written: list[Path] = []

    def __enter__(self) -> AtomicGroup:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        temps, self._temps = self._temps, []
        if exc_type is not None:
            for tmp, _ in temps:
                _unlink_quietly(tmp)
            return
        try:
            for tmp, final in temps:
                os.replace(tmp, final)
                self.written.append(final)
        finally:  # a failed rename: remove the temporary files not renamed
            for tmp, final in temps:
                if final not in self.written:
                    _unlink_quietly(tmp)

    @contextlib.contextmanager
    def open(self, path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO[Any]]:
        """Yield a new temporary file for ``path`` (``"w"``: UTF-8 text, ``"wb"``: bytes)."""
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
        path = Path(path)
        tmp = _temp_name(path)
        fd = _create(tmp)
        try:
            with os.fdopen(fd, mode, encoding=None if "b" in mode else "utf-8") as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
        except BaseException:
            _unlink_quietly(tmp)
            raise
        self._temps.append((tmp, path))

    @contextlib.contextmanager
    def path(self, path: str | os.PathLike[str]) -> Iterator[Path]:
        """Yield a temporary file name for ``path`` that ends in ``path``'s suffix, for a
        writer that takes a file name; the file is fsync-ed and given
        :func:`default_mode` when the block ends."""
        path = Path(path)
        tmp = _temp_name(path, path.suffix)
        os.close(_create(tmp))
        try:
            yield tmp
            _fsync_file(tmp)
            os.chmod(tmp, default_mode())  # the writer may have re-created the file
        except BaseException:
            _unlink_quietly(tmp)
            raise
        self._temps.append((tmp, path))


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Yield a file object whose content replaces ``path`` atomically when the block
    ends (``"w"``: UTF-8 text, ``"wb"``: bytes); see the module docstring."""
    with AtomicGroup() as group, group.open(path, mode) as fh:
        yield fh


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary file name (same folder, same suffix) that replaces ``path``
    atomically when the block ends, for writers that want a name (``savefig``)."""
    with AtomicGroup() as group, group.path(path) as tmp:
        yield tmp


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_open(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy values made plain and non-finite floats made ``None``.

    dict -> dict with str keys; list, tuple, ndarray -> list; numpy bool/integer ->
    bool/int; float or numpy floating -> float, or None when NaN or infinite. Other
    values are returned as they are.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def dumps_json(obj: Any, *, indent: int | None = 2) -> str:
    """Strict JSON text of ``to_jsonable(obj)``, ending in a newline."""
    return json.dumps(to_jsonable(obj), indent=indent, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int | None = 2) -> Path:
    """Write :func:`dumps_json` of ``obj`` to ``path`` atomically; returns the path."""
    return write_text(path, dumps_json(obj, indent=indent))


def csv_table(
    columns: list[str],
    rows: Any,
    int_columns: tuple[str, ...] = ("found",),
    comments: Sequence[str] = (),
) -> str:
    """CSV text of a numeric table: the ``comments`` as ``# `` lines (what the table is,
    its units; skip them with ``comment="#"`` in pandas or numpy), a header row, then
    one row per sample; the columns named in ``int_columns`` (flags) as integers, every
    other value as its shortest round-trip float (``repr``; missing values ``nan``)."""
    buf = _io.StringIO()
    for line in comments:
        for part in str(line).splitlines() or [""]:
            buf.write(f"# {part}\n" if part else "#\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    ints = {j for j, name in enumerate(columns) if name in int_columns}
    for row in rows:
        writer.writerow([str(int(v)) if j in ints else repr(float(v)) for j, v in enumerate(row)])
    return buf.getvalue()
