"""The pseudo-inverse tension distribution: lam = 0, tau = -W^+ w_ext (paper Eq. 18).

It is feasible where these tensions already respect the bounds (the green set of
the paper's Fig. 12).
"""

from __future__ import annotations

import time

import numpy as np

from . import TensionProblem, TensionResult, finish, within_bounds


def solve(problem: TensionProblem) -> TensionResult:
    """lam = 0 at every pose; ``found`` tells whether the bounds hold (to FEAS_TOL)."""
    t0 = time.perf_counter()
    dec = problem.decomposition()
    tau = dec.tau_p.copy()
    found = dec.ok & within_bounds(problem, tau)
    lam = np.where(dec.ok[:, None], 0.0, np.nan) * np.ones((1, problem.m - 6))
    return finish(problem, tau, found, "pinv", t0, lam=lam)
