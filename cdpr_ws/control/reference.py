"""The desired trajectory as the controller reads it: the clock mapped onto trajectory
time (paused by a stop or a release, resumed by a restart) and a retreat's track."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import REARM_RESUME_TIME

__all__ = ["Reference", "Settle"]


class Reference:
    """The desired pose and rates of controller ``c`` (its fields ``_pause_t``,
    ``_decel``, ``_resume_t``, ``_shift``, ``_track``, ...)."""

    def __init__(self, c: Any) -> None:
        self.c = c

    def traj_time(self, t: float) -> tuple[float, float, float]:
        """(trajectory time [s], its rate, its second derivative [1/s]) at clock t [s]:
        the clock; slowed to rest over ``_decel`` from ``_pause_t`` (time scaling
        rate 1 - 3u^2 + 2u^3: the trajectory advances by half that time); or a
        restart's resume from rest (rate 3u^2 - 2u^3 over REARM_RESUME_TIME)."""
        c = self.c
        if not math.isnan(c._resume_t):
            big_t = REARM_RESUME_TIME
            u = min(max((t - c._resume_t) / big_t, 0.0), 1.0)
            tau = c._restart.tau_rest + big_t * (u**3 - 0.5 * u**4)
            return tau, 3.0 * u * u - 2.0 * u**3, (6.0 * u - 6.0 * u * u) / big_t
        if math.isnan(c._pause_t):
            return t - c._shift, 1.0, 0.0
        big_t = c._decel
        u = min(max((t - c._pause_t) / big_t, 0.0), 1.0)
        tau = c._pause_t - c._shift + big_t * (u - u**3 + 0.5 * u**4)
        return tau, 1.0 - 3.0 * u * u + 2.0 * u**3, (-6.0 * u + 6.0 * u * u) / big_t

    def desired(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose and rates at clock t [s] (:meth:`_traj_time`; a retreat's track
        from its start)."""
        c = self.c
        traj = c.trajectory
        c._w_ext = None
        if t >= c._t_retreat:
            return self.retreat_desired(t - c._t_retreat)
        if math.isnan(c._pause_t) and math.isnan(c._resume_t):
            tau = t - c._shift
            c._tau_now = tau
            return traj.sample(tau)
        tau, rate, acc = self.traj_time(t)
        c._tau_now = tau
        x, xd, xdd = traj.sample(tau)
        return x, xd * rate, xdd * rate * rate + xd * acc

    def retreat_desired(self, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose and rates at time u [s] of the retreat: the planned track's row
        (at rest at the target after its end), its wrench of gravity and inertia in
        ``_w_ext`` (None at rest), and a hold pose that differs from the plan's start
        pose (a moving trajectory's table spacing) faded out over the motion
        (smootherstep)."""
        c = self.c
        tr = c._track
        last = tr.x.shape[0] - 1
        i = min(int(u / c.config.dt + 0.5), last)
        c._row = i
        x, xd, xdd = tr.x[i], tr.xd[i], tr.xdd[i]
        if i < last:
            c._w_ext = tr.w[i]
        if c._offset_on:
            tm = tr.motion_time
            v = min(u / tm, 1.0) if tm > 0.0 else 1.0
            fade = 1.0 - v**3 * (10.0 - 15.0 * v + 6.0 * v * v)
            dfade = -30.0 * v * v * (1.0 - v) ** 2 / tm if tm > 0.0 else 0.0
            ddfade = -60.0 * v * (1.0 - v) * (1.0 - 2.0 * v) / tm**2 if tm > 0.0 else 0.0
            off = c._offset
            x, xd, xdd = x + fade * off, xd + dfade * off, xdd + ddfade * off
        return x, xd, xdd


class Settle:
    """The wait for the residuals to settle, of controller ``c`` (its fields
    ``_residual``, ``_slow_res``, ``_settle_n``, ``_wait_n``)."""

    def __init__(self, c: Any) -> None:
        self.c = c

    def start(self) -> None:
        """Begin to wait for the residuals to settle (:meth:`settled`)."""
        c = self.c
        c._slow_res = c._residual.copy()
        c._settle_n = 0
        c._wait_n = 0

    def settled(self) -> bool:
        """One period of the wait: True once every cable's isolation residual has
        stayed within ``settle_tolerance`` of its slower low-pass for ``settle_time``
        (or ``rearm_timeout`` has passed)."""
        c = self.c
        cfg = c.config
        gap = float(np.max(np.abs(c._residual - c._slow_res)))
        c._slow_res += c._slow_gain * (c._residual - c._slow_res)
        c._settle_n = c._settle_n + 1 if gap <= cfg.settle_tolerance else 0
        c._wait_n += 1
        return (
            c._settle_n * cfg.dt >= cfg.settle_time - 1e-12
            or c._wait_n * cfg.dt >= cfg.rearm_timeout - 1e-12
        )
