"""The control law (Eq. 20) and the fused nominal period, as compiled CasADi calls."""

from __future__ import annotations

import math
from typing import NamedTuple

import casadi as ca
import numpy as np

from ..drive import WinchModel
from ..errors import InputError
from ..lambda_space import FEAS_TOL
from ..model import compile_or_keep, get_model
from ..robot import Robot
from ..tension.realtime import build_realtime_function
from .config import INPUT_LIMIT, ControllerConfig
from .monitor import _FaultMonitor


# ---------------------------------------------------------------------- kinematics
class _ControlLaw:
    """Eq. 20 with the desired angles, as one compiled CasADi call.

    Inputs: x, x_dot, x_ddot (6) [m, rad, /s, /s^2], tau_ff (m) [N], q, q_dot (m), the
    integral of e (m) [rad s], the corrector weights (m) (1 - s(t) on a released cable,
    else 1) and the integrator gates (m) (0 freezes a cable's integral).
    Outputs: torque (m) [N m] (clipped), q_d (m) [rad], e (m) [rad], the new integral
    (m), and the cable lengths |A_i B_i| (m) [m].
    """

    def __init__(self, robot: Robot, winch: WinchModel, cfg: ControllerConfig, limit) -> None:
        drive = robot.drive
        if drive is None:
            raise InputError(f"robot {robot.name!r} has no [drive] table")
        self._drive, self._band, self._limit = drive, cfg.friction_band, limit
        m = robot.m
        model = get_model(robot)
        x = model.x_sym
        sym = ca.SX.sym
        xd, xdd = sym("xd", 6), sym("xdd", 6)
        tau, q, qd, ie, weight, gate = (sym(n, m) for n in ("tau", "q", "qd", "ie", "w", "g"))
        lengths = model.lengths_sym
        jac = ca.jacobian(lengths, x)
        ldot = jac @ xd
        lddot = ca.jacobian(ldot, x) @ xd + jac @ xdd
        rd = ca.DM(winch.drum_radius)
        c = 1.0 + tau / winch.es if cfg.elastic_compensation else ca.DM.ones(m)
        q_d = (ca.DM(winch.length_zero) - (lengths + ca.DM(winch.drum_to_exit)) / c) / rd
        qd_d = -(ldot / c) / rd
        qdd_d = -(lddot / c) / rd
        e = q_d - q
        ed = qd_d - qd
        ie_new = ie + gate * e * cfg.dt
        g = cfg.gains
        gc = ca.DM(drive.motor_inertia) * (qdd_d + g.kv * ed + g.kp * e + g.ki * ie_new)
        # a released cable (weight 1 - s) keeps half its friction compensation at s = 1:
        # its drum stays backdrivable (the hand can pull cable off it against half the
        # friction) but is not driven on, unloaded, at whatever speed it had, as a fully
        # compensated slack drum is (docs/control.md#retreat)
        fric = self.friction(qd, weight)
        torque = self.limited(weight * gc + fric + rd * tau)
        fun = ca.Function(
            "cdpr_ctrl_law",
            [x, xd, xdd, tau, q, qd, ie, weight, gate],
            [ca.densify(v) for v in (torque, q_d, e, ie_new, lengths)],
        )
        self.symbolic = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrl")
        self.function = fun
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(6), np.zeros(6), np.zeros(6)] + [np.zeros(m) for _ in range(6)]
        self._out = [np.zeros(m) for _ in range(5)]
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        for i, v in enumerate(self._out):
            buf.set_res(i, memoryview(v))
        self._buf = buf

    def friction(self, qd, weight):
        """The law's friction compensation at drum rates qd (symbolic) [N m]."""
        d = self._drive
        sgn = ca.fmin(ca.fmax(qd / self._band, -1.0), 1.0)
        return (
            0.5
            * (1.0 + weight)
            * (ca.DM(d.coulomb_friction) * sgn + ca.DM(d.viscous_friction) * qd)
        )

    def limited(self, torque):
        """The torque clipped to the limit (symbolic) [N m]."""
        lim = ca.DM(self._limit)
        return ca.fmin(ca.fmax(torque, -lim), lim)

    def __call__(self, x, xd, xdd, tau, q, qd, ie, weight, gate):
        """(torque, q_d, e, ie_new, lengths), fresh arrays."""
        i = self._in
        i[0][:] = x
        i[1][:] = xd
        i[2][:] = xdd
        i[3][:] = tau
        i[4][:] = q
        i[5][:] = qd
        i[6][:] = ie
        i[7][:] = weight
        i[8][:] = gate
        self._trigger()
        return tuple(o.copy() for o in self._out)


class _FusedOutput(NamedTuple):
    """Where each output of :class:`_FusedLaw` sits in its one flat output vector: a
    slice of m values, or the index of one flag or number. Built once per controller
    (:meth:`of`), so the hot path reads ``out[at.torque]`` instead of magic offsets."""

    tau_ff: slice
    """feed-forward tensions [N]"""
    torque: slice
    """motor torques [N m] (clipped)"""
    q_d: slice
    """desired drum angles [rad]"""
    e: slice
    """angle errors q_d - q [rad]"""
    ie: slice
    """new integral of e [rad s]"""
    residual: slice
    """new low-passed isolation residual tau_m - reference [N]"""
    reference: slice
    """the detector's reference: tau_ff, or its envelope during a release [N]"""
    counters: slice
    """stuck-sensor counters [samples]"""
    found: int
    """1: the tension solve found finite tensions"""
    err: int
    """accuracy of the fast decomposition (the reference path above DECOMP_TOL)"""
    inputs_finite: int
    """1: q, q_dot and tau_m are all finite"""
    torque_finite: int
    """1: every torque is finite"""
    max_counter: int
    """the largest stuck-sensor counter"""
    monitor: slice
    """the :class:`_FaultMonitor`'s output vector (5 m + 4)"""

    @classmethod
    def of(cls, m: int) -> _FusedOutput:
        """The layout for m cables: 8 blocks of m, then 5 scalars, in field order, then
        the fault monitor's 5 m + 4 values."""
        blocks = [slice(i * m, (i + 1) * m) for i in range(8)]
        n = 8 * m + 5
        return cls(*blocks, *range(8 * m, n), slice(n, n + 5 * m + 4))

    @property
    def size(self) -> int:
        """Length of the output vector."""
        return self.monitor.stop


class _FusedLaw:
    """One compiled call for a whole nominal period: input checks, the stuck-sensor
    counters, the tension distribution (the RealtimeSolver's own CasADi function,
    ``cdpr_ws.tension.realtime.build_realtime_function``, behind a pseudo-inverse branch),
    the detector's reference and the isolation residual, :class:`_ControlLaw`, and the
    :class:`_FaultMonitor`'s checks.

    Inputs: x, x_dot, x_ddot (6); t_min, t_max, q, q_dot, tau_m, int e, weights, gate
    mask (0 on a released cable), residual, envelope (m); release flag (1); previous
    tau_m, stuck counters (m); previous q and q_dot (m), fault counters (3 m); the gap
    since the previous period (1) [s]; optionally (zero when not given) offsets added to
    the law's q and q_dot but not to the checks' (m each), the friction compensation
    kept at the true q_dot (a release's wind-in, :mod:`cdpr_ws.control.windin`).
    Output: one vector laid out by :class:`_FusedOutput` (``self.at``): tau_ff, torque,
    q_d, e, int e, residual, reference, counters (m each); found (and finite), err,
    inputs finite, torque finite, max counter; the fault monitor's vector.
    """

    def __init__(
        self, robot: Robot, law: _ControlLaw, cfg: ControllerConfig, monitor: _FaultMonitor
    ) -> None:
        m = robot.m
        self.m = m
        model = get_model(robot)
        tda = _tension_branches(model, m)
        MX = ca.MX.sym
        x, xd, xdd = MX("x", 6), MX("xd", 6), MX("xdd", 6)
        names = ("lo", "hi", "q", "qd", "tm", "ie", "w", "gm", "res", "env")
        lo, hi, q, qd, tm, ie, weight, gmask, resid, env = (MX(n, m) for n in names)
        rel_on = MX("rel", 1)
        prev, counts = MX("prev", m), MX("cnt", m)
        q_prev, qd_prev, fcounts = MX("qp", m), MX("qdp", m), MX("fcnt", 3 * m)
        gap = MX("gap", 1)
        q_off, qd_off = MX("qoff", m), MX("qdoff", m)

        def finite(v):  # |v| < INPUT_LIMIT is false for NaN and inf (v - v would be
            # simplified to 0 symbolically, and fmax/mmax drop NaN)
            return ca.sum1(ca.fabs(v) < INPUT_LIMIT) == v.numel()

        inputs_ok = ca.logic_and(ca.logic_and(finite(q), finite(qd)), finite(tm))
        # a sensor that changes by at most stuck_tolerance is stuck (NaN: never)
        counts_new = ca.if_else(
            ca.fabs(tm - prev) <= cfg.stuck_tolerance, counts + 1, ca.DM.zeros(m)
        )
        _, _, tau_p, _, err0 = model.f_tda_sym(x, ca.DM.zeros(6), 1.0)
        inside = ca.logic_and(ca.mmin(tau_p - lo) >= -FEAS_TOL, ca.mmax(tau_p - hi) <= FEAS_TOL)
        tau, found, err = tda(inside, x, lo, hi, tau_p, err0)
        ok = ca.logic_and(found > 0.5, finite(tau))
        gate = gmask * (tm > cfg.slack_tension)
        torque, q_d, e, ie_new, _ = law.symbolic(
            x, xd, xdd, tau, q + q_off, qd + qd_off, ie, weight, gate
        )
        # the friction compensation at the drums' true rate (0 without offsets)
        torque = law.limited(torque + law.friction(qd, weight) - law.friction(qd + qd_off, weight))
        env_new = ca.fmax(env, tau)
        ref = ca.if_else(rel_on > 0.5, env_new, tau)
        gain = 1.0 - math.exp(-cfg.dt / cfg.isolation_time)
        resid_new = resid + gain * (tm - ref - resid)
        mon, _ = monitor.symbolic(
            rel_on, x, xdd, gap, q, qd, q_prev, qd_prev, tm, q_d, tau, torque, fcounts
        )
        # in the order of _FusedOutput's fields
        vec = ca.vertcat(
            tau,
            torque,
            q_d,
            e,
            ie_new,
            resid_new,
            ref,
            counts_new,
            ok,
            err,
            inputs_ok,
            finite(torque),
            ca.mmax(counts_new),
            mon,
        )
        self.at = _FusedOutput.of(m)
        if vec.numel() != self.at.size:
            raise AssertionError("the fused law's outputs do not match _FusedOutput")
        ins = [x, xd, xdd, lo, hi, q, qd, tm, ie, weight, gmask, resid, env, rel_on, prev]
        fun = ca.Function(
            "cdpr_ctrl_fused",
            [*ins, counts, q_prev, qd_prev, fcounts, gap, q_off, qd_off],
            [ca.densify(vec)],
        )
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrlfused")
        self.function = fun
        self._bind(fun, [6, 6, 6] + [m] * 10 + [1, m, m] + [m, m, 3 * m, 1, m, m])

    def _bind(self, fun, sizes: list[int]) -> None:
        """The call's buffer, bound to input arrays of ``sizes`` and the output vector."""
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(k) for k in sizes]
        self._out = np.zeros(self.at.size)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf
        self._offsets = False  # the law's offsets were set by the last call

    def __call__(self, *args) -> np.ndarray:
        """The output vector (a fresh copy) for the 20 inputs in order, or the 22 with
        the law's offsets (left zero when not given)."""
        n = len(args)
        if n not in (20, 22):
            raise TypeError(f"the fused law takes 20 or 22 inputs, got {n}")
        for dst, src in zip(self._in, args, strict=False):
            dst[:] = src
        if n == 22:
            self._offsets = True
        elif self._offsets:
            self._in[20][:] = 0.0
            self._in[21][:] = 0.0
            self._offsets = False
        self._trigger()
        return self._out.copy()


def _tension_branches(model, m: int):
    """The tension distribution as a conditional CasADi call: the pseudo-inverse
    tensions when they respect the bounds (then lam = 0 is the minimum-norm solution,
    tau_p being orthogonal to ker W), else the full polygon search (the RealtimeSolver's
    own function); only the taken branch is evaluated."""
    rt = build_realtime_function(model)
    sx = ca.SX.sym
    bx, blo, bhi, btp, berr = sx("x", 6), sx("lo", m), sx("hi", m), sx("tp", m), sx("e")
    full_out = rt(bx, ca.DM.zeros(6), 1.0, blo, bhi)
    f_full = ca.Function(
        "cdpr_ctrl_tda_full",
        [bx, blo, bhi, btp, berr],
        [full_out[0], full_out[2], full_out[7]],
    )
    f_fast = ca.Function("cdpr_ctrl_tda_pinv", [bx, blo, bhi, btp, berr], [btp, ca.SX(1.0), berr])
    return ca.Function.conditional("cdpr_ctrl_tda", [f_full], f_fast)
