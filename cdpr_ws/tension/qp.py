"""Reference tension distribution: the QP of paper Eq. 19 with cvxpy and Clarabel.

Works for any number of cables. One parametrised cvxpy problem is built per cable
count and reused for every pose (only parameter values change). Each Clarabel
solution is then polished: the bounds it finds active (within 1e-7 to 1e-4 N) are fixed
and the equality-constrained least-norm problem is solved exactly, which removes the
interior-point method's residual error; a polished point is kept only if it satisfies
every bound and is no worse than the raw one.

Statuses (cvxpy's names for Clarabel's, kept per pose in ``solver_status``):

* ``optimal`` and ``optimal_inaccurate`` (Clarabel's Solved / AlmostSolved): the point
  is polished and accepted, status ``"optimal"``, when it satisfies every bound to
  ``ACCEPT_TOL``; otherwise the solver has not answered and the status is
  ``"solver_stopped"``;
* ``infeasible`` (PrimalInfeasible, a certificate): ``"infeasible"``;
* anything else (``user_limit``: iteration or time limit, ``infeasible_inaccurate``,
  ``solver_error``: numerical error or insufficient progress, ...): the solver gave
  up, ``"solver_stopped"``; that is not a claim that the pose is infeasible.

``CLARABEL_SETTINGS`` holds the options passed to Clarabel (``max_iter`` among
them); tests lower ``max_iter`` to force a give-up.
"""

from __future__ import annotations

import threading
import time
import warnings
from functools import lru_cache

import numpy as np

from ..lambda_space import FEAS_TOL
from .problem import (
    INFEASIBLE,
    OPTIMAL,
    SOLVER_STOPPED,
    TensionProblem,
    TensionResult,
    finish,
    within_bounds,
)

CLARABEL_SETTINGS = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 200,
}

"""Clarabel options [-] (tolerances and the iteration limit ``max_iter``)."""

ACCEPT_TOL = 1e-6
"""A solved point is accepted when it satisfies every bound to this distance [N]."""

_LOCK = threading.Lock()


@lru_cache(maxsize=16)
def _parametrised(m: int, finite_upper: tuple[bool, ...]):
    import cvxpy as cp

    tau = cp.Variable(m, name="tau")
    w_mat = cp.Parameter((6, m), name="W")
    w_ext = cp.Parameter(6, name="w_ext")
    lo = cp.Parameter(m, name="t_min")
    cons = [w_mat @ tau + w_ext == 0, tau >= lo]
    hi = None
    idx = [i for i, f in enumerate(finite_upper) if f]
    if idx:
        hi = cp.Parameter(len(idx), name="t_max")
        cons.append(tau[idx] <= hi)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(tau)), cons)
    return prob, tau, w_mat, w_ext, lo, hi, idx


def polish(
    W: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray, tau: np.ndarray, tol: float = 1e-6
) -> np.ndarray | None:
    """Exact least-norm tau with the bounds active in ``tau`` held at equality.

    Solves min |tau|^2 s.t. W tau = -w, tau_i = bound_i (i active) through its KKT
    system. Returns None when the KKT matrix is singular.
    """
    m = W.shape[1]
    act_lo = np.abs(tau - lo) <= tol
    act_hi = (np.abs(tau - hi) <= tol) & ~act_lo
    fixed = act_lo | act_hi
    value = np.where(act_lo, lo, hi)
    free = ~fixed
    rhs = -w - W[:, fixed] @ value[fixed]
    wf = W[:, free]
    out = np.empty(m)
    out[fixed] = value[fixed]
    if wf.shape[1] == 0:
        return out if np.allclose(rhs, 0.0, atol=1e-9) else None
    try:
        # least-norm solution of wf x = rhs; must be consistent
        sol, *_ = np.linalg.lstsq(wf, rhs, rcond=None)
    except np.linalg.LinAlgError:
        return None
    if np.linalg.norm(wf @ sol - rhs) > 1e-9 * (1.0 + np.linalg.norm(rhs)):
        return None
    out[free] = sol
    return out


POLISH_TOLS = (1e-7, 1e-6, 1e-5, 1e-4)
"""Distances to a bound [N] at which Clarabel's solution is taken to make it active."""


def _polish_best(W, w, lo, hi, raw):
    """The least-norm feasible point among the polishings of ``raw`` (else ``raw``).

    For feasible points tau, |tau - tau*|^2 <= |tau|^2 - |tau*|^2 (tau* is the projection
    of the origin on a convex set), so the least-norm feasible candidate is the closest
    to the optimum; the polishing on the right active set is the optimum itself.
    """
    best, best_n = raw, np.inf
    for tol in POLISH_TOLS:
        pol = polish(W, w, lo, hi, raw, tol)
        if pol is None or not (np.all(pol >= lo - FEAS_TOL) and np.all(pol <= hi + FEAS_TOL)):
            continue
        n2 = pol @ pol
        if n2 < best_n:
            best, best_n = pol, n2
    return best


def solve(problem: TensionProblem) -> TensionResult:
    """Solve every pose of ``problem`` with Clarabel through a reused cvxpy problem."""
    import cvxpy as cp

    t0 = time.perf_counter()
    n, m = problem.n_poses, problem.m
    tau_out = np.full((n, m), np.nan)
    found = np.zeros(n, dtype=bool)
    status = np.full(n, SOLVER_STOPPED, dtype=object)
    solver_status = np.full(n, "", dtype=object)
    with _LOCK, warnings.catch_warnings():
        # cvxpy warns "Solution may be inaccurate" on a give-up: the status says it
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        for k in range(n):
            finite = tuple(bool(v) for v in np.isfinite(problem.t_max[k]))
            prob, tau, w_mat, w_ext, lo, hi, idx = _parametrised(m, finite)
            w_mat.value = problem.W[k]
            w_ext.value = problem.w_ext[k]
            lo.value = problem.t_min[k]
            if hi is not None:
                hi.value = problem.t_max[k][idx]
            try:
                prob.solve(solver=cp.CLARABEL, **CLARABEL_SETTINGS)
            except cp.error.SolverError:
                # cvxpy raises on Clarabel's NumericalError / InsufficientProgress: a give-up
                solver_status[k] = cp.SOLVER_ERROR
                continue
            solver_status[k] = str(prob.status)
            if prob.status == cp.INFEASIBLE:
                status[k] = INFEASIBLE
                continue
            if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or tau.value is None:
                continue
            raw = np.asarray(tau.value, dtype=float)
            best = _polish_best(
                problem.W[k], problem.w_ext[k], problem.t_min[k], problem.t_max[k], raw
            )
            tau_out[k] = best
            found[k] = True
    found &= within_bounds(problem, tau_out, tol=ACCEPT_TOL)
    status[found] = OPTIMAL  # a solved point outside the bounds stays "solver_stopped"
    tau_out[~found] = np.nan
    return finish(problem, tau_out, found, "qp", t0, status=status, solver_status=solver_status)
