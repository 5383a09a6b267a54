"""The 3-D scene: the frame, the platform box and the cables (no physics here).

Geometry follows the library's conventions (docs/conventions.md): the base frame has
z up; the pose is ``x = (x, y, z, roll, pitch, yaw)`` [m, rad] with
``R = Rz(yaw) Ry(pitch) Rx(roll)``; cable i runs from the exit point A_i (base frame)
to the anchor ``B_i = p + R b_i``.

Every node belongs to one session (one tab, or the server when no client is given), so
each tab shows its own pose, and lives under the session's root ``/cdpr``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from cdpr_ws.model import get_model, rotation_matrix
from cdpr_ws.robot import Robot

from .colors import INFEASIBLE_COLOR, display_colors, tension_colors

__all__ = [
    "CAMERA_PRESETS",
    "CableScene",
    "add_axes",
    "add_frame",
    "anchor_points",
    "axis_ticks",
    "cable_segments",
    "camera_preset",
    "frame_box",
    "frame_edges",
    "pose_transform",
]

PLATFORM_COLOR = (120, 150, 190)
"""RGB of the platform box at a feasible pose."""

FRAME_COLOR = (90, 90, 90)
"""RGB of the frame edges."""

CABLE_THICKNESS = 4.0
"""Cable line width [screen pixels]."""


def frame_box(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The frame's box: the exit points' footprint from the floor (z = 0) to the highest
    exit point, as (lower corner (3,), upper corner (3,)) [m]."""
    lo = robot.a.min(axis=0).copy()
    hi = robot.a.max(axis=0).copy()
    lo[2] = min(0.0, lo[2])
    return lo, hi


def frame_edges(robot: Robot) -> np.ndarray:
    """The 12 edges of :func:`frame_box` as segments, (12, 2, 3) [m]."""
    lo, hi = frame_box(robot)
    corners = np.array(
        [[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    )
    pairs = []
    for i in range(8):
        for j in range(i + 1, 8):
            if np.count_nonzero(corners[i] != corners[j]) == 1:
                pairs.append((i, j))
    return np.stack([corners[[i, j]] for i, j in pairs])


def anchor_points(robot: Robot, pose: np.ndarray) -> np.ndarray:
    """Platform anchor points B_i = p + R b_i in the base frame, (m, 3) [m]."""
    pose = np.asarray(pose, dtype=float)
    rot = rotation_matrix(pose[3], pose[4], pose[5])
    return pose[:3] + robot.b @ rot.T


def cable_segments(robot: Robot, pose: np.ndarray) -> np.ndarray:
    """Cable i as the segment [A_i, B_i], (m, 2, 3) [m]; with pulleys its free segment
    [C_i, B_i] from the point where it leaves its pulley (docs/workspace.md#pulleys)."""
    start = robot.a
    if robot.pulleys is not None:
        start = get_model(robot).exit_points(pose)[0][0]
    return np.stack([start, anchor_points(robot, pose)], axis=1)


def pose_transform(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (3,) [m], unit quaternion wxyz (4,)) of the platform at ``pose``."""
    pose = np.asarray(pose, dtype=float)
    rot = rotation_matrix(pose[3], pose[4], pose[5])
    return pose[:3].copy(), vtf.SO3.from_matrix(rot).wxyz


def add_frame(scene: viser.SceneApi, robot: Robot, prefix: str = "/cdpr/frame") -> list[Any]:
    """Draw the frame: exit points (with their cable numbers 1..m), the frame box
    edges and a floor grid. Returns the nodes."""
    lo, hi = frame_box(robot)
    size = hi - lo
    centre = 0.5 * (lo + hi)
    grid = scene.add_grid(
        f"{prefix}/floor",
        width=float(size[0]) + 1.0,
        height=float(size[1]) + 1.0,
        plane="xy",
        cell_size=0.5,
        section_size=1.0,
        position=(float(centre[0]), float(centre[1]), float(lo[2])),
    )
    edges = scene.add_line_segments(
        f"{prefix}/edges",
        points=frame_edges(robot).astype(np.float32),
        colors=FRAME_COLOR,
        thickness=2.0,
        thickness_units="screen",
    )
    exits = scene.add_point_cloud(
        f"{prefix}/exit_points",
        points=robot.a.astype(np.float32),
        colors=(20, 20, 20),
        point_size=0.04,
        point_shape="circle",
        precision="float32",
    )
    nodes = [grid, edges, exits]
    for i, a in enumerate(robot.a):
        label = scene.add_label(
            f"{prefix}/labels/A{i + 1}",
            str(i + 1),
            position=tuple(float(v) for v in a + np.array([0.0, 0.0, 0.08])),
            anchor="bottom-center",
        )
        nodes.append(label)
    return nodes


AXIS_COLOR = (60, 60, 60)
"""RGB of the axes and their ticks."""

TICK_STEP = 0.5
"""Spacing of the axes' ticks [m]; every second one is labelled."""


def axis_ticks(lo: float, hi: float, step: float = TICK_STEP) -> np.ndarray:
    """The tick positions [m] of an axis from ``lo`` to ``hi`` [m]: the multiples of
    ``step`` in [lo, hi]."""
    first = np.ceil(lo / step - 1e-9)
    last = np.floor(hi / step + 1e-9)
    return np.arange(first, last + 1) * step


def add_axes(scene: viser.SceneApi, robot: Robot, prefix: str) -> list[Any]:
    """Axes x, y, z along three edges of the frame box from its lowest corner, with a
    tick every 0.5 m and a label every metre ("x 1 m"), so lengths read off in metres.
    Returns the nodes."""
    lo, hi = frame_box(robot)
    size = float(np.max(hi - lo))
    tick = 0.02 * size
    segs = []
    nodes: list[Any] = []
    out = {
        0: np.array([0.0, -1.0, 0.0]),
        1: np.array([-1.0, 0.0, 0.0]),
        2: np.array([-1.0, -1.0, 0.0]),
    }
    for k, name in enumerate("xyz"):
        start = lo.copy()
        end = lo.copy()
        end[k] = hi[k]
        segs.append([start, end])
        direction = out[k] / np.linalg.norm(out[k])
        for n, t in enumerate(axis_ticks(lo[k], hi[k])):
            p = lo.copy()
            p[k] = t
            segs.append([p, p + tick * direction])
            labelled = abs(t / (2 * TICK_STEP) - round(t / (2 * TICK_STEP))) < 1e-6
            if labelled:
                nodes.append(
                    scene.add_label(
                        f"{prefix}/labels/{name}{n}",
                        f"{name} {t + 0.0:g} m",  # + 0.0: no "z -0 m"
                        position=tuple(float(v) for v in p + 3 * tick * direction),
                        anchor="center-center",
                        font_size_mode="screen",
                        font_screen_scale=0.7,
                    )
                )
    nodes.insert(
        0,
        scene.add_line_segments(
            f"{prefix}/lines",
            points=np.array(segs, dtype=np.float32),
            colors=AXIS_COLOR,
            thickness=1.5,
            thickness_units="screen",
        ),
    )
    return nodes


CAMERA_PRESETS = ("top", "front", "side")
"""Camera presets: from above (looking down z), from the front (looking along +y) and
from the side (looking along -x); "along the slice axis" picks one of them."""

PERSPECTIVE_FOV = 50.0
"""Vertical field of view of the presets [deg]."""

ORTHO_FOV = 2.0
"""Field of view of the near-orthographic view [deg]: a camera far away with a narrow
view, so parallel lines stay parallel to within a few per cent (viser has no
orthographic camera)."""


def camera_preset(robot: Robot, preset: str, ortho: bool = False) -> dict[str, Any]:
    """Camera (position (3,) [m], look_at (3,) [m], up (3,), fov [rad], far [m]) that
    shows the whole frame box from ``preset`` (:data:`CAMERA_PRESETS`); ``ortho``: the
    near-orthographic narrow view from far away."""
    lo, hi = frame_box(robot)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    view = {
        "top": (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
        "front": (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
        "side": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    }
    if preset not in view:
        from cdpr_ws.errors import UnknownNameError

        raise UnknownNameError("camera preset", preset, list(view))
    direction, up = view[preset]
    fov_deg = ORTHO_FOV if ortho else PERSPECTIVE_FOV
    fov = np.deg2rad(fov_deg)
    distance = 1.15 * radius / np.tan(0.5 * fov)
    return {
        "position": centre + distance * direction,
        "look_at": centre,
        "up": up,
        "fov": float(fov),
        "far": float(distance + 4.0 * radius),
    }


@dataclass
class CableState:
    """What the scene currently shows.

    Attributes:
        pose: platform pose (6,) [m, rad].
        tau: cable tensions (m,) [N], NaN when infeasible.
        found: a feasible tension distribution exists.
        rgb: the cables' sRGB colours on the scale (m, 3) uint8 (the line handle holds
            them converted by :func:`~cdpr_ws_viz.colors.display_colors`).
    """

    pose: np.ndarray
    tau: np.ndarray
    found: bool
    rgb: np.ndarray


class CableScene:
    """The platform box and the m cables of one session.

    Args:
        scene: a viser scene API (``server.scene`` or ``client.scene``).
        robot: the robot.
        prefix: scene-tree prefix of the nodes.
    """

    def __init__(self, scene: viser.SceneApi, robot: Robot, prefix: str = "/cdpr/robot") -> None:
        self.robot = robot
        m = robot.m
        self.platform = scene.add_box(
            f"{prefix}/platform",
            color=PLATFORM_COLOR,
            dimensions=tuple(float(v) for v in robot.platform_size),
            opacity=0.85,
        )
        self.cables = scene.add_line_segments(
            f"{prefix}/cables",
            points=np.zeros((m, 2, 3), dtype=np.float32),
            colors=np.zeros((m, 2, 3), dtype=np.uint8),
            thickness=CABLE_THICKNESS,
            thickness_units="screen",
        )
        self.state: CableState | None = None

    def show(self, pose: np.ndarray, tau: np.ndarray, found: bool) -> None:
        """Move the platform to ``pose`` (6,) [m, rad] and colour the cables by ``tau``
        (m,) [N] on the scale of :mod:`cdpr_ws_viz.colors`."""
        robot = self.robot
        pose = np.asarray(pose, dtype=float).copy()
        tau = np.asarray(tau, dtype=float).copy()
        colors = tension_colors(tau, robot.t_min, robot.t_max, found)
        position, wxyz = pose_transform(pose)
        self.platform.position = position
        self.platform.wxyz = wxyz
        self.platform.color = PLATFORM_COLOR if found else INFEASIBLE_COLOR
        self.cables.points = cable_segments(robot, pose).astype(np.float32)
        self.cables.colors = np.repeat(display_colors(colors)[:, None, :], 2, axis=1)
        self.state = CableState(pose=pose, tau=tau, found=bool(found), rgb=colors)

    def nodes(self) -> list[Any]:
        """The platform and cable nodes."""
        return [self.platform, self.cables]
