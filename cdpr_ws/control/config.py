"""The controller's settings and named constants (docs/control.md#parameters).

Every constant has a name, a unit and a one-line reason; :class:`ControllerConfig`
validates its fields in ``__post_init__`` (a :class:`cdpr_ws.errors.InputError` that
names the field and the value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..drive import DEFAULT_DRUM_TO_EXIT
from ..errors import InputError, UnknownNameError
from ..release import trapezoid
from ..retreat import RetreatLimits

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
DEFAULT_DETECTOR = "tolerant"
"""``ControllerConfig.detector``'s default, the experiments' and ``cdpr-ws simulate``'s
(``cdpr_ws.experiments`` re-exports it): the one that met 0 false alarms per hour and 0
missed contacts on the realistic plant in the stop campaign (docs/detection.md#default;
``studies/stop_campaign.py``). ``"paper"`` stays for the paper's figures."""
ISOLATION_RULES = ("wrench_length", "wrench", "residual")
"""``ControllerConfig.isolation``: how a release picks the collided cable k:
``wrench_length`` (default: ``wrench`` plus the cable lengths, a bent cable being longer
than the pose the other cables give, docs/control.md#isolation-lengths), ``wrench`` (the
cable through whose anchor the residual wrench passes, docs/control.md#isolation) or
``residual`` (the largest low-passed tension residual, the rule before)."""
STILL_PRESSED_PICKS = ("firing", "misfit")
"""``ControllerConfig.still_pressed_pick``: which cable a hand still pressed after a
release's restore releases next (docs/control.md#still-pressed)."""
YIELD_HEADROOM = 8.0
"""A controlled stop's yield tension is at most t_max - this [N]: the yielding acts on
the measured tension, 2 ms late on the realistic plant, and a fast-rising push overshoots
the yield tension by a few newtons (5.7 N seen in the campaign)."""
YIELD_TIME = 0.015
"""Time constant of a controlled stop's yielding [s]: the tension over the yield tension
is paid out as length over this time (ControllerConfig.stop_yield_margin); 10 ms
oscillated with the realistic plant's 2 ms sensor delay and stiffer cables."""
DRUM_OBSERVER_TIME = 0.01
"""[s]: a stop's witness of a tension reading is the tension its drum's dynamics show
(torque, acceleration, friction), low-passed over this long
(:meth:`cdpr_ws.control.stop.ControlledStop.observe`)."""
YIELD_HYSTERESIS = 2.0
"""A yielded cable is wound back once measured this much below its yield tension [N]."""
WIND_BACK_TIME = 1.0
"""A controlled stop winds a yielded cable back to its path with this time constant [s]
once its tension is YIELD_HYSTERESIS below its yield tension
(ControllerConfig.stop_yield_margin) and above half the tension distribution's (a slack
cable wound in would snap taut later)."""
SLACK_WIND_SPEED = 0.1
"""[m/s]: the fastest a stop winds a slack yielded cable back in (the stiffness of a
CRAFT cable, ES / L about 3 kN/m, makes that a tension rise of about 0.3 N per period
once it comes taut)."""
WIND_BACK_SPEED = 0.01
"""... plus this speed [m/s], so the last millimetres do not take an exponential tail
(100 mm are wound back in WIND_BACK_TIME ln(1 + 0.1 / (WIND_BACK_SPEED WIND_BACK_TIME))
= 2.4 s)."""

WIND_IN_SPEED = 0.3
"""[m/s]: a released cable wound back onto its path after the hold (the
``release_wind_in`` state, docs/control.md#wind-in) goes at this speed while it reads
slack and is more than WIND_IN_NEAR off its path, at SLACK_WIND_SPEED otherwise (176 mm
of slack: about 0.7 s instead of 1.8 s; at 0.5 m/s the slack drum hunts at the torque
limit on the realistic plant)."""
WIND_IN_NEAR = 0.02
"""[m]: ... (a few millimetres of model error in where the cable comes taut, crossed at
SLACK_WIND_SPEED)."""

REARM_ALIGNED = 1e-3
"""A cable more than this off its path [m] at the first period (after construction or
reset()) is wound in by the restart procedure, not by the law at once (a step of a few
millimetres of cable is tens of newtons)."""
REARM_CONFIRM_TIME = 0.1
"""The restart confirms every sensor (plausible, not stuck, agreeing with its encoder
and the equilibrium) this long with the brakes on before it winds in [s]: longer than
the implausible counter's window at 1 kHz (3 samples), short against a restart."""
REARM_WIND_SPEED = 0.01
"""The restart winds a paid-out or slack cable in at this speed [m/s] (the wind-back's
WIND_BACK_SPEED): 1 cm of cable in 1 s."""
REARM_RESUME_TIME = 1.0
"""The restart brings the trajectory from rest back to full speed over this time [s]
(time scaling rate 3u^2 - 2u^3)."""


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
        detector: a filter of :data:`cdpr_ws.detection.FILTERS` (default
            :data:`DEFAULT_DETECTOR`, ``"tolerant"``; ``"paper"``: 5th-order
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
        yield_confirm_samples: a stop pays a cable out only while its drum's dynamics
            confirm its reading (``DRUM_OBSERVER_TIME``, ``monitor.SENSOR_SHARE``,
            ``monitor.YIELD_FLOOR``); a reading it contradicts this many samples in a row
            is a sensor fault [samples] (5 ms: longer than the realistic plant's 2 ms sensor
            delay; 0: pay out on any reading, the behaviour before).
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
            ``"wrench_length"`` (default: ``"wrench"`` and the cable lengths),
            ``"wrench"`` (the cable whose platform anchor the residual wrench W r passes
            through, up to a payload error, least squares under equal tension noise) or
            ``"residual"`` (the largest low-passed residual r, the rule before;
            docs/control.md#isolation).
        isolation_length_sigma: the ``wrench_length`` rule's length noise [m]: the
            misfit of the stretched lengths to one pose counts over its square as the
            tension misfit does over 1 N^2.
        isolation_time: time constant of the residual low-pass r = LP(tau_m - tau_ff)
            used to pick the cable to release [s].
        rename_samples: while a retreat's trajectory is brought to rest (the plan not
            started, no cable lowered yet), the isolation runs on every period; a cable
            it names for this many periods in a row replaces the released one, along
            its own plan from the same hold pose or in place. 0 (default): the first
            pick stays; on the rescue campaign 20 renamed away from the touched cable
            10 times out of 13 (docs/control.md#rename).
        slack_tension: a cable measured below this tension is slack; its integral term
            is frozen (anti-windup) [N].
        settle_tolerance: after a release starts, the detector is re-armed once the
            residuals have settled: every cable's isolation residual within this of its
            slower low-pass (time constant 0.1 s) [N] ...
        settle_time: ... for this long [s] (in the hold, and again after the fall).
        rearm_timeout: the detector is re-armed at the latest this long after it began
            to wait for the residuals to settle [s] (after a release's fall: only with
            no cable firing).
        still_pressed_time: after a release's fall (state ``restored``), a cable that
            the detector fires on (unlatched) for this long without a break is a
            contact the release did not free: another cable released in turn
            (``still_pressed_pick``), or a stop at rest [s]. 0, or a detector without an
            unlatched decision: off, the fall's flags are transients until the
            residuals settle (docs/control.md#still-pressed).
        still_pressed_pick: the cable released then, every cable released and
            restored since the last re-arm in ``restored`` (or restart) left out:
            ``"firing"`` (default), the best-fitting (isolation misfit) of the cables the
            detector fires on (of all, where none of those fires); ``"misfit"``, the
            best-fitting of all.
        sfw_check_dt: sampling step of the trajectory's SFW check [s].
        sfw_lookahead: stop this long before the trajectory leaves the SFW [s].
        watchdog_gap: the largest gap between two periods [periods]; a larger one, a
            clock going backwards or a repeated t is a fault stop (math.inf: off, for
            replays that jump the clock; docs/control.md#watchdog).
        codegen: compile the CasADi functions to C.
    """

    dt: float = 1e-3
    gains: Gains = field(default_factory=Gains)
    reaction: str = "stop"
    detector: Any = DEFAULT_DETECTOR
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
    yield_confirm_samples: int = 5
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
    isolation: str = "wrench_length"
    isolation_length_sigma: float = 0.002
    isolation_time: float = 0.02
    rename_samples: int = 0
    slack_tension: float = 1.0
    settle_tolerance: float = 1.0
    settle_time: float = 0.05
    rearm_timeout: float = 2.0
    still_pressed_time: float = 0.1
    still_pressed_pick: str = "firing"
    sfw_check_dt: float = 0.005
    sfw_lookahead: float = 0.05
    watchdog_gap: float = 1.5
    codegen: bool = True

    def __post_init__(self) -> None:
        _check_times(self)
        _check_names(self)
        _check_counts(self)
        _check_ranges(self)


def _set_float(cfg: ControllerConfig, name: str, ok, what: str) -> None:
    """Store field ``name`` as a float if ``ok(value)``, else raise naming it."""
    raw = getattr(cfg, name)
    try:
        v = float(raw)
    except (TypeError, ValueError) as err:
        raise InputError(f"controller {name}: expected a number, got {raw!r}") from err
    if not ok(v):
        raise InputError(f"controller {name}: must be {what}, got {raw!r}")
    object.__setattr__(cfg, name, v)


def _check_times(cfg: ControllerConfig) -> None:
    for name in (
        "dt",
        "release_decel",
        "friction_band",
        "sfw_check_dt",
        "isolation_time",
        "isolation_length_sigma",
        "stop_acceleration",
        "settle_tolerance",
        "settle_time",
        "rearm_timeout",
        "retreat_table_step",
        "stop_yield_length",
    ):
        _set_float(cfg, name, lambda v: math.isfinite(v) and v > 0, "> 0")
    for name in ("sfw_lookahead", "stop_decel", "stop_hold", "still_pressed_time"):
        _set_float(cfg, name, lambda v: math.isfinite(v) and v >= 0, ">= 0 s")
    _set_float(cfg, "stop_brake_timeout", lambda v: v >= 0, ">= 0 s (inf: off)")
    _set_float(cfg, "watchdog_gap", lambda v: v >= 1.0, ">= 1 period (inf: off)")
    # the yield margin's half must exceed the wind-back hysteresis
    _set_float(
        cfg,
        "stop_yield_margin",
        lambda v: v > 2.0 * YIELD_HYSTERESIS,
        f"> {2.0 * YIELD_HYSTERESIS:g} N (inf: yield near t_max only)",
    )


def _check_names(cfg: ControllerConfig) -> None:
    if cfg.reaction not in REACTIONS:
        raise UnknownNameError("reaction", str(cfg.reaction), REACTIONS)
    if cfg.release_mode not in RELEASE_MODES:
        raise UnknownNameError("release mode", str(cfg.release_mode), RELEASE_MODES)
    if cfg.isolation not in ISOLATION_RULES:
        raise UnknownNameError("isolation rule", str(cfg.isolation), ISOLATION_RULES)
    if cfg.still_pressed_pick not in STILL_PRESSED_PICKS:
        raise UnknownNameError(
            "still-pressed pick", str(cfg.still_pressed_pick), STILL_PRESSED_PICKS
        )
    lim = RetreatLimits() if cfg.retreat_limits is None else cfg.retreat_limits
    if not isinstance(lim, RetreatLimits):
        raise InputError(f"controller retreat_limits: expected a RetreatLimits, got {lim!r}")
    if lim.dt != cfg.dt:  # the plan is read one sample per control period
        lim = replace(lim, dt=cfg.dt)
    object.__setattr__(cfg, "retreat_limits", lim)
    if isinstance(cfg.detector, str) and cfg.detector not in DETECTORS:
        raise UnknownNameError("detector", cfg.detector, DETECTORS)
    if cfg.detector_contact not in ("reachable", "mid"):
        raise UnknownNameError("detector contact", cfg.detector_contact, ("reachable", "mid"))
    if not isinstance(cfg.gains, Gains):
        raise InputError(f"controller gains: expected a Gains, got {cfg.gains!r}")
    if cfg.release_profile is None:
        object.__setattr__(cfg, "release_profile", _default_profile())


def _check_counts(cfg: ControllerConfig) -> None:
    for name in (
        "stuck_samples",
        "implausible_samples",
        "disagreement_samples",
        "saturation_samples",
        "yield_confirm_samples",
        "rename_samples",
    ):
        v = getattr(cfg, name)
        if isinstance(v, bool) or int(v) != v or int(v) < 0:
            raise InputError(f"controller {name}: must be an integer >= 0, got {v!r}")
        object.__setattr__(cfg, name, int(v))


def _check_ranges(cfg: ControllerConfig) -> None:
    for name in ("stuck_tolerance", "encoder_tolerance", "disagreement_tension"):
        _set_float(cfg, name, lambda v: math.isfinite(v) and v >= 0, ">= 0")
    if cfg.tension_range is not None:
        lo, hi = (float(v) for v in cfg.tension_range)
        if not (lo < hi) or math.isnan(lo) or math.isnan(hi):
            raise InputError(
                f"controller tension_range: expected (low, high) with low < high [N], "
                f"got {cfg.tension_range!r}"
            )
        object.__setattr__(cfg, "tension_range", (lo, hi))
    for name in ("detector_es", "f_adm", "torque_limit"):
        v = getattr(cfg, name)
        if v is not None and (not math.isfinite(float(v)) or float(v) <= 0):
            raise InputError(f"controller {name}: must be > 0, got {v!r}")
