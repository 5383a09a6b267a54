"""The one column set of every release and retreat output (CSV and JSON tables).

A controller author reads an in-place release (:mod:`cdpr_ws.release`) and a retreat
(:mod:`cdpr_ws.retreat`) with the same loader: both tables have the columns of
:func:`plan_columns`, in that order, and both CSV files open with ``#`` lines that give
the units, the tension and motion limits, the target and the sampling
(:func:`plan_comments`). docs/release.md, "Output files", shows a loader.

Columns (m cables; the last two groups only when the robot has a [drive] table):

    t, s, t_max_k                          time [s], profile [-], cable k's bound [N]
    tau_1..tau_m, lam_1, lam_2, found      tensions [N], lambda [N], 1/0
    x, y, z, roll, pitch, yaw              pose [m, rad]
    x_dot .. yaw_dot, x_ddot .. yaw_ddot   pose rates [m/s, rad/s], [m/s^2, rad/s^2]
    l_1..l_m                               cable lengths [m]
    gamma_ff_1..gamma_ff_m, q_1..q_m       feed-forward torques [N m], drum angles [rad]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drive import WinchModel
from .model import get_model

__all__ = [
    "PLAN_COLUMNS_DOC",
    "POSE_NAMES",
    "PlanKinematics",
    "first_rise",
    "plan_columns",
    "plan_comments",
    "plan_kinematics",
    "plan_table",
    "tau_rise_again",
    "tension_limits",
]

POSE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
"""The six pose coordinates, in the order of the model's poses."""

PLAN_COLUMNS_DOC = {
    "t": "time since the collision (release start) [s]",
    "s": "release profile s(t) [-]",
    "t_max_k": "upper bound of the released cable k at t [N] (after a partial floor)",
    "tau_i": "tension of cable i = 1..m [N] (nan where not found)",
    "lam_1, lam_2": "null-space coordinates lambda [N], tau = tau_p + N lambda",
    "found": "1 if a feasible tension distribution exists at t, else 0",
    "x, y, z, roll, pitch, yaw": "platform pose [m, rad] (roll-pitch-yaw, docs/conventions.md)",
    "x_dot .. yaw_dot": "time derivatives of the six pose coordinates [m/s, rad/s]",
    "x_ddot .. yaw_ddot": "second time derivatives of the pose coordinates [m/s^2, rad/s^2]",
    "l_i": "length of cable i, exit point to platform anchor (the model's |A_i B_i|) [m]",
    "gamma_ff_i": "feed-forward torque r_d,i tau_i of cable i [N m] (only with a [drive])",
    "q_i": "drum angle of cable i that gives tau_i at l_i (WinchModel: zero at the home "
    "pose, unloaded; > 0 winds in) [rad] (only with a [drive])",
}
"""What each column is, with its unit (the CSV header lines and the JSON ``columns_doc``)."""


def plan_columns(m: int, has_drive: bool) -> list[str]:
    """Column names of a release or retreat table for ``m`` cables, in order."""
    cols = ["t", "s", "t_max_k", *(f"tau_{i + 1}" for i in range(m)), "lam_1", "lam_2"]
    cols += ["found", *POSE_NAMES, *(f"{n}_dot" for n in POSE_NAMES)]
    cols += [f"{n}_ddot" for n in POSE_NAMES]
    cols += [f"l_{i + 1}" for i in range(m)]
    if has_drive:
        cols += [f"gamma_ff_{i + 1}" for i in range(m)] + [f"q_{i + 1}" for i in range(m)]
    return cols


@dataclass(frozen=True, eq=False)
class PlanKinematics:
    """Cable lengths and, with a drive, feed-forward torques and drum angles of a plan.

    Attributes:
        lengths: (N, m) cable lengths [m].
        gamma_ff: (N, m) r_d tau [N m], or None without a [drive].
        drum_angle: (N, m) drum angles [rad], or None without a [drive].
    """

    lengths: np.ndarray
    gamma_ff: np.ndarray | None
    drum_angle: np.ndarray | None


def plan_kinematics(robot, poses: np.ndarray, tau: np.ndarray) -> PlanKinematics:
    """Lengths [m] at ``poses`` (N, 6), and with a drive r_d tau [N m] and the drum angles
    [rad] that give the tensions ``tau`` (N, m) [N] there (NaN where tau is NaN)."""
    lengths = get_model(robot).cable_lengths(poses)
    if robot.drive is None:
        return PlanKinematics(lengths, None, None)
    winch = WinchModel.from_robot(robot)
    gamma = tau * np.asarray(robot.drive.drum_radius, dtype=float)[None, :]
    return PlanKinematics(lengths, gamma, winch.angles(lengths, tau))


def plan_table(
    *,
    t: np.ndarray,
    s: np.ndarray,
    t_max_k: np.ndarray,
    tau: np.ndarray,
    lam: np.ndarray,
    found: np.ndarray,
    pose: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    kin: PlanKinematics,
) -> np.ndarray:
    """(N, len(plan_columns)) float table (found as 0/1). ``pose``, ``velocity`` and
    ``acceleration`` are (N, 6) [m, rad and their rates]."""
    parts = [t[:, None], s[:, None], t_max_k[:, None], tau, lam, found[:, None].astype(float)]
    parts += [pose, velocity, acceleration, kin.lengths]
    if kin.gamma_ff is not None:
        parts += [kin.gamma_ff, kin.drum_angle]
    return np.hstack(parts)


def _numbers(values) -> str:
    return " ".join(f"{float(v):g}" for v in values)


def plan_comments(
    *,
    title: str,
    robot_name: str,
    robot_digest: str,
    cable: int,
    start_pose: np.ndarray,
    target: str,
    sampling: str,
    limits: list[str],
    outcome: str,
) -> list[str]:
    """The ``#`` lines above a plan's CSV header: what it is, the robot, the released
    cable, the start pose, the target, the limits, the sampling, the outcome, and every
    column with its unit."""
    return [
        title,
        f"robot: {robot_name} (model digest {robot_digest})",
        f"released cable: {cable}; start pose [x y z roll pitch yaw] [m, rad]: "
        f"{' '.join(repr(float(v)) for v in start_pose)}",
        f"target: {target}",
        *(f"limits: {line}" for line in limits),
        f"samples: {sampling}",
        f"outcome: {outcome}",
        *(f"{name}: {doc}" for name, doc in PLAN_COLUMNS_DOC.items()),
        "read: skip the lines that start with '#' (pandas: comment='#'); docs/release.md",
    ]


def tension_limits(t_min: np.ndarray, t_max: np.ndarray) -> list[str]:
    """The header's tension-limit lines [N]."""
    return [f"t_min [N]: {_numbers(t_min)}", f"t_max [N]: {_numbers(t_max)}"]


def tau_rise_again(t: np.ndarray, tau_k: np.ndarray) -> tuple[float, float | None]:
    """How far the released cable's tension climbs back above its lowest value so far.

    Returns ``(rise, t_rise)``: the largest tau_k(t_j) - min_{i <= j} tau_k(t_i) [N] over
    the found samples (0 when tau_k never rises), and the time [s] of that sample (None
    when it does not rise). A rise presses a caught hand again (docs/release.md).
    """
    ok = np.isfinite(tau_k)
    if not ok.any():
        return 0.0, None
    tk, tt = tau_k[ok], t[ok]
    rise = tk - np.minimum.accumulate(tk)
    j = int(np.argmax(rise))
    return (float(rise[j]), float(tt[j])) if rise[j] > 0.0 else (0.0, None)


def first_rise(t: np.ndarray, tau_k: np.ndarray, tol: float) -> float | None:
    """First time [s] where tau_k is more than ``tol`` [N] above its lowest value so far
    (over the found samples), or None when it never is."""
    ok = np.isfinite(tau_k)
    if not ok.any():
        return None
    tk, tt = tau_k[ok], t[ok]
    up = np.nonzero(tk - np.minimum.accumulate(tk) > tol)[0]
    return float(tt[up[0]]) if up.size else None
