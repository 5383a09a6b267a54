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
  classified; the unclassified points held by a mixed cell of level ``finest`` are in
  a set when the trilinear interpolation of the cell's 8 corner margins [N] is
  ``>= -tol``. The margins are continuous across a set's boundary, where the classes jump,
  so this recovers most boundary points for about a quarter of the poses
  (``finest=1`` against 0 on CRAFT at 0.02 m: 3.9 % of the grid against 18 %).
* **Volume.** As on the uniform grid: the number of fine points in the set times
  step^3 [m^3]. The estimate equals the uniform grid's exactly unless the set's boundary
  enters and leaves a cell between its corners (a feature thinner than ``2^levels``
  steps, or a corner of the set poking into a cell without reaching a corner of it),
  which the corner test cannot see, or ``finest`` > 0.

Evaluating a pose yields every kind at once, so a cell mixed in one kind is refined for
all of them; ask only for the kinds whose boundary you need (``kinds="sfw"``, or
``["sfw", "rsfw"]``) to keep the count down. The margins and the release map are not
computed (only the classes are inferred).
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .feasibility import FEAS_TOL, classify_set
from .robot import Robot
from .sets import LoadSet, OrientationSet
from .workspace import GEOMETRY_KINDS, Grid, WorkspaceResult, closed_form_chunk, expand_kinds

__all__ = ["LevelStats", "RefinedWorkspace", "refine_classes", "refine_workspace"]

MAX_LEVELS = 10
"""Deepest refinement accepted: a coarse cell of 2^10 = 1024 fine steps per axis."""


@dataclass(frozen=True)
class LevelStats:
    """One level of a refinement.

    Attributes:
        level: ``l``; cells are ``2^l`` fine steps wide (the last one per axis may be
            shorter).
        active_cells: cells whose corners were classified.
        mixed_cells: active cells whose corners disagree (refined at ``l - 1``).
        evaluated_points: points classified at this level (new ones only).
    """

    level: int
    active_cells: int
    mixed_cells: int
    evaluated_points: int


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
    """

    result: WorkspaceResult
    evaluated: np.ndarray
    levels: int
    stats: tuple[LevelStats, ...]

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
        """The result's summary plus ``adaptive``: levels, evaluated points, per level."""
        out = self.result.summary()
        out["adaptive"] = {
            "levels": self.levels,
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
            the trilinear interpolation of their cell's corner margins (fewer poses,
            no longer the uniform grid's answer point for point).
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
    state, evaluated, stats = refine_classes(
        grid.shape, classify, len(names), levels=levels, finest=finest, tol=tol
    )
    masks = {k: state[q] for q, k in enumerate(names)}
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
    return RefinedWorkspace(result, evaluated, int(levels), stats)


def refine_classes(
    shape: tuple[int, int, int],
    classify: Callable[[np.ndarray], np.ndarray],
    n_kinds: int,
    *,
    levels: int,
    finest: int = 0,
    tol: float = FEAS_TOL,
) -> tuple[np.ndarray, np.ndarray, tuple[LevelStats, ...]]:
    """The refinement of the module docstring for any classifier, on index space.

    Args:
        shape: (nx, ny, nz) points of the fine grid.
        classify: maps fine indices (K, 3) int to margins (n_kinds, K); a point is in
            set q when its margin q is >= -tol. Called once per level with the points
            not yet classified.
        n_kinds: number of sets.
        levels, finest, tol: as in :func:`refine_workspace` (checked there).

    Returns:
        (masks bool (n_kinds, nx, ny, nz), evaluated bool (nx, ny, nz), stats per level).
    """
    levels, finest = int(levels), int(finest)
    # per kind: -1 unknown, 0 out, 1 in, on the fine grid
    state = np.full((n_kinds, *shape), -1, dtype=np.int8)
    evaluated = np.zeros(shape, dtype=bool)
    stats = []
    active: np.ndarray | None = None
    fine_lat = [_lattice(n, finest) for n in shape]
    # margins on the finest classified lattice (every coarser lattice lies on it)
    margin = np.full((n_kinds, *[len(a) for a in fine_lat]), np.nan) if finest else None
    where = [np.full(n, -1, dtype=np.intp) for n in shape]  # fine index -> lattice index
    for a in range(3):
        where[a][fine_lat[a]] = np.arange(len(fine_lat[a]))
    for level in range(levels, finest - 1, -1):
        lat = [_lattice(n, level) for n in shape]
        if active is None:
            active = np.ones([max(len(a) - 1, 1) for a in lat], dtype=bool)
        # corners of the active cells, on the lattice
        need = _corners(active, [len(a) for a in lat])
        sub = np.ix_(*lat)
        todo = need & ~evaluated[sub]
        pts = np.argwhere(todo)
        ijk = np.stack([lat[a][pts[:, a]] for a in range(3)], axis=1)
        if len(ijk):
            values = np.asarray(classify(ijk), dtype=float).reshape(n_kinds, len(ijk))
            state[:, ijk[:, 0], ijk[:, 1], ijk[:, 2]] = values >= -tol
            if margin is not None:
                margin[:, where[0][ijk[:, 0]], where[1][ijk[:, 1]], where[2][ijk[:, 2]]] = values
            evaluated[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        mixed = _disagree(state, active, lat)
        uniform = active & ~mixed
        if level > 0:  # level-0 cells have no point but their corners
            _fill(state, uniform, lat)
        stats.append(
            LevelStats(
                level=level,
                active_cells=int(np.count_nonzero(active)),
                mixed_cells=int(np.count_nonzero(mixed)),
                evaluated_points=len(ijk),
            )
        )
        if level == finest:
            if level > 0:
                _interpolate(state, mixed, lat, margin, shape, tol)
            break
        # the next level's cells inside a mixed cell become active
        finer = [_lattice(n, level - 1) for n in shape]
        parent = [
            _cell_of(lat[a], finer[a][:-1] if len(finer[a]) > 1 else finer[a]) for a in range(3)
        ]
        active = mixed[np.ix_(*parent)]
    if np.any(state < 0):  # every point lies in a uniform cell or is a level-0 corner
        raise AssertionError("refinement left unclassified points")  # pragma: no cover
    return state == 1, evaluated, tuple(stats)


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


def _disagree(state: np.ndarray, active: np.ndarray, lat: list[np.ndarray]) -> np.ndarray:
    """The active cells whose 8 corners (classified: ``state`` >= 0) differ in some kind."""
    cells = np.argwhere(active)
    mixed = np.zeros(active.shape, dtype=bool)
    if not len(cells):
        return mixed
    lo = hi = None
    for corner in _corner_indices(cells, lat):
        c = state[(slice(None), *corner)]
        lo = c if lo is None else np.minimum(lo, c)
        hi = c if hi is None else np.maximum(hi, c)
    mixed[tuple(cells.T)] = np.any(lo != hi, axis=0)
    return mixed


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


def _fill(state: np.ndarray, uniform: np.ndarray, lat: list[np.ndarray]) -> None:
    """Give each unknown fine point whose cell (:func:`_cell_of`) is uniform the class of
    that cell's corners (its lower corner stands for all eight)."""
    counts = [_held(a) for a in lat]
    lower = np.ix_(*[lat[a][: uniform.shape[a]] for a in range(3)])
    value = state[(slice(None), *lower)]  # (kinds, cells...)
    for a in range(3):  # each cell's value over the fine points it holds
        uniform = np.repeat(uniform, counts[a], axis=a)
        value = np.repeat(value, counts[a], axis=a + 1)
    take = uniform & (state[0] < 0)  # the kinds are classified together
    np.copyto(state, value, where=take[None])


def _interpolate(
    state: np.ndarray,
    mixed: np.ndarray,
    lat: list[np.ndarray],
    margin: np.ndarray,
    shape: tuple[int, int, int],
    tol: float,
) -> None:
    """Classify the unknown fine points held by mixed cells by the sign of the trilinear
    interpolation of the cell's 8 corner margins (``margin`` on the lattice ``lat``)."""
    cells = [_cell_of(lat[a], np.arange(shape[a])) for a in range(3)]
    held = mixed[np.ix_(*cells)]
    pts = np.argwhere(held & np.any(state < 0, axis=0))
    if not len(pts):
        return
    c = [cells[a][pts[:, a]] for a in range(3)]
    c1 = [np.minimum(c[a] + 1, len(lat[a]) - 1) for a in range(3)]
    width = [np.maximum(lat[a][c1[a]] - lat[a][c[a]], 1) for a in range(3)]
    t = [(pts[:, a] - lat[a][c[a]]) / width[a] for a in range(3)]
    value = np.zeros((margin.shape[0], len(pts)))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                wgt = (
                    (t[0] if dx else 1 - t[0])
                    * (t[1] if dy else 1 - t[1])
                    * (t[2] if dz else 1 - t[2])
                )
                corner = margin[:, (c1 if dx else c)[0], (c1 if dy else c)[1], (c1 if dz else c)[2]]
                value += wgt * corner
    x, y, z = pts.T
    unknown = state[:, x, y, z] < 0
    state[:, x, y, z] = np.where(unknown, value >= -tol, state[:, x, y, z])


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
