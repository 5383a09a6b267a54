"""The numerical lambda-space core (paper Eq. 18-19, section 6.3), batched.

Every equilibrium tension vector is ``tau = tau_p + N lam`` (N an orthonormal basis of
ker W); the bounds on tau are half-planes in lam, and the minimum-norm tension is the
point of their intersection nearest the origin. This package holds that numerics and
nothing else: it imports numpy and :mod:`cdpr_ws.errors` only, never the robot, the
model or the tension solvers, which are built on it.

* :mod:`.decomposition`: :func:`decompose` (tau_p and N from W, w), :func:`halfplanes`,
  the tolerances ``DECOMP_TOL`` and ``RANK_TOL``;
* :mod:`.min_norm`: :func:`min_norm_point`, the exact minimum-norm point for r = 2, and
  the tolerances ``FEAS_TOL`` and ``PARALLEL_TOL``;
* :mod:`.region`: :class:`FeasibilityPolygon`, the whole region of one pose (vertices,
  area, boundedness), built by :func:`polygon_from_halfplanes` /
  :func:`polygon_from_decomposition`.
"""

from .decomposition import DECOMP_TOL, RANK_TOL, Decomposition, decompose, halfplanes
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
    "RANK_TOL",
    "ConstraintLine",
    "Decomposition",
    "FeasibilityPolygon",
    "MinNormResult",
    "decompose",
    "halfplanes",
    "min_norm_point",
    "polygon_from_decomposition",
    "polygon_from_halfplanes",
]
