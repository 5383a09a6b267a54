"""Release outside RSFW_k: a planned retreat into a pose where the caught cable can go slack.

The paper releases a collided cable k only where the pose lies in RSFW_k (section 6.2)
and leaves the rest to future work (sections 6.3, 7). :func:`plan_retreat` covers it:
the platform moves, from rest at the current pose to rest at a target inside RSFW_k,
while cable k's upper bound is lowered as fast as the moving pose allows.

Method (semi-analytic, a few milliseconds per plan; docs/release.md, "Release outside
RSFW_k"):

1. **Targets.** A grid of the robot's box at the start orientation (``target_step``,
   default 0.05 m) is classified once per robot, orientation and step (cached): the
   targets of cable k are the grid points in the SFW whose RSFW_k margin is at least
   ``target_margin`` [N], so tau_k = 0 is reachable there with that much slack.
2. **Path.** A straight line from the start to a target, at the start orientation (a
   pure translation: no angular velocity or acceleration, so the inertial wrench is
   the platform mass times the linear acceleration, applied at the centre of mass). It
   is accepted when every sample of its trajectory on a ``COARSE_DT`` = 10 ms grid (at
   most 5 mm apart at 0.5 m/s) is statically feasible under its own wrench of gravity
   and inertia; the final plan is then checked at every dt sample.
3. **Time law.** The time-optimal rest-to-rest double-S profile along the line under
   ``v_max``, ``a_max``, ``j_max`` (piecewise-constant jerk, closed form). When no
   line is feasible at ``a_max``, the accelerations are scaled by 1/2 and 1/4.
4. **Relief schedule** (issue 22 §3, docs/release.md "Relief"). With ``mu(t)`` the
   smallest tension cable k can have at the pose p(t) under the wrench of gravity and
   inertia at t, every other cable within its bounds shrunk by ``margin``
   (:func:`cdpr_ws.feasibility.polygon_margins`, exact), ``need(t)`` its suffix
   maximum (the lowest value a non-increasing tau_k can have) and ``ramp(t)`` a fall
   from the flag tension tau_k(0) at ``relief_rate`` (0.9 tau_rate / C, every cable
   within the rate):

       t_min,k(t) = need(t),   t_max,k(t) = max(ramp(t), need(t) + eps),

   eps = ``SCHEDULE_EPS``: tau_k falls at once and never rises. Where no
   non-increasing tau_k exists along the motion, the pointwise lowest bound
   max(ramp, mu + eps) is used and the plan says so (``relief_monotone``).
5. **Choice and tensions.** Of the nearest feasible targets, the one whose tau_k can
   stay non-increasing, then keeps the margin, then has the earliest coarse release
   time is kept (slower accelerations are tried when none can stay non-increasing);
   its trajectory is sampled on the uniform grid t_i = i dt and the tensions of all
   samples come from batched ``solve_tensions`` calls (minimum |tau|^2, paper Eq. 19)
   with the per-sample wrench and bounds: a second call caps cable k's bound at the
   running minimum of the first call's tau_k, and the rate limit keeps it monotone.

Infeasible is a result: ``found = False`` with a ``reason`` when no target is
reachable within the SFW. Malformed input (a pose outside the SFW, absurd limits)
raises :class:`cdpr_ws.errors.InputError`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .collision import admissible_force, tension_threshold
from .errors import CdprError, InputError
from .feasibility import decomposed_statics, polygon_margins
from .lambda_space import FEAS_TOL
from .model import as_poses, rotation_matrix
from .plan_table import (
    PLAN_COLUMNS_DOC,
    PlanKinematics,
    first_rise,
    plan_columns,
    plan_comments,
    plan_kinematics,
    plan_table,
    tau_rise_again,
    tension_limits,
)
from .release import ReleaseProfile, make_profile, rate_limit_plan
from .tension import build_problem, clamp_to_bounds, solve_tensions
from .tension.rate import MONO_TOL, TAU_RATE
from .workspace import Grid

__all__ = [
    "LIMIT_CAPS",
    "NoRetreatError",
    "RetreatLimits",
    "RetreatPlan",
    "double_s",
    "plan_retreat",
    "retreat_targets",
]


SCHEDULE_EPS = 1e-6
"""Slack [N] added above the smallest reachable tension mu(t) when it sets the bound, so
the polygon keeps a feasible point despite rounding in the vertex enumeration."""

RELIEF_TRIES = 4
"""Relief ramps tried at the flag: the rate of RELIEF_SHARE, then half, a quarter, an
eighth, while the rate limit cannot be kept during the ramp."""

RELIEF_SHARE = 0.9
"""Fraction of the largest rate at which cable k's bound falls in the relief at the flag:
tau_rate / C, C = max_i |N_i . N_k| / |N_k|^2 at the start (every cable then moves
within tau_rate while the bound alone moves the optimum), times this, to leave the rate
limit room for the platform's own motion."""

TAU_RATE_CAP = 1.0e6
"""Largest accepted tension rate [N/s] (1 kN per 1 ms period: taken as a typo above)."""

LIMIT_CAPS = {"v_max": 5.0, "a_max": 50.0, "j_max": 1.0e4}
"""Largest accepted limits [m/s, m/s^2, m/s^3]: above them a limit is taken as a typo
(about 5 g of acceleration; no cable robot of this size moves that way)."""

ACCEL_SCALES = (1.0, 0.5, 0.25)
"""Fractions of a_max (and of j_max) tried, in order, when no straight line is feasible."""


class NoRetreatError(CdprError):
    """No retreat target is reachable within the SFW (raised by :meth:`RetreatPlan.require`)."""


def _positive(value: object, name: str, unit: str, cap: float | None = None) -> float:
    if isinstance(value, bool):
        raise InputError(f"{name}: expected a number [{unit}], got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected a number [{unit}], got {value!r}") from err
    if not math.isfinite(v) or v <= 0.0:
        raise InputError(f"{name}: must be a finite number > 0 [{unit}], got {value!r}")
    if cap is not None and v > cap:
        raise InputError(f"{name}: {v:g} {unit} is above the largest accepted {cap:g} {unit}")
    return v


@dataclass(frozen=True)
class RetreatLimits:
    """Limits and settings of a retreat.

    Attributes:
        v_max: largest platform speed [m/s]. Default 0.5.
        a_max: largest platform acceleration [m/s^2]. Default 2.0: the inertial force
            m a_max is 20 N on CRAFT's 10 kg platform, a quarter of the 80 N tension
            range, so it leaves the tension distribution room near the SFW boundary.
        j_max: largest jerk [m/s^3]. Default 20: a_max is reached in 0.1 s, 100 control
            periods, so the tension set-points change smoothly.
        dt: sample period of the plan [s]. Default 0.001 (the controller's period).
        target_step: spacing of the target grid [m]. Default 0.05.
        target_margin: smallest RSFW_k margin of a target [N]. Default 1.0.
        max_distance: largest distance from the start to a target [m]. Default inf.
        candidates: feasible targets compared by their release time. Default 4.
        max_tries: nearest targets tried before giving up. Default 64.
        release_tol: tau_k <= t_min,k + release_tol counts as released [N]. Default 1e-6.
        tau_rate: largest rate of any cable's tension along the plan [N/s]. Default
            2000 (:data:`cdpr_ws.tension.rate.TAU_RATE`: 2 N per 1 ms period, what a
            winch's tension loop follows). Where a plan cannot keep it, it says where
            (``rate_violation_t``).
        margin: slack [N] every cable but k keeps to both its bounds along the plan.
            Default 1.0. Where no tensions keep it, the plan uses the nominal bounds and
            says where first (``margin_short_t``).
    """

    v_max: float = 0.5
    a_max: float = 2.0
    j_max: float = 20.0
    dt: float = 0.001
    target_step: float = 0.05
    target_margin: float = 1.0
    max_distance: float = math.inf
    candidates: int = 4
    max_tries: int = 64
    release_tol: float = 1e-6
    tau_rate: float = TAU_RATE
    margin: float = 1.0

    def __post_init__(self) -> None:
        for name, unit in (("v_max", "m/s"), ("a_max", "m/s^2"), ("j_max", "m/s^3")):
            object.__setattr__(
                self, name, _positive(getattr(self, name), name, unit, LIMIT_CAPS[name])
            )
        object.__setattr__(self, "dt", _positive(self.dt, "dt", "s", 0.1))
        object.__setattr__(
            self, "tau_rate", _positive(self.tau_rate, "tau_rate", "N/s", TAU_RATE_CAP)
        )
        object.__setattr__(
            self, "target_step", _positive(self.target_step, "target_step", "m", 1.0)
        )
        if self.target_step < 0.005:
            raise InputError(f"target_step: {self.target_step:g} m is below 0.005 m")
        for name in ("target_margin", "release_tol", "margin"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0.0:
                raise InputError(f"{name}: must be a number >= 0 [N], got {v!r}")
            if not math.isfinite(v):
                raise InputError(f"{name}: must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        d = self.max_distance
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0.0:
            raise InputError(f"max_distance: must be a number > 0 [m], got {d!r}")
        object.__setattr__(self, "max_distance", float(d))
        for name in ("candidates", "max_tries"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name}: must be an integer >= 1, got {v!r}")
            object.__setattr__(self, name, int(v))

    def to_dict(self) -> dict[str, float]:
        """JSON-ready values."""
        return {
            k: getattr(self, k)
            for k in (
                "v_max",
                "a_max",
                "j_max",
                "dt",
                "target_step",
                "target_margin",
                "max_distance",
                "candidates",
                "max_tries",
                "release_tol",
                "tau_rate",
                "margin",
            )
        }


# -------------------------------------------------------------------- time law
def double_s(length: float, v_max: float, a_max: float, j_max: float) -> tuple[np.ndarray, ...]:
    """Time-optimal rest-to-rest profile along a path of ``length`` [m].

    Piecewise-constant jerk in seven phases (+j, 0, -j, 0, -j, 0, +j), the classic
    double-S law (Biagiotti and Melchiorri, Trajectory Planning for Automatic Machines
    and Robots, section 3.4, with zero boundary velocities).

    Returns:
        (durations (7,) [s], jerks (7,) [m/s^3], start states (8, 3): position [m],
        velocity [m/s], acceleration [m/s^2] at each phase boundary).
    """
    L, v, a, j = float(length), float(v_max), float(a_max), float(j_max)
    if L <= 0.0:
        return np.zeros(7), np.zeros(7), np.zeros((8, 3))
    if v * j >= a * a:
        tj, ta = a / j, a / j + v / a
    else:
        tj = math.sqrt(v / j)
        ta = 2.0 * tj
    tv = L / v - ta
    if tv < 0.0:  # the speed limit is not reached
        tv = 0.0
        tj = a / j
        ta = 0.5 * (tj + math.sqrt(tj * tj + 4.0 * L / a))
        if ta < 2.0 * tj:  # nor the acceleration limit
            tj = (L / (2.0 * j)) ** (1.0 / 3.0)
            ta = 2.0 * tj
    durations = np.array([tj, ta - 2 * tj, tj, tv, tj, ta - 2 * tj, tj])
    durations = np.maximum(durations, 0.0)
    jerks = np.array([j, 0.0, -j, 0.0, -j, 0.0, j])
    states = np.zeros((8, 3))
    for i in range(7):
        s, sd, sdd = states[i]
        d, jj = durations[i], jerks[i]
        states[i + 1] = (
            s + sd * d + sdd * d * d / 2 + jj * d**3 / 6,
            sd + sdd * d + jj * d * d / 2,
            sdd + jj * d,
        )
    return durations, jerks, states


def _sample_law(
    durations: np.ndarray, jerks: np.ndarray, states: np.ndarray, length: float, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, s_dot, s_ddot) at times t [s]; at rest at ``length`` after the last phase."""
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    i = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, 6)
    tau = np.clip(t - edges[i], 0.0, durations[i])
    s0, v0, a0 = states[i, 0], states[i, 1], states[i, 2]
    jj = jerks[i]
    s = s0 + v0 * tau + a0 * tau**2 / 2 + jj * tau**3 / 6
    sd = v0 + a0 * tau + jj * tau**2 / 2
    sdd = a0 + jj * tau
    done = t >= edges[-1]
    s = np.where(done, length, np.minimum(s, length))
    sd = np.where(done, 0.0, sd)
    sdd = np.where(done, 0.0, sdd)
    return s, sd, sdd


# ------------------------------------------------------------------ targets
_TARGETS: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_CANDIDATES: dict[tuple, np.ndarray] = {}
_TARGETS_LOCK = threading.Lock()


def _bounds_key(robot: Any) -> tuple:
    return (robot.digest(), robot.t_min.tobytes(), robot.t_max.tobytes())


def _target_grid(robot: Any, orientation: np.ndarray, step: float):
    """(grid, positions (P, 3) [m], margin_sfw (P,) [N], margin_rsfw (P, m) [N]) of every
    point of the robot's default box at ``orientation`` and ``step`` (margins -inf where
    W is rank-deficient); cached."""
    key = (*_bounds_key(robot), tuple(np.round(orientation, 12)), float(step))
    with _TARGETS_LOCK:
        hit = _TARGETS.get(key)
    if hit is not None:
        return hit
    grid = Grid.default(robot, step, orientation)
    poses = grid.poses()
    _, _, tau_p, nb, ok = _decompose(robot, poses, None)
    sfw = np.full(poses.shape[0], -np.inf)
    rsfw = np.full((poses.shape[0], robot.m), -np.inf)
    a, b, _ = polygon_margins(tau_p[ok], nb[ok], robot.t_min, robot.t_max, release_map=False)
    sfw[ok], rsfw[ok] = a, b
    out = (grid, poses[:, :3].copy(), sfw, rsfw)
    with _TARGETS_LOCK:
        if len(_TARGETS) > 8:
            _TARGETS.clear()
        _TARGETS[key] = out
    return out


def retreat_targets(
    robot: Any,
    cable: int,
    orientation: object = (0.0, 0.0, 0.0),
    *,
    step: float = 0.05,
    margin: float = 1.0,
) -> np.ndarray:
    """Grid positions (P, 3) [m] in the SFW whose RSFW_k margin is >= ``margin`` [N], at
    the platform ``orientation`` (roll, pitch, yaw) [rad], on the default box at ``step``."""
    k = _cable_index(cable, robot.m)
    rpy = np.asarray(orientation, dtype=float).reshape(3)
    key = (*_bounds_key(robot), tuple(np.round(rpy, 12)), float(step), float(margin), k)
    with _TARGETS_LOCK:
        hit = _CANDIDATES.get(key)
    if hit is None:
        _, pos, sfw, rsfw = _target_grid(robot, rpy, step)
        hit = pos[(sfw >= -FEAS_TOL) & (rsfw[:, k] >= margin)]
        hit.flags.writeable = False
        with _TARGETS_LOCK:
            if len(_CANDIDATES) > 64:
                _CANDIDATES.clear()
            _CANDIDATES[key] = hit
    return hit


def _decompose(robot: Any, poses: np.ndarray, w: np.ndarray | None):
    """(W, w, tau_p, N, ok) at poses (n, 6) under the total wrench w (n, 6) (None:
    gravity), through the same decomposition as the tension solvers (generated C, QR
    where it is inaccurate); ``ok`` is False where W is rank-deficient."""
    if w is None:
        return decomposed_statics(robot, poses, codegen=True)

    problem = build_problem(robot, poses, w, codegen=True)
    dec = problem.decomposition()
    return problem.W, problem.w_ext, dec.tau_p, dec.N, dec.ok


def _cable_index(cable: object, m: int) -> int:
    if isinstance(cable, bool) or not isinstance(cable, (int, np.integer)):
        raise InputError(f"cable: expected a cable number 1..{m}, got {cable!r}")
    if not 1 <= int(cable) <= m:
        raise InputError(f"cable: no cable {int(cable)}; cables are numbered 1..{m}")
    return int(cable) - 1


def inertial_wrench(robot: Any, rot: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """Gravity plus inertia of a translating platform, (n, 6) [N, N m].

    With W tau + w = 0 and Newton's law m p_ddot = W_f tau + m g: w = [f; (R c) x f],
    f = m (g - p_ddot), moments about the platform origin. No rotational term: the
    orientation is fixed (angular velocity and acceleration zero).
    """
    g = np.array([0.0, 0.0, -robot.gravity])
    f = robot.mass * (g[None, :] - acc)
    rc = rot @ np.asarray(robot.com, dtype=float)
    return np.hstack([f, np.cross(np.broadcast_to(rc, f.shape), f)])


# --------------------------------------------------------------------- result
COLUMNS_DOC = PLAN_COLUMNS_DOC
"""Every output column with its unit: the release's set (:mod:`cdpr_ws.plan_table`)."""


@dataclass(frozen=True, eq=False)
class RetreatPlan:
    """A planned retreat and release of cable k (see the module docstring).

    Attributes:
        found: a target was reached and every sample has feasible tensions.
        reason: why not, when ``found`` is False ("" otherwise).
        robot_name, robot_digest: the robot.
        cable: released cable 1..m.
        start_pose: (6,) [m, rad]. target_pose: (6,) [m, rad] or None.
        moved: the plan moves the platform (False: the start is in RSFW_k, a plain
            release in place).
        limits: the :class:`RetreatLimits`; profile: the release profile.
        accel_scale: fraction of a_max and j_max the time law uses [-].
        t: (N,) uniform sample times i dt [s].
        pose: (N, 6) [m, rad]; velocity, acceleration: (N, 3) [m/s, m/s^2].
        w_ext: (N, 6) gravity + inertia wrench at each sample [N, N m].
        s: (N,) release profile [-]; t_max_k_nominal: (N,) its bound b(t) [N].
        mu: (N,) smallest reachable tension of cable k at each sample [N] (NaN where
            the sample is not statically feasible).
        t_max_k: (N,) applied bound [N].
        tau: (N, m) [N]; lam: (N, 2) [N]; found_samples: (N,); residual: (N,) |W tau + w|.
        t_min, t_max: (m,) nominal bounds [N].
        min_tau_k_start: the smallest tension of cable k at the start, at rest [N]: what
            a partial release in place leaves.
        motion_time: end of the motion [s]; path_length [m]; duration: last sample [s].
        time_to_release: first time from which tau_k <= t_min,k + release_tol [s].
        tau_adm: the detection threshold of cable k at the start [N]
            (:func:`cdpr_ws.collision.tension_threshold`); tau_half: tau_adm / 2 [N].
        time_to_half_f_adm: first time from which tau_k <= tau_half [s] (the hand force
            is then under f_adm / 2, see docs/release.md).
        f_adm: admissible force [N]; es: stiffness product of the threshold [N].
        tried: targets tried; plan_time: wall time of the planning [s].
        waypoints: (W, 6) the start, the corners of a grid path and the target [m, rad]
            (W = 2 for a straight line); None when nothing was found.
        t_min_k: (N,) cable k's applied lower bound [N]: the lowest tension a
            non-increasing tau_k can have there (the relief schedule, docs/release.md).
        relief_rate: the rate [N/s] at which cable k's bound falls at the flag.
        margin_short_t: first sample time [s] where the other cables cannot keep
            ``limits.margin`` to their bounds (they use the nominal bounds there), or
            None when the margin is kept along the whole plan.
    """

    found: bool
    reason: str
    robot_name: str
    robot_digest: str
    cable: int
    start_pose: np.ndarray
    target_pose: np.ndarray | None
    moved: bool
    limits: RetreatLimits
    profile: ReleaseProfile
    accel_scale: float
    t: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    w_ext: np.ndarray
    s: np.ndarray
    t_max_k_nominal: np.ndarray
    mu: np.ndarray
    t_max_k: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    found_samples: np.ndarray
    residual: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    min_tau_k_start: float
    motion_time: float
    path_length: float
    duration: float
    time_to_release: float | None
    tau_adm: float
    tau_half: float
    time_to_half_f_adm: float | None
    f_adm: float
    es: float
    tried: int
    plan_time: float
    kinematics: PlanKinematics
    rate_violation_t: float | None = None
    waypoints: np.ndarray | None = None
    t_min_k: np.ndarray | None = None
    relief_rate: float = math.nan
    margin_short_t: float | None = None

    @property
    def m(self) -> int:
        """Number of cables."""
        return self.t_min.shape[0]

    @property
    def index(self) -> int:
        """0-based index of the released cable."""
        return self.cable - 1

    @property
    def samples(self) -> int:
        """Number of samples N."""
        return self.t.shape[0]

    def require(self) -> RetreatPlan:
        """The plan itself when found; else raise :class:`NoRetreatError` with the reason."""
        if not self.found:
            raise NoRetreatError(self.reason)
        return self

    def summary(self) -> dict[str, Any]:
        """The ``retreat`` JSON object of ``cdpr-ws release --retreat``."""
        k = self.index
        tau_k = self.tau[:, k]
        ok = np.isfinite(tau_k)
        return {
            "found": self.found,
            "reason": self.reason or None,
            "target_pose": None if self.target_pose is None else self.target_pose.tolist(),
            "duration": self.duration,
            "time_to_release": self.time_to_release,
            "time_to_half_f_adm": self.time_to_half_f_adm,
            "path_length": self.path_length,
            "max_tension": float(np.nanmax(self.tau)) if ok.any() else None,
            "min_tau_k": float(np.nanmin(tau_k)) if ok.any() else None,
            "moved": self.moved,
            "waypoints": None if self.waypoints is None else self.waypoints.tolist(),
            "motion_time": self.motion_time,
            "min_tau_k_start": self.min_tau_k_start,
            "tau_adm": self.tau_adm,
            "tau_half": self.tau_half,
            "f_adm": self.f_adm,
            "accel_scale": self.accel_scale,
            "samples": self.samples,
            "max_residual": float(np.nanmax(self.residual)) if ok.any() else None,
            "max_step_change": self.max_step_change,
            "tau_k_rise": self.tau_k_rise,
            "relief_monotone": self.relief_monotone,
            "tau_k_rise_t": self.tau_k_rise_t,
            "relief_rate": self.relief_rate,
            "margin": self.limits.margin,
            "margin_short_t": self.margin_short_t,
            "rate_violation_t": self.rate_violation_t,
            "plan_time": self.plan_time,
            "limits": self.limits.to_dict(),
        }

    @property
    def max_step_change(self) -> float | None:
        """Largest change of any tension between consecutive samples [N] (None when no
        two consecutive samples are found)."""
        d = np.max(np.abs(np.diff(self.tau, axis=0)), axis=1) if self.samples > 1 else []
        d = np.asarray(d)[np.isfinite(d)]
        return float(d.max()) if d.size else None

    @property
    def tau_k_rise(self) -> float:
        """How far tau_k climbs back above its lowest value so far along the plan [N]
        (0: never; a rise presses a caught hand again)."""
        return tau_rise_again(self.t, self.tau[:, self.index])[0]

    @property
    def relief_monotone(self) -> bool:
        """tau_k never rises more than ``MONO_TOL`` (1e-6 N) above its lowest value so
        far, from the flag to the end of the plan (docs/release.md, "Relief")."""
        return self.tau_k_rise <= MONO_TOL

    @property
    def tau_k_rise_t(self) -> float | None:
        """First sample time [s] where tau_k is more than ``MONO_TOL`` above its lowest
        value so far, or None (the relief is monotone)."""
        return first_rise(self.t, self.tau[:, self.index], MONO_TOL)

    def columns(self) -> list[str]:
        """Column names of the CSV/JSON table: the release's set
        (:func:`cdpr_ws.plan_table.plan_columns`)."""
        return plan_columns(self.m, self.kinematics.gamma_ff is not None)

    def table(self) -> np.ndarray:
        """(N, len(columns())) float table (found as 0/1)."""
        n = self.samples
        rates = np.zeros((n, 3))
        return plan_table(
            t=self.t,
            s=self.s,
            t_max_k=self.t_max_k,
            tau=self.tau,
            lam=self.lam,
            found=self.found_samples,
            pose=self.pose,
            velocity=np.hstack([self.velocity, rates]),
            acceleration=np.hstack([self.acceleration, rates]),
            kin=self.kinematics,
        )

    def csv_comments(self) -> list[str]:
        """The ``#`` lines above the CSV header (:func:`cdpr_ws.plan_table.plan_comments`)."""
        if self.target_pose is None:
            target = "none reached"
        elif self.moved:
            target = (
                "retreat to [x y z roll pitch yaw] [m, rad] "
                f"{' '.join(repr(float(v)) for v in self.target_pose)} (in RSFW_{self.cable})"
            )
        else:
            target = "in place (the start is in RSFW_k)"
        lim = self.limits
        return plan_comments(
            title="cdpr_ws retreat plan (format cdpr_ws.retreat/1; docs/release.md)",
            robot_name=self.robot_name,
            robot_digest=self.robot_digest,
            cable=self.cable,
            start_pose=self.start_pose,
            target=target,
            sampling=f"uniform, t_i = i dt (dt = {lim.dt:g} s), one row per controller period",
            limits=[
                *tension_limits(self.t_min, self.t_max),
                f"motion: v_max {lim.v_max:g} m/s, a_max {lim.a_max:g} m/s^2, j_max "
                f"{lim.j_max:g} m/s^3 (used at {self.accel_scale:g} of a_max and j_max)",
                f"profile: {self.profile.name}, rise {self.profile.rise:g} s",
            ],
            outcome="found" if self.found else f"not found: {self.reason}",
        )

    def to_csv(self, path: str | Path) -> Path:
        """``#`` lines (:meth:`csv_comments`), the header row, then one row per sample
        (shortest round-trip floats). Atomic."""
        text = cdpr_io.csv_table(self.columns(), self.table(), comments=self.csv_comments())
        return _atomic_write_text(Path(path), text)

    def to_json(self, path: str | Path) -> Path:
        """{format, robot, cable, retreat (the summary), columns, data, columns_doc}."""
        table = self.table()
        data = {}
        for j, name in enumerate(self.columns()):
            col = table[:, j]
            data[name] = (
                [bool(v) for v in col]
                if name == "found"
                else [float(v) if math.isfinite(v) else None for v in col]
            )
        obj = {
            "format": "cdpr_ws.retreat/1",
            "robot": self.robot_name,
            "robot_digest": self.robot_digest,
            "cable": self.cable,
            "start_pose": self.start_pose.tolist(),
            "retreat": self.summary(),
            "t_min": self.t_min.tolist(),
            "t_max": self.t_max.tolist(),
            "columns": self.columns(),
            "columns_doc": COLUMNS_DOC,
            "data": data,
        }
        return _atomic_write_text(Path(path), cdpr_io.dumps_json(obj, indent=1))

    def save(self, path: str | Path) -> Path:
        """Write by extension: .csv or .json."""
        path = Path(path)
        writers = {".csv": self.to_csv, ".json": self.to_json}
        if path.suffix.lower() not in writers:
            raise InputError(f"{path}: unknown retreat output format; use .csv or .json")
        return writers[path.suffix.lower()](path)


def _atomic_write_text(path: Path, text: str) -> Path:
    """cdpr_ws.io's atomic write, with OSError turned into a one-line InputError."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: folder {folder} does not exist")
    try:
        return cdpr_io.write_text(path, text)
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from err


# -------------------------------------------------------------------- planner
def _first_from(t: np.ndarray, ok: np.ndarray) -> float | None:
    """First time from which ``ok`` holds until the last sample (None if not at the end)."""
    if ok.size == 0 or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def _relief(t, mu, tau_k0: float, rate: float, lo_k: float, hi_k: float, pointwise=False):
    """(lower (N,), upper (N,), ramp (N,), monotone): cable k's bounds of the relief
    schedule, and whether they are the non-increasing ones.

    ``need`` is the suffix maximum of mu (the smallest tension cable k can have at each
    sample, NaN taken as t_min,k), floored at t_min,k: the lowest value a non-increasing
    tau_k can take at t_j, since it must still be above every later mu. ``ramp`` falls
    from the flag tension tau_k0 at ``rate`` [N/s] to t_min,k. Then

        lower(t) = need(t),  upper(t) = max(ramp(t), need(t) + eps)

    (upper = ramp where need = t_min,k), sample 0 at the nominal bounds (the flag). Both
    are non-increasing. When need exceeds tau_k0 somewhere, no non-increasing tau_k
    exists along this motion (nor when need exceeds the largest tension cable k can
    have somewhere: the caller then asks for ``pointwise``): then lower = t_min,k and
    upper = max(ramp, mu + eps) pointwise (the lowest feasible bound), and the plan
    says that tau_k rises.
    """
    m = np.where(np.isnan(mu), lo_k, mu)
    need = np.maximum(np.maximum.accumulate(m[::-1])[::-1], lo_k)
    ramp = np.maximum(tau_k0 - rate * t, lo_k)
    if pointwise or np.any(need[1:] > tau_k0 + MONO_TOL):  # tau_k must rise
        lower = np.full_like(need, lo_k)
        upper = np.where(m > lo_k, np.maximum(ramp, m + SCHEDULE_EPS), ramp)
        upper = np.where(np.isnan(mu), hi_k, np.minimum(upper, hi_k))
        upper[0] = hi_k
        return lower, upper, ramp, False
    lower = need.copy()
    upper = np.where(need > lo_k, np.maximum(ramp, need + SCHEDULE_EPS), ramp)
    upper = np.minimum(np.maximum(upper, lower), hi_k)
    lower[0], upper[0] = lo_k, hi_k
    return lower, upper, ramp, True


@dataclass(frozen=True)
class _Ctx:
    """What every candidate of one plan shares: the cable, the orientation, the bounds
    (nominal and shrunk by the margin on every other cable), the flag tension and the
    relief rate."""

    robot: Any
    k: int
    rpy: np.ndarray
    rot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_m: np.ndarray
    hi_m: np.ndarray
    tau_k0: float
    rate: float
    min_duration: float

    def mu(self, pos: np.ndarray, acc: np.ndarray):
        """(statically feasible (n,), the margin kept (n,), mu of cable k (n,)) at
        positions (n, 3) with accelerations (n, 3) of one trajectory: mu with the shrunk
        bounds up to the first sample where they leave no feasible set, then with the
        nominal ones."""
        sfw, low = _margins(self.robot, pos, self.rpy, self.rot, acc, self.lo, self.hi)
        feas = sfw >= -FEAS_TOL
        if np.array_equal(self.lo_m, self.lo) and np.array_equal(self.hi_m, self.hi):
            return feas, feas.copy(), low[:, self.k]
        sfw_m, low_m = _margins(self.robot, pos, self.rpy, self.rot, acc, self.lo_m, self.hi_m)
        keep = feas & (sfw_m >= -FEAS_TOL) & np.isfinite(low_m[:, self.k])
        # kept up to the first sample where it cannot be, then the nominal bounds: one
        # switch, to a larger feasible set, not bounds that flicker along the path
        keep = np.logical_and.accumulate(keep)
        return feas, keep, np.where(keep, low_m[:, self.k], low[:, self.k])


def _nominal(profile: ReleaseProfile, t: np.ndarray, lo_k: float, hi_k: float):
    """(s (N,), b (N,)): the rise of the profile, then held at 1."""
    s = np.asarray(profile(np.minimum(t, profile.rise)), dtype=float)
    return s, hi_k - s * (hi_k - lo_k)


class _Line:
    """A straight translation from p0 to p1 with its double-S time law."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray, lim: RetreatLimits, scale: float):
        self.p0, self.p1 = p0, p1
        d = p1 - p0
        self.length = float(np.linalg.norm(d))
        self.dir = d / self.length if self.length > 0 else np.zeros(3)
        self.a_peak = lim.a_max * scale
        self.law = double_s(self.length, lim.v_max, lim.a_max * scale, lim.j_max * scale)
        self.motion_time = float(self.law[0].sum())

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, sd, sdd = _sample_law(*self.law, self.length, t)
        return (
            self.p0 + s[:, None] * self.dir,
            sd[:, None] * self.dir,
            sdd[:, None] * self.dir,
        )


class _Path:
    """Straight segments in sequence, each rest to rest (a grid path, shortcut)."""

    def __init__(self, segments: list[_Line]):
        self.segments = segments
        self.p0, self.p1 = segments[0].p0, segments[-1].p1
        self.length = float(sum(seg.length for seg in segments))
        self.starts = np.cumsum([0.0] + [seg.motion_time for seg in segments])
        self.motion_time = float(self.starts[-1])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = t.shape[0]
        pos, vel, acc = np.empty((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        pos[:] = self.p1
        idx = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments))
        for i, seg in enumerate(self.segments):
            sel = idx == i
            if sel.any():
                pos[sel], vel[sel], acc[sel] = seg.sample(t[sel] - self.starts[i])
        return pos, vel, acc


GRID_FREE_MARGIN = 2.0
"""Smallest static SFW margin [N] of a grid point the fallback grid path may cross."""

_FIELDS: dict[tuple, np.ndarray] = {}


def _distance_field(robot, rpy, lim: RetreatLimits, k: int):
    """(grid, positions, free mask, BFS steps to the nearest target (-1: unreachable))
    over the free grid points (26-neighbourhood); cached per robot, orientation, cable."""
    from scipy.ndimage import binary_dilation

    grid, pos, sfw, rsfw = _target_grid(robot, rpy, lim.target_step)
    key = (*_bounds_key(robot), tuple(np.round(rpy, 12)), lim.target_step, lim.target_margin, k)
    with _TARGETS_LOCK:
        field = _FIELDS.get(key)
    free = (sfw >= GRID_FREE_MARGIN).reshape(grid.shape)
    if field is None:
        target = free & (rsfw[:, k] >= lim.target_margin).reshape(grid.shape)
        field = np.full(grid.shape, -1, dtype=np.int32)
        field[target] = 0
        front, d = target, 0
        ball = np.ones((3, 3, 3), dtype=bool)
        while front.any():
            d += 1
            front = binary_dilation(front, ball) & free & (field < 0)
            field[front] = d
        with _TARGETS_LOCK:
            if len(_FIELDS) > 64:
                _FIELDS.clear()
            _FIELDS[key] = field
    return grid, pos, free, field


def _grid_path(ctx: _Ctx, p0, lim, scale) -> _Path | None:
    """The fallback: descend the BFS field from a grid point near the start to a target,
    then shortcut greedily (farthest node reachable by a feasible straight segment)."""
    robot, rpy, k = ctx.robot, ctx.rpy, ctx.k
    grid, pos, _, field = _distance_field(robot, rpy, lim, k)
    shape = grid.shape
    flat = field.reshape(-1)
    reach = np.nonzero(flat > 0)[0]
    if reach.size == 0:
        return None
    dist = np.linalg.norm(pos[reach] - p0, axis=1)
    order = reach[np.argsort(dist)[:8]]

    def feasible(a: np.ndarray, b: np.ndarray) -> bool:
        return _coarse_check(ctx, _Line(a, b, lim, scale))[0]

    offsets = np.array(
        [
            (i, j, m)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for m in (-1, 0, 1)
            if (i, j, m) != (0, 0, 0)
        ]
    )
    for start in order:
        if not feasible(p0, pos[start]):
            continue
        ijk = np.array(np.unravel_index(start, shape))
        nodes = [int(start)]
        while field[tuple(ijk)] > 0:
            nb = ijk + offsets
            inside = np.all((nb >= 0) & (nb < np.array(shape)), axis=1)
            nb = nb[inside]
            vals = field[nb[:, 0], nb[:, 1], nb[:, 2]]
            down = nb[vals == field[tuple(ijk)] - 1]
            ijk = down[0]
            nodes.append(int(np.ravel_multi_index(tuple(ijk), shape)))
        points = [p0] + [pos[i] for i in nodes]
        segments: list[_Line] = []
        cur = 0
        while cur < len(points) - 1:
            nxt = cur + 1
            for j in range(len(points) - 1, cur + 1, -1):
                if feasible(points[cur], points[j]):
                    nxt = j
                    break
            else:
                if not feasible(points[cur], points[nxt]):
                    break
            segments.append(_Line(points[cur], points[nxt], lim, scale))
            cur = nxt
        else:
            return _Path(segments)
    return None


def _margins(robot, pos, rpy, rot, acc, lo=None, hi=None):
    """(margin_sfw (n,), min_tension_k for every cable (n, m)) at positions (n, 3) with
    accelerations (n, 3), with the bounds lo, hi (m,) [N] (default the robot's)."""
    n = pos.shape[0]
    poses = np.hstack([pos, np.broadcast_to(rpy, (n, 3))])
    w = inertial_wrench(robot, rot, acc)
    _, _, tau_p, nb, ok = _decompose(robot, poses, w)
    sfw = np.full(n, -np.inf)
    low = np.full((n, robot.m), np.nan)
    if ok.any():
        a, _, c = polygon_margins(
            tau_p[ok],
            nb[ok],
            robot.t_min if lo is None else lo,
            robot.t_max if hi is None else hi,
        )
        sfw[ok], low[ok] = a, c
    return sfw, low


def _times(duration: float, dt: float) -> np.ndarray:
    n = math.ceil(duration / dt - 1e-9) + 1
    return np.arange(max(n, 2)) * dt


def plan_retreat(
    robot: Any,
    pose: object,
    cable: int,
    limits: RetreatLimits | None = None,
    *,
    profile: ReleaseProfile | None = None,
    f_adm: float | None = None,
    es: float | None = None,
) -> RetreatPlan:
    """Plan the retreat and release of ``cable`` from ``pose`` (module docstring).

    Args:
        robot: a Robot with m = 8 cables (redundancy 2).
        pose: (6,) start pose [m, rad], at rest, in the SFW.
        cable: the caught cable, 1..m.
        limits: :class:`RetreatLimits` (default: its documented defaults).
        profile: release profile; only its rise is used (default: trapezoid, rise 0.2 s,
            as ``cdpr-ws release``).
        f_adm: admissible contact force [N] (default
            :func:`cdpr_ws.collision.admissible_force` for the robot's cable).
        es: stiffness product of the detection threshold [N] (default the robot's
            ``cable.es_calibrated``).

    Returns:
        A :class:`RetreatPlan`; ``found`` False with a ``reason`` when no target is
        reachable within the SFW.

    Raises:
        InputError: the robot is not 8-cable, the cable or limits are malformed, or the
            pose is not in the SFW.
    """

    t_start = time.perf_counter()
    if getattr(robot, "redundancy", None) != 2:
        raise InputError(
            f"retreat planning needs redundancy 2 (m = 8 cables); robot "
            f"{getattr(robot, 'name', robot)!r} has m = {getattr(robot, 'm', '?')}"
        )
    lim = RetreatLimits() if limits is None else limits
    if not isinstance(lim, RetreatLimits):
        raise InputError(f"limits: expected a RetreatLimits, got {lim!r}")
    prof = make_profile("trapezoid", 0.2, 0.2, 0.2) if profile is None else profile
    if not isinstance(prof, ReleaseProfile):
        raise InputError(f"profile: expected a ReleaseProfile, got {prof!r}")
    m = robot.m
    k = _cable_index(cable, m)
    x = as_poses(pose, name="pose")
    if x.shape[0] != 1:
        raise InputError(f"pose: expected one pose (6,), got {x.shape[0]} poses")
    x0 = x[0]
    p0, rpy = x0[:3].copy(), x0[3:].copy()
    rot = rotation_matrix(*rpy)
    lo, hi = np.asarray(robot.t_min, float), np.asarray(robot.t_max, float)
    if not math.isfinite(hi[k]):
        raise InputError(f"t_max of released cable {k + 1} must be finite, got {hi[k]!r}")
    sfw0, low0 = _margins(robot, p0[None, :], rpy, rot, np.zeros((1, 3)))
    if not sfw0[0] >= -FEAS_TOL:
        raise InputError(
            f"pose {x0.tolist()}: outside the SFW of robot {robot.name!r} (margin "
            f"{sfw0[0]:.4g} N): no equilibrium to retreat from"
        )
    mu0 = float(low0[0, k])
    f_adm_v = (
        admissible_force(cable_diameter=robot.cable.diameter) if f_adm is None else float(f_adm)
    )
    es_v = float(robot.cable.es_calibrated if es is None else es)
    # the bounds with the margin on every other cable (cable k goes down to t_min,k)
    lo_m, hi_m = lo + lim.margin, hi - lim.margin
    lo_m[k], hi_m[k] = lo[k], hi[k]
    # the flag: the tensions at rest at the start (with the margin where it is kept)
    start = solve_tensions(robot, x, None, lo_m, hi_m, method="polygon", codegen=True)
    if not start.found[0]:
        start = solve_tensions(robot, x, None, lo, hi, method="polygon", codegen=True)
    tau_k0 = float(start.tau[0, k])
    _, _, _, nb0, _ = _decompose(robot, x, inertial_wrench(robot, rot, np.zeros((1, 3))))
    rate = RELIEF_SHARE * lim.tau_rate / _coupling(nb0[0], k)
    min_duration = max(prof.rise, (tau_k0 - lo[k]) / rate)
    ctx = _Ctx(robot, k, rpy, rot, lo, hi, lo_m, hi_m, tau_k0, rate, min_duration)

    def finish(line: _Line | _Path | None, found: bool, reason: str, tried: int, scale: float):
        """The plan along ``line``; where the rate limit cannot be kept during the relief
        ramp (a vertex of the polygon moves the other cables faster than tau_k), the
        ramp is run at half the rate, up to RELIEF_TRIES times."""
        plan = None
        for i in range(RELIEF_TRIES):
            plan = plan_at(line, found, reason, tried, scale, rate / 2**i)
            v = plan.rate_violation_t
            if v is None or v > (tau_k0 - lo[k]) / plan.relief_rate + 10 * lim.dt:
                break
        return plan

    def plan_at(line, found: bool, reason: str, tried: int, scale: float, rate: float):
        if line is None:  # nothing reachable: an empty plan
            t = np.zeros(1)
            pos, vel, acc = p0[None, :], np.zeros((1, 3)), np.zeros((1, 3))
            motion, length = 0.0, 0.0
        else:
            motion, length = line.motion_time, line.length
            t = _times(max(motion, prof.rise, (tau_k0 - lo[k]) / rate), lim.dt)
            pos, vel, acc = line.sample(t)
        n = t.shape[0]
        poses = np.hstack([pos, np.broadcast_to(rpy, (n, 3))])
        w = inertial_wrench(robot, rot, acc)
        _, keep, mu = ctx.mu(pos, acc)
        keep[0] = keep[0] and bool(start.found[0])
        t_min_all = np.where(keep[:, None], lo_m, lo)
        t_max_all = np.where(keep[:, None], hi_m, hi)
        for mode in ("monotone", "pointwise", "profile"):
            pointwise = mode != "monotone"
            lower, sched, ramp, mono = _relief(t, mu, tau_k0, rate, lo[k], hi[k], pointwise)
            if mode == "profile":  # the schedule before the relief: the profile's rise
                _, b = _nominal(prof, t, lo[k], hi[k])
                with np.errstate(invalid="ignore"):
                    raised = np.minimum(hi[k], np.maximum(b, mu + SCHEDULE_EPS))
                    sched = np.where(np.isnan(mu), hi[k], np.where(mu <= lo[k], b, raised))
                ramp = b
            t_min_all[:, k] = lower
            t_max_all[:, k] = sched
            res = solve_tensions(
                robot, poses, w, t_min_all, t_max_all, method="polygon", codegen=True
            )
            if res.found.all():  # else need is above what cable k can carry somewhere
                break
        span = tau_k0 - lo[k]
        s = np.clip((tau_k0 - ramp) / span, 0.0, 1.0) if span > 0 else np.ones(n)
        monotone_possible = mono and mode != "profile"
        if monotone_possible and res.found.all():
            # the bound on the running minimum of the first pass's tau_k: each sample's
            # optimum then lies on it (a convex problem cut through its optimum), so
            # tau_k is that running minimum, non-increasing (>= lower, which is); eps
            # above lower, so that no polygon shrinks to a single vertex
            floor = np.where(lower > lo[k], lower + SCHEDULE_EPS, lower)
            cap = np.maximum(np.minimum.accumulate(res.tau[:, k]), floor)
            t_max_all[:, k] = sched = np.minimum(sched, cap)
            sched[0] = t_max_all[0, k] = hi[k]
            res = solve_tensions(
                robot, poses, w, t_min_all, t_max_all, method="polygon", codegen=True
            )
        fs = res.found.copy()
        tau = clamp_to_bounds(res.tau, t_min_all, t_max_all)
        tau, lam, residual, violation_t = rate_limit_plan(
            robot,
            t,
            poses,
            w,
            t_min_all,
            t_max_all,
            tau,
            res.lam,
            res.residual,
            lim.tau_rate,
            monotone=k if monotone_possible else None,
        )
        tau_k = tau[:, k]
        with np.errstate(invalid="ignore"):
            released = _first_from(t, fs & (tau_k <= lo[k] + lim.release_tol))
        tau_ff = float(tau[0, k]) if fs[0] else float("nan")
        tau_adm = (
            float(tension_threshold(tau_ff, f_adm_v, es_v)) if math.isfinite(tau_ff) else math.nan
        )
        with np.errstate(invalid="ignore"):
            half = _first_from(t, fs & (tau_k <= 0.5 * tau_adm))
        ok = found and bool(fs.all()) and released is not None
        if found and not ok:
            reason = "the sampled plan has an infeasible sample"
        kin = plan_kinematics(robot, poses, tau)
        short = np.nonzero(~keep)[0]
        return RetreatPlan(
            found=ok,
            reason="" if ok else reason,
            robot_name=robot.name,
            robot_digest=robot.digest(),
            cable=k + 1,
            start_pose=x0.copy(),
            target_pose=None if line is None else np.concatenate([line.p1, rpy]),
            moved=line is not None and line.length > 0,
            limits=lim,
            profile=prof,
            accel_scale=scale,
            t=t,
            pose=poses,
            velocity=vel,
            acceleration=acc,
            w_ext=w,
            s=s,
            t_max_k_nominal=ramp,
            mu=mu,
            t_max_k=sched,
            tau=tau,
            lam=lam,
            found_samples=fs,
            residual=residual,
            t_min=lo.copy(),
            t_max=hi.copy(),
            min_tau_k_start=mu0,
            motion_time=motion,
            path_length=length,
            duration=float(t[-1]),
            time_to_release=released,
            tau_adm=tau_adm,
            tau_half=0.5 * tau_adm,
            time_to_half_f_adm=half,
            f_adm=f_adm_v,
            es=es_v,
            tried=tried,
            plan_time=time.perf_counter() - t_start,
            kinematics=kin,
            rate_violation_t=violation_t,
            waypoints=None if line is None else _waypoints(line, rpy),
            t_min_k=lower,
            relief_rate=rate,
            margin_short_t=float(t[short[0]]) if short.size else None,
        )

    if mu0 <= lo[k]:  # inside RSFW_k (or the full release is feasible): release in place
        return finish(_Line(p0, p0, lim, 1.0), True, "", 0, 1.0)

    cand = retreat_targets(robot, k + 1, rpy, step=lim.target_step, margin=lim.target_margin)
    diff = cand - p0
    dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    near = dist <= lim.max_distance
    cand, dist = cand[near], dist[near]
    if cand.shape[0] == 0:
        where = "" if math.isinf(lim.max_distance) else f" within {lim.max_distance:g} m"
        return finish(
            None,
            False,
            f"no pose of RSFW_{k + 1} (margin >= {lim.target_margin:g} N) in the SFW{where} "
            f"at orientation {rpy.tolist()}; only a partial release in place, to "
            f"{mu0:.4g} N, is possible",
            0,
            1.0,
        )
    if dist.shape[0] > lim.max_tries:
        part = np.argpartition(dist, lim.max_tries - 1)[: lim.max_tries]
    else:
        part = np.arange(dist.shape[0])
    order = part[np.argsort(dist[part], kind="stable")]
    tried = 0
    fallback: RetreatPlan | None = None
    for scale in ACCEL_SCALES:
        # the key: tau_k non-increasing first, the margin kept, then the release time
        best: tuple[tuple, _Line] | None = None
        feasible = 0
        for idx in order:
            tried += 1
            line = _Line(p0, cand[idx], lim, scale)
            ok, t_rel, mono, kept = _coarse_check(ctx, line)
            if not ok:
                continue
            feasible += 1
            key = (not mono, not kept, t_rel, line.motion_time)  # margin: within a scale
            if best is None or key < best[0]:
                best = (key, line)
            if feasible >= lim.candidates and best[0][:2] == (False, False):
                break
        if best is not None:
            plan = finish(best[1], True, "", tried, scale)
            if plan.found and plan.relief_monotone:  # no slower motion for the margin
                return plan
            if plan.found and (fallback is None or _worse(fallback, plan)):
                fallback = plan
    if fallback is not None:  # found, but with a rise of tau_k or a margin short: said
        return fallback
    for scale in ACCEL_SCALES:  # no straight line: a path on the grid
        path = _grid_path(ctx, p0, lim, scale)
        if path is not None and np.linalg.norm(path.p1 - p0) <= lim.max_distance:
            plan = finish(path, True, "", tried, scale)
            if plan.found:
                return plan
    return finish(
        None,
        False,
        f"no statically feasible path from the pose to RSFW_{k + 1}: no straight line to "
        f"the {len(order)} nearest targets and no grid path through SFW points of margin "
        f">= {GRID_FREE_MARGIN:g} N (accelerations down to {ACCEL_SCALES[-1]:g} a_max); "
        f"only a partial release in place, to {mu0:.4g} N, is possible",
        tried,
        ACCEL_SCALES[-1],
    )


def _coupling(nb: np.ndarray, k: int) -> float:
    """max_i |N_i . N_k| / |N_k|^2 (>= 1): how fast any tension moves per unit change of
    tau_k when cable k's bound alone moves the minimum-norm optimum (lambda along N_k)."""
    nk2 = float(nb[k] @ nb[k])
    if not nk2 > 0.0:
        return 1.0
    return max(1.0, float(np.max(np.abs(nb @ nb[k]))) / nk2)


def _worse(a: RetreatPlan, b: RetreatPlan) -> bool:
    """Plan a is worse than plan b: tau_k rises in a and not in b, or both alike and a
    loses the margin where b does not."""
    ka = (not a.relief_monotone, a.margin_short_t is not None)
    kb = (not b.relief_monotone, b.margin_short_t is not None)
    return ka > kb


def _waypoints(line: _Line | _Path, rpy: np.ndarray) -> np.ndarray:
    segs = line.segments if isinstance(line, _Path) else [line]
    pts = [segs[0].p0] + [seg.p1 for seg in segs]
    return np.hstack([np.array(pts), np.broadcast_to(rpy, (len(pts), 3))])


COARSE_DT = 0.01
"""Time step [s] of the release-time estimate that ranks the candidate targets."""


def _coarse_check(ctx: _Ctx, line: _Line) -> tuple[bool, float, bool, bool]:
    """(every COARSE_DT sample of the trajectory statically feasible under its own
    gravity + inertia wrench, the time [s] from which the relief schedule stays at
    t_min,k, tau_k can be non-increasing (need(0) <= tau_k0), the margin is kept at
    every sample)."""
    t = _times(max(line.motion_time, ctx.min_duration), COARSE_DT)
    pos, _, acc = line.sample(t)
    feas, keep, mu = ctx.mu(pos, acc)
    if not feas.all():
        return False, math.inf, False, False
    lo_k, hi_k = ctx.lo[ctx.k], ctx.hi[ctx.k]
    _, upper, _, mono = _relief(t, mu, ctx.tau_k0, ctx.rate, lo_k, hi_k)
    with np.errstate(invalid="ignore"):
        r = _first_from(t, upper <= lo_k)
    return True, math.inf if r is None else r, mono, bool(keep.all())
