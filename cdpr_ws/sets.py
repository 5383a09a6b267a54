"""Load sets and orientation sets: the wrenches and orientations a pose must hold.

A pose is in the static feasible workspace of a **load set** when tensions within the
bounds balance every wrench of the set, and in the total-orientation workspace of an
**orientation set** when it is feasible at every sampled orientation. Both are given by
finitely many vertices (wrenches) and samples (orientations) that the feasibility
kernels test one after the other, keeping the least margin.

Load set (docs/workspace.md, "Load sets"): the convex hull of one or more external
wrenches ``w_i = (f, m)`` [N, N m] (force and moment at the platform origin, in the
world frame), plus a payload of mass in ``[p_min, p_max]`` [kg] at a point ``q`` of the
platform (platform frame [m]). The total external wrench at a vertex is

    w_ext = w_g(R) + w_i + p [0, 0, -p g; (R q) x (0, 0, -g)],   p in {p_min, p_max}.

The wrenches a pose can balance with tensions in a box form a convex set (a zonotope,
the image of the box under -W), so a convex load set is held iff its vertices are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError
from .rotation import rotation_matrix

if TYPE_CHECKING:  # pragma: no cover
    from .robot import Robot

__all__ = [
    "MAX_LOAD",
    "MAX_ORIENTATIONS",
    "MAX_PAYLOAD",
    "LoadSet",
    "OrientationSet",
    "check_angles",
]

MAX_LOAD = 1e12
"""[N, N m] The largest magnitude a load-set wrench component may have: a force of a
hundred million tonnes is a typing or unit mistake, and products of larger numbers
overflow in the statics (1e308 squared)."""

MAX_PAYLOAD = 1e9
"""[kg] The largest payload mass a load set may have (its weight stays below MAX_LOAD)."""

ANGLE_LIMIT = math.pi
"""[rad] Roll and pitch of an orientation box must lie in [-pi, pi] (a yaw range in
[-2 pi, 2 pi]): angles are radians, and 10 is almost surely 10 degrees."""

MAX_ORIENTATIONS = 10_000
"""Most orientations an orientation set may sample (the cost is linear in their
number: 21 samples per axis are already 9,261 workspace evaluations)."""


def _numbers(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A read-only float array of ``shape``, rejecting strings and booleans."""

    def bad(v: Any) -> bool:
        if isinstance(v, (list, tuple)):
            return any(bad(u) for u in v)
        return isinstance(v, (bool, np.bool_, str, bytes))

    if bad(value) or (isinstance(value, np.ndarray) and value.dtype.kind not in "iuf"):
        raise InputError(f"{name}: expected numbers, got {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as err:
        raise InputError(f"{name}: expected numbers, got {value!r}") from err
    if arr.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers, got {value!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class LoadSet:
    """External wrenches and a payload mass range that every pose must hold.

    Attributes:
        wrenches: (K, 6) [N, N m], K >= 0: external wrenches (force, moment at the
            platform origin, world frame), the vertices of a convex set of wrenches
            (none: no external wrench beyond gravity and the payload).
        payload: ``(p_min, p_max)`` [kg], 0 <= p_min <= p_max, or None.
        payload_point: where the payload acts, platform frame (3,) [m].

    Raises:
        InputError: malformed values (the message names the field and the value).
    """

    wrenches: Any = field(default_factory=lambda: np.zeros((0, 6)))
    payload: Any = None
    payload_point: Any = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        raw = self.wrenches
        count = len(raw) if isinstance(raw, (list, tuple, np.ndarray)) else -1
        if count == 0:  # no wrench: np.array([]) would have shape (0,)
            wrenches = np.zeros((0, 6))
            wrenches.setflags(write=False)
        else:
            wrenches = _numbers(raw, (max(count, 0), 6), "loads.wrenches")
            big = np.argwhere(np.abs(wrenches) > MAX_LOAD)
            if big.size:
                i, k = (int(v) for v in big[0])
                raise InputError(
                    f"loads.wrenches[{i + 1}]: component {k + 1} is {wrenches[i, k]:g} N or "
                    f"N m, beyond the {MAX_LOAD:g} this toolkit accepts (a unit mistake?)"
                )
        point = _numbers(self.payload_point, (3,), "loads.payload_point")
        payload = None
        if self.payload is not None:
            pair = _numbers(self.payload, (2,), "loads.payload")
            if not 0.0 <= pair[0] <= pair[1]:
                raise InputError(
                    f"loads.payload: expected 0 <= MIN <= MAX [kg], got {pair.tolist()}"
                )
            if pair[1] > MAX_PAYLOAD:
                raise InputError(
                    f"loads.payload: {pair[1]:g} kg is beyond the {MAX_PAYLOAD:g} kg this "
                    "toolkit accepts (a unit mistake?)"
                )
            payload = (float(pair[0]), float(pair[1]))
        object.__setattr__(self, "wrenches", wrenches)
        object.__setattr__(self, "payload", payload)
        object.__setattr__(self, "payload_point", point)

    @property
    def empty(self) -> bool:
        """True when the set adds nothing to gravity (no wrench, no payload)."""
        return self.wrenches.shape[0] == 0 and (self.payload is None or self.payload[1] == 0)

    def payload_masses(self) -> list[float]:
        """The payload's vertex masses [kg]: ``[p_min, p_max]``, one when equal, [0] for none."""
        if self.payload is None:
            return [0.0]
        lo, hi = self.payload
        return [lo] if lo == hi else [lo, hi]

    @property
    def n_vertices(self) -> int:
        """Number of vertex wrenches: max(K, 1) x (payload vertices)."""
        return max(self.wrenches.shape[0], 1) * len(self.payload_masses())

    def vertices(self, robot: Robot, rpy: object = (0.0, 0.0, 0.0)) -> np.ndarray:
        """Total external wrenches [N, N m] at orientation ``rpy`` [rad]: gravity (with
        the robot's centre of mass) plus every combination of a wrench and a payload
        vertex (see the module docstring). ``rpy`` (3,) gives (V, 6), (N, 3) gives
        (V, N, 6)."""
        angles = np.asarray(rpy, dtype=float)
        rot = rotation_matrix(angles[..., 0], angles[..., 1], angles[..., 2])  # (..., 3, 3)
        g = robot.gravity

        def weight(mass: float, point: np.ndarray) -> np.ndarray:
            force = np.broadcast_to([0.0, 0.0, -mass * g], (*angles.shape[:-1], 3))
            arm = rot @ np.asarray(point, dtype=float)
            return np.concatenate([force, np.cross(arm, force)], axis=-1)

        base = weight(robot.mass, robot.com)
        extra = self.wrenches if self.wrenches.shape[0] else np.zeros((1, 6))
        out = [
            base + w + weight(p, self.payload_point)
            for w, p in product(extra, self.payload_masses())
        ]
        return np.array(out)

    def to_dict(self) -> dict[str, Any]:
        """The ``[loads]`` table of a robot file (docs/robot-file.md)."""
        out: dict[str, Any] = {"wrenches": self.wrenches.tolist()}
        if self.payload is not None:
            out["payload"] = list(self.payload)
            out["payload_point"] = self.payload_point.tolist()
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-ready description, with the number of vertices."""
        return {**self.to_dict(), "vertices": self.n_vertices}


def check_angles(rpy: Any, name: str) -> None:
    """Raise InputError when roll or pitch [rad] lies beyond +-pi or yaw beyond +-2 pi
    (:data:`ANGLE_LIMIT`): angles are radians, and a value such as 10 was meant in
    degrees. The message names ``name``, the axis and the value, with the value in
    degrees converted to radians as a hint."""
    for value, axis in zip(
        np.asarray(rpy, dtype=float).reshape(3), ("roll", "pitch", "yaw"), strict=True
    ):
        limit = 2 * ANGLE_LIMIT if axis == "yaw" else ANGLE_LIMIT
        if not abs(value) <= limit + 1e-12:
            raise InputError(
                f"{name}: {axis} {value:g} rad is beyond {'2 pi' if axis == 'yaw' else 'pi'} "
                f"({math.degrees(value):.4g} degrees); angles are in radians: {value:g} "
                f"degrees is {math.radians(value):.4g} rad"
            )


def _axis_samples(lo: float, hi: float, n: int) -> np.ndarray:
    return np.array([lo]) if lo == hi else np.linspace(lo, hi, n)


@dataclass(frozen=True, eq=False)
class OrientationSet:
    """A box of orientations, sampled on a grid with ``samples`` points per axis,
    corners included (an axis of zero width gets one sample).

    Attributes:
        box: ``(r0, r1, p0, p1, y0, y1)`` [rad], roll, pitch, yaw ranges.
        samples: points per axis, >= 2.

    A pose is kept when it is feasible at every sample; an infeasible orientation
    between samples can be missed (docs/workspace.md, "Orientation sets").
    """

    box: Any
    samples: int = 3

    def __post_init__(self) -> None:
        box = _numbers(self.box, (6,), "orientation box")
        for k, axis in zip(range(0, 6, 2), ("roll", "pitch", "yaw"), strict=True):
            if not box[k] <= box[k + 1]:
                raise InputError(
                    f"orientation box: {axis} range [{box[k]:g}, {box[k + 1]:g}] rad is decreasing"
                )
        check_angles(box[0::2], "orientation box")
        check_angles(box[1::2], "orientation box")
        if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)):
            raise InputError(f"orientation samples: expected an integer, got {self.samples!r}")
        if self.samples < 2:
            raise InputError(f"orientation samples must be >= 2 per axis, got {self.samples}")
        count = math.prod(1 if box[k] == box[k + 1] else int(self.samples) for k in (0, 2, 4))
        if count > MAX_ORIENTATIONS:
            raise InputError(
                f"orientation set of {self.samples} samples per axis has {count} "
                f"orientations, more than the maximum {MAX_ORIENTATIONS}"
            )
        object.__setattr__(self, "box", box)
        object.__setattr__(self, "samples", int(self.samples))

    def orientations(self) -> np.ndarray:
        """The sampled (roll, pitch, yaw) (K, 3) [rad], roll slowest."""
        axes = [_axis_samples(self.box[k], self.box[k + 1], self.samples) for k in (0, 2, 4)]
        grid = np.meshgrid(*axes, indexing="ij")
        return np.stack([g.reshape(-1) for g in grid], axis=1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "box": self.box.tolist(),
            "samples": self.samples,
            "count": int(self.orientations().shape[0]),
        }
