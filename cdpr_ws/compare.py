"""Two workspace results compared: each set's volume side by side with the difference,
and, where the two grids share a lattice, the points only in A, only in B and in both.

    >>> from cdpr_ws import load_robot
    >>> from cdpr_ws.workspace import Grid, compute_workspace
    >>> from cdpr_ws.compare import compare_workspaces
    >>> robot = load_robot("craft")
    >>> a = compute_workspace(robot, Grid.default(robot, step=0.3), "sfw")
    >>> b = compute_workspace(robot.with_bounds(t_max=60.0), Grid.default(robot, step=0.3), "sfw")
    >>> row = compare_workspaces(a, b).rows[0]
    >>> row.kind, row.volume_b < row.volume_a, row.only_b
    ('sfw', True, 0.0)

Point-wise parts need the same step and orientation and grids whose corners differ by
whole steps, as two ``cdpr-ws workspace --step S`` runs of two frames whose default
boxes differ by whole steps give; there is no resampling. Volumes are compared in any
case (a volume is its point count times step^3 [m^3]). ``cdpr-ws compare DIR1 DIR2``
prints :func:`compare_workspaces` of two saved results (docs/workspace.md#compare).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "PARTS",
    "Comparison",
    "KindComparison",
    "WorkspaceComparison",
    "compare_results",
    "compare_workspaces",
]

PARTS = ("only_a", "only_b", "both")
"""The three parts of a point-wise comparison."""

LATTICE_TOL = 1e-6
"""Largest misalignment of two grids' corners, as a fraction of the step [-]."""


@dataclass(frozen=True)
class Comparison:
    """Set ``kind`` of design A against design B on the union grid.

    Attributes:
        kind: the set compared.
        name_a, name_b: where A and B came from.
        box_min: the union grid's lowest point (3,) [m].
        step: the union grid's spacing [m].
        masks: part of :data:`PARTS` -> boolean array of the union grid's shape.
    """

    kind: str
    name_a: str
    name_b: str
    box_min: np.ndarray
    step: float
    masks: dict[str, np.ndarray]

    def count(self, part: str) -> int:
        """Points in ``part``."""
        return int(np.count_nonzero(self.masks[part]))

    def volume(self, part: str) -> float:
        """Volume of ``part``: count x step^3 [m^3]."""
        return self.count(part) * self.step**3

    def points(self, part: str) -> np.ndarray:
        """Positions (K, 3) [m] of the points of ``part``."""
        return self.box_min + self.step * np.argwhere(self.masks[part])

    def table(self) -> list[list[str]]:
        """Rows (part, points, volume [m^3]) for A, B and the three parts."""
        a = self.count("only_a") + self.count("both")
        b = self.count("only_b") + self.count("both")
        rows = [[f"A: {self.kind}", a], [f"B: {self.kind}", b]]
        rows += [[p.replace("_", " "), self.count(p)] for p in PARTS]
        return [[name, str(n), f"{n * self.step**3:.3f}"] for name, n in rows]


def lattice_mismatch(grid_a: Any, grid_b: Any, name_a: str, name_b: str) -> str | None:
    """Why two grids' points do not coincide (a sentence naming B), or None when they
    share a lattice: the same step [m] and orientation [rad], corners whole steps apart."""
    if abs(grid_a.step - grid_b.step) > LATTICE_TOL * grid_a.step:
        return (
            f"{name_b}: step {grid_b.step:g} m differs from {name_a}'s {grid_a.step:g} m; "
            "compare workspaces computed at the same step"
        )
    if not np.allclose(grid_a.orientation, grid_b.orientation, atol=1e-9):
        return (
            f"{name_b}: orientation {tuple(grid_b.orientation)} rad differs from {name_a}'s "
            f"{tuple(grid_a.orientation)} rad"
        )
    shift = (grid_b.box_min - grid_a.box_min) / grid_a.step
    if np.max(np.abs(shift - np.round(shift))) > LATTICE_TOL:
        return (
            f"{name_b}: its grid is offset from {name_a}'s by {np.round(shift % 1.0, 3)} of a "
            "step; the points do not coincide"
        )
    return None


def compare_results(res_a: Any, res_b: Any, kind: str, name_a: str, name_b: str) -> Comparison:
    """Compare set ``kind`` of two ``WorkspaceResult``s point by point.

    Raises:
        InputError: a result lacks the set, or the grids do not share a lattice
            (:func:`lattice_mismatch` says why).
    """
    for res, name in ((res_a, name_a), (res_b, name_b)):
        if kind not in res.masks:
            raise InputError(f"{name}: no set {kind!r} (it holds {', '.join(res.kinds)})")
    ga, gb = res_a.grid, res_b.grid
    why = lattice_mismatch(ga, gb, name_a, name_b)
    if why is not None:
        raise InputError(why)
    step = float(ga.step)
    offset = np.round((gb.box_min - ga.box_min) / step).astype(int)
    lo = np.minimum(0, offset)
    hi = np.maximum(np.array(ga.shape), offset + np.array(gb.shape))
    shape = tuple(int(v) for v in hi - lo)

    def place(mask: np.ndarray, at: np.ndarray) -> np.ndarray:
        out = np.zeros(shape, dtype=bool)
        s = tuple(slice(int(a), int(a) + n) for a, n in zip(at, mask.shape, strict=True))
        out[s] = mask
        return out

    a = place(res_a.mask(kind), -lo)
    b = place(res_b.mask(kind), offset - lo)
    return Comparison(
        kind=kind,
        name_a=name_a,
        name_b=name_b,
        box_min=ga.box_min + step * lo,
        step=step,
        masks={"only_a": a & ~b, "only_b": b & ~a, "both": a & b},
    )


@dataclass(frozen=True)
class KindComparison:
    """One set of two results side by side (None where a result lacks the set, or the
    point-wise parts where the grids share no lattice).

    Attributes:
        kind: the set.
        volume_a, volume_b: its volumes [m^3].
        fraction_a, fraction_b: relative to each result's own SFW [-] (None without one).
        only_a, only_b, both: volumes [m^3] of the points only in A, only in B, in both.
    """

    kind: str
    volume_a: float | None
    volume_b: float | None
    fraction_a: float | None
    fraction_b: float | None
    only_a: float | None
    only_b: float | None
    both: float | None

    @property
    def difference(self) -> float | None:
        """volume_b - volume_a [m^3]."""
        if self.volume_a is None or self.volume_b is None:
            return None
        return self.volume_b - self.volume_a

    @property
    def ratio(self) -> float | None:
        """volume_b / volume_a [-] (NaN when A's is empty)."""
        if self.volume_a is None or self.volume_b is None:
            return None
        return self.volume_b / self.volume_a if self.volume_a else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every attribute, the difference [m^3] and the ratio [-]."""
        keys = ("kind", "volume_a", "volume_b", "fraction_a", "fraction_b")
        out = {k: getattr(self, k) for k in keys}
        out |= {"difference": self.difference, "ratio": self.ratio}
        return out | {p: getattr(self, p) for p in PARTS}


@dataclass(frozen=True)
class WorkspaceComparison:
    """Every set of two results.

    Attributes:
        name_a, name_b: where A and B came from.
        rows: one :class:`KindComparison` per set, A's order then B's own sets.
        pointwise: why the point-wise parts are missing, or None when they are there.
    """

    name_a: str
    name_b: str
    rows: list[KindComparison]
    pointwise: str | None

    def row(self, kind: str) -> KindComparison:
        """The row of set ``kind``."""
        for r in self.rows:
            if r.kind == kind:
                return r
        raise InputError(f"no set {kind!r} in either result ({', '.join(self.kinds)})")

    @property
    def kinds(self) -> tuple[str, ...]:
        """The sets compared, in row order."""
        return tuple(r.kind for r in self.rows)


def _fraction(res: Any, kind: str) -> float | None:
    if kind not in res.masks or "sfw" not in res.masks:
        return None
    return float(res.fraction(kind))


def compare_workspaces(
    res_a: Any,
    res_b: Any,
    kinds: list[str] | tuple[str, ...] | None = None,
    name_a: str = "A",
    name_b: str = "B",
) -> WorkspaceComparison:
    """Compare every set (or ``kinds``) of two ``WorkspaceResult``s.

    Args:
        res_a, res_b: the two results (e.g. :func:`cdpr_ws.workspace.load_workspace`).
        kinds: the sets to compare; default every set of either result.
        name_a, name_b: names for messages (the folders, for ``cdpr-ws compare``).

    Returns:
        A :class:`WorkspaceComparison`: volumes [m^3] side by side, their difference and
        ratio, fractions of each result's own SFW, and the point-wise parts [m^3] when
        the grids share a lattice.

    Raises:
        InputError: a set of ``kinds`` is in neither result.
    """
    union = list(res_a.kinds) + [k for k in res_b.kinds if k not in res_a.kinds]
    if kinds is None:
        kinds = union
    for kind in kinds:
        if kind not in union:
            raise InputError(
                f"{name_a}, {name_b}: no set {kind!r} in either (they hold {', '.join(union)})"
            )
    why = lattice_mismatch(res_a.grid, res_b.grid, name_a, name_b)
    rows = []
    for kind in kinds:
        in_a, in_b = kind in res_a.masks, kind in res_b.masks
        parts: dict[str, float | None] = dict.fromkeys(PARTS)
        if in_a and in_b and why is None:
            comp = compare_results(res_a, res_b, kind, name_a, name_b)
            parts = {p: comp.volume(p) for p in PARTS}
        rows.append(
            KindComparison(
                kind=kind,
                volume_a=res_a.volume(kind) if in_a else None,
                volume_b=res_b.volume(kind) if in_b else None,
                fraction_a=_fraction(res_a, kind),
                fraction_b=_fraction(res_b, kind),
                **parts,
            )
        )
    return WorkspaceComparison(name_a=name_a, name_b=name_b, rows=rows, pointwise=why)
