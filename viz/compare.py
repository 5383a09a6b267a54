"""Compare one set (``sfw``, ``rsfw_k``, ...) of two workspace results: the points only
in A, only in B, and in both, on the union of their grids, with volumes.

The two grids must have the same step and orientation and lie on one lattice (their
corners differ by whole steps), as two ``cdpr-ws workspace --step S`` runs of two
designs with the same default box rule do when their frames differ by whole steps;
otherwise the comparison is refused with a message (there is no resampling).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cdpr_ws.errors import InputError

__all__ = ["PARTS", "Comparison", "compare_results"]

PARTS = ("only_a", "only_b", "both")
"""The three parts of a comparison."""

LATTICE_TOL = 1e-6
"""Largest misalignment of two grids' corners, as a fraction of the step [-]."""


@dataclass(frozen=True)
class Comparison:
    """Set ``kind`` of design A against design B on the union grid.

    Attributes:
        kind: the set compared.
        name_a, name_b: where A and B came from.
        box_min: the union grid's lowest point (3,) [m]; step: its spacing [m].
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


def compare_results(res_a: Any, res_b: Any, kind: str, name_a: str, name_b: str) -> Comparison:
    """Compare set ``kind`` of two ``WorkspaceResult``s (raises InputError when a result
    lacks the set or the grids do not share a lattice)."""
    for res, name in ((res_a, name_a), (res_b, name_b)):
        if kind not in res.masks:
            raise InputError(f"{name}: no set {kind!r} (it holds {', '.join(res.kinds)})")
    ga, gb = res_a.grid, res_b.grid
    if abs(ga.step - gb.step) > LATTICE_TOL * ga.step:
        raise InputError(
            f"{name_b}: step {gb.step:g} m differs from {name_a}'s {ga.step:g} m; compare "
            "workspaces computed at the same step"
        )
    if not np.allclose(ga.orientation, gb.orientation, atol=1e-9):
        raise InputError(
            f"{name_b}: orientation {tuple(gb.orientation)} rad differs from {name_a}'s "
            f"{tuple(ga.orientation)} rad"
        )
    step = float(ga.step)
    shift = (gb.box_min - ga.box_min) / step
    offset = np.round(shift).astype(int)
    if np.max(np.abs(shift - offset)) > LATTICE_TOL:
        raise InputError(
            f"{name_b}: its grid is offset from {name_a}'s by {np.round(shift % 1.0, 3)} of a "
            "step; the points do not coincide"
        )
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
