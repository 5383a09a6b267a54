"""Tension distribution (paper Eq. 18-19): one entry point, one module per method.

    >>> from cdpr_ws import load_robot, solve_tensions
    >>> res = solve_tensions(load_robot("craft"), [2.5, 3.0, 0.5, 0, 0, 0])
    >>> bool(res.found[0])
    True

Methods (``method=``):
    * ``pinv``: lam = 0, the pseudo-inverse tensions, with a feasibility flag;
    * ``polygon``: exact minimum-|tau|^2 solution for redundancy r = m - 6 = 2, through
      the feasibility polygon (batched, vectorised);
    * ``qp``: cvxpy + Clarabel, any redundancy; the reference;
    * ``auto``: ``polygon`` for r = 2, ``pinv`` for r = 0 (m = 6: the tensions are
      unique, so the pseudo-inverse is the only solution; ``qp`` at poses where W is
      rank-deficient, where they are not), else ``qp``.

Every result carries a per-pose ``status`` (see :data:`STATUSES`): a solver that gives
up (iteration limit, numerical trouble) is ``"solver_stopped"``, never
``"infeasible"``.
"""

from __future__ import annotations

from collections.abc import Callable

from ..errors import InputError, UnknownNameError
from ..robot import Robot
from . import pinv, polygon_method, qp
from .problem import (
    ACTIVE_TOL,
    FEASIBLE,
    INFEASIBLE,
    OPTIMAL,
    SOLVER_STOPPED,
    STATUSES,
    TensionProblem,
    TensionResult,
    build_problem,
    clamp_to_bounds,
    finish,
    within_bounds,
)

__all__ = [
    "ACTIVE_TOL",
    "BACKENDS",
    "FEASIBLE",
    "INFEASIBLE",
    "METHODS",
    "OPTIMAL",
    "SOLVER_STOPPED",
    "STATUSES",
    "TensionProblem",
    "TensionResult",
    "build_problem",
    "clamp_to_bounds",
    "finish",
    "solve_problem",
    "solve_tensions",
    "within_bounds",
]

BACKENDS: dict[str, Callable[[TensionProblem], TensionResult]] = {
    "pinv": pinv.solve,
    "polygon": polygon_method.solve,
    "qp": qp.solve,
}
"""The registered backends, one module each; a new solver registers here."""


METHODS = ("auto", "pinv", "polygon", "qp")


def solve_problem(problem: TensionProblem, method: str = "auto") -> TensionResult:
    """Solve a built :class:`TensionProblem` with ``method`` (see module docstring)."""
    backends = BACKENDS
    if method == "auto":
        if problem.m == 6:  # the tensions are unique, -W^-1 w_ext, where W has rank 6
            return pinv.solve_unique(problem)
        method = "polygon" if problem.m == 8 else "qp"
    if method not in backends:
        raise UnknownNameError("tension method", method, METHODS)
    if method == "polygon" and problem.m - 6 != 2:
        raise InputError(
            f"method 'polygon' needs redundancy m - 6 = 2, this robot has m = {problem.m}; use 'qp'"
        )
    return backends[method](problem)


def solve_tensions(
    robot: Robot,
    poses: object,
    w_ext: object = None,
    t_min: object = None,
    t_max: object = None,
    method: str = "auto",
    *,
    codegen: bool = False,
) -> TensionResult:
    """Tension distribution at N poses: tau = -W^+ w_ext + N lam (paper Eq. 18-19).

    Args:
        robot: the robot.
        poses: (N, 6) or (6,) poses [m, rad].
        w_ext: total external wrench [N, N m], (6,) or (N, 6); default gravity, w_g(x).
        t_min, t_max: tension bounds [N], scalar, (m,) or per pose (N, m); default the
            robot's. t_max may be +inf.
        method: ``auto``, ``pinv``, ``polygon`` or ``qp``.
        codegen: evaluate the model through generated C code (compiled once per robot
            and cached on disk); faster for large batches.

    Returns:
        A :class:`TensionResult`; infeasible poses have ``found = False``.
    """
    if method not in METHODS:
        raise UnknownNameError("tension method", method, METHODS)
    return solve_problem(build_problem(robot, poses, w_ext, t_min, t_max, codegen=codegen), method)
