"""Robot descriptions: frozen dataclasses, TOML loading and validation.

A robot file is TOML; its format is documented in ``docs/robot-file.md``. The
embedded default ``craft`` ships as package data (``cdpr_ws/robots/craft.toml``).

Conventions (see ``docs/conventions.md``):
    * exit points ``a`` [m] are in the base frame, anchor points ``b`` [m] in the
      platform frame;
    * cables are numbered 1..m in files and messages, 0-based in arrays.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CdprWarning, InputError, RobotFileError, UnknownNameError
from .sets import LoadSet

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "CableProperties",
    "Drive",
    "PlatformShape",
    "Pulleys",
    "Robot",
    "available_robots",
    "envelope_shape",
    "load_robot",
    "loads_from_table",
    "robot_from_dict",
    "robot_from_toml",
]

DOF = 6  # degrees of freedom of the platform


MAX_CABLES = 10_000
"""The most cables a robot file may have. Real CDPRs have 4 to a few dozen cables; the
workspace's LP path costs O(m^3) per pose, so a larger file is almost surely a mistake."""

RANK_TOL = 1e-9
"""Relative singular-value tolerance below which W is reported rank-deficient."""


def _first_non_number(value: Any) -> Any:
    """The first entry of a nested list that is not a real number (a string, a bool, ...)."""
    if isinstance(value, (list, tuple)):
        for v in value:
            bad = _first_non_number(v)
            if bad is not None:
                return bad
        return None
    if isinstance(value, (bool, np.bool_, str, bytes)):
        return value
    return None


def _frozen_array(
    value: Any,
    shape: tuple[int, ...],
    *,
    source: str | None,
    field_name: str,
    positive: bool = False,
    nonnegative: bool = False,
) -> np.ndarray:
    """Convert ``value`` to a read-only float array of ``shape``, or raise RobotFileError.

    Strings and booleans are rejected even where numpy would convert them (``"0"``).
    """
    bad = _first_non_number(value)
    if bad is not None:
        what = "true/false" if isinstance(bad, (bool, np.bool_)) else f"the string {bad!r}"
        raise RobotFileError(
            f"expected numbers, not {what}", source=source, field=field_name, value=value
        )
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        raise RobotFileError(
            f"expected numbers, not an array of dtype {value.dtype}",
            source=source,
            field=field_name,
        )
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise RobotFileError(
            "expected numbers", source=source, field=field_name, value=value
        ) from err
    if arr.shape != shape:
        shown = "scalar" if arr.shape == () else "x".join(map(str, arr.shape))
        want = "scalar" if shape == () else "x".join(map(str, shape))
        raise RobotFileError(
            f"wrong shape {shown}, expected {want}", source=source, field=field_name, value=value
        )
    if not np.all(np.isfinite(arr)):
        raise RobotFileError("non-finite number", source=source, field=field_name, value=value)
    if positive and np.any(arr <= 0):
        raise RobotFileError("must be > 0", source=source, field=field_name, value=value)
    if nonnegative and np.any(arr < 0):
        raise RobotFileError("must be >= 0", source=source, field=field_name, value=value)
    arr.setflags(write=False)
    return arr


def _coincident_groups(points: np.ndarray, atol: float = 1e-9) -> list[list[int]]:
    """Groups (sorted lists of 0-based rows) of ``points`` (m, k) that coincide within
    ``atol`` in every coordinate; singletons included. O(m log m) with a k-d tree."""
    from scipy.spatial import cKDTree

    m = points.shape[0]
    parent = np.arange(m)
    pairs = cKDTree(points).query_pairs(r=atol, p=np.inf, output_type="ndarray")

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    for i, j in pairs:
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    groups: dict[int, list[int]] = {}
    for i in range(m):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def _cables_text(indices: list[int]) -> str:
    return "cables " + ", ".join(str(i + 1) for i in indices)


@dataclass(frozen=True, eq=False)
class CableProperties:
    """Mechanical properties of the cables (the same for every cable).

    Attributes:
        diameter: cable diameter [m].
        es_bench: ES fitted on the test bench, paper section 2.3 [N].
        es_calibrated: ES calibrated on the prototype, paper section 4.4; used for the
            collision thresholds [N].
        es_axial: axial stiffness product E*S used by the plant simulator [N].
    """

    diameter: float = 0.0007
    es_bench: float = 1.0e4
    es_calibrated: float = 625.0
    es_axial: float = 1.0e4
    source: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        for name in ("diameter", "es_bench", "es_calibrated", "es_axial"):
            value = getattr(self, name)
            _frozen_array(value, (), source=self.source, field_name=f"cable.{name}", positive=True)
            object.__setattr__(self, name, float(value))


@dataclass(frozen=True, eq=False)
class Drive:
    """Optional drive (winch) parameters, one value per cable.

    Attributes:
        drum_radius: winch drum radius r_d [m], shape (m,).
        motor_inertia: motor + gearbox inertia at the gearbox output I_m [kg m^2], (m,).
        coulomb_friction: Coulomb (static) friction f_s [N m], (m,).
        viscous_friction: viscous friction f_v [N m s/rad], (m,).
    """

    drum_radius: np.ndarray
    motor_inertia: np.ndarray
    coulomb_friction: np.ndarray
    viscous_friction: np.ndarray


DEFAULT_PULLEY_AXIS = (0.0, 0.0, -1.0)
"""The default swivel axis of a pulley: vertical, pointing down from the exit point
towards a winch below it (the cable runs up a post into the pulley)."""


@dataclass(frozen=True, eq=False)
class Pulleys:
    """Swivelling pulleys at the exit points (docs/workspace.md#pulleys).

    Cable i leaves the frame over a pulley of radius ``radius[i]`` that swivels about the
    axis through A_i along ``axis[i]``; A_i is the point where the cable, coming from the
    winch along the axis, first touches the pulley. ``radius[i] = 0`` means no pulley:
    the cable leaves from the point A_i, as without this table.

    Attributes:
        radius: pulley radius r_i [m], shape (m,), >= 0.
        axis: unit swivel axes in the base frame [-], shape (m, 3), each pointing from
            A_i towards the winch (along the incoming cable); normalised on construction.
        source: the file the pulleys came from (for messages).
    """

    radius: Any
    axis: Any
    source: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        src = self.source
        radius = np.asarray(self.radius) if isinstance(self.radius, np.ndarray) else self.radius
        m = len(radius) if isinstance(radius, (list, tuple, np.ndarray)) else 0
        radius = _frozen_array(
            radius, (m,), source=src, field_name="pulley.radius", nonnegative=True
        )
        axis = np.array(_frozen_array(self.axis, (m, 3), source=src, field_name="pulley.axis"))
        norm = np.linalg.norm(axis, axis=1)
        bad = np.nonzero(norm < 1e-9)[0]
        if bad.size:
            i = int(bad[0])
            raise RobotFileError(
                "the pulley axis must be a nonzero vector",
                source=src,
                field=f"cables[{i + 1}].pulley_axis",
                value=axis[i].tolist(),
            )
        # (a unit vector is kept as it is, so a written robot reads back bit for bit)
        scale = np.where(np.abs(norm - 1.0) <= 4e-16, 1.0, norm)
        axis /= scale[:, None]
        axis.setflags(write=False)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "axis", axis)

    @property
    def active(self) -> np.ndarray:
        """Which cables have a pulley (radius > 0), (m,) bool."""
        return self.radius > 0


SHAPE_THICKNESS = 0.05
"""[m] The default shape's extent along an axis where the anchors have none (a flat
plate of anchors): a 5 cm plate, so the interference test's 1 cm depth tolerance fits."""

SHAPE_KINDS = ("box", "mesh")


@dataclass(frozen=True, eq=False)
class PlatformShape:
    """The platform's solid in the platform frame (docs/robot-file.md#platform-shape):
    what a cable must not cut (:mod:`cdpr_ws.interference`).

    A ``box`` has a centre and half-sizes [m]; a ``mesh`` is a triangle mesh (from an
    STL or OBJ file, loaded with trimesh, or given inline) of which the convex hull is
    used. Both become the half-spaces ``normals @ y <= offsets`` (unit normals), the
    form the interference test clips a cable against.

    Attributes:
        kind: ``box`` or ``mesh``.
        centre, half_sizes: the box, (3,) [m] (a mesh: its bounding box).
        vertices: (V, 3) [m] and faces: (F, 3) int, a mesh's triangles (None for a box).
        file: the mesh file as the robot file names it (for messages), or None.
        source: the robot file (for messages).
    """

    kind: str
    centre: Any = (0.0, 0.0, 0.0)
    half_sizes: Any = None
    vertices: Any = None
    faces: Any = None
    file: str | None = None
    source: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        src = self.source
        if self.kind not in SHAPE_KINDS:
            raise RobotFileError(
                f"unknown shape type; allowed are {', '.join(SHAPE_KINDS)}",
                source=src,
                field="platform.shape.type",
                value=self.kind,
            )
        if self.kind == "box":
            centre = _frozen_array(
                self.centre, (3,), source=src, field_name="platform.shape.centre"
            )
            half = _frozen_array(
                self.half_sizes,
                (3,),
                source=src,
                field_name="platform.shape.half_sizes",
                positive=True,
            )
            eye = np.eye(3)
            normals = np.vstack([eye, -eye])
            offsets = np.concatenate([centre + half, half - centre])
            object.__setattr__(self, "vertices", None)
            object.__setattr__(self, "faces", None)
        else:
            where = f"platform.shape ({self.file})" if self.file else "platform.shape"
            verts = np.asarray(self.vertices, dtype=float) if self.vertices is not None else None
            if verts is None or verts.ndim != 2 or verts.shape[1] != 3 or len(verts) < 4:
                raise RobotFileError(
                    "a mesh needs at least 4 vertices of 3 coordinates [m]",
                    source=src,
                    field=f"{where}.vertices",
                )
            verts = _frozen_array(verts, verts.shape, source=src, field_name=f"{where}.vertices")
            faces = np.asarray(self.faces if self.faces is not None else [], dtype=float)
            if faces.ndim != 2 or faces.shape[1] != 3 or not faces.size:
                raise RobotFileError(
                    "a mesh needs triangles: faces of 3 vertex indices",
                    source=src,
                    field=f"{where}.faces",
                )
            if np.any(faces != np.round(faces)) or faces.min() < 0 or faces.max() >= len(verts):
                raise RobotFileError(
                    f"face indices must be integers in 0..{len(verts) - 1}",
                    source=src,
                    field=f"{where}.faces",
                )
            faces = faces.astype(np.intp)
            faces.setflags(write=False)
            normals, offsets = _hull_planes(verts, src, where)
            lo, hi = verts.min(axis=0), verts.max(axis=0)
            centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            object.__setattr__(self, "vertices", verts)
            object.__setattr__(self, "faces", faces)
        for arr in (normals, offsets, centre, half):
            arr.setflags(write=False)
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "half_sizes", half)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "inradius", _inradius(normals, offsets, half))

    def contains(self, points: Any, depth: float = 0.0) -> np.ndarray:
        """(...,) bool: the points (..., 3) [m], platform frame, lie in the shape shrunk
        by ``depth`` [m] on every side."""
        y = np.asarray(points, dtype=float)
        return np.all(y @ self.normals.T <= self.offsets - depth, axis=-1)

    def to_dict(self) -> dict[str, Any]:
        """The ``[platform.shape]`` table (a mesh inline, so the robot file stands alone)."""
        if self.kind == "box":
            return {
                "type": "box",
                "centre": self.centre.tolist(),
                "half_sizes": self.half_sizes.tolist(),
            }
        return {
            "type": "mesh",
            "vertices": self.vertices.tolist(),
            "faces": self.faces.tolist(),
        }


def _hull_planes(verts: np.ndarray, source: str | None, where: str):
    """Unit outward normals (K, 3) and offsets (K,) of the convex hull of ``verts``; the
    coplanar triangles of one face give one plane."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        eq = ConvexHull(verts).equations  # n . x + off <= 0 inside, |n| = 1
    except (QhullError, ValueError) as err:
        raise RobotFileError(
            "the mesh encloses no volume (flat or degenerate)",
            source=source,
            field=f"{where}.vertices",
        ) from err
    scale = max(float(np.abs(verts).max()), 1.0)
    key = np.round(np.hstack([eq[:, :3], eq[:, 3:] / scale]), 9)
    _, first = np.unique(key, axis=0, return_index=True)
    eq = eq[np.sort(first)]
    return np.ascontiguousarray(eq[:, :3]), np.ascontiguousarray(-eq[:, 3])


def _inradius(normals: np.ndarray, offsets: np.ndarray, half: np.ndarray) -> float:
    """Radius [m] of the largest ball in {normals y <= offsets} (the Chebyshev ball; for
    a box its smallest half-size)."""
    if normals.shape[0] == 6 and np.allclose(np.abs(normals).sum(axis=1), 1.0):
        if np.allclose(normals[:3], np.eye(3)):
            return float(half.min())
    from scipy.optimize import linprog

    res = linprog(
        [0, 0, 0, -1.0],
        A_ub=np.hstack([normals, np.ones((normals.shape[0], 1))]),
        b_ub=offsets,
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    return float(-res.fun) if res.status == 0 else 0.0


def envelope_shape(b: np.ndarray, source: str | None = None) -> PlatformShape:
    """The default platform shape: the box over the anchors' envelope (platform frame),
    at least :data:`SHAPE_THICKNESS` along every axis (a plate of anchors gets that
    thickness, centred on them)."""
    lo, hi = np.min(b, axis=0), np.max(b, axis=0)
    half = np.maximum(0.5 * (hi - lo), 0.5 * SHAPE_THICKNESS)
    return PlatformShape(kind="box", centre=0.5 * (lo + hi), half_sizes=half, source=source)


@dataclass(frozen=True, eq=False)
class Robot:
    """A cable-driven parallel robot with a 6-DoF platform.

    Attributes:
        name: robot name.
        a: cable exit points A_i in the base frame [m], shape (m, 3).
        b: platform anchor points b_i in the platform frame [m], shape (m, 3).
        mass: platform mass [kg].
        com: centre of mass in the platform frame [m], shape (3,).
        inertia: inertia about the centre of mass, platform frame [kg m^2], (3, 3).
        gravity: gravitational acceleration, acting along -z of the base frame [m/s^2].
        t_min: lower tension bounds [N], shape (m,).
        t_max: upper tension bounds [N], shape (m,).
        cable: cable properties.
        drive: drive parameters, or None when the file gives none.
        platform_size: size of the platform's display box [m], shape (3,).
        workspace_box: the box of platform positions a workspace is computed over by
            default, ``(x0, x1, y0, y1, z0, z1)`` [m] (the CLI's ``--box`` order), or None
            for the rule of ``workspace.Grid.default``.
        loads: the load set every pose must hold beyond gravity (the ``[loads]`` table:
            external wrenches and a payload mass range), or None for gravity alone.
        pulleys: swivelling pulleys at the exit points (:class:`Pulleys`), or None for
            point exit points (also when every radius is 0).
        shape: the platform's solid (:class:`PlatformShape`, the ``[platform.shape]``
            table), or None for the default, the box over the anchors' envelope; the
            shape in use is :attr:`platform_shape`.
        source: the file or embedded name the robot came from (for messages).
    """

    name: str
    a: np.ndarray
    b: np.ndarray
    mass: float
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.eye(3))
    gravity: float = 9.81
    t_min: Any = 0.0
    t_max: Any = 80.0
    cable: CableProperties = field(default_factory=CableProperties)
    drive: Drive | None = None
    platform_size: Any = None
    workspace_box: Any = None
    loads: LoadSet | None = None
    pulleys: Pulleys | None = None
    shape: PlatformShape | None = None
    source: str | None = None

    def __post_init__(self) -> None:
        src = self.source
        if not isinstance(self.name, str) or not self.name:
            raise RobotFileError(
                "must be a non-empty string", source=src, field="name", value=self.name
            )
        bad = _first_non_number(self.a)
        if bad is not None or (isinstance(self.a, np.ndarray) and self.a.dtype.kind not in "iuf"):
            raise RobotFileError("expected numbers", source=src, field="cables[].a", value=bad)
        try:
            a_arr = np.array(self.a, dtype=float)
        except (TypeError, ValueError, OverflowError) as err:
            raise RobotFileError(
                "expected numbers", source=src, field="cables[].a", value=self.a
            ) from err
        if a_arr.ndim != 2 or a_arr.shape[1:] != (3,):
            raise RobotFileError(
                f"exit points must have shape (m, 3), got {a_arr.shape}",
                source=src,
                field="cables[].a",
            )
        m = a_arr.shape[0]
        if m < DOF:
            raise RobotFileError(
                f"a 6-DoF platform needs at least {DOF} cables (6: the tensions are unique; "
                f"7 or more: redundant), got {m}",
                source=src,
                field="cables",
            )
        if m > MAX_CABLES:
            raise RobotFileError(
                f"{m} cables is more than the {MAX_CABLES} this toolkit accepts",
                source=src,
                field="cables",
            )
        a = _frozen_array(a_arr, (m, 3), source=src, field_name="cables[].a")
        b = _frozen_array(self.b, (m, 3), source=src, field_name="cables[].b")
        same_cable = [group for group in _coincident_groups(np.hstack([a, b])) if len(group) > 1]
        if same_cable:
            i, j = same_cable[0][:2]
            raise RobotFileError(
                f"cables {i + 1} and {j + 1} have the same exit point and the same anchor "
                "point: they are one cable",
                source=src,
                field=f"cables[{j + 1}]",
                value={"a": a[j].tolist(), "b": b[j].tolist()},
            )
        _frozen_array(self.mass, (), source=src, field_name="platform.mass", positive=True)
        com = _frozen_array(self.com, (3,), source=src, field_name="platform.com")
        inertia = _frozen_array(self.inertia, (3, 3), source=src, field_name="platform.inertia")
        if not np.allclose(inertia, inertia.T, atol=1e-12) or np.any(
            np.linalg.eigvalsh(inertia) <= 0
        ):
            raise RobotFileError(
                "must be symmetric positive definite",
                source=src,
                field="platform.inertia",
                value=inertia.tolist(),
            )
        _frozen_array(self.gravity, (), source=src, field_name="gravity", nonnegative=True)
        t_min = _frozen_array(
            np.broadcast_to(np.asarray(self.t_min, dtype=float), (m,))
            if np.ndim(self.t_min) == 0
            else self.t_min,
            (m,),
            source=src,
            field_name="tension.t_min",
        )
        t_max = _frozen_array(
            np.broadcast_to(np.asarray(self.t_max, dtype=float), (m,))
            if np.ndim(self.t_max) == 0
            else self.t_max,
            (m,),
            source=src,
            field_name="tension.t_max",
        )
        bad = np.nonzero(t_min >= t_max)[0]
        if bad.size:
            i = int(bad[0])
            raise RobotFileError(
                f"t_min must be < t_max, cable {i + 1} has t_min={t_min[i]:g} N >= "
                f"t_max={t_max[i]:g} N",
                source=src,
                field=f"t_min[{i}], t_max[{i}]",
                value=[float(t_min[i]), float(t_max[i])],
            )
        if np.any(t_min < 0):
            i = int(np.nonzero(t_min < 0)[0][0])
            raise RobotFileError(
                f"cables cannot push: t_min of cable {i + 1} is negative",
                source=src,
                field="tension.t_min",
                value=float(t_min[i]),
            )
        if self.platform_size is None:
            span = np.ptp(b, axis=0)
            size = np.where(span > 1e-6, span, 0.05)
        else:
            size = self.platform_size
        size = _frozen_array(size, (3,), source=src, field_name="platform.size", positive=True)
        if self.loads is not None and not isinstance(self.loads, LoadSet):
            raise RobotFileError("must be a LoadSet", source=src, field="loads")
        if self.shape is not None and not isinstance(self.shape, PlatformShape):
            raise RobotFileError("must be a PlatformShape", source=src, field="platform.shape")
        if self.drive is not None and not isinstance(self.drive, Drive):
            raise RobotFileError("must be a Drive", source=src, field="drive")
        if not isinstance(self.cable, CableProperties):
            raise RobotFileError("must be a CableProperties", source=src, field="cable")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia", inertia)
        object.__setattr__(self, "gravity", float(self.gravity))
        object.__setattr__(self, "t_min", t_min)
        object.__setattr__(self, "t_max", t_max)
        object.__setattr__(self, "platform_size", size)
        if self.workspace_box is not None:
            box = _frozen_array(self.workspace_box, (6,), source=src, field_name="workspace.box")
            for axis, k in zip("xyz", range(0, 6, 2), strict=True):
                if not box[k] < box[k + 1]:
                    raise RobotFileError(
                        f"the box's {axis} range must be increasing, got "
                        f"[{box[k]:g}, {box[k + 1]:g}] m",
                        source=src,
                        field="workspace.box",
                        value=box.tolist(),
                    )
            object.__setattr__(self, "workspace_box", box)
        if self.pulleys is not None:
            if not isinstance(self.pulleys, Pulleys):
                raise RobotFileError("must be a Pulleys", source=src, field="pulley")
            if self.pulleys.radius.shape != (m,):
                raise RobotFileError(
                    f"expected {m} pulley radii (one per cable), got {self.pulleys.radius.size}",
                    source=src,
                    field="pulley.radius",
                )
            if not np.any(self.pulleys.active):
                object.__setattr__(self, "pulleys", None)  # no pulley: the point model
            else:
                self._check_pulleys_reach(self.pulleys)

    def _check_pulleys_reach(self, pul: Pulleys) -> None:
        """Reject a pulley whose circle holds its anchor at the reference pose (the
        platform level at the exit points' centroid): no cable can leave it tangentially."""
        anchors = self.a.mean(axis=0) + self.b  # (m, 3)
        d0 = anchors - self.a
        k = -pul.axis  # the direction the cable runs into the pulley
        perp = d0 - np.sum(d0 * k, axis=1, keepdims=True) * k
        h = np.linalg.norm(perp, axis=1)
        along = np.sum(d0 * k, axis=1)
        # |B - M|^2 - r^2 with M = A + r e_r: (h - r)^2 + along^2 - r^2 > 0
        free2 = (h - pul.radius) ** 2 + along**2 - pul.radius**2
        bad = np.nonzero(pul.active & (free2 <= 0))[0]
        if bad.size:
            i = int(bad[0])
            raise RobotFileError(
                f"cable {i + 1}'s pulley of radius {pul.radius[i]:g} m cannot reach its "
                f"anchor: at the reference pose (platform level at the exit points' centroid) "
                f"the anchor is {float(np.linalg.norm(d0[i])):.4g} m from the exit point, "
                "inside the pulley's circle",
                source=self.source,
                field=f"cables[{i + 1}].pulley_radius",
                value=float(pul.radius[i]),
            )

    # ------------------------------------------------------------------ queries
    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.a.shape[0])

    @property
    def n(self) -> int:
        """Degrees of freedom of the platform (always 6)."""
        return DOF

    @cached_property
    def platform_shape(self) -> PlatformShape:
        """The platform's solid in use: :attr:`shape`, or the box over the anchors'
        envelope (:func:`envelope_shape`) when the file gives none."""
        return self.shape if self.shape is not None else envelope_shape(self.b, self.source)

    @property
    def redundancy(self) -> int:
        """Actuation redundancy r = m - n."""
        return self.m - DOF

    def digest(self) -> str:
        """A hex digest of every number that enters the model (for code caches)."""
        h = hashlib.sha256()
        h.update(self.name.encode())
        for arr in (self.a, self.b, self.com, np.array([self.mass, self.gravity])):
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        if self.pulleys is not None:  # (a robot without pulleys keeps its digest)
            h.update(b"pulleys")
            for arr in (self.pulleys.radius, self.pulleys.axis):
                h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]

    def shared_exit_points(self) -> list[list[int]]:
        """Groups of cables (0-based) that leave from the same exit point (allowed: NIST
        RoboCrane pairs its cables this way)."""
        return [g for g in _coincident_groups(self.a) if len(g) > 1]

    def rank_deficiency(self) -> str | None:
        """None when W can have full rank 6, else a description of the structural rank loss.

        W is built here with numpy from its definition (columns ``[u_i; b_i x u_i]``,
        docs/conventions.md, platform level) at 16 reference positions spread over a
        sphere of radius 0.3 s around the centroid of the exit points (s: the exit points'
        largest extent; a fixed seed, so the check is deterministic). The rank reported is
        the largest found: a singular pose of a good design (all cables in one plane) is not
        reported; a loss at every reference pose is structural (identical anchor points,
        collinear exit points).
        """
        centre = self.a.mean(axis=0)
        extent = max(float(np.ptp(self.a, axis=0).max()), 1e-3)
        directions = np.random.default_rng(20221).normal(size=(16, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        rank = 0
        for p in centre + 0.3 * extent * directions:
            rel = self.a - (p + self.b)
            length = np.linalg.norm(rel, axis=1)
            if np.any(length < 1e-12):
                continue
            u = rel / length[:, None]
            w_mat = np.vstack([u.T, np.cross(self.b, u).T])  # (6, m)
            sv = np.linalg.svd(w_mat, compute_uv=False)
            rank = max(rank, int(np.sum(sv > RANK_TOL * sv[0])))
        if rank >= DOF:
            return None
        reasons = []
        for name, pts in (("anchor point", self.b), ("exit point", self.a)):
            for group in _coincident_groups(pts):
                if len(group) > 2:
                    reasons.append(f"{_cables_text(group)} share one {name}")
        if np.linalg.matrix_rank(self.a - self.a.mean(axis=0), tol=1e-9) <= 1:
            reasons.append("all exit points lie on one line")
        if np.linalg.matrix_rank(self.b - self.b.mean(axis=0), tol=1e-9) <= 1:
            reasons.append("all anchor points lie on one line")
        why = (
            "; ".join(reasons)
            if reasons
            else "no shared or collinear points: an architectural singularity, e.g. exit "
            "points and anchors on similar, aligned polygons"
        )
        return (
            f"the wrench matrix W has rank {rank} < 6 at every reference pose around "
            f"{np.round(centre, 6).tolist()}: the cables cannot hold every wrench ({why})"
        )

    def to_dict(self) -> dict[str, Any]:
        """The robot as a robot-file table: ``robot_from_dict(robot.to_dict())`` rebuilds it
        exactly (every number is stored as the float it is)."""
        out: dict[str, Any] = {
            "name": self.name,
            "gravity": self.gravity,
            "platform": {
                "mass": self.mass,
                "com": self.com.tolist(),
                "inertia": self.inertia.tolist(),
                "size": self.platform_size.tolist(),
                **({"shape": self.shape.to_dict()} if self.shape is not None else {}),
            },
            "cable": {
                "diameter": self.cable.diameter,
                "es_bench": self.cable.es_bench,
                "es_calibrated": self.cable.es_calibrated,
                "es_axial": self.cable.es_axial,
            },
            "cables": [
                {
                    "a": self.a[i].tolist(),
                    "b": self.b[i].tolist(),
                    "t_min": float(self.t_min[i]),
                    "t_max": float(self.t_max[i]),
                    **self._pulley_entry(i),
                }
                for i in range(self.m)
            ],
        }
        if self.workspace_box is not None:
            out["workspace"] = {"box": self.workspace_box.tolist()}
        if self.loads is not None:
            out["loads"] = self.loads.to_dict()
        if self.drive is not None:
            out["drive"] = {
                key: getattr(self.drive, key).tolist()
                for key in ("drum_radius", "motor_inertia", "coulomb_friction", "viscous_friction")
            }
        return out

    def _pulley_entry(self, i: int) -> dict[str, Any]:
        """Cable ``i``'s (0-based) pulley keys of its ``[[cables]]`` table (none without)."""
        if self.pulleys is None or not self.pulleys.active[i]:
            return {}
        return {
            "pulley_radius": float(self.pulleys.radius[i]),
            "pulley_axis": self.pulleys.axis[i].tolist(),
        }

    def to_toml(self) -> str:
        """The robot as robot-file text (docs/robot-file.md); ``load_robot`` of it rebuilds
        the robot exactly. Stored with every saved result, so results can be compared and
        reloaded without the original file."""
        return _to_toml(self.to_dict())

    def with_bounds(self, t_min: Any = None, t_max: Any = None) -> Robot:
        """A copy with other tension bounds [N] (scalar or (m,))."""
        return replace(
            self,
            t_min=self.t_min if t_min is None else t_min,
            t_max=self.t_max if t_max is None else t_max,
        )

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary of the robot."""
        out: dict[str, Any] = {
            "name": self.name,
            "source": self.source,
            "cables": self.m,
            "dof": self.n,
            "redundancy": self.redundancy,
            "mass": self.mass,
            "com": self.com.tolist(),
            "gravity": self.gravity,
            "t_min": self.t_min.tolist(),
            "t_max": self.t_max.tolist(),
            "exit_points": self.a.tolist(),
            "anchor_points": self.b.tolist(),
            "cable": {
                "diameter": self.cable.diameter,
                "es_bench": self.cable.es_bench,
                "es_calibrated": self.cable.es_calibrated,
                "es_axial": self.cable.es_axial,
            },
        }
        if self.loads is not None:
            out["loads"] = self.loads.describe()
        if self.pulleys is not None:
            out["pulleys"] = {
                "radius": self.pulleys.radius.tolist(),
                "axis": self.pulleys.axis.tolist(),
            }
        if self.drive is not None:
            out["drive"] = {
                "drum_radius": self.drive.drum_radius.tolist(),
                "motor_inertia": self.drive.motor_inertia.tolist(),
                "coulomb_friction": self.drive.coulomb_friction.tolist(),
                "viscous_friction": self.drive.viscous_friction.tolist(),
            }
        return out


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        # A JSON string is a TOML basic string once DEL is escaped too.
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


def _toml_table(name: str, table: dict[str, Any]) -> list[str]:
    """``[name]`` with its values, then its sub-tables as ``[name.key]``."""
    lines = ["", f"[{name}]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for key, sub in table.items():
        if isinstance(sub, dict):
            lines += _toml_table(f"{name}.{key}", sub)
    return lines


def _to_toml(table: dict[str, Any]) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, (dict, list))]
    for key, sub in table.items():
        if isinstance(sub, dict):
            lines += _toml_table(key, sub)
    for key, sub in table.items():
        if isinstance(sub, list) and sub and isinstance(sub[0], dict):
            for row in sub:
                lines += ["", f"[[{key}]]"] + [f"{k} = {_toml_value(v)}" for k, v in row.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- loading
_TOP_KEYS = {
    "name",
    "gravity",
    "platform",
    "tension",
    "cable",
    "drive",
    "workspace",
    "loads",
    "pulley",
    "cables",
}
_PULLEY_KEYS = {"radius", "axis"}
_WORKSPACE_KEYS = {"box"}
_LOADS_KEYS = {"wrenches", "payload", "payload_point"}
_PLATFORM_KEYS = {"mass", "com", "inertia", "size", "shape"}
_SHAPE_KEYS = {"type", "centre", "half_sizes", "file", "vertices", "faces"}
_TENSION_KEYS = {"t_min", "t_max"}
_CABLE_KEYS = {"diameter", "es_bench", "es_calibrated", "es_axial"}
_DRIVE_KEYS = {"drum_radius", "motor_inertia", "coulomb_friction", "viscous_friction"}
_CABLES_KEYS = {"a", "b", "t_min", "t_max", "pulley_radius", "pulley_axis"}


def _check_keys(table: Any, allowed: set[str], where: str, source: str | None) -> dict:
    if not isinstance(table, dict):
        raise RobotFileError("must be a table", source=source, field=where or "<top>", value=table)
    unknown = sorted(set(table) - allowed)
    if unknown:
        prefix = f"{where}." if where else ""
        raise RobotFileError(
            f"unknown key; allowed keys are {', '.join(sorted(allowed))}",
            source=source,
            field=f"{prefix}{unknown[0]}",
            value=table[unknown[0]],
        )
    return table


def _number(value: Any, source: str | None, field_name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotFileError("expected a number", source=source, field=field_name, value=value)
    try:
        out = float(value)
    except OverflowError as err:
        raise RobotFileError(
            "number too large", source=source, field=field_name, value=value
        ) from err
    if not math.isfinite(out):
        raise RobotFileError("non-finite number", source=source, field=field_name, value=value)
    return out


def _bound_fields(cable: dict, i: int) -> tuple[str, str]:
    """Where cable ``i``'s (0-based) t_min and t_max come from: its override or the global."""
    return (
        f"cables[{i + 1}].t_min" if "t_min" in cable else "tension.t_min",
        f"cables[{i + 1}].t_max" if "t_max" in cable else "tension.t_max",
    )


def robot_from_dict(data: dict[str, Any], source: str | None = None) -> Robot:
    """Build and validate a :class:`Robot` from a parsed robot file (see docs/robot-file.md)."""
    _check_keys(data, _TOP_KEYS, "", source)
    for required in ("name", "platform", "cables"):
        if required not in data:
            raise RobotFileError("missing required key", source=source, field=required)
    platform = _check_keys(data["platform"], _PLATFORM_KEYS, "platform", source)
    if "mass" not in platform:
        raise RobotFileError("missing required key", source=source, field="platform.mass")
    tension = _check_keys(data.get("tension", {}), _TENSION_KEYS, "tension", source)
    cable_tab = _check_keys(data.get("cable", {}), _CABLE_KEYS, "cable", source)
    workspace_tab = _check_keys(data.get("workspace", {}), _WORKSPACE_KEYS, "workspace", source)
    cables = data["cables"]
    if not isinstance(cables, list) or not cables:
        raise RobotFileError(
            "must be a non-empty array of tables [[cables]]",
            source=source,
            field="cables",
            value=cables,
        )
    if len(cables) > MAX_CABLES:
        raise RobotFileError(
            f"{len(cables)} cables is more than the {MAX_CABLES} this toolkit accepts",
            source=source,
            field="cables",
        )
    t_min_g = _number(tension.get("t_min", 0.0), source, "tension.t_min")
    t_max_g = _number(tension.get("t_max", 80.0), source, "tension.t_max")
    a, b, t_min, t_max = [], [], [], []
    for i, c in enumerate(cables, start=1):
        _check_keys(c, _CABLES_KEYS, f"cables[{i}]", source)
        for key in ("a", "b"):
            if key not in c:
                raise RobotFileError(
                    "missing required key", source=source, field=f"cables[{i}].{key}"
                )
            _frozen_array(c[key], (3,), source=source, field_name=f"cables[{i}].{key}")
        a.append(c["a"])
        b.append(c["b"])
        t_min.append(_number(c.get("t_min", t_min_g), source, f"cables[{i}].t_min"))
        t_max.append(_number(c.get("t_max", t_max_g), source, f"cables[{i}].t_max"))
    m = len(cables)
    bad = np.nonzero(np.asarray(t_min) >= np.asarray(t_max))[0]
    if bad.size:
        i = int(bad[0])
        f_min, f_max = _bound_fields(cables[i], i)
        # Name the more specific field (a cable's override before a global bound).
        field_name, value = (
            (f_max, t_max[i])
            if f_max.startswith("cables") or not f_min.startswith("cables")
            else (f_min, t_min[i])
        )
        raise RobotFileError(
            f"t_min must be < t_max, cable {i + 1} has t_min={t_min[i]:g} N ({f_min}) >= "
            f"t_max={t_max[i]:g} N ({f_max})",
            source=source,
            field=field_name,
            value=value,
        )
    drive = None
    if "drive" in data:
        drive_tab = _check_keys(data["drive"], _DRIVE_KEYS, "drive", source)
        values = {}
        for key in sorted(_DRIVE_KEYS):
            if key not in drive_tab:
                raise RobotFileError("missing required key", source=source, field=f"drive.{key}")
            raw = drive_tab[key]
            if not isinstance(raw, list):
                raw = [_number(raw, source, f"drive.{key}")] * m
            values[key] = _frozen_array(
                raw,
                (m,),
                source=source,
                field_name=f"drive.{key}",
                positive=(key in ("drum_radius", "motor_inertia")),
                nonnegative=True,
            )
        drive = Drive(**values)
    cable = CableProperties(
        **{k: _number(v, source, f"cable.{k}") for k, v in cable_tab.items()}, source=source
    )
    loads = loads_from_table(data["loads"], source) if "loads" in data else None
    pulleys = _pulleys_from_tables(data.get("pulley"), cables, source)
    robot = Robot(
        name=data["name"],
        a=a,
        b=b,
        mass=_number(platform["mass"], source, "platform.mass"),
        com=platform.get("com", [0.0, 0.0, 0.0]),
        inertia=platform.get("inertia", np.eye(3).tolist()),
        gravity=_number(data.get("gravity", 9.81), source, "gravity"),
        t_min=t_min,
        t_max=t_max,
        cable=cable,
        drive=drive,
        platform_size=platform.get("size"),
        shape=_shape_from_table(platform["shape"], source) if "shape" in platform else None,
        workspace_box=workspace_tab.get("box"),
        loads=loads,
        pulleys=pulleys,
        source=source,
    )
    deficiency = robot.rank_deficiency()
    if deficiency is not None:
        where = f" ({source})" if source else ""
        warnings.warn(f"robot {robot.name}{where}: {deficiency}", CdprWarning, stacklevel=2)
    return robot


def _shape_from_table(table: Any, source: str | None) -> PlatformShape:
    """The ``[platform.shape]`` table: ``type = "box"`` with ``centre`` and ``half_sizes``
    [m], or ``type = "mesh"`` with a ``file`` (STL, OBJ; relative to the robot file) or
    inline ``vertices`` [m] and ``faces``; errors name the file, the field and the value."""
    tab = _check_keys(table, _SHAPE_KEYS, "platform.shape", source)
    kind = tab.get("type", "box" if "half_sizes" in tab else None)
    if kind == "box":
        for key in ("file", "vertices", "faces"):
            if key in tab:
                raise RobotFileError(
                    'a box has centre and half_sizes only (type = "mesh" for a mesh)',
                    source=source,
                    field=f"platform.shape.{key}",
                )
        if "half_sizes" not in tab:
            raise RobotFileError(
                "missing required key", source=source, field="platform.shape.half_sizes"
            )
        return PlatformShape(
            kind="box",
            centre=tab.get("centre", [0.0, 0.0, 0.0]),
            half_sizes=tab["half_sizes"],
            source=source,
        )
    if kind != "mesh":
        raise RobotFileError(
            f"unknown shape type; allowed are {', '.join(SHAPE_KINDS)}",
            source=source,
            field="platform.shape.type",
            value=kind,
        )
    for key in ("centre", "half_sizes"):
        if key in tab:
            raise RobotFileError(
                'a mesh has a file, or vertices and faces (type = "box" for a box)',
                source=source,
                field=f"platform.shape.{key}",
            )
    if "file" in tab:
        if "vertices" in tab or "faces" in tab:
            raise RobotFileError(
                "give a mesh file or inline vertices and faces, not both",
                source=source,
                field="platform.shape.file",
            )
        vertices, faces = _read_mesh(tab["file"], source)
        return PlatformShape(
            kind="mesh", vertices=vertices, faces=faces, file=str(tab["file"]), source=source
        )
    for key in ("vertices", "faces"):
        if key not in tab:
            raise RobotFileError(
                "missing required key (or give a mesh file)",
                source=source,
                field=f"platform.shape.{key}",
            )
        bad = _first_non_number(tab[key])
        if bad is not None or not isinstance(tab[key], list):
            raise RobotFileError(
                "expected an array of number triples",
                source=source,
                field=f"platform.shape.{key}",
                value=tab[key] if bad is None else bad,
            )
    return PlatformShape(kind="mesh", vertices=tab["vertices"], faces=tab["faces"], source=source)


MESH_SUFFIXES = (".stl", ".obj")


def _read_mesh(name: Any, source: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) [m] and faces (F, 3) of a mesh file (STL or OBJ, by trimesh), its
    path relative to the robot file's folder."""
    field_name = "platform.shape.file"
    if not isinstance(name, str) or not name:
        raise RobotFileError("must be a file name", source=source, field=field_name, value=name)
    path = Path(name)
    if not path.is_absolute() and source and not source.startswith("<"):
        path = Path(source).parent / path
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise RobotFileError(
            f"a mesh file must be STL or OBJ ({', '.join(MESH_SUFFIXES)})",
            source=source,
            field=field_name,
            value=name,
        )
    if not path.is_file():
        raise RobotFileError(
            f"no such mesh file: {path}", source=source, field=field_name, value=name
        )
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as err:  # trimesh raises many types on a corrupt file
        raise RobotFileError(
            f"cannot read the mesh {path}: {err}", source=source, field=field_name, value=name
        ) from err
    verts = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=float)
    faces = np.asarray(getattr(mesh, "faces", np.empty((0, 3))))
    if verts.ndim != 2 or verts.shape[0] < 4 or faces.ndim != 2 or faces.shape[0] < 4:
        raise RobotFileError(
            f"the mesh {path} has no closed triangle surface ({len(verts)} vertices, "
            f"{len(faces)} faces)",
            source=source,
            field=field_name,
            value=name,
        )
    return verts, faces


def _pulleys_from_tables(table: Any, cables: list, source: str | None) -> Pulleys | None:
    """The pulleys of the ``[pulley]`` table (radius [m], axis: every cable's default) and
    the cables' ``pulley_radius`` / ``pulley_axis`` overrides; None when no cable has one.
    Errors name the file, the field and the value."""
    glob = _check_keys(table if table is not None else {}, _PULLEY_KEYS, "pulley", source)
    radius_g = 0.0
    if "radius" in glob:
        radius_g = _number(glob["radius"], source, "pulley.radius")
        if radius_g <= 0:
            raise RobotFileError(
                "must be > 0 [m] (leave the table out for no pulleys)",
                source=source,
                field="pulley.radius",
                value=glob["radius"],
            )
    axis_g = list(DEFAULT_PULLEY_AXIS)
    if "axis" in glob:
        axis_g = _frozen_array(glob["axis"], (3,), source=source, field_name="pulley.axis")
        if np.linalg.norm(axis_g) < 1e-9:
            raise RobotFileError(
                "the pulley axis must be a nonzero vector",
                source=source,
                field="pulley.axis",
                value=glob["axis"],
            )
    radius, axis = [], []
    for i, c in enumerate(cables, start=1):
        r = radius_g
        if "pulley_radius" in c:
            r = _number(c["pulley_radius"], source, f"cables[{i}].pulley_radius")
            if r < 0:
                raise RobotFileError(
                    "must be >= 0 [m] (0: no pulley on this cable)",
                    source=source,
                    field=f"cables[{i}].pulley_radius",
                    value=c["pulley_radius"],
                )
        ax = axis_g
        if "pulley_axis" in c:
            if r == 0:
                raise RobotFileError(
                    "a pulley axis without a pulley radius (set pulley_radius, or [pulley] radius)",
                    source=source,
                    field=f"cables[{i}].pulley_axis",
                    value=c["pulley_axis"],
                )
            field_name = f"cables[{i}].pulley_axis"
            ax = _frozen_array(c["pulley_axis"], (3,), source=source, field_name=field_name)
            if np.linalg.norm(ax) < 1e-9:
                raise RobotFileError(
                    "the pulley axis must be a nonzero vector",
                    source=source,
                    field=field_name,
                    value=c["pulley_axis"],
                )
        radius.append(r)
        axis.append(list(ax))
    if not any(r > 0 for r in radius):
        return None
    return Pulleys(radius=radius, axis=axis, source=source)


def loads_from_table(table: Any, source: str | None) -> LoadSet:
    """The ``[loads]`` table: wrenches (K x 6) [N, N m], payload ``[MIN, MAX]`` [kg],
    payload_point (3) [m]; errors name the file, the field and the value."""
    tab = _check_keys(table, _LOADS_KEYS, "loads", source)
    raw = tab.get("wrenches", [])
    if not isinstance(raw, list):
        raise RobotFileError(
            "must be an array of [FX, FY, FZ, MX, MY, MZ] arrays",
            source=source,
            field="loads.wrenches",
            value=raw,
        )
    for i, row in enumerate(raw, start=1):
        _frozen_array(row, (6,), source=source, field_name=f"loads.wrenches[{i}]")
    payload = tab.get("payload")
    if payload is not None:
        pair = _frozen_array(payload, (2,), source=source, field_name="loads.payload")
        if not 0.0 <= pair[0] <= pair[1]:
            raise RobotFileError(
                "expected [MIN, MAX] with 0 <= MIN <= MAX [kg]",
                source=source,
                field="loads.payload",
                value=payload,
            )
    point = tab.get("payload_point", [0.0, 0.0, 0.0])
    _frozen_array(point, (3,), source=source, field_name="loads.payload_point")
    try:
        return LoadSet(wrenches=raw, payload=payload, payload_point=point)
    except InputError as err:  # (the magnitudes of the wrenches and the payload)
        raise RobotFileError(str(err), source=source, field="loads") from err


def available_robots() -> list[str]:
    """Names of the embedded robots."""
    folder = resources.files("cdpr_ws") / "robots"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def robot_from_toml(text: str, source: str | None = None) -> Robot:
    """Build a :class:`Robot` from robot-file text (``Robot.to_toml()`` round-trips).

    Raises:
        RobotFileError: invalid TOML or a malformed robot (names ``source``).
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise RobotFileError(f"invalid TOML: {err}", source=source) from err
    return robot_from_dict(data, source=source)


def load_robot(path_or_name: str | Path = "craft") -> Robot:
    """Load a robot from a TOML file, or an embedded robot by name (default ``craft``).

    Raises:
        UnknownNameError: neither a file nor an embedded robot of that name exists.
        RobotFileError: the file is malformed; the message names the file, field and value.
    """
    text_source = str(path_or_name)
    path = Path(path_or_name)
    if path.suffix == ".toml" or path.exists() or "/" in text_source:
        if not path.is_file():
            raise RobotFileError("no such robot file", source=text_source)
        try:
            raw = path.read_bytes()
        except OSError as err:
            raise RobotFileError(
                f"cannot read the file: {err.strerror or err}", source=text_source
            ) from err
        source = text_source
    else:
        names = available_robots()
        if text_source not in names:
            raise UnknownNameError("robot", text_source, names)
        raw = (resources.files("cdpr_ws") / "robots" / f"{text_source}.toml").read_bytes()
        source = f"<embedded {text_source}.toml>"
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise RobotFileError("not UTF-8 text", source=source) from err
    except tomllib.TOMLDecodeError as err:
        raise RobotFileError(f"invalid TOML: {err}", source=source) from err
    return robot_from_dict(data, source=source)
