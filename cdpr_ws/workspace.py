"""Workspaces on a grid: SFW, its pseudo-inverse part, the restrained workspaces RSFW_k,
the release-safe set and the release map, with volumes, meshes, saving and loading.

    >>> from cdpr_ws import load_robot
    >>> from cdpr_ws.workspace import Grid, compute_workspace
    >>> robot = load_robot("craft")
    >>> res = compute_workspace(robot, Grid.default(robot, step=0.25))
    >>> 0.0 < res.fraction("rsfw_1") < 1.0
    True

Sets (paper sections 3.3 and 6.1; the per-pose tests are in :mod:`cdpr_ws.feasibility`):

* ``sfw``: tensions within [t_min, t_max] balance gravity (w_ext = w_g);
* ``pinv``: the pseudo-inverse (lam = 0) tensions already do (green in Fig. 12);
* ``rsfw_k``, k = 1..m: the same with cable k released, tau_k = 0 (Fig. 21b);
* ``release_safe``: the intersection of every rsfw_k (new): any single cable can be
  released without losing static equilibrium.

The release map (new) is the number of releasable cables per point and
``min_tension`` per point and cable. Grid points lie at ``box_min + k step`` for
``k = 0..floor((box_max - box_min) / step + 1e-9)`` on each axis; the volume of a set
is its point count times step^3 [m^3]. See docs/workspace.md.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import math
import os
import threading
import time
import uuid
import zipfile
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .capacity import capacity_decomposed, capacity_margin, default_length_scale
from .errors import DataFileError, InputError, UnknownNameError
from .feasibility import FEAS_TOL, classify_set, compiled_kernel
from .interference import interference_free
from .model import compile_c_source
from .robot import Robot, robot_from_toml
from .sets import LoadSet, OrientationSet

__all__ = [
    "ADAPTIVE_MAX_POINTS",
    "FORMAT_VERSION",
    "KINDS",
    "Grid",
    "WorkspaceResult",
    "code_volumes_with_bounds",
    "compute_workspace",
    "expand_kinds",
    "load_workspace",
    "volume_bounds",
    "volumes_with_bounds",
]

KINDS = (
    "sfw",
    "pinv",
    "rsfw",
    "release_safe",
    "interference_free",
    "sfw_interference_free",
    "capacity",
    "rescue_time",
)
"""Kind names accepted by :func:`expand_kinds`; ``rsfw`` means every ``rsfw_k``,
and ``rsfw_<k>`` (k = 1..m) one of them. ``all`` is sfw, pinv, every rsfw_k and
release_safe; the interference kinds, ``capacity`` and ``rescue_time`` are asked for by
name. ``rescue_time`` needs the retreat planner, a layer above this module: it is
computed by :func:`cdpr_ws.rescue.compute_rescue_workspace` (``cdpr-ws workspace
--kinds ... rescue_time``), and saved, loaded and queried here."""

RESCUE_KIND = "rescue_time"
"""The kind of the rescue-time map (docs/workspace.md, "Rescue time"): its mask holds the
SFW points where a hand caught on any cable can be freed (a finite worst time)."""

GEOMETRY_KINDS = ("interference_free", "sfw_interference_free", "capacity")
GRID_FRACTION_KINDS = ("interference_free",)
"""Kinds that are not subsets of the SFW: their :meth:`WorkspaceResult.fraction` is of the
grid's points, not of the SFW's (every other kind lies inside the SFW)."""
"""Kinds computed from the geometry after the classification: ``interference_free``
(no two cables closer than the clearance, no cable through the platform box; a mask
without a margin, NaN), ``sfw_interference_free`` (both; its margin is the SFW's) and
``capacity`` (the SFW with its capacity margin [N] as the margin: docs/workspace.md)."""

FORMAT_VERSION = 1
NPZ_NAME = "workspace.npz"
SUMMARY_NAME = "summary.json"
POSES_PER_CHUNK = 4096
"""Grid points per work unit on the closed-form path with the compiled polygon kernel:
bounds the working memory and sets the progress granularity. At 16,384 the per-chunk
arrays (W alone is 6.3 MB) went back to the kernel at the end of every chunk and were
faulted in again (glibc trims the threads' heaps): 0.16 minor page faults per pose,
about 20 % of the CPU time as system time once the compiled kernel had made the rest
fast; at 4,096, 0.00-0.01 (docs/benchmarks.md, "Fine grids")."""

NUMPY_POSES_PER_CHUNK = 16384
"""The same with the numpy polygon kernel (no C compiler): there 16,384 is the better
size (0.2 faults per pose, against 4.5 at 4,096: the kernel's temporaries then exceed
the trim threshold that the smaller per-chunk arrays set)."""


def closed_form_chunk() -> int:
    """Points per work unit on the closed-form path: :data:`POSES_PER_CHUNK` with the
    compiled polygon kernel, :data:`NUMPY_POSES_PER_CHUNK` with the numpy one."""
    return POSES_PER_CHUNK if compiled_kernel() else NUMPY_POSES_PER_CHUNK


LP_POSES_PER_CHUNK = 256
"""Grid points per work unit on the LP path (up to about 0.1 s per point): the progress
bar moves and Ctrl-C is honoured within one LP."""

MAX_POINTS = 50_000_000
"""Largest grid accepted (about 88 bytes per point with margins and the release map of
an 8-cable robot: 4.4 GB)."""

ADAPTIVE_MAX_POINTS = 1_000_000_000
"""Largest fine grid of an adaptive refinement (``Grid(..., max_points=...)``): it
classifies only some points and keeps 3 bytes per point (the classes packed in a uint16
code and the evaluated flag; docs/workspace.md, "Adaptive refinement"), 3 GB here."""

GRID_EPS = 1e-9
"""Slack in the number of grid points per axis, floor((max - min) / step + GRID_EPS) + 1."""


def _vec3(value: object, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from err
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected 3 finite numbers, got {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Grid:
    """An axis-aligned box of platform positions at a fixed orientation.

    Attributes:
        box_min, box_max: opposite corners of the box, (3,) [m].
        step: spacing of the points along every axis [m].
        orientation: platform (roll, pitch, yaw) at every point [rad].

    Points lie at ``box_min + k step`` for k = 0..floor((box_max - box_min) / step +
    1e-9) on each axis, so two tools with the same box and step classify the same
    points; the last point may fall short of ``box_max``.
    At most ``max_points`` points (default ``MAX_POINTS``; else InputError naming the
    step, box and count). An adaptive refinement takes up to ``ADAPTIVE_MAX_POINTS``.
    """

    box_min: np.ndarray
    box_max: np.ndarray
    step: float
    orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    max_points: int = field(default=MAX_POINTS, repr=False, compare=False)

    def __post_init__(self) -> None:
        lo = _vec3(self.box_min, "box_min")
        hi = _vec3(self.box_max, "box_max")
        rpy = _vec3(self.orientation, "orientation")
        try:
            step = float(self.step)
        except (TypeError, ValueError) as err:
            raise InputError(f"step: expected a number [m], got {self.step!r}") from err
        if not math.isfinite(step) or step <= 0:
            raise InputError(f"step must be a positive number of metres, got {self.step!r}")
        bad = np.nonzero(hi < lo)[0]
        if bad.size:
            ax = "xyz"[int(bad[0])]
            raise InputError(f"box: {ax} max {hi[bad[0]]:g} m is below {ax} min {lo[bad[0]]:g} m")
        with np.errstate(over="ignore", invalid="ignore"):
            count = float(np.prod(np.floor((hi - lo) / step + GRID_EPS) + 1.0))
        if not count <= self.max_points:  # also NaN and inf
            box = " ".join(f"{v:g}" for pair in zip(lo, hi, strict=True) for v in pair)
            hint = "" if self.max_points >= ADAPTIVE_MAX_POINTS else " (or --adaptive)"
            raise InputError(
                f"grid of step {step:g} m over box [{box}] m has {count:.3g} points, more "
                f"than the maximum {self.max_points:.3g}: use a larger step or a smaller "
                f"box{hint}"
            )
        object.__setattr__(self, "box_min", lo)
        object.__setattr__(self, "box_max", hi)
        object.__setattr__(self, "orientation", rpy)
        object.__setattr__(self, "step", step)

    @classmethod
    def default(
        cls,
        robot: Robot,
        step: float = 0.05,
        orientation: object = (0.0, 0.0, 0.0),
        max_points: int = MAX_POINTS,
    ) -> Grid:
        """The robot file's ``[workspace] box`` if it has one; else the box of platform
        origins from which the anchors can reach the exit points' region
        (docs/workspace.md#the-default-box).

        The region is the exit points' box, min A to max A [m], extended in z down to
        the ground z = 0 when no exit point is below it (a suspended platform, or a
        fully constrained one, can hang below its lowest exit points). The origin p
        puts anchor i at p + b_i (level), so p spans [min R - max b, max R - min b] per
        axis, clipped below at z = 0 when the region starts there: a suspended robot
        (CRAFT) and a fully constrained one (IPAnema 2, whose anchors sit 0.25-0.75 m
        above its origin) alike.
        """
        if robot.workspace_box is not None:
            return cls.from_box(robot.workspace_box, step, orientation, max_points)
        a, b = robot.a, robot.b
        region_lo, region_hi = a.min(axis=0), a.max(axis=0)
        grounded = region_lo[2] >= 0.0  # the ground z = 0 is below every exit point
        if grounded:
            region_lo = np.array([region_lo[0], region_lo[1], 0.0])
        lo = region_lo - b.max(axis=0)
        hi = region_hi - b.min(axis=0)
        if grounded:
            lo[2] = max(lo[2], 0.0)
        if hi[2] <= lo[2]:
            raise InputError(
                f"robot {robot.name}: every exit point is at z = {region_lo[2]:g} m, at or "
                "below the ground, so the default box is empty; give the box (--box, or "
                "[workspace] box in the robot file)"
            )
        return cls(lo, hi, step, orientation, max_points)

    @classmethod
    def from_box(
        cls,
        box: Iterable[float],
        step: float,
        orientation: object = (0.0, 0.0, 0.0),
        max_points: int = MAX_POINTS,
    ) -> Grid:
        """From ``(x0, x1, y0, y1, z0, z1)`` [m] (the CLI's ``--box`` order)."""
        b = np.array(list(box), dtype=float)
        if b.shape != (6,):
            raise InputError(f"box takes 6 numbers X0 X1 Y0 Y1 Z0 Z1, got {b.size}")
        return cls(b[0::2], b[1::2], step, orientation, max_points)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of points along x, y, z."""
        n = np.floor((self.box_max - self.box_min) / self.step + GRID_EPS).astype(int) + 1
        return (int(n[0]), int(n[1]), int(n[2]))

    @property
    def n_points(self) -> int:
        """Total number of grid points."""
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def cell_volume(self) -> float:
        """step^3 [m^3], the volume one point stands for."""
        return self.step**3

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The point coordinates along x, y and z [m]."""
        return tuple(  # type: ignore[return-value]
            self.box_min[i] + self.step * np.arange(n) for i, n in enumerate(self.shape)
        )

    def positions(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Positions (K, 3) [m] of the points with flat indices start..stop-1.

        Flat index ``(ix * ny + iy) * nz + iz``: C order of an (nx, ny, nz) array.
        """
        _, ny, nz = self.shape
        stop = self.n_points if stop is None else stop
        idx = np.arange(start, stop)
        ix, rem = np.divmod(idx, ny * nz)
        iy, iz = np.divmod(rem, nz)
        ijk = np.stack([ix, iy, iz], axis=1)
        return self.box_min + self.step * ijk

    def poses(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Poses (K, 6) [m, rad] of the points start..stop-1 (see :meth:`positions`)."""
        p = self.positions(start, stop)
        return np.hstack([p, np.broadcast_to(self.orientation, (p.shape[0], 3))])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "box_min": self.box_min.tolist(),
            "box_max": self.box_max.tolist(),
            "step": self.step,
            "orientation": self.orientation.tolist(),
            "shape": list(self.shape),
        }


def expand_kinds(kinds: Iterable[str] | str | None, m: int) -> tuple[str, ...]:
    """Mask names for requested kinds, in canonical order.

    ``None`` or ``"all"`` means every kind; ``rsfw`` expands to ``rsfw_1..rsfw_m``.
    """
    if kinds is None:
        kinds = ["all"]
    elif isinstance(kinds, str):
        kinds = [kinds]
    names = [f"rsfw_{k}" for k in range(1, m + 1)]
    allowed = ("all", *KINDS, *names)
    want: set[str] = set()
    for kind in kinds:
        kind = str(kind).strip().lower()
        if kind == "all":
            want.update(["sfw", "pinv", "release_safe", *names])
        elif kind == "rsfw":
            want.update(names)
        elif kind in allowed:
            want.add(kind)
        else:
            raise UnknownNameError("workspace kind", kind, ("all", *KINDS, f"rsfw_1..rsfw_{m}"))
    order = ["sfw", "pinv", *names, "release_safe", *GEOMETRY_KINDS, RESCUE_KIND]
    return tuple(k for k in order if k in want)


@dataclass(frozen=True, eq=False)
class WorkspaceResult:
    """Classified grid points of one robot.

    Arrays of the grid have shape ``grid.shape`` = (nx, ny, nz), indexed [ix, iy, iz]
    (see :meth:`Grid.positions`).

    Attributes:
        grid: the grid.
        robot_name, robot_digest: which robot (``Robot.digest()``).
        m: number of cables.
        t_min, t_max: the tension bounds used, (m,) [N].
        kinds: mask names present, e.g. ``("sfw", "pinv", "rsfw_1", ..., "release_safe")``.
        masks: kind -> bool array.
        margins: kind -> float32 array [N] (``release_safe``: the least rsfw margin), or
            empty when not kept; see :mod:`cdpr_ws.feasibility` for the definition.
        releasable: uint8 array, the number of releasable cables per point, or None
            when not every rsfw_k was computed.
        min_tension: float32 (m, nx, ny, nz) [N], the partial-release map (NaN where
            cable k cannot be brought down with the others within bounds), or None.
        lp_points: number of points classified by the LP fallback.
        method: ``polygon``, ``lp`` or ``mixed``. compute_time: wall time [s].
        tol: a set contains a point when its margin is >= -tol [N].
        run_id: identifies one computation (ties the saved files together).
        robot_toml: the robot as robot-file text (``Robot.to_toml()``); :meth:`robot`
            rebuilds it, so a saved result needs no other file.
        loads: the load set used (``LoadSet.describe()``), None for gravity alone.
        orientation_set: the orientation set used (``OrientationSet.to_dict()``), None
            for the grid's single orientation.
        rescue_time: float32 (m, nx, ny, nz) [s], the rescue-time map of the
            ``rescue_time`` kind (:mod:`cdpr_ws.rescue`): per cable k the time to free a
            hand caught on it, inf outside the SFW and where no release frees it; None
            when not computed.
        rescue_method: uint8 (m, nx, ny, nz), which release gives that time
            (:data:`cdpr_ws.rescue.METHODS`: 0 none, 1 in place, 2 retreat), or None.
        rescue: the rescue settings and costs (``RescueSettings.to_dict()`` plus
            ``retreat_plans``, ``retreat_time`` [s], ...), or None.
    """

    grid: Grid
    robot_name: str
    robot_digest: str
    m: int
    t_min: np.ndarray
    t_max: np.ndarray
    kinds: tuple[str, ...]
    masks: dict[str, np.ndarray]
    margins: dict[str, np.ndarray]
    releasable: np.ndarray | None
    min_tension: np.ndarray | None
    lp_points: int = 0
    method: str = "polygon"
    compute_time: float = 0.0
    tol: float = FEAS_TOL
    run_id: str = ""
    robot_toml: str = ""
    loads: dict[str, Any] | None = None
    orientation_set: dict[str, Any] | None = None
    rescue_time: np.ndarray | None = None
    rescue_method: np.ndarray | None = None
    rescue: dict[str, Any] | None = None

    def robot(self) -> Robot:
        """The robot of this result, rebuilt from :attr:`robot_toml` (no file needed).

        Raises:
            InputError: the result carries no robot (made by hand without one).
        """
        if not self.robot_toml:
            raise InputError("this result carries no robot (robot_toml is empty)")
        return robot_from_toml(self.robot_toml, source=f"<saved result {self.run_id}>")

    def margin_summary(self, kind: str = "sfw") -> dict[str, Any] | None:
        """Distribution of ``kind``'s margin [N] over its own points: ``n``, ``min``,
        ``q1``, ``median``, ``q3``, ``max``; None when margins were not kept."""
        if kind not in self.margins or kind not in self.masks:
            return None
        values = self.margins[kind][self.masks[kind]].astype(float)
        if values.size == 0:
            return {"n": 0, "min": None, "q1": None, "median": None, "q3": None, "max": None}
        q = np.quantile(values, [0.0, 0.25, 0.5, 0.75, 1.0])
        keys = ("min", "q1", "median", "q3", "max")
        return {"n": int(values.size), **{k: float(v) for k, v in zip(keys, q, strict=True)}}

    # --------------------------------------------------------------- queries
    def _check(self, kind: str) -> str:
        if kind not in self.masks:
            raise UnknownNameError("computed workspace kind", kind, self.kinds)
        return kind

    def mask(self, kind: str) -> np.ndarray:
        """Boolean array (nx, ny, nz) of the points in ``kind``."""
        return self.masks[self._check(kind)]

    def margin(self, kind: str) -> np.ndarray:
        """Float32 margin array (nx, ny, nz) [N] of ``kind`` (needs ``margins=True``)."""
        self._check(kind)
        if kind not in self.margins:
            raise InputError("margins were not kept; compute with margins=True")
        return self.margins[kind]

    def count(self, kind: str) -> int:
        """Number of points in ``kind`` (from the masks' own count when they keep one:
        the packed masks of an adaptive refinement)."""
        own = getattr(self.masks, "count", None)
        if own is not None:
            return own(self._check(kind))
        return int(np.count_nonzero(self.mask(kind)))

    def volume(self, kind: str) -> float:
        """Volume of ``kind``: count x step^3 [m^3]."""
        return self.count(kind) * self.grid.cell_volume

    def volume_bounds(self, kind: str) -> tuple[float, float]:
        """Discretisation bracket (lo, hi) [m^3] of the volume of ``kind`` inside the
        grid's box (the hull of its points): :func:`volume_bounds` of its mask."""
        return volume_bounds(self.mask(kind), self.grid.step)

    def volume_error(self, kind: str) -> float:
        """Half-width [m^3] of the discretisation error bar of :meth:`volume`: the
        bracket of :meth:`volume_bounds` lies within ``volume +- volume_error``."""
        lo, hi = self.volume_bounds(kind)
        v = self.volume(kind)
        return max(v - lo, hi - v)

    def fraction(self, kind: str) -> float:
        """Volume of ``kind`` relative to the SFW (NaN when the SFW is empty or absent);
        for the kinds that are not subsets of the SFW (:data:`GRID_FRACTION_KINDS`),
        relative to the grid."""
        if kind in GRID_FRACTION_KINDS:
            self.mask(kind)  # (an unknown or absent kind raises)
            return self.count(kind) / self.grid.n_points
        if "sfw" not in self.masks:
            raise InputError("fractions are relative to 'sfw', which was not computed")
        base = self.count("sfw")
        return self.count(kind) / base if base else math.nan

    def points(self, kind: str | None = None) -> np.ndarray:
        """Positions (K, 3) [m] of the points of ``kind`` (every grid point for None)."""
        if kind is None:
            return self.grid.positions()
        idx = np.flatnonzero(self.mask(kind))
        g = self.grid
        _, ny, nz = g.shape
        ix, rem = np.divmod(idx, ny * nz)
        iy, iz = np.divmod(rem, nz)
        return g.box_min + g.step * np.stack([ix, iy, iz], axis=1)

    def rescue_worst(self) -> np.ndarray:
        """float32 (nx, ny, nz) [s]: the largest rescue time over the cables at each point
        (inf outside the SFW and where some cable's hand cannot be freed).

        Raises:
            InputError: the result has no rescue-time map.
        """
        if self.rescue_time is None:
            raise InputError(
                "this workspace has no rescue-time map; compute it with --kinds ... "
                "rescue_time (cdpr_ws.rescue.compute_rescue_workspace)"
            )
        return self.rescue_time.max(axis=0)

    def rescue_volume(self, within: float) -> float:
        """Volume [m^3] of the SFW points where a hand caught on any cable is freed within
        ``within`` [s] (worst rescue time <= within): the design metric of issue 22 §7."""
        try:
            t = float(within)
        except (TypeError, ValueError) as err:
            raise InputError(f"within: expected a time [s], got {within!r}") from err
        if not t >= 0:
            raise InputError(f"within: must be a time >= 0 [s], got {within!r}")
        worst = self.rescue_worst()
        freed = np.isfinite(worst) & (worst <= t)  # a hand never freed is not within inf
        return int(np.count_nonzero(freed)) * self.grid.cell_volume

    def rescue_summary(self) -> dict[str, Any] | None:
        """JSON-ready summary of the rescue-time map, None without one: the SFW's point
        count ``n``, per cable (``"1".."m"``) and for the worst cable the quantiles p50 /
        p90 / max of the finite times [s], the points freed within 0.5 s and 1 s and
        those never freed; the volumes within 0.5 s and 1 s [m^3]; the settings."""
        if self.rescue_time is None or "sfw" not in self.masks:
            return None
        sfw = self.masks["sfw"]

        def stats(values: np.ndarray) -> dict[str, Any]:
            v = values[sfw].astype(float)
            fin = v[np.isfinite(v)]
            q = np.quantile(fin, [0.5, 0.9]) if fin.size else [None, None]
            return {
                "n": int(v.size),
                "p50": None if q[0] is None else float(q[0]),
                "p90": None if q[1] is None else float(q[1]),
                "max": float(fin.max()) if fin.size else None,
                "within_0.5s": int(np.count_nonzero(v <= 0.5)),
                "within_1s": int(np.count_nonzero(v <= 1.0)),
                "never": int(np.count_nonzero(~np.isfinite(v))),
            }

        methods = {}
        if self.rescue_method is not None:
            counts = np.bincount(self.rescue_method[:, sfw].reshape(-1), minlength=3)
            names = ("none", "in_place", "retreat")
            methods = {name: int(c) for name, c in zip(names, counts[:3], strict=True)}
        return {
            "n": int(np.count_nonzero(sfw)),
            "cables": {str(k + 1): stats(self.rescue_time[k]) for k in range(self.m)},
            "worst": stats(self.rescue_worst()),
            "volume_within_0.5s": self.rescue_volume(0.5),
            "volume_within_1s": self.rescue_volume(1.0),
            "pairs_by_method": methods,
            "settings": self.rescue,
        }

    def releasable_histogram(self) -> np.ndarray:
        """(m + 1,) int: SFW points by number of releasable cables 0..m (it sums to the
        SFW's point count; points outside the SFW are not counted)."""
        if self.releasable is None:
            raise InputError("the release map needs every rsfw_k; compute with kinds='all'")
        if "sfw" not in self.masks:
            raise InputError("the release histogram counts SFW points; compute 'sfw' too")
        inside = self.releasable[self.masks["sfw"]]
        return np.bincount(inside, minlength=self.m + 1)[: self.m + 1]

    def mesh(self, kind: str) -> Any:
        """Closed triangle surface of ``kind`` in world coordinates [m], by marching cubes.

        The mask is padded with empty points so the surface closes at the box faces;
        the iso-level 0.5 puts it halfway between points in and out of the set. An
        empty set gives an empty mesh. At a box face the surface lies half a step
        outside the box, unclipped: it bounds the cubes the points stand for, so its
        volume matches :meth:`volume` (docs/workspace.md, Results and files).
        """
        import trimesh
        from skimage.measure import marching_cubes

        mask = self.mask(kind)
        if not mask.any():
            return trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=int))
        padded = np.pad(mask, 1).astype(np.float32)
        step = self.grid.step
        verts, faces, _, _ = marching_cubes(padded, level=0.5, spacing=(step, step, step))
        verts += self.grid.box_min - step
        mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
        if _signed_volume(mesh.vertices, mesh.faces) < 0:
            mesh.invert()
        return mesh

    def volumes(self) -> dict[str, Any]:
        """``{"sfw", "pinv", "rsfw": {"1".."m"}, "release_safe"}`` [m^3], None if absent,
        plus each geometry kind computed (``interference_free``, ...)."""
        return self._shaped(self.volume)

    def counts(self) -> dict[str, Any]:
        """Same shape as :meth:`volumes`, in points."""
        return self._shaped(self.count)

    def fractions(self) -> dict[str, Any]:
        """Same shape as :meth:`volumes`, relative to the SFW (to the grid for
        :data:`GRID_FRACTION_KINDS`)."""
        if "sfw" not in self.masks:
            return self._shaped(
                lambda k: self.fraction(k) if k in GRID_FRACTION_KINDS else math.nan
            )
        return self._shaped(self.fraction)

    def _shaped(self, fun: Callable[[str], Any]) -> dict[str, Any]:
        def get(kind: str) -> Any:
            return fun(kind) if kind in self.masks else None

        return {
            "sfw": get("sfw"),
            "pinv": get("pinv"),
            "rsfw": {str(k): get(f"rsfw_{k}") for k in range(1, self.m + 1)},
            "release_safe": get("release_safe"),
            **{k: get(k) for k in (*GEOMETRY_KINDS, RESCUE_KIND) if k in self.masks},
        }

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the ``cdpr-ws workspace --json`` object."""
        hist = None
        if self.releasable is not None and "sfw" in self.masks:
            hist = self.releasable_histogram().tolist()
        return {
            "robot": self.robot_name,
            "step": self.grid.step,
            "poses": self.grid.n_points,
            "box": [
                float(v)
                for pair in zip(self.grid.box_min, self.grid.box_max, strict=True)
                for v in pair
            ],
            "orientation": self.grid.orientation.tolist(),
            "shape": list(self.grid.shape),
            "volumes": self.volumes(),
            "counts": self.counts(),
            "fractions": self.fractions(),
            "releasable_histogram": hist,
            "method": self.method,
            "lp_points": self.lp_points,
            "compute_time": self.compute_time,
            "tol": self.tol,
            "loads": self.loads,
            "orientation_set": self.orientation_set,
            "margin_summary": self.margin_summary("sfw"),
            "capacity_summary": self.margin_summary("capacity"),
            "rescue_summary": self.rescue_summary(),
        }

    # --------------------------------------------------------------- saving
    def save(self, folder: str | os.PathLike[str], *, meshes: bool = True) -> dict[str, Path]:
        """Write ``workspace.npz`` (grid, masks, margins, release map), one binary STL
        mesh per non-empty kind (``mesh_<kind>.stl``), then ``summary.json``.

        Every file is first written completely to a temporary name in ``folder``; only
        then are they all renamed into place, ``summary.json`` (which carries the npz's
        ``run_id``) last, and the ``mesh_*.stl`` of an earlier run that the new summary
        does not list are removed. An interruption before the renames (Ctrl-C while
        the meshes are built) leaves the previous result intact. Returns {name: path}.

        Raises:
            DataFileError: the folder cannot be created or written (names the path).
        """
        out = Path(folder)
        try:
            return self._save(out, meshes)
        except OSError as err:
            where = "" if err.filename in (None, str(out)) else f" ({err.filename})"
            raise DataFileError(
                f"{out}: cannot save the workspace: {err.strerror or err}{where}"
            ) from err

    def _save(self, out: Path, meshes: bool) -> dict[str, Path]:
        out.mkdir(parents=True, exist_ok=True)
        written: dict[str, Path] = {}
        arrays: dict[str, np.ndarray] = {
            "format": np.array("cdpr_ws.workspace"),
            "version": np.array(FORMAT_VERSION),
            "run_id": np.array(self.run_id),
            "robot_name": np.array(self.robot_name),
            "robot_digest": np.array(self.robot_digest),
            "m": np.array(self.m),
            "t_min": np.asarray(self.t_min, dtype=float),
            "t_max": np.asarray(self.t_max, dtype=float),
            "box_min": self.grid.box_min,
            "box_max": self.grid.box_max,
            "step": np.array(self.grid.step),
            "orientation": self.grid.orientation,
            "shape": np.array(self.grid.shape),
            "kinds": np.array(self.kinds, dtype=str),
            "tol": np.array(self.tol),
            "method": np.array(self.method),
            "lp_points": np.array(self.lp_points),
            "compute_time": np.array(self.compute_time),
            "robot_toml": np.array(self.robot_toml),
            "loads_json": np.array(json.dumps(self.loads)),
            "orientation_set_json": np.array(json.dumps(self.orientation_set)),
        }
        for kind in self.kinds:
            arrays[f"mask_{kind}"] = self.masks[kind]
            if kind in self.margins:
                arrays[f"margin_{kind}"] = self.margins[kind]
        if self.releasable is not None:
            arrays["releasable"] = self.releasable
        if self.min_tension is not None:
            arrays["min_tension"] = self.min_tension
        if self.rescue_time is not None:
            arrays["rescue_time"] = self.rescue_time
            if self.rescue_method is not None:
                arrays["rescue_method"] = self.rescue_method
            arrays["rescue_json"] = np.array(cdpr_io.dumps_json(self.rescue))
        # every file is written completely to a temporary name first; the group then
        # renames them into place, summary.json last (a crash between two renames leaves
        # run_ids that differ, which load_workspace reports)
        mesh_files: dict[str, str] = {}
        with cdpr_io.AtomicGroup() as group:
            with group.open(out / NPZ_NAME, "wb") as f:
                _write_npz(f, arrays)
            written["npz"] = out / NPZ_NAME
            if meshes:
                for kind in self.kinds:
                    if not self.masks[kind].any():
                        continue
                    data = self.mesh(kind).export(file_type="stl")
                    name = f"mesh_{kind}.stl"
                    with group.open(out / name, "wb") as f:
                        f.write(data)
                    written[f"mesh_{kind}"] = out / name
                    mesh_files[kind] = name
            with group.open(out / SUMMARY_NAME, "w") as f:
                f.write(self._summary_text(mesh_files))
            written["summary"] = out / SUMMARY_NAME
        for stale in out.glob("mesh_*.stl"):  # meshes of an earlier run
            if stale.name not in mesh_files.values():
                stale.unlink(missing_ok=True)
        return written

    def _summary_text(self, mesh_files: dict[str, str]) -> str:
        summary = self.summary()
        summary.update(
            {
                "format": "cdpr_ws.workspace",
                "version": FORMAT_VERSION,
                "run_id": self.run_id,
                "robot_digest": self.robot_digest,
                "robot_toml": self.robot_toml,
                "kinds": list(self.kinds),
                "tol": self.tol,
                "files": {"npz": NPZ_NAME, "meshes": mesh_files},
            }
        )
        return cdpr_io.dumps_json(summary, indent=2)


def _neighbourhood(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(any, all): whether any / every point of each point's 3 x 3 x 3 block of grid
    neighbours (itself included, points beyond the grid left out) is in ``mask``; for
    an unsigned code array, the same bit by bit (OR and AND of the block's codes).
    Separable: a 3-point OR (AND) along each axis in turn, each into a new array."""
    near = every = mask
    for axis in range(3):
        if mask.shape[axis] < 2:
            continue
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        lo, hi = tuple(lo), tuple(hi)
        out = []
        for arr, op in ((near, np.bitwise_or), (every, np.bitwise_and)):
            shifted = arr.copy()
            op(shifted[lo], arr[hi], out=shifted[lo])
            op(shifted[hi], arr[lo], out=shifted[hi])
            out.append(shifted)
        near, every = out
    if near is mask:  # no axis of 2 points or more: still new arrays
        near, every = mask.copy(), mask.copy()
    return near, every


def _weighted(mask: np.ndarray) -> float:
    """Sum over the points of ``mask`` (nx, ny, nz) of the part of their cube inside
    the hull of the grid's points, in cubes: the product over the axes of 1/2 at an
    axis's two end points and 1 between (an axis of one point: 1, a slab one step
    thick)."""

    def fold(arr: np.ndarray, axis: int) -> np.ndarray:
        n = arr.shape[axis]
        total = arr.sum(axis=axis, dtype=np.float64)
        if n > 1:
            total -= 0.5 * np.take(arr, [0, n - 1], axis=axis).sum(axis=axis, dtype=np.float64)
        return total

    return float(fold(fold(fold(mask, 2), 1), 0))


def boundary_points(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inner, outer): the points of ``mask`` with a point out of it in their 3 x 3 x 3
    block of grid neighbours, and the points out of it with one in it."""
    near_in, all_in = _neighbourhood(mask)
    return mask & ~all_in, near_in & ~mask


_HIST_SOURCE = r"""
#include <stdint.h>
#include <stddef.h>

/* The histograms of code_volumes_with_bounds in one sweep of a code grid (nx, ny, nz),
   C order: hist (3, 4, nbins) int64, zeroed by the caller: [0] the codes, [1] codes &
   ~every, [2] near & ~codes, where near / every are the OR / AND of the codes of the
   3 x 3 x 3 block of grid neighbours (points beyond the grid left out); the second
   index is the number of axes of 2 points or more at whose end the point lies. The
   block is separable: per x-plane, a 3-point OR / AND along z then y (into a ring of 3
   planes), then along x while counting. work: 8 * ny * nz uint16. With a table
   (n_src entries), the grid holds source codes, each standing for table[code], and
   src_hist (n_src) counts the source codes. Returns 0, or -1 when a code is >= nbins
   (or a source code >= n_src). */
#define MAP(v) (table ? table[v] : (v))
int cdpr_code_hist(long nx, long ny, long nz, const uint16_t *codes, long nbins,
                   int64_t *hist, uint16_t *work, const uint16_t *table, long n_src,
                   int64_t *src_hist) {
    const size_t plane = (size_t)ny * nz;
    uint16_t *zo = work, *za = work + plane;
    uint16_t *bo[3] = {work + 2 * plane, work + 3 * plane, work + 4 * plane};
    uint16_t *ba[3] = {work + 5 * plane, work + 6 * plane, work + 7 * plane};
    for (long x = 0; x <= nx; x++) {
        if (x < nx) { /* B(x): the z then y pass of plane x, into ring slot x % 3 */
            const uint16_t *c = codes + (size_t)x * plane;
            for (long y = 0; y < ny; y++) {
                const uint16_t *r = c + (size_t)y * nz;
                uint16_t *o = zo + (size_t)y * nz, *a = za + (size_t)y * nz;
                for (long z = 0; z < nz; z++) {
                    if (table && r[z] >= n_src) return -1;
                    uint16_t vo = MAP(r[z]), va = vo;
                    if (z > 0) { vo |= MAP(r[z - 1]); va &= MAP(r[z - 1]); }
                    if (z + 1 < nz) { vo |= MAP(r[z + 1]); va &= MAP(r[z + 1]); }
                    o[z] = vo;
                    a[z] = va;
                }
            }
            uint16_t *o = bo[x % 3], *a = ba[x % 3];
            for (long y = 0; y < ny; y++)
                for (long z = 0; z < nz; z++) {
                    const size_t i = (size_t)y * nz + z;
                    uint16_t vo = zo[i], va = za[i];
                    if (y > 0) { vo |= zo[i - nz]; va &= za[i - nz]; }
                    if (y + 1 < ny) { vo |= zo[i + nz]; va &= za[i + nz]; }
                    o[i] = vo;
                    a[i] = va;
                }
        }
        if (x == 0) continue;
        const long p = x - 1; /* plane p is complete: count it */
        const uint16_t *c = codes + (size_t)p * plane;
        const uint16_t *o0 = bo[p % 3], *a0 = ba[p % 3];
        const uint16_t *om = p > 0 ? bo[(p - 1) % 3] : NULL;
        const uint16_t *am = p > 0 ? ba[(p - 1) % 3] : NULL;
        const uint16_t *op = p + 1 < nx ? bo[(p + 1) % 3] : NULL;
        const uint16_t *ap = p + 1 < nx ? ba[(p + 1) % 3] : NULL;
        const int ex = nx > 1 && (p == 0 || p == nx - 1);
        for (long y = 0; y < ny; y++) {
            const int ey = ny > 1 && (y == 0 || y == ny - 1);
            for (long z = 0; z < nz; z++) {
                const int ez = nz > 1 && (z == 0 || z == nz - 1);
                const size_t i = (size_t)y * nz + z;
                uint16_t near = o0[i], every = a0[i];
                if (om) { near |= om[i]; every &= am[i]; }
                if (op) { near |= op[i]; every &= ap[i]; }
                if (src_hist) src_hist[c[i]] += 1;
                const uint16_t code = MAP(c[i]);
                if (code >= nbins) return -1;
                const long cls = ex + ey + ez;
                hist[(0 * 4 + cls) * nbins + code] += 1;
                hist[(1 * 4 + cls) * nbins + (uint16_t)(code & ~every)] += 1;
                hist[(2 * 4 + cls) * nbins + (uint16_t)(near & ~code)] += 1;
            }
        }
    }
    return 0;
}
"""

_HIST_LOCK = threading.Lock()
_HIST_STATE: dict[str, Any] = {}
CODE_HIST_KERNEL = True
"""Count the brackets' histograms with the compiled sweep (False: numpy, the reference;
also the fallback when there is no C compiler)."""


def _code_hist_kernel() -> Any:
    """The compiled ``cdpr_code_hist`` (built and cached on first use), or None."""
    with _HIST_LOCK:
        if "fun" not in _HIST_STATE:
            fun = None
            path = compile_c_source(_HIST_SOURCE, "code_hist", ("-O2",))
            if path is not None:
                try:
                    fun = ctypes.CDLL(str(path)).cdpr_code_hist
                    c_long, vp = ctypes.c_long, ctypes.c_void_p
                    fun.argtypes = [c_long, c_long, c_long, vp, c_long, vp, vp, vp, c_long, vp]
                    fun.restype = ctypes.c_int
                except OSError:
                    fun = None
            _HIST_STATE["fun"] = fun
        return _HIST_STATE["fun"]


def _code_histograms(
    codes: np.ndarray, n: int, table: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(3, 4, 2^n) int64 counts of the codes, of codes & ~every and of near & ~codes
    (:func:`_neighbourhood`), by the number of the grid's ends the point lies on, in one
    compiled sweep; with a ``table`` (uint16), of ``table[codes]`` (looked up on the
    way, the mapped grid never made), and then also the histogram of the source
    ``codes`` themselves (len(table),); None without the kernel (or for codes that are
    not uint16)."""
    fun = _code_hist_kernel() if CODE_HIST_KERNEL else None
    if table is not None and codes.dtype == np.uint8:
        codes = codes.astype(np.uint16)  # source codes of up to 8 sets
    if fun is None or codes.dtype != np.uint16:
        return None
    codes = np.ascontiguousarray(codes)
    nx, ny, nz = codes.shape
    hist = np.zeros((3, 4, 1 << n), dtype=np.int64)
    work = np.empty(8 * ny * nz, dtype=np.uint16)
    src = None
    if table is not None:
        table = np.ascontiguousarray(table, dtype=np.uint16)
        src = np.zeros(len(table), dtype=np.int64)
    status = fun(nx, ny, nz, codes.ctypes.data, 1 << n, hist.ctypes.data, work.ctypes.data,
                 None if table is None else table.ctypes.data, 0 if table is None else len(table),
                 None if src is None else src.ctypes.data)  # fmt: skip
    if status != 0:
        raise InputError(f"a code has a bit beyond the {n} sets (or beyond its table)")
    return hist, src


def volumes_with_bounds(
    masks: dict[str, np.ndarray], step: float
) -> dict[str, tuple[float, float, float]]:
    """{name: (volume, lo, hi)} [m^3] of several masks of one grid: the count x step^3
    and :func:`volume_bounds`, computed on the masks packed one bit each
    (:func:`code_volumes_with_bounds`)."""
    names = list(masks)
    if not names:
        return {}
    shape = np.shape(masks[names[0]])
    if len(names) > 16 or len(shape) != 3:
        return {
            k: (np.count_nonzero(m) * step**3, *volume_bounds(m, step)) for k, m in masks.items()
        }
    codes = np.zeros(shape, dtype=np.uint16)
    for q, k in enumerate(names):
        codes |= np.asarray(masks[k], dtype=np.uint16) << np.uint16(q)
    return code_volumes_with_bounds(codes, names, step)


def _bincount(codes: np.ndarray, n: int) -> np.ndarray:
    """(n,) int64 histogram of unsigned codes (bincount takes intp: in slices)."""
    flat = codes.reshape(-1)
    out = np.zeros(n, dtype=np.int64)
    for s in range(0, flat.size, 1 << 22):
        out += np.bincount(flat[s : s + (1 << 22)], minlength=n)[:n]
    return out


def code_volumes_with_bounds(
    codes: np.ndarray,
    names: list[str],
    step: float,
    *,
    table: np.ndarray | None = None,
    source_hist: np.ndarray | None = None,
) -> dict[str, tuple[float, float, float]]:
    """:func:`volumes_with_bounds` of masks packed one bit each: ``codes`` (nx, ny, nz)
    unsigned, bit q set where the point is in the set ``names[q]`` (up to 16 sets).
    The three histograms (the codes, the inner and the outer boundary points, each by
    the number of the grid's ends the point lies on) are counted in one compiled sweep
    of the grid (:func:`_code_histograms`), or, without a C compiler, by one numpy
    neighbourhood pass and histograms of the codes and of the grid's end slabs.

    With a ``table`` (uint16, one entry per source code), ``codes`` hold source codes
    that stand for ``table[codes]`` (the mapped grid is never made when compiled); then
    ``source_hist`` (len(table),) int64, when given, receives the histogram of the
    source codes.

    The bracket weighs each point by the part of its cube inside the hull of the grid
    (:func:`_weighted`): the product over the axes of 1/2 at an axis's two ends and 1
    between, which is 1 - 1/2 per axis the point ends, + 1/4 per pair of them, - 1/8
    for all three. So (numpy) a weighted histogram is the plain histogram of every point, less
    half those of each axis's two end slabs, plus a quarter those of their edges, less
    an eighth that of the corners: integer counts times powers of 2, exact in floating
    point, so equal to the histogram with a weight per point that it replaces."""
    codes = np.asarray(codes)
    n = len(names)
    if n > 16 or codes.ndim != 3:
        raise InputError(f"at most 16 sets on a 3-D grid, got {n} on shape {codes.shape}")
    values = np.arange(1 << n)
    cell = float(step) ** 3

    def per_bit(h: np.ndarray) -> np.ndarray:
        return np.array([h[(values >> q) & 1 == 1].sum() for q in range(n)])

    def result(count, inside, inner, outer) -> dict[str, tuple[float, float, float]]:
        return {
            k: (
                float(count[q]) * cell,
                float(inside[q] - inner[q]) * cell if count[q] else 0.0,
                float(inside[q] + outer[q]) * cell if count[q] else 0.0,
            )
            for q, k in enumerate(names)
        }

    found = _code_histograms(codes, n, table)
    if found is None:
        if table is not None:
            if source_hist is not None:
                source_hist[:] = _bincount(codes, len(table))
            codes = np.asarray(table, dtype=np.uint16)[codes]
    else:
        hists, src = found
        if source_hist is not None and src is not None:
            source_hist[:] = src
        # by ends: weights 1, 1/2, 1/4, 1/8 (exact)

        def ends_weighted(h: np.ndarray) -> np.ndarray:
            return h[0] + 0.5 * h[1] + 0.25 * h[2] + 0.125 * h[3]

        count = per_bit(hists[0].sum(axis=0))
        inside, inner, outer = (per_bit(ends_weighted(h)) for h in hists)
        return result(count, inside, inner, outer)
    near, every = _neighbourhood(codes)
    ends = [a for a in range(3) if codes.shape[a] > 1]

    def hist(arr: np.ndarray) -> np.ndarray:
        return np.bincount(arr.reshape(-1), minlength=len(values))[: len(values)]

    def weighted(arr: np.ndarray) -> np.ndarray:
        out = hist(arr).astype(np.float64)
        for r, sign in ((1, -0.5), (2, 0.25), (3, -0.125)):
            for axes in itertools.combinations(ends, r):
                part = arr
                for a in axes:
                    part = np.take(part, [0, part.shape[a] - 1], axis=a)
                out += sign * hist(part)
        return out

    count = per_bit(hist(codes))
    inside = per_bit(weighted(codes))
    inner = per_bit(weighted(codes & ~every))
    outer = per_bit(weighted(near & ~codes))
    return result(count, inside, inner, outer)


def volume_bounds(mask: np.ndarray, step: float) -> tuple[float, float]:
    """Bracket (lo, hi) [m^3] of the true volume, inside the hull of the grid's points,
    of the set that a grid mask (nx, ny, nz) samples (docs/design.md, "Error bars").

    Each point stands for its cube (side ``step``, centred on it, clipped to the hull).
    A point is a *boundary* point when its 3 x 3 x 3 block of neighbours holds a point of
    the other class (:func:`boundary_points`). The true set fills the cube of every
    in-point that is not a boundary point and misses the cube of every out-point that
    is not one, **provided the grid resolves the set**: its boundary crosses no cube
    without a point of the other class in the cube's block (true for a half-space at any
    step, for a ball whose radius is many steps; false for a feature thinner than a
    step, which no grid test can see). Then::

        lo = step^3 * (the in-points' cube parts, the inner boundary points left out)
        hi = step^3 * (the in-points' and the outer boundary points' cube parts)

    The reported volume, count x step^3, counts the points on the box's faces as whole
    cubes; the bracket counts only their part inside the box, so it is a bracket of the
    set inside the box, the same whatever the step.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 3:
        raise InputError(f"a mask must be 3-D (nx, ny, nz), got shape {mask.shape}")
    if not mask.any():
        return 0.0, 0.0
    inner, outer = boundary_points(mask)
    cell = float(step) ** 3
    inside = _weighted(mask)
    return (inside - _weighted(inner)) * cell, (inside + _weighted(outer)) * cell


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle surface [m^3], positive when its faces wind
    counter-clockwise seen from outside (the divergence theorem: sum of the
    tetrahedra (0, a, b, c) / 6). One vectorised pass; ``Trimesh.volume`` computes every
    mass property and took 40 % of a 0.02 m mesh."""
    a, b, c = (vertices[faces[:, q]] for q in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c))) / 6.0


def _write_npz(f: Any, arrays: dict[str, np.ndarray]) -> None:
    """An npz archive of ``arrays`` (``np.load`` reads it as any npz) into the binary
    file ``f``: the float32 margins stored as they are, everything else deflated.

    zlib shrinks float32 margins by 5-8 % only (their low mantissa bits are noise) at
    about 40x the time of a plain copy: at 0.02 m it was most of a 17-48 s save. Masks,
    the releasable count and ``min_tension`` (mostly 0 and NaN) shrink 3-100x, at level
    1 (nearly the size of the default level 6, 20 % faster).
    """
    import zipfile

    with zipfile.ZipFile(
        f, mode="w", compression=zipfile.ZIP_DEFLATED, compresslevel=1, allowZip64=True
    ) as zf:
        for key, value in arrays.items():
            name: str | zipfile.ZipInfo = f"{key}.npy"
            if key.startswith("margin_"):
                name = zipfile.ZipInfo(str(name), date_time=time.localtime()[:6])
                name.compress_type = zipfile.ZIP_STORED
            with zf.open(name, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


# ---------------------------------------------------------------------- loading
def _fail(path: Path, message: str) -> DataFileError:
    return DataFileError(f"{path}: {message}")


def load_workspace(folder: str | os.PathLike[str]) -> WorkspaceResult:
    """Load a result written by :meth:`WorkspaceResult.save`.

    Raises:
        DataFileError: a file is missing, unreadable or inconsistent; the message names
            the file and the entry.
    """
    out = Path(folder)
    npz_path = out / NPZ_NAME
    json_path = out / SUMMARY_NAME
    for p in (npz_path, json_path):
        if not p.is_file():
            raise _fail(p, "missing (not a saved workspace folder?)")
    try:
        summary = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise _fail(json_path, f"not valid JSON: {err}") from err
    if not isinstance(summary, dict):
        raise _fail(json_path, "expected a JSON object")
    if not zipfile.is_zipfile(npz_path):  # np.load would try it as a pickle and say so
        raise _fail(npz_path, "not an npz archive (not a zip file): damaged, or another file")
    try:
        with np.load(npz_path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except ValueError as err:
        if "pickle" not in str(err):
            raise _fail(npz_path, f"not a readable npz file: {err}") from err
        raise _fail(
            npz_path, "holds an object (pickled) array; a saved workspace has plain arrays only"
        ) from err
    except Exception as err:  # zipfile, zlib, OSError: all mean "corrupt"
        raise _fail(npz_path, f"not a readable npz file: {err}") from err

    def get(key: str, kind: str = "", shape: tuple[int, ...] | None = None) -> np.ndarray:
        if key not in data:
            raise _fail(npz_path, f"entry '{key}' is missing")
        arr = data[key]
        if kind and arr.dtype.kind not in kind:
            raise _fail(npz_path, f"entry '{key}' has dtype {arr.dtype}, expected kind {kind!r}")
        if shape is not None and arr.shape != shape:
            raise _fail(npz_path, f"entry '{key}' has shape {arr.shape}, expected {shape}")
        return arr

    if str(get("format", "U", ())) != "cdpr_ws.workspace":
        raise _fail(npz_path, "entry 'format' is not 'cdpr_ws.workspace'")
    version = int(get("version", "iu", ()))
    if version != FORMAT_VERSION:
        raise _fail(npz_path, f"format version {version}, this cdpr_ws reads {FORMAT_VERSION}")
    run_id = str(get("run_id", "U", ()))
    if summary.get("run_id") != run_id:
        raise _fail(
            json_path,
            f"run_id {summary.get('run_id')!r} does not match {NPZ_NAME} ({run_id!r}); "
            "the folder mixes two runs (interrupted save?)",
        )
    m = int(get("m", "iu", ()))
    t_min = get("t_min", "f")
    if t_min.ndim != 1 or not 1 <= m == t_min.shape[0]:
        raise _fail(npz_path, f"entry 'm' = {m} does not match 't_min' of shape {t_min.shape}")
    try:
        grid = Grid(
            get("box_min", "f", (3,)),
            get("box_max", "f", (3,)),
            float(get("step", "f", ())),
            get("orientation", "f", (3,)),
        )
    except InputError as err:
        raise _fail(npz_path, f"invalid grid: {err}") from err
    shape = tuple(int(v) for v in get("shape", "iu", (3,)))
    if shape != grid.shape:
        raise _fail(npz_path, f"entry 'shape' {shape} does not match the box and step {grid.shape}")
    kinds_arr = get("kinds", "U")
    if kinds_arr.ndim != 1:
        raise _fail(npz_path, f"entry 'kinds' has shape {kinds_arr.shape}, expected a list")
    kinds = tuple(str(k) for k in kinds_arr)
    try:
        canonical = expand_kinds(kinds, m) if kinds else ()
    except UnknownNameError as err:
        raise _fail(npz_path, f"entry 'kinds': {err}") from err
    if canonical != kinds:
        raise _fail(npz_path, f"entry 'kinds' is not a canonical kind list: {list(kinds)}")
    masks = {k: get(f"mask_{k}", "b", shape) for k in kinds}
    margins = {k: data[f"margin_{k}"] for k in kinds if f"margin_{k}" in data}
    for k in margins:
        get(f"margin_{k}", "f", shape)
    releasable = get("releasable", "u", shape) if "releasable" in data else None
    if releasable is not None and int(releasable.max(initial=0)) > m:
        raise _fail(npz_path, f"entry 'releasable' exceeds m = {m}")
    min_tension = get("min_tension", "f", (m, *shape)) if "min_tension" in data else None
    rescue_time = get("rescue_time", "f", (m, *shape)) if "rescue_time" in data else None
    if (rescue_time is None) != (RESCUE_KIND not in kinds):
        raise _fail(npz_path, "entry 'rescue_time' and the kind 'rescue_time' go together")
    rescue_method = get("rescue_method", "u", (m, *shape)) if "rescue_method" in data else None
    if rescue_method is not None and int(rescue_method.max(initial=0)) > 2:
        raise _fail(npz_path, "entry 'rescue_method' holds a code above 2")
    # optional entries (results saved before they existed have none)
    robot_toml = str(get("robot_toml", "U", ())) if "robot_toml" in data else ""
    extra: dict[str, Any] = {}
    for key in ("loads", "orientation_set", "rescue"):
        if f"{key}_json" in data:
            try:
                extra[key] = json.loads(str(get(f"{key}_json", "U", ())))
            except json.JSONDecodeError as err:
                raise _fail(npz_path, f"entry '{key}_json' is not JSON: {err}") from err
    return WorkspaceResult(
        grid=grid,
        robot_name=str(get("robot_name", "U", ())),
        robot_digest=str(get("robot_digest", "U", ())),
        m=m,
        t_min=t_min,
        t_max=get("t_max", "f", (m,)),
        kinds=kinds,
        masks=masks,
        margins=margins,
        releasable=releasable,
        min_tension=min_tension,
        lp_points=int(get("lp_points", "iu", ())),
        method=str(get("method", "U", ())),
        compute_time=float(get("compute_time", "f", ())),
        tol=float(get("tol", "f", ())),
        run_id=run_id,
        robot_toml=robot_toml,
        rescue_time=rescue_time,
        rescue_method=rescue_method,
        **extra,
    )


# ---------------------------------------------------------------------- computing
def _default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def compute_workspace(
    robot: Robot,
    grid: Grid,
    kinds: Iterable[str] | str | None = None,
    *,
    margins: bool = True,
    release_map: bool = True,
    method: str = "auto",
    tol: float = FEAS_TOL,
    progress: Callable[[float], object] | None = None,
    progress_bar: bool = False,
    workers: int | None = None,
    codegen: bool = True,
    loads: LoadSet | None = None,
    orientations: OrientationSet | None = None,
) -> WorkspaceResult:
    """Classify every point of ``grid`` under gravity (w_ext = w_g, centre-of-mass offset
    included) and a load set, at one orientation or every orientation of a set.

    Args:
        robot: the robot.
        grid: the points (see :class:`Grid`).
        kinds: which sets to keep: ``"all"`` (default), or any of ``sfw``, ``pinv``,
            ``rsfw`` (every cable), ``rsfw_<k>`` (k = 1..m), ``release_safe``.
        margins: keep the per-point margins [N] (float32; 4 bytes per point and kind).
        release_map: keep the per-point releasable count and ``min_tension`` (needs
            every rsfw_k; ignored otherwise).
        method: ``auto`` (exact polygon closed forms for m = 8, else LP), ``polygon``
            or ``lp`` (scipy HiGHS per point: slow).
        tol: feasibility tolerance [N].
        progress: called with the fraction done (0..1) after each chunk, from the
            calling thread; raise from it to cancel (the exception propagates, and
            running LP chunks stop before their next LP).
        progress_bar: show a tqdm bar on stderr (only when stderr is a terminal).
        workers: threads (default: up to 2); work is split in chunks of
            :func:`closed_form_chunk` points (``LP_POSES_PER_CHUNK`` on the LP path), so
            memory stays bounded. The LP path solves only the LPs of the requested
            kinds.
        codegen: evaluate the model through generated C code.
        loads: the load set every point must hold (every kind uses all its vertices);
            None: the robot's ``[loads]`` (gravity alone without one), ``LoadSet()``:
            gravity alone.
        orientations: an orientation set; a point is kept when it is feasible at every
            sampled orientation (the grid's own orientation is then not used). None:
            the grid's orientation.

    Returns:
        A :class:`WorkspaceResult`.
    """
    t0 = time.perf_counter()
    loads = robot.loads if loads is None else loads
    rpys = grid.orientation[None] if orientations is None else orientations.orientations()
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol >= 0):
        raise InputError(f"tol must be a finite number >= 0 [N], got {tol!r}")
    m = robot.m
    names = expand_kinds(kinds, m)
    if RESCUE_KIND in names:
        raise InputError(
            "the rescue_time kind needs the retreat planner: compute it with "
            "cdpr_ws.rescue.compute_rescue_workspace (cdpr-ws workspace --kinds ... "
            "rescue_time)"
        )
    workers = _default_workers() if workers is None else int(workers)
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    release = release_map and all(f"rsfw_{k}" in names for k in range(1, m + 1))
    arrays = _WorkspaceArrays(names, m, grid.n_points, margins=margins, release_map=release)
    lp_path = method == "lp" or m not in (6, 8)
    chunk = LP_POSES_PER_CHUNK if lp_path else closed_form_chunk()
    cancel = threading.Event()
    # release_safe needs every rsfw margin, whether or not the rsfw_k are kept
    lp_cols = list(range(m)) if "release_safe" in names else arrays.rsfw_cols

    def work(start: int) -> tuple[int, int, str]:
        """Classify the chunk from ``start``: (points, LP points, method)."""
        stop = min(start + chunk, grid.n_points)
        statics: list | None = [] if "capacity" in names and m == 8 else None
        positions = grid.positions(start, stop)
        res = classify_set(
            robot,
            positions,
            orientations=rpys,
            loads=loads,
            codegen=codegen,
            method=method,
            release_map=release,
            tol=tol,
            sfw="sfw" in names or any(k in names for k in GEOMETRY_KINDS[1:]),
            rsfw=lp_cols,
            cancel=cancel,
            statics=statics,
        )
        extra = _geometry_values(robot, positions, rpys, loads, names, res, statics)
        arrays.store(slice(start, stop), res, tol, extra)
        return stop - start, int(np.count_nonzero(res.lp)), res.method

    bar = _progress_bar(robot, grid.n_points) if progress_bar else None
    tally = _Tally(bar, progress, grid.n_points)
    try:
        if progress is not None:
            progress(0.0)
        _run_chunks(work, range(0, grid.n_points, chunk), workers, cancel, tally.add)
    finally:
        if bar is not None:
            bar.close()
    return arrays.result(
        grid,
        robot,
        lp_points=tally.lp_points,
        method=tally.method(),
        compute_time=time.perf_counter() - t0,
        tol=tol,
        loads=None if loads is None or loads.empty else loads.describe(),
        orientation_set=None if orientations is None else orientations.to_dict(),
    )


def _geometry_values(
    robot: Robot,
    positions: np.ndarray,
    rpys: np.ndarray,
    loads: LoadSet | None,
    names: tuple[str, ...],
    res: Any,
    statics: list | None = None,
) -> dict[str, np.ndarray]:
    """Margin-like values of the :data:`GEOMETRY_KINDS` asked for, at ``positions``
    (n, 3) and every orientation of ``rpys`` (o, 3): a point must pass at every
    orientation (and, for ``capacity``, every load vertex; the least margin is kept).
    ``interference_free``: 0 where free, -inf where not; ``sfw_interference_free``: the
    SFW margin where free; ``capacity``: the capacity margin [N] (negative outside the
    SFW). ``statics``: the classification's decomposed statics per orientation
    (:func:`~cdpr_ws.feasibility.classify_set`), reused by the capacity margin (m = 8)
    instead of a second model evaluation."""
    out: dict[str, np.ndarray] = {}
    n = positions.shape[0]
    want_free = "interference_free" in names or "sfw_interference_free" in names
    free = np.ones(n, dtype=bool)
    capacity = np.full(n, np.inf)
    for j, rpy in enumerate(np.atleast_2d(rpys)):
        poses = np.hstack([positions, np.broadcast_to(rpy, (n, 3))])
        if want_free:
            free &= interference_free(robot, poses)
        if "capacity" not in names:
            continue
        if statics:
            W, w, tau_p, nb, ok = statics[j]
            ws, taus = (w, tau_p) if w.ndim == 3 else (w[None], tau_p[None])
            scale = default_length_scale(robot)
            for w_v, tau_v in zip(ws, taus, strict=True):
                cap = capacity_decomposed(
                    W, w_v, tau_v, nb, ok, robot.t_min, robot.t_max, length_scale=scale
                )
                capacity = np.minimum(capacity, cap.margin)
        else:
            vertices = [None] if loads is None or loads.empty else loads.vertices(robot, rpy)
            for w in vertices:
                capacity = np.minimum(capacity, capacity_margin(robot, poses, w).margin)
    if "interference_free" in names:
        out["interference_free"] = np.where(free, 0.0, -np.inf)
    if "sfw_interference_free" in names:
        out["sfw_interference_free"] = np.where(free, res.margin_sfw, -np.inf)
    if "capacity" in names:
        out["capacity"] = capacity
    return out


class _WorkspaceArrays:
    """The flat per-point outputs of :func:`compute_workspace`, filled chunk by chunk."""

    def __init__(
        self, names: tuple[str, ...], m: int, total: int, *, margins: bool, release_map: bool
    ) -> None:
        self.names = names
        self.m = m
        self.masks = {k: np.zeros(total, dtype=bool) for k in names}
        self.keep_margins = margins
        self.kept = {k: np.empty(total, dtype=np.float32) for k in names} if margins else {}
        self.releasable = np.zeros(total, dtype=np.uint8) if release_map else None
        self.min_t = np.empty((m, total), dtype=np.float32) if release_map else None
        self.rsfw_cols = [k - 1 for k in range(1, m + 1) if f"rsfw_{k}" in names]

    def store(self, sl: slice, res: Any, tol: float, extra: dict | None = None) -> None:
        """The classification ``res`` of the points ``sl``: masks (margin >= -tol),
        margins [N], releasable counts and minimum tensions [N]; ``extra``: the values
        of the geometry kinds (:func:`_geometry_values`)."""
        values = {"sfw": res.margin_sfw, "pinv": res.margin_pinv, **(extra or {})}
        for k in self.rsfw_cols:
            values[f"rsfw_{k + 1}"] = res.margin_rsfw[:, k]
        if "release_safe" in self.names:
            values["release_safe"] = res.margin_rsfw.min(axis=1)
        for k in self.names:
            self.masks[k][sl] = values[k] >= -tol
            if self.keep_margins:
                # interference_free is a mask without a margin in N
                self.kept[k][sl] = np.nan if k == "interference_free" else values[k]
        if self.releasable is not None:
            self.releasable[sl] = res.releasable_count
        if self.min_t is not None and res.min_tension is not None:
            self.min_t[:, sl] = res.min_tension.T

    def result(self, grid: Grid, robot: Robot, **fields: Any) -> WorkspaceResult:
        """The :class:`WorkspaceResult`, arrays shaped as the grid."""
        shape = grid.shape
        m = self.m
        return WorkspaceResult(
            grid=grid,
            robot_name=robot.name,
            robot_digest=robot.digest(),
            m=m,
            t_min=np.array(robot.t_min, dtype=float),
            t_max=np.array(robot.t_max, dtype=float),
            kinds=self.names,
            masks={k: v.reshape(shape) for k, v in self.masks.items()},
            margins={k: v.reshape(shape) for k, v in self.kept.items()},
            releasable=None if self.releasable is None else self.releasable.reshape(shape),
            min_tension=None if self.min_t is None else self.min_t.reshape(m, *shape),
            run_id=uuid.uuid4().hex,
            robot_toml=robot.to_toml(),
            **fields,
        )


def _run_chunks(
    work: Callable[[int], tuple[int, int, str]],
    starts: range,
    workers: int,
    cancel: threading.Event,
    consume: Callable[[tuple[int, int, str]], object],
) -> None:
    """``consume(work(start))`` for every chunk start, in order, ``consume`` always in
    this thread: ``work`` runs here too, or in a pool of ``workers`` threads with a
    bounded window of pending chunks (Ctrl-C stays responsive). If anything raises
    (Ctrl-C, a raising progress callback in ``consume``), ``cancel`` is set so that
    running LP chunks stop before their next LP, and queued chunks are dropped without
    waiting."""
    if workers == 1 or len(starts) <= 1:
        for start in starts:
            consume(work(start))
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cdpr-ws")
    try:
        pending = []
        it = iter(starts)
        for s in it:
            pending.append(pool.submit(work, s))
            if len(pending) >= 2 * workers:
                break
        while pending:
            consume(pending.pop(0).result())
            nxt = next(it, None)
            if nxt is not None:
                pending.append(pool.submit(work, nxt))
    except BaseException:
        cancel.set()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


class _Tally:
    """Points done, LP points and methods over the chunks, with progress reports."""

    def __init__(self, bar: Any, progress: Callable[[float], object] | None, total: int):
        self.bar = bar
        self.progress = progress
        self.total = total
        self.done = 0
        self.lp_points = 0
        self.methods: set[str] = set()

    def add(self, result: tuple[int, int, str]) -> None:
        """One chunk's (points, LP points, method)."""
        n_done, n_lp, meth = result
        self.done, self.lp_points = self.done + n_done, self.lp_points + n_lp
        self.methods.add(meth)
        _report(self.bar, self.progress, n_done, self.done, self.total)

    def method(self) -> str:
        """``polygon``, ``lp`` or ``mixed`` from the chunks' methods (none: polygon)."""
        if len(self.methods) == 1:
            return next(iter(self.methods))
        return "mixed" if self.methods else "polygon"


def _progress_bar(robot: Robot, total: int) -> Any:
    """A tqdm bar on stderr, shown only when stderr is a terminal."""
    import sys

    from tqdm import tqdm  # here: only a bar needs it

    return tqdm(
        total=total,
        unit="pose",
        unit_scale=True,
        desc=f"workspace {robot.name}",
        disable=not sys.stderr.isatty(),
        leave=False,
    )


def _report(bar: Any, progress: Callable[[float], object] | None, n: int, done: int, total: int):
    if bar is not None:
        bar.update(n)
    if progress is not None:
        progress(done / total if total else 1.0)
