"""Desired platform trajectories for the controller: hold, circle, quintic point-to-point.

Every trajectory is a frozen dataclass with

    sample(t) -> (x, x_dot, x_ddot)        three (6,) arrays at time t [s]
    sample_many(ts) -> (X, X_dot, X_ddot)  three (N, 6) arrays at times (N,) [s]
    duration                               [s] (``inf`` for a hold)

Poses are ``x = (x, y, z, roll, pitch, yaw)`` [m, rad] (see :mod:`cdpr_ws.model`), and
the derivatives are plain time derivatives of these six coordinates (the roll-pitch-
yaw rates, not an angular velocity). Before t = 0 a trajectory holds its start and
after its duration its end, both at rest.

``sample`` is the 1 kHz path: scalar ``math``, one small array per call (a hold
returns its own arrays, shared: do not modify them), no validation. The constructors
validate their inputs.

    >>> from cdpr_ws.trajectory import Quintic
    >>> traj = Quintic([1, 2, 1, 0, 0, 0], [1.5, 2, 1, 0, 0, 0], duration=2.0)
    >>> float(traj.sample(1.0)[0][0])
    1.25
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .errors import InputError
from .robot import Robot

__all__ = [
    "PAPER_CIRCLE_HEIGHT",
    "Circle",
    "Hold",
    "Quintic",
    "Trajectory",
    "paper_circle",
    "workspace_centre",
]

PAPER_CIRCLE_HEIGHT = 1.3
"""Height of the paper's circular translation above the ground [m] (section 5.1)."""


class Trajectory(Protocol):
    """What the controller needs from a desired trajectory."""

    duration: float

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose (6,) [m, rad], its rate (6,) [m/s, rad/s] and acceleration (6,)
        [m/s^2, rad/s^2] at time t [s]."""
        ...

    def sample_many(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The same at times (N,) [s]: three (N, 6) arrays."""
        ...


def _pose(value: object, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected 6 numbers (x, y, z, roll, pitch, yaw)") from err
    if arr.shape != (6,):
        raise InputError(f"{name}: expected 6 numbers (x, y, z, roll, pitch, yaw), got {arr}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: not finite: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _positive(value: object, name: str, unit: str, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected a number [{unit}], got {value!r}") from err
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(f"{name}: must be {'>=' if allow_zero else '>'} 0 {unit}, got {v!r}")
    return v


def _times(ts: object) -> np.ndarray:
    arr = np.asarray(ts, dtype=float).reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise InputError("times must be finite")
    return arr


@dataclass(frozen=True, eq=False)
class Hold:
    """Hold one pose [m, rad] forever."""

    pose: np.ndarray
    duration: float = math.inf
    _zero: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", _pose(self.pose, "pose"))
        object.__setattr__(self, "_zero", np.zeros(6))

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot) at t [s]; shared read-only arrays (do not modify)."""
        return self.pose, self._zero, self._zero

    def sample_many(self, ts: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 6) arrays at times (N,) [s]."""
        n = _times(ts).shape[0]
        z = np.zeros((n, 6))
        return np.tile(self.pose, (n, 1)), z, z.copy()


def _quintic_blend(u: float) -> tuple[float, float, float]:
    """s(u) = 10u^3 - 15u^4 + 6u^5 and its first two derivatives, u clipped to [0, 1]."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    return (
        u2 * u * (10.0 + u * (-15.0 + 6.0 * u)),
        30.0 * u2 * (1.0 - u) ** 2,
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u),
    )


@dataclass(frozen=True, eq=False)
class Quintic:
    """Quintic point-to-point motion from ``start`` to ``goal`` [m, rad].

    Every coordinate follows x0 + (x1 - x0) s(u), s(u) = 10u^3 - 15u^4 + 6u^5,
    u = (t - t0) / duration: zero velocity and acceleration at both ends.

    Attributes:
        start, goal: (6,) poses [m, rad].
        duration: motion time [s], > 0.
        t0: start time [s].
    """

    start: np.ndarray
    goal: np.ndarray
    duration: float
    t0: float = 0.0
    _delta: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _pose(self.start, "start"))
        object.__setattr__(self, "goal", _pose(self.goal, "goal"))
        object.__setattr__(self, "duration", _positive(self.duration, "duration", "s"))
        if not math.isfinite(float(self.t0)):
            raise InputError(f"t0 must be finite, got {self.t0!r}")
        object.__setattr__(self, "t0", float(self.t0))
        object.__setattr__(self, "_delta", self.goal - self.start)

    @property
    def end_time(self) -> float:
        """t0 + duration [s]."""
        return self.t0 + self.duration

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot) at t [s] (fresh arrays)."""
        T = self.duration
        s, ds, dds = _quintic_blend((t - self.t0) / T)
        d = self._delta
        return self.start + s * d, (ds / T) * d, (dds / (T * T)) * d

    def sample_many(self, ts: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 6) arrays at times (N,) [s]."""
        T = self.duration
        u = np.clip((_times(ts) - self.t0) / T, 0.0, 1.0)
        s = u**3 * (10.0 + u * (-15.0 + 6.0 * u))
        ds = 30.0 * u**2 * (1.0 - u) ** 2 / T
        dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)
        d = self._delta
        return self.start + s[:, None] * d, ds[:, None] * d, dds[:, None] * d


def _ramp_integral(u: float) -> float:
    """Integral over [0, u] of the smootherstep S(v) = 6v^5 - 15v^4 + 10v^3."""
    return u**4 * (2.5 + u * (-3.0 + u))


@dataclass(frozen=True, eq=False)
class Circle:
    """Horizontal circular translation at constant orientation (paper section 4.2, 5.1).

    The platform origin moves on ``centre + radius (cos th, sin th, 0)`` with
    th(t) = phase0 + angle swept. The angular speed 2 pi / period is reached from rest
    over ``ramp`` seconds (smootherstep speed profile, so the acceleration is
    continuous) and, for a finite number of ``turns``, brought back to rest over the last
    ``ramp`` seconds; the swept angle is exactly 2 pi turns.

    Attributes:
        centre: (3,) centre of the circle [m].
        radius: [m], > 0.
        period: time of one turn at full speed [s], > 0.
        orientation: (3,) roll, pitch, yaw held during the motion [rad].
        turns: number of turns (> 0), or inf for an endless circle.
        ramp: speed ramp time [s], >= 0 (0: start at full speed).
        phase0: start angle [rad] (0: start at centre + (radius, 0, 0)).
    """

    centre: np.ndarray
    radius: float
    period: float
    orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    turns: float = 1.0
    ramp: float = 1.0
    phase0: float = 0.0
    _base: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = np.array(self.centre, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"centre: expected 3 finite numbers [m], got {self.centre!r}")
        o = np.array(self.orientation, dtype=float).reshape(-1)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise InputError(f"orientation: expected 3 finite angles [rad], got {o!r}")
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "orientation", o)
        object.__setattr__(self, "radius", _positive(self.radius, "radius", "m"))
        object.__setattr__(self, "period", _positive(self.period, "period", "s"))
        object.__setattr__(self, "ramp", _positive(self.ramp, "ramp", "s", allow_zero=True))
        turns = float(self.turns)
        if not turns > 0:
            raise InputError(f"turns must be > 0 (or inf), got {self.turns!r}")
        object.__setattr__(self, "turns", turns)
        if not math.isfinite(float(self.phase0)):
            raise InputError(f"phase0 must be finite, got {self.phase0!r}")
        object.__setattr__(self, "phase0", float(self.phase0))
        cruise = 2.0 * math.pi * turns / self.omega - self.ramp
        if math.isfinite(turns) and cruise < 0.0:
            raise InputError(
                f"{turns:g} turn(s) at period {self.period:g} s are too short for two speed "
                f"ramps of {self.ramp:g} s; lower the ramp or add turns"
            )
        base = np.zeros(6)
        base[3:] = o
        object.__setattr__(self, "_base", base)

    @property
    def omega(self) -> float:
        """Cruise angular speed 2 pi / period [rad/s]."""
        return 2.0 * math.pi / self.period

    @property
    def duration(self) -> float:  # type: ignore[override]
        """Total time [s]: 2 pi turns / omega + ramp (inf for endless)."""
        if not math.isfinite(self.turns):
            return math.inf
        return 2.0 * math.pi * self.turns / self.omega + self.ramp

    def _phase(self, t: float) -> tuple[float, float, float]:
        """Swept angle th - phase0, its rate and acceleration at t [s]."""
        w, r = self.omega, self.ramp
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        T = self.duration
        if t >= T:
            return w * (T - r), 0.0, 0.0
        if r > 0.0 and t < r:
            u = t / r
            s, ds, _ = _quintic_blend(u)
            return w * r * _ramp_integral(u), w * s, w * ds / r
        if r > 0.0 and t > T - r:
            u = (T - t) / r
            s, ds, _ = _quintic_blend(u)
            return w * (T - r - r * _ramp_integral(u)), w * s, -w * ds / r
        return w * (t - 0.5 * r), w, 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, x_dot, x_ddot) at t [s] (fresh arrays)."""
        th, dth, ddth = self._phase(t)
        th += self.phase0
        c, s = math.cos(th), math.sin(th)
        r = self.radius
        o = self._base
        cx, cy, cz = self.centre
        rc, rs = r * c, r * s
        w2 = dth * dth
        out = np.array(
            [
                [cx + rc, cy + rs, cz, o[3], o[4], o[5]],
                [-rs * dth, rc * dth, 0.0, 0.0, 0.0, 0.0],
                [-rs * ddth - rc * w2, rc * ddth - rs * w2, 0.0, 0.0, 0.0, 0.0],
            ]
        )
        return out[0], out[1], out[2]

    def sample_many(self, ts: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 6) arrays at times (N,) [s]."""
        out = [self.sample(float(t)) for t in _times(ts)]
        if not out:
            z = np.zeros((0, 6))
            return z, z.copy(), z.copy()
        return tuple(np.array(v) for v in zip(*out, strict=True))  # type: ignore[return-value]


def workspace_centre(robot: Robot, height: float = PAPER_CIRCLE_HEIGHT) -> np.ndarray:
    """The centre of the exit-point frame in x, y at ``height`` [m] above the ground."""
    c = robot.a.mean(axis=0)
    return np.array([c[0], c[1], float(height)])


def paper_circle(
    robot: Robot,
    radius: float = 0.5,
    period: float = 10.0,
    *,
    height: float = PAPER_CIRCLE_HEIGHT,
    turns: float = 1.0,
    ramp: float = 1.5,
) -> Circle:
    """The paper's circular translation: horizontal, ``height`` above the ground, around
    the workspace centre, platform level. The paper gives neither radius nor period;
    the defaults (0.5 m, 10 s: 0.31 m/s) are ours."""
    return Circle(
        centre=workspace_centre(robot, height),
        radius=radius,
        period=period,
        turns=turns,
        ramp=ramp,
    )
