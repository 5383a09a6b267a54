"""Adaptive refinement of a workspace grid: classify a coarse lattice of a fine grid,
then subdivide only the cells whose corners disagree.

    >>> from cdpr_ws import load_robot
    >>> from cdpr_ws.workspace import Grid
    >>> from cdpr_ws.refine import refine_workspace
    >>> robot = load_robot("craft")
    >>> ref = refine_workspace(robot, Grid.default(robot, step=0.1), levels=2, kinds="sfw")
    >>> ref.evaluated_points < ref.grid.n_points
    True

The fine grid is an ordinary :class:`~cdpr_ws.workspace.Grid`; the answer is a mask of
every one of its points, as :func:`~cdpr_ws.workspace.compute_workspace` gives, but
only some points are classified (by :func:`cdpr_ws.feasibility.classify_set`, on the
very coordinates, load set and orientations ``compute_workspace`` uses, so an evaluated
point's class is bit-for-bit the uniform grid's). The others are inferred:

* **Lattices.** Level ``l`` (``levels`` down to 0) is the lattice of fine indices that are
  multiples of ``2^l`` along each axis, plus the last index ``n - 1`` (so the box's far
  faces are always corners; the last cell along an axis may be shorter). Level 0 is
  the fine grid itself.
* **Cells.** A cell of level ``l`` is the closed box between two neighbouring lattice
  points per axis. Every cell of the top level is *active*. The 8 corners of every
  active cell are classified (each point once, across all levels).
* **Uniform and mixed.** An active cell is *mixed* when its corners disagree in any
  requested kind, else *uniform*. The cells of level ``l - 1`` inside a mixed cell
  become active.
* **Inferred points.** Along each axis, cell ``c`` of a level *holds* the fine indices
  ``[lat[c], lat[c+1])`` (the last cell its far end too), so each fine point is held by
  exactly one cell per level. A point that is not classified takes, in every kind, the
  class of the corners of the cell holding it at the coarsest level where that cell is
  active and uniform. A classified point keeps its own class.
* **Stopping early** (``finest`` > 0): lattices below level ``finest`` are not
  classified. In each set in which the 8 corners of a mixed cell of level ``finest``
  agree, the unclassified points the cell holds take their class. In each set in which
  they disagree, the point's margin is estimated by the trilinear interpolation v of
  the 8 corner margins [N]; the point is classified (bit-for-bit the uniform grid's
  class) when ``|v + tol| <= band * (max - min of those 8 margins)`` in one of these
  sets, or when a corner margin is not finite; otherwise it is in the set when
  ``v >= -tol``. With ``band=0`` the interpolation decides alone: the margins are
  continuous across a set's boundary, where the classes jump, but the SFW and RSFW_k
  margins are minima of pieces, which the interpolation underestimates where the
  pieces cross, so it puts boundary points out. The band classifies the points near
  zero instead, for a few per cent of the grid's poses more (docs/workspace.md,
  "Adaptive refinement", has the measured table on CRAFT).
* **What can be wrong.** Only inferred points. At a uniform cell, the points of a set
  whose boundary enters and leaves the cell between its corners (a feature thinner
  than ``2^levels`` steps, or a corner of the set poking into a cell without reaching a
  corner of it), which the corner test cannot see. At a mixed cell of level
  ``finest`` > 0, the points outside the band whose true margin differs from the
  interpolation by more than ``band`` times the corners' spread. For a concave margin
  (a ball, a half-space: the interpolation is below the margin) these errors only put
  points out; an affine margin is interpolated exactly.
* **Volume.** As on the uniform grid: the number of fine points in the set times
  step^3 [m^3].

Evaluating a pose yields every kind at once, so a cell mixed in one kind is refined for
all of them; ask only for the kinds whose boundary you need (``kinds="sfw"``, or
``["sfw", "rsfw"]``) to keep the count down. The margins and the release map are not
computed (only the classes are inferred).
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .feasibility import FEAS_TOL, classify_set
from .model import compile_c_source
from .robot import Robot
from .sets import LoadSet, OrientationSet
from .workspace import (
    GEOMETRY_KINDS,
    MAX_POINTS,
    Grid,
    WorkspaceResult,
    closed_form_chunk,
    expand_kinds,
)

__all__ = ["LevelStats", "PackedMasks", "RefinedWorkspace", "refine_classes", "refine_workspace"]

MAX_LEVELS = 10
"""Deepest refinement accepted: a coarse cell of 2^10 = 1024 fine steps per axis."""

BOTTOM_CELLS = 1 << 16
"""Mixed cells of the finest level interpolated per batch (their points' temporaries
take about 0.5 kB per cell at ``finest`` = 1)."""

BOTTOM_ENTRIES = 1 << 15
"""(cell-set pair, point) entries of the interpolation per batch: its few float64
temporaries (256 kB each) stay in the L2 cache (1 << 20 was 25 % slower)."""

DEFAULT_BAND = 0.1
"""Default half-width of the band (``finest`` > 0), as a fraction of the spread of a
mixed cell's corner margins."""


@dataclass(frozen=True)
class LevelStats:
    """One level of a refinement.

    Attributes:
        level: ``l``; cells are ``2^l`` fine steps wide (the last one per axis may be
            shorter).
        active_cells: cells whose corners were classified.
        mixed_cells: active cells whose corners disagree (refined at ``l - 1``).
        evaluated_points: points classified at this level (new ones only), the band
            points included.
        band_points: at level ``finest`` > 0, the points inside its mixed cells that
            were classified because they lie in the band (0 at the other levels).
    """

    level: int
    active_cells: int
    mixed_cells: int
    evaluated_points: int
    band_points: int = 0


@dataclass(frozen=True, eq=False)
class RefinedWorkspace:
    """The result of :func:`refine_workspace`.

    Attributes:
        result: a :class:`~cdpr_ws.workspace.WorkspaceResult` on the fine grid with the
            inferred masks (no margins, no release map): its ``volume``, ``mesh``,
            ``summary`` and ``save`` work as for a uniform run.
        evaluated: bool (nx, ny, nz), the points that were classified.
        levels: the top level (cells of ``2^levels`` fine steps).
        stats: one :class:`LevelStats` per level, from the top down.
        finest: the finest classified level.
        band: the band (a fraction; used only when ``finest`` > 0).
    """

    result: WorkspaceResult
    evaluated: np.ndarray
    levels: int
    stats: tuple[LevelStats, ...]
    finest: int = 0
    band: float = 0.0

    @property
    def grid(self) -> Grid:
        """The fine grid."""
        return self.result.grid

    @property
    def evaluated_points(self) -> int:
        """Number of poses classified (the cost, in poses)."""
        return int(np.count_nonzero(self.evaluated))

    def volume(self, kind: str) -> float:
        """Estimated volume of ``kind`` [m^3] (see the module docstring)."""
        return self.result.volume(kind)

    def summary(self) -> dict:
        """The result's summary plus ``adaptive``: levels, finest, band, evaluated
        points, per level."""
        out = self.result.summary()
        out["adaptive"] = {
            "levels": self.levels,
            "finest": self.finest,
            "band": self.band,
            "evaluated_points": self.evaluated_points,
            "evaluated_fraction": self.evaluated_points / self.grid.n_points,
            "per_level": [s.__dict__ for s in self.stats],
        }
        return out


def _lattice(n: int, level: int) -> np.ndarray:
    """Fine indices of the level's lattice along one axis of n points."""
    idx = np.arange(0, n, 2**level)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def refine_workspace(
    robot: Robot,
    grid: Grid,
    kinds: Iterable[str] | str | None = ("sfw", "rsfw"),
    *,
    levels: int = 3,
    finest: int = 0,
    band: float = DEFAULT_BAND,
    method: str = "auto",
    tol: float = FEAS_TOL,
    workers: int | None = None,
    codegen: bool = True,
    loads: LoadSet | None = None,
    orientations: OrientationSet | None = None,
) -> RefinedWorkspace:
    """Classify ``grid`` (the fine grid) adaptively from a lattice of ``2^levels`` steps.

    Args:
        robot: the robot.
        grid: the fine grid; its points are the ones a uniform run classifies.
        kinds: the sets, as in :func:`~cdpr_ws.workspace.compute_workspace` (default
            sfw and every rsfw_k); cells mixed in any of them are refined.
        levels: refinement depth, 0..10 (0 classifies every point, like the uniform
            grid).
        finest: the finest level whose lattice is classified, 0..levels. Above 0, the
            points inside the mixed cells of that level are classified by the sign of
            the trilinear interpolation of their cell's corner margins, except those in
            the band (fewer poses, no longer the uniform grid's answer point for point).
        band: with ``finest`` > 0, the points of a mixed cell whose interpolated margin
            lies within ``band`` times the spread of the cell's corner margins of -tol
            are classified instead (a fraction >= 0; 0: the interpolation alone;
            default :data:`DEFAULT_BAND`). Unused when ``finest`` is 0.
        method, tol, codegen: as in :func:`~cdpr_ws.feasibility.classify_poses`.
        workers: threads (default: up to 2), chunks of ``closed_form_chunk()`` poses.
        loads, orientations: the load set and orientation set, as in
            :func:`~cdpr_ws.workspace.compute_workspace` (None: the robot's ``[loads]``,
            and the grid's orientation); every classified point holds for all of them.

    Returns:
        A :class:`RefinedWorkspace`.
    """
    t0 = time.perf_counter()
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)):
        raise InputError(f"levels must be an integer 0..{MAX_LEVELS}, got {levels!r}")
    if not 0 <= levels <= MAX_LEVELS:
        raise InputError(f"levels must be in 0..{MAX_LEVELS}, got {levels}")
    if isinstance(finest, bool) or not isinstance(finest, (int, np.integer)):
        raise InputError(f"finest must be an integer 0..levels, got {finest!r}")
    if not 0 <= finest <= levels:
        raise InputError(f"finest must be in 0..levels = {levels}, got {finest}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
        raise InputError(f"tol must be a finite number >= 0 [N], got {tol!r}")
    if isinstance(band, bool) or not (
        isinstance(band, (int, float, np.floating)) and math.isfinite(band) and band >= 0
    ):
        raise InputError(f"band must be a finite number >= 0 (a fraction), got {band!r}")
    workers = max(1, min(2, os.cpu_count() or 1)) if workers is None else workers
    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    names = expand_kinds(kinds, robot.m)
    geometry = [k for k in names if k in GEOMETRY_KINDS]
    if geometry:
        raise InputError(
            f"adaptive refinement classifies the tension kinds only, not {', '.join(geometry)}"
            "; compute those on a uniform grid"
        )
    loads = robot.loads if loads is None else loads
    rpys = grid.orientation[None] if orientations is None else orientations.orientations()
    classify = _Classifier(robot, grid, names, method, tol, int(workers), codegen, loads, rpys)
    codes, evaluated, stats = refine_classes(
        grid.shape,
        classify,
        len(names),
        levels=levels,
        finest=finest,
        tol=tol,
        band=float(band),
        packed=True,
    )
    masks = PackedMasks(codes, names, keep=grid.n_points <= MAX_POINTS)
    result = WorkspaceResult(
        grid=grid,
        robot_name=robot.name,
        robot_digest=robot.digest(),
        m=robot.m,
        t_min=np.array(robot.t_min, dtype=float),
        t_max=np.array(robot.t_max, dtype=float),
        kinds=names,
        masks=masks,
        margins={},
        releasable=None,
        min_tension=None,
        lp_points=classify.lp_points,
        method=classify.method(),
        compute_time=time.perf_counter() - t0,
        tol=tol,
        run_id=uuid.uuid4().hex,
        robot_toml=robot.to_toml(),
        loads=None if loads is None or loads.empty else loads.describe(),
        orientation_set=None if orientations is None else orientations.to_dict(),
    )
    return RefinedWorkspace(result, evaluated, int(levels), stats, int(finest), float(band))


def refine_classes(
    shape: tuple[int, int, int],
    classify: Callable[[np.ndarray], np.ndarray],
    n_kinds: int,
    *,
    levels: int,
    finest: int = 0,
    tol: float = FEAS_TOL,
    band: float = DEFAULT_BAND,
    packed: bool = False,
) -> tuple[np.ndarray, np.ndarray, tuple[LevelStats, ...]]:
    """The refinement of the module docstring for any classifier, on index space.

    Args:
        shape: (nx, ny, nz) points of the fine grid.
        classify: maps fine indices (K, 3) int to margins (n_kinds, K); a point is in
            set q when its margin q is >= -tol. Called once per level with the points
            not yet classified, and once more for the band when ``finest`` > 0.
        n_kinds: number of sets, 1..64.
        levels, finest, tol, band: as in :func:`refine_workspace` (checked there).

        packed: return the classes packed, one code per point (below), instead of
            one bool mask per set (n_kinds bytes per point).

    Returns:
        (masks bool (n_kinds, nx, ny, nz), evaluated bool (nx, ny, nz), stats per level);
        with ``packed``, the codes (nx, ny, nz) (unsigned, bit q set when the point is
        in set q) in place of the masks.

    The classes of a point travel as one integer, bit q for set q. Only the lattice of
    level ``finest`` and the cells of each level are held densely; the fine grid is
    written once: from the cells of the value level, then the interpolated points (at
    ``finest`` > 0, straight from :func:`_bottom`) and the classified ones.
    """
    levels, finest = int(levels), int(finest)
    if not 1 <= n_kinds <= 64:
        raise InputError(f"n_kinds must be in 1..64 (one bit per set), got {n_kinds}")
    dtype = next(
        np.dtype(t)
        for t in (np.uint8, np.uint16, np.uint32, np.uint64)
        if np.dtype(t).itemsize * 8 >= n_kinds
    )
    bits = np.ones(n_kinds, dtype=dtype) << np.arange(n_kinds, dtype=dtype)
    fine_lat = [_lattice(n, finest) for n in shape]
    where = [np.full(n, -1, dtype=np.intp) for n in shape]  # fine index -> lattice-F index
    for a in range(3):
        where[a][fine_lat[a]] = np.arange(len(fine_lat[a]))
    n_fine = tuple(len(a) for a in fine_lat)
    code = np.zeros(n_fine, dtype=dtype)  # classes of the classified lattice-F points
    done = np.zeros(n_fine, dtype=bool)
    rows = np.full(n_fine, -1, dtype=np.intp) if finest else None  # their margin column
    margins: list[np.ndarray] = []
    evaluated = np.zeros(shape, dtype=bool)
    writes: list[tuple[np.ndarray, np.ndarray]] = []  # (fine indices (K, 3), codes (K,))
    # the level whose cells give their class to the points that are not written: with
    # finest = 0, every point a level-0 cell holds is one of its corners
    value_level = min(levels, max(finest, 1))
    stats = []
    active = value = fine = None
    for level in range(levels, finest - 1, -1):
        lat = [_lattice(n, level) for n in shape]
        n_lat = [len(a) for a in lat]
        li = [where[a][lat[a]] for a in range(3)]  # lattice-l index -> lattice-F index
        if active is None:
            active = np.ones([max(n - 1, 1) for n in n_lat], dtype=bool)
            value = np.zeros(active.shape, dtype=dtype)
        need = _corners(active, n_lat)
        todo = need & ~(done if level == finest else done[np.ix_(*li)])
        pts = np.nonzero(todo)
        ijk = np.stack([lat[a][pts[a]] for a in range(3)], axis=1)
        if len(ijk):
            f = tuple(li[a][pts[a]] for a in range(3))
            values = np.asarray(classify(ijk), dtype=float).reshape(n_kinds, len(ijk))
            c = _pack(values >= -tol, bits)
            code[f] = c
            done[f] = True
            evaluated[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
            writes.append((ijk, c))
            if rows is not None:
                rows[f] = sum(m.shape[1] for m in margins) + np.arange(len(ijk))
                margins.append(values)
        cells = np.argwhere(active)
        corners = [code[cx, cy, cz] for cx, cy, cz in _corner_indices(cells, li)]
        is_mixed = np.zeros(len(cells), dtype=bool)
        for other in corners[1:]:
            is_mixed |= other != corners[0]
        mixed = np.zeros(active.shape, dtype=bool)
        mixed[tuple(cells[is_mixed].T)] = True
        if level >= value_level:
            value[tuple(cells[~is_mixed].T)] = corners[0][~is_mixed]
        band_points = 0
        if level == finest and level > 0:
            # the values are final (value_level = finest): the fine grid now, so that
            # the interpolated points are written straight into it
            fine = _fill(value, shape, value_level)
            margin = np.concatenate(margins, axis=1) if margins else np.zeros((n_kinds, 0))
            bottom = cells[is_mixed]
            codes8 = np.stack([c[is_mixed] for c in corners])
            for s in range(0, len(bottom), BOTTOM_CELLS):  # bounded temporaries
                part = bottom[s : s + BOTTOM_CELLS]
                band_points += _bottom(
                    classify,
                    lat,
                    part,
                    codes8[:, s : s + BOTTOM_CELLS],
                    np.stack([rows[i] for i in _corner_indices(part, li)]),
                    margin,
                    evaluated,
                    fine,
                    writes,
                    bits,
                    tol,
                    band,
                )
            del margin, margins, bottom, codes8
        stats.append(
            LevelStats(
                level=level,
                active_cells=len(cells),
                mixed_cells=int(np.count_nonzero(is_mixed)),
                evaluated_points=len(ijk) + band_points,
                band_points=band_points,
            )
        )
        if level == finest:
            break
        # the next level's cells inside a mixed cell become active
        finer = [_lattice(n, level - 1) for n in shape]
        parent = np.ix_(
            *[_cell_of(lat[a], finer[a][:-1] if len(finer[a]) > 1 else finer[a]) for a in range(3)]
        )
        active = mixed[parent]
        if level - 1 >= value_level:
            value = value[parent]
    # every point takes its cell's class at value_level, then the written ones their own
    if fine is None:
        fine = _fill(value, shape, value_level)
    for ijk, c in writes:
        fine[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = c
    if packed:
        return fine, evaluated, tuple(stats)
    masks = np.empty((n_kinds, *shape), dtype=bool)
    for q in range(n_kinds):
        np.not_equal(fine & bits[q], 0, out=masks[q])
    return masks, evaluated, tuple(stats)


class PackedMasks(Mapping):
    """The masks of a refinement as one packed code per point (bit q: set ``names[q]``):
    ``masks[kind]`` is the bool array (nx, ny, nz), built on access (and kept when
    ``keep``: grids up to MAX_POINTS, so a mask is built once), and :meth:`count` counts
    a set's points from a histogram of the codes, without building its mask. A grid
    of 3.4e8 points (CRAFT at 5 mm) takes 0.7 GB of codes, where its 10 masks took 3.4
    GB."""

    def __init__(self, codes: np.ndarray, names: Iterable[str], *, keep: bool) -> None:
        self.codes = codes
        self.names = tuple(names)
        self.keep = keep
        self._kept: dict[str, np.ndarray] = {}
        self._counts: dict[str, int] | None = None

    def __getitem__(self, kind: str) -> np.ndarray:
        q = self.names.index(kind) if kind in self.names else None
        if q is None:
            raise KeyError(kind)
        if kind in self._kept:
            return self._kept[kind]
        mask = np.not_equal(self.codes & self.codes.dtype.type(1 << q), 0)
        if self.keep:
            self._kept[kind] = mask
        return mask

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def count(self, kind: str) -> int:
        """Points in ``kind``: from one histogram of the codes (2^n_kinds values)."""
        if self._counts is None:
            n = len(self.names)
            if n <= 16:
                flat = self.codes.reshape(-1)
                hist = np.zeros(1 << n, dtype=np.int64)
                for s in range(0, flat.size, 1 << 22):  # bincount takes intp: in slices
                    hist += np.bincount(flat[s : s + (1 << 22)], minlength=1 << n)
                values = np.arange(len(hist))
                self._counts = {
                    k: int(hist[(values >> q) & 1 == 1].sum()) for q, k in enumerate(self.names)
                }
            else:
                self._counts = {k: int(np.count_nonzero(self[k])) for k in self.names}
        return self._counts[kind]


def _pack(classes: np.ndarray, bits: np.ndarray) -> np.ndarray:
    """(K,) codes of classes bool (n_kinds, K): bit q set when the point is in set q."""
    return np.bitwise_or.reduce(np.where(classes, bits[:, None], bits.dtype.type(0)), axis=0)


def _bottom(
    classify: Callable[[np.ndarray], np.ndarray],
    lat: list[np.ndarray],
    cells: np.ndarray,
    corner_codes: np.ndarray,
    corner_rows: np.ndarray,
    margin: np.ndarray,
    evaluated: np.ndarray,
    fine: np.ndarray,
    writes: list[tuple[np.ndarray, np.ndarray]],
    bits: np.ndarray,
    tol: float,
    band: float,
) -> int:
    """Classes of the unclassified points held by the mixed cells (K, 3) of the finest
    level ``lat``: in each set in which a cell's 8 corners (codes and margin columns,
    (8, K)) agree, their class; in each other one, the sign of the trilinear
    interpolation v of the corners' margins [N], unless |v + tol| <= band * (the
    spread of those 8 margins) in one of them, or a margin is not finite: then the
    point is classified. Writes the interpolated points' codes into ``fine``, appends
    the classified ones to ``writes``, marks ``evaluated``; returns the number of
    points classified. Points are handled by flat index into the grid.

    The cells are taken by shape (width and points held per axis: the full cells are
    one shape, the last cells along an axis a few more): the cells of a shape hold the
    same offsets, so the 8 trilinear weights are computed once per offset and the
    interpolation is 8 multiply-adds per (pair, offset), pairs being (cell, set it is
    mixed in), in compiled C (:func:`_interpolate`). The same operations in the same
    order per point as the per-point version before it (tests/test_refine_fast.py
    compares the two, with the C loop and with numpy)."""
    if not len(cells):
        return 0
    n_kinds = len(bits)
    both = np.bitwise_and.reduce(corner_codes, axis=0)
    mix = both ^ np.bitwise_or.reduce(corner_codes, axis=0)  # sets the corners disagree in
    lo = np.stack([lat[a][cells[:, a]] for a in range(3)], axis=1)
    strides = np.array([fine.shape[1] * fine.shape[2], fine.shape[2], 1])
    base = lo @ strides  # flat index of each cell's first point
    fine_flat, evaluated_flat = fine.reshape(-1), evaluated.reshape(-1)  # views
    width = [
        np.maximum(lat[a][np.minimum(cells[:, a] + 1, len(lat[a]) - 1)] - lo[:, a], 1)
        for a in range(3)
    ]
    held = [_held(lat[a])[cells[:, a]] for a in range(3)]
    in_set = (mix[:, None] & bits[None, :]) != 0  # (K, n_kinds): the cell is mixed in q
    n_pairs = np.count_nonzero(in_set, axis=1)  # >= 1: the cells are mixed
    # the shape of each cell as one integer (each column's distinct values numbered:
    # a few per axis), grouped by a 1-D unique (unique rows sort far slower)
    cols = [np.unique(c, return_inverse=True) for c in (*width, *held)]
    key = np.ravel_multi_index([inv.reshape(-1) for _, inv in cols], [len(u) for u, _ in cols])
    keys, group = np.unique(key, return_inverse=True)
    todo: list[np.ndarray] = []
    for g, flat in enumerate(keys.tolist()):
        at = np.unravel_index(flat, [len(u) for u, _ in cols])
        wx, wy, wz, hx, hy, hz = (int(u[i]) for (u, _), i in zip(cols, at, strict=True))
        members = np.flatnonzero(group.reshape(-1) == g)
        off = np.stack(np.nonzero(np.ones((hx, hy, hz), dtype=bool)), axis=1)  # (S, 3)
        t = [off[:, a] / w for a, w in enumerate((wx, wy, wz))]
        weights = [
            (t[0] if dx else 1 - t[0]) * (t[1] if dy else 1 - t[1]) * (t[2] if dz else 1 - t[2])
            for dx, dy, dz in np.ndindex(2, 2, 2)
        ]
        size = len(off)
        # batches of cells with at most BOTTOM_ENTRIES (pair, offset) entries
        ends = np.cumsum(n_pairs[members]) * size
        cuts = np.searchsorted(ends, np.arange(BOTTOM_ENTRIES, ends[-1], BOTTOM_ENTRIES))
        for cb in np.split(members, np.unique(np.maximum(cuts, 1))):
            if not len(cb):
                continue
            flat = base[cb][:, None] + (off @ strides)[None, :]  # (Kb, S)
            keep = ~evaluated_flat[flat]
            pair_cell, pair_set = np.nonzero(in_set[cb])  # cell by cell
            per_cell = n_pairs[cb]
            corner = margin[pair_set[None, :], corner_rows[:, cb[pair_cell]]]  # (8, pairs)
            with np.errstate(invalid="ignore"):  # inf - inf, 0 inf: nan, a margin not finite
                band_spread = band * (corner.max(axis=0) - corner.min(axis=0))
            exact, codes = _interpolate(
                weights, corner, band_spread, bits[pair_set], both[cb], per_cell, tol
            )
            guess = keep & ~exact
            fine_flat[flat[guess]] = codes[guess]
            todo.append(flat[keep & exact])
    flat = np.concatenate(todo) if todo else np.zeros(0, dtype=np.intp)
    points = np.stack(np.unravel_index(flat, fine.shape), axis=1)
    if len(points):
        values = np.asarray(classify(points), dtype=float).reshape(n_kinds, len(points))
        writes.append((points, _pack(values >= -tol, bits)))
        evaluated[points[:, 0], points[:, 1], points[:, 2]] = True
    return len(points)


_INTERP_SOURCE = r"""
#include <math.h>
#include <stdint.h>

/* _interpolate_numpy in C, the same operations in the same order: for each cell c (its
   pairs p = start .. start + n_pairs[c] - 1, start the running sum) and offset s,
   v = sum over the 8 corners k in order of w[k][s] * corner[k][p]; exact[c][s] is set
   when !(|v + tol| > band_spread[p]) for one of its pairs; codes[c][s] is both[c] |
   the pair's bit for each pair with v >= -tol. */
void cdpr_interpolate(long n_cells, long size, long n_pairs_all, const double *w,
                      const double *corner, const double *band_spread,
                      const uint64_t *pair_bit, const uint64_t *both,
                      const int64_t *n_pairs, double tol, uint8_t *exact,
                      uint64_t *codes) {
    long p = 0;
    for (long c = 0; c < n_cells; c++) {
        uint8_t *ex = exact + c * size;
        uint64_t *co = codes + c * size;
        for (long s = 0; s < size; s++) {
            ex[s] = 0;
            co[s] = both[c];
        }
        for (long e = 0; e < n_pairs[c]; e++, p++) {
            double k0 = corner[p], k1 = corner[n_pairs_all + p],
                   k2 = corner[2 * n_pairs_all + p], k3 = corner[3 * n_pairs_all + p],
                   k4 = corner[4 * n_pairs_all + p], k5 = corner[5 * n_pairs_all + p],
                   k6 = corner[6 * n_pairs_all + p], k7 = corner[7 * n_pairs_all + p];
            const double bs = band_spread[p];
            const uint64_t bit = pair_bit[p];
            for (long s = 0; s < size; s++) {
                double v = 0.0;
                v += w[s] * k0;
                v += w[size + s] * k1;
                v += w[2 * size + s] * k2;
                v += w[3 * size + s] * k3;
                v += w[4 * size + s] * k4;
                v += w[5 * size + s] * k5;
                v += w[6 * size + s] * k6;
                v += w[7 * size + s] * k7;
                ex[s] |= !(fabs(v + tol) > bs);
                co[s] |= v >= -tol ? bit : 0;
            }
        }
    }
}
"""

_INTERP_FLAGS = ("-O3", "-fno-trapping-math", "-ffp-contract=off")
"""No contraction into FMA: every operation rounded as numpy rounds it."""
_INTERP_LOCK = threading.Lock()
_INTERP_STATE: dict[str, Any] = {}
INTERP_KERNEL = True
"""Interpolate the finest level's mixed cells with the compiled loop (False: numpy, the
reference; also the fallback when there is no C compiler)."""


def _interp_kernel() -> Any:
    """The compiled ``cdpr_interpolate`` (built and cached on first use), or None."""
    with _INTERP_LOCK:
        if "fun" not in _INTERP_STATE:
            fun = None
            path = compile_c_source(_INTERP_SOURCE, "interpolate", _INTERP_FLAGS)
            if path is not None:
                try:
                    fun = ctypes.CDLL(str(path)).cdpr_interpolate
                    c_long, vp = ctypes.c_long, ctypes.c_void_p
                    fun.argtypes = [c_long, c_long, c_long, *[vp] * 6, ctypes.c_double, vp, vp]
                    fun.restype = None
                except OSError:
                    fun = None
            _INTERP_STATE["fun"] = fun
        return _INTERP_STATE["fun"]


def _interpolate(
    weights: list[np.ndarray],
    corner: np.ndarray,
    band_spread: np.ndarray,
    pair_bits: np.ndarray,
    both: np.ndarray,
    per_cell: np.ndarray,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(exact bool (K, S), codes (K, S)) of K cells of one shape (S offsets, trilinear
    ``weights`` 8 x (S,)), from their pairs (cell, set it is mixed in), cell by cell
    (``per_cell`` >= 1 of them each): the corner margins (8, pairs), band * their
    spread and the set's bit per pair, and the sets the cell's corners agree in
    (``both``, (K,)). v = the interpolation; exact: |v + tol| <= band * spread (or
    nan) in one of the cell's pairs; codes: ``both`` | the bits of the pairs with
    v >= -tol. Compiled (:func:`_interp_kernel`), else numpy."""
    fun = _interp_kernel() if INTERP_KERNEL else None
    if fun is None:
        return _interpolate_numpy(weights, corner, band_spread, pair_bits, both, per_cell, tol)
    k, size = len(both), len(weights[0])
    w = np.ascontiguousarray(np.stack(weights), dtype=float)
    corner = np.ascontiguousarray(corner, dtype=float)
    band_spread = np.ascontiguousarray(band_spread, dtype=float)
    bits64 = np.ascontiguousarray(pair_bits, dtype=np.uint64)
    both64 = np.ascontiguousarray(both, dtype=np.uint64)
    counts = np.ascontiguousarray(per_cell, dtype=np.int64)
    exact = np.empty((k, size), dtype=np.uint8)
    codes = np.empty((k, size), dtype=np.uint64)
    fun(k, size, corner.shape[1], w.ctypes.data, corner.ctypes.data, band_spread.ctypes.data,
        bits64.ctypes.data, both64.ctypes.data, counts.ctypes.data, float(tol),
        exact.ctypes.data, codes.ctypes.data)  # fmt: skip
    return exact.view(bool), codes.astype(both.dtype)


def _interpolate_numpy(weights, corner, band_spread, pair_bits, both, per_cell, tol):
    """:func:`_interpolate` by numpy passes over (pairs, S) arrays."""
    starts = np.cumsum(per_cell) - per_cell
    v = np.zeros((corner.shape[1], len(weights[0])))
    with np.errstate(invalid="ignore"):  # a margin not finite: v or the band is nan
        for c in range(8):
            v += weights[c][None, :] * corner[c][:, None]
        near = ~(np.abs(v + tol) > band_spread[:, None])  # nan compares False
    exact = np.logical_or.reduceat(near, starts, axis=0)  # (K, S)
    inside = np.where(v >= -tol, pair_bits[:, None], both.dtype.type(0))
    return exact, both[:, None] | np.bitwise_or.reduceat(inside, starts, axis=0)


def _fill(value: np.ndarray, shape: tuple[int, int, int], level: int) -> np.ndarray:
    """The fine grid (shape) of codes in which every point takes the value of the cell
    of the level's lattice holding it (:func:`_cell_of`): each cell's value repeated
    over the points it holds (:func:`_held`), axis by axis."""
    out = value
    for a in range(3):
        out = np.repeat(out, _held(_lattice(shape[a], level)), axis=a)
    return out


def _corners(active: np.ndarray, n_lat: list[int]) -> np.ndarray:
    """Lattice points (n_lat) that are a corner of an active cell."""
    need = np.zeros(n_lat, dtype=bool)
    cx, cy, cz = (min(s, n) for s, n in zip(active.shape, n_lat, strict=True))
    a = active[:cx, :cy, :cz]
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                sx, sy, sz = (
                    slice(d, d + c) if n > 1 else slice(0, 1)
                    for d, c, n in zip((dx, dy, dz), (cx, cy, cz), n_lat, strict=True)
                )
                need[sx, sy, sz] |= a
    return need


def _corner_indices(cells: np.ndarray, lat: list[np.ndarray]):
    """Fine indices (3 arrays) of each of the 8 corners of the cells (K, 3)."""
    c0 = [lat[a][cells[:, a]] for a in range(3)]
    c1 = [lat[a][np.minimum(cells[:, a] + 1, len(lat[a]) - 1)] for a in range(3)]
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                yield ((c1 if dx else c0)[0], (c1 if dy else c0)[1], (c1 if dz else c0)[2])


def _cell_of(lat: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The cell holding each fine index along one axis: cell c spans [lat[c], lat[c+1])
    (the last one also holds its far end, n - 1)."""
    return np.clip(np.searchsorted(lat, idx, side="right") - 1, 0, max(len(lat) - 2, 0))


def _held(lat: np.ndarray) -> np.ndarray:
    """How many fine indices each cell of an axis holds (see :func:`_cell_of`)."""
    counts = np.diff(lat) if len(lat) > 1 else np.zeros(1, dtype=np.intp)
    counts[-1] += 1
    return counts


class _Classifier:
    """Classify fine-grid points by index with :func:`classify_set`, in chunks."""

    def __init__(self, robot, grid, names, method, tol, workers, codegen, loads, rpys) -> None:
        self.robot, self.grid, self.names = robot, grid, names
        self.method_arg, self.tol, self.workers, self.codegen = method, tol, workers, codegen
        self.loads, self.rpys = loads, rpys
        self.lp_points = 0
        self.methods: set[str] = set()

    def __call__(self, ijk: np.ndarray) -> np.ndarray:
        """(kinds, K) margins [N] of the points ijk (K, 3)."""
        g = self.grid
        positions = g.box_min + g.step * ijk
        chunk = closed_form_chunk()
        starts = range(0, len(positions), chunk)

        def work(s: int) -> np.ndarray:
            res = classify_set(
                self.robot,
                positions[s : s + chunk],
                orientations=self.rpys,
                loads=self.loads,
                method=self.method_arg,
                release_map=False,
                tol=self.tol,
                codegen=self.codegen,
            )
            self.lp_points += int(np.count_nonzero(res.lp))
            self.methods.add(res.method)
            return _classes(res, self.names)

        if self.workers == 1 or len(starts) == 1:
            parts = [work(s) for s in starts]
        else:
            with ThreadPoolExecutor(self.workers, thread_name_prefix="cdpr-refine") as pool:
                parts = list(pool.map(work, starts))
        return np.concatenate(parts, axis=1)

    def method(self) -> str:
        if len(self.methods) == 1:
            return next(iter(self.methods))
        return "mixed" if self.methods else "polygon"


def _classes(res, names: tuple[str, ...]) -> np.ndarray:
    """(kinds, K) margins [N] from a Feasibility, as compute_workspace keeps them
    (release_safe: the least rsfw margin); a point is in a set when it is >= -tol."""
    rows = []
    for k in names:
        if k == "sfw":
            v = res.margin_sfw
        elif k == "pinv":
            v = res.margin_pinv
        elif k == "release_safe":
            v = res.margin_rsfw.min(axis=1)
        else:
            v = res.margin_rsfw[:, int(k.split("_")[1]) - 1]
        rows.append(v)
    return np.array(rows, dtype=float)
