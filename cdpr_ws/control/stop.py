"""The controlled stop: decelerate, hold and yield, verify, brake (docs/control.md#stops).

A collision or the SFW ahead is a category-1 stop: the trajectory is brought to rest
along its path (``stop_decel``), the drives stay on and a cable measured over its yield
tension is paid out (it yields) while the platform's equilibrium confirms the reading,
and wound back once below it; the brakes go on once the platform has settled. The
states ``stop_decel`` -> ``stop_hold`` -> ``stop_verify`` -> ``braked``
(:mod:`cdpr_ws.control.fsm`); every check of the fault monitor runs in each of them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..lambda_space import DECOMP_TOL
from .config import (
    DRUM_OBSERVER_TIME,
    SLACK_WIND_SPEED,
    WIND_BACK_SPEED,
    WIND_BACK_TIME,
    YIELD_HEADROOM,
    YIELD_HYSTERESIS,
    YIELD_TIME,
)
from .detectors import _plain
from .fsm import Stop
from .monitor import SENSOR_SHARE, YIELD_FLOOR, check_vector
from .status import ControlStatus

__all__ = ["ControlledStop"]


class ControlledStop:
    """The data and the periods of a controlled stop of controller ``c``.

    Attributes:
        pay: drum angle paid out by the yielding (m,) [rad].
        y: this period's yield tensions (m,) [N].
        y_flagged: yield offsets over tau_ff of the flagged cables (m,) [N] (inf: none).
        last_ff: the stop's tension distribution (m,) [N].
        brake_t: when the motion comes to rest [s]; stop_t: when the stop began [s].
        contradicted: per cable, samples in a row whose excess the equilibrium
            contradicts [samples].
    """

    def __init__(self, c: Any) -> None:
        self.c = c
        m = c.m
        self.m = m
        self.rd = np.asarray(c.winch.drum_radius, dtype=float)
        self.inertia = np.asarray(c.robot.drive.motor_inertia, dtype=float) * np.ones(m)
        cfg = c.config
        confirm = float(cfg.yield_confirm_samples > 0)
        self._sw = np.array([0.0, 0.0, cfg.stop_yield_margin, confirm])  # (fast_law's)
        self._pay_max = cfg.stop_yield_length / self.rd
        self._zeros = np.zeros(m)
        self.reset()

    def reset(self) -> None:
        """No stop under way."""
        c = self.c
        self.pay = np.zeros(self.m)
        self.y = c.t_max.copy()
        self.y_flagged = np.full(self.m, math.inf)
        self.last_ff = c.t_max.copy()
        self.brake_t = math.inf
        self.stop_t = math.nan
        self.contradicted = np.zeros(self.m)
        self.drum = None  # (torque, q_dot) of the previous stop period: the observer's
        self.t_drum = np.full(self.m, np.nan)  # the drums' tension estimate [N]
        self.t_raw = np.full(self.m, np.nan)  # its unfiltered value this period [N]

    # ------------------------------------------------------------------ enter
    def enter(self, fault: str, t: float, tau_measured: Any) -> None:
        """Begin a controlled stop at t [s] (the ``stop_decel`` state's entry): the
        deceleration time from the desired speed, the flagged cables' yield offsets."""
        c = self.c
        if math.isnan(c._pause_t):
            xd = c.trajectory.sample(c._traj_time(float(t))[0])[1]
            # (scalar arithmetic: np.linalg.norm and an array maximum cost tens of
            # microseconds on this rarely run path)
            speed = math.sqrt(float(xd[0]) ** 2 + float(xd[1]) ** 2 + float(xd[2]) ** 2)
            decel = max(c.config.stop_decel, 1.5 * speed / c.config.stop_acceleration)
            c._pause_t = float(t)
            c._decel = decel
        else:  # paused by a release already (at rest, or at a retreat's target)
            decel, xd = 0.0, np.zeros(1)
        self.stop_t = float(t)
        # (the motion at rest from the pause's end: later than t only for a release
        # profile shorter than its deceleration)
        self.brake_t = max(float(t) + decel, c._pause_t + c._decel)
        self.pay[:] = 0.0
        self.contradicted[:] = 0.0
        self.drum = None
        self.t_drum = np.full(self.m, np.nan)
        self.t_raw = np.full(self.m, np.nan)
        self.y_flagged = self.flagged_offsets(fault, tau_measured)
        self.y = c.t_max - YIELD_HEADROOM
        self.last_ff = np.full(self.m, np.nan) if c._last is None else c._last.tau_ff
        c._start_settling()
        if decel > 0.0 and float(np.max(np.abs(xd))) > 1e-9:
            c._reason += f"; controlled stop over {decel:g} s"
        else:
            c._reason += "; controlled stop (at rest)"

    def flagged_offsets(self, fault: str, tau_measured: Any) -> np.ndarray:
        """(m,) yield offsets over tau_ff [N] of the cables the detector flagged (inf
        elsewhere): the tension a cable was measured at when flagged, within [tau_ff +
        margin / 2, min(tau_ff + margin, tau_adm(tau_ff))] (margin:
        ``stop_yield_margin``), less tau_ff. A flagged cable pulls no harder than it did
        at the detection, it gives way to the hand; the offset follows the tension
        distribution along the deceleration."""
        c = self.c
        off = np.full(self.m, math.inf)
        flags = c._detected
        last = c._last
        if fault != "collision" or not flags.any() or last is None:
            return off
        try:
            tm = np.asarray(tau_measured, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return off
        ff = last.tau_ff
        if not np.isfinite(ff).all():  # (nan_to_num only then: tens of us on a cold cache)
            ff = np.nan_to_num(ff, nan=0.0, posinf=0.0, neginf=0.0)
        if tm.shape != ff.shape or not np.isfinite(tm).all():
            return off
        margin = c.config.stop_yield_margin
        at = np.minimum(tm, ff + margin)
        adm = getattr(c.detector, "threshold_at", None)  # a user's may have none
        if adm is not None:
            try:
                a = np.asarray(adm(ff), dtype=float).reshape(-1)
                if a.shape == ff.shape:
                    at = np.fmin(at, a)  # NaN in the table: the measured tension
            except Exception:  # step() never raises: the measured tension then
                pass
        at = np.maximum(at, ff + 0.5 * margin)
        return np.where(flags, at - ff, off)

    # ------------------------------------------------------------------ periods
    def period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """One period of a controlled stop (:meth:`period_reference`): in two compiled
        calls (:meth:`period_fast`) where the controller has them and the inputs are
        plain float64 arrays of shape (m,), else the reference code."""
        c = self.c
        m = self.m
        if c._stop_law is None or not (
            _plain(q, m) and _plain(q_dot, m) and _plain(tau_measured, m)
        ):
            return self.period_reference(t, q, q_dot, tau_measured)
        return self.period_fast(t, q, q_dot, tau_measured)

    def period_fast(self, t: float, q: Any, q_dot: Any, tm: Any):
        """:meth:`period_reference` in two compiled calls: the fused nominal period's
        (tensions at the nominal bounds, input checks, stuck counters) and the stop's
        (:class:`cdpr_ws.control.stoplaw._StopLaw`); the same checks in the same order
        (inputs, stuck, the sequence, solver, contradiction, torque, the fault monitor).
        The desired pose is read before the sequence (which changes nothing it reads);
        the reference code redoes a pose where the fast decomposition is inaccurate."""
        c = self.c
        lo, hi = c.tension_range
        tm_used = tm
        if tm.min() < lo or tm.max() > hi:  # (NaN: the input check below stops)
            bad = (tm < lo) | (tm > hi)
            tm_used = np.where(bad, np.nan_to_num(self.last_ff, nan=0.0, posinf=0.0), tm)
        tau_now = c._tau_now
        x, xd, xdd = c._desired(t)
        qp, qdp, gap = c._previous(t, q, q_dot)
        stuck, ones, fa = c._stuck, c._ones, c._at
        f = c._fused(
            x, xd, xdd, c.t_min, c.t_max, q, q_dot, tm, c._ie, ones, ones, c._residual,
            c._tau_env, 0.0, stuck.prev, stuck.same, qp, qdp, c._fcount, gap,
        )  # fmt: skip
        if not f[fa.err] < DECOMP_TOL:  # (NaN included) the reference code
            c._tau_now = tau_now
            return self.period_reference(t, q, q_dot, tm)
        tau = f[fa.tau_ff]
        out = self.fast_law(x, xd, xdd, tau, q, q_dot, tm, tm_used, t, qp, qdp, gap)
        at = c._stop_law.at
        if f[fa.inputs_finite] < 0.5:  # a non-finite input: find it and stop
            check_vector(q, "drum angle q", "input", self.m)
            check_vector(q_dot, "drum rate q_dot", "input", self.m)
            check_vector(tm, "tension", "sensor", self.m)
        stuck.same = f[fa.counters]
        stuck.prev = tm.copy()
        if stuck.samples and f[fa.max_counter] >= stuck.samples:
            stuck.raise_if_stuck(tm)
        if self.sequence(t, tm_used):
            c._tau_now = tau_now  # (the reference code reads no pose once braked)
            return c._braked_period(t)
        if f[fa.found] < 0.5 or out[at.tau_finite] < 0.5:
            raise Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        self.last_ff = tau
        self.y = out[at.y]
        self.t_drum = out[at.t_drum]
        n = c.config.yield_confirm_samples
        if n:
            self.contradicted = out[at.contradicted]
            if out[at.max_contradicted] >= n:
                known = np.isfinite(self.t_drum)
                self.raise_contradicted(tm_used, np.where(known, tm_used - self.t_drum, 0.0),
                                        tm_used - tau)  # fmt: skip
        self.pay = out[at.pay]
        torque, q_d, e, c._ie = out[at.torque], out[at.q_d], out[at.e], out[at.ie]
        if out[at.torque_finite] < 0.5:
            raise Stop("internal", f"non-finite torque at t = {t:.3f} s")
        c._monitor_period(t, x, xdd, q, q_dot, tm, q_d, tau, torque, out[at.monitor], qp,
                          qdp, gap)  # fmt: skip
        self.drum = (torque, q_dot.copy())
        status = c._status(t, x, tau, c.t_max, q_d - self.pay, e, brake=False)
        c._last = status
        return torque, status

    def fast_law(self, x, xd, xdd, tau, q, q_dot, tm, tm_used, t, qp, qdp, gap):
        """The stop's compiled call (:class:`cdpr_ws.control.stoplaw._StopLaw`) on this
        period's tensions tau: its output vector (a copy)."""
        c = self.c
        drum = self.drum
        sw = self._sw
        sw[0] = t >= self.brake_t
        sw[1] = drum is not None
        g_prev, qd_prev = (self._zeros, self._zeros) if drum is None else drum
        return c._stop_law(
            x, xd, xdd, tau, c.t_max, q, q_dot, tm, tm_used, c._ie, self.pay, self.y_flagged,
            self.t_drum, self.contradicted, g_prev, qd_prev, sw, self._pay_max, qp, qdp,
            c._fcount, gap,
        )  # fmt: skip

    def period_reference(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """One period of a controlled stop: the trajectory slowed to rest along its path,
        the tension distribution with the nominal bounds and the law (no detector); every
        check of the fault monitor. The drives stay on: a cable measured above its yield
        tension (:meth:`yield_tensions`) and confirmed by the equilibrium is paid out
        (:meth:`advance_pay`), its integrator frozen, and wound back once below it. The
        brakes go on after ``stop_hold`` at rest, once the platform has settled
        (:meth:`sequence`). A fault raises :class:`Stop` (then: brake)."""
        c = self.c
        cfg = c.config
        q, q_dot, tm = c._inputs(t, q, q_dot, tau_measured)
        lo, hi = c.tension_range
        # an implausible reading (not yet a fault) is not acted on: the distribution's
        # (nan_to_num only then: it costs several microseconds)
        tm_used = tm
        if tm.min() < lo or tm.max() > hi:
            bad = (tm < lo) | (tm > hi)
            tm_used = np.where(bad, np.nan_to_num(self.last_ff, nan=0.0, posinf=0.0), tm)
        if self.sequence(t, tm_used):
            return c._braked_period(t)
        x, xd, xdd = c._desired(t)
        res = c.solver.solve(x, c.t_min, c.t_max)
        if not res.found or not math.isfinite(res.tau.sum()):
            raise Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        self.last_ff = res.tau
        self.y = self.yield_tensions(res.tau, t >= self.brake_t)
        self.observe(q_dot)
        rate = self.advance_pay(tm_used, q, res.tau)
        # the law tracks q_d - pay: e = q_d - (q + pay), e' = q_d' - (q' + pay'); the
        # integrators are frozen on a cable above its yield tension or slack
        # (anti-windup: a wound-up integral winds the cable in hard once the hand lets
        # go), also once its paid-out length is at stop_yield_length
        gate = ((tm_used <= self.y) & (tm_used > cfg.slack_tension)).astype(float)
        torque, q_d, e, c._ie = c._law(
            x, xd, xdd, res.tau, q + self.pay, q_dot + rate, c._ie, c._ones, gate
        )[:4]
        if rate.any():  # the law's friction compensation took q' + pay': from q' again
            torque = np.clip(
                torque + self.friction(q_dot) - self.friction(q_dot + rate),
                -c.torque_limit,
                c.torque_limit,
            )
        if not math.isfinite(torque.sum()):
            raise Stop("internal", f"non-finite torque at t = {t:.3f} s")
        c._monitor_period(t, x, xdd, q, q_dot, tm, q_d, res.tau, torque)
        self.drum = (torque, np.array(q_dot, dtype=float))
        status = c._status(t, x, res.tau, c.t_max, q_d - self.pay, e, brake=False)
        c._last = status
        return torque, status

    def sequence(self, t: float, tm: np.ndarray) -> bool:
        """The stop's sequence events of this period, in order (at_rest, timeout,
        hold_elapsed, quiet); True once braked. ``stop_hold`` after the motion came to
        rest, with no cable paid out by more than 1 mm, none above its yield tension and
        the tensions settled for ``settle_time`` (on the residuals to the last tension
        distribution): quiet; or ``stop_brake_timeout`` after the motion came to rest."""
        c = self.c
        cfg = c.config
        fsm = c.fsm
        if fsm.state.name == "stop_decel" and t >= self.brake_t:
            fsm.fire("at_rest", t)
        if t - self.brake_t >= cfg.stop_brake_timeout:  # from the end of the motion
            c._reason += (
                f"; braked at the timeout t = {t:.3f} s ({cfg.stop_brake_timeout:g} s at "
                f"rest), not settled"
            )
            fsm.fire("timeout", t)
            return True
        last = c._last
        if last is not None and last.mode == "stop":  # the residual to this stop's tau_ff
            c._residual = c._residual + c._iso_gain * (tm - last.tau_ff - c._residual)
        settled = c._settled()  # the low-passes follow from the stop on
        if fsm.state.name == "stop_hold" and t >= self.brake_t + cfg.stop_hold:
            fsm.fire("hold_elapsed", t)
        if fsm.state.name != "stop_verify":
            return False
        quiet = float(np.max(self.pay * self.rd)) <= 1e-3 and bool(np.all(tm <= self.y))
        # settled for settle_time itself (not _settled()'s re-arming timeout)
        if quiet and settled and c._settle_n * cfg.dt >= cfg.settle_time - 1e-12:
            c._reason += f"; at rest, settled and braked at t = {t:.3f} s"
            fsm.fire("quiet", t)
            return True
        return False

    def observe(self, q_dot: np.ndarray) -> None:
        """Advance the drums' tension estimate ``t_drum`` [N] by this period: from the
        winch equation I_m q'' + f(q') + r_d T = Gamma, T = (Gamma - I_m q'' - f(q')) /
        r_d with the previous period's torque, the drum acceleration from the two last
        rates and the law's friction model, low-passed over ``DRUM_OBSERVER_TIME``. It
        reads no tension sensor and needs no platform acceleration, so it holds while
        the platform moves (a hand's push, a swing): the witness a stop's yield asks."""
        if self.drum is None:
            return
        c = self.c
        torque, qd_prev = self.drum
        qdd = (np.asarray(q_dot, dtype=float) - qd_prev) / c.config.dt
        raw = (torque - self.inertia * qdd - self.friction(qd_prev)) / self.rd
        self.t_raw = raw
        if not np.isfinite(self.t_drum).all():
            self.t_drum = raw
            return
        a = min(1.0, c.config.dt / DRUM_OBSERVER_TIME)
        self.t_drum = self.t_drum + a * (raw - self.t_drum)

    def friction(self, q_dot: np.ndarray) -> np.ndarray:
        """The law's friction compensation at drum rates q_dot [N m] (weight 1)."""
        c = self.c
        d = c.robot.drive
        sgn = np.clip(q_dot / c.config.friction_band, -1.0, 1.0)
        return d.coulomb_friction * sgn + d.viscous_friction * q_dot

    def yield_tensions(self, tau_ff: np.ndarray, at_rest: bool) -> np.ndarray:
        """This period's yield tensions [N]: t_max - ``YIELD_HEADROOM`` while
        decelerating (the path's dynamics load the cables beyond the static
        distribution), and at rest also at most tau_ff + ``stop_yield_margin``; never
        below min(tau_ff + margin / 2, t_max), so a cable that the distribution itself
        loads near t_max does not yield at its normal load; a flagged cable's
        (:meth:`enter`): tau_ff + its offset at the detection."""
        c = self.c
        margin = c.config.stop_yield_margin
        y = c.t_max - YIELD_HEADROOM
        if at_rest:
            y = np.minimum(tau_ff + margin, y)
        y = np.minimum(y, tau_ff + self.y_flagged)
        return np.maximum(y, np.minimum(tau_ff + 0.5 * margin, c.t_max))

    def confirmed(self, tm: np.ndarray, tau_ff: np.ndarray, over: np.ndarray) -> np.ndarray:
        """(m,) bool: the cable's drum confirms the excess of its reading over its yield
        tension: the reading is at most max(SENSOR_SHARE (tau_m - tau_ff), YIELD_FLOOR)
        above the tension the drum's dynamics show (:meth:`observe`). A reading its drum
        contradicts for ``yield_confirm_samples`` in a row is a sensor fault (raises
        :class:`Stop`); before the observer has its first period (the stop's first
        sample), no cable is paid out and none is counted. The drum, unlike the
        platform's equilibrium with the desired acceleration, is a witness in motion
        too: a hand's push or a thrown platform loads the cable and its drum alike.

        While the estimate is catching up with its own unfiltered value (they differ by
        more than ``YIELD_FLOOR``: a tension step, which the 10 ms filter lags), a
        contradicted sample is not paid out and not counted either; the counter holds.
        A sensor offset or gain leaves both values at the true tension, so it is still
        counted. (Campaign seed 1107: a 91 N step in one period, the filter 47 N behind
        for 5 samples, a false sensor fault that braked the drum under a pushing hand.)"""
        c = self.c
        n = c.config.yield_confirm_samples
        if not n:
            return np.ones(self.m, dtype=bool)
        known = np.isfinite(self.t_drum)
        delta = np.where(known, tm - self.t_drum, 0.0)  # the reading over its drum's [N]
        excess = tm - tau_ff  # (both finite: checked inputs, a found solution)
        wrong = (over > 0.0) & (delta > np.maximum(SENSOR_SHARE * excess, YIELD_FLOOR))
        catching = known & (np.abs(np.where(known, self.t_raw - self.t_drum, 0.0)) > YIELD_FLOOR)
        held = np.where(catching, self.contradicted, self.contradicted + 1.0)
        self.contradicted = np.where(wrong, held, 0.0)
        if self.contradicted.max() >= n:
            self.raise_contradicted(tm, delta, excess)
        return ~wrong & known

    def raise_contradicted(self, tm: np.ndarray, delta: np.ndarray, excess: np.ndarray):
        """Raise the sensor fault of the cable contradicted longest (:meth:`confirmed`):
        its reading tm, its excess over the distribution and over its drum's [N]."""
        n = self.c.config.yield_confirm_samples
        i = int(np.argmax(self.contradicted))
        raise Stop(
            "sensor",
            f"tension sensor of cable {i + 1} reads {tm[i]:.4g} N, {excess[i]:.3g} N over "
            f"the distribution, but its drum's dynamics put it {delta[i]:.3g} N high, for "
            f"{n} samples: not paid out on its word",
        )

    def advance_pay(self, tm: np.ndarray, q: np.ndarray, tau_ff: np.ndarray) -> np.ndarray:
        """Advance the stop's paid-out drum angle by one period; returns its rate
        [rad/s]. Above its yield tension y (:meth:`yield_tensions`), and confirmed by the
        equilibrium (:meth:`confirmed`), a cable is paid out at (tau_m - y) / (ES / L0) /
        ``YIELD_TIME`` of length (L0 = L_zero - r_d q, the unstretched length: ES / L0 is
        the cable's stiffness [N/m]), up to ``stop_yield_length`` in all;
        ``YIELD_HYSTERESIS`` below y it is wound back to its path (time constant
        ``WIND_BACK_TIME`` plus ``WIND_BACK_SPEED``; slack, below half its tension
        distribution's, at ``SLACK_WIND_SPEED`` at most); never wound in beyond it
        (pay >= 0)."""
        c = self.c
        cfg = c.config
        w = c.winch
        rd = self.rd
        over = tm - self.y
        ok = self.confirmed(tm, tau_ff, over)
        l0 = np.maximum(w.length_zero - rd * q, 1e-3)
        rate = np.where((over > 0.0) & ok, over * l0 / (w.es * rd * YIELD_TIME), 0.0)
        # wound back below its yield tension: taut (above half its distribution's
        # tension) exponentially; slack at SLACK_WIND_SPEED at most, so that it comes
        # taut gently (a slack cable presses no hand, and left slack it leaves the
        # platform on the other cables, out of the SFW after a large yield)
        back = (over < -YIELD_HYSTERESIS) & (self.pay > 0.0)
        taut = tm > 0.5 * self.last_ff
        speed = np.where(
            taut,
            self.pay / WIND_BACK_TIME + WIND_BACK_SPEED / rd,
            np.minimum(self.pay / WIND_BACK_TIME + WIND_BACK_SPEED / rd, SLACK_WIND_SPEED / rd),
        )
        rate = np.where(back, -speed, rate)
        pay = np.clip(self.pay + cfg.dt * rate, 0.0, cfg.stop_yield_length / rd)
        rate = (pay - self.pay) / cfg.dt
        self.pay = pay
        return rate


def braked_status(c: Any, t: Any) -> tuple[np.ndarray, ControlStatus]:
    """Zero torque and the brakes on (the ``braked`` state's and the restart's
    confirmation period), with the last desired pose and angles."""
    last = c._last
    m = c.m
    status = ControlStatus(
        t=float(t) if isinstance(t, (int, float)) and math.isfinite(t) else math.nan,
        mode=c.fsm.state.mode,
        reason=c._reason,
        fault=c._fault,
        brake=True,
        detected=c._detected.copy(),
        t_col=c._t_col,
        released=c._released + 1,
        s=0.0,
        x_d=last.x_d if last is not None else np.full(6, np.nan),
        tau_ff=c._nan.copy(),
        t_max=c.t_max.copy(),
        q_d=last.q_d if last is not None else np.full(m, np.nan),
        e=np.full(m, np.nan),
        state=c.fsm.state.name,
    )
    return np.zeros(m), status
