"""The loop watchdog and the heartbeat (docs/control.md#watchdog).

The controller is called once per period. The watchdog checks the clock it is given: a
gap over ``ControllerConfig.watchdog_gap`` periods (a missed deadline, a stalled
process), a clock that goes backwards or a repeated time is a fault stop (category 0).
The heartbeat is a counter that the controller advances at every period it completes;
a drive that sees it unchanged for :data:`HEARTBEAT_TIMEOUT` engages safe torque off.
"""

from __future__ import annotations

import math

__all__ = ["HEARTBEAT_TIMEOUT", "Watchdog"]

HEARTBEAT_TIMEOUT = 3
"""Periods a drive waits for a new heartbeat before safe torque off [periods]: the
controller's worst step (500 us) fits in one period, so three missed ones mean it is
no longer running."""


class Watchdog:
    """The clock check of one period.

    Args:
        dt: the control period [s].
        max_gap: the largest accepted gap between two periods [periods] (math.inf: no
            gap check, for offline replays that jump the clock).
    """

    def __init__(self, dt: float, max_gap: float) -> None:
        self.dt = dt
        self.max_gap = max_gap
        self.reset()

    def reset(self) -> None:
        """Forget the previous period (the next one is a first one)."""
        self.t_prev = math.nan
        self.heartbeat = 0

    def check(self, t: float) -> str:
        """ "" when t [s] follows the previous period within the limit, else the reason."""
        prev = self.t_prev
        if math.isnan(prev):
            return ""
        gap = t - prev
        if gap < 0.0:
            return f"watchdog: the clock went backwards by {-gap * 1e3:.4g} ms (t = {t:.6g} s)"
        if gap == 0.0:
            return f"watchdog: the clock repeated t = {t:.6g} s"
        if gap > self.max_gap * self.dt:
            return (
                f"watchdog: {gap * 1e3:.4g} ms since the last period at t = {prev:.6g} s, "
                f"more than {self.max_gap:g} periods ({self.max_gap * self.dt * 1e3:.3g} ms)"
            )
        return ""

    def gap(self, t: float) -> float:
        """The time since the previous period [s] (one period on the first)."""
        prev = self.t_prev
        return self.dt if math.isnan(prev) else t - prev

    def beat(self, t: float) -> int:
        """Record period t [s] as done; returns the new heartbeat."""
        self.t_prev = t
        self.heartbeat += 1
        return self.heartbeat
