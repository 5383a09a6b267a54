"""Real-time controller of a CDPR: computed torque, collision reaction, cable release.

Paper: Rousseau, Chevallereau, Caro, Mechatronics 86 (2022), section 3.2-3.4 (Eq. 15-21,
Table 1, Fig. 13) and section 6.2 (Fig. 22). Theory and choices: docs/control.md.

One object, :class:`Controller`, called once per period (1 kHz) with what a real robot
measures::

    torques, status = controller.step(t, q, q_dot, tau_measured)

``q``, ``q_dot``: drum angles [rad] and rates [rad/s], (m,); ``tau_measured``: the
tension sensors [N], (m,) (None for a missing sample). ``torques`` (m,) [N m] is always
finite; ``status`` (:class:`ControlStatus`) says the mode, why, and what the controller
computed. ``step`` never raises: any fault (a non-finite or missing sensor sample, a
stuck or implausible tension sensor, a tension/encoder disagreement, an encoder jump, a
torque saturated too long, a tension solve without solution, a trajectory leaving the
static feasible workspace, a bad input, an internal error) latches the ``stop`` mode:
zero torque and the brakes on (``status.brake``), with the reason in ``status.reason``
and its kind in ``status.fault`` (docs/control.md#faults).

The law (Eq. 20), per cable i::

    Gamma = I_m (q''_d + K_v e' + K_p e + K_i int e)          corrector Gamma_C
          + f_s sgn(q') + f_v q'                               friction compensation
          + r_d tau_ff,     tau_ff = -W^+ w_ext + N lam         feed-forward (Eq. 21)

with e = q_d - q and tau_ff the minimum-norm tension distribution (Eq. 19) at the
desired pose, from :class:`cdpr_ws.tension.realtime.RealtimeSolver`.

Length/angle model (:class:`cdpr_ws.drive.WinchModel`): the drum angle q winds the cable in, so the
unstretched length from the drum to the platform is ``L0 = L_zero - r_d q``; the
cable is elastic, ``tau = ES (l + l_d - L0) / L0`` with l = |A_i B_i| and l_d the fixed
length from the drum to the exit pulley. The desired angle puts the desired tension in
the cable at the desired pose (elastic compensation; off: the paper's inelastic model
``L0 = l + l_d``).

Modes (Fig. 22): ``nominal``; ``stop`` (the paper's experiment: emergency stop on
detection, or any fault); ``release``: the detector flags cable k, the controller
brings the trajectory to rest and lowers cable k's upper bound along
t_max,k(t) = t_max,k - s(t - t_col)(t_max,k - t_min,k) (:mod:`cdpr_ws.release`); the
tension distribution moves cable k's load to the others at the same pose, and the
cable selector scales cable k's corrector torque by 1 - s(t). The controller does not
import the simulator.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from .collision import admissible_force, contact_ranges
from .detection import CollisionDetector
from .drive import DEFAULT_DRUM_TO_EXIT, WinchModel
from .errors import InputError, UnknownNameError
from .feasibility import classify_poses
from .lambda_space import DECOMP_TOL, FEAS_TOL
from .localisation import LocalisedDetector
from .model import compile_or_keep, get_model
from .release import ReleaseBounds, trapezoid
from .retreat import RetreatLimits, RetreatPlan, plan_retreat
from .robot import Robot
from .tension import solve_tensions
from .tension.realtime import RealtimeSolver, build_realtime_function

__all__ = [
    "CONTROLLED_STOPS",
    "DETECTORS",
    "INPUT_LIMIT",
    "MODES",
    "REACTIONS",
    "RELEASE_MODES",
    "TABLE1_GAINS",
    "ControlStatus",
    "Controller",
    "ControllerConfig",
    "Gains",
]

TABLE1_GAINS = (4.0529e4, 348.69, 1.5702e6)
"""(K_p [1/s^2], K_v [1/s], K_i [1/s^3]): the paper's Table 1 corrector gains."""

INPUT_LIMIT = 1e300
"""Largest accepted |value| of an input (q, q_dot, tau_m): a finite value beyond it is
"out of range" (it would overflow the law's sums), a NaN or inf "non-finite"."""

MODES = ("nominal", "release", "stop")
CONTROLLED_STOPS = ("collision", "sfw")
"""The stop kinds that decelerate along the path before braking (the measurements and
the law are sound); every other fault brakes at once."""
REACTIONS = ("stop", "release", "monitor")
RELEASE_MODES = ("in_place", "retreat")
"""``ControllerConfig.release_mode``: where the hold pose is outside RSFW_k, stop
(``in_place``, the paper) or retreat into RSFW_k (issue 14)."""
DETECTORS = ("paper", "fast", "residual", "matched", "none", "tolerant", "localised")
ISOLATION_RULES = ("wrench", "residual")
"""``ControllerConfig.isolation``: how a release picks the collided cable k: ``wrench``
(the cable through whose anchor the residual wrench passes, docs/control.md#isolation)
or ``residual`` (the largest low-passed tension residual, the rule before)."""
YIELD_HEADROOM = 8.0
"""A controlled stop's yield tension is at most t_max - this [N]: the yielding acts on
the measured tension, 2 ms late on the realistic plant, and a fast-rising push overshoots
the yield tension by a few newtons (5.7 N seen in the campaign)."""
YIELD_TIME = 0.015
"""Time constant of a controlled stop's yielding [s]: the tension over the yield tension
is paid out as length over this time (ControllerConfig.stop_yield_margin); 10 ms
oscillated with the realistic plant's 2 ms sensor delay and stiffer cables."""
YIELD_HYSTERESIS = 2.0
"""A yielded cable is wound back once measured this much below its yield tension [N]."""
WIND_BACK_TIME = 1.0
"""A controlled stop winds a yielded cable back to its path with this time constant [s]
once its tension is YIELD_HYSTERESIS below its yield tension
(ControllerConfig.stop_yield_margin) and above half the tension distribution's (a slack
cable wound in would snap taut later)."""
WIND_BACK_SPEED = 0.01
"""... plus this speed [m/s], so the last millimetres do not take an exponential tail
(100 mm are wound back in WIND_BACK_TIME ln(1 + 0.1 / (WIND_BACK_SPEED WIND_BACK_TIME))
= 2.4 s)."""


# ------------------------------------------------------------------------------ gains
@dataclass(frozen=True)
class Gains:
    """Corrector gains of Eq. 16-17: e'' + K_v e' + K_p e + K_i int e = 0.

    Attributes:
        kp: [1/s^2]; kv: [1/s]; ki: [1/s^3]. Defaults: Table 1.
    """

    kp: float = TABLE1_GAINS[0]
    kv: float = TABLE1_GAINS[1]
    ki: float = TABLE1_GAINS[2]

    def __post_init__(self) -> None:
        for name in ("kp", "kv", "ki"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"gains.{name}: expected a finite number, got {v!r}")
            if v < 0:
                raise InputError(f"gains.{name}: must be >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    def poles(self) -> np.ndarray:
        """Roots of s^3 + K_v s^2 + K_p s + K_i [rad/s] (closed-loop error dynamics)."""
        return np.roots([1.0, self.kv, self.kp, self.ki])

    @classmethod
    def triple_pole(cls, a: float) -> Gains:
        """Gains that put a triple pole at s = -a [rad/s]: K_v = 3a, K_p = 3a^2, K_i = a^3."""
        return cls(kp=3.0 * a * a, kv=3.0 * a, ki=a**3)


# ---------------------------------------------------------------------- configuration
def _default_profile():
    return trapezoid(0.1, 0.35, 0.3)


@dataclass(frozen=True, eq=False)
class ControllerConfig:
    """Settings of :class:`Controller` (all SI).

    Attributes:
        dt: control period [s] (1 kHz).
        gains: corrector gains (Table 1).
        reaction: what a detected collision does: ``"stop"`` (the paper's experiment),
            ``"release"`` (Fig. 22) or ``"monitor"`` (flag only).
        detector: a filter of :data:`cdpr_ws.detection.FILTERS` (``"paper"``: 5th-order
            Butterworth, 10 Hz; ``"fast"``; ``"tolerant"``: fast minus an online
            model-error estimate; ``"localised"``: tolerant, with the band thresholds
            relaxed where a contact estimate bounds the force,
            :class:`cdpr_ws.localisation.LocalisedDetector`), ``"none"``, or a detector
            object with ``update(tau_measured, tau_ff, t)`` and ``reset()`` (and
            optionally ``observe(x_d, q)``, called before each update with the desired
            pose and the measured drum angles).
        detector_es: ES of the collision thresholds [N]; None: the robot's
            ``cable.es_calibrated``.
        f_adm: admissible contact force [N]; None: :func:`cdpr_ws.collision.admissible_force`
            of the robot's cable diameter (20 N for CRAFT).
        detector_contact: contact model of the thresholds: ``"reachable"`` (exact model,
            worst contact fraction over the human-reachable part of each cable along the
            trajectory, :func:`cdpr_ws.collision.contact_ranges`) or ``"mid"`` (the
            paper's mid-point model).
        z_band: human-reachable height band [m] for the threshold's contact range.
        release_profile: s(t) of the release (:mod:`cdpr_ws.release`); default
            trapezoid(rise 0.1 s, hold 0.35 s, fall 0.3 s).
        release_decel: time to bring the trajectory to rest when a release starts [s].
        release_mode: what a release does where the hold pose is outside RSFW_k:
            ``"in_place"`` (default: stop, "releasing it would drop the platform") or
            ``"retreat"``: the planned retreat into RSFW_k (:mod:`cdpr_ws.retreat`),
            planned in advance at construction from the trajectory's hold poses
            (docs/control.md#retreat).
        retreat_limits: the retreat's :class:`cdpr_ws.retreat.RetreatLimits` (None: its
            documented defaults; ``dt`` is set to the control period).
        retreat_table_step: spacing of the hold poses the retreats are planned from, in
            trajectory time [s] (a trajectory at rest needs one plan per cable).
        stop_decel: a stop for a collision or for the trajectory leaving the SFW is a
            controlled stop: the trajectory is brought to rest along its path over this
            time [s] (time scaling 1 - 3u^2 + 2u^3, the law and the tension distribution
            still running), then the brakes are engaged. 0: brake at once (the paper's
            experiment). Every other fault brakes at once (docs/control.md#stops).
        stop_acceleration: a faster trajectory stops over longer: the deceleration time
            is max(stop_decel, 1.5 v / stop_acceleration) with v the desired speed of
            the platform's reference point at the stop [m/s] (1.5 v / T is the peak
            deceleration of the time scaling) [m/s^2].
        stop_yield_margin: during a controlled stop the drives stay on and a cable whose
            measured tension exceeds its yield tension is paid out (it yields): the
            tension distribution's + stop_yield_margin [N], at most t_max -
            ``YIELD_HEADROOM``, and for a cable the detector flagged, the tension it was
            flagged at (at most its admissible tension and the distribution's +
            stop_yield_margin, at least + stop_yield_margin / 2). So a hand pushing on
            a cable, or the platform springing back or landing when the hand lets go,
            does not take a tension past t_max (docs/control.md#yield; math.inf: a
            cable yields only above t_max - ``YIELD_HEADROOM``).
        stop_yield_length: a cable yields by at most this length [m] (a hand that
            keeps pushing then meets a held cable, as with the brakes).
        stop_hold: the drives hold the stopped platform at least this long after it has
            come to rest [s] before the brakes may go on ...
        stop_brake_timeout: ... and then once every cable is wound back (no cable paid
            out by more than 1 mm), no tension above the yield tension, and the
            tensions have settled (``settle_tolerance`` for ``settle_time``), or at the
            latest this long after the motion came to rest [s] (math.inf: never
            without settling).
        elastic_compensation: desired angles include the cable stretch at tau_ff.
        drum_to_exit: drum-to-exit-pulley cable length l_d [m] (see DEFAULT_DRUM_TO_EXIT).
        friction_band: Coulomb compensation uses clip(q'/band, -1, 1) [rad/s].
        torque_limit: |Gamma| clip [N m]; None: 2 r_d max(t_max) + f_s.
        stuck_samples: a sensor whose value changes by at most ``stuck_tolerance`` from
            one sample to the next for this many samples is stuck (0: never).
        stuck_tolerance: the largest sample-to-sample change of a stuck sensor [N]
            (a stuck sensor with a small dither is still stuck; docs/control.md#faults).
        tension_range: (low, high) plausible tension readings [N]; None: (-5 N, 10
            max t_max). A reading outside for ``implausible_samples`` samples is a fault.
        implausible_samples: see ``tension_range`` (0: never).
        encoder_tolerance: largest |q_k - q_k-1 - dt (q'_k + q'_k-1) / 2| [rad] of two
            consecutive periods: a larger change of the drum angle than its rate explains
            is an encoder fault.
        disagreement_tension: a tension sensor reading this much below the tension that
            its drum angle implies (the winch model at the desired pose) [N] ...
        disagreement_samples: ... for this many samples is a tension/encoder disagreement
            (0: never; not checked during a release).
        saturation_samples: a motor torque at its limit for this many samples is an
            actuator fault (0: never).
        isolation: the rule that picks the cable to release (:data:`ISOLATION_RULES`):
            ``"wrench"`` (default: the cable whose platform anchor the residual wrench
            W r passes through, up to a payload error, least squares under equal tension
            noise) or ``"residual"`` (the largest low-passed residual r, the rule
            before; docs/control.md#isolation).
        isolation_time: time constant of the residual low-pass r = LP(tau_m - tau_ff)
            used to pick the cable to release [s].
        slack_tension: a cable measured below this tension is slack; its integral term
            is frozen (anti-windup) [N].
        settle_tolerance: after a release starts, the detector is re-armed once the
            residuals have settled: every cable's isolation residual within this of its
            slower low-pass (time constant 0.1 s) [N] ...
        settle_time: ... for this long [s] (in the hold, and again after the fall).
        rearm_timeout: the detector is re-armed at the latest this long after it began
            to wait for the residuals to settle [s].
        sfw_check_dt: sampling step of the trajectory's SFW check [s].
        sfw_lookahead: stop this long before the trajectory leaves the SFW [s].
        codegen: compile the CasADi functions to C.
    """

    dt: float = 1e-3
    gains: Gains = field(default_factory=Gains)
    reaction: str = "stop"
    detector: Any = "paper"
    detector_es: float | None = None
    detector_contact: str = "reachable"
    f_adm: float | None = None
    z_band: tuple[float, float] = (0.5, 2.0)
    release_profile: Any = None
    release_decel: float = 0.3
    release_mode: str = "in_place"
    retreat_limits: Any = None
    retreat_table_step: float = 0.1
    stop_decel: float = 0.3
    stop_acceleration: float = 5.0
    stop_yield_margin: float = 15.0
    stop_yield_length: float = 1.0
    stop_hold: float = 0.5
    stop_brake_timeout: float = 5.0
    elastic_compensation: bool = True
    drum_to_exit: float = DEFAULT_DRUM_TO_EXIT
    friction_band: float = 0.01
    torque_limit: float | None = None
    stuck_samples: int = 50
    stuck_tolerance: float = 0.05
    tension_range: tuple[float, float] | None = None
    implausible_samples: int = 3
    encoder_tolerance: float = 0.01
    disagreement_tension: float = 30.0
    disagreement_samples: int = 100
    saturation_samples: int = 100
    isolation: str = "wrench"
    isolation_time: float = 0.02
    slack_tension: float = 1.0
    settle_tolerance: float = 1.0
    settle_time: float = 0.05
    rearm_timeout: float = 2.0
    sfw_check_dt: float = 0.005
    sfw_lookahead: float = 0.05
    codegen: bool = True

    def __post_init__(self) -> None:
        for name in (
            "dt",
            "release_decel",
            "friction_band",
            "sfw_check_dt",
            "isolation_time",
            "stop_acceleration",
            "settle_tolerance",
            "settle_time",
            "rearm_timeout",
            "retreat_table_step",
            "stop_yield_length",
        ):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v <= 0:
                raise InputError(f"controller {name}: must be > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        for name in ("sfw_lookahead", "stop_decel", "stop_hold"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise InputError(f"controller {name}: must be >= 0 s, got {v!r}")
            object.__setattr__(self, name, v)
        v = float(self.stop_brake_timeout)  # inf allowed: off
        if math.isnan(v) or v < 0:
            raise InputError(f"controller stop_brake_timeout: must be >= 0 s (inf: off), got {v!r}")
        object.__setattr__(self, "stop_brake_timeout", v)
        v = float(self.stop_yield_margin)  # its half must exceed the wind-back hysteresis
        if math.isnan(v) or v <= 2.0 * YIELD_HYSTERESIS:
            raise InputError(
                f"controller stop_yield_margin: must be > {2.0 * YIELD_HYSTERESIS:g} N (inf: "
                f"yield near t_max only), got {v!r}"
            )
        object.__setattr__(self, "stop_yield_margin", v)
        if self.reaction not in REACTIONS:
            raise UnknownNameError("reaction", str(self.reaction), REACTIONS)
        if self.release_mode not in RELEASE_MODES:
            raise UnknownNameError("release mode", str(self.release_mode), RELEASE_MODES)
        if self.isolation not in ISOLATION_RULES:
            raise UnknownNameError("isolation rule", str(self.isolation), ISOLATION_RULES)
        lim = RetreatLimits() if self.retreat_limits is None else self.retreat_limits
        if not isinstance(lim, RetreatLimits):
            raise InputError(f"controller retreat_limits: expected a RetreatLimits, got {lim!r}")
        if lim.dt != self.dt:  # the plan is read one sample per control period
            lim = replace(lim, dt=self.dt)
        object.__setattr__(self, "retreat_limits", lim)
        if isinstance(self.detector, str) and self.detector not in DETECTORS:
            raise UnknownNameError("detector", self.detector, DETECTORS)
        if self.detector_contact not in ("reachable", "mid"):
            raise UnknownNameError("detector contact", self.detector_contact, ("reachable", "mid"))
        if not isinstance(self.gains, Gains):
            raise InputError(f"controller gains: expected a Gains, got {self.gains!r}")
        for name in (
            "stuck_samples",
            "implausible_samples",
            "disagreement_samples",
            "saturation_samples",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or int(v) < 0:
                raise InputError(f"controller {name}: must be an integer >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("stuck_tolerance", "encoder_tolerance", "disagreement_tension"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise InputError(f"controller {name}: must be >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        if self.tension_range is not None:
            lo, hi = (float(v) for v in self.tension_range)
            if not (lo < hi) or math.isnan(lo) or math.isnan(hi):
                raise InputError(
                    f"controller tension_range: expected (low, high) with low < high [N], "
                    f"got {self.tension_range!r}"
                )
            object.__setattr__(self, "tension_range", (lo, hi))
        if self.release_profile is None:
            object.__setattr__(self, "release_profile", _default_profile())
        for name in ("detector_es", "f_adm", "torque_limit"):
            v = getattr(self, name)
            if v is not None and (not math.isfinite(float(v)) or float(v) <= 0):
                raise InputError(f"controller {name}: must be > 0, got {v!r}")


# ----------------------------------------------------------------------------- status
@dataclass(slots=True)
class ControlStatus:
    """What the controller did at one period.

    Attributes:
        t: controller clock [s].
        mode: ``"nominal"``, ``"release"`` or ``"stop"``.
        reason: why the controller is not nominal ("" when nominal).
        fault: the kind of the stop: ``"collision"``, ``"sensor"``, ``"solver"``, ``"sfw"``,
            ``"encoder"``, ``"actuator"``, ``"input"``, ``"internal"``; "" otherwise.
        brake: the brakes must be on (stop; a controlled stop engages them once the
            trajectory is at rest, ``stop_decel`` after the stop).
        detected: (m,) bool, the detector's collision flags.
        t_col: detection time [s] (NaN: none).
        released: released cable 1..m (0: none).
        s: release profile value s(t - t_col) [-].
        x_d: desired pose (6,) [m, rad].
        tau_ff: feed-forward tensions (m,) [N] (NaN when not computed).
        t_max: upper tension bounds used (m,) [N].
        q_d: desired drum angles (m,) [rad].
        e: angle error q_d - q (m,) [rad].
    """

    t: float
    mode: str
    reason: str
    fault: str
    brake: bool
    detected: np.ndarray
    t_col: float
    released: int
    s: float
    x_d: np.ndarray
    tau_ff: np.ndarray
    t_max: np.ndarray
    q_d: np.ndarray
    e: np.ndarray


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
        sgn = ca.fmin(ca.fmax(qd / cfg.friction_band, -1.0), 1.0)
        # a released cable (weight 1 - s) keeps half its friction compensation at s = 1:
        # its drum stays backdrivable (the hand can pull cable off it against half the
        # friction) but is not driven on, unloaded, at whatever speed it had, as a fully
        # compensated slack drum is (docs/control.md#retreat)
        fric = (
            0.5
            * (1.0 + weight)
            * (ca.DM(drive.coulomb_friction) * sgn + ca.DM(drive.viscous_friction) * qd)
        )
        torque = weight * gc + fric + rd * tau
        lim = ca.DM(limit)
        torque = ca.fmin(ca.fmax(torque, -lim), lim)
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
    """the :class:`_FaultMonitor`'s output vector (4 m + 4)"""

    @classmethod
    def of(cls, m: int) -> _FusedOutput:
        """The layout for m cables: 8 blocks of m, then 5 scalars, in field order, then
        the fault monitor's 4 m + 4 values."""
        blocks = [slice(i * m, (i + 1) * m) for i in range(8)]
        n = 8 * m + 5
        return cls(*blocks, *range(8 * m, n), slice(n, n + 4 * m + 4))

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
    tau_m, stuck counters (m); previous q and q_dot (m), fault counters (3 m).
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
        rt = build_realtime_function(model)
        # branches: the pseudo-inverse tensions when they respect the bounds (then
        # lam = 0 is the minimum-norm solution, tau_p being orthogonal to ker W), else
        # the full polygon search; only the taken branch is evaluated
        sx = ca.SX.sym
        bx, blo, bhi, btp, berr = sx("x", 6), sx("lo", m), sx("hi", m), sx("tp", m), sx("e")
        full_out = rt(bx, ca.DM.zeros(6), 1.0, blo, bhi)
        f_full = ca.Function(
            "cdpr_ctrl_tda_full",
            [bx, blo, bhi, btp, berr],
            [full_out[0], full_out[2], full_out[7]],
        )
        f_fast = ca.Function(
            "cdpr_ctrl_tda_pinv", [bx, blo, bhi, btp, berr], [btp, ca.SX(1.0), berr]
        )
        tda = ca.Function.conditional("cdpr_ctrl_tda", [f_full], f_fast)
        MX = ca.MX.sym
        x, xd, xdd = MX("x", 6), MX("xd", 6), MX("xdd", 6)
        names = ("lo", "hi", "q", "qd", "tm", "ie", "w", "gm", "res", "env")
        lo, hi, q, qd, tm, ie, weight, gmask, resid, env = (MX(n, m) for n in names)
        rel_on = MX("rel", 1)
        prev, counts = MX("prev", m), MX("cnt", m)
        q_prev, qd_prev, fcounts = MX("qp", m), MX("qdp", m), MX("fcnt", 3 * m)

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
        torque, q_d, e, ie_new, _ = law.symbolic(x, xd, xdd, tau, q, qd, ie, weight, gate)
        env_new = ca.fmax(env, tau)
        ref = ca.if_else(rel_on > 0.5, env_new, tau)
        gain = 1.0 - math.exp(-cfg.dt / cfg.isolation_time)
        resid_new = resid + gain * (tm - ref - resid)
        mon, _ = monitor.symbolic(rel_on, q, qd, q_prev, qd_prev, tm, q_d, tau, torque, fcounts)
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
            [*ins, counts, q_prev, qd_prev, fcounts],
            [ca.densify(vec)],
        )
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrlfused")
        self.function = fun
        buf, self._trigger = fun.buffer()
        sizes = [6, 6, 6] + [m] * 10 + [1, m, m] + [m, m, 3 * m]
        self._in = [np.zeros(k) for k in sizes]
        self._out = np.zeros(self.at.size)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf

    def __call__(self, *args) -> np.ndarray:
        """The output vector (a fresh copy) for the 19 inputs in order."""
        for dst, src in zip(self._in, args, strict=True):
            dst[:] = src
        self._trigger()
        return self._out.copy()


class _Isolation:
    """The ``wrench`` isolation rule (docs/control.md#isolation) as one compiled call.

    A hand on cable k bends it: the cable pulls the platform along its lower segment
    C -> B_k instead of B_k -> A_k, still through its anchor B_k. With the straight-cable
    W at the platform's pose x, the residual wrench e = w_ext(x) + W(x) tau_m is then
    tau_k (w_k - w'_k): a single force through B_k, whose moment about B_k,
    T_k e = e_m - (R b_k) x e_f, is zero (3 constraints; localisation.py's
    r_k = -(w_ext + sum_{i != k} tau_i w_i) is a force through B_k exactly when
    T_k e = 0, since T_k w_k = 0). For another cable j it is (B_k - B_j) x e_f.

    * The pose: the hand moves the platform (4.6 cm and 9 degrees of tilt at
      [1, 1, 0.5] m with 28 N on cable 1), which changes W by as much as the contact
      does, so the fit is made at each candidate's estimate of the pose,
      x_k = x_d + dx_k, dx_k the least-squares solution of J_-k dx = dl_-k over the other
      cables, dl = L0(q) (1 + tau_m / ES) - l_d - l(x_d) (the winch model's stretched
      lengths; cable k's path is bent, so it is left out).
    * A payload error adds delta * w_p, w_p = [e_z; (R c) x e_z] (a vertical force
      through the centre of mass c): its moment v_k = T_k w_p is fitted out too.

    * The force through B_k is the bent cable's pull: |tau_k u_k - e_f + delta e_z| = tau_k
      with the measured tau_k (the 4th constraint; it separates the paired cable, whose
      anchor lies near the line of a horizontal push on CRAFT).

    The misfit of candidate k under equal, independent tension noise (sigma = 1 N) is the
    weighted least-squares residual of the best (F through B_k, delta), plus the
    magnitude's:

        chi_k = c^T M^-1 c - delta c^T M^-1 v + (|tau_k u_k - e_f + delta e_z| - tau_k)^2,
        c = T_k e,  v = T_k w_p,  M = T_k W W^T T_k^T,  delta = c^T M^-1 v / v^T M^-1 v
        (all at x_k)                                                          [N^2]

    (without the payload term and the magnitude, c^T M^-1 c is the chi_0 of
    :func:`cdpr_ws.localisation.estimate_contact` with sigma = 1 N).

    Inputs: x_d (6) [m, rad], the low-passed measured tensions (m) [N], the drum angles
    q (m) [rad], this period's tensions tau_m (m) [N]. Output: chi (m) [N^2].
    """

    def __init__(self, robot: Robot, winch: WinchModel, cfg: ControllerConfig) -> None:
        m = robot.m
        self.m = m
        model = get_model(robot)
        x = model.x_sym
        sx = ca.SX.sym
        tau, q, tm = sx("tau", m), sx("q", m), sx("tm", m)
        lengths = model.lengths_sym
        l0 = ca.DM(winch.length_zero) - ca.DM(winch.drum_radius) * q
        dl = l0 * (1.0 + tm / winch.es) - ca.DM(winch.drum_to_exit) - lengths
        jac = ca.jacobian(lengths, x)  # m x 6
        wrench = ca.Function("w", [x], [model.W_sym, model.w_g_sym])
        ez = ca.DM([0.0, 0.0, 1.0])
        chis = []
        for k in range(m):
            keep = [i for i in range(m) if i != k]
            jk = jac[keep, :]
            xk = x + ca.solve(jk.T @ jk, jk.T @ dl[keep])
            w_mat, w_g = wrench(xk)
            e = w_mat @ tau + w_g
            rot = _rotation_of(model, xk)
            w_p = ca.vertcat(ez, ca.cross(rot @ ca.DM(robot.com), ez))
            # T_k = [-[r_B]x, I]: the moment about B_k of a wrench [f; n] is n - r_B x f
            t_k = ca.horzcat(-ca.skew(rot @ ca.DM(robot.b[k])), ca.SX.eye(3))
            tw = t_k @ w_mat  # 3 x m, column k zero
            mat = tw @ tw.T
            c, v = t_k @ e, t_k @ w_p
            mc, mv = ca.solve(mat, c), ca.solve(mat, v)
            delta = ca.dot(c, mv) / ca.dot(v, mv)  # the payload error's vertical force [N]
            moment = ca.dot(c, mc) - ca.dot(c, mv) * delta
            # the force through B_k is the bent cable's pull: |F| = tau_k (4th constraint)
            pull = tau[k] * w_mat[0:3, k] - (e[0:3] - delta * ez)
            chis.append(moment + (ca.norm_2(pull) - tau[k]) ** 2)
        fun = ca.Function("cdpr_ctrl_isolation", [x, tau, q, tm], [ca.densify(ca.vertcat(*chis))])
        self.symbolic = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrliso")
        self.function = fun
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(6), np.zeros(m), np.zeros(m), np.zeros(m)]
        self._out = np.zeros(m)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        self._buf = buf

    def __call__(self, x, tau, q, tm) -> np.ndarray:
        """The misfits chi (m) [N^2], a fresh array."""
        i = self._in
        i[0][:] = x
        i[1][:] = tau
        i[2][:] = q
        i[3][:] = tm
        self._trigger()
        return self._out.copy()


def _rotation_of(model: Any, x: Any) -> Any:
    """R(x) of the model's rotation convention, for a symbolic pose x."""
    return ca.substitute(model.R_sym, model.x_sym, x)


def _default_tension_range(robot: Robot) -> tuple[float, float]:
    """Plausible tension readings [N]: (-5 N, 10 max t_max), or (-5 N, 1e4 N) when no
    upper bound is finite (docs/control.md#faults)."""
    finite = robot.t_max[np.isfinite(robot.t_max)]
    return -5.0, 10.0 * float(finite.max()) if finite.size else 1e4


class _FaultMonitor:
    """The plausibility checks of one period, as one compiled call (docs/control.md#faults):
    per cable, the counters of an implausible tension reading, of a tension/encoder
    disagreement and of a saturated torque, and the encoder's consistency error.

    Inputs: release flag (1); q, q_dot, previous q, previous q_dot, tau_m, q_d, tau_ff,
    torque (m each); counters (3 m: implausible, disagreement, saturation).
    Output: one vector: the new counters (3 m), the encoder errors (m) [rad], then the
    three counters' maxima and the largest encoder error.
    """

    def __init__(self, robot: Robot, winch: WinchModel, cfg: ControllerConfig, limit) -> None:
        m = robot.m
        self.m = m
        sx = ca.SX.sym
        rel = sx("rel")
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
        disagree = ca.logic_and(tau_enc - tm > cfg.disagreement_tension, rel < 0.5)
        saturated = ca.fabs(torque) >= ca.DM(limit) * (1.0 - 1e-9)
        enc = ca.fabs(q - qp - 0.5 * cfg.dt * (qd + qdp))
        new = ca.vertcat((c_imp + 1) * implausible, (c_dis + 1) * disagree, (c_sat + 1) * saturated)
        vec = ca.vertcat(
            new,
            enc,
            ca.mmax(new[0:m]),
            ca.mmax(new[m : 2 * m]),
            ca.mmax(new[2 * m :]),
            ca.mmax(enc),
        )
        fun = ca.Function(
            "cdpr_ctrl_monitor",
            [rel, q, qd, qp, qdp, tm, qdes, tff, torque, cnt],
            [ca.densify(vec), ca.densify(tau_enc)],
        )
        self.symbolic = fun
        self.function = fun
        self.codegen_used = False
        if cfg.codegen:
            (fun,), self.codegen_used = compile_or_keep([fun], "ctrlmon")
        self._fun = fun
        buf, self._trigger = fun.buffer()
        self._in = [np.zeros(1)] + [np.zeros(m) for _ in range(8)] + [np.zeros(3 * m)]
        self._out = np.zeros(4 * m + 4)
        self._tau_enc = np.zeros(m)
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        buf.set_res(0, memoryview(self._out))
        buf.set_res(1, memoryview(self._tau_enc))
        self._buf = buf

    def __call__(self, *args) -> np.ndarray:
        """The output vector (a view, valid until the next call) for the 10 inputs."""
        for dst, src in zip(self._in, args, strict=True):
            dst[:] = src
        self._trigger()
        return self._out

    def implied_tension(self) -> np.ndarray:
        """The tensions [N] the drum angles implied at the last call (a copy)."""
        return self._tau_enc.copy()


# ------------------------------------------------------------------------- detector
class _NoDetector:
    def __init__(self, m: int) -> None:
        self._flags = np.zeros(m, dtype=bool)

    def update(self, tau_measured, tau_ff, t):
        return self._flags

    def reset(self) -> None:
        pass


def _rearm(detector: Any) -> None:
    """Re-arm a detector from the current measurement (``rearm()`` where it has one,
    else ``reset()``): during a release the measured tensions differ from the
    reference by the redistribution that the plant follows with a lag."""
    getattr(detector, "rearm", detector.reset)()


def _plain(value: Any, m: int) -> bool:
    """A float64 ndarray of shape (m,): the fast path's inputs (checked in C)."""
    return type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (m,)


def _flags_of(result: Any, m: int) -> np.ndarray:
    """Per-cable bool flags (m,) from a detector's update() result."""
    if isinstance(result, np.ndarray):
        return result.astype(bool, copy=False).reshape(-1)
    flags = getattr(result, "flags", None)
    if flags is None:
        flags = getattr(result, "v_col", None)
    if flags is None:
        flags = result[0] if isinstance(result, tuple) else result
    arr = np.asarray(flags, dtype=bool).reshape(-1)
    if arr.shape != (m,):
        raise InputError(f"detector returned flags of shape {arr.shape}, expected ({m},)")
    return arr


def _names(flags: np.ndarray) -> str:
    """The flagged cables' numbers (1..m), comma-separated."""
    return ", ".join(str(int(i) + 1) for i in np.nonzero(flags)[0])


# ------------------------------------------------------------------------- retreat
class _RetreatTrack:
    """A retreat planned at construction, as the controller reads it: one row per
    control period, from the plan's (:class:`cdpr_ws.retreat.RetreatPlan`) time 0.

    Attributes:
        plan: the plan (its start pose is the hold pose it was planned from).
        x, xd, xdd: (N, 6) desired pose [m, rad] and its rates (pure translation).
        w: (N, 6) gravity + inertial wrench [N, N m]; tau: (N, m) the plan's tensions
            [N]; t_max_k: (N,) cable k's bound [N]; s: (N,) the profile's rise [-] (the
            cable selector's s: cable k's corrector is gone once it is 1, even where the
            pose holds the bound up; keeping it pressed the hand harder, see
            docs/control.md#retreat).
        duration: time of the last row [s]; motion_time: end of the motion [s].
    """

    __slots__ = (
        "duration",
        "motion_time",
        "plan",
        "s",
        "start_bytes",
        "t_max_k",
        "target_text",
        "tau",
        "w",
        "x",
        "xd",
        "xdd",
    )

    def __init__(self, plan: RetreatPlan) -> None:
        n = plan.samples
        self.plan = plan
        self.x = np.ascontiguousarray(plan.pose)
        zeros = np.zeros((n, 3))
        self.xd = np.hstack([plan.velocity, zeros])
        self.xdd = np.hstack([plan.acceleration, zeros])
        self.w = np.ascontiguousarray(plan.w_ext)
        self.tau = np.ascontiguousarray(plan.tau)
        self.t_max_k = plan.t_max_k.copy()
        self.s = plan.s.copy()
        self.duration = float(plan.duration)
        self.motion_time = float(plan.motion_time)
        # what the start step compares and prints, prepared here (plain bytes and text)
        self.start_bytes = self.x[0].tobytes()
        self.target_text = ", ".join(f"{v:.3f}" for v in self.x[-1, :3])


_PLANS: dict[tuple, RetreatPlan | None] = {}
"""Retreat plans by (robot, bounds, pose, cable, limits, profile, f_adm, ES): shared by
the controllers of one process (a bench builds several for the same hold pose)."""


def _planned(robot: Robot, pose: np.ndarray, k: int, cfg: ControllerConfig, f_adm, es):
    """The found retreat plan of cable k (0-based) from ``pose`` (None: none found, or
    the pose is not in the SFW); cached in :data:`_PLANS`."""
    lim = cfg.retreat_limits
    prof = cfg.release_profile
    key = (
        robot.digest(),
        robot.t_min.tobytes(),
        robot.t_max.tobytes(),
        np.asarray(pose, dtype=float).tobytes(),
        k,
        tuple(sorted(lim.to_dict().items())),
        repr(prof),
        float(f_adm),
        float(es),
    )
    if key in _PLANS:
        return _PLANS[key]
    try:
        plan = plan_retreat(robot, pose, k + 1, lim, profile=prof, f_adm=f_adm, es=es)
    except InputError:  # the pose is not in the SFW: the SFW check stops first
        plan = None
    if plan is not None and not plan.found:
        plan = None
    if len(_PLANS) > 256:
        _PLANS.clear()
    _PLANS[key] = plan
    return plan


# ------------------------------------------------------------------------ controller
class _Stop(Exception):
    """Internal: leave _step for the stop mode with (fault, reason)."""

    def __init__(self, fault: str, reason: str) -> None:
        super().__init__(reason)
        self.fault = fault
        self.reason = reason


class Controller:
    """The 1 kHz controller (module docstring; docs/control.md).

    Args:
        robot: the robot; needs a [drive] table and m = 8 cables (redundancy 2).
        trajectory: the desired trajectory (:mod:`cdpr_ws.trajectory`), with
            ``sample(t) -> (x, x_dot, x_ddot)``.
        config: :class:`ControllerConfig`.
        winch: the length/angle model; default :meth:`WinchModel.from_robot` with
            ``config.drum_to_exit``.
        detector: a detector object (overrides ``config.detector``).
        solver: the tension solver (default a RealtimeSolver of the robot).
        t_start: clock time [s] of the first period (for the SFW check).

    Attributes:
        codegen_used: the controller's generated C code (control law, fused period) is
            compiled; False: interpreted CasADi, because ``config.codegen`` is off or
            because compilation failed (then with a :class:`cdpr_ws.model.CodegenWarning`).
            The default RealtimeSolver reports its own ``solver.codegen_used``.
        t_sfw_exit: first time [s] the trajectory leaves the SFW (inf: never).
    """

    def __init__(
        self,
        robot: Robot,
        trajectory: Any,
        config: ControllerConfig | None = None,
        *,
        winch: WinchModel | None = None,
        detector: Any = None,
        solver: Any = None,
        t_start: float = 0.0,
    ) -> None:
        self.robot = robot
        self.config = cfg = ControllerConfig() if config is None else config
        self.m = m = robot.m
        self.winch = (
            WinchModel.from_robot(robot, drum_to_exit=cfg.drum_to_exit) if winch is None else winch
        )
        if self.winch.m != m:
            raise InputError(f"winch model has {self.winch.m} cables, the robot {m}")
        drive = robot.drive
        if drive is None:  # from_robot raised already when winch was None
            raise InputError(f"robot {robot.name!r} has no [drive] table")
        self.trajectory = trajectory
        self.solver = RealtimeSolver(robot, codegen=cfg.codegen) if solver is None else solver
        self.t_min = robot.t_min.copy()
        self.t_max = robot.t_max.copy()
        self.f_adm = self._f_adm()
        self.detector_es = float(
            robot.cable.es_calibrated if cfg.detector_es is None else cfg.detector_es
        )
        self.detector = self._make_detector(detector)
        self._observe = getattr(self.detector, "observe", None)
        lim = cfg.torque_limit
        self.torque_limit = (
            2.0 * np.asarray(self.winch.drum_radius, dtype=float) * float(np.max(self.t_max))
            + np.asarray(drive.coulomb_friction, dtype=float)
            if lim is None
            else np.full(m, float(lim))
        )
        self._law = _ControlLaw(robot, self.winch, cfg, self.torque_limit)
        # the plausibility checks, also inside the fused call
        self._monitor = _FaultMonitor(robot, self.winch, cfg, self.torque_limit)
        # the fast path: one compiled call for the tension solve, the law and the checks,
        # unless a solver was given (it is then called, then the law, then the checks)
        self._fused = _FusedLaw(robot, self._law, cfg, self._monitor) if solver is None else None
        self._at = None if self._fused is None else self._fused.at
        self.tension_range = self._monitor.tension_range
        # the wrench isolation rule, run in every nominal period of a release controller
        wrench = cfg.reaction == "release" and cfg.isolation == "wrench"
        self._isolation = _Isolation(robot, self.winch, cfg) if wrench else None
        self.codegen_used = (
            self._law.codegen_used
            and self._monitor.codegen_used
            and (self._fused is None or self._fused.codegen_used)
            and (self._isolation is None or self._isolation.codegen_used)
        )
        self._ones = np.ones(m)
        self._iso_gain = 1.0 - math.exp(-cfg.dt / cfg.isolation_time)
        self._slow_gain = 1.0 - math.exp(-cfg.dt / 0.1)
        self._nan = np.full(m, np.nan)
        self.t_sfw_exit, self._sfw_stop_t = self._scan_sfw(t_start)
        self._rsfw = self._rsfw_table(t_start) if cfg.reaction == "release" else None
        self._rsfw_layout, self._rsfw_bad = self._rsfw_index()
        # release_mode "retreat": every retreat planned before it is needed
        self._retreat_stride = 1
        self._retreats = self._retreat_table()
        # everything a release needs, prepared before it is needed: the RSFW table above
        # and each cable's bounds t_max(u), u = t - t_col (None: t_max not finite)
        self._release_bounds = [
            ReleaseBounds(cfg.release_profile, k + 1, self.t_min, self.t_max, t_start=0.0)
            if math.isfinite(self.t_max[k])
            else None
            for k in range(m)
        ]
        self._release_reasons = [f"releasing cable {k + 1}" for k in range(m)]
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _f_adm(self) -> float:
        if self.config.f_adm is not None:
            return float(self.config.f_adm)
        return admissible_force(cable_diameter=self.robot.cable.diameter)

    def _make_detector(self, detector: Any) -> Any:
        if detector is not None:
            return detector
        kind = self.config.detector
        if not isinstance(kind, str):
            return kind
        if kind == "none":
            return _NoDetector(self.m)
        if self.config.detector_contact == "mid":
            contact: Any = "mid"
        else:
            contact = contact_ranges(self.robot, self._contact_poses(), self.config.z_band)
            contact = contact.union()
        if kind == "localised":  # the band rule (tolerant), relaxed by a contact estimate
            band = CollisionDetector.from_robot(
                self.robot, f_adm=self.f_adm, es=self.detector_es, filter="tolerant",
                contact=contact,
            )  # fmt: skip
            return LocalisedDetector(self.robot, band, self.winch, f_adm=self.f_adm)
        return CollisionDetector.from_robot(
            self.robot, f_adm=self.f_adm, es=self.detector_es, filter=kind, contact=contact
        )

    def _horizon(self) -> float:
        """Trajectory time [s] that covers every pose of the trajectory: its duration,
        or for an endless one its ramp and one period (the motion repeats after it)."""
        traj = self.trajectory
        horizon = float(traj.duration)
        if not math.isfinite(horizon):
            horizon = float(getattr(traj, "period", 0.0)) + float(getattr(traj, "ramp", 0.0))
        return max(horizon, 0.0)

    def _contact_poses(self) -> np.ndarray:
        """Poses every 0.1 s over the trajectory's :meth:`_horizon` (one period of an
        endless trajectory), for the reachable-contact thresholds."""
        traj = self.trajectory
        horizon = self._horizon()
        ts = np.linspace(0.0, horizon, max(2, int(horizon / 0.1) + 1))
        return np.array([traj.sample(float(t))[0] for t in ts])

    def _rsfw_table(self, t_start: float) -> tuple[np.ndarray, float]:
        """(rows (n, m) bool: the trajectory's pose every ``sfw_check_dt`` from t_start
        over its :meth:`_horizon` is in RSFW_k (column k), its first time [s]): what
        the release decision reads, prepared before any release."""
        dt = self.config.sfw_check_dt
        n = math.ceil(self._horizon() / dt) + 1
        ts = t_start + np.arange(n) * dt
        poses = np.array([self.trajectory.sample(float(t))[0] for t in ts])
        ok = np.all(np.isfinite(poses), axis=1)
        table = np.zeros((n, self.m), dtype=bool)
        if ok.any():
            table[ok] = classify_poses(self.robot, poses[ok], release_map=False).rsfw
        return table, float(t_start)

    def _rsfw_index(self) -> tuple[tuple, list[list[int]]]:
        """The RSFW table as the release decision reads it: (start [s], dt [s], rows,
        first row of the period, rows per period (0: not endless)) and per cable the
        running count of rows outside RSFW_k (plain ints)."""
        if self._rsfw is None:
            return (0.0, 1.0, 1, 0, 0), [[0, 1] for _ in range(self.m)]
        table, start = self._rsfw
        dt = self.config.sfw_check_dt
        n = table.shape[0]
        traj = self.trajectory
        period = float(getattr(traj, "period", 0.0))
        first, span = 0, 0
        if not math.isfinite(traj.duration) and period > 0:
            first = math.ceil(float(getattr(traj, "ramp", 0.0)) / dt)
            span = max(n - 1 - first, 1)
        counts = np.concatenate((np.zeros((1, self.m), int), np.cumsum(~table, axis=0)))
        return (start, dt, n, first, span), [counts[:, k].tolist() for k in range(self.m)]

    def _rsfw_over(self, k: int, t0: float, t1: float) -> bool:
        """Every pose of the trajectory over trajectory times [t0, t1] [s] is in RSFW_k,
        by the RSFW table (the samples inside and the two around; an endless
        trajectory's times mapped onto its one period, a finite one's clamped to its
        ends). O(1) in plain Python: the table's per-cable running counts of poses
        outside RSFW_k (``_rsfw_bad``)."""
        start, dt, n, first, span = self._rsfw_layout
        i0 = max(math.floor((t0 - start) / dt), 0)
        i1 = max(math.ceil((t1 - start) / dt), 0)
        if span and i1 > n - 1:  # endless: map onto the period (rows first..n-1)
            if i1 - i0 >= span:
                i0, i1 = first, n - 1
            else:
                i0 = first + (i0 - first) % span if i0 > n - 1 else i0
                i1 = first + (i1 - first) % span
        bad = self._rsfw_bad[k]
        if i1 < i0:  # wrapped: [i0, n-1] and [first, i1]
            return bad[n] - bad[i0] == 0 and bad[i1 + 1] - bad[first] == 0
        i0, i1 = min(i0, n - 1), min(i1, n - 1)
        return bad[i1 + 1] - bad[i0] == 0

    def _table_row(self, t: float) -> int:
        """The RSFW table's row of trajectory time t [s] (nearest; an endless
        trajectory's time mapped onto its period, a finite one's clamped)."""
        start, dt, n, first, span = self._rsfw_layout
        i = max(int((t - start) / dt + 0.5), 0)
        if span and i > n - 1:
            i = first + (i - first) % span
        return min(i, n - 1)

    def _retreat_table(self) -> list[tuple[list[int], list[_RetreatTrack | None]]] | None:
        """Per cable k, (rows of the RSFW table a retreat was planned from, their tracks
        (None: no retreat found from there)), for ``release_mode="retreat"`` (else
        None): the rows outside RSFW_k every ``retreat_table_step`` and both ends of
        every run of such rows, one plan per distinct pose (a trajectory at rest: one
        per cable); plans are shared through :data:`_PLANS`."""
        cfg = self.config
        if cfg.reaction != "release" or cfg.release_mode != "retreat" or self._rsfw is None:
            return None
        table, start = self._rsfw
        dt = cfg.sfw_check_dt
        stride = max(1, round(cfg.retreat_table_step / dt))
        poses: dict[int, np.ndarray] = {}
        out: list[tuple[list[int], list[_RetreatTrack | None]]] = []
        for k in range(self.m):
            bad = ~table[:, k]
            if not math.isfinite(self.t_max[k]) or not bad.any():
                out.append(([], []))
                continue
            edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
            rows = set((np.flatnonzero(bad[::stride]) * stride).tolist())
            rows |= set(edges[0::2].tolist()) | set((edges[1::2] - 1).tolist())
            picked = sorted(int(r) for r in rows)
            by_pose: dict[bytes, _RetreatTrack | None] = {}
            tracks: list[_RetreatTrack | None] = []
            for r in picked:
                if r not in poses:
                    poses[r] = np.asarray(self.trajectory.sample(start + r * dt)[0], dtype=float)
                key = poses[r].tobytes()
                if key not in by_pose:
                    plan = _planned(self.robot, poses[r], k, cfg, self.f_adm, self.detector_es)
                    by_pose[key] = None if plan is None else _RetreatTrack(plan)
                tracks.append(by_pose[key])
            out.append((picked, tracks))
        self._retreat_stride = stride
        return out

    def _retreat_track(self, k: int, t_hold: float) -> _RetreatTrack | None:
        """The retreat of cable k planned from the table row nearest to the hold pose at
        trajectory time t_hold [s] (None: none within ``retreat_table_step``)."""
        if self._retreats is None:
            return None
        rows, tracks = self._retreats[k]
        if not rows:
            return None
        r = self._table_row(t_hold)
        j = bisect_left(rows, r)
        best, gap = -1, self._retreat_stride + 1
        for jj in (j - 1, j):
            if 0 <= jj < len(rows) and abs(rows[jj] - r) < gap:
                best, gap = jj, abs(rows[jj] - r)
        return tracks[best] if best >= 0 else None

    def planned_retreat(self, cable: int, t: float = 0.0) -> RetreatPlan | None:
        """The retreat of ``cable`` (1..m) planned at construction for a release decided
        at clock time t [s] (from its hold pose; None: the hold pose is in RSFW_k, no
        retreat was found, or ``release_mode`` is not ``"retreat"``)."""
        if not isinstance(cable, (int, np.integer)) or not 1 <= int(cable) <= self.m:
            raise InputError(f"cable: expected a cable number 1..{self.m}, got {cable!r}")
        track = self._retreat_track(int(cable) - 1, self._hold_window(float(t))[1])
        return None if track is None else track.plan

    @property
    def retreat(self) -> RetreatPlan | None:
        """The plan of the retreat under way or done since the last reset (None: none)."""
        return None if self._track is None else self._track.plan

    def _hold_window(self, t: float) -> tuple[float, float]:
        """Trajectory times [s] over which a release decided at clock time t holds cable
        k at t_min: from s = 1 (the end of the profile's rise) to the hold pose, where
        the decelerated trajectory comes to rest (t + release_decel / 2)."""
        T = self.config.release_decel
        u = min(max(self.config.release_profile.rise / T, 0.0), 1.0)
        return t + T * (u - u**3 + 0.5 * u**4), t + 0.5 * T

    def _scan_sfw(self, t_start: float) -> tuple[float, float]:
        """(first time [s] the trajectory's pose is not statically feasible, the time [s]
        the SFW stop must begin) (inf: never). The stop begins ``sfw_lookahead`` before
        the exit, and a controlled stop (which goes on along the path for half its
        deceleration time) early enough to come to rest by then."""
        t_exit = self._first_infeasible(t_start)
        if not math.isfinite(t_exit):
            return t_exit, t_exit
        latest = t_exit - self.config.sfw_lookahead
        if self.config.stop_decel <= 0.0:
            return t_exit, latest
        dt = self.config.sfw_check_dt
        ts = np.arange(t_start, latest + 0.5 * dt, dt)
        speed = np.array([np.linalg.norm(self.trajectory.sample(float(t))[1][:3]) for t in ts])
        late = ts + 0.5 * self._stop_time(speed) > latest
        if not late.any():
            return t_exit, latest
        i = int(np.argmax(late))
        return t_exit, float(ts[max(i - 1, 0)]) if i > 0 else float(t_start)

    def _first_infeasible(self, t_start: float) -> float:
        """First time [s] the trajectory's pose is not statically feasible (inf: never)."""
        traj = self.trajectory
        horizon = traj.duration
        if not math.isfinite(horizon):
            horizon = float(getattr(traj, "period", 0.0)) + float(getattr(traj, "ramp", 0.0))
        dt = self.config.sfw_check_dt
        n = math.ceil(max(horizon, 0.0) / dt) + 1
        ts = t_start + np.arange(n) * dt
        poses = np.array([traj.sample(float(t))[0] for t in ts])
        if not np.all(np.isfinite(poses)):
            bad = int(np.argmax(~np.all(np.isfinite(poses), axis=1)))
            return float(ts[bad])
        found = solve_tensions(self.robot, poses, method="auto").found
        bad = np.nonzero(~found)[0]
        return float(ts[bad[0]]) if bad.size else math.inf

    def reset(self) -> None:
        """Back to nominal: integrators, latches, detector and fault counters cleared."""
        m = self.m
        self._mode = "nominal"
        self._reason = ""
        self._fault = ""
        self._ie = np.zeros(m)
        self._released = -1
        self._t_col = math.nan
        self._bounds: Callable[[float], np.ndarray] | None = None
        self._prev_tm = np.full(m, np.nan)
        self._same = np.zeros(m)
        self._pause_t = math.nan  # clock time when a release or a stop began to slow the motion
        self._decel = self.config.release_decel  # ... over this time [s]
        self._stopping = False  # a controlled stop: decelerating, brakes not yet on
        self._brake_t = math.inf  # when the controlled stop's motion comes to rest [s]
        self._stop_t = math.nan  # when the controlled stop began [s]
        self._pay = np.zeros(m)  # drum angle paid out by the stop's yielding [rad]
        self._y = self.t_max.copy()  # the stop's yield tensions [N]
        self._y_flagged = np.full(m, math.inf)  # ... offsets over tau_ff, flagged cables
        self._implausible_n = np.zeros(m)  # implausible readings in a row, in a stop
        self._last_ff = self.t_max.copy()  # the stop's tension distribution [N]
        self._tau_env = self.t_max.copy()  # max of tau_ff since the release started
        self._residual = np.zeros(m)  # low-passed tau_m - tau_ff (cable isolation)
        self.isolation_misfit = np.full(m, np.nan)  # the wrench rule's chi_k [N^2]
        self._flags_at_release = np.zeros(m, dtype=bool)
        self._armed = False  # second-collision detection armed during a release
        self._settling = False  # nominal after a release: detector waits to re-arm
        self._slow_res = np.zeros(m)  # slower low-pass of the residual (settling)
        self._settle_n = 0  # periods the residuals have been settled
        self._wait_n = 0  # periods waited for them
        self._last = None
        self._detected = np.zeros(m, dtype=bool)
        self._choice = (-1, 1, 0.0, None)  # this period's release decision (_release_choice)
        self._t_prev = math.nan  # clock of the previous period [s] (encoder check)
        self._q_prev = np.zeros(m)
        self._qd_prev = np.zeros(m)
        self._fcount = np.zeros(3 * m)  # implausible, disagreement, saturation counters
        self._track: _RetreatTrack | None = None  # the retreat under way or done
        self._t_retreat = math.inf  # clock time of the retreat's plan time 0 [s]
        self._offset = np.zeros(6)  # hold pose - the plan's start pose [m, rad]
        self._offset_on = False
        self._w_ext: np.ndarray | None = None  # this period's wrench (None: gravity)
        self._row = 0  # this period's row of the retreat track
        self._at_target = False  # the retreat's motion is over
        self.detector.reset()

    # ------------------------------------------------------------------ queries
    @property
    def mode(self) -> str:
        """Current mode: nominal, release or stop."""
        return self._mode

    def initial_angles(self, t: float = 0.0) -> np.ndarray:
        """Drum angles q_d [rad] at time t of the trajectory (to start a robot or a plant)."""
        x = self.trajectory.sample(t)[0]
        res = self.solver.solve(np.asarray(x, dtype=float), self.t_min, self.t_max)
        if not res.found:
            raise InputError(f"the trajectory's pose at t = {t:g} s has no feasible tensions")
        z = np.zeros(self.m)
        _, q_d, _, _, _ = self._law(x, np.zeros(6), np.zeros(6), res.tau, z, z, z, z, z)
        return q_d

    # ------------------------------------------------------------------ the loop
    def step(
        self, t: float, q: Any, q_dot: Any, tau_measured: Any
    ) -> tuple[np.ndarray, ControlStatus]:
        """One control period at clock time t [s]; see the module docstring.

        Never raises; returns finite torques [N m] (m,) and a :class:`ControlStatus`.
        """
        try:
            return self._step(t, q, q_dot, tau_measured)
        except _Stop as stop:
            fault, reason = stop.fault, stop.reason
        except Exception as err:
            fault, reason = "internal", f"internal error: {type(err).__name__}: {err}"
        if self._mode != "stop":
            self._enter_stop(fault, reason, t, tau_measured)
            if self._stopping:
                try:
                    return self._stopping_step(t, q, q_dot, tau_measured)
                except _Stop as stop:
                    reason = stop.reason
                except Exception as err:
                    reason = f"internal error: {type(err).__name__}: {err}"
        if self._stopping:  # a fault during a controlled stop: brake now
            self._stopping = False
            self._reason += f"; braked at t = {t:.3f} s: {reason}"
        return self._stop_output(t)

    def _enter_stop(self, fault: str, reason: str, t: Any, tau_measured: Any = None) -> None:
        """Latch the stop mode; a collision or SFW stop (not during a release, whose
        motion is paused already) is a controlled stop. A cable flagged by the detector
        gets its own yield tension: the tension it was measured at when flagged, within
        [tau_ff + margin / 2, min(tau_ff + margin, tau_adm(tau_ff))] (margin:
        ``stop_yield_margin``): a flagged cable pulls no harder than it did at the
        detection, it gives way to the hand. The others' are set every period
        (:meth:`_stopping_step`)."""
        self._mode = "stop"
        self._fault = fault
        self._reason = reason
        if (
            self.config.stop_decel > 0.0
            and fault in CONTROLLED_STOPS
            and math.isnan(self._pause_t)
            and self._released < 0
            and isinstance(t, (int, float))
            and math.isfinite(t)
        ):
            # at rest too: the drives hold the platform (and yield) until it settles
            xd = self.trajectory.sample(float(t))[1]
            decel = float(self._stop_time(float(np.linalg.norm(xd[:3]))))
            self._stopping = True
            self._pause_t = float(t)
            self._decel = decel
            self._stop_t = float(t)
            self._brake_t = float(t) + decel
            self._pay[:] = 0.0
            self._y_flagged = self._flagged_offsets(fault, tau_measured)
            self._y = self.t_max - YIELD_HEADROOM
            self._implausible_n = np.zeros(self.m)
            self._last_ff = np.full(self.m, np.nan) if self._last is None else self._last.tau_ff
            self._start_settling()
            if float(np.max(np.abs(xd))) > 1e-9:
                self._reason += f"; controlled stop over {decel:g} s"
            else:
                self._reason += "; controlled stop (at rest)"

    def _flagged_offsets(self, fault: str, tau_measured: Any) -> np.ndarray:
        """(m,) yield offsets over tau_ff [N] of the cables the detector flagged (inf
        elsewhere): the tension a cable was measured at when flagged, within [tau_ff +
        margin / 2, min(tau_ff + margin, tau_adm(tau_ff))] (margin:
        ``stop_yield_margin``), less tau_ff. A flagged cable pulls no harder than it did
        at the detection, it gives way to the hand; the offset follows the tension
        distribution along the deceleration."""
        off = np.full(self.m, math.inf)
        flags = self._detected
        last = self._last
        if fault != "collision" or not flags.any() or last is None:
            return off
        try:
            tm = np.asarray(tau_measured, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return off
        ff = np.nan_to_num(last.tau_ff, nan=0.0, posinf=0.0, neginf=0.0)
        if tm.shape != ff.shape or not np.isfinite(tm).all():
            return off
        margin = self.config.stop_yield_margin
        at = np.minimum(tm, ff + margin)
        adm = getattr(self.detector, "threshold_at", None)  # a user's may have none
        if adm is not None:
            try:
                a = np.asarray(adm(ff), dtype=float).reshape(-1)
                if a.shape == ff.shape:
                    at = np.fmin(at, a)  # NaN in the table: the measured tension
            except Exception:  # step() never raises: the measured tension then
                pass
        at = np.maximum(at, ff + 0.5 * margin)
        return np.where(flags, at - ff, off)

    def _stop_time(self, speed: Any) -> Any:
        """Deceleration time [s] of a controlled stop at desired speed(s) [m/s]."""
        cfg = self.config
        return np.maximum(cfg.stop_decel, 1.5 * np.asarray(speed) / cfg.stop_acceleration)

    def _stopping_step(
        self, t: float, q: Any, q_dot: Any, tau_measured: Any
    ) -> tuple[np.ndarray, ControlStatus]:
        """One period of a controlled stop: the trajectory slowed to rest along its path
        (:meth:`_desired`), the tension distribution with the nominal bounds and the law
        (no detector); the encoder and tension-plausibility checks stay on. The drives
        stay on: a cable measured above its yield tension (:meth:`_yield_tensions`) is
        paid out (:meth:`_yield`), its integrator frozen, and wound back once below it.
        The brakes go on after ``stop_hold`` at rest, once the platform has settled
        (:meth:`_may_brake`). A fault raises :class:`_Stop` (then: brake)."""
        cfg = self.config
        q = self._vector(q, "drum angle q", "input")
        q_dot = self._vector(q_dot, "drum rate q_dot", "input")
        tm = self._vector(tau_measured, "tension", "sensor")
        lo, hi = self.tension_range
        bad = (tm < lo) | (tm > hi)
        self._implausible_n = np.where(bad, self._implausible_n + 1, 0)
        n_bad = cfg.implausible_samples
        if n_bad and self._implausible_n.max() >= n_bad:
            i = int(np.argmax(self._implausible_n))
            raise _Stop(
                "sensor",
                f"implausible tension on cable {i + 1}: {tm[i]:.3g} N for {n_bad} samples",
            )
        # an implausible reading (not yet a fault) is not acted on: the distribution's
        tm = np.where(bad, np.nan_to_num(self._last_ff, nan=0.0, posinf=0.0), tm)
        qp, qdp = self._previous(t, q, q_dot)
        enc = np.abs(q - qp - 0.5 * cfg.dt * (q_dot + qdp))
        if enc.max() > cfg.encoder_tolerance:
            i = int(np.argmax(enc))
            raise _Stop("encoder", f"drum encoder of cable {i + 1} jumped by {enc[i]:.3g} rad")
        self._t_prev = t
        self._q_prev[:] = q
        self._qd_prev[:] = q_dot
        if self._may_brake(t, tm):
            self._stopping = False
            self._reason += f"; at rest, settled and braked at t = {t:.3f} s"
            return self._stop_output(t)
        x, xd, xdd = self._desired(t)
        res = self.solver.solve(x, self.t_min, self.t_max)
        if not res.found or not math.isfinite(res.tau.sum()):
            raise _Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        self._last_ff = res.tau
        self._y = self._yield_tensions(res.tau, t >= self._brake_t)
        rate = self._yield(tm, q)
        # the law tracks q_d - pay: e = q_d - (q + pay), e' = q_d' - (q' + pay'); the
        # integrators are frozen on a cable above its yield tension or slack
        # (anti-windup: a wound-up integral winds the cable in hard once the hand lets
        # go), also once its paid-out length is at stop_yield_length
        gate = ((tm <= self._y) & (tm > cfg.slack_tension)).astype(float)
        torque, q_d, e, self._ie = self._law(
            x, xd, xdd, res.tau, q + self._pay, q_dot + rate, self._ie, self._ones, gate
        )[:4]
        if rate.any():  # the law's friction compensation took q' + pay': from q' again
            torque = np.clip(
                torque + self._friction(q_dot) - self._friction(q_dot + rate),
                -self.torque_limit,
                self.torque_limit,
            )
        if not math.isfinite(torque.sum()):
            raise _Stop("internal", f"non-finite torque at t = {t:.3f} s")
        status = ControlStatus(
            t=float(t),
            mode="stop",
            reason=self._reason,
            fault=self._fault,
            brake=False,
            detected=self._detected.copy(),
            t_col=self._t_col,
            released=0,
            s=0.0,
            x_d=x.copy(),
            tau_ff=res.tau,
            t_max=self.t_max.copy(),
            q_d=q_d - self._pay,
            e=e,
        )
        self._last = status
        return torque, status

    def _friction(self, q_dot: np.ndarray) -> np.ndarray:
        """The law's friction compensation at drum rates q_dot [N m] (weight 1)."""
        d = self.robot.drive
        sgn = np.clip(q_dot / self.config.friction_band, -1.0, 1.0)
        return d.coulomb_friction * sgn + d.viscous_friction * q_dot

    def _yield_tensions(self, tau_ff: np.ndarray, at_rest: bool) -> np.ndarray:
        """This period's yield tensions [N]: t_max - ``YIELD_HEADROOM`` while
        decelerating (the path's dynamics load the cables beyond the static
        distribution), and at rest also at most tau_ff + ``stop_yield_margin``; never
        below min(tau_ff + margin / 2, t_max), so a cable that the distribution itself
        loads near t_max does not yield at its normal load; a flagged cable's
        (:meth:`_enter_stop`): tau_ff + its offset at the detection."""
        margin = self.config.stop_yield_margin
        y = self.t_max - YIELD_HEADROOM
        if at_rest:
            y = np.minimum(tau_ff + margin, y)
        y = np.minimum(y, tau_ff + self._y_flagged)
        return np.maximum(y, np.minimum(tau_ff + 0.5 * margin, self.t_max))

    def _yield(self, tm: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Advance the stop's paid-out drum angle by one period; returns its rate
        [rad/s]. Above its yield tension y (:meth:`_yield_tensions`) a cable is paid out at
        (tau_m - y) / (ES / L0) / ``YIELD_TIME`` of length (L0 = L_zero - r_d q, the
        unstretched length: ES / L0 is the cable's stiffness [N/m]), up to
        ``stop_yield_length`` in all; ``YIELD_HYSTERESIS`` below y, and taut (above half its tension
        distribution's), it is wound back to its path (time constant ``WIND_BACK_TIME``
        plus ``WIND_BACK_SPEED``); never wound in beyond it (pay >= 0)."""
        cfg = self.config
        w = self.winch
        rd = w.drum_radius
        over = tm - self._y
        l0 = np.maximum(w.length_zero - rd * q, 1e-3)
        rate = np.where(over > 0.0, over * l0 / (w.es * rd * YIELD_TIME), 0.0)
        # wound back only while taut: winding in a slack cable snaps it taut later
        back = (over < -YIELD_HYSTERESIS) & (tm > 0.5 * self._last_ff) & (self._pay > 0.0)
        rate = np.where(back, -self._pay / WIND_BACK_TIME - WIND_BACK_SPEED / rd, rate)
        pay = np.clip(self._pay + cfg.dt * rate, 0.0, cfg.stop_yield_length / rd)
        rate = (pay - self._pay) / cfg.dt
        self._pay = pay
        return rate

    def _may_brake(self, t: float, tm: np.ndarray) -> bool:
        """True once the brakes may go on: ``stop_hold`` after the motion came to rest,
        with no cable paid out by more than 1 mm, none above its yield tension, and
        the tensions settled for ``settle_time`` (:meth:`_settled`, on the residuals
        to the last tension distribution); or ``stop_brake_timeout`` after the motion
        came to rest."""
        cfg = self.config
        if t - self._brake_t >= cfg.stop_brake_timeout:  # from the end of the motion
            return True
        last = self._last
        if last is not None and last.mode == "stop":  # the residual to this stop's tau_ff
            self._residual = self._residual + self._iso_gain * (tm - last.tau_ff - self._residual)
        settled = self._settled()  # the low-passes follow from the stop on
        if t < self._brake_t + cfg.stop_hold:
            return False
        quiet = float(np.max(self._pay * self.winch.drum_radius)) <= 1e-3 and bool(
            np.all(tm <= self._y)
        )
        # settled for settle_time itself (not _settled()'s re-arming timeout)
        return quiet and settled and self._settle_n * cfg.dt >= cfg.settle_time - 1e-12

    def _stop_output(self, t: float) -> tuple[np.ndarray, ControlStatus]:
        last = self._last
        m = self.m
        status = ControlStatus(
            t=float(t) if isinstance(t, (int, float)) and math.isfinite(t) else math.nan,
            mode="stop",
            reason=self._reason,
            fault=self._fault,
            brake=True,
            detected=self._detected.copy(),
            t_col=self._t_col,
            released=self._released + 1,
            s=0.0,
            x_d=last.x_d if last is not None else np.full(6, np.nan),
            tau_ff=self._nan.copy(),
            t_max=self.t_max.copy(),
            q_d=last.q_d if last is not None else np.full(m, np.nan),
            e=np.full(m, np.nan),
        )
        return np.zeros(m), status

    def _vector(self, value: Any, name: str, fault: str) -> np.ndarray:
        if value is None:
            raise _Stop(fault, f"{name} sample missing")
        if type(value) is np.ndarray and value.dtype == np.float64:
            arr = value
        else:
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError) as err:
                raise _Stop(fault, f"{name}: not numbers ({type(value).__name__})") from err
        if arr.shape != (self.m,):
            raise _Stop(fault, f"{name}: expected shape ({self.m},), got {arr.shape}")
        if not np.abs(arr).max() < INPUT_LIMIT:  # one reduction; NaN is not < anything
            bad = ~np.isfinite(arr)
            if bad.any():
                cables = ", ".join(str(i + 1) for i in np.nonzero(bad)[0])
                raise _Stop(fault, f"{name}: non-finite value on cable(s) {cables}")
            big = np.nonzero(np.abs(arr) >= INPUT_LIMIT)[0]
            cables = ", ".join(str(i + 1) for i in big)
            raise _Stop(
                fault,
                f"{name}: value out of range on cable(s) {cables} ({arr[big[0]]:.3g}; "
                f"|value| must be < {INPUT_LIMIT:g})",
            )
        return arr

    def _check_stuck(self, tm: np.ndarray) -> None:
        with np.errstate(invalid="ignore"):
            same = np.abs(tm - self._prev_tm) <= self.config.stuck_tolerance
        self._prev_tm = tm.copy()
        self._same = np.where(same, self._same + 1.0, 0.0)
        n = self.config.stuck_samples
        if n and self._same.max() >= n:
            i = int(np.argmax(self._same))
            raise _Stop(
                "sensor",
                f"tension sensor of cable {i + 1} stuck at {tm[i]:.6g} N for {n} samples",
            )

    def _desired(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose and rates; during and after a release, and in a controlled stop,
        the motion is brought to rest over release_decel or stop_decel (time scaling
        tau' = 1 - smoothstep: the trajectory advances by half that time)."""
        traj = self.trajectory
        self._w_ext = None
        if t >= self._t_retreat:
            return self._retreat_desired(t - self._t_retreat)
        if math.isnan(self._pause_t):
            return traj.sample(t)
        T = self._decel
        u = min(max((t - self._pause_t) / T, 0.0), 1.0)
        # tau(t) = t_p + T (u - u^3 + u^4 / 2), tau' = 1 - 3u^2 + 2u^3, tau'' = (-6u + 6u^2)/T
        tau = self._pause_t + T * (u - u**3 + 0.5 * u**4)
        rate = 1.0 - 3.0 * u * u + 2.0 * u**3
        acc = (-6.0 * u + 6.0 * u * u) / T
        x, xd, xdd = traj.sample(tau)
        return x, xd * rate, xdd * rate * rate + xd * acc

    def _retreat_desired(self, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired pose and rates at time u [s] of the retreat: the planned track's row
        (at rest at the target after its end), its wrench of gravity and inertia in
        ``_w_ext`` (None at rest), and a hold pose that differs from the plan's start
        pose (a moving trajectory's table spacing) faded out over the motion
        (smootherstep)."""
        tr = self._track
        last = tr.x.shape[0] - 1
        i = min(int(u / self.config.dt + 0.5), last)
        self._row = i
        x, xd, xdd = tr.x[i], tr.xd[i], tr.xdd[i]
        if i < last:
            self._w_ext = tr.w[i]
        if self._offset_on:
            tm = tr.motion_time
            v = min(u / tm, 1.0) if tm > 0.0 else 1.0
            fade = 1.0 - v**3 * (10.0 - 15.0 * v + 6.0 * v * v)
            dfade = -30.0 * v * v * (1.0 - v) ** 2 / tm if tm > 0.0 else 0.0
            ddfade = -60.0 * v * (1.0 - v) * (1.0 - 2.0 * v) / tm**2 if tm > 0.0 else 0.0
            off = self._offset
            x, xd, xdd = x + fade * off, xd + dfade * off, xdd + ddfade * off
        return x, xd, xdd

    def _step(self, t: float, q: Any, q_dot: Any, tau_measured: Any):
        """One period (see :meth:`step`), in named steps; a fault raises :class:`_Stop`."""
        if self._mode == "stop":
            if self._stopping:
                return self._stopping_step(t, q, q_dot, tau_measured)
            return self._stop_output(t)
        fast, q, q_dot, tm = self._checked_inputs(t, q, q_dot, tau_measured)
        self._check_sfw(t)
        x, xd, xdd = self._desired(t)
        k, s, hi = self._release_phase(t)
        weight, gmask = self._selector(k, s)
        qp, qdp = self._previous(t, q, q_dot)
        law_out = mon = None
        if fast and self._w_ext is None:  # (a retreat's inertial wrench: the solver object)
            period = self._fused_period(t, x, xd, xdd, hi, q, q_dot, tm, weight, gmask, k, qp, qdp)
            if period is not None:
                tau_ff, ref, law_out, mon = period
        if law_out is None:  # the reference path (injected solver, inaccurate decomposition)
            tau_ff, ref = self._reference_tensions(t, x, hi, k, tm)
        flags = self._detect(t, tm, ref, x, q)
        # a release that starts now is at s = 0: its bounds are the nominal ones, so this
        # period's tensions and torques are the nominal period's (no second solve);
        # only cable k's integrator is frozen from now on (its increment undone)
        started = self._mode == "release" and self._released != k
        if started:
            k = self._released
        if law_out is None:
            law_out = self._law_torques(t, x, xd, xdd, tau_ff, q, q_dot, tm, weight, gmask)
            mon = None
        ie_prev = self._ie
        torque, q_d, e, self._ie = law_out
        if started:
            self._ie[k] = ie_prev[k]
        self._check_faults(t, q, q_dot, qp, qdp, tm, q_d, tau_ff, torque, mon)
        status = ControlStatus(
            t=float(t),
            mode=self._mode,
            reason=self._reason,
            fault="",
            brake=False,
            detected=flags.copy(),
            t_col=self._t_col,
            released=k + 1,
            s=s,
            x_d=x.copy(),
            tau_ff=tau_ff,
            t_max=hi if hi is not self.t_max else hi.copy(),
            q_d=q_d,
            e=e,
        )
        self._last = status
        return torque, status

    def _checked_inputs(
        self, t: Any, q: Any, q_dot: Any, tau_measured: Any
    ) -> tuple[bool, Any, Any, Any]:
        """(fast, q, q_dot, tau_m). ``fast``: the fused law exists and the inputs are
        plain float64 arrays of shape (m,), whose finiteness the compiled call checks;
        otherwise they are checked here, with the stuck-sensor counters."""
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            raise _Stop("input", f"clock time not finite: {t!r}")
        m = self.m
        fast = (
            self._fused is not None
            and _plain(q, m)
            and _plain(q_dot, m)
            and _plain(tau_measured, m)
        )
        if not fast:
            q = self._vector(q, "drum angle q", "input")
            q_dot = self._vector(q_dot, "drum rate q_dot", "input")
            tau_measured = self._vector(tau_measured, "tension", "sensor")
            self._check_stuck(tau_measured)
        return fast, q, q_dot, tau_measured

    def _check_sfw(self, t: float) -> None:
        """Stop ``sfw_lookahead`` before the trajectory leaves the SFW (not once a release
        has paused it); a controlled stop, whose path goes on for half its deceleration
        time, that much earlier (``_sfw_stop_t``, from :meth:`_scan_sfw`)."""
        if t >= self._sfw_stop_t and math.isnan(self._pause_t):
            raise _Stop(
                "sfw",
                f"the trajectory leaves the static feasible workspace at t = "
                f"{self.t_sfw_exit:.3f} s",
            )

    def _previous(self, t: float, q: np.ndarray, q_dot: np.ndarray):
        """(q, q_dot) of the previous period for the encoder check; where there is no
        previous period (the first, or a gap in the clock), values that make the
        check's error exactly 0."""
        dt = self.config.dt
        if 0.0 < t - self._t_prev <= 1.5 * dt:
            return self._q_prev, self._qd_prev
        return q - dt * q_dot, q_dot

    def _check_faults(self, t, q, q_dot, qp, qdp, tm, q_d, tau_ff, torque, out=None) -> None:
        """The plausibility checks of the period (:class:`_FaultMonitor`; ``out``: its
        output from the fused call, None: called here): an encoder whose angle changed
        more than its rate explains, a tension reading outside ``tension_range``, a
        tension far below what the drum angle implies, a torque held at its limit. A
        fault raises :class:`_Stop`."""
        cfg = self.config
        m = self.m
        if out is None:
            out = self._monitor(
                float(self._mode == "release"),
                q,
                q_dot,
                qp,
                qdp,
                tm,
                q_d,
                tau_ff,
                torque,
                self._fcount,
            )
        self._t_prev = t
        self._q_prev[:] = q
        self._qd_prev[:] = q_dot
        self._fcount[:] = out[: 3 * m]
        n4 = 4 * m
        if out[n4 + 3] > cfg.encoder_tolerance:
            i = int(np.argmax(out[3 * m : n4]))
            raise _Stop(
                "encoder",
                f"drum encoder of cable {i + 1}: the angle changed by "
                f"{q[i] - qp[i]:.4g} rad in one period, {out[3 * m + i]:.3g} rad more "
                f"than its rate explains (limit {cfg.encoder_tolerance:g} rad)",
            )
        n = cfg.implausible_samples
        if n and out[n4] >= n:
            i = int(np.argmax(out[:m]))
            lo, hi = self.tension_range
            raise _Stop(
                "sensor",
                f"tension sensor of cable {i + 1}: implausible reading {tm[i]:.4g} N "
                f"(plausible range [{lo:g}, {hi:g}] N) for {n} samples",
            )
        n = cfg.disagreement_samples
        if n and out[n4 + 1] >= n:
            i = int(np.argmax(out[m : 2 * m]))
            rel = float(self._mode == "release")
            self._monitor(rel, q, q_dot, qp, qdp, tm, q_d, tau_ff, torque, self._fcount)
            implied = self._monitor.implied_tension()[i]
            raise _Stop(
                "sensor",
                f"tension sensor of cable {i + 1} disagrees with its encoder: it reads "
                f"{tm[i]:.4g} N, {implied - tm[i]:.3g} N below the {implied:.4g} N that the "
                f"drum angle implies, for {n} samples",
            )
        n = cfg.saturation_samples
        if n and out[n4 + 2] >= n:
            i = int(np.argmax(out[2 * m : 3 * m]))
            raise _Stop(
                "actuator",
                f"motor torque of cable {i + 1} saturated at {torque[i]:+.3g} N m (limit "
                f"{self.torque_limit[i]:.3g} N m) for {n} samples",
            )

    def _release_phase(self, t: float) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of this period: the released cable (0-based, -1: none), the
        profile value s(t - t_col) and the upper tension bounds [N]. Ends a release whose
        profile is over, and re-arms the detector once the redistribution has settled."""
        if self._mode != "release":
            return self._released, 0.0, self.t_max
        if self._track is not None:
            return self._retreat_phase(t)
        prof = self.config.release_profile
        u = t - self._t_col
        if u >= prof.duration:
            self._end_release()
            return -1, 0.0, self.t_max
        self._arm_in_hold(prof.rise <= u <= prof.rise + prof.hold)
        return self._released, float(prof(u)), self._bounds(u)  # type: ignore[misc]

    def _retreat_phase(self, t: float) -> tuple[int, float, np.ndarray]:
        """(k, s, t_max) of a period of a retreat (docs/control.md#retreat): the nominal
        bounds while a moving trajectory is brought to rest at the hold pose; then the
        planned track's bound of cable k and its s (the profile's rise, then 1); at the
        target, cable k held at t_min,k for the profile's hold, then its fall; then
        nominal, holding at the target. Re-arms the detector in the hold at the target
        once the residuals have settled."""
        k = self._released
        u = t - self._t_retreat
        if u < 0.0:
            return k, 0.0, self.t_max
        tr = self._track
        prof = self.config.release_profile
        hi = self.t_max.copy()
        v = u - tr.duration
        if v > 0.0 and not self._at_target:
            # at rest at the target: the platform settles on the new distribution (and
            # springs back if the hand leaves); wait for the residuals from here
            self._at_target = True
            self._start_settling()
        if v <= 0.0:
            i = self._row
            s = float(tr.s[i])
            hi[k] = tr.t_max_k[i]
        elif v >= prof.hold + prof.fall:
            self._end_release()
            return -1, 0.0, self.t_max
        else:
            s = float(prof(prof.rise + v))
            hi[k] = self.t_max[k] - s * (self.t_max[k] - self.t_min[k])
        self._arm_in_hold(0.0 <= v <= prof.hold)
        return k, s, hi

    def _arm_in_hold(self, holding: bool) -> None:
        """Re-arm the detector in a release's hold once the residuals have settled;
        disarm it for the fall."""
        settled = self._settled()
        if holding and not self._armed and settled:
            # the redistribution has settled (and the platform's spring-back when the
            # hand left): re-arm the detector for a second collision against the new
            # distribution (from the measured tensions)
            _rearm(self.detector)
            self._flags_at_release[:] = False
            self._armed = True
        elif not holding and self._armed:  # the fall: transients again
            self._armed = False
            self._start_settling()

    def _start_settling(self) -> None:
        """Begin to wait for the residuals to settle (:meth:`_settled`)."""
        self._slow_res = self._residual.copy()
        self._settle_n = 0
        self._wait_n = 0

    def _settled(self) -> bool:
        """One period of the wait: True once every cable's isolation residual has
        stayed within ``settle_tolerance`` of its slower low-pass for ``settle_time``
        (or ``rearm_timeout`` has passed)."""
        cfg = self.config
        gap = float(np.max(np.abs(self._residual - self._slow_res)))
        self._slow_res += self._slow_gain * (self._residual - self._slow_res)
        self._settle_n = self._settle_n + 1 if gap <= cfg.settle_tolerance else 0
        self._wait_n += 1
        return (
            self._settle_n * cfg.dt >= cfg.settle_time - 1e-12
            or self._wait_n * cfg.dt >= cfg.rearm_timeout - 1e-12
        )

    def _selector(self, k: int, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(weights, gate mask) of Eq. 20's cable selector: weight 1 - s on the released
        cable k and its integrator frozen (mask 0); all ones when k < 0."""
        if k < 0:
            return self._ones, self._ones
        weight = self._ones.copy()
        weight[k] = 1.0 - s
        gmask = self._ones.copy()
        gmask[k] = 0.0
        return weight, gmask

    def _fused_period(self, t, x, xd, xdd, hi, q, q_dot, tm, weight, gmask, k, qp, qdp):
        """The period in one compiled call: (tau_ff, reference, (torque, q_d, e, int e),
        the fault monitor's output), or None where the fast decomposition is not accurate
        (then the reference path solves again). Updates the stuck-sensor counters, the
        isolation residual and, during a release, the envelope of tau_ff."""
        out = self._fused(
            x,
            xd,
            xdd,
            self.t_min,
            hi,
            q,
            q_dot,
            tm,
            self._ie,
            weight,
            gmask,
            self._residual,
            self._tau_env,
            float(k >= 0),
            self._prev_tm,
            self._same,
            qp,
            qdp,
            self._fcount,
        )
        # where each output sits (_FusedOutput), in one tuple unpacking: cheaper than ten
        # attribute reads
        (tau_at, torque_at, q_d_at, e_at, ie_at, res_at, ref_at, cnt_at) = self._at[:8]
        (found_at, err_at, inputs_at, finite_at, max_cnt_at, mon_at) = self._at[8:]
        if out[inputs_at] < 0.5:  # a non-finite input: find it and stop
            self._vector(q, "drum angle q", "input")
            self._vector(q_dot, "drum rate q_dot", "input")
            self._vector(tm, "tension", "sensor")
        self._same = out[cnt_at]
        self._prev_tm = tm.copy()
        n_stuck = self.config.stuck_samples
        if n_stuck and out[max_cnt_at] >= n_stuck:
            i = int(np.argmax(self._same))
            raise _Stop(
                "sensor",
                f"tension sensor of cable {i + 1} stuck at {tm[i]:.6g} N for {n_stuck} samples",
            )
        if not out[err_at] < DECOMP_TOL:  # (NaN included) the reference path
            return None
        if out[found_at] < 0.5:
            raise _Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
        law_out = (out[torque_at], out[q_d_at], out[e_at], out[ie_at])
        self._residual = out[res_at]
        ref = out[ref_at]
        if k >= 0:
            self._tau_env = ref
        if out[finite_at] < 0.5:
            raise _Stop("internal", f"non-finite torque at t = {t:.3f} s")
        return out[tau_at], ref, law_out, out[mon_at]

    def _reference_tensions(
        self, t: float, x: np.ndarray, hi: np.ndarray, k: int, tm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau_ff, the detector's reference) [N] from the tension solver object; updates
        the isolation residual and, during a release, the envelope of tau_ff."""
        w = self._w_ext
        if w is None:
            res = self.solver.solve(x, self.t_min, hi)
        else:  # a retreat under way: its wrench of gravity and inertia
            res = self.solver.solve(x, self.t_min, hi, w)
        tau_ff = res.tau
        if not res.found or not math.isfinite(tau_ff.sum()):
            if w is None:
                raise _Stop("solver", f"tension solve: no feasible tensions at t = {t:.3f} s")
            # the hold pose off the plan's start pose (faded out): the plan's tensions
            tau_ff = self._track.tau[self._row].copy()
        # While a cable is released the measured tensions move from the old
        # distribution to the new one with the plant's lag: the detector's reference
        # is the running max of tau_ff since the release started (envelope).
        if k >= 0:
            np.maximum(self._tau_env, tau_ff, out=self._tau_env)
            ref = self._tau_env
        else:
            ref = tau_ff
        self._residual = self._residual + self._iso_gain * (tm - ref - self._residual)
        return tau_ff, ref

    def _detect(
        self, t: float, tm: np.ndarray, ref: np.ndarray, x: np.ndarray, q: np.ndarray
    ) -> np.ndarray:
        """The detector's flags (m,) (Algorithm 1 in the detector), and the reaction to
        any flag (:meth:`_react`: may stop, or start a release)."""
        if self._mode == "nominal" and self.config.reaction == "release":
            # the release decision of this period, made whether or not a cable is
            # flagged: the start of a release then runs no code that the nominal
            # periods do not (rarely run code is 10-40x slower on a cold cache)
            self._choice = self._release_choice(t, x, ref, q, tm)
        if self._observe is not None:
            self._observe(x, q)
        flags = _flags_of(self.detector.update(tm, ref, t), self.m)
        self._detected = flags
        if self._settling:  # after a release: flags are transients until settled
            if self._settled():
                self._settling = False
                _rearm(self.detector)
            return flags
        if flags.any():
            self._react(t, flags, x)
        return flags

    def _law_torques(self, t, x, xd, xdd, tau_ff, q, q_dot, tm, weight, gmask):
        """(torque, q_d, e, int e) of Eq. 20 by the separate law, with the integrator
        frozen on slack cables (anti-windup)."""
        gate = gmask * (tm > self.config.slack_tension)
        law_out = self._law(x, xd, xdd, tau_ff, q, q_dot, self._ie, weight, gate)[:4]
        if not math.isfinite(law_out[0].sum()):
            raise _Stop("internal", f"non-finite torque at t = {t:.3f} s")
        return law_out

    def isolate(self, x_d: Any, tau: Any, q: Any, tau_now: Any = None) -> int:
        """The cable (1..m) that the configured isolation rule names for a contact, as a
        release would (docs/control.md#isolation).

        Args:
            x_d: the desired pose (6,) [m, rad].
            tau: the measured tensions (m,) [N] (the controller uses their 20 ms
                low-pass).
            q: the drum angles (m,) [rad] (the ``wrench`` rule estimates the platform's
                pose from them).
            tau_now: the period's tensions (m,) [N] for that estimate (default ``tau``).
        """
        x_d = np.asarray(x_d, dtype=float).reshape(6)
        tau = np.asarray(tau, dtype=float).reshape(self.m)
        q = np.asarray(q, dtype=float).reshape(self.m)
        if self.config.isolation == "residual":
            tau_ff = self.solver.solve(x_d, self.t_min, self.t_max).tau
            return int(np.argmax(tau - tau_ff)) + 1
        if self._isolation is None:
            self._isolation = _Isolation(self.robot, self.winch, self.config)
        now = tau if tau_now is None else np.asarray(tau_now, dtype=float).reshape(self.m)
        return int(np.argmin(self._isolation(x_d, tau, q, now))) + 1

    def _isolate(self, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray) -> int:
        """The collided cable (0-based) by the configured rule (docs/control.md#isolation):
        the smallest misfit chi_k of a force through B_k (``wrench``), or the largest
        low-passed residual (``residual``)."""
        iso = self._isolation
        if iso is None:
            return int(self._residual.argmax())
        self.isolation_misfit = chi = iso(x, ref + self._residual, q, tm)
        return int(chi.argmin())

    def _release_choice(
        self, t: float, x: np.ndarray, ref: np.ndarray, q: np.ndarray, tm: np.ndarray
    ) -> tuple[int, int, float, _RetreatTrack | None]:
        """(k, why, t_hold, track) of a release decided now: the cable to release
        (0-based) and 0, or the reason it cannot be released (1: no cable carries more
        tension than planned, 2: no release profile, 3: the hold pose is outside RSFW_k
        and no retreat from it was planned); the trajectory time of the hold pose [s];
        the planned retreat where the hold pose is outside RSFW_k (None: in place).
        Cheap (a few microseconds): :meth:`_detect` runs it every nominal period."""
        # isolation: the collided cable is not the first flagged (a contact also loads
        # the other cables through the platform, and a loaded cable's small admissible
        # increase can make it the first flagged), nor always the one with the largest
        # residual (the paired cable often takes more): see _isolate
        k = self._isolate(x, ref, q, tm)
        if self._residual.max() <= 0.0:
            return k, 1, 0.0, None
        if self._release_bounds[k] is None:
            return k, 2, 0.0, None
        t0, t1 = self._release_window(t)
        if self._rsfw_over(k, t0, t1):
            return k, 0, t1, None
        track = self._retreat_track(k, t1)  # None unless release_mode is "retreat"
        return (k, 3, t1, None) if track is None else (k, 0, t1, track)

    def _release_window(self, t: float) -> tuple[float, float]:
        """Trajectory times [s] over which a release decided at clock time t holds its
        cable at t_min. RSFW_k where the platform will hold cable k at t_min: the
        trajectory goes on while it is brought to rest, so the poses from s = 1 to the
        hold pose (read from the table prepared at construction), not the detection
        pose; a trajectory already paused (a second release) stays where it is, not at
        the clock's time."""
        if math.isnan(self._pause_t):
            return self._hold_window(t)
        # from where it is now to where it comes to rest
        u = min(max((t - self._pause_t) / self._decel, 0.0), 1.0)
        t0 = self._pause_t + self._decel * (u - u**3 + 0.5 * u**4)
        return t0, self._pause_t + 0.5 * self._decel

    def _react(self, t: float, flags: np.ndarray, x: np.ndarray) -> None:
        reaction = self.config.reaction
        if math.isnan(self._t_col):
            self._t_col = float(t)
        if reaction == "monitor":
            return
        if reaction == "stop":
            names = _names(flags)
            raise _Stop("collision", f"collision detected on cable {names} at t = {t:.3f} s")
        # release
        if self._mode == "release":
            new = flags.copy()
            new[self._released] = False
            new &= ~self._flags_at_release
            if not self._armed or not new.any():
                return  # the released cable, or the transients of the redistribution
            raise _Stop(
                "collision",
                f"collision on cable {_names(new)} at t = {t:.3f} s while releasing cable "
                f"{self._released + 1}",
            )
        if self._track is not None:  # the table's hold poses are the trajectory's
            raise _Stop(
                "collision",
                f"collision on cable {_names(flags)} at t = {t:.3f} s after a retreat, at "
                "its target (no release planned from there)",
            )
        k, why, t1, track = self._choice  # made in this period by _release_choice
        if why:
            raise _Stop("collision", self._no_release_message(why, k, t, flags))
        paused = not math.isnan(self._pause_t)  # a second release: it stays paused
        np.copyto(self._tau_env, self._last.tau_ff if self._last is not None else self.t_max)
        np.copyto(self._flags_at_release, flags)
        self._armed = False
        self._start_settling()
        self._mode = "release"
        self._reason = self._release_reasons[k]
        self._released = k
        self._t_col = float(t)
        if not paused:
            self._pause_t = float(t)
            self._decel = self.config.release_decel
        self._bounds = self._release_bounds[k]  # prepared at construction (t_start 0)
        if track is not None:
            self._start_retreat(float(t), t1, track)

    def _start_retreat(self, t: float, t_hold: float, track: _RetreatTrack) -> None:
        """Start the planned retreat of the released cable: from the hold pose at once
        when the desired pose is at rest, else once the trajectory is brought to rest
        there (``release_decel`` later)."""
        cfg = self.config
        # (byte comparisons: a few hundred ns, where np.array_equal takes microseconds)
        x_hold = np.asarray(self.trajectory.sample(t_hold)[0], dtype=float)
        last = self._last
        x_now = last.x_d if last is not None else self.trajectory.sample(t)[0]
        hold_bytes = x_hold.tobytes()
        moving = hold_bytes != np.asarray(x_now, dtype=float).tobytes()
        self._track = track
        self._t_retreat = t + cfg.release_decel if moving else t
        self._offset_on = hold_bytes != track.start_bytes
        if self._offset_on:
            self._offset = x_hold - track.x[0]
        self._reason = (
            f"retreating to [{track.target_text}] m and releasing cable {self._released + 1} "
            f"(collision at t = {t:.3f} s; the hold pose is outside RSFW_{self._released + 1})"
        )

    def _no_release_message(self, why: int, k: int, t: float, flags: np.ndarray) -> str:
        """The stop reason of a collision whose cable cannot be released (see
        :meth:`_release_choice`)."""
        if why == 1:
            return (
                f"collision flagged on cable {_names(flags)} at t = {t:.3f} s, but no "
                "cable carries more tension than planned: cannot isolate it"
            )
        if why == 2:
            return (
                f"collision on cable {k + 1} at t = {t:.3f} s: its t_max is not finite, "
                "no release profile"
            )
        t1 = self._release_window(t)[1]
        none = "" if self._retreats is None else "; no retreat into it was found"
        return (
            f"collision on cable {k + 1} at t = {t:.3f} s: the hold pose (trajectory "
            f"time {t1:.3f} s) is outside RSFW_{k + 1}: releasing it would drop the "
            f"platform{none}"
        )

    def _end_release(self) -> None:
        k = self._released
        self._mode = "nominal"
        self._reason = f"cable {k + 1} released and restored; trajectory paused"
        if self._track is not None:
            self._reason = (
                f"cable {k + 1} released and restored after a retreat; holding at "
                f"[{self._track.target_text}] m"
            )
        self._released = -1
        self._bounds = None
        self._ie[k] = 0.0
        self._t_col = math.nan
        # re-armed once the residuals settle (the tensions follow the restored
        # distribution with the plant's lag; a hand that left lets the platform spring
        # back), not now
        self._settling = True
        self._armed = False
        self._start_settling()
