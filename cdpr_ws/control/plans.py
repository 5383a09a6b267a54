"""What a reaction reads, prepared at construction: the SFW scan, the RSFW table and the
planned retreats (docs/control.md#retreat)."""

from __future__ import annotations

import math
from bisect import bisect_left
from typing import Any

import numpy as np

from ..errors import InputError
from ..feasibility import classify_poses
from ..retreat import RetreatPlan, plan_retreat
from ..robot import Robot
from ..tension import solve_tensions
from .config import ControllerConfig


# ------------------------------------------------------------------------- retreat
class _RetreatTrack:
    """A retreat planned at construction, as the controller reads it: one row per
    control period, from the plan's (:class:`cdpr_ws.retreat.RetreatPlan`) time 0.

    Attributes:
        plan: the plan (its start pose is the hold pose it was planned from).
        x, xd, xdd: (N, 6) desired pose [m, rad] and its rates (pure translation).
        w: (N, 6) gravity + inertial wrench [N, N m]; tau: (N, m) the plan's tensions
            [N]; t_min_k, t_max_k: (N,) cable k's bounds [N]; s: (N,) the profile's rise [-] (the
            cable selector's s: cable k's corrector is gone once it is 1, even where the
            pose holds the bound up; keeping it pressed the hand harder, see
            docs/control.md#retreat).
        duration: time of the last row [s]; motion_time: end of the motion [s].
    """

    __slots__ = (
        "duration",
        "motion_time",
        "plan",
        "s",
        "start_bytes",
        "t_max_k",
        "t_min_k",
        "target_text",
        "tau",
        "w",
        "x",
        "xd",
        "xdd",
    )

    def __init__(self, plan: RetreatPlan) -> None:
        n = plan.samples
        self.plan = plan
        self.x = np.ascontiguousarray(plan.pose)
        zeros = np.zeros((n, 3))
        self.xd = np.hstack([plan.velocity, zeros])
        self.xdd = np.hstack([plan.acceleration, zeros])
        self.w = np.ascontiguousarray(plan.w_ext)
        self.tau = np.ascontiguousarray(plan.tau)
        self.t_max_k = plan.t_max_k.copy()
        lo = plan.t_min_k if plan.t_min_k is not None else np.full(n, plan.t_min[plan.cable - 1])
        self.t_min_k = np.minimum(lo, self.t_max_k)
        self.s = plan.s.copy()
        self.duration = float(plan.duration)
        self.motion_time = float(plan.motion_time)
        # what the start step compares and prints, prepared here (plain bytes and text)
        self.start_bytes = self.x[0].tobytes()
        self.target_text = ", ".join(f"{v:.3f}" for v in self.x[-1, :3])


_PLANS: dict[tuple, RetreatPlan | None] = {}
"""Retreat plans by (robot, bounds, pose, cable, limits, profile, f_adm, ES): shared by
the controllers of one process (a bench builds several for the same hold pose)."""


def _planned(robot: Robot, pose: np.ndarray, k: int, cfg: ControllerConfig, f_adm, es):
    """The found retreat plan of cable k (0-based) from ``pose`` (None: none found, or
    the pose is not in the SFW); cached in :data:`_PLANS`."""
    lim = cfg.retreat_limits
    prof = cfg.release_profile
    key = (
        robot.digest(),
        robot.t_min.tobytes(),
        robot.t_max.tobytes(),
        np.asarray(pose, dtype=float).tobytes(),
        k,
        tuple(sorted(lim.to_dict().items())),
        repr(prof),
        float(f_adm),
        float(es),
    )
    if key in _PLANS:
        return _PLANS[key]
    try:
        plan = plan_retreat(robot, pose, k + 1, lim, profile=prof, f_adm=f_adm, es=es)
    except InputError:  # the pose is not in the SFW: the SFW check stops first
        plan = None
    if plan is not None and not plan.found:
        plan = None
    if len(_PLANS) > 256:
        _PLANS.clear()
    _PLANS[key] = plan
    return plan


class Plans:
    """The tables a reaction reads, prepared at construction (no planning in the loop).

    Args:
        robot: the robot; trajectory: the desired trajectory; cfg: the settings;
        f_adm: admissible contact force [N]; es: ES of the thresholds [N];
        t_start: clock time of the first period [s].

    Attributes:
        t_sfw_exit: first time [s] the trajectory leaves the SFW (inf: never);
        sfw_stop_t: when the SFW stop must begin [s];
        rsfw: (table (n, m) bool, its start [s]) for a release controller, else None;
        retreats: per cable, the planned retreats (``release_mode="retreat"``, else None).
    """

    def __init__(
        self, robot: Robot, trajectory: Any, cfg: ControllerConfig, f_adm: float, es: float,
        t_start: float,
    ) -> None:  # fmt: skip
        self.robot = robot
        self.trajectory = trajectory
        self.config = cfg
        self.m = robot.m
        self.t_max = robot.t_max.copy()
        self.f_adm = f_adm
        self.detector_es = es
        self.t_sfw_exit, self.sfw_stop_t = self.scan_sfw(t_start)
        self.rsfw = self.rsfw_table(t_start) if cfg.reaction == "release" else None
        self.rsfw_layout, self.rsfw_bad = self.rsfw_index()
        self.retreat_stride = 1
        self.retreats = self.retreat_table()

    def stop_time(self, speed: Any) -> Any:
        """Deceleration time [s] of a controlled stop at desired speed(s) [m/s]."""
        cfg = self.config
        return np.maximum(cfg.stop_decel, 1.5 * np.asarray(speed) / cfg.stop_acceleration)

    def horizon(self) -> float:
        """Trajectory time [s] that covers every pose of the trajectory: its duration,
        or for an endless one its ramp and one period (the motion repeats after it)."""
        traj = self.trajectory
        horizon = float(traj.duration)
        if not math.isfinite(horizon):
            horizon = float(getattr(traj, "period", 0.0)) + float(getattr(traj, "ramp", 0.0))
        return max(horizon, 0.0)

    def contact_poses(self) -> np.ndarray:
        """Poses every 0.1 s over the trajectory's :meth:`_horizon` (one period of an
        endless trajectory), for the reachable-contact thresholds."""
        traj = self.trajectory
        horizon = self.horizon()
        ts = np.linspace(0.0, horizon, max(2, int(horizon / 0.1) + 1))
        return np.array([traj.sample(float(t))[0] for t in ts])

    def rsfw_table(self, t_start: float) -> tuple[np.ndarray, float]:
        """(rows (n, m) bool: the trajectory's pose every ``sfw_check_dt`` from t_start
        over its :meth:`_horizon` is in RSFW_k (column k), its first time [s]): what
        the release decision reads, prepared before any release."""
        dt = self.config.sfw_check_dt
        n = math.ceil(self.horizon() / dt) + 1
        ts = t_start + np.arange(n) * dt
        poses = np.array([self.trajectory.sample(float(t))[0] for t in ts])
        ok = np.all(np.isfinite(poses), axis=1)
        table = np.zeros((n, self.m), dtype=bool)
        if ok.any():
            table[ok] = classify_poses(self.robot, poses[ok], release_map=False).rsfw
        return table, float(t_start)

    def rsfw_index(self) -> tuple[tuple, list[list[int]]]:
        """The RSFW table as the release decision reads it: (start [s], dt [s], rows,
        first row of the period, rows per period (0: not endless)) and per cable the
        running count of rows outside RSFW_k (plain ints)."""
        if self.rsfw is None:
            return (0.0, 1.0, 1, 0, 0), [[0, 1] for _ in range(self.m)]
        table, start = self.rsfw
        dt = self.config.sfw_check_dt
        n = table.shape[0]
        traj = self.trajectory
        period = float(getattr(traj, "period", 0.0))
        first, span = 0, 0
        if not math.isfinite(traj.duration) and period > 0:
            first = math.ceil(float(getattr(traj, "ramp", 0.0)) / dt)
            span = max(n - 1 - first, 1)
        counts = np.concatenate((np.zeros((1, self.m), int), np.cumsum(~table, axis=0)))
        return (start, dt, n, first, span), [counts[:, k].tolist() for k in range(self.m)]

    def rsfw_over(self, k: int, t0: float, t1: float) -> bool:
        """Every pose of the trajectory over trajectory times t0 to t1 [s] is in RSFW_k,
        by the RSFW table (the samples inside and the two around; an endless
        trajectory's times mapped onto its one period, a finite one's clamped to its
        ends). O(1) in plain Python: the table's per-cable running counts of poses
        outside RSFW_k (``_rsfw_bad``)."""
        start, dt, n, first, span = self.rsfw_layout
        i0 = max(math.floor((t0 - start) / dt), 0)
        i1 = max(math.ceil((t1 - start) / dt), 0)
        if span and i1 > n - 1:  # endless: map onto the period (rows first..n-1)
            if i1 - i0 >= span:
                i0, i1 = first, n - 1
            else:
                i0 = first + (i0 - first) % span if i0 > n - 1 else i0
                i1 = first + (i1 - first) % span
        bad = self.rsfw_bad[k]
        if i1 < i0:  # wrapped: [i0, n-1] and [first, i1]
            return bad[n] - bad[i0] == 0 and bad[i1 + 1] - bad[first] == 0
        i0, i1 = min(i0, n - 1), min(i1, n - 1)
        return bad[i1 + 1] - bad[i0] == 0

    def table_row(self, t: float) -> int:
        """The RSFW table's row of trajectory time t [s] (nearest; an endless
        trajectory's time mapped onto its period, a finite one's clamped)."""
        start, dt, n, first, span = self.rsfw_layout
        i = max(int((t - start) / dt + 0.5), 0)
        if span and i > n - 1:
            i = first + (i - first) % span
        return min(i, n - 1)

    def retreat_table(self) -> list[tuple[list[int], list[_RetreatTrack | None]]] | None:
        """Per cable k, (rows of the RSFW table a retreat was planned from, their tracks
        (None: no retreat found from there)), for ``release_mode="retreat"`` (else
        None): the rows outside RSFW_k every ``retreat_table_step`` and both ends of
        every run of such rows, one plan per distinct pose (a trajectory at rest: one
        per cable); plans are shared through :data:`_PLANS`."""
        cfg = self.config
        if cfg.reaction != "release" or cfg.release_mode != "retreat" or self.rsfw is None:
            return None
        table, start = self.rsfw
        dt = cfg.sfw_check_dt
        stride = max(1, round(cfg.retreat_table_step / dt))
        poses: dict[int, np.ndarray] = {}
        out: list[tuple[list[int], list[_RetreatTrack | None]]] = []
        for k in range(self.m):
            bad = ~table[:, k]
            if not math.isfinite(self.t_max[k]) or not bad.any():
                out.append(([], []))
                continue
            edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
            rows = set((np.flatnonzero(bad[::stride]) * stride).tolist())
            rows |= set(edges[0::2].tolist()) | set((edges[1::2] - 1).tolist())
            picked = sorted(int(r) for r in rows)
            by_pose: dict[bytes, _RetreatTrack | None] = {}
            tracks: list[_RetreatTrack | None] = []
            for r in picked:
                if r not in poses:
                    poses[r] = np.asarray(self.trajectory.sample(start + r * dt)[0], dtype=float)
                key = poses[r].tobytes()
                if key not in by_pose:
                    plan = _planned(self.robot, poses[r], k, cfg, self.f_adm, self.detector_es)
                    by_pose[key] = None if plan is None else _RetreatTrack(plan)
                tracks.append(by_pose[key])
            out.append((picked, tracks))
        self.retreat_stride = stride
        return out

    def retreat_track(self, k: int, t_hold: float) -> _RetreatTrack | None:
        """The retreat of cable k planned from the table row nearest to the hold pose at
        trajectory time t_hold [s] (None: none within ``retreat_table_step``)."""
        if self.retreats is None:
            return None
        rows, tracks = self.retreats[k]
        if not rows:
            return None
        r = self.table_row(t_hold)
        j = bisect_left(rows, r)
        best, gap = -1, self.retreat_stride + 1
        for jj in (j - 1, j):
            if 0 <= jj < len(rows) and abs(rows[jj] - r) < gap:
                best, gap = jj, abs(rows[jj] - r)
        return tracks[best] if best >= 0 else None

    def hold_window(self, t: float) -> tuple[float, float]:
        """Trajectory times [s] over which a release decided at clock time t holds cable
        k at t_min: from s = 1 (the end of the profile's rise) to the hold pose, where
        the decelerated trajectory comes to rest (t + release_decel / 2)."""
        T = self.config.release_decel
        u = min(max(self.config.release_profile.rise / T, 0.0), 1.0)
        return t + T * (u - u**3 + 0.5 * u**4), t + 0.5 * T

    def scan_sfw(self, t_start: float) -> tuple[float, float]:
        """(first time [s] the trajectory's pose is not statically feasible, the time [s]
        the SFW stop must begin) (inf: never). The stop begins ``sfw_lookahead`` before
        the exit, and a controlled stop (which goes on along the path for half its
        deceleration time) early enough to come to rest by then."""
        t_exit = self.first_infeasible(t_start)
        if not math.isfinite(t_exit):
            return t_exit, t_exit
        latest = t_exit - self.config.sfw_lookahead
        if self.config.stop_decel <= 0.0:
            return t_exit, latest
        dt = self.config.sfw_check_dt
        ts = np.arange(t_start, latest + 0.5 * dt, dt)
        speed = np.array([np.linalg.norm(self.trajectory.sample(float(t))[1][:3]) for t in ts])
        late = ts + 0.5 * self.stop_time(speed) > latest
        if not late.any():
            return t_exit, latest
        i = int(np.argmax(late))
        return t_exit, float(ts[max(i - 1, 0)]) if i > 0 else float(t_start)

    def first_infeasible(self, t_start: float) -> float:
        """First time [s] the trajectory's pose is not statically feasible (inf: never)."""
        traj = self.trajectory
        horizon = traj.duration
        if not math.isfinite(horizon):
            horizon = float(getattr(traj, "period", 0.0)) + float(getattr(traj, "ramp", 0.0))
        dt = self.config.sfw_check_dt
        n = math.ceil(max(horizon, 0.0) / dt) + 1
        ts = t_start + np.arange(n) * dt
        poses = np.array([traj.sample(float(t))[0] for t in ts])
        if not np.all(np.isfinite(poses)):
            bad = int(np.argmax(~np.all(np.isfinite(poses), axis=1)))
            return float(ts[bad])
        found = solve_tensions(self.robot, poses, method="auto").found
        bad = np.nonzero(~found)[0]
        return float(ts[bad[0]]) if bad.size else math.inf
