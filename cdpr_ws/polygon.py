"""The feasibility polygon of a robot at one pose (paper section 6.3, Fig. 24).

:func:`feasibility_polygon` builds the tension problem of a robot at a pose (through
:func:`cdpr_ws.tension.build_problem`, so the decomposition is the one the tension
solvers use) and returns the region of :mod:`cdpr_ws.lambda_space`. The numerics live
there; this module is the robot-level entry point, above ``tension``.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError
from .lambda_space import ConstraintLine, FeasibilityPolygon, polygon_from_decomposition
from .model import as_poses
from .robot import Robot
from .tension import build_problem

__all__ = ["ConstraintLine", "FeasibilityPolygon", "feasibility_polygon"]


def feasibility_polygon(
    robot: Robot,
    pose: object,
    t_min: object = None,
    t_max: object = None,
    w_ext: object = None,
    *,
    clip: float | None = None,
) -> FeasibilityPolygon:
    """The feasibility polygon Omega ∩ Sigma of ``robot`` at one pose (paper Fig. 24).

    Args:
        robot: a :class:`~cdpr_ws.robot.Robot` with m = 8 cables (redundancy 2).
        pose: (6,) pose [m, rad].
        t_min, t_max: bounds [N], scalar or (m,); default the robot's. t_max may be inf.
        w_ext: external wrench [N, N m], default gravity.
        clip: clip-box half-width [N] for an unbounded polygon (see
            :func:`polygon_from_halfplanes`).

    The decomposition is the one ``solve_tensions`` uses (``build_problem``), so lambda*
    and emptiness agree with ``solve_tensions(method="polygon")``. Where W is rank
    deficient the polygon is reported empty (``solve_tensions`` gives found = False).
    """
    if robot.redundancy != 2:
        raise InputError(
            f"feasibility_polygon needs redundancy 2 (m = 8 cables); robot "
            f"{robot.name!r} has m = {robot.m}"
        )
    x = as_poses(pose, name="pose")
    if x.shape[0] != 1:
        raise InputError(f"pose: expected one pose (6,), got {x.shape[0]} poses")
    problem = build_problem(robot, x, w_ext, t_min, t_max)
    dec = problem.decomposition()
    lo, hi = problem.t_min[0], problem.t_max[0]
    if not dec.ok[0]:
        m = robot.m
        nan_n = np.full((m, 2), np.nan)
        return FeasibilityPolygon(
            A=np.zeros((2 * m, 2)),
            c=np.full(2 * m, np.nan),
            cable=np.repeat(np.arange(1, m + 1), 2),
            bound=tuple("max" if j % 2 == 0 else "min" for j in range(2 * m)),
            vertices=np.zeros((0, 2)),
            vertex_on_clip=np.zeros(0, dtype=bool),
            dimension=-1,
            area=0.0,
            clipped_area=0.0,
            empty=True,
            bounded=True,
            recession=np.zeros((0, 2)),
            clip=None,
            lam=np.full(2, np.nan),
            active=np.zeros(2 * m, dtype=bool),
            tau=np.full(m, np.nan),
            tau_p=np.full(m, np.nan),
            N=nan_n,
            t_min=lo,
            t_max=hi,
        )
    return polygon_from_decomposition(dec.tau_p[0], dec.N[0], lo, hi, clip=clip)
