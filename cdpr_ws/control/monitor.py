"""The fault checks that run in every state (docs/control.md#faults)."""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ..drive import WinchModel
from ..model import compile_or_keep, get_model
from ..robot import Robot
from .config import INPUT_LIMIT, ControllerConfig
from .fsm import Stop

SENSOR_SHARE = 0.5
"""A tension reading is called wrong by the platform's equilibrium when the offset of
that one sensor that best explains the residual wrench is at least this share of the
reading's gap (to the distribution, or to what the encoder implies) [-]: a hand on a
cable, or a truly slack cable, leaves the equilibrium of the measured tensions nearly
balanced, a sensor off by delta unbalances it by delta along its cable."""
SENSOR_FLOOR = 25.0
"""... and at least this much [N]: the model's error leaves more. On the realistic plant
(+20 % payload, fitted out; pose and geometry errors, not) an impact's controlled stop
showed single-sensor offsets of +-12 N on four cables (seed 13 of the impacts); 10 N
refused that stop's legitimate yielding."""
CONTACT_SLACK = 5.0
"""From a reacted-to collision until ``reset()`` or a re-arm, a tension reading at most
this [N] is a slack cable, not a disagreement with its encoder [N]. A hand moves the
platform off the desired pose, where both witnesses are computed (the tension the drum
angle implies, and the equilibrium, which the hand's force unbalances): in 30 release
runs (paper filter, mid-point thresholds, model plant) all 4 stops were "cable 6
disagrees with its encoder" on a truly slack cable reading -1.4 to +1.0 N (noise 2/3 N
std), the equilibrium putting it 74-135 N low. The bound: a sensor that fails to at
most 5 N during a contact is seen by the disagreement check only at the re-arm's
confirmation (docs/control.md#monitoring)."""
YIELD_FLOOR = 40.0
"""The floor of a controlled stop's yield gate [N] (``ControlledStop.confirmed``): a stop
pays a cable out unless its single-sensor offset exceeds max(SENSOR_SHARE excess, this).
Higher than SENSOR_FLOOR: the platform springing back after an impact is not at the
desired (rest) acceleration, so the equilibrium's residual is larger while it moves. On
the realistic plant the spring-back of seed 13 of the impacts showed single-sensor
offsets up to 35 N (cable 8 at 29.6 N, 22.6 N over its distribution); with the 25 N
floor that stop's yielding was refused and cable 8 went 1.8 N over t_max."""


def _default_tension_range(robot: Robot) -> tuple[float, float]:
    """Plausible tension readings [N]: (-5 N, 10 max t_max), or (-5 N, 1e4 N) when no
    upper bound is finite (docs/control.md#faults)."""
    finite = robot.t_max[np.isfinite(robot.t_max)]
    return -5.0, 10.0 * float(finite.max()) if finite.size else 1e4


class _FaultMonitor:
    """The plausibility checks of one period, as one compiled call (docs/control.md#faults):
    per cable, the counters of an implausible tension reading, of a tension/encoder
    disagreement and of a saturated torque, the encoder's consistency error across the
    period's gap, and the single-sensor offsets that best explain the platform's
    equilibrium.

    The equilibrium: with the measured tensions at the desired pose x, the residual
    wrench is e = W(x) tau_m + w_g(x) - m x''. A sensor k off by delta makes e = delta w_k; a
    payload error adds p w_p (w_p = [e_z; (R c) x e_z]). For every k the least-squares
    (delta_k, p) of e = delta_k w_k + p w_p is the offset of sensor k that explains e
    best [N] (a hand on a cable bends it and leaves e small and across the cable; a
    truly slack cable read as slack leaves e ~ 0).

    Inputs: release flag (1); x, x'' (6 each); gap (1) [s]; q, q_dot, previous q, previous q_dot,
    tau_m, q_d, tau_ff, torque (m each); counters (3 m: implausible, disagreement,
    saturation).
    Output: one vector: the new counters (3 m), the encoder errors (m) [rad], then the
    three counters' maxima and the largest encoder error, then delta (m) [N].
    """

    def __init__(self, robot: Robot, winch: WinchModel, cfg: ControllerConfig, limit) -> None:
        m = robot.m
        self.m = m
        sx = ca.SX.sym
        model = get_model(robot)
        x = model.x_sym
        rel, gap, xdd = sx("rel"), sx("gap"), sx("xdd", 6)
        q, qd, qp, qdp, tm, qdes, tff, torque = (
            sx(n, m) for n in ("q", "qd", "qp", "qdp", "tm", "qdes", "tff", "G")
        )
        cnt = sx("cnt", 3 * m)
        self.tension_range = cfg.tension_range or _default_tension_range(robot)
        lo, hi = self.tension_range
        c_imp, c_dis, c_sat = cnt[0:m], cnt[m : 2 * m], cnt[2 * m :]
        implausible = ca.logic_or(tm < lo, tm > hi)
        # the winch model: the tension that the drum angle q implies at the desired pose;
        # q_d = (L_zero - (l + l_d) / c) / r_d gives l + l_d = c L0(q_d)
        rd = ca.DM(winch.drum_radius)
        lz = ca.DM(winch.length_zero)
        l0 = lz - rd * q
        c = 1.0 + tff / winch.es if cfg.elastic_compensation else ca.DM.ones(m)
        tau_enc = ca.fmax(winch.es * (c * (lz - rd * qdes) - l0) / l0, 0.0)
        delta = _sensor_offsets(robot, model, x, xdd, tm)
        gap_enc = tau_enc - tm
        # a reading below what its drum implies is a fault only where the equilibrium
        # also says that sensor reads low: a healthy sensor on a truly slack cable is not
        wrong = delta < -ca.fmax(SENSOR_SHARE * gap_enc, SENSOR_FLOOR)
        disagree = ca.logic_and(gap_enc > cfg.disagreement_tension, wrong)
        saturated = ca.fabs(torque) >= ca.DM(limit) * (1.0 - 1e-9)
        enc = ca.fabs(q - qp - 0.5 * gap * (qd + qdp))
        new = ca.vertcat((c_imp + 1) * implausible, (c_dis + 1) * disagree, (c_sat + 1) * saturated)
        vec = ca.vertcat(
            new,
            enc,
            ca.mmax(new[0:m]),
            ca.mmax(new[m : 2 * m]),
            ca.mmax(new[2 * m :]),
            ca.mmax(enc),
            delta,
        )
        fun = ca.Function(  # rel: unused, every state runs the same checks
            "cdpr_ctrl_monitor",
            [rel, x, xdd, gap, q, qd, qp, qdp, tm, qdes, tff, torque, cnt],
            [ca.densify(vec), ca.densify(tau_enc)],
        )
        # the offsets alone, of this period's sample: a stop asks before it pays out
        off = ca.Function("cdpr_ctrl_offsets", [x, xdd, tm], [ca.densify(delta)])
        self.symbolic = fun
        self.function = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun, off), self.codegen_used = compile_or_keep([fun, off], "ctrlmon")
        self._fun = fun
        obuf, self._off_trigger = off.buffer()
        self._off_in = [np.zeros(6), np.zeros(6), np.zeros(m)]
        self._off_out = np.zeros(m)
        for i, v in enumerate(self._off_in):
            obuf.set_arg(i, memoryview(v))
        obuf.set_res(0, memoryview(self._off_out))
        self._obuf = obuf
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(1), np.zeros(6), np.zeros(6), np.zeros(1)]
        self._in += [np.zeros(m) for _ in range(8)] + [np.zeros(3 * m)]
        self._out = np.zeros(5 * m + 4)
        self._tau_enc = np.zeros(m)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        buf.set_res(1, memoryview(self._tau_enc))
        self._buf = buf

    def __call__(self, *args) -> np.ndarray:
        """The output vector (a view, valid until the next call) for the 13 inputs."""
        for dst, src in zip(self._in, args, strict=True):
            dst[:] = src
        self._trigger()
        return self._out

    def offsets(self, x: np.ndarray, xdd: np.ndarray, tm: np.ndarray) -> np.ndarray:
        """delta (m,) [N] of this sample (:func:`_sensor_offsets`; a copy): the offset of
        each sensor alone that best explains the platform's equilibrium at pose x."""
        self._off_in[0][:] = x
        self._off_in[1][:] = xdd
        self._off_in[2][:] = tm
        self._off_trigger()
        return self._off_out.copy()

    def implied_tension(self) -> np.ndarray:
        """The tensions [N] the drum angles implied at the last call (a copy)."""
        return self._tau_enc.copy()


def _sensor_offsets(robot: Robot, model: Any, x: Any, xdd: Any, tm: Any) -> Any:
    """delta (m) [N]: per sensor k, the offset of that sensor alone that best explains
    the residual wrench W(x) tau_m + w_g(x) - m x'' (the platform's translational
    inertia at the desired acceleration), a payload error fitted out with it."""
    w_mat, w_g = model.W_sym, model.w_g_sym
    e = w_mat @ tm + w_g - ca.vertcat(robot.mass * xdd[0:3], ca.DM.zeros(3))
    ez = ca.DM([0.0, 0.0, 1.0])
    w_p = ca.vertcat(ez, ca.cross(model.R_sym @ ca.DM(robot.com), ez))
    out = []
    for k in range(robot.m):
        a = ca.horzcat(w_mat[:, k], w_p)
        sol = ca.solve(a.T @ a, a.T @ e)
        out.append(sol[0])
    return ca.vertcat(*out)


def check_vector(value: Any, name: str, fault: str, m: int) -> np.ndarray:
    """``value`` as a float (m,) array; a missing, malformed, non-finite or out-of-range
    sample raises :class:`Stop` (fault) naming the cables."""
    if value is None:
        raise Stop(fault, f"{name} sample missing")
    if type(value) is np.ndarray and value.dtype == np.float64:
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as err:
            raise Stop(fault, f"{name}: not numbers ({type(value).__name__})") from err
    if arr.shape != (m,):
        raise Stop(fault, f"{name}: expected shape ({m},), got {arr.shape}")
    if not np.abs(arr).max() < INPUT_LIMIT:  # one reduction; NaN is not < anything
        bad = ~np.isfinite(arr)
        if bad.any():
            cables = ", ".join(str(i + 1) for i in np.nonzero(bad)[0])
            raise Stop(fault, f"{name}: non-finite value on cable(s) {cables}")
        big = np.nonzero(np.abs(arr) >= INPUT_LIMIT)[0]
        cables = ", ".join(str(i + 1) for i in big)
        raise Stop(
            fault,
            f"{name}: value out of range on cable(s) {cables} ({arr[big[0]]:.3g}; "
            f"|value| must be < {INPUT_LIMIT:g})",
        )
    return arr


def raise_faults(c: Any, out: np.ndarray, args: tuple, gap: float) -> None:
    """Raise :class:`Stop` for the first fault in the monitor's output ``out`` (computed
    from ``args``, its 12 inputs) of controller ``c``: an encoder whose angle changed
    more than its rate explains across the gap [s] (the tolerance scales with the gap),
    a tension reading outside ``tension_range``, a tension far below what the drum
    angle implies and the equilibrium confirms, a torque held at its limit."""
    cfg = c.config
    m = c.m
    _, _, _, _, q, _, qp, _, tm, _, _, torque, _ = args
    n4 = 4 * m
    tol = cfg.encoder_tolerance * max(1.0, gap / cfg.dt)
    if out[n4 + 3] > tol:
        i = int(np.argmax(out[3 * m : n4]))
        raise Stop(
            "encoder",
            f"drum encoder of cable {i + 1}: the angle changed by "
            f"{q[i] - qp[i]:.4g} rad in {gap * 1e3:.3g} ms, {out[3 * m + i]:.3g} rad more "
            f"than its rate explains (limit {tol:g} rad)",
        )
    n = cfg.implausible_samples
    if n and out[n4] >= n:
        i = int(np.argmax(out[:m]))
        lo, hi = c.tension_range
        raise Stop(
            "sensor",
            f"tension sensor of cable {i + 1}: implausible reading {tm[i]:.4g} N "
            f"(plausible range [{lo:g}, {hi:g}] N) for {n} samples",
        )
    n = cfg.disagreement_samples
    if n and out[n4 + 1] >= n:
        i = int(np.argmax(out[m : 2 * m]))
        low = -float(c._monitor(*args)[n4 + 4 + i])
        implied = c._monitor.implied_tension()[i]
        raise Stop(
            "sensor",
            f"tension sensor of cable {i + 1} disagrees with its encoder: it reads "
            f"{tm[i]:.4g} N, {implied - tm[i]:.3g} N below the {implied:.4g} N that the "
            f"drum angle implies, and the other cables' equilibrium puts it "
            f"{low:.3g} N low, for {n} samples",
        )
    n = cfg.saturation_samples
    if n and out[n4 + 2] >= n:
        i = int(np.argmax(out[2 * m : 3 * m]))
        raise Stop(
            "actuator",
            f"motor torque of cable {i + 1} saturated at {torque[i]:+.3g} N m (limit "
            f"{c.torque_limit[i]:.3g} N m) for {n} samples",
        )


class StuckCounter:
    """Per sensor, how many samples in a row it changed by at most ``stuck_tolerance``
    [N]; ``stuck_samples`` of them is a stuck sensor."""

    def __init__(self, m: int, cfg: ControllerConfig) -> None:
        self.m = m
        self.tolerance = cfg.stuck_tolerance
        self.samples = cfg.stuck_samples
        self.reset()

    def reset(self) -> None:
        """No previous sample."""
        self.prev = np.full(self.m, np.nan)
        self.same = np.zeros(self.m)

    def check(self, tm: np.ndarray) -> None:
        """Count this sample; raise :class:`Stop` for a stuck sensor."""
        with np.errstate(invalid="ignore"):
            same = np.abs(tm - self.prev) <= self.tolerance
        self.prev = tm.copy()
        self.same = np.where(same, self.same + 1.0, 0.0)
        self.raise_if_stuck(tm)

    def raise_if_stuck(self, tm: np.ndarray) -> None:
        """Raise :class:`Stop` where a counter has reached ``stuck_samples``."""
        n = self.samples
        if n and self.same.max() >= n:
            i = int(np.argmax(self.same))
            raise Stop(
                "sensor",
                f"tension sensor of cable {i + 1} stuck at {tm[i]:.6g} N for {n} samples",
            )


class Checks:
    """The fault monitor's period of controller ``c``: the inputs checked, the encoder's
    previous sample (its fields ``_t_enc``, ``_q_prev``, ``_qd_prev``, ``_fcount``,
    ``_delta``), the compiled checks run and their faults raised."""

    def __init__(self, c: Any) -> None:
        self.c = c

    def inputs(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """(q, q_dot, tau_m) checked as arrays, the stuck counters advanced."""
        c = self.c
        m = c.m
        q = check_vector(q, "drum angle q", "input", m)
        q_dot = check_vector(q_dot, "drum rate q_dot", "input", m)
        tm = check_vector(tau_measured, "tension", "sensor", m)
        c._stuck.check(tm)
        return q, q_dot, tm

    def previous(self, t: float, q: np.ndarray, q_dot: np.ndarray):
        """(q, q_dot, gap [s]) of the previous monitored period for the encoder check;
        where there is none (the first period), values that make its error 0."""
        c = self.c
        if math.isnan(c._t_enc):
            dt = c.config.dt
            return q - dt * q_dot, q_dot, dt
        return c._q_prev, c._qd_prev, t - c._t_enc

    def monitor_period(self, t, x, xdd, q, q_dot, tm, q_d, tau_ff, torque, out=None,
                       qp=None, qdp=None, gap=None) -> None:  # fmt: skip
        """The fault monitor's checks of this period (its output ``out`` from the fused
        call, or computed here); raises :class:`Stop` on a fault."""
        c = self.c
        if qp is None:
            qp, qdp, gap = self.previous(t, q, q_dot)
        qp, qdp = qp.copy(), qdp.copy()  # (the message reports the real jump)
        args = (0.0, x, xdd, gap, q, q_dot, qp, qdp, tm, q_d, tau_ff, torque, c._fcount)
        if out is None:
            out = c._monitor(*args)
        m = c.m
        c._t_enc = t
        c._q_prev[:] = q
        c._qd_prev[:] = q_dot
        if c._in_contact and tm.min() <= CONTACT_SLACK:  # a slack cable under a contact
            out = out.copy()
            dis = out[m : 2 * m]
            dis[tm <= CONTACT_SLACK] = 0.0
            out[4 * m + 1] = dis.max()
        c._fcount[:] = out[: 3 * m]
        c._delta = out[4 * m + 4 :].copy()
        raise_faults(c, out, args, gap)
