"""Closed-loop plant simulator: rigid platform, elastic cables, winches, sensors, a hand.

The plant the controller (:mod:`cdpr_ws.control`) is tested against; theory, checks and
defaults in docs/simulation.md.

Model:
    * platform: a 6-DoF rigid body (paper Eq. 14) under gravity and the cable forces,
      Newton-Euler about its centre of mass, orientation as a rotation matrix;
    * cables: massless, elastic, tension ``T = ES (eps + eta eps')``, strain
      ``eps = (L + l_d - L0) / L0`` of the path length L from the exit point A to the
      anchor B (A -> I -> B around a hand at I), the drum-to-exit length l_d and the
      unstretched length L0 = L_zero - r_d q of :class:`cdpr_ws.drive.WinchModel`;
      T = 0 when slack (a cable pushes nothing); ``eta`` is a Kelvin-Voigt damping time;
    * winches (Eq. 15): I_m q'' + f_s sgn(q') + f_v q' + r_d T = Gamma, with the brake as
      extra Coulomb friction;
    * tension sensors at the platform anchors, sampled once per control period, with
      Gaussian noise (default std 2/3 N: the paper's +/-2 N band at 3 sigma);
    * a hand pressing cable k at the fraction x of its length, either with a prescribed
      force magnitude (the contact point I = A + x (B - A) + delta n is solved so that
      |T (u_IA + u_IB)| = f), at a prescribed displacement (I fixed in space), or as an
      obstacle: a hand of stiffness k (ISO/TS 15066's 75 N/mm by default) backed by a
      fixed surface, which the moving cable presses into (its face gives way by c along
      -n, with -F_hand . n = k c): the force is then an outcome of the robot's motion. The
      contact is frictionless, as in :func:`cdpr_ws.collision.delta_tau_exact`: the force
      on the hand is ``T (u_IA + u_IB)``. Its magnitude is recorded at every inner step.

Integration: semi-implicit (symplectic) Euler at ``dt / substeps`` (default 0.25 ms),
the rotation by the exponential map, Coulomb friction and the brake implicitly (Moreau's
time stepping: a drum sticks exactly). One control period (all substeps) is one
compiled CasADi call.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .control import Controller
from .drive import DEFAULT_DRUM_TO_EXIT, WinchModel
from .errors import InputError, UnknownNameError
from .model import _pulley_args, compile_or_keep, pulley_geometry, rotation_matrix
from .robot import Robot

__all__ = [
    "CONTACT_MODES",
    "HAND_STIFFNESS",
    "MISMATCH_PRESETS",
    "Contact",
    "HalfSine",
    "HandAt",
    "HandTrapezoid",
    "Plant",
    "PlantConfig",
    "Ramp",
    "SensorFault",
    "SimResult",
    "mismatch_preset",
    "rpy_from_matrix",
    "simulate",
]

CONTACT_MODES = ("force", "displacement", "obstacle")
_CONTACT_CODE = {"force": 1.0, "displacement": 2.0, "obstacle": 3.0}
HAND_STIFFNESS = 75.0e3
"""Stiffness of a hand pressed against a fixed surface [N/m]: ISO/TS 15066 (2016),
Table A.2, effective spring constant of the body region "hands and fingers", 75 N/mm
(docs/simulation.md#obstacle)."""
SENSOR_FAULTS = ("nan", "inf", "missing", "stuck", "dither", "offset", "gain", "encoder")
_MODE_CODE = {"nominal": 0, "release": 1, "stop": 2}


def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) [rad] of R = Rz(yaw) Ry(pitch) Rx(roll) (cdpr_ws.model)."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


# ------------------------------------------------------------------------- profiles
def _duration(value: Any, name: str, *, allow_zero: bool = False, allow_inf: bool = False):
    v = float(value)
    if math.isnan(v) or v < 0 or (v == 0 and not allow_zero) or (math.isinf(v) and not allow_inf):
        raise InputError(f"{name}: invalid duration {value!r} [s]")
    return v


@dataclass(frozen=True)
class HalfSine:
    """A brief impact: peak sin(pi (t - t0) / duration) on [t0, t0 + duration], else 0.

    Attributes:
        peak: peak value ([N] for a force contact, [m] for a displacement).
        duration: [s].
        t0: start [s].
    """

    peak: float
    duration: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _duration(self.duration, "duration"))
        if not math.isfinite(self.peak) or self.peak < 0:
            raise InputError(f"peak must be a finite value >= 0, got {self.peak!r}")

    @property
    def end(self) -> float:
        """When the profile is back to 0 for good [s]."""
        return self.t0 + self.duration

    def __call__(self, t: float) -> float:
        u = (t - self.t0) / self.duration
        if u <= 0.0 or u >= 1.0:
            return 0.0
        return self.peak * math.sin(math.pi * u)


@dataclass(frozen=True)
class Ramp:
    """A slow crushing: rate (t - t0) from t0, capped at ``peak``, held until t0 + ``hold``
    after reaching it (inf: forever), then 0.

    Attributes:
        rate: [N/s] or [m/s]; peak: cap; t0: start [s]; hold: time at the cap [s].
    """

    rate: float
    peak: float
    t0: float = 0.0
    hold: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise InputError(f"rate must be > 0, got {self.rate!r}")
        if not (math.isfinite(self.peak) and self.peak > 0):
            raise InputError(f"peak must be > 0, got {self.peak!r}")
        _duration(self.hold, "hold", allow_zero=True, allow_inf=True)

    @property
    def end(self) -> float:
        """[s]"""
        return self.t0 + self.peak / self.rate + self.hold

    def __call__(self, t: float) -> float:
        if t <= self.t0 or t >= self.end:
            return 0.0
        return min(self.rate * (t - self.t0), self.peak)


@dataclass(frozen=True)
class HandTrapezoid:
    """A hand's press profile: rise to ``peak`` over ``rise`` (smootherstep), hold
    ``hold`` (inf: forever), fall back to 0 over ``fall``. For a hand that presses and
    stays (the calibration's presses). Not the release profile s(t)
    (:func:`cdpr_ws.release.trapezoid`).

    Attributes:
        peak: plateau value; t0: start [s]; rise, hold, fall: [s].
    """

    peak: float
    t0: float = 0.0
    rise: float = 0.2
    hold: float = math.inf
    fall: float = 0.2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.peak) and self.peak >= 0):
            raise InputError(f"peak must be >= 0, got {self.peak!r}")
        _duration(self.rise, "rise")
        _duration(self.hold, "hold", allow_zero=True, allow_inf=True)
        _duration(self.fall, "fall")

    @property
    def end(self) -> float:
        """[s]"""
        return self.t0 + self.rise + self.hold + self.fall

    def __call__(self, t: float) -> float:
        u = t - self.t0
        if u <= 0.0:
            return 0.0
        if u < self.rise:
            v = u / self.rise
        elif u <= self.rise + self.hold:
            return self.peak
        else:
            v = 1.0 - (u - self.rise - self.hold) / self.fall
            if v <= 0.0:
                return 0.0
        return self.peak * v * v * v * (v * (6.0 * v - 15.0) + 10.0)


@dataclass(frozen=True)
class HandAt:
    """A hand that is simply there: ``offset`` from ``t0`` for ``duration`` (inf:
    until it withdraws), else 0. The profile of an obstacle contact (the hand's face,
    ``offset`` [m] along the contact direction from where the cable was at t0: 0 is a
    hand placed against the cable, in its path).

    Attributes:
        offset: [m]; t0: start [s]; duration: [s].
    """

    offset: float = 0.0
    t0: float = 0.0
    duration: float = math.inf

    def __post_init__(self) -> None:
        if not math.isfinite(self.offset):
            raise InputError(f"offset must be finite, got {self.offset!r}")
        _duration(self.duration, "duration", allow_inf=True)

    @property
    def end(self) -> float:
        """[s]"""
        return self.t0 + self.duration

    def __call__(self, t: float) -> float:
        return self.offset if self.t0 < t < self.end else 0.0


@dataclass(frozen=True, eq=False)
class Contact:
    """A hand pressing cable ``cable`` (1..m) at the fraction ``x`` of its length from the
    exit point A (0) to the platform anchor B (1).

    Attributes:
        cable: cable number 1..m.
        x: contact fraction, in (0, 1).
        profile: value against time: force magnitude [N] (``mode="force"``), the hand's
            displacement from the cable's straight line at contact start [m]
            (``"displacement"``) or the position of the obstacle hand's face along the
            direction from there [m] (``"obstacle"``, e.g. :class:`HandAt`); a callable
            with an ``end`` time [s] and ``t0``.
        mode: ``"force"``, ``"displacement"`` or ``"obstacle"`` (a hand of ``stiffness``
            backed by a fixed surface: the cable moving into it crushes it).
        direction: push direction (3,), made normal to the cable; None: horizontal,
            normal to the cable (for ``"obstacle"``: against the cable's motion at t0, the
            hand placed in its path; horizontal if the cable is at rest).
        stiffness: the obstacle hand's stiffness [N/m] (:data:`HAND_STIFFNESS`).
        withdraw_after_release: the hand withdraws this long [s] after the controller has
            fully released this cable (s(t) = 1), over ``withdraw_time``; None: never
            (the profile alone decides).
        withdraw_time: duration of the withdrawal [s].
    """

    cable: int
    x: float
    profile: Any
    mode: str = "force"
    direction: Any = None
    withdraw_after_release: float | None = None
    withdraw_time: float = 0.2
    stiffness: float = HAND_STIFFNESS

    def __post_init__(self) -> None:
        if self.mode not in CONTACT_MODES:
            raise UnknownNameError("contact mode", str(self.mode), CONTACT_MODES)
        k = float(self.stiffness)
        if not (math.isfinite(k) and k > 0):
            raise InputError(f"contact stiffness: must be > 0 [N/m], got {self.stiffness!r}")
        if isinstance(self.cable, bool) or int(self.cable) != self.cable or self.cable < 1:
            raise InputError(f"contact cable: expected a cable number >= 1, got {self.cable!r}")
        if not 0.0 < float(self.x) < 1.0:
            raise InputError(f"contact x: must be in (0, 1), got {self.x!r}")
        if self.direction is not None:
            d = np.asarray(self.direction, dtype=float).reshape(-1)
            if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
                raise InputError(f"contact direction: expected a non-zero 3-vector, got {d}")
            object.__setattr__(self, "direction", d / np.linalg.norm(d))

    @property
    def t0(self) -> float:
        """Contact start [s]."""
        return float(getattr(self.profile, "t0", 0.0))

    @property
    def end(self) -> float:
        """Contact end [s]."""
        return float(getattr(self.profile, "end", math.inf))


@dataclass(frozen=True)
class SensorFault:
    """A sensor fault injected by the simulator.

    Attributes:
        kind: of the tension sensor: ``"nan"``, ``"inf"`` (cable's value), ``"missing"``
            (the whole sample is None), ``"stuck"`` (cable's value frozen at its value at
            t_start), ``"dither"`` (frozen, plus a uniform dither of +/- ``value`` [N]),
            ``"offset"`` (+ ``value`` [N]), ``"gain"`` (times ``value``: -1 is a sign
            flip); of the drum encoder: ``"encoder"`` (the measured angle jumps by
            ``value`` [rad] at t_start).
        cable: cable number 1..m (ignored for "missing").
        t_start, t_end: active on [t_start, t_end) [s].
        value: the fault's size (see ``kind``).
    """

    kind: str
    cable: int = 1
    t_start: float = 0.0
    t_end: float = math.inf
    value: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_FAULTS:
            raise UnknownNameError("sensor fault", str(self.kind), SENSOR_FAULTS)
        if not math.isfinite(float(self.value)):
            raise InputError(f"sensor fault value: must be finite, got {self.value!r}")


# -------------------------------------------------------------------------- plant
@dataclass(frozen=True, eq=False)
class PlantConfig:
    """Plant parameters (ASSUMPTIONs documented in docs/simulation.md).

    Attributes:
        dt: control period [s] (one compiled call advances the plant by dt).
        substeps: inner steps per period (h = dt / substeps).
        es_axial: cable ES [N]; None: robot.cable.es_axial.
        es_scale: multiplies ES (a model error against the controller's ES).
        drum_to_exit: l_d [m] (DEFAULT_DRUM_TO_EXIT).
        cable_damping: Kelvin-Voigt time constant eta [s] (T = ES (eps + eta eps')).
        friction_scale: multiplies the robot's f_s and f_v (friction model error).
        motor_inertia_scale: multiplies I_m.
        mass_scale: multiplies the platform mass and inertia (payload error).
        brake_torque: Coulomb torque of an engaged brake [N m].
        sensor_noise: std of the tension-sensor noise [N].
        sensor_bias: constant sensor offset [N]: one value, or one per cable.
        newton_iterations: Newton steps of the force-contact solve per inner step.
        platform_fixed: hold the platform still (tests of the cable model).
        codegen: compile the plant to C.

    The plant-model mismatch (docs/simulation.md#mismatch; all neutral by default, and
    then the plant is the one before these fields existed, bit for bit):

    Attributes:
        com_offset: error of the platform's centre of mass [m] (3,), platform frame.
        es_scales: per-cable multipliers of ES (m,) (on top of ``es_scale``); None: 1.
        es_spread: per-cable ES multiplier drawn per run, uniform in [1 - s, 1 + s].
        length_errors: per-cable error of the unstretched length L_zero [m] (m,)
            (a winch zero off by r_d dq); None: 0.
        length_spread: per-cable L_zero error drawn per run, uniform in ``[-s, s]`` [m].
        drum_radius_scale: multiplies the drums' radius r_d.
        sensor_bias_spread: per-cable sensor bias drawn per run, uniform in ``[-s, s]``
            [N], added to ``sensor_bias``.
        sensor_gain: multiplies the true tension in the sensor [-]: one value or (m,).
        sensor_delay: the sensor sample of period k is the tension of period k - delay
            [samples].
        sensor_quantum: the sensor's resolution [N] (0: none): samples are rounded to
            multiples of it, after the noise.
        encoder_resolution: the drum encoders' resolution [rad] (0: none).
        amplifier_lag: time constant of a first-order lag between the commanded and the
            applied motor torque [s] (0: none), updated once per period.

    The per-run draws come from the run's seed (:func:`simulate`), apart from the
    noise's stream; :func:`mismatch_preset` gives the documented presets.
    """

    dt: float = 1e-3
    substeps: int = 4
    es_axial: float | None = None
    es_scale: float = 1.0
    drum_to_exit: float = DEFAULT_DRUM_TO_EXIT
    cable_damping: float = 0.005
    friction_scale: float = 1.0
    motor_inertia_scale: float = 1.0
    mass_scale: float = 1.0
    brake_torque: float = 20.0
    sensor_noise: float = 2.0 / 3.0
    sensor_bias: Any = 0.0
    newton_iterations: int = 6
    platform_fixed: bool = False
    codegen: bool = True
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    es_scales: tuple[float, ...] | None = None
    es_spread: float = 0.0
    length_errors: tuple[float, ...] | None = None
    length_spread: float = 0.0
    drum_radius_scale: float = 1.0
    sensor_bias_spread: float = 0.0
    sensor_gain: Any = 1.0
    sensor_delay: int = 0
    sensor_quantum: float = 0.0
    encoder_resolution: float = 0.0
    amplifier_lag: float = 0.0

    def __post_init__(self) -> None:
        for name in ("dt", "es_scale", "motor_inertia_scale", "mass_scale", "drum_radius_scale"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v <= 0:
                raise InputError(f"plant {name}: must be > 0, got {getattr(self, name)!r}")
        for name in (
            "drum_to_exit",
            "cable_damping",
            "friction_scale",
            "brake_torque",
            "sensor_noise",
            "length_spread",
            "sensor_bias_spread",
            "sensor_quantum",
            "encoder_resolution",
            "amplifier_lag",
        ):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise InputError(f"plant {name}: must be >= 0, got {getattr(self, name)!r}")
        if int(self.substeps) < 1 or int(self.newton_iterations) < 1:
            raise InputError("plant substeps and newton_iterations must be >= 1")
        if self.es_axial is not None and not float(self.es_axial) > 0:
            raise InputError(f"plant es_axial: must be > 0, got {self.es_axial!r}")
        v = float(self.es_spread)
        if not (math.isfinite(v) and 0.0 <= v < 1.0):
            raise InputError(f"plant es_spread: must be in [0, 1), got {self.es_spread!r}")
        d = self.sensor_delay
        if isinstance(d, bool) or int(d) != d or int(d) < 0:
            raise InputError(f"plant sensor_delay: must be an integer >= 0 [samples], got {d!r}")
        object.__setattr__(self, "sensor_delay", int(d))
        com = tuple(float(v) for v in np.asarray(self.com_offset, dtype=float).reshape(-1))
        if len(com) != 3 or not all(math.isfinite(v) for v in com):
            raise InputError(f"plant com_offset: expected 3 finite values [m], got {com!r}")
        object.__setattr__(self, "com_offset", com)
        for name, positive in (
            ("es_scales", True),
            ("length_errors", False),
            ("sensor_bias", False),
            ("sensor_gain", False),
        ):
            v = getattr(self, name)
            if v is None:
                continue
            arr = np.asarray(v, dtype=float)
            if arr.ndim > 1 or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
                kind = "> 0" if positive else "finite"
                raise InputError(f"plant {name}: expected {kind} values, got {v!r}")
            object.__setattr__(self, name, float(arr) if arr.ndim == 0 else tuple(arr.tolist()))

    @property
    def h(self) -> float:
        """Inner step [s]."""
        return self.dt / self.substeps


def _skew(v):
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0)
    )


def _expm_so3(phi):
    """exp(skew(phi)) by Rodrigues' formula, safe at phi = 0."""
    th2 = ca.dot(phi, phi)
    th = ca.sqrt(th2)
    small = th2 < 1e-12
    a = ca.if_else(small, 1.0 - th2 / 6.0, ca.sin(th) / ca.if_else(small, 1.0, th))
    b = ca.if_else(small, 0.5 - th2 / 24.0, (1.0 - ca.cos(th)) / ca.if_else(small, 1.0, th2))
    k = _skew(phi)
    return ca.DM.eye(3) + a * k + b * (k @ k)


class Plant:
    """The compiled plant of one robot (module docstring).

    State vector (n_state = 18 + 3 m): centre of mass p_c (3) [m], its velocity (3)
    [m/s], rotation matrix R row-major (9), angular velocity in the base frame (3)
    [rad/s], drum angles q (m) [rad], rates (m) [rad/s], and the force-contact
    deflections delta (m) [m] (the Newton warm start).

    Args:
        robot: the robot (needs a [drive] table).
        winch: the drums' zero (L_zero) and radii; default WinchModel.from_robot; the
            plant uses its own ES and l_d from ``config``.
        config: :class:`PlantConfig`.

    Attributes:
        codegen_used: the plant's period and sensing functions are compiled C; False:
            interpreted CasADi, because ``config.codegen`` is off or because
            compilation failed (then with a :class:`cdpr_ws.model.CodegenWarning`).
    """

    def __init__(
        self, robot: Robot, winch: WinchModel | None = None, config: PlantConfig | None = None
    ) -> None:
        self.robot = robot
        self.config = cfg = PlantConfig() if config is None else config
        drive = robot.drive
        if drive is None:
            raise InputError(f"robot {robot.name!r} has no [drive] table: cannot simulate it")
        self.m = m = robot.m
        base = (
            WinchModel.from_robot(robot, drum_to_exit=cfg.drum_to_exit) if winch is None else winch
        )
        es = (robot.cable.es_axial if cfg.es_axial is None else float(cfg.es_axial)) * cfg.es_scale
        # the plant's own stiffness and drum-to-exit length, the controller's zero (with
        # the mismatch fields: per-cable ES and zero errors, the drum radius error)
        length_zero = base.length_zero - base.drum_to_exit + cfg.drum_to_exit
        if cfg.length_errors is not None:
            length_zero = length_zero + _per_cable(cfg.length_errors, m, "length_errors")
        rd = base.drum_radius
        if cfg.drum_radius_scale != 1.0:
            rd = rd * cfg.drum_radius_scale
        self.winch = WinchModel(
            drum_radius=rd,
            drum_to_exit=np.full(m, cfg.drum_to_exit),
            es=es,
            length_zero=length_zero,
        )
        self.es_cables = np.full(m, es)
        """The cables' ES [N] (m,) (``es_scales`` applied; a run may draw its own)."""
        if cfg.es_scales is not None:
            self.es_cables = es * _per_cable(cfg.es_scales, m, "es_scales")
        self.com = robot.com + np.asarray(cfg.com_offset, dtype=float)
        """The plant's centre of mass in the platform frame [m] (the model's + com_offset)."""
        self.mass = robot.mass * cfg.mass_scale
        self.inertia = robot.inertia * cfg.mass_scale
        self.motor_inertia = np.asarray(drive.motor_inertia) * cfg.motor_inertia_scale
        self.coulomb = np.asarray(drive.coulomb_friction) * cfg.friction_scale
        self.viscous = np.asarray(drive.viscous_friction) * cfg.friction_scale
        self.n_state = 18 + 3 * m
        self._build()

    # ------------------------------------------------------------------ symbolic
    def _cable_function(self) -> ca.Function:
        """One cable: tension, hand force and the force on the platform (mapped over m).

        The force-contact Newton solve is a conditional branch: only the cables with a
        force contact pay for it.
        """
        cfg = self.config
        eta = cfg.cable_damping
        sym = ca.SX.sym
        A, bc, pc, vc, w, n, p0 = (sym(s, 3) for s in ("A", "bc", "pc", "vc", "w", "n", "p0"))
        Rv = sym("R", 9)
        Lz, rd, ld, q, qd, dprev, mode, xf, val, es, kh = (
            sym(s) for s in ("Lz", "rd", "ld", "q", "qd", "dprev", "mode", "x", "val", "es", "kh")
        )
        ins = [A, bc, Lz, rd, ld, pc, vc, Rv, w, q, qd, dprev, mode, xf, n, p0, val, es, kh]
        R = ca.reshape(Rv, 3, 3).T
        rb = R @ bc
        B = pc + rb
        Bd = vc + ca.cross(w, rb)
        d = B - A
        length = ca.norm_2(d)
        e = d / length
        L0 = Lz - rd * q
        feed = rd * qd  # -dL0/dt

        def path(point):
            ra = point - A
            rbv = B - point
            la = ca.norm_2(ra)
            lb = ca.norm_2(rbv)
            e1 = ra / la
            e2 = rbv / lb
            eps = (la + lb + ld - L0) / L0
            eps_dot = (ca.dot(e2, Bd) + feed) / L0
            T = ca.if_else(eps > 0, ca.fmax(es * (eps + eta * eps_dot), 0.0), 0.0)
            return T, T * (e2 - e1), e2

        n_o = n - ca.dot(n, e) * e
        n_o = n_o / ca.sqrt(ca.dot(n_o, n_o) + 1e-300)
        px = A + xf * d
        # --- the force contact: Newton on the deflection, |T (u_IA + u_IB)| = val
        dl = sym("dl")
        _T_d, F_d, _ = path(px + dl * n_o)
        g = ca.sqrt(ca.dot(F_d, F_d) + 1e-300) - val
        dg = ca.jacobian(g, dl)
        T0 = es * ca.fmax((length + ld - L0) / L0, 0.0)
        k_geo = 1.0 / (xf * length) + 1.0 / ((1.0 - xf) * length)
        d_max = 0.5 * length
        d_lin = ca.fmin(val / (ca.fmax(T0, 1.0) * k_geo), d_max)
        delta = ca.if_else(dprev > 0, dprev, d_lin)
        for _ in range(int(cfg.newton_iterations)):
            gi = ca.substitute(g, dl, delta)
            dgi = ca.substitute(dg, dl, delta)
            step = ca.if_else(dgi > 1e-9, gi / ca.fmax(dgi, 1e-9), -0.01 * length)
            delta = ca.fmin(ca.fmax(delta - step, 1e-12), d_max)
        resid = ca.substitute(g, dl, delta)
        f_newton = ca.Function("cdpr_plant_newton", ins, [delta, resid])
        f_none = ca.Function("cdpr_plant_nonewton", ins, [ca.SX(0.0), ca.SX(0.0)])
        # --- the obstacle: the hand's face at P_s = p0 + val n, past the cable's straight
        # line by sd (the penetration), gives way by its compression c in [0, sd] along -n:
        # the contact point is I = P_s - c n, and the hand's spring balances the cable's
        # push on it, -F_hand(I) . n = kh c (Newton from the rigid hand, c = 0)
        point_d = p0 + val * n
        rel = point_d - A
        proj = ca.dot(rel, e)
        sd = ca.dot(rel - proj * e, n)
        inside = ca.logic_and(sd > 0, ca.logic_and(proj > 0, proj < length))
        cl = sym("cl")
        _T_c, F_c, _ = path(point_d - cl * n)
        g_o = -ca.dot(F_c, n) - kh * cl
        dg_o = ca.jacobian(g_o, cl)
        comp = ca.fmin(ca.fmax(dprev, 0.0), sd)
        for _ in range(int(cfg.newton_iterations)):
            gi = ca.substitute(g_o, cl, comp)
            dgi = ca.substitute(dg_o, cl, comp)
            comp = ca.fmin(ca.fmax(comp - gi / ca.fmin(dgi, -1e-9), 0.0), sd)
        f_obstacle = ca.Function("cdpr_plant_obstacle", ins, [comp, ca.substitute(g_o, cl, comp)])
        f_solve = ca.Function.conditional("cdpr_plant_contact", [f_none, f_newton], f_obstacle)
        # --- the cable path and forces at a given force-contact deflection or compression
        delta_in = sym("delta")
        active_f = ca.logic_and(mode == 1, val > 0)
        active_d = ca.logic_and(mode == 2, inside)
        active_o = ca.logic_and(ca.logic_and(mode == 3, kh > 0), inside)
        point = ca.if_else(
            active_f,
            px + delta_in * n_o,
            ca.if_else(
                active_o,
                point_d - delta_in * n,
                ca.if_else(active_d, point_d, A + 0.5 * d),
            ),
        )
        T, F_hand, e2 = path(point)
        touching = ca.logic_or(ca.logic_or(active_f, active_d), active_o)
        F_hand = ca.if_else(touching, F_hand, ca.DM.zeros(3))
        F_B = -T * e2
        solved = ca.logic_or(active_f, active_o)
        f_finish = ca.Function(
            "cdpr_plant_forces",
            [*ins, delta_in],
            [
                T,
                F_hand,
                ca.if_else(solved, delta_in, 0.0),
                F_B,
                ca.cross(rb, F_B),
                active_f + 2 * active_o,
            ],
        )
        # --- assembled in MX: a Newton branch only where a force or obstacle contact is
        # active (0: none, 1: force, 2: obstacle)
        mx_ins = [ca.MX.sym(f"i{j}", v.sparsity()) for j, v in enumerate(ins)]
        flag = f_finish(*mx_ins, 0.0)[5]
        delta_mx, resid_mx = f_solve(flag, *mx_ins)
        T_m, F_m, d_m, FB_m, MB_m, _ = f_finish(*mx_ins, delta_mx)
        return ca.Function("cdpr_plant_cable", mx_ins, [T_m, F_m, d_m, FB_m, MB_m, resid_mx])

    def _build(self) -> None:
        cfg = self.config
        m = self.m
        h = cfg.h
        robot = self.robot
        cable = self._cable_function().map(m)
        MX = ca.MX
        s = MX.sym("s", self.n_state)
        G = MX.sym("G", m)
        brake = MX.sym("brake", m)
        mode = MX.sym("mode", m)
        xf = MX.sym("x", m)
        nn = MX.sym("n", 3, m)
        p0 = MX.sym("p0", 3, m)
        v0 = MX.sym("v0", m)
        v1 = MX.sym("v1", m)
        val = MX.sym("val", m)
        A = ca.DM(robot.a.T)
        bc = ca.DM((robot.b - self.com[None, :]).T)
        # per-cable ES and L_zero are inputs: a run may draw its own without a rebuild
        es_in = MX.sym("es", m)
        Lz = MX.sym("Lz", m)
        kh = MX.sym("kh", m)  # the obstacle hands' stiffness [N/m]
        rd = ca.DM(self.winch.drum_radius)
        ld = ca.DM(self.winch.drum_to_exit).T
        im = ca.DM(self.motor_inertia)
        fs = ca.DM(self.coulomb)
        fv = ca.DM(self.viscous)
        ib = ca.DM(self.inertia)
        ib_inv = ca.DM(np.linalg.inv(self.inertia))
        g_vec = ca.DM([0.0, 0.0, -self.mass * robot.gravity])

        def unpack(st):
            pc, vc, Rv, w = st[0:3], st[3:6], st[6:15], st[15:18]
            q, qd, dl = st[18 : 18 + m], st[18 + m : 18 + 2 * m], st[18 + 2 * m : 18 + 3 * m]
            return pc, vc, Rv, w, q, qd, dl

        pulleys = _pulley_args(robot)

        def exits(pc, Rv):
            """Where the free segments start (3 x m) and the drum-to-exit lengths plus
            the arcs wrapped on the pulleys (1 x m), docs/workspace.md#pulleys."""
            if pulleys is None:
                return A, ld
            radius, k, e_ref = pulleys
            R = ca.reshape(Rv, 3, 3).T
            cols, arcs = [], []
            for i in range(m):
                if radius[i] > 0:
                    c, _, _, beta, _ = pulley_geometry(
                        A[:, i], k[:, i], e_ref[:, i], float(radius[i]), pc + R @ bc[:, i]
                    )
                    cols.append(c)
                    arcs.append(float(radius[i]) * beta)
                else:
                    cols.append(A[:, i])
                    arcs.append(MX(0.0))
            return ca.horzcat(*cols), ld + ca.horzcat(*arcs)

        def cables(st, value):
            pc, vc, Rv, w, q, qd, dl = unpack(st)
            A_free, ld_free = exits(pc, Rv)
            T, F_h, dnew, F_B, M_B, res = cable(
                A_free,
                bc,
                Lz.T,
                rd.T,
                ld_free,
                pc,
                vc,
                Rv,
                w,
                q.T,
                qd.T,
                dl.T,
                mode.T,
                xf.T,
                nn,
                p0,
                value.T,
                es_in.T,
                kh.T,
            )
            return T.T, F_h, dnew.T, F_B, M_B, res.T

        def substep(st, value):
            pc, vc, Rv, w, q, qd, _ = unpack(st)
            T, F_h, dnew, F_B, M_B, res = cables(st, value)
            R = ca.reshape(Rv, 3, 3).T
            if cfg.platform_fixed:
                pc_n, vc_n, R_n, w_n = pc, vc, R, w
            else:
                F = ca.sum2(F_B) + g_vec
                M = ca.sum2(M_B)
                iw = R @ ib @ R.T
                wd = (R @ ib_inv @ R.T) @ (M - ca.cross(w, iw @ w))
                vc_n = vc + (h / self.mass) * F
                pc_n = pc + h * vc_n
                w_n = w + h * wd
                R_n = _expm_so3(h * w_n) @ R
            v_free = qd + (h / im) * (G - rd * T)
            thr = (h / im) * (fs + brake * cfg.brake_torque)
            v_new = ca.sign(v_free) * ca.fmax(ca.fabs(v_free) - thr, 0.0) / (1.0 + h * fv / im)
            q_n = q + h * v_new
            Rv_n = ca.reshape(R_n.T, 9, 1)
            st_n = ca.vertcat(pc_n, vc_n, Rv_n, w_n, q_n, v_new, dnew)
            f_mag = ca.sqrt(ca.sum1(F_h * F_h)).T
            return st_n, f_mag, res

        sub_in = [s, G, brake, mode, xf, nn, p0, val, es_in, Lz, kh]
        sub_out = substep(s, val)
        f_sub = ca.Function("cdpr_plant_substep", sub_in, list(sub_out))
        # one control period
        st = s
        f_max = MX.zeros(m)
        r_max = MX.zeros(m)
        n_sub = int(cfg.substeps)
        for j in range(n_sub):
            value = v0 + ((j + 1.0) / n_sub) * (v1 - v0)
            st, f_mag, res = f_sub(st, G, brake, mode, xf, nn, p0, value, es_in, Lz, kh)
            f_max = ca.fmax(f_max, f_mag)
            r_max = ca.fmax(r_max, ca.fabs(res))
        # re-orthonormalise R (one Newton step of the polar decomposition)
        R = ca.reshape(st[6:15], 3, 3).T
        R = 0.5 * R @ (3.0 * ca.DM.eye(3) - R.T @ R)
        st = ca.vertcat(st[0:6], ca.reshape(R.T, 9, 1), st[15:])
        T_end, F_end, d_end, _, _, _ = cables(st, v1)
        st = ca.vertcat(st[: 18 + 2 * m], d_end)
        f_end = ca.sqrt(ca.sum1(F_end * F_end)).T
        period_in = [s, G, brake, mode, xf, nn, p0, v0, v1, es_in, Lz, kh]
        f_period = ca.Function("cdpr_plant_period", period_in, [st, T_end, f_max, f_end, r_max])
        # sensing and statics at a state
        T_s, F_hs, d_s, F_Bs, M_Bs, res_s = cables(s, val)
        wrench = ca.vertcat(ca.sum2(F_Bs) + g_vec, ca.sum2(M_Bs))
        f_sense = ca.Function(
            "cdpr_plant_sense",
            [s, mode, xf, nn, p0, val, es_in, Lz, kh],
            [T_s, ca.sqrt(ca.sum1(F_hs * F_hs)).T, F_hs, wrench, d_s, res_s],
        )
        A_s, ld_s = exits(s[0:3], s[6:15])
        self._f_exits = ca.Function("cdpr_plant_exits", [s], [A_s.T, (ld_s - ld).T])
        funs = [f_period, f_sense]
        self.codegen_used = False
        if cfg.codegen:
            funs, self.codegen_used = compile_or_keep(funs, "plant")
        self.f_period, self.f_sense = funs
        # buffers for the period call
        buf, self._trigger = self.f_period.buffer()
        self._in = [
            np.zeros(self.n_state),
            np.zeros(m),
            np.zeros(m),
            np.zeros(m),
            np.full(m, 0.5),
            np.zeros((m, 3)),
            np.zeros((m, 3)),
            np.zeros(m),
            np.zeros(m),
            self.es_cables.copy(),
            np.array(self.winch.length_zero, dtype=float),
            np.zeros(m),
        ]
        self._out = [np.zeros(self.n_state), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m)]
        for i, v in enumerate(self._in):
            buf.set_arg(i, memoryview(v))
        for i, v in enumerate(self._out):
            buf.set_res(i, memoryview(v))
        self._buf = buf
        self._in[5][:, 0] = 1.0  # a valid direction where no contact is set

    # ------------------------------------------------------------------ run parameters
    def set_run_parameters(
        self, es_cables: np.ndarray | None = None, length_zero: np.ndarray | None = None
    ) -> None:
        """The per-run mismatch draws: the cables' ES [N] and L_zero [m] (m,) used by
        :meth:`advance`, :meth:`sense` and :meth:`energy` until the next call; None: the
        configured values (``es_cables``, ``winch.length_zero``)."""
        self._in[9][:] = self.es_cables if es_cables is None else es_cables
        self._in[10][:] = self.winch.length_zero if length_zero is None else length_zero

    def run_parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """(ES [N], L_zero [m]) of the cables now in use (copies)."""
        return self._in[9].copy(), self._in[10].copy()

    # ------------------------------------------------------------------ state
    def state(
        self,
        pose: np.ndarray,
        q: np.ndarray,
        twist: np.ndarray | None = None,
        q_dot: np.ndarray | None = None,
    ) -> np.ndarray:
        """A state vector from the platform pose [m, rad], drum angles [rad], and
        optionally the COM velocity and angular velocity (6,) [m/s, rad/s] and q_dot."""
        pose = np.asarray(pose, dtype=float)
        R = rotation_matrix(*pose[3:])
        s = np.zeros(self.n_state)
        m = self.m
        s[0:3] = pose[:3] + R @ self.com
        s[6:15] = R.reshape(-1)
        if twist is not None:
            s[3:6] = twist[:3]
            s[15:18] = twist[3:]
        s[18 : 18 + m] = q
        if q_dot is not None:
            s[18 + m : 18 + 2 * m] = q_dot
        return s

    def pose(self, state: np.ndarray) -> np.ndarray:
        """Platform pose (6,) [m, rad] of a state (origin P, roll-pitch-yaw)."""
        R = state[6:15].reshape(3, 3)
        out = np.empty(6)
        out[:3] = state[0:3] - R @ self.com
        out[3:] = rpy_from_matrix(R)
        return out

    def poses(self, states: np.ndarray) -> np.ndarray:
        """Platform poses (N, 6) [m, rad] of states (N, n_state) (vectorised :meth:`pose`)."""
        R = states[:, 6:15].reshape(-1, 3, 3)
        out = np.empty((states.shape[0], 6))
        out[:, :3] = states[:, 0:3] - R @ self.com
        out[:, 3] = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        out[:, 4] = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
        out[:, 5] = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        return out

    def drums(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q_dot) of a state [rad, rad/s] (copies)."""
        m = self.m
        return state[18 : 18 + m].copy(), state[18 + m : 18 + 2 * m].copy()

    def anchors(self, state: np.ndarray) -> np.ndarray:
        """Platform anchor points B_i in the base frame (m, 3) [m]."""
        R = state[6:15].reshape(3, 3)
        return state[0:3] + (self.robot.b - self.com) @ R.T

    def exit_points(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the cables leave their pulleys, C_i (m, 3) [m] (A_i without pulleys),
        and the arcs wrapped on the pulleys (m,) [m] (0 without), at a state."""
        if self.robot.pulleys is None:
            return np.array(self.robot.a, dtype=float), np.zeros(self.m)
        c, arc = self._f_exits(np.asarray(state, dtype=float))
        return np.array(c), np.array(arc).reshape(-1)

    def anchor_velocities(self, state: np.ndarray) -> np.ndarray:
        """Velocities of the platform anchor points B_i (m, 3) [m/s]."""
        R = state[6:15].reshape(3, 3)
        rb = (self.robot.b - self.com) @ R.T
        return state[3:6] + np.cross(state[15:18], rb)

    # ------------------------------------------------------------------ evaluation
    def advance(
        self,
        state: np.ndarray,
        torque: np.ndarray,
        brake: np.ndarray | float = 0.0,
        contact: dict[str, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Advance one control period with constant torques [N m].

        Args:
            state: (n_state,).
            torque: (m,) [N m].
            brake: (m,) or scalar, 1 where the brake is engaged.
            contact: contact arrays (see :meth:`contact_arrays`) or None.

        Returns:
            (state, tension at the end (m,) [N], max hand force over the inner steps (m,)
            [N], hand force at the end (m,) [N], max force-solve residual (m,) [N]).
            Fresh arrays.
        """
        i = self._in
        i[0][:] = state
        i[1][:] = torque
        i[2][:] = brake
        if contact is None:
            i[3][:] = 0.0
            i[7][:] = 0.0
            i[8][:] = 0.0
        else:
            i[3][:] = contact["mode"]
            i[4][:] = contact["x"]
            i[5][:] = contact["n"]
            i[6][:] = contact["p0"]
            i[7][:] = contact["v0"]
            i[8][:] = contact["v1"]
            kh = contact.get("k")
            i[11][:] = 0.0 if kh is None else kh
        self._trigger()
        return tuple(o.copy() for o in self._out)  # type: ignore[return-value]

    def contact_arrays(self) -> dict[str, np.ndarray]:
        """Fresh contact input arrays with no contact: mode (m,) 0 none / 1 force /
        2 displacement / 3 obstacle, x (m,), n (m, 3) unit directions, p0 (m, 3)
        displacement origins [m], v0, v1 (m,) values at the start and end of the period,
        k (m,) the obstacle hands' stiffness [N/m]."""
        m = self.m
        n = np.zeros((m, 3))
        n[:, 0] = 1.0
        return {
            "mode": np.zeros(m),
            "x": np.full(m, 0.5),
            "n": n,
            "p0": np.zeros((m, 3)),
            "v0": np.zeros(m),
            "v1": np.zeros(m),
            "k": np.zeros(m),
        }

    def sense(self, state: np.ndarray, contact: dict[str, np.ndarray] | None = None):
        """At a state: (T (m,) [N], hand force magnitudes (m,) [N], hand forces (m, 3)
        [N], net wrench on the platform (6,) [N, N m] about the COM, deflections (m,) [m],
        force-solve residuals (m,) [N])."""
        c = self.contact_arrays() if contact is None else contact
        es, lz = self._in[9], self._in[10]
        kh = c.get("k", np.zeros(self.m))
        out = self.f_sense(state, c["mode"], c["x"], c["n"].T, c["p0"].T, c["v1"], es, lz, kh)
        T, f, F, wrench, d, res = (np.asarray(o, dtype=float) for o in out)
        return (
            T.reshape(-1),
            f.reshape(-1),
            F.T.reshape(-1, 3),
            wrench.reshape(-1),
            d.reshape(-1),
            res.reshape(-1),
        )

    def equilibrium(
        self,
        q: np.ndarray,
        guess: np.ndarray,
        contact: dict[str, np.ndarray] | None = None,
        *,
        tol: float = 1e-9,
        max_iter: int = 50,
    ) -> np.ndarray:
        """The static pose (6,) [m, rad] of the platform for drum angles q [rad], by
        Newton's method on the net wrench (finite-difference Jacobian) from ``guess``.

        Raises:
            InputError: no equilibrium found (slack cables everywhere, diverged).
        """
        guess = np.asarray(guess, dtype=float)
        s = self.state(guess, q)
        R0 = s[6:15].reshape(3, 3).copy()
        c0 = s[0:3].copy()
        y = np.zeros(6)

        def make(yv: np.ndarray) -> np.ndarray:
            st = s.copy()
            R = _expm_np(yv[3:]) @ R0
            st[0:3] = c0 + yv[:3]
            st[6:15] = R.reshape(-1)
            return st

        m = self.m
        warm = np.zeros(m)

        def wrench(yv: np.ndarray) -> np.ndarray:
            st = make(yv)
            st[18 + 2 * m :] = warm
            for _ in range(20):  # converge the force-contact deflections
                out = self.sense(st, contact)
                if np.max(np.abs(out[4] - st[18 + 2 * m :])) <= 1e-14:
                    break
                st[18 + 2 * m :] = out[4]
            warm[:] = out[4]
            return out[3]

        r = wrench(y)
        scale = self.mass * self.robot.gravity
        for _ in range(max_iter):
            if np.max(np.abs(r)) <= tol * scale:
                break
            J = np.empty((6, 6))
            eps = 1e-7
            for j in range(6):
                dy = y.copy()
                dy[j] += eps
                J[:, j] = (wrench(dy) - r) / eps
            try:
                step = np.linalg.solve(J, -r)
            except np.linalg.LinAlgError as err:
                raise InputError("equilibrium: singular stiffness (slack cables?)") from err
            lim = 0.05
            big = np.max(np.abs(step))
            if big > lim:
                step *= lim / big
            # backtracking on |r|: the residual has kinks where a cable goes slack
            norm0 = float(np.linalg.norm(r))
            for _ in range(30):
                r_try = wrench(y + step)
                if float(np.linalg.norm(r_try)) < norm0:
                    break
                step *= 0.5
            y = y + step
            r = r_try
        else:
            raise InputError(
                f"equilibrium: no static pose found near {guess.tolist()} "
                f"(residual {np.max(np.abs(r)):.3g})"
            )
        return self.pose(make(y))

    def energy(self, state: np.ndarray) -> float:
        """Kinetic + gravitational + elastic energy [J] of the platform and cables,
        without contact (the drums' kinetic energy excluded; for brake-locked tests)."""
        m = self.m
        v = state[3:6]
        w = state[15:18]
        R = state[6:15].reshape(3, 3)
        iw = R @ self.inertia @ R.T
        kin = 0.5 * self.mass * float(v @ v) + 0.5 * float(w @ iw @ w)
        pot = self.mass * self.robot.gravity * float(state[2])
        B = self.anchors(state)
        exits, arcs = self.exit_points(state)
        lengths = np.linalg.norm(exits - B, axis=1) + arcs
        q = state[18 : 18 + m]
        es, lz = self.run_parameters()
        l0 = lz - self.winch.drum_radius * q
        stretch = np.maximum(lengths + self.winch.drum_to_exit - l0, 0.0)
        elastic = float(np.sum(0.5 * es * stretch**2 / l0))
        return kin + pot + elastic


def _per_cable(value: Any, m: int, name: str) -> np.ndarray:
    """A per-cable (m,) array from a number or a sequence of m numbers."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    if arr.shape != (m,):
        raise InputError(f"plant {name}: expected 1 or {m} values, got {arr.size}")
    return arr


def _expm_np(phi: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(phi))
    k = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if th < 1e-9:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + math.sin(th) / th * k + (1 - math.cos(th)) / th**2 * (k @ k)


# ---------------------------------------------------------------------- closed loop
@dataclass(eq=False)
class SimResult:
    """A closed-loop run, one row per control period.

    Attributes:
        t: (N,) controller clock [s].
        pose: (N, 6) platform pose [m, rad] at the start of the period.
        x_d: (N, 6) desired pose [m, rad].
        q: (N, m) drum angles [rad]; q_d: (N, m) desired angles [rad].
        tau: (N, m) true cable tensions at the sample instants [N].
        tau_measured: (N, m) sensor samples [N] (NaN where missing).
        tau_ff: (N, m) feed-forward tensions [N] (NaN in stop).
        t_max: (N, m) upper tension bounds the controller used [N].
        torque: (N, m) motor torques [N m].
        detected: (N, m) detector flags.
        mode: (N,) 0 nominal, 1 release, 2 stop.
        released: (N,) the cable being released, 1..m (0: none).
        s: (N,) release profile value.
        hand_force: (N, m) max force the plant applied to the hand over the period's inner
            steps [N] (every reported hand force comes from it).
        contacts: the contacts of the run.
        stop_time: first time in stop [s] (None: never); stop_reason, stop_fault.
        detection_time: first time any flag was raised [s] (None: never).
        wall_time: wall-clock time of the loop [s]; step_times: (N,) controller.step
            wall times [s].
        q_measured: (N, m) the drum angles the controller received [rad] (encoder
            resolution and faults).
        compiled: the plant and the controller both ran compiled C code
            (``Plant.codegen_used`` and ``Controller.codegen_used``); False: at least one
            ran interpreted CasADi, so wall and step times are not representative.
        config: a JSON-ready description (robot, seed, plant settings).
    """

    t: np.ndarray
    pose: np.ndarray
    x_d: np.ndarray
    q: np.ndarray
    q_d: np.ndarray
    tau: np.ndarray
    tau_measured: np.ndarray
    tau_ff: np.ndarray
    t_max: np.ndarray
    torque: np.ndarray
    detected: np.ndarray
    mode: np.ndarray
    released: np.ndarray
    s: np.ndarray
    hand_force: np.ndarray
    contacts: tuple
    stop_time: float | None
    stop_reason: str
    stop_fault: str
    detection_time: float | None
    wall_time: float
    step_times: np.ndarray
    compiled: bool = True
    config: dict[str, Any] = field(default_factory=dict)
    q_measured: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Simulated time [s]."""
        return float(self.t[-1] + (self.t[1] - self.t[0])) if self.t.size > 1 else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time [-]."""
        return self.duration / self.wall_time if self.wall_time > 0 else math.inf

    def pose_error(self) -> np.ndarray:
        """(N,) |p - p_d| position error [m]."""
        return np.linalg.norm(self.pose[:, :3] - self.x_d[:, :3], axis=1)


def _oncoming_direction(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The push direction of a hand placed in the path of the cable A -> B whose contact
    point moves at v [m/s]: against v's component normal to the cable (the cable moves
    into the hand); the horizontal normal if the cable is (nearly) at rest."""
    e = (b - a) / np.linalg.norm(b - a)
    v_n = v - np.dot(v, e) * e
    speed = float(np.linalg.norm(v_n))
    if speed < 1e-6:
        return _default_direction(a, b)
    return -v_n / speed


def _default_direction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal unit vector normal to the cable A -> B (x axis if the cable is vertical)."""
    e = (b - a) / np.linalg.norm(b - a)
    n = np.cross(e, [0.0, 0.0, 1.0])
    nn = np.linalg.norm(n)
    return n / nn if nn > 1e-9 else np.array([1.0, 0.0, 0.0])


def simulate(
    robot: Robot,
    controller: Controller,
    duration: float,
    *,
    plant: Plant | None = None,
    plant_config: PlantConfig | None = None,
    contacts: Sequence[Contact] = (),
    faults: Sequence[SensorFault] = (),
    seed: int = 0,
    t0: float = 0.0,
    stop_after: float | None = None,
    callback: Callable[[int, float], None] | None = None,
    until: Callable[[float, Any, np.ndarray], bool] | None = None,
    record_every: int = 1,
) -> SimResult:
    """Run the controller against the plant for ``duration`` seconds.

    The plant starts at rest in static equilibrium with the drums at the controller's
    initial angles (:meth:`Controller.initial_angles`). Every period: the sensors are
    sampled (:class:`_Sensors`), the controller steps, the hands are set for the period
    (:class:`_Hands`), the row is recorded (:class:`_Recording`) and the plant advances.

    Args:
        robot: the robot.
        controller: a :class:`cdpr_ws.control.Controller` (it is reset first).
        duration: simulated time [s].
        plant: a built plant (reuse it across runs: building compiles C code).
        plant_config: settings for a new plant when ``plant`` is None.
        contacts: hands on the cables.
        faults: sensor faults.
        seed: seed of the sensor noise.
        t0: clock time of the first period [s].
        stop_after: end the run this long after the controller enters stop [s].
        callback: called as callback(step, t) every 100 steps (progress bars).
        until: end the run after the period [t, t + dt] for which
            ``until(t, status, hand_force)`` is true (the controller's
            :class:`~cdpr_ws.control.ControlStatus` of that period and the hand forces
            (m,) [N] the plant applied over it), e.g. once a crushed hand's force has
            decayed.
        record_every: keep every this many periods in the result (1: every period; a
            run of an hour at 1 kHz keeps about 3.5 GB otherwise). A kept row is the
            period's own; its ``hand_force`` is the largest over the periods up to the
            next kept row. Stop and detection times are those of the period itself.

    Returns:
        :class:`SimResult`.
    """
    if plant is None:
        plant = Plant(robot, controller.winch, plant_config)
    dt = controller.config.dt
    _check_run(robot, plant, dt, duration, contacts, faults)
    if isinstance(record_every, bool) or int(record_every) != record_every or record_every < 1:
        raise InputError(f"record_every must be an integer >= 1, got {record_every!r}")
    n = round(duration / dt)
    controller.reset()
    drawn = _draw_mismatch(plant, seed)
    plant.set_run_parameters(drawn.get("es_cables"), drawn.get("length_zero"))
    try:
        return _run(
            robot,
            controller,
            plant,
            n,
            dt,
            t0,
            contacts,
            faults,
            seed,
            drawn,
            stop_after,
            callback,
            until,
            int(record_every),
        )
    finally:
        plant.set_run_parameters()


def _run(
    robot,
    controller,
    plant,
    n,
    dt,
    t0,
    contacts,
    faults,
    seed,
    drawn,
    stop_after,
    callback,
    until,
    every=1,
):
    """The loop of :func:`simulate` with this run's mismatch draws in place (every
    ``every``-th period recorded)."""
    m = robot.m
    state, tension = _initial_state(plant, controller, t0)
    rng = np.random.default_rng(seed)
    sensors = _Sensors(plant.config, faults, rng, n, m, bias=drawn.get("sensor_bias"))
    hands = _Hands(robot, plant, contacts, dt)
    rec = _Recording(-(-n // every), m, plant.n_state)
    amplifier = _Amplifier(plant.config.amplifier_lag, dt, m)
    brake = np.zeros(m)
    last = n
    wall0 = time.perf_counter()
    for k in range(n):
        t = t0 + k * dt
        j, skip = divmod(k, every)
        sample = sensors.sample(k, t, tension)
        q = sensors.encoder(t, state[18 : 18 + m])
        qd = state[18 + m : 18 + 2 * m]
        ts = time.perf_counter()
        torque, status = controller.step(t, q, qd, sample)
        if not skip:
            rec.step_times[j] = time.perf_counter() - ts
            rec.q_measured[j] = q
        brake[:] = 1.0 if status.brake else 0.0  # (released by a restart)
        if status.mode == "stop":
            if rec.stop_time is None:
                rec.note_stop(t, status)
                if stop_after is not None:
                    last = min(n, k + 1 + round(stop_after / dt))
        if rec.detection_time is None and not math.isnan(status.t_col):
            rec.detection_time = status.t_col
        carr = hands.for_period(t, status, state)
        if not skip:
            rec.row(j, t, state, tension, sample, status, torque)
        applied = amplifier(torque)
        state, tension, f_max, _, _ = plant.advance(state, applied, brake, carr)
        np.maximum(rec.hand_force[j], f_max, out=rec.hand_force[j])
        if callback is not None and k % 100 == 0:
            callback(k, t)
        if until is not None and until(t, status, f_max):
            last = k + 1
        if k + 1 >= last:
            break
    wall = time.perf_counter() - wall0
    return rec.result(
        plant,
        -(-min(last, n) // every),
        contacts=tuple(contacts),
        wall_time=wall,
        compiled=bool(plant.codegen_used and controller.codegen_used),
        config={
            "robot": robot.name,
            "seed": int(seed),
            "plant": _plant_dict(plant.config),
            **({"mismatch_draws": _jsonable(drawn)} if drawn else {}),
        },
    )


MISMATCH_PRESETS = ("none", "realistic")


def mismatch_preset(name: str) -> dict[str, Any]:
    """The :class:`PlantConfig` fields of a documented mismatch preset
    (docs/simulation.md#mismatch): ``"none"`` (the model's own plant) or
    ``"realistic"`` (payload +20 %, a per-cable bias drawn in +/-1 N, 2 ms sensor delay,
    0.05 N quantisation, per-cable ES drawn in +/-30 %, friction x2). Use as
    ``replace(config, **mismatch_preset("realistic"))``."""
    if name not in MISMATCH_PRESETS:
        raise UnknownNameError("mismatch preset", str(name), MISMATCH_PRESETS)
    if name == "none":
        return {}
    return {
        "mass_scale": 1.2,
        "sensor_bias_spread": 1.0,
        "sensor_delay": 2,
        "sensor_quantum": 0.05,
        "es_spread": 0.3,
        "friction_scale": 2.0,
    }


def _draw_mismatch(plant: Plant, seed: int) -> dict[str, np.ndarray]:
    """The per-run mismatch draws of ``plant.config`` from the run's seed (its own
    stream: the noise is the same with and without them); {} when nothing is drawn."""
    cfg = plant.config
    if cfg.es_spread == 0 and cfg.length_spread == 0 and cfg.sensor_bias_spread == 0:
        return {}
    m = plant.m
    rng = np.random.default_rng([int(seed), 0x6D69])  # "mi"(smatch)
    u_es, u_len, u_bias = (rng.uniform(-1.0, 1.0, m) for _ in range(3))
    out: dict[str, np.ndarray] = {}
    if cfg.es_spread > 0:
        out["es_cables"] = plant.es_cables * (1.0 + cfg.es_spread * u_es)
    if cfg.length_spread > 0:
        out["length_zero"] = plant.winch.length_zero + cfg.length_spread * u_len
    if cfg.sensor_bias_spread > 0:
        out["sensor_bias"] = (
            np.asarray(cfg.sensor_bias, dtype=float) + cfg.sensor_bias_spread * u_bias
        )
    return out


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: np.asarray(v).tolist() for k, v in d.items()}


class _Amplifier:
    """The motor amplifiers: a first-order lag of time constant ``lag`` [s] between the
    commanded and the applied torque, updated once per period dt (exact for a command
    held over the period, sampled at the period's end); lag 0: the command itself."""

    def __init__(self, lag: float, dt: float, m: int) -> None:
        self.gain = 1.0 - math.exp(-dt / lag) if lag > 0 else 1.0
        self.applied = np.zeros(m)

    def __call__(self, torque: np.ndarray) -> np.ndarray:
        if self.gain == 1.0:
            return torque
        self.applied = self.applied + self.gain * (torque - self.applied)
        return self.applied


def _check_run(
    robot: Robot,
    plant: Plant,
    dt: float,
    duration: float,
    contacts: Sequence[Contact],
    faults: Sequence[SensorFault],
) -> None:
    """The arguments of :func:`simulate` fit together (else InputError)."""
    cfg = plant.config
    if abs(cfg.dt - dt) > 1e-12:
        raise InputError(f"plant dt {cfg.dt} s differs from the controller's {dt} s")
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"duration must be > 0 s, got {duration!r}")
    m = robot.m
    for c in contacts:
        if c.cable > m:
            raise InputError(f"contact on cable {c.cable}: the robot has {m} cables")
    for f in faults:
        if f.kind != "missing" and not 1 <= f.cable <= m:
            raise InputError(f"sensor fault on cable {f.cable}: the robot has {m} cables")


def _initial_state(plant: Plant, controller: Controller, t0: float):
    """(state, tensions [N]): at rest in static equilibrium with the drums at the
    controller's initial angles."""
    q0 = controller.initial_angles(t0)
    x_start = controller.trajectory.sample(t0)[0]
    pose0 = plant.equilibrium(q0, x_start)
    state = plant.state(pose0, q0)
    return state, plant.sense(state)[0]


class _Sensors:
    """The tension sensors: the true tension of ``sensor_delay`` periods ago, times the
    gain, + bias + Gaussian noise (drawn for the whole run at once), rounded to the
    quantum; the injected faults; the drum encoders (resolution, faults)."""

    def __init__(
        self,
        cfg: PlantConfig,
        faults: Sequence[SensorFault],
        rng,
        n: int,
        m: int,
        bias: Any = None,
    ):
        self.bias = cfg.sensor_bias if bias is None else bias
        if isinstance(self.bias, tuple):
            self.bias = np.asarray(self.bias, dtype=float)
        gain = cfg.sensor_gain
        self.gain = None if gain == 1.0 else np.asarray(gain, dtype=float)
        self.delay = cfg.sensor_delay
        self.history: list[np.ndarray] = []
        self.quantum = cfg.sensor_quantum
        self.resolution = cfg.encoder_resolution
        self.faults = faults
        self.noise = (
            rng.normal(0.0, cfg.sensor_noise, size=(n, m)) if cfg.sensor_noise > 0 else None
        )
        self.stuck_values: dict[int, float] = {}
        self.dither_rng = np.random.default_rng([int(rng.integers(2**31)), 7])

    def sample(self, k: int, t: float, tension: np.ndarray) -> np.ndarray | None:
        """The sample [N] of period k at time t [s] (None: missing)."""
        if self.delay:
            # the tension of period k - delay (before the start: the first one)
            self.history.append(tension)
            if len(self.history) > self.delay + 1:
                del self.history[0]
            tension = self.history[0]
        if self.gain is not None:
            tension = tension * self.gain
        meas = tension + self.bias
        if self.noise is not None:
            meas = meas + self.noise[k]
        if self.quantum > 0:
            meas = np.round(meas / self.quantum) * self.quantum
        for fi, f in enumerate(self.faults):
            if not f.t_start <= t < f.t_end:
                continue
            if f.kind == "missing":
                return None
            i = f.cable - 1
            if f.kind == "nan":
                meas[i] = math.nan
            elif f.kind == "inf":
                meas[i] = math.inf
            elif f.kind == "offset":
                meas[i] += f.value
            elif f.kind == "gain":
                meas[i] *= f.value
            elif f.kind in ("stuck", "dither"):
                self.stuck_values.setdefault(fi, float(meas[i]))
                meas[i] = self.stuck_values[fi]
                if f.kind == "dither":
                    meas[i] += f.value * self.dither_rng.uniform(-1.0, 1.0)
        return meas

    def encoder(self, t: float, q: np.ndarray) -> np.ndarray:
        """The measured drum angles [rad] at time t [s]: q rounded to the encoder's
        resolution, with the encoder faults."""
        out = q
        if self.resolution > 0:
            out = np.round(q / self.resolution) * self.resolution
        for f in self.faults:
            if f.kind == "encoder" and f.t_start <= t < f.t_end:
                if out is q:
                    out = q.copy()  # (the rounded q is a fresh array already)
                out[f.cable - 1] += f.value
        return out


class _Hands:
    """The contacts' inputs of the plant, period by period (:meth:`Plant.contact_arrays`)."""

    def __init__(self, robot: Robot, plant: Plant, contacts: Sequence[Contact], dt: float):
        self.robot = robot
        self.plant = plant
        self.contacts = contacts
        self.dt = dt
        self.carr = plant.contact_arrays()
        self.started = [False] * len(contacts)
        self.withdraw = [math.inf] * len(contacts)  # withdrawal start times [s]

    def for_period(self, t: float, status: Any, state: np.ndarray) -> dict | None:
        """The contact arrays for [t, t + dt] (None: no contact in the run). A contact
        starts where the cable is at its t0; a hand that waits for its cable's release
        withdraws ``withdraw_after_release`` after s(t) reached 1 (an obstacle hand,
        pulled out from under the released cable, is gone after ``withdraw_time``)."""
        if not self.contacts:
            return None
        carr = self.carr
        dt = self.dt
        for ci, c in enumerate(self.contacts):
            i = c.cable - 1
            if (
                c.withdraw_after_release is not None
                and math.isinf(self.withdraw[ci])
                and status.released == c.cable
                and status.s >= 1.0
            ):
                self.withdraw[ci] = t + c.withdraw_after_release
            withdraw = self.withdraw[ci]
            end = min(c.end, withdraw + c.withdraw_time)
            if t + dt < c.t0 or t > end:
                if self.started[ci] and t > end:
                    carr["mode"][i] = 0.0
                    carr["v0"][i] = carr["v1"][i] = 0.0
                continue
            if not self.started[ci]:
                self.started[ci] = True
                B = self.plant.anchors(state)[i]
                A = self.plant.exit_points(state)[0][i]
                carr["x"][i] = c.x
                if c.direction is not None:
                    carr["n"][i] = c.direction
                elif c.mode == "obstacle":
                    v = c.x * self.plant.anchor_velocities(state)[i]
                    carr["n"][i] = _oncoming_direction(A, B, v)
                else:
                    carr["n"][i] = _default_direction(A, B)
                carr["p0"][i] = A + c.x * (B - A)
                carr["mode"][i] = _CONTACT_CODE[c.mode]
                carr["k"][i] = c.stiffness
            if c.mode == "obstacle":  # a hand that is there, or not: no fade
                carr["v0"][i] = c.profile(t)
                carr["v1"][i] = c.profile(t + dt)
                continue
            carr["v0"][i] = c.profile(t) * _fade(t, withdraw, c.withdraw_time)
            carr["v1"][i] = c.profile(t + dt) * _fade(t + dt, withdraw, c.withdraw_time)
        return carr


class _Recording:
    """The rows of a run (state at the start of each period) and its events."""

    def __init__(self, n: int, m: int, n_state: int) -> None:
        self.rows = {
            "t": np.zeros(n),
            "x_d": np.zeros((n, 6)),
            "q_d": np.zeros((n, m)),
            "tau": np.zeros((n, m)),
            "tau_measured": np.zeros((n, m)),
            "tau_ff": np.zeros((n, m)),
            "t_max": np.zeros((n, m)),
            "torque": np.zeros((n, m)),
            "detected": np.zeros((n, m), dtype=bool),
            "mode": np.zeros(n, dtype=np.int8),
            "released": np.zeros(n, dtype=np.int8),
            "s": np.zeros(n),
            "hand_force": np.zeros((n, m)),
            "q_measured": np.zeros((n, m)),
        }
        self.hand_force = self.rows["hand_force"]
        self.q_measured = self.rows["q_measured"]
        self.step_times = np.zeros(n)
        self.states = np.zeros((n, n_state))
        self.stop_time: float | None = None
        self.stop_reason = ""
        self.stop_fault = ""
        self.detection_time: float | None = None

    def note_stop(self, t: float, status: Any) -> None:
        """The first stop: when [s], why, and which kind of fault."""
        self.stop_time = t
        self.stop_reason = status.reason
        self.stop_fault = status.fault

    def row(self, k, t, state, tension, sample, status, torque) -> None:
        """Period k: time [s], plant state and true tensions [N] at its start, the
        sensor sample, and what the controller computed."""
        rec = self.rows
        rec["t"][k] = t
        self.states[k] = state
        rec["tau"][k] = tension
        rec["tau_measured"][k] = np.nan if sample is None else sample
        rec["x_d"][k] = status.x_d
        rec["q_d"][k] = status.q_d
        rec["tau_ff"][k] = status.tau_ff
        rec["t_max"][k] = status.t_max
        rec["torque"][k] = torque
        rec["detected"][k] = status.detected
        rec["mode"][k] = _MODE_CODE[status.mode]
        rec["released"][k] = status.released
        rec["s"][k] = status.s

    def result(self, plant: Plant, used: int, **fields: Any) -> SimResult:
        """The :class:`SimResult` of the first ``used`` periods."""
        rec = dict(self.rows)
        step_times = self.step_times
        states = self.states
        if used < states.shape[0]:
            for key in rec:
                rec[key] = rec[key][:used]
            step_times = step_times[:used]
            states = states[:used]
        rec["pose"] = plant.poses(states)
        rec["q"] = states[:, 18 : 18 + plant.m].copy()
        return SimResult(
            **rec,
            stop_time=self.stop_time,
            stop_reason=self.stop_reason,
            stop_fault=self.stop_fault,
            detection_time=self.detection_time,
            step_times=step_times,
            **fields,
        )


def _fade(t: float, start: float, duration: float) -> float:
    """1 before ``start``, smootherstep down to 0 over ``duration`` [s], then 0."""
    if t <= start:
        return 1.0
    u = (t - start) / duration
    if u >= 1.0:
        return 0.0
    v = 1.0 - u
    return v * v * v * (v * (6.0 * v - 15.0) + 10.0)


def _plant_dict(cfg: PlantConfig) -> dict[str, Any]:
    return {
        "dt": cfg.dt,
        "substeps": cfg.substeps,
        "es_axial": cfg.es_axial,
        "es_scale": cfg.es_scale,
        "drum_to_exit": cfg.drum_to_exit,
        "cable_damping": cfg.cable_damping,
        "friction_scale": cfg.friction_scale,
        "motor_inertia_scale": cfg.motor_inertia_scale,
        "mass_scale": cfg.mass_scale,
        "brake_torque": cfg.brake_torque,
        "sensor_noise": cfg.sensor_noise,
        "sensor_bias": cfg.sensor_bias,
        "com_offset": list(cfg.com_offset),
        "es_scales": None if cfg.es_scales is None else list(cfg.es_scales),
        "es_spread": cfg.es_spread,
        "length_errors": None if cfg.length_errors is None else list(cfg.length_errors),
        "length_spread": cfg.length_spread,
        "drum_radius_scale": cfg.drum_radius_scale,
        "sensor_bias_spread": cfg.sensor_bias_spread,
        "sensor_gain": cfg.sensor_gain,
        "sensor_delay": cfg.sensor_delay,
        "sensor_quantum": cfg.sensor_quantum,
        "encoder_resolution": cfg.encoder_resolution,
        "amplifier_lag": cfg.amplifier_lag,
    }
