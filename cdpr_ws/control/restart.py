"""Re-arming after a stop (docs/control.md#restart).

``Controller.rearm()`` from ``braked``, or the first period after construction or
``reset()`` with a cable off its path by more than ``REARM_ALIGNED``:

1. ``rearm_confirm``: brakes on, zero torque; every check of the fault monitor (inputs,
   watchdog, stuck, plausible, encoder, disagreement with the equilibrium) must pass
   for ``REARM_CONFIRM_TIME``; a fault brakes again.
2. ``rearm_wind_in``: brakes off, drives on at the pose where the trajectory is at rest;
   the offset between each drum and its path (measured now, never assumed zero) is
   wound to zero at ``REARM_WIND_SPEED`` of cable: never an instant wind-in.
3. ``resume``: the trajectory accelerates from rest to full speed over
   ``REARM_RESUME_TIME`` (time scaling rate 3u^2 - 2u^3), the detector re-armed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import REARM_ALIGNED, REARM_CONFIRM_TIME, REARM_WIND_SPEED
from .fsm import Stop
from .monitor import check_vector
from .stop import braked_status

__all__ = ["Restart"]


class Restart:
    """The restart procedure of controller ``c``.

    Attributes:
        offset: q_d - q still to wind in (m,) [rad] (positive: cable paid out).
        tau_rest: the trajectory time where it is at rest [s].
        x: the pose at rest (6,); tau_ff, q_d: its tensions [N] and drum angles [rad].
    """

    def __init__(self, c: Any) -> None:
        self.c = c
        self.rd = np.asarray(c.winch.drum_radius, dtype=float)
        self.reset()

    def reset(self) -> None:
        """No restart under way."""
        m = self.c.m
        self.offset = np.zeros(m)
        self.ok_n = 0
        self.tau_rest = math.nan
        self.x = np.full(6, np.nan)
        self.tau_ff = np.full(m, np.nan)
        self.q_d = np.full(m, np.nan)

    def begin(self, tau_rest: float) -> None:
        """Prepare the restart from the trajectory at rest at trajectory time
        ``tau_rest`` [s] (the ``rearm_confirm`` state's entry)."""
        c = self.c
        self.reset()
        c._restored.clear()  # a contact after the restart is a new one
        self.tau_rest = float(tau_rest)
        x = np.asarray(c.trajectory.sample(self.tau_rest)[0], dtype=float)
        res = c.solver.solve(x, c.t_min, c.t_max)
        if not res.found:
            raise Stop("solver", f"restart: no feasible tensions at the rest pose {x[:3]}")
        z = np.zeros(c.m)
        self.x = x
        self.tau_ff = res.tau
        self.q_d = c._law(x, np.zeros(6), np.zeros(6), res.tau, z, z, z, z, z)[1]

    def confirm_period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """A period with the brakes on: every check runs; after REARM_CONFIRM_TIME
        without a fault, the offset is measured and the winding in begins."""
        c = self.c
        q, q_dot, tm = c._inputs(t, q, q_dot, tau_measured)
        z, z6 = np.zeros(c.m), np.zeros(6)
        c._monitor_period(t, self.x, z6, q, q_dot, tm, self.q_d, self.tau_ff, z)
        self.ok_n += 1
        if self.ok_n * c.config.dt >= REARM_CONFIRM_TIME - 1e-12:
            self.offset = self.q_d - q
            worst = float(np.max(np.abs(self.offset) * self.rd))
            c._reason = (
                f"restart: sensors confirmed at t = {t:.3f} s; winding in {worst * 1e3:.3g} "
                f"mm at {REARM_WIND_SPEED * 1e3:g} mm/s"
            )
            c.fsm.fire("sensors_ok", t)
        return braked_status(c, t)

    def wind_in_period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """A period of the wind-in: the law holds the rest pose with the target
        q_d - offset, the offset wound to zero at REARM_WIND_SPEED of cable."""
        c = self.c
        cfg = c.config
        q, q_dot, tm = c._inputs(t, q, q_dot, tau_measured)
        step = REARM_WIND_SPEED * cfg.dt / self.rd
        off = self.offset
        new = np.sign(off) * np.maximum(np.abs(off) - step, 0.0)
        rate = (new - off) / cfg.dt
        self.offset = new
        gate = (tm > cfg.slack_tension).astype(float)
        z6 = np.zeros(6)
        torque, q_d, e, c._ie = c._law(
            self.x, z6, z6, self.tau_ff, q + new, q_dot + rate, c._ie, c._ones, gate
        )[:4]
        fric = c._stop.friction
        torque = np.clip(torque + fric(q_dot) - fric(q_dot + rate), -c.torque_limit, c.torque_limit)
        c._monitor_period(t, self.x, z6, q, q_dot, tm, q_d, self.tau_ff, torque)
        status = c._status(t, self.x, self.tau_ff, c.t_max, q_d - new, e, brake=False)
        c._last = status
        if not new.any():
            c._reason = f"restart: wound in at t = {t:.3f} s; resuming the trajectory"
            c.fsm.fire("wound_in", t)
        return torque, status

    def start_period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """The first period: nominal if every drum is within REARM_ALIGNED of its path,
        else the restart procedure (brakes on, sensors confirmed, wound in)."""
        c = self.c
        m = c.m
        q_arr = check_vector(q, "drum angle q", "input", m)
        check_vector(q_dot, "drum rate q_dot", "input", m)  # a bad first sample: the
        check_vector(tau_measured, "tension", "sensor", m)  # start's own stop0 row
        x, _, _ = c._desired(t)
        res = c.solver.solve(x, c.t_min, c.t_max) if c._fused is None else None
        if res is not None and not res.found:
            raise Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        q_d = self.start_angles(x, res)
        off = float(np.max(np.abs(q_d - q_arr) * c.winch.drum_radius))
        if not off > REARM_ALIGNED:  # (NaN: the running period finds it)
            c.fsm.fire("aligned", t)
            return c._running.period(t, q, q_dot, tau_measured)
        c.fsm.fire("misaligned", t)
        c._reason += f" (a cable {off * 1e3:.3g} mm off its path at the start)"
        return braked_status(c, t)

    def start_angles(self, x: np.ndarray, res: Any) -> np.ndarray:
        """The desired drum angles [rad] at pose x (the fused call's tension branch, or
        the solver's result ``res``)."""
        c = self.c
        z = np.zeros(c.m)
        if res is None:
            at = c._at
            z6 = np.zeros(6)
            args = (x, z6, z6, c.t_min, c.t_max, z, z, z, z, z, z, z, z, 0.0, z, z)
            out = c._fused(*args, z, z, c._fcount, c.config.dt)
            return out[at.q_d].copy()
        return c._law(x, np.zeros(6), np.zeros(6), res.tau, z, z, z, z, z)[1]
