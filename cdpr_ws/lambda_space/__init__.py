"""The numerical lambda-space core (paper Eq. 18-19, section 6.3), batched.

Every equilibrium tension vector is ``tau = tau_p + N lam`` (N an orthonormal basis of
ker W); the bounds on tau are half-planes in lam, and the minimum-norm tension is the
point of their intersection nearest the origin. This package holds that numerics and
nothing else: it imports numpy and :mod:`cdpr_ws.errors` only, never the robot, the
model or the tension solvers, which are built on it.

* :mod:`.decomposition`: :func:`decompose` (tau_p and N from W, w), :func:`halfplanes`,
  the tolerances ``DECOMP_TOL`` and ``RANK_TOL``; for W of any rank,
  :func:`least_norm_tensions` (-W^+ w by SVD) and :func:`range_equations` (the
  equilibrium in a rank-revealing form, for LPs);
* :mod:`.min_norm`: :func:`min_norm_point`, the exact minimum-norm point for r = 2, and
  the tolerances ``FEAS_TOL`` and ``PARALLEL_TOL``;
* :mod:`.region`: :class:`FeasibilityPolygon`, the whole region of one pose (vertices,
  area, boundedness), built by :func:`polygon_from_halfplanes` /
  :func:`polygon_from_decomposition`.
"""

from .decomposition import (
    DECOMP_TOL,
    RANGE_TOL,
    RANK_TOL,
    Decomposition,
    decompose,
    halfplanes,
    least_norm_tensions,
    range_equations,
)
from .min_norm import FEAS_TOL, PARALLEL_TOL, MinNormResult, min_norm_point
from .region import (
    ConstraintLine,
    FeasibilityPolygon,
    polygon_from_decomposition,
    polygon_from_halfplanes,
)

__all__ = [
    "DECOMP_TOL",
    "FEAS_TOL",
    "PARALLEL_TOL",
    "RANGE_TOL",
    "RANK_TOL",
    "ConstraintLine",
    "Decomposition",
    "FeasibilityPolygon",
    "MinNormResult",
    "decompose",
    "halfplanes",
    "least_norm_tensions",
    "min_norm_point",
    "polygon_from_decomposition",
    "polygon_from_halfplanes",
    "range_equations",
]
