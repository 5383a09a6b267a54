"""Exact minimum-norm tension distribution for redundancy 2, through the feasibility
polygon (paper Eq. 19 and section 6.3); batched over poses.

With an orthonormal null-space basis N, |tau|^2 = |tau_p|^2 + |lam|^2, so the optimum
is the point of the polygon {lam : t_min <= tau_p + N lam <= t_max} nearest the
origin; :func:`cdpr_ws.lambda_space.min_norm_point` finds it exactly. Poses where W has rank
< 6 (no 2-D lambda-space) are solved by the QP instead, so every method agrees there.
"""

from __future__ import annotations

import time

import numpy as np

from ..lambda_space import halfplanes, min_norm_point
from . import qp
from .problem import INFEASIBLE, OPTIMAL, TensionProblem, TensionResult, finish


def solve(problem: TensionProblem) -> TensionResult:
    """Minimum-|tau|^2 tensions at every pose of ``problem`` (m = 8 for a 6-DoF platform)."""
    t0 = time.perf_counter()
    dec = problem.decomposition()
    a, c = halfplanes(dec.tau_p, dec.N, problem.t_min, problem.t_max)
    singular = ~dec.ok
    if singular.any():  # W of rank < 6: no 2-D lambda-space; these poses go to the QP
        a = np.where(dec.ok[:, None, None], a, 0.0)
        c = np.where(dec.ok[:, None], c, np.nan)
    res = min_norm_point(a, c)
    found = res.found & dec.ok
    tau = dec.tau_p + np.einsum("nij,nj->ni", dec.N, res.lam)
    tau[~found] = np.nan
    lam = np.where(found[:, None], res.lam, np.nan)
    status = np.where(found, OPTIMAL, INFEASIBLE).astype(object)
    solver_status = np.full(found.shape[0], "", dtype=object)
    if singular.any():
        sub = qp.solve(problem.subset(singular))
        tau[singular] = sub.tau
        found[singular] = sub.found
        status[singular] = sub.status
        solver_status[singular] = sub.solver_status
    return finish(
        problem, tau, found, "polygon", t0, lam=lam, status=status, solver_status=solver_status
    )
