"""Measurements for the stop tests that a real contact would give (not a test module)."""

from __future__ import annotations

import numpy as np

from cdpr_ws.model import get_model


def hand(robot, pose, tau, cable, value, angle=0.15):
    """Tensions [N] of the platform held at ``pose`` with cable (1..m) bent by a hand
    to read ``value``: it pulls along its anchor's direction turned by ``angle`` [rad]
    (horizontally); the other cables balance it (least change from ``tau``). The
    platform's equilibrium then holds with the bent cable, as it does for a real push."""
    k = cable - 1
    st = get_model(robot).statics(np.asarray(pose, dtype=float)[None])
    w, w_g = st.W[0], st.w_g[0]
    u = w[:3, k]
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    u_bent = np.cos(angle) * u + np.sin(angle) * n
    r_b = robot.a[k] - st.lengths[0, k] * u - np.asarray(pose[:3])  # the anchor B_k
    others = [i for i in range(robot.m) if i != k]
    w_o = w[:, others]
    rhs = -(w_g + value * np.concatenate([u_bent, np.cross(r_b, u_bent)]))
    out = np.array(tau, dtype=float)
    out[others] = out[others] + np.linalg.lstsq(w_o, rhs - w_o @ out[others], rcond=None)[0]
    out[k] = value
    return out
