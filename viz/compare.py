"""Compare one set (``sfw``, ``rsfw_k``, ...) of two workspace results: the points only
in A, only in B, and in both, on the union of their grids, with volumes.

The viewer's files panel uses this; the comparison itself lives in
:mod:`cdpr_ws.compare` (``cdpr-ws compare DIR1 DIR2`` uses it too), re-exported here.
"""

from __future__ import annotations

from cdpr_ws.compare import LATTICE_TOL, PARTS, Comparison, compare_results

__all__ = ["LATTICE_TOL", "PARTS", "Comparison", "compare_results"]
