"""A released cable wound back onto its path before its bound is restored (the
``release_wind_in`` state, docs/control.md#wind-in).

While a cable is released its corrector is off (weight 1 - s = 0): a hand can pull
cable off the drum, and a held hand that leaves, or a retreat that moved the platform
towards the cable's exit point, leaves it paid out, slack. The release's fall then
brings the corrector back with that whole offset as its angle error. On the realistic
plant that winds 176 mm of slack in at up to 4 m/s, at the torque limit, and the cable
snaps taut at 107 N (t_max 80 N; rescue campaign seed 29, a retreat that freed the
hand). So when the hold is over with cable k paid out by more than ``REARM_ALIGNED``
beyond its path, the fall waits: the corrector drives cable k (weight 1, its integral frozen) to a
target that starts at the drum and moves onto the path at ``WIND_IN_SPEED`` of cable
while the cable reads slack and is more than ``WIND_IN_NEAR`` off its path, at
``SLACK_WIND_SPEED`` otherwise (the restart's way of winding in,
:mod:`cdpr_ws.control.restart`); cable k's bound stays the hold's. Once the offset is
wound in, the fall starts from its beginning. A cable shorter than its path (more cable
on the drum than the path needs: tauter than planned) goes straight to the fall, whose
corrector pays it out: lowering a tension snaps nothing.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .config import REARM_ALIGNED, SLACK_WIND_SPEED, WIND_IN_NEAR, WIND_IN_SPEED
from .fsm import Stop

__all__ = ["WindIn"]


class WindIn:
    """The wind-in of controller ``c``'s released cable.

    Attributes:
        offset: q_d,k - q_k still to wind in [rad] (positive: cable paid out; NaN: not
            measured yet).
        t0: clock time the wind-in began [s] (NaN: none under way).
        hi: the hold's upper tension bounds, kept while winding in [N].
        shift: how long the release's fall was delayed by wind-ins [s].
    """

    def __init__(self, c: Any) -> None:
        self.c = c
        self.rd = np.asarray(c.winch.drum_radius, dtype=float)
        self.reset()

    def reset(self) -> None:
        """No wind-in under way and no delay (a new release)."""
        self.offset = math.nan
        self.t0 = math.nan
        self.hi = self.c.t_max.copy()
        self.shift = 0.0

    def needed(self) -> bool:
        """The last period left the released cable paid out by more than REARM_ALIGNED
        beyond its path (its desired angle against the drum's measured one)."""
        c = self.c
        k, last = c._released, c._last
        if k < 0 or last is None:
            return False
        off = float(last.q_d[k] - c._q_prev[k]) * float(self.rd[k])
        return bool(off > REARM_ALIGNED)  # (NaN: not needed)

    def begin(self, t: float) -> None:
        """Enter the wind-in at clock time t [s]: the hold's bounds are kept, the offset
        is measured in the first winding period."""
        c = self.c
        self.t0 = float(t)
        self.offset = math.nan
        self.hi = np.array(c._last.t_max, dtype=float)
        c._reason = f"cable {c._released + 1} released; winding it back onto its path"

    def phase(self) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of a winding period: cable k at s = 1 and the hold's bounds."""
        return self.c._released, 1.0, self.hi

    def offsets(self, q: np.ndarray, tm: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(q_off, qd_off, new) of a winding period: the offsets the law adds to the
        drums' angles and rates (cable k's: the offset still to wind, so that its
        target moves at WIND_IN_SPEED, or SLACK_WIND_SPEED taut or near the path) and
        the offset left after this period [rad]."""
        c = self.c
        cfg = c.config
        k = c._released
        if math.isnan(self.offset):
            self.offset = float(c._last.q_d[k] - q[k])
        off = self.offset
        rd = float(self.rd[k])
        fast = tm[k] <= cfg.slack_tension and abs(off) * rd > WIND_IN_NEAR
        step = (WIND_IN_SPEED if fast else SLACK_WIND_SPEED) * cfg.dt / rd
        new = math.copysign(max(abs(off) - step, 0.0), off)
        self.offset = new
        q_off = np.zeros(c.m)
        qd_off = np.zeros(c.m)
        q_off[k] = new
        qd_off[k] = (new - off) / cfg.dt
        return q_off, qd_off, new

    def torques(self, t, x, xd, xdd, tau_ff, q, q_dot, tm, gmask, q_off, qd_off):
        """(torque, q_d, e, int e) of a winding period by the separate law (the
        reference path: an injected solver, an inaccurate fast decomposition): every
        cable with weight 1, the offsets added to the law's angles and rates, the
        friction compensation at the drums' true rate."""
        c = self.c
        gate = gmask * (tm > c.config.slack_tension)
        q_law, qd_law = q + q_off, q_dot + qd_off
        torque, q_d, e, ie = c._law(x, xd, xdd, tau_ff, q_law, qd_law, c._ie, c._ones, gate)[:4]
        fric = c._stop.friction
        torque = np.clip(torque + fric(q_dot) - fric(qd_law), -c.torque_limit, c.torque_limit)
        if not math.isfinite(torque.sum()):
            raise Stop("internal", f"non-finite torque at t = {t:.3f} s")
        return torque, q_d, e, ie

    def done(self, t: float, q_d: np.ndarray, new: float) -> None:
        """After a winding period's law: the status's target of cable k is where its
        drum is asked to be now; once nothing is left to wind, the fall (``wound_in``)."""
        c = self.c
        k = c._released
        q_d[k] -= new
        if new == 0.0:
            self.shift += t - self.t0
            self.t0 = math.nan
            c._reason = f"cable {k + 1} wound back onto its path at t = {t:.3f} s; restoring it"
            c.fsm.fire("wound_in", t)
