"""Independent numpy geometry for tests: the rotation, cable lengths and W written out
from docs/conventions.md, with no cdpr_ws.model in sight."""

from __future__ import annotations

import math

import numpy as np


def rot_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (docs/conventions.md) [-]."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def cable_lengths(robot, pose: np.ndarray) -> np.ndarray:
    """|A_i B_i| (m,) [m] of a robot without pulleys at one pose [m, rad]."""
    b = pose[:3] + (rot_rpy(*pose[3:]) @ robot.b.T).T
    return np.linalg.norm(robot.a - b, axis=1)


def wrench_matrix(robot, pose: np.ndarray) -> np.ndarray:
    """W = [u_i; (R b_i) x u_i] (6, m), u_i the unit vector from B_i to A_i."""
    rb = (rot_rpy(*pose[3:]) @ robot.b.T).T
    u = robot.a - (pose[:3] + rb)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.vstack([u.T, np.cross(rb, u).T])
