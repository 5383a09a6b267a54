"""Exceptions raised by cdpr_ws.

Every error a user can provoke with bad input is a :class:`CdprError`. The CLI
turns these into one line on stderr and exit code 2. Infeasible problems are
*results* (``found=False``), never exceptions.
"""

from __future__ import annotations

from typing import Any


class CdprError(Exception):
    """Base class of every error cdpr_ws raises on malformed input."""


class CdprWarning(UserWarning):
    """Base class of the warnings cdpr_ws emits: the input is valid but probably not what
    the user meant (a rank-deficient robot, an empty default box, a fallback taken)."""


class RobotFileError(CdprError):
    """A robot description is malformed.

    Attributes:
        source: file path or robot name the description came from.
        field: dotted name of the offending field (``cables[3].a``).
        value: the offending value, as read.
    """

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        field: str | None = None,
        value: Any = None,
    ) -> None:
        self.source = source
        self.field = field
        self.value = value
        where = []
        if source:
            where.append(str(source))
        if field:
            where.append(f"field '{field}'")
        prefix = ": ".join(where)
        text = f"{prefix}: {message}" if prefix else message
        if value is not None:
            text += f" (got {value!r})"
        super().__init__(text)


class InputError(CdprError):
    """An argument of a library call or CLI command is malformed (shape, value, type)."""


class UnknownNameError(CdprError):
    """A name (robot, method, kind, ...) is not one of the available choices."""

    def __init__(self, what: str, name: str, available: list[str] | tuple[str, ...]) -> None:
        self.what = what
        self.name = name
        self.available = tuple(available)
        super().__init__(f"unknown {what} {name!r}; available: {', '.join(self.available)}")


class SolverError(CdprError):
    """A numerical backend failed in a way that is not plain infeasibility."""


class Cancelled(CdprError):
    """A long computation was stopped on request (its ``cancel`` event was set, e.g. by
    :func:`cdpr_ws.feasibility.lp_margins`); not a failure of the input."""


class DataFileError(CdprError):
    """A data file (CSV, npz, JSON) is malformed.

    The message names the file, the column or row, and the value.
    """
