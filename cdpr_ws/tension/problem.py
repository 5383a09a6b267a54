"""The tension-distribution problem and result, shared by every backend.

:func:`build_problem` evaluates a robot's statics at N poses once (W, w, the
decomposition tau = tau_p + N lam); a backend (``pinv``, ``polygon_method``, ``qp``)
solves the :class:`TensionProblem` and returns a :class:`TensionResult`. This module
sits below the backends and the package's entry points (``solve_problem``,
``solve_tensions`` in ``cdpr_ws.tension``), so the backends import it and never the
package: there is no import cycle inside ``tension/``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..lambda_space import DECOMP_TOL, FEAS_TOL, Decomposition, decompose
from ..model import as_poses, get_model
from ..robot import Robot

__all__ = [
    "ACTIVE_TOL",
    "FEASIBLE",
    "INFEASIBLE",
    "OPTIMAL",
    "SOLVER_STOPPED",
    "STATUSES",
    "TensionProblem",
    "TensionResult",
    "build_problem",
    "clamp_to_bounds",
    "finish",
    "within_bounds",
]

ACTIVE_TOL = 1e-7
"""A bound is reported active when the tension is within this distance of it [N]."""

OPTIMAL = "optimal"
FEASIBLE = "feasible"
INFEASIBLE = "infeasible"
SOLVER_STOPPED = "solver_stopped"

STATUSES = (OPTIMAL, FEASIBLE, INFEASIBLE, SOLVER_STOPPED)
"""The per-pose statuses of a :class:`TensionResult`:

* ``"optimal"``: tau is the minimum-|tau|^2 tension vector within the bounds
  (``polygon``, ``qp``); ``found`` is True;
* ``"feasible"``: tau is within the bounds but not claimed minimal (``pinv``: the
  lam = 0 tensions respect the bounds); ``found`` is True;
* ``"infeasible"``: no tension vector within the bounds balances the platform (for
  ``pinv``: the lam = 0 tensions violate a bound); ``found`` is False;
* ``"solver_stopped"``: the solver gave up without an answer either way (iteration
  limit, numerical error, an inaccurate infeasibility certificate, or an "optimal"
  point that violates the bounds); ``found`` is False, and
  ``TensionResult.solver_status`` keeps the solver's own status name.
"""


@dataclass(frozen=True, eq=False)
class TensionProblem:
    """Tension-distribution problems at N poses: find tau with W tau + w_ext = 0,
    t_min <= tau <= t_max, minimising |tau|^2.

    Attributes:
        W: wrench matrices (N, 6, m).
        w_ext: external wrenches, gravity included (N, 6) [N, N m].
        t_min: lower bounds (N, m) [N].
        t_max: upper bounds (N, m) [N]; may be +inf.
        poses: the poses (N, 6), when the problem came from a robot; else None.
    """

    W: np.ndarray
    w_ext: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    poses: np.ndarray | None = None
    _decomposition: list = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        try:
            W = np.asarray(self.W, dtype=float)
        except (TypeError, ValueError) as err:
            raise InputError(f"W must be an array of numbers, got {self.W!r}") from err
        if W.ndim != 3 or W.shape[1] != 6:
            raise InputError(f"W must have shape (N, 6, m), got {W.shape}")
        n, _, m = W.shape
        if m < 6:
            raise InputError(f"W has {m} columns: a 6-DoF platform needs m >= 6 cables")
        w = _broadcast(self.w_ext, (n, 6), "w_ext")
        lo = _broadcast(self.t_min, (n, m), "t_min")
        hi = _broadcast(self.t_max, (n, m), "t_max")
        if np.any(np.isnan(lo)) or np.any(np.isinf(lo)):
            raise InputError("t_min must be finite")
        if np.any(np.isnan(hi)) or np.any(hi == -np.inf):
            raise InputError("t_max must be a number or +inf")
        if not np.all(np.isfinite(W)) or not np.all(np.isfinite(w)):
            raise InputError("W and w_ext must be finite")
        bad = np.argwhere(lo > hi)
        if bad.size:
            k, i = bad[0]
            raise InputError(
                f"t_min > t_max for cable {i + 1} at pose {k}: {lo[k, i]:g} N > {hi[k, i]:g} N"
            )
        object.__setattr__(self, "W", W)
        object.__setattr__(self, "w_ext", w)
        object.__setattr__(self, "t_min", lo)
        object.__setattr__(self, "t_max", hi)

    @property
    def n_poses(self) -> int:
        """Number of poses N."""
        return self.W.shape[0]

    @property
    def m(self) -> int:
        """Number of cables."""
        return self.W.shape[2]

    def subset(self, rows: np.ndarray) -> TensionProblem:
        """The problems at the poses selected by ``rows`` (a boolean mask or indices)."""
        return TensionProblem(
            W=self.W[rows],
            w_ext=self.w_ext[rows],
            t_min=self.t_min[rows],
            t_max=self.t_max[rows],
            poses=None if self.poses is None else self.poses[rows],
        )

    def decomposition(self) -> Decomposition:
        """tau_p = -W^+ w_ext and the orthonormal null-space basis (computed once)."""
        if not self._decomposition:
            self._decomposition.append(decompose(self.W, self.w_ext))
        return self._decomposition[0]


def _broadcast(value: object, shape: tuple[int, int], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
        return np.ascontiguousarray(np.broadcast_to(arr, shape), dtype=float).copy()
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: cannot broadcast shape {np.shape(value)} to {shape}") from err


@dataclass(frozen=True, eq=False)
class TensionResult:
    """Solutions of a :class:`TensionProblem`.

    Attributes:
        tau: tensions (N, m) [N]. NaN where not found, except for ``pinv``, which
            always returns the lam = 0 tensions.
        lam: null-space coordinates (N, r) [N], with tau = tau_p + N lam.
        found: (N,) bool; a feasible tension vector was found.
        residual: |W tau + w_ext|_2, (N,) [N, N m].
        active_lower, active_upper: (N, m) bool, bounds within ACTIVE_TOL of tau.
        method: name of the method that produced the result.
        solve_time: wall time of the solve [s].
        status: (N,) str, one of :data:`STATUSES` per pose.
        solver_status: (N,) str, the backend's own status per pose (for ``qp`` the
            cvxpy/Clarabel status, e.g. ``"user_limit"``); ``""`` where the method has
            none (``polygon``, ``pinv``: closed forms that cannot stop early).
    """

    tau: np.ndarray
    lam: np.ndarray
    found: np.ndarray
    residual: np.ndarray
    active_lower: np.ndarray
    active_upper: np.ndarray
    method: str
    solve_time: float
    status: np.ndarray
    solver_status: np.ndarray

    def primal_residual(self) -> np.ndarray:
        """|W tau + w_ext|, (N,) [N, N m]."""
        return self.residual

    def active_constraints(self, k: int = 0) -> list[tuple[int, str]]:
        """Active bounds at pose k as (cable number 1..m, "lower" | "upper")."""
        out = [(int(i) + 1, "lower") for i in np.nonzero(self.active_lower[k])[0]]
        out += [(int(i) + 1, "upper") for i in np.nonzero(self.active_upper[k])[0]]
        return sorted(out)

    def __len__(self) -> int:
        return self.tau.shape[0]


def finish(
    problem: TensionProblem,
    tau: np.ndarray,
    found: np.ndarray,
    method: str,
    t0: float,
    lam: np.ndarray | None = None,
    *,
    status: np.ndarray | None = None,
    solver_status: np.ndarray | None = None,
) -> TensionResult:
    """Assemble a TensionResult with its diagnostics (used by every backend).

    ``status`` defaults to ``"optimal"`` where found and ``"infeasible"`` elsewhere;
    ``solver_status`` to ``""``.
    """
    found = np.asarray(found, dtype=bool)
    n = found.shape[0]
    if status is None:
        status = np.where(found, OPTIMAL, INFEASIBLE)
    status = np.asarray(status, dtype=object)
    if solver_status is None:
        solver_status = np.full(n, "", dtype=object)
    dec = problem.decomposition()
    if lam is None:
        with np.errstate(invalid="ignore"):
            lam = np.einsum("nij,ni->nj", dec.N, tau - dec.tau_p)
    residual = np.linalg.norm(np.einsum("nij,nj->ni", problem.W, tau) + problem.w_ext, axis=1)
    with np.errstate(invalid="ignore"):
        act_lo = np.abs(tau - problem.t_min) <= ACTIVE_TOL
        act_hi = np.abs(tau - problem.t_max) <= ACTIVE_TOL
    return TensionResult(
        tau=tau,
        lam=lam,
        found=found,
        residual=residual,
        active_lower=act_lo,
        active_upper=act_hi,
        method=method,
        solve_time=time.perf_counter() - t0,
        status=status,
        solver_status=np.asarray(solver_status, dtype=object),
    )


def within_bounds(problem: TensionProblem, tau: np.ndarray, tol: float = FEAS_TOL) -> np.ndarray:
    """(N,) bool: tau respects its bounds to tol [N]."""
    with np.errstate(invalid="ignore"):
        return np.all((tau >= problem.t_min - tol) & (tau <= problem.t_max + tol), axis=1)


def build_problem(
    robot: Robot,
    poses: object,
    w_ext: object = None,
    t_min: object = None,
    t_max: object = None,
    *,
    codegen: bool = False,
) -> TensionProblem:
    """The tension problems of ``robot`` at ``poses``.

    Args:
        robot: the robot.
        poses: (N, 6) or (6,) poses [m, rad].
        w_ext: total external wrench on the platform [N, N m], (6,) or (N, 6); ``None``
            means gravity alone, w_g(x), with the robot's centre-of-mass offset.
        t_min, t_max: bounds [N], scalar, (m,) or (N, m); default the robot's.
        codegen: evaluate the model through generated C code (see :class:`Model`).
    """
    x = as_poses(poses)
    if w_ext is not None:
        w_ext = _broadcast(w_ext, (x.shape[0], 6), "w_ext")
        if not np.all(np.isfinite(w_ext)):
            raise InputError("w_ext must be finite")
    W, w, tau_p, nb, err = get_model(robot, codegen=codegen).tda(x, w_ext)
    degenerate = ~(np.isfinite(W).all(axis=(1, 2)) & np.isfinite(w).all(axis=1))
    if np.any(degenerate):  # e.g. a zero-length cable: no wrench matrix, nothing feasible
        W[degenerate] = 0.0
        w[degenerate] = np.where(np.isfinite(w[degenerate]), w[degenerate], 0.0)
        err[degenerate] = np.inf
    problem = TensionProblem(
        W=W,
        w_ext=w,
        t_min=robot.t_min if t_min is None else t_min,
        t_max=robot.t_max if t_max is None else t_max,
        poses=x,
    )
    bad = ~(err < DECOMP_TOL)
    if np.any(bad):  # the fast partitioned decomposition is inaccurate there: redo by QR
        sub = decompose(W[bad], w[bad])
        tau_p[bad], nb[bad] = sub.tau_p, sub.N
        ok = np.ones(x.shape[0], dtype=bool)
        ok[bad] = sub.ok
    else:
        ok = np.ones(x.shape[0], dtype=bool)
    problem._decomposition.append(Decomposition(tau_p=tau_p, N=nb, ok=ok))
    return problem


def clamp_to_bounds(tau: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = FEAS_TOL):
    """``tau`` with the values within ``tol`` [N] outside a bound put on it (a solver's
    -1.8e-15 N becomes 0 N); values farther outside, and NaN, are left as they are."""
    out = np.array(tau, dtype=float, copy=True)
    lo_b = np.broadcast_to(np.asarray(lo, dtype=float), out.shape)
    hi_b = np.broadcast_to(np.asarray(hi, dtype=float), out.shape)
    with np.errstate(invalid="ignore"):
        near_lo = (out < lo_b) & (out >= lo_b - tol)
        near_hi = (out > hi_b) & (out <= hi_b + tol)
    out[near_lo] = lo_b[near_lo]
    out[near_hi] = hi_b[near_hi]
    return out
