"""The pseudo-inverse tension distribution: lam = 0, tau = -W^+ w_ext (paper Eq. 18).

It is feasible where these tensions already respect the bounds (the green set of
the paper's Fig. 12).
"""

from __future__ import annotations

import time

import numpy as np

from ..lambda_space import least_norm_tensions
from . import qp
from .problem import FEASIBLE, INFEASIBLE, TensionProblem, TensionResult, finish, within_bounds


def solve(problem: TensionProblem) -> TensionResult:
    """lam = 0 at every pose; ``found`` tells whether the bounds hold (to FEAS_TOL)."""
    t0 = time.perf_counter()
    dec = problem.decomposition()
    tau = dec.tau_p.copy()
    lam = np.where(dec.ok[:, None], 0.0, np.nan) * np.ones((1, problem.m - 6))
    singular = ~dec.ok
    balanced = np.ones(tau.shape[0], dtype=bool)
    if singular.any():  # rank < 6: the least-norm least-squares tensions, -W^+ w by SVD
        tau[singular], balanced[singular] = least_norm_tensions(
            problem.W[singular], problem.w_ext[singular]
        )
    found = within_bounds(problem, tau) & balanced
    status = np.where(found, FEASIBLE, INFEASIBLE)
    return finish(problem, tau, found, "pinv", t0, lam=lam, status=status)


def solve_unique(problem: TensionProblem) -> TensionResult:
    """m = 6 (``auto``): the unique tensions -W^-1 w_ext where W has rank 6; at poses where
    it is rank-deficient the tensions are not unique (ker W is not {0}), so the QP solves
    those poses exactly instead of taking the least-norm least-squares ones."""
    t0 = time.perf_counter()
    res = solve(problem)
    singular = ~problem.decomposition().ok
    if not singular.any():
        return res
    tau, found = res.tau.copy(), res.found.copy()
    status, solver_status = res.status.copy(), res.solver_status.copy()
    sub = qp.solve(problem.subset(singular))
    tau[singular], found[singular] = sub.tau, sub.found
    status[singular], solver_status[singular] = sub.status, sub.solver_status
    return finish(
        problem, tau, found, "pinv", t0, lam=res.lam, status=status, solver_status=solver_status
    )
