"""The pseudo-inverse tension distribution: lam = 0, tau = -W^+ w_ext (paper Eq. 18).

It is feasible where these tensions already respect the bounds (the green set of
the paper's Fig. 12).
"""

from __future__ import annotations

import time

import numpy as np

from .problem import FEASIBLE, INFEASIBLE, TensionProblem, TensionResult, finish, within_bounds


def solve(problem: TensionProblem) -> TensionResult:
    """lam = 0 at every pose; ``found`` tells whether the bounds hold (to FEAS_TOL)."""
    t0 = time.perf_counter()
    dec = problem.decomposition()
    tau = dec.tau_p.copy()
    lam = np.where(dec.ok[:, None], 0.0, np.nan) * np.ones((1, problem.m - 6))
    singular = ~dec.ok
    if singular.any():  # rank < 6: the least-norm least-squares tensions, -W^+ w by SVD
        W, w = problem.W[singular], problem.w_ext[singular]
        tau[singular] = -np.einsum("nij,nj->ni", np.linalg.pinv(W, rcond=1e-10), w)
    residual = np.linalg.norm(np.einsum("nij,nj->ni", problem.W, tau) + problem.w_ext, axis=1)
    found = within_bounds(problem, tau) & (residual <= 1e-8 * (1 + np.abs(problem.w_ext).max(1)))
    status = np.where(found, FEASIBLE, INFEASIBLE)
    return finish(problem, tau, found, "pinv", t0, lam=lam, status=status)
