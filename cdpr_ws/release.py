"""Safe release of a collided cable (paper section 6.2-6.3, Fig. 22-24).

When cable k is caught on an operator, the controller lowers its upper tension bound
along a release profile s(t) in [0, 1] (post-collision time t [s]):

    t_max,k(t) = t_max,k - s(t) (t_max,k - t_min,k),

while the other bounds stay put. The tension distribution (paper Eq. 19) then moves
cable k's load onto the other cables at the same pose, and the feasibility polygon
(:mod:`cdpr_ws.polygon`) loses area as cable k's max line slides onto its min line.

Pieces:
    * profiles: :func:`trapezoid` and :func:`smooth` (C^1 smoothstep or C^2
      smootherstep), cheap at a scalar t and vectorised over arrays;
    * :class:`ReleaseBounds`: the bound vector t_max(t) (m,) for the real-time
      controller, one call per period;
    * :func:`release_trajectory`: the whole plan at one pose, solved in one batched
      ``solve_tensions`` call over every time sample; with the first infeasible time
      and the smallest reachable tau_k when the pose is outside RSFW_k, and an optional
      partial release that stops the bound there;
    * :class:`ReleaseTrajectory` writers: CSV, JSON and npz (atomic).
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import io as cdpr_io
from .errors import InputError, UnknownNameError
from .feasibility import decomposed_statics
from .lambda_space import FEAS_TOL, FeasibilityPolygon, polygon_from_decomposition
from .model import as_poses
from .plan_table import (
    PLAN_COLUMNS_DOC,
    PlanKinematics,
    plan_columns,
    plan_comments,
    plan_kinematics,
    plan_table,
    tau_rise_again,
    tension_limits,
)
from .tension import build_problem, clamp_to_bounds, solve_tensions
from .tension.rate import (
    MONO_TOL,
    RATE_TOL,
    TAU_RATE,
    limit_tension_rate,
    step_excess,
    tau_k_rises,
)

__all__ = [
    "ISO_TRANSIENT_LIMIT",
    "PROFILES",
    "IsoTransientWarning",
    "ReleaseBounds",
    "ReleaseProfile",
    "ReleaseTrajectory",
    "make_profile",
    "release_trajectory",
    "smooth",
    "tension_lipschitz_bound",
    "trapezoid",
]

ISO_TRANSIENT_LIMIT = 0.5
"""Longest transient contact [s] before a contact counts as quasi-static (clamping),
ISO/TS 15066, as cited in the paper (section 6.2, footnote 8)."""

MAX_SAMPLES = 2_000_000
"""Largest number of time samples a release trajectory may have."""

PROFILES = ("trapezoid", "smooth")


class IsoTransientWarning(UserWarning):
    """rise + hold of a release profile exceeds the ISO/TS 15066 500 ms transient limit."""


# ------------------------------------------------------------------------- profiles
def _shape_scalar(x: float, kind: str) -> float:
    if kind == "linear":
        return x
    if kind == "smoothstep":
        return x * x * (3.0 - 2.0 * x)
    return min(1.0, x * x * x * (x * (6.0 * x - 15.0) + 10.0))  # rounding can exceed 1


def _check_duration(value: object, name: str, *, positive: bool) -> float:
    if isinstance(value, bool):
        raise InputError(f"{name}: expected a duration in seconds, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected a duration in seconds, got {value!r}") from err
    if not math.isfinite(v):
        raise InputError(f"{name}: must be finite, got {v!r} s")
    if positive and v <= 0.0:
        raise InputError(f"{name}: must be > 0 s, got {v!r} s")
    if v < 0.0:
        raise InputError(f"{name}: must be >= 0 s, got {v!r} s")
    return v


@dataclass(frozen=True)
class ReleaseProfile:
    """A release profile s(t) in [0, 1] of the post-collision time t [s].

    s = 0 for t <= 0 (before the collision), rises to 1 over ``rise``, holds 1 for
    ``hold`` while the cable is cleared, falls back to 0 over ``fall``, then stays 0.
    Build one with :func:`trapezoid` or :func:`smooth`.

    Attributes:
        rise: rise time [s], > 0.
        hold: hold time [s], >= 0.
        fall: fall time [s], > 0.
        shape: ``"linear"`` (trapezoid, C^0), ``"smoothstep"`` (3x^2 - 2x^3, C^1) or
            ``"smootherstep"`` (6x^5 - 15x^4 + 10x^3, C^2).

    Construction warns (:class:`IsoTransientWarning`) when rise + hold exceeds
    ISO_TRANSIENT_LIMIT = 0.5 s.
    """

    rise: float
    hold: float
    fall: float
    shape: str = "linear"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rise", _check_duration(self.rise, "rise", positive=True))
        object.__setattr__(self, "hold", _check_duration(self.hold, "hold", positive=False))
        object.__setattr__(self, "fall", _check_duration(self.fall, "fall", positive=True))
        if self.shape not in ("linear", "smoothstep", "smootherstep"):
            raise UnknownNameError(
                "profile shape", str(self.shape), ("linear", "smoothstep", "smootherstep")
            )
        if not math.isfinite(self.rise + self.hold + self.fall):
            raise InputError(
                f"release profile: rise + hold + fall overflows ({self.rise!r} + "
                f"{self.hold!r} + {self.fall!r} s); use finite, smaller durations"
            )
        if self.rise + self.hold > ISO_TRANSIENT_LIMIT:
            warnings.warn(
                f"release profile: rise + hold = {self.rise + self.hold:g} s exceeds the "
                f"{ISO_TRANSIENT_LIMIT * 1000:g} ms transient-contact limit of ISO/TS 15066",
                IsoTransientWarning,
                stacklevel=3,
            )

    @property
    def name(self) -> str:
        """``"trapezoid"`` or ``"smooth"``."""
        return "trapezoid" if self.shape == "linear" else "smooth"

    @property
    def duration(self) -> float:
        """rise + hold + fall [s]; s(t) = 0 from then on."""
        return self.rise + self.hold + self.fall

    @property
    def max_rate(self) -> float:
        """max |ds/dt| [1/s]: 1/min(rise, fall) times the shape's peak slope."""
        peak = {"linear": 1.0, "smoothstep": 1.5, "smootherstep": 1.875}[self.shape]
        return peak / min(self.rise, self.fall)

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """s(t) [-]; a float for a scalar t [s], an array for an array."""
        if isinstance(t, (float, int)) and not isinstance(t, bool):
            return self._scalar(float(t))
        return self._array(np.asarray(t, dtype=float))

    def _scalar(self, t: float) -> float:
        if t <= 0.0:
            return 0.0
        if t < self.rise:
            return _shape_scalar(t / self.rise, self.shape)
        t1 = self.rise + self.hold
        if t <= t1:
            return 1.0
        if t < t1 + self.fall:
            return _shape_scalar(1.0 - (t - t1) / self.fall, self.shape)
        return 0.0

    def _phase(self, t: np.ndarray) -> np.ndarray:
        """The argument x in [0, 1] of the shape function at t (1 while holding)."""
        t1 = self.rise + self.hold
        # a tiny rise or fall overflows t / rise to inf, which the clip maps to 1
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x_rise = np.clip(t / self.rise, 0.0, 1.0)
            x_fall = np.clip(1.0 - (t - t1) / self.fall, 0.0, 1.0)
        return np.where(t <= t1, x_rise, x_fall)

    def _array(self, t: np.ndarray) -> np.ndarray:
        x = self._phase(t)
        if self.shape == "linear":
            return x
        if self.shape == "smoothstep":
            return x * x * (3.0 - 2.0 * x)
        return np.minimum(1.0, x * x * x * (x * (6.0 * x - 15.0) + 10.0))

    def rate(self, t: float | np.ndarray) -> float | np.ndarray:
        """ds/dt [1/s]; at the trapezoid's corners the right derivative."""
        ta = np.asarray(t, dtype=float)
        t1 = self.rise + self.hold
        up = (ta >= 0.0) & (ta < self.rise)
        dn = (ta >= t1) & (ta < t1 + self.fall)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            x = np.where(up, ta / self.rise, 1.0 - (ta - t1) / self.fall)
            if self.shape == "linear":
                d = np.ones_like(x)
            elif self.shape == "smoothstep":
                d = 6.0 * x * (1.0 - x)
            else:
                d = 30.0 * x * x * (x - 1.0) ** 2
            out = np.where(up, d / self.rise, np.where(dn, -d / self.fall, 0.0))
        return float(out) if out.ndim == 0 else out

    def time_at(self, s: float) -> float:
        """The first time [s] in [0, rise] where s(t) reaches ``s`` in [0, 1].

        Exact for the trapezoid (t = s * rise); by bisection on the monotone rise
        otherwise (to 1e-15 relative).
        """
        s = float(s)
        if not 0.0 <= s <= 1.0:
            raise InputError(f"s must be in [0, 1], got {s!r}")
        if self.shape == "linear":
            return s * self.rise
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if _shape_scalar(mid, self.shape) < s:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-16:
                break
        return hi * self.rise

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters."""
        return {
            "profile": self.name,
            "shape": self.shape,
            "rise": self.rise,
            "hold": self.hold,
            "fall": self.fall,
        }


def trapezoid(rise: float, hold: float, fall: float) -> ReleaseProfile:
    """The trapezoidal profile the paper simulates (section 6.2): linear rise [s], hold
    [s] at 1, linear fall [s]. Continuous, with kinks at the four corners."""
    return ReleaseProfile(rise, hold, fall, "linear")


def smooth(rise: float, hold: float, fall: float, order: int = 2) -> ReleaseProfile:
    """A smooth profile: smoothstep 3x^2 - 2x^3 (``order=1``, C^1) or smootherstep
    6x^5 - 15x^4 + 10x^3 (``order=2``, C^2, the default) on the rise [s] and the fall [s]."""
    if order not in (1, 2):
        raise InputError(f"smooth profile: order must be 1 (C^1) or 2 (C^2), got {order!r}")
    return ReleaseProfile(rise, hold, fall, "smoothstep" if order == 1 else "smootherstep")


def make_profile(name: str, rise: float, hold: float, fall: float) -> ReleaseProfile:
    """A profile by name (``trapezoid`` or ``smooth``), as the CLI chooses it."""
    if name == "trapezoid":
        return trapezoid(rise, hold, fall)
    if name == "smooth":
        return smooth(rise, hold, fall)
    raise UnknownNameError("release profile", str(name), PROFILES)


# ------------------------------------------------------------------ bounds for control
def _cable_index(cable: object, m: int) -> int:
    if isinstance(cable, bool) or not isinstance(cable, (int, np.integer)):
        raise InputError(f"cable: expected a cable number 1..{m}, got {cable!r}")
    if not 1 <= int(cable) <= m:
        raise InputError(f"cable: no cable {int(cable)}; cables are numbered 1..{m}")
    return int(cable) - 1


def _bounds_vector(value: object, m: int, name: str) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)).copy()
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected a number or {m} numbers [N], got {value!r}") from err
    if np.any(np.isnan(arr)):
        raise InputError(f"{name}: NaN in {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class ReleaseBounds:
    """The tension bounds during the release of one cable, for the real-time controller.

    Call it with the controller clock: ``ReleaseBounds(...)(t_clk)`` returns the upper
    bound vector t_max(t) (m,) [N] to pass to the tension solver, with

        t_max,k(t) = max(t_max,k - s(t - t_start) (t_max,k - t_min,k), floor)

    and every other entry at its nominal value. An array of times gives (N, m).

    Attributes:
        profile: the release profile s.
        cable: released cable, 1..m.
        t_min: (m,) lower bounds [N].
        t_max: (m,) nominal upper bounds [N]; t_max of the released cable must be finite.
        t_start: collision (release start) time on the caller's clock [s].
        floor: lowest bound allowed for cable k [N] (a partial release), None for t_min,k.
    """

    profile: ReleaseProfile
    cable: int
    t_min: np.ndarray
    t_max: np.ndarray
    t_start: float = 0.0
    floor: float | None = None
    _k: int = field(init=False, repr=False)
    _span: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.profile, ReleaseProfile):
            raise InputError(f"profile: expected a ReleaseProfile, got {self.profile!r}")
        hi = _bounds_vector(self.t_max, np.size(self.t_max), "t_max")
        m = hi.shape[0]
        lo = _bounds_vector(self.t_min, m, "t_min")
        k = _cable_index(self.cable, m)
        if not math.isfinite(hi[k]):
            raise InputError(f"t_max of released cable {k + 1} must be finite, got {hi[k]!r}")
        if np.any(lo > hi):
            i = int(np.argmax(lo > hi))
            raise InputError(f"t_min > t_max for cable {i + 1}: {lo[i]:g} N > {hi[i]:g} N")
        if isinstance(self.t_start, bool):
            raise InputError(f"t_start: expected a time in seconds, got {self.t_start!r}")
        try:
            t_start = float(self.t_start)
        except (TypeError, ValueError) as err:
            raise InputError(f"t_start: expected a time in seconds, got {self.t_start!r}") from err
        if not math.isfinite(t_start):
            raise InputError(f"t_start must be finite, got {self.t_start!r}")
        try:
            floor = None if self.floor is None else float(self.floor)
        except (TypeError, ValueError) as err:
            raise InputError(f"floor: expected a tension [N], got {self.floor!r}") from err
        if floor is not None and not (lo[k] - FEAS_TOL <= floor <= hi[k]):
            raise InputError(
                f"floor must be within cable {k + 1}'s bounds [{lo[k]:g}, {hi[k]:g}] N, "
                f"got {floor!r}"
            )
        lo.flags.writeable = False
        hi.flags.writeable = False
        object.__setattr__(self, "t_min", lo)
        object.__setattr__(self, "t_max", hi)
        object.__setattr__(self, "t_start", t_start)
        object.__setattr__(self, "floor", floor)
        object.__setattr__(self, "cable", k + 1)
        object.__setattr__(self, "_k", k)
        object.__setattr__(self, "_span", float(hi[k] - lo[k]))

    @property
    def index(self) -> int:
        """0-based array index of the released cable."""
        return self._k

    def t_max_k(self, t: float | np.ndarray) -> float | np.ndarray:
        """The released cable's upper bound at clock time t [s] -> [N]."""
        s = self.profile(t - self.t_start if np.ndim(t) == 0 else np.asarray(t) - self.t_start)
        hk = self.t_max[self._k] - s * self._span
        if self.floor is not None:
            hk = max(hk, self.floor) if np.ndim(hk) == 0 else np.maximum(hk, self.floor)
        return float(hk) if np.ndim(hk) == 0 else hk

    def __call__(self, t: float | np.ndarray) -> np.ndarray:
        """t_max(t): (m,) for a scalar clock time t [s], (N, m) for (N,) times [N]."""
        if isinstance(t, (float, int)) and not isinstance(t, bool):  # the 1 kHz path
            hk = self.t_max[self._k] - self.profile._scalar(float(t) - self.t_start) * self._span
            out = self.t_max.copy()
            out[self._k] = hk if self.floor is None or hk >= self.floor else self.floor
            return out
        if np.ndim(t) == 0:
            out = self.t_max.copy()
            out[self._k] = self.t_max_k(float(t))
            return out
        hk = self.t_max_k(np.asarray(t, dtype=float))
        out = np.tile(self.t_max, (hk.shape[0], 1))
        out[:, self._k] = hk
        return out


def tension_lipschitz_bound(N: object, cable: int) -> float:
    """Bound C [-] with |tau(b2) - tau(b1)|_2 <= C |b2 - b1| for cable ``cable``'s upper
    bound b, at a pose with orthonormal null-space basis ``N`` (m, 2).

    The minimum-norm lambda* is piecewise affine in b: slope 0 where the bound is
    inactive, 1 / |N_k| where it is the only active constraint (lambda* = c_k N_k /
    |N_k|^2), and 1 / (|N_k| |sin theta_kj|) where it is active together with the line
    of row j (a vertex). The largest of these bounds the slope, and |d tau| = |d lambda|
    since N has orthonormal columns. See docs/release.md.
    """
    nb = np.asarray(N, dtype=float)
    k = _cable_index(cable, nb.shape[0])
    ak = nb[k]
    nk = float(np.hypot(ak[0], ak[1]))
    if nk == 0.0:
        return 0.0  # the bound does not move lambda* at all
    others = np.delete(nb, k, axis=0)
    nj = np.hypot(others[:, 0], others[:, 1])
    det = np.abs(ak[0] * others[:, 1] - ak[1] * others[:, 0])
    ok = det > 1e-12 * nk * nj
    slopes = np.concatenate([[1.0 / nk], nj[ok] / det[ok]])
    return float(slopes.max())


# -------------------------------------------------------------------- trajectories
COLUMNS_DOC = PLAN_COLUMNS_DOC
"""Every output column with its unit (:data:`cdpr_ws.plan_table.PLAN_COLUMNS_DOC`)."""


@dataclass(frozen=True, eq=False)
class ReleaseTrajectory:
    """A planned release of one cable at one pose, sampled every dt.

    Attributes:
        robot_name: the robot's name; robot_digest: its model digest.
        pose: (6,) [m, rad].
        cable: released cable, 1..m.
        profile: the release profile.
        dt: time step [s].
        partial: the bound was floored at ``min_tau_k`` (partial release).
        t: (N,) sample times since the collision [s]: the grid i dt covering the
            profile, merged with the profile's breakpoints (0, rise, rise + hold,
            rise + hold + fall) and ``release_limit_t``; sorted and unique
            (:func:`release_times`).
        s: (N,) s(t) [-].
        t_max_k: (N,) applied upper bound of cable k [N].
        t_max_k_nominal: (N,) the bound before the partial floor [N].
        tau: (N, m) tensions [N], NaN where not found.
        lam: (N, 2) lambda [N], NaN where not found.
        found: (N,) bool.
        residual: (N,) |W tau + w_ext| [N, N m].
        gamma_ff: (N, m) feed-forward torques r_d tau [N m], or None without a drive.
        drum_radius: (m,) [m] or None.
        tau_p: (m,) pseudo-inverse tensions at the pose [N]; N: (m, 2) null-space basis.
        t_min, t_max: (m,) nominal bounds [N].
        w_ext: (6,) external wrench used [N, N m] (gravity when none was given).
        min_tau_k: smallest tension of cable k over the feasible set at the pose with
            the nominal bounds [N] (exact LP over the polygon's vertices); NaN when the
            pose is not statically feasible at all.
        inside_rsfw: the pose is in the workspace's RSFW_k (:mod:`cdpr_ws.feasibility`):
            feasible with cable k's bounds [0, 0], i.e. tau_k = 0 is reachable while the
            other cables stay within their bounds. For t_min,k = 0 this is the same as
            ``full_release_feasible``; for t_min,k > 0 it implies the full release
            (tau_k = t_min,k, by convexity, at a statically feasible pose) but not
            conversely.
        release_limit_t: first time [s] at which t_max,k(t) falls below min_tau_k
            (exact, from the profile), None when the full release is feasible.
        first_infeasible_t: first sample time [s] with found False; when every sample
            is found but ``release_limit_t`` lies within the samples' span (and not
            ``partial``), ``release_limit_t`` (infeasible right after it); None when
            ``found_all``.
        solve_time: wall time of the batched tension solve [s].
        full_release_feasible: min_tau_k <= t_min,k (to FEAS_TOL): cable k's bound can
            go all the way down to t_min,k, the release the profile asks for.
        uniform: the samples are the grid t_i = i dt only (``uniform=True``), one per
            controller period; else the grid plus the profile's breakpoints and the
            exact release limit. Tensions within FEAS_TOL outside a bound are put on it.
        lengths: (N, m) cable lengths at the pose [m] (constant: the platform stays).
        drum_angle: (N, m) drum angles that give ``tau`` [rad], or None without a drive
            (:func:`cdpr_ws.plan_table.plan_kinematics`).
        tau_rate: the largest tension rate of any cable the plan keeps [N/s]
            (:func:`rate_limit_plan`).
        rate_violation_t: first sample time [s] whose step exceeds ``tau_rate`` because
            no rate-limited tensions exist there, or None.
    """

    robot_name: str
    robot_digest: str
    pose: np.ndarray
    cable: int
    profile: ReleaseProfile
    dt: float
    partial: bool
    t: np.ndarray
    s: np.ndarray
    t_max_k: np.ndarray
    t_max_k_nominal: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    found: np.ndarray
    residual: np.ndarray
    gamma_ff: np.ndarray | None
    drum_radius: np.ndarray | None
    tau_p: np.ndarray
    N: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    w_ext: np.ndarray
    min_tau_k: float
    inside_rsfw: bool
    release_limit_t: float | None
    first_infeasible_t: float | None
    solve_time: float
    lengths: np.ndarray
    drum_angle: np.ndarray | None
    full_release_feasible: bool = False
    uniform: bool = False
    tau_rate: float = TAU_RATE
    rate_violation_t: float | None = None

    @property
    def m(self) -> int:
        """Number of cables."""
        return self.tau.shape[1]

    @property
    def samples(self) -> int:
        """Number of time samples N."""
        return self.t.shape[0]

    @property
    def samples_feasible(self) -> bool:
        """Every sample is found, and the exact release limit (``release_limit_t``) is
        not crossed within the samples' span (without ``partial``; with it the bound
        stops at the limit). The second condition does not depend on dt."""
        crossed = (
            self.release_limit_t is not None
            and not self.partial
            and self.release_limit_t < float(self.t[-1])
        )
        return bool(np.all(self.found)) and not crossed

    @property
    def found_all(self) -> bool:
        """The whole release the profile asks for is feasible: ``samples_feasible`` and,
        with ``partial``, the full release too. A partial release (the bound floored at
        ``min_tau_k`` > t_min,k) is never reported as success."""
        return self.samples_feasible and (self.full_release_feasible or not self.partial)

    @property
    def released_fraction(self) -> float:
        """How much of cable k's tension the release relieves, in [0, 1]:
        (tau_k(0) - lowest found tau_k) / (tau_k(0) - t_min,k). 1 for a full release
        (and when tau_k(0) is already at t_min,k); NaN when no sample is found."""
        k = self.index
        tau_k = self.tau[self.found, k]
        if tau_k.size == 0:
            return float("nan")
        start, floor = float(self.tau[0, k]), float(self.t_min[k])
        if not self.found[0] or start - floor <= FEAS_TOL:
            return 1.0 if start - floor <= FEAS_TOL else float("nan")
        return float(np.clip((start - tau_k.min()) / (start - floor), 0.0, 1.0))

    @property
    def outcome(self) -> str:
        """``"full"`` (the release reaches t_min,k), ``"partial"`` (``partial`` and the
        bound stops above t_min,k, every sample feasible) or ``"infeasible"``."""
        if self.found_all:
            return "full"
        if self.partial and self.samples_feasible:
            return "partial"
        return "infeasible"

    @property
    def index(self) -> int:
        """0-based index of the released cable."""
        return self.cable - 1

    def bounds(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(t_min (m,), t_max (m,)) [N] applied at sample i."""
        hi = self.t_max.copy()
        hi[self.index] = self.t_max_k[i]
        return self.t_min.copy(), hi

    def polygon(self, i: int) -> FeasibilityPolygon:
        """The feasibility polygon at sample i (computed on demand)."""
        if not -self.samples <= i < self.samples:
            raise InputError(f"sample {i} out of range 0..{self.samples - 1}")
        lo, hi = self.bounds(i)
        return polygon_from_decomposition(self.tau_p, self.N, lo, hi)

    def polygon_at_bound(self, t_max_k: float) -> FeasibilityPolygon:
        """The feasibility polygon with cable k's upper bound at ``t_max_k`` [N]."""
        hi = self.t_max.copy()
        hi[self.index] = float(t_max_k)
        return polygon_from_decomposition(self.tau_p, self.N, self.t_min, hi)

    def step_changes(self) -> np.ndarray:
        """(N-1,) max_i |tau_i(t_{j+1}) - tau_i(t_j)| [N]; NaN where a side is not found."""
        return np.max(np.abs(np.diff(self.tau, axis=0)), axis=1)

    @property
    def max_step_change(self) -> float:
        """Largest per-step change of any tension over found steps [N] (NaN if none)."""
        d = self.step_changes()
        d = d[np.isfinite(d)]
        return float(d.max()) if d.size else float("nan")

    def sample_at(self, t: float) -> int:
        """Index of the sample nearest to time t [s]."""
        return int(np.argmin(np.abs(self.t - float(t))))

    def summary(self) -> dict[str, Any]:
        """The JSON summary (``cdpr-ws release --json``)."""
        fraction = self.released_fraction
        return {
            "found_all": self.found_all,
            "outcome": self.outcome,
            "samples_feasible": self.samples_feasible,
            "released_fraction": fraction if math.isfinite(fraction) else None,
            "first_infeasible_t": self.first_infeasible_t,
            "min_tau_k": self.min_tau_k if math.isfinite(self.min_tau_k) else None,
            "max_step_change": self.max_step_change,
            "tau_k_rise": self.tau_k_rise,
            "tau_rate": self.tau_rate,
            "rate_violation_t": self.rate_violation_t,
            "samples": self.samples,
            "robot": self.robot_name,
            "pose": self.pose.tolist(),
            "cable": self.cable,
            "inside_rsfw": self.inside_rsfw,
            "full_release_feasible": self.full_release_feasible,
            "release_limit_t": self.release_limit_t,
            "partial": self.partial,
            "dt": self.dt,
            **self.profile.to_dict(),
            "t_min_k": float(self.t_min[self.index]),
            "t_max_k_nominal": float(self.t_max[self.index]),
            "final_t_max_k": float(self.t_max_k[-1]),
            "lowest_t_max_k": float(self.t_max_k.min()),
            "max_residual": float(np.nanmax(self.residual)) if self.found.any() else None,
            "has_gamma_ff": self.gamma_ff is not None,
        }

    # ------------------------------------------------------------------ outputs
    def columns(self) -> list[str]:
        """Column names of the CSV/JSON tables, in order
        (:func:`cdpr_ws.plan_table.plan_columns`, the same set as a retreat's)."""
        return plan_columns(self.m, self.gamma_ff is not None)

    def table(self) -> np.ndarray:
        """(N, len(columns())) float table of the columns (found as 0/1); the pose is
        constant and its rates zero."""
        n = self.samples
        still = np.zeros((n, 6))
        return plan_table(
            t=self.t,
            s=self.s,
            t_max_k=self.t_max_k,
            tau=self.tau,
            lam=self.lam,
            found=self.found,
            pose=np.broadcast_to(self.pose, (n, 6)),
            velocity=still,
            acceleration=still,
            kin=PlanKinematics(self.lengths, self.gamma_ff, self.drum_angle),
        )

    @property
    def tau_k_rise(self) -> float:
        """How far tau_k climbs back above its lowest value so far before the profile's
        fall, over t <= rise + hold [N] (0: never; the fall winds the cable back in by
        design; :func:`cdpr_ws.plan_table.tau_rise_again`)."""
        keep = self.t <= self.profile.rise + self.profile.hold + 1e-12
        return tau_rise_again(self.t[keep], self.tau[keep, self.index])[0]

    def metadata(self) -> dict[str, Any]:
        """Everything but the table, JSON-ready."""
        return {
            "format": "cdpr_ws.release/1",
            "robot_digest": self.robot_digest,
            "summary": self.summary(),
            "t_min": self.t_min.tolist(),
            "t_max": self.t_max.tolist(),
            "w_ext": self.w_ext.tolist(),
            "drum_radius": None if self.drum_radius is None else self.drum_radius.tolist(),
            "tau_p": self.tau_p.tolist(),
            "N": self.N.tolist(),
            "columns_doc": COLUMNS_DOC,
        }

    def csv_comments(self) -> list[str]:
        """The ``#`` lines above the CSV header (:func:`cdpr_ws.plan_table.plan_comments`):
        what the table is, the limits, the target, the sampling, every column's unit."""
        grid = (
            f"uniform, t_i = i dt (dt = {self.dt:g} s), one row per controller period"
            if self.uniform
            else f"not uniform: t_i = i dt (dt = {self.dt:g} s) plus the profile's "
            "breakpoints and the exact release limit (use --uniform for one row per period)"
        )
        p = self.profile
        return plan_comments(
            title="cdpr_ws release trajectory (format cdpr_ws.release/1; docs/release.md)",
            robot_name=self.robot_name,
            robot_digest=self.robot_digest,
            cable=self.cable,
            start_pose=self.pose,
            target=f"in place (the platform holds its pose); tau_{self.cable} -> "
            f"t_min,{self.cable} = {self.t_min[self.index]:g} N",
            sampling=grid,
            limits=[
                *tension_limits(self.t_min, self.t_max),
                f"profile: {p.name}, rise {p.rise:g} s, hold {p.hold:g} s, fall {p.fall:g} s",
            ],
            outcome=self.outcome,
        )

    def to_csv(self, path: str | Path) -> Path:
        """Write the table as CSV: ``#`` comment lines (robot, cable, pose, profile,
        sample grid, every column with its unit), the header row, then one row per
        sample (found is 0/1, missing values ``nan``, shortest round-trip floats).
        Atomic."""
        text = cdpr_io.csv_table(self.columns(), self.table(), comments=self.csv_comments())
        return _atomic_write_text(Path(path), text)

    def to_json(self, path: str | Path) -> Path:
        """Write metadata and the table column by column (NaN as null). Atomic."""
        data = self.metadata()
        data["columns"] = self.columns()
        table = self.table()
        cols = {}
        for j, name in enumerate(self.columns()):
            col = table[:, j]
            if name == "found":
                cols[name] = [bool(v) for v in col]
            else:
                cols[name] = [float(v) if math.isfinite(v) else None for v in col]
        data["data"] = cols
        return _atomic_write_text(Path(path), cdpr_io.dumps_json(data, indent=1))

    def to_npz(self, path: str | Path) -> Path:
        """Write the arrays (t, s, t_max_k, t_max_k_nominal, tau, lam, found, residual,
        gamma_ff when available, tau_p, N, t_min, t_max, pose, w_ext) and the metadata
        as a JSON string ``meta``. Atomic."""
        arrays = {
            "t": self.t,
            "s": self.s,
            "t_max_k": self.t_max_k,
            "t_max_k_nominal": self.t_max_k_nominal,
            "tau": self.tau,
            "lam": self.lam,
            "found": self.found,
            "residual": self.residual,
            "tau_p": self.tau_p,
            "N": self.N,
            "t_min": self.t_min,
            "t_max": self.t_max,
            "pose": self.pose,
            "w_ext": self.w_ext,
            "cable": np.array(self.cable),
            "meta": np.array(json.dumps(cdpr_io.to_jsonable(self.metadata()), allow_nan=False)),
        }
        if self.gamma_ff is not None:
            arrays["gamma_ff"] = self.gamma_ff
        path = Path(path)
        if path.suffix != ".npz":
            raise InputError(f"{path}: an npz output file must end in .npz")

        def write(fh: Any) -> None:
            np.savez(fh, **arrays)

        return _atomic_write(path, write, binary=True)

    def save(self, path: str | Path) -> Path:
        """Write by extension: .csv, .json or .npz."""
        path = Path(path)
        writers = {".csv": self.to_csv, ".json": self.to_json, ".npz": self.to_npz}
        if path.suffix.lower() not in writers:
            raise InputError(f"{path}: unknown output format; use a .csv, .json or .npz file name")
        return writers[path.suffix.lower()](path)


def _atomic_write(path: Path, write: Any, *, binary: bool) -> Path:
    """Write atomically with :func:`cdpr_ws.io.atomic_open`.

    An OSError (no such folder, permission denied, a directory at ``path``, disk full)
    becomes an :class:`InputError` naming the path.
    """
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: folder {folder} does not exist")
    try:
        with cdpr_io.atomic_open(path, "wb" if binary else "w") as fh:
            write(fh)
    except OSError as err:
        raise InputError(f"{path}: cannot write: {err.strerror or err}") from err
    return path


def _atomic_write_text(path: Path, text: str) -> Path:
    return _atomic_write(path, lambda fh: fh.write(text), binary=False)


def release_times(
    profile: ReleaseProfile,
    dt: float,
    t_end: float | None = None,
    extra: object = (),
    *,
    uniform: bool = False,
) -> np.ndarray:
    """The sample times [s]: the grid t_i = i dt, i = 0..ceil(t_end / dt), merged with
    the profile's breakpoints 0, rise, rise + hold, rise + hold + fall and the ``extra``
    times [s] that fall within [0, last grid time]; sorted and unique.

    ``t_end`` defaults to the profile duration, so the last sample is at or after the end
    of the fall. A breakpoint is kept exactly and replaces any grid time within 1e-9 dt
    of it (no near-duplicate samples), so a grid whose steps already hit the breakpoints
    keeps its ceil(t_end / dt) + 1 samples. With ``uniform`` only the grid t_i = i dt
    is returned: one sample per controller period, the breakpoints and ``extra`` times
    left out (the exact release limit still decides ``found_all``).
    """
    dt = _check_duration(dt, "dt", positive=True)
    end = profile.duration if t_end is None else _check_duration(t_end, "t_end", positive=True)
    with np.errstate(over="ignore"):
        steps = end / dt
    if not math.isfinite(steps) or steps > MAX_SAMPLES:
        raise InputError(
            f"dt = {dt:g} s gives more than {MAX_SAMPLES} samples over {end:g} s; "
            "use a larger dt or shorter durations"
        )
    n = math.ceil(steps - 1e-9) + 1
    t = np.arange(n) * dt
    if uniform:
        return t
    points = [0.0, profile.rise, profile.rise + profile.hold, profile.duration]
    points += [float(v) for v in np.atleast_1d(np.asarray(extra, dtype=float))]
    bp = np.array([b for b in points if math.isfinite(b) and 0.0 <= b <= t[-1]])
    keep = np.ones(n, dtype=bool)
    for b in bp:  # at most five breakpoints
        keep &= np.abs(t - b) > 1e-9 * dt
    return np.unique(np.concatenate([t[keep], bp]))


def release_trajectory(
    robot: Any,
    pose: object,
    cable: int,
    profile: ReleaseProfile,
    dt: float,
    *,
    w_ext: object = None,
    t_min: object = None,
    t_max: object = None,
    partial: bool = False,
    t_end: float | None = None,
    uniform: bool = False,
    tau_rate: float = TAU_RATE,
) -> ReleaseTrajectory:
    """Plan the release of ``cable`` at ``pose``: tau(t), lambda(t), found(t).

    The tensions of every sample come from one batched ``solve_tensions`` call
    (method ``polygon``, the pose repeated, per-sample bounds (N, m)); no per-step loop.

    Args:
        robot: a Robot with m = 8 cables (redundancy 2).
        pose: (6,) pose [m, rad].
        cable: released cable, 1..m.
        profile: a :class:`ReleaseProfile` (:func:`trapezoid`, :func:`smooth`).
        dt: time step [s].
        w_ext: external wrench [N, N m], default gravity.
        t_min, t_max: nominal bounds [N], scalar or (m,); default the robot's.
        partial: floor the released cable's bound at ``min_tau_k`` so that every sample
            stays feasible when the pose is outside RSFW_k (a partial release).
        t_end: last sample time [s], default the profile's duration.
        uniform: sample on the grid t_i = i dt only.
        tau_rate: largest rate of any tension [N/s] (default :data:`TAU_RATE`, 2 N per
            1 ms period): steps above it are smoothed by :func:`rate_limit_plan`.

    Returns:
        A :class:`ReleaseTrajectory`. Infeasibility is a result: ``found`` False from
        ``first_infeasible_t`` on, and ``min_tau_k`` tells how far the release can go.
    """
    if robot.redundancy != 2:
        raise InputError(
            f"release planning needs redundancy 2 (m = 8 cables); robot {robot.name!r} "
            f"has m = {robot.m}"
        )
    if not isinstance(profile, ReleaseProfile):
        raise InputError(f"profile: expected a ReleaseProfile, got {profile!r}")
    m = robot.m
    k = _cable_index(cable, m)
    x = as_poses(pose, name="pose")
    if x.shape[0] != 1:
        raise InputError(f"pose: expected one pose (6,), got {x.shape[0]} poses")
    lo = _bounds_vector(robot.t_min if t_min is None else t_min, m, "t_min")
    hi = _bounds_vector(robot.t_max if t_max is None else t_max, m, "t_max")
    if not math.isfinite(hi[k]):
        raise InputError(f"t_max of released cable {k + 1} must be finite, got {hi[k]!r}")
    # the pose's decomposition, polygon at the nominal bounds and the exact LP min tau_k
    base = build_problem(robot, x, w_ext, lo, hi)
    dec = base.decomposition()
    w_used = base.w_ext[0].copy()
    if dec.ok[0]:
        tau_p, nb = dec.tau_p[0].copy(), dec.N[0].copy()
        poly0 = polygon_from_decomposition(tau_p, nb, lo, hi)
        min_tau_k, _ = poly0.min_tension(k + 1)
        # vertices are feasible to FEAS_TOL: a value a rounding error below t_min,k is t_min,k
        if min_tau_k < lo[k] and min_tau_k >= lo[k] - FEAS_TOL:
            min_tau_k = float(lo[k])
    else:
        tau_p, nb = np.full(m, np.nan), np.full((m, 2), np.nan)
        min_tau_k = float("nan")
    full = bool(math.isfinite(min_tau_k) and min_tau_k <= lo[k] + FEAS_TOL)
    inside = full
    if dec.ok[0] and lo[k] > 0.0:
        # the workspace's RSFW_k: feasible with cable k's bounds [0, 0] (tau_k = 0)
        lo0, hi0 = lo.copy(), hi.copy()
        lo0[k] = hi0[k] = 0.0
        inside = not polygon_from_decomposition(tau_p, nb, lo0, hi0).empty
    span = hi[k] - lo[k]
    limit_t = None
    if math.isfinite(min_tau_k) and not full:
        limit_t = profile.time_at(min(1.0, max(0.0, (hi[k] - min_tau_k) / span)))
    t = release_times(profile, dt, t_end, () if limit_t is None else (limit_t,), uniform=uniform)
    n = t.shape[0]

    bounds = ReleaseBounds(
        profile,
        k + 1,
        lo,
        hi,
        floor=min(max(min_tau_k, lo[k]), hi[k]) if partial and math.isfinite(min_tau_k) else None,
    )
    s = profile(t)
    nominal = hi[k] - s * span
    t_max_all = bounds(t)
    res = solve_tensions(robot, np.repeat(x, n, axis=0), w_ext, lo, t_max_all, method="polygon")
    found = res.found.copy()
    bad = np.nonzero(~found)[0]
    first_bad = float(t[bad[0]]) if bad.size else None
    if first_bad is None and limit_t is not None and not partial and limit_t < t[-1]:
        first_bad = float(limit_t)  # infeasible right after the exact limit
    drum = None if robot.drive is None else np.asarray(robot.drive.drum_radius, dtype=float)
    tau = clamp_to_bounds(res.tau, lo, t_max_all)
    tau, lam, residual, violation_t = rate_limit_plan(
        robot,
        t,
        np.repeat(x, n, axis=0),
        w_used,
        lo,
        t_max_all,
        tau,
        res.lam,
        res.residual,
        tau_rate,
    )
    kin = plan_kinematics(robot, np.repeat(x, n, axis=0), tau)
    return ReleaseTrajectory(
        robot_name=robot.name,
        robot_digest=robot.digest(),
        pose=x[0].copy(),
        cable=k + 1,
        profile=profile,
        dt=float(dt),
        partial=bool(partial),
        t=t,
        s=np.asarray(s, dtype=float),
        t_max_k=t_max_all[:, k].copy(),
        t_max_k_nominal=nominal,
        tau=tau,
        lam=lam,
        found=found,
        residual=residual,
        gamma_ff=kin.gamma_ff,
        drum_radius=drum,
        tau_p=tau_p,
        N=nb,
        t_min=lo,
        t_max=hi,
        w_ext=w_used,
        min_tau_k=float(min_tau_k),
        inside_rsfw=inside,
        release_limit_t=limit_t,
        first_infeasible_t=first_bad,
        solve_time=res.solve_time,
        full_release_feasible=full,
        uniform=bool(uniform),
        lengths=kin.lengths,
        drum_angle=kin.drum_angle,
        tau_rate=float(tau_rate),
        rate_violation_t=violation_t,
    )


def rate_limit_plan(
    robot: Any,
    t: np.ndarray,
    poses: np.ndarray,
    w_ext: np.ndarray,
    t_min: np.ndarray,
    t_max: np.ndarray,
    tau: np.ndarray,
    lam: np.ndarray,
    residual: np.ndarray,
    tau_rate: float = TAU_RATE,
    *,
    monotone: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float | None]:
    """A plan's per-sample optimal tensions with every step within ``tau_rate``
    (:func:`cdpr_ws.tension.rate.limit_tension_rate`, windows of one QP each), and with
    ``monotone`` (a 0-based cable index) that cable's tension non-increasing.

    Args:
        robot: the robot; t: (N,) sample times [s]; poses: (N, 6) [m, rad];
        w_ext: (6,) or (N, 6) total external wrench, gravity included [N, N m];
        t_min, t_max: (m,) or (N, m) bounds [N]; tau, lam, residual: the per-sample
        optimum (N, m) [N], (N, 2) [N], (N,) [N, N m]; tau_rate [N/s].

    Returns:
        (tau, lam, residual, violation_t): the inputs where no step exceeds the rate;
        ``violation_t`` the first time [s] where no rate-limited tensions exist (the
        optimum is kept there), or None.
    """
    if isinstance(tau_rate, bool) or not isinstance(tau_rate, (int, float, np.floating)):
        raise InputError(f"tau_rate: expected a rate [N/s], got {tau_rate!r}")
    if not (math.isfinite(tau_rate) and tau_rate > 0.0):
        raise InputError(f"tau_rate: must be a finite rate > 0 [N/s], got {tau_rate!r}")
    bad = step_excess(t, tau, tau_rate) > RATE_TOL
    if monotone is not None:
        bad |= tau_k_rises(tau[:, monotone]) > MONO_TOL
    if not np.any(bad):
        return tau, lam, residual, None
    W, w, tau_p, nb, _ = decomposed_statics(robot, poses, w_ext=w_ext)
    r = limit_tension_rate(t, tau_p, nb, t_min, t_max, tau, lam, tau_rate, monotone=monotone)
    out = clamp_to_bounds(r.tau, t_min, t_max, tol=RATE_TOL)
    res = residual.copy()
    ch = r.changed
    res[ch] = np.linalg.norm(np.einsum("nij,nj->ni", W[ch], out[ch]) + w[ch], axis=1)
    return out, r.lam, res, None if r.violation is None else float(t[r.violation])
