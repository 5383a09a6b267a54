"""The platform orientation, numerically: R = Rz(yaw) Ry(pitch) Rx(roll).

The pose convention of every cdpr_ws module (docs/conventions.md): roll about the base
x axis, then pitch about the base y axis, then yaw about the base z axis [rad]. The
symbolic (CasADi) twin lives in :mod:`cdpr_ws.model`; this numpy version sits in the
foundation layer so that modules below the model (``sets``) can rotate too.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rotation_matrix"]


def rotation_matrix(
    roll: float | np.ndarray, pitch: float | np.ndarray, yaw: float | np.ndarray
) -> np.ndarray:
    """Numeric R = Rz(yaw) Ry(pitch) Rx(roll) [rad]; broadcasts, returns (..., 3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    r = np.empty((*np.broadcast(cr, cp, cy).shape, 3, 3))
    r[..., 0, 0] = cy * cp
    r[..., 0, 1] = cy * sp * sr - sy * cr
    r[..., 0, 2] = cy * sp * cr + sy * sr
    r[..., 1, 0] = sy * cp
    r[..., 1, 1] = sy * sp * sr + cy * cr
    r[..., 1, 2] = sy * sp * cr - cy * sr
    r[..., 2, 0] = -sp
    r[..., 2, 1] = cp * sr
    r[..., 2, 2] = cp * cr
    return r
