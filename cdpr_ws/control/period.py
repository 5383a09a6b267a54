"""The running period: the law with the detector (states ``nominal``, ``paused``,
``restored``, ``release_*``, ``retreat``, ``resume``), in one compiled call where it can.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..lambda_space import DECOMP_TOL
from ..tension.realtime import RealtimeSolver
from .detectors import _flags_of, _plain
from .fsm import Stop
from .monitor import check_vector

__all__ = ["Running"]


class Running:
    """The running period of controller ``c``."""

    def __init__(self, c: Any) -> None:
        self.c = c

    def solve_tau(self, *args) -> tuple[np.ndarray, bool]:
        """(tau, found) of the controller's solver: the RealtimeSolver's lean call (no
        RealtimeResult), an injected solver's ``solve``."""
        solver = self.c.solver
        if type(solver) is RealtimeSolver:
            return solver.solve_tau(*args)
        res = solver.solve(*args)
        return res.tau, res.found

    def period(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """One period of the law with the detector (see ``Controller.step``); a fault
        raises :class:`Stop`."""
        c = self.c
        fast, q, q_dot, tm = self.checked_inputs(t, q, q_dot, tau_measured)
        x, xd, xdd = c._desired(t)
        self.check_sfw(c._tau_now)
        k, s, hi = c._release.release_phase(t)
        weight, gmask = c._release.selector(k, s)
        qp, qdp, gap = c._previous(t, q, q_dot)
        law_out = mon = offsets = None
        if c.fsm.state.name == "release_wind_in":  # cable k wound back: windin.WindIn
            offsets = c._release.wind.offsets(q, tm)
            weight = c._ones
        if fast and c._w_ext is None:  # (a retreat's inertial wrench: the solver object)
            args = (x, xd, xdd, hi, q, q_dot, tm, weight, gmask, k, qp, qdp, gap)
            got = self.fused(t, *args, offsets=offsets)
            if got is not None:
                tau_ff, ref, law_out, mon = got
        if law_out is None:  # the reference path (injected solver, inaccurate decomposition)
            tau_ff, ref = self.reference_tensions(t, x, hi, k, tm)
        c._release.acc = xdd[:3]  # (the isolation's inertia)
        flags = self.detect(t, tm, ref, x, q)
        # a release that starts now is at s = 0: its bounds are the nominal ones, so this
        # period's tensions and torques are the nominal period's (no second solve);
        # only cable k's integrator is frozen from now on (its increment undone)
        started = c.fsm.state.mode == "release" and c._released != k
        if started:
            k = c._released
        if law_out is None and offsets is not None:
            off = offsets[:2]
            law_out = c._release.wind.torques(t, x, xd, xdd, tau_ff, q, q_dot, tm, gmask, *off)
        elif law_out is None:
            law_out = self.law_torques(t, x, xd, xdd, tau_ff, q, q_dot, tm, weight, gmask)
            mon = None
        ie_prev = c._ie
        torque, q_d, e, c._ie = law_out
        if started:
            c._ie[k] = ie_prev[k]
        if offsets is not None:
            c._release.wind.done(t, q_d, offsets[2])
        c._monitor_period(t, x, xdd, q, q_dot, tm, q_d, tau_ff, torque, mon, qp, qdp, gap)
        t_max = hi if hi is not c.t_max else hi.copy()
        status = c._status(t, x, tau_ff, t_max, q_d, e, brake=False, flags=flags, k=k, s=s)
        c._last = status
        return torque, status

    def checked_inputs(
        self, t: Any, q: Any, q_dot: Any, tau_measured: Any
    ) -> tuple[bool, Any, Any, Any]:
        """(fast, q, q_dot, tau_m). ``fast``: the fused law exists and the inputs are
        plain float64 arrays of shape (m,), whose finiteness the compiled call checks;
        otherwise they are checked here, with the stuck-sensor counters."""
        c = self.c
        m = c.m
        fast = (
            c._fused is not None and _plain(q, m) and _plain(q_dot, m) and _plain(tau_measured, m)
        )
        if not fast:
            q = check_vector(q, "drum angle q", "input", m)
            q_dot = check_vector(q_dot, "drum rate q_dot", "input", m)
            tau_measured = check_vector(tau_measured, "tension", "sensor", m)
            c._stuck.check(tau_measured)
        return fast, q, q_dot, tau_measured

    def check_sfw(self, tau: float) -> None:
        """Stop ``sfw_lookahead`` before the trajectory leaves the SFW (not once a release
        has paused it); a controlled stop, whose path goes on for half its deceleration
        time, that much earlier (``plans.sfw_stop_t``). ``tau``: trajectory time [s]."""
        c = self.c
        if tau >= c.plans.sfw_stop_t and math.isnan(c._pause_t):
            raise Stop(
                "sfw",
                f"the trajectory leaves the static feasible workspace at t = {c.t_sfw_exit:.3f} s",
            )

    def fused(self, t, x, xd, xdd, hi, q, q_dot, tm, weight, gmask, k, qp, qdp, gap, offsets=None):
        """The period in one compiled call: (tau_ff, reference, (torque, q_d, e, int e),
        the fault monitor's output), or None where the fast decomposition is not accurate
        (then the reference path solves again). Updates the stuck-sensor counters, the
        isolation residual and, during a release, the envelope of tau_ff."""
        c = self.c
        stuck = c._stuck
        more = () if offsets is None else offsets[:2]  # (a wind-in's law offsets)
        out = c._fused(
            x, xd, xdd, c.t_min, hi, q, q_dot, tm, c._ie, weight, gmask, c._residual,
            c._tau_env, float(k >= 0), stuck.prev, stuck.same, qp, qdp, c._fcount, gap, *more,
        )  # fmt: skip
        # where each output sits (_FusedOutput), in one tuple unpacking: cheaper than ten
        # attribute reads
        (tau_at, torque_at, q_d_at, e_at, ie_at, res_at, ref_at, cnt_at) = c._at[:8]
        (found_at, err_at, inputs_at, finite_at, max_cnt_at, mon_at) = c._at[8:]
        if out[inputs_at] < 0.5:  # a non-finite input: find it and stop
            check_vector(q, "drum angle q", "input", c.m)
            check_vector(q_dot, "drum rate q_dot", "input", c.m)
            check_vector(tm, "tension", "sensor", c.m)
        stuck.same = out[cnt_at]
        stuck.prev = tm.copy()
        if stuck.samples and out[max_cnt_at] >= stuck.samples:
            stuck.raise_if_stuck(tm)
        if not out[err_at] < DECOMP_TOL:  # (NaN included) the reference path
            return None
        if out[found_at] < 0.5:
            raise Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        law_out = (out[torque_at], out[q_d_at], out[e_at], out[ie_at])
        c._residual = out[res_at]
        ref = out[ref_at]
        if k >= 0:
            c._tau_env = ref
        if out[finite_at] < 0.5:
            raise Stop("internal", f"non-finite torque at t = {t:.3f} s")
        return out[tau_at], ref, law_out, out[mon_at]

    def reference_tensions(
        self, t: float, x: np.ndarray, hi: np.ndarray, k: int, tm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau_ff, the detector's reference) [N] from the tension solver object; updates
        the isolation residual and, during a release, the envelope of tau_ff."""
        c = self.c
        w = c._w_ext
        lo = c.t_min if c._t_lo is None else c._t_lo  # (a retreat's cable k: the plan's)
        solve = self.solve_tau
        if w is None:
            tau_ff, found = solve(x, lo, hi)
        else:  # a retreat under way: its wrench of gravity and inertia
            tau_ff, found = solve(x, lo, hi, w)
        if not found or not math.isfinite(tau_ff.sum()):
            if w is None:
                raise Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
            # the hold pose off the plan's start pose (faded out): the plan's tensions
            tau_ff = c._track.tau[c._row].copy()
        if c._t_lo is not None:
            c._tau_k_run = min(c._tau_k_run, float(tau_ff[k]))
        # While a cable is released the measured tensions move from the old
        # distribution to the new one with the plant's lag: the detector's reference
        # is the running max of tau_ff since the release started (envelope).
        if k >= 0:
            np.maximum(c._tau_env, tau_ff, out=c._tau_env)
            ref = c._tau_env
        else:
            ref = tau_ff
        c._residual = c._residual + c._iso_gain * (tm - ref - c._residual)
        return tau_ff, ref

    def detect(
        self, t: float, tm: np.ndarray, ref: np.ndarray, x: np.ndarray, q: np.ndarray
    ) -> np.ndarray:
        """The detector's flags (m,) (Algorithm 1 in the detector), and the reaction to
        any flag (may stop, or start a release)."""
        c = self.c
        state = c.fsm.state.name
        if state in ("nominal", "paused") and c.config.reaction == "release":
            # the release decision of this period, made whether or not a cable is
            # flagged: the start of a release then runs no code that the nominal
            # periods do not (rarely run code is 10-40x slower on a cold cache)
            c._choice = c._release.release_choice(t, x, ref, q, tm)
        elif state == "retreat" and t < c._t_retreat:  # nothing lowered yet: may rename
            c._release.rename(t, x, ref, q, tm)
        if c._observe is not None:
            c._observe(x, q)
        flags = _flags_of(c.detector.update(tm, ref, t), c.m)
        c._detected = flags
        if state == "restored":  # after a release: a cable still firing is a contact
            c._restored.period(t, flags, x, ref, q, tm)
            return flags
        if flags.any():
            c._release.react(t, flags, x)
        return flags

    def law_torques(self, t, x, xd, xdd, tau_ff, q, q_dot, tm, weight, gmask):
        """(torque, q_d, e, int e) of Eq. 20 by the separate law, with the integrator
        frozen on slack cables (anti-windup)."""
        c = self.c
        gate = gmask * (tm > c.config.slack_tension)
        law_out = c._law(x, xd, xdd, tau_ff, q, q_dot, c._ie, weight, gate)[:4]
        if not math.isfinite(law_out[0].sum()):
            raise Stop("internal", f"non-finite torque at t = {t:.3f} s")
        return law_out
