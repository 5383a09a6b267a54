"""A controlled stop's period as two compiled CasADi calls (docs/control.md#real-time).

The tension distribution, the input checks and the stuck-sensor counters come from the
fused nominal period's call (:class:`cdpr_ws.control.law._FusedLaw`, with the nominal
bounds: the code the nominal periods just ran, warm in the caches); :class:`_StopLaw`
computes the rest of what :meth:`cdpr_ws.control.stop.ControlledStop.period_reference`
computes with a dozen numpy calls and two separate compiled ones: the yield tensions,
the drums' tension estimate, the yield's confirmation counters and paid-out angle, the
law (Eq. 20) with the paid-out angle, its friction correction, and the fault monitor's
vector. The periods of a stop then run the same few Python lines whatever happens in
them, and their numpy calls (1-2 us each warm, several times that on a cold cache at
the stop's start) are gone. The stop's own function holds no tension solve, so it
compiles in a few seconds.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..model import compile_or_keep
from ..robot import Robot
from .config import (
    DRUM_OBSERVER_TIME,
    SLACK_WIND_SPEED,
    WIND_BACK_SPEED,
    WIND_BACK_TIME,
    YIELD_HEADROOM,
    YIELD_HYSTERESIS,
    YIELD_TIME,
    ControllerConfig,
)
from .monitor import SENSOR_SHARE, YIELD_FLOOR

__all__ = ["_StopLaw", "_StopOutput"]

_DBL_MAX = float(np.finfo(float).max)
"""|v| <= this is np.isfinite(v) in C (false for NaN and inf) [-]."""


class _StopOutput(NamedTuple):
    """Where each output of :class:`_StopLaw` sits in its one flat output vector: a
    slice of m values, or the index of one number (:meth:`of`)."""

    y: slice
    """this period's yield tensions [N]"""
    t_drum: slice
    """the drums' tension estimate [N]"""
    contradicted: slice
    """the yield's contradiction counters [samples]"""
    pay: slice
    """the new paid-out drum angle [rad]"""
    torque: slice
    """motor torques [N m]"""
    q_d: slice
    """desired drum angles of the law (the paid-out angle not subtracted) [rad]"""
    e: slice
    """angle errors [rad]"""
    ie: slice
    """new integral of e [rad s]"""
    tau_finite: int
    """1: the tensions' sum is finite"""
    torque_finite: int
    """1: the torques' sum is finite"""
    max_contradicted: int
    """the largest contradiction counter"""
    monitor: slice
    """the fault monitor's output vector (5 m + 4)"""

    @classmethod
    def of(cls, m: int) -> _StopOutput:
        """The layout for m cables: 8 blocks of m, 3 scalars, the monitor's vector."""
        blocks = [slice(i * m, (i + 1) * m) for i in range(8)]
        n = 8 * m + 3
        return cls(*blocks, *range(8 * m, n), slice(n, n + 5 * m + 4))

    @property
    def size(self) -> int:
        """Length of the output vector."""
        return self.monitor.stop


def _isfinite(v: Any) -> Any:
    """np.isfinite(v) elementwise (NaN compares false; no simplification of v - v)."""
    return ca.fabs(v) <= _DBL_MAX


class _StopLaw:
    """The compiled part of a controlled stop's period after its tension solve (module
    docstring).

    Inputs: x, x_dot, x_ddot (6); tau_ff, t_max, q, q_dot, tau_m, the tensions used
    (tau_m, or tau_ff where a reading is implausible), int e, the paid-out angle, the
    flagged cables' yield offsets, the drums' estimate, the contradiction counters, the
    previous period's torque and q_dot (m); switches (4: at rest, the observer has a
    previous period, stop_yield_margin [N], the drums confirm a yield);
    stop_yield_length / r_d (m) [rad]; previous q and q_dot (m), fault counters (3 m);
    the gap since the previous period (1) [s].
    Output: one vector laid out by :class:`_StopOutput` (``self.at``).
    """

    def __init__(self, robot: Robot, c: Any, cfg: ControllerConfig) -> None:
        m = robot.m
        self.m = m
        MX = ca.MX.sym
        x, xd, xdd = MX("x", 6), MX("xd", 6), MX("xdd", 6)
        names = ("tau", "hi", "q", "qd", "tm", "tu", "ie", "pay", "yf", "tdr", "con", "G", "Gqd")
        tau, hi, q, qd, tm, tu, ie, pay, yflag, t_drum, contra, g_prev, qd_prev = (
            MX(n, m) for n in names
        )
        sw = MX("sw", 4)
        at_rest, drum_on, margin, confirm = sw[0], sw[1], sw[2], sw[3]
        q_prev, qdp, fcounts, gap = MX("qp", m), MX("qdp", m), MX("fcnt", 3 * m), MX("gap")
        pay_max = MX("paymax", m)  # stop_yield_length / r_d [rad]
        # ControlledStop.yield_tensions
        y = hi - YIELD_HEADROOM
        y = ca.if_else(at_rest > 0.5, ca.fmin(tau + margin, y), y)
        y = ca.fmin(y, tau + yflag)
        y = ca.fmax(y, ca.fmin(tau + 0.5 * margin, hi))
        t_drum_new, t_raw = self._observer(c, cfg, qd, t_drum, g_prev, qd_prev, drum_on)
        known, wrong, contra_new = self._confirmation(
            tu, tau, y, t_drum_new, t_raw, contra, confirm
        )
        rate, pay_new = self._pay(c, cfg, tu, q, tau, y, pay, pay_max, known, wrong)
        gate = ca.logic_and(tu <= y, tu > cfg.slack_tension)
        torque, q_d, e, ie_new, _ = c._law.symbolic(
            x, xd, xdd, tau, q + pay_new, qd + rate, ie, ca.DM.ones(m), gate
        )
        # the law's friction compensation took q' + pay': from q' again
        lim = ca.DM(c.torque_limit)
        f_q, f_rate = self._friction(c, cfg, qd), self._friction(c, cfg, qd + rate)
        fixed = ca.fmin(ca.fmax(torque + f_q - f_rate, -lim), lim)
        torque = ca.if_else(ca.sum1(rate != 0) > 0, fixed, torque)
        mon, _ = c._monitor.symbolic(
            0.0, x, xdd, gap, q, qd, q_prev, qdp, tm, q_d, tau, torque, fcounts
        )
        vec = ca.vertcat(
            y, t_drum_new, contra_new, pay_new, torque, q_d, e, ie_new,
            _isfinite(ca.sum1(tau)), _isfinite(ca.sum1(torque)), ca.mmax(contra_new), mon,
        )  # fmt: skip
        self.at = _StopOutput.of(m)
        if vec.numel() != self.at.size:
            raise AssertionError("the stop law's outputs do not match _StopOutput")
        ins = [x, xd, xdd, tau, hi, q, qd, tm, tu, ie, pay, yflag, t_drum, contra, g_prev]
        ins += [qd_prev, sw, pay_max, q_prev, qdp, fcounts, gap]
        fun = ca.Function("cdpr_ctrl_stop", ins, [ca.densify(vec)])
        self.symbolic = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrlstop")
        self.function = fun
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(i.numel()) for i in ins]
        self._out = np.zeros(self.at.size)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf

    @staticmethod
    def _friction(c: Any, cfg: ControllerConfig, v: Any) -> Any:
        """ControlledStop.friction: the law's friction compensation at rates v."""
        d = c.robot.drive
        sgn = ca.fmin(ca.fmax(v / cfg.friction_band, -1.0), 1.0)
        return ca.DM(d.coulomb_friction) * sgn + ca.DM(d.viscous_friction) * v

    def _observer(self, c, cfg, qd, t_drum, g_prev, qd_prev, drum_on):
        """ControlledStop.observe: the drums' tension estimate after this period, and its
        unfiltered value (the estimate itself where the observer did not run)."""
        inertia = np.asarray(c.robot.drive.motor_inertia, dtype=float) * np.ones(self.m)
        rd = ca.DM(np.asarray(c.winch.drum_radius, dtype=float))
        qdd = (qd - qd_prev) / cfg.dt
        raw = (g_prev - ca.DM(inertia) * qdd - self._friction(c, cfg, qd_prev)) / rd
        all_known = ca.sum1(_isfinite(t_drum)) == self.m
        a = min(1.0, cfg.dt / DRUM_OBSERVER_TIME)
        new = ca.if_else(all_known, t_drum + a * (raw - t_drum), raw)
        on = drum_on > 0.5
        return ca.if_else(on, new, t_drum), ca.if_else(on, raw, t_drum)

    def _confirmation(self, tu, tau, y, t_drum, t_raw, contra, confirm):
        """ControlledStop.confirmed: (known, wrong, the new counters); every cable known
        and none wrong, the counters unchanged, where the drums confirm nothing
        (``yield_confirm_samples`` 0: ``confirm`` 0)."""
        m = self.m
        on = confirm > 0.5
        known = _isfinite(t_drum)
        delta = ca.if_else(known, tu - t_drum, ca.DM.zeros(m))
        excess = tu - tau
        wrong = ca.logic_and(tu - y > 0.0, delta > ca.fmax(SENSOR_SHARE * excess, YIELD_FLOOR))
        lag = ca.if_else(known, ca.fabs(t_raw - t_drum), ca.DM.zeros(m))
        catching = ca.logic_and(known, lag > YIELD_FLOOR)  # the filter lags a step: hold
        counted = ca.if_else(wrong, ca.if_else(catching, contra, contra + 1.0), ca.DM.zeros(m))
        return (
            ca.if_else(on, known, ca.DM.ones(m)),
            ca.if_else(on, wrong, ca.DM.zeros(m)),
            ca.if_else(on, counted, contra),
        )

    def _pay(self, c, cfg, tu, q, tau, y, pay, pay_max, known, wrong):
        """ControlledStop.advance_pay: (rate [rad/s], the new paid-out angle [rad])."""
        w = c.winch
        rd_np = np.asarray(w.drum_radius, dtype=float)
        rd = ca.DM(rd_np)
        over = tu - y
        ok = ca.logic_and(ca.logic_not(wrong), known)
        l0 = ca.fmax(ca.DM(w.length_zero) - rd * q, 1e-3)
        up = ca.if_else(
            ca.logic_and(over > 0.0, ok), over * l0 / ca.DM(w.es * rd_np * YIELD_TIME), 0.0
        )
        # taut: exponentially; slack: at SLACK_WIND_SPEED at most (advance_pay)
        back = ca.logic_and(over < -YIELD_HYSTERESIS, pay > 0.0)
        speed = pay / WIND_BACK_TIME + ca.DM(WIND_BACK_SPEED / rd_np)
        slack = ca.fmin(speed, ca.DM(SLACK_WIND_SPEED / rd_np))
        rate = ca.if_else(back, -ca.if_else(tu > 0.5 * tau, speed, slack), up)
        new = ca.fmin(ca.fmax(pay + cfg.dt * rate, 0.0), pay_max)
        return (new - pay) / cfg.dt, new

    def __call__(self, *args) -> np.ndarray:
        """The output vector (a fresh copy) for the 22 inputs in order."""
        for dst, src in zip(self._in, args, strict=True):
            dst[:] = src
        self._trigger()
        return self._out.copy()
