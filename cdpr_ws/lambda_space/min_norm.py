"""The minimum-norm point of a 2-D polygon given as half-planes (paper Eq. 19), batched.

In the lambda-space of :mod:`.decomposition`, ``|tau|^2 = |tau_p|^2 + |lam|^2``, so
the minimum-norm feasible tension is the point of ``{lam : A lam <= c}`` nearest the
origin. It is found exactly: the origin when that is feasible, and otherwise the
least-norm of the minimum-norm feasible points of the lines the origin violates (each
found by an exact 1-D interval computation along its line; see :func:`_min_norm_chunk`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["FEAS_TOL", "PARALLEL_TOL", "MinNormResult", "min_norm_point"]

FEAS_TOL = 1e-9
"""Absolute tolerance [N] on a tension bound when a candidate is tested for feasibility."""

PARALLEL_TOL = 1e-12
"""Relative size [-] under which a geometric quantity counts as zero: a row with
|a| <= PARALLEL_TOL is no line, and lines j, l with |a_l . d_j| <= PARALLEL_TOL |a_l|
(d_j the unit direction of j) are parallel."""

CHUNK = 2048
"""Poses per vectorised chunk of :func:`min_norm_point`."""


@dataclass(frozen=True)
class MinNormResult:
    """Nearest feasible point of ``{lam : A lam <= c}`` to the origin, per pose.

    Attributes:
        lam: (N, 2) [N]; NaN where not found.
        found: (N,) bool, the polygon is non-empty.
        active: (N, 2m) bool, constraints with ``|A lam - c| <= tol`` at lam.
    """

    lam: np.ndarray
    found: np.ndarray
    active: np.ndarray


def min_norm_point(a: np.ndarray, c: np.ndarray, tol: float = FEAS_TOL) -> MinNormResult:
    """Exact minimum-norm point of 2-D polygons given as half-planes, batched.

    Args:
        a: (N, K, 2) constraint normals (rows need not be unit).
        c: (N, K) right-hand sides [N]; +inf rows are inactive.
        tol: feasibility tolerance [N] on ``A lam - c``.
    """
    a = np.asarray(a, dtype=float)
    c = np.asarray(c, dtype=float)
    if a.ndim != 3 or a.shape[2] != 2:
        raise InputError(f"a: min_norm_point is for a 2-D lambda-space (N, K, 2), got {a.shape}")
    n, k, _ = a.shape
    if c.shape != (n, k):
        raise InputError(f"c: expected shape {(n, k)} to match a, got {c.shape}")
    lam = np.full((n, 2), np.nan)
    found = np.zeros(n, dtype=bool)
    active = np.zeros((n, k), dtype=bool)
    for start in range(0, n, CHUNK):
        sl = slice(start, min(start + CHUNK, n))
        r = _min_norm_chunk(a[sl], c[sl], tol)
        lam[sl], found[sl], active[sl] = r
    return MinNormResult(lam=lam, found=found, active=active)


def _min_norm_chunk(
    a: np.ndarray, c: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact search; see :func:`min_norm_point`.

    1. The origin, where feasible, is optimal.
    2. Otherwise the optimum lam* lies on the boundary, on a line j the origin violates
       (KKT: lam* = -sum mu_l a_l, mu >= 0, so some active l has c_l = a_l . lam* < 0).
       On each line j, the feasible points form an interval [t_lo, t_hi] of
       lam = p_j + t d_j (p_j the foot of the perpendicular from the origin, d_j the unit
       direction of the line); its minimum-norm point is t = clip(0, t_lo, t_hi). Every
       such point is in the polygon, so lam* is the one of least norm over the lines.
       This is O(K^2) per pose, against O(K^3) for enumerating vertices.
    """
    n = a.shape[0]
    lam = np.full((n, 2), np.nan)
    with np.errstate(all="ignore"):
        origin_ok = np.all(c >= -tol, axis=1)
        lam[origin_ok] = 0.0
        rest = np.nonzero(~origin_ok)[0]
        if rest.size:
            ar, cr = a[rest], c[rest]
            # only the lines the origin violates can carry the optimum; poses are grouped
            # by their number v of violated lines so that no pose pays for another's
            count = np.sum(cr < -tol, axis=1)
            for v in np.unique(count):
                grp = np.nonzero(count == v)[0]
                if v == 0:
                    continue  # NaN rows (rank-deficient W): nothing is feasible
                cand, ok = _best_on_lines(ar[grp], cr[grp], int(v), tol)
                lam[rest[grp[ok]]] = cand[ok]
        found = ~np.isnan(lam[:, 0])
        slack = np.einsum("nkd,nd->nk", a, np.where(found[:, None], lam, 0.0)) - c
        act = (np.abs(slack) <= tol) & found[:, None]
    return lam, found, act


def _best_on_lines(
    ar: np.ndarray, cr: np.ndarray, v: int, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least-norm feasible point over the v most violated lines of each pose."""
    nrm = np.sqrt(ar[..., 0] ** 2 + ar[..., 1] ** 2)
    sel = np.argsort(cr, axis=1)[:, :v]
    aj = np.take_along_axis(ar, sel[..., None], axis=1)  # (n, v, 2)
    cj = np.take_along_axis(cr, sel, axis=1)
    nj = np.take_along_axis(nrm, sel, axis=1)
    inv = np.where(nj > PARALLEL_TOL, 1.0 / nj, np.nan)
    cfin = np.where(np.isfinite(cj), cj, np.nan)  # lines at infinity: no candidate
    p = aj * (cfin * inv * inv)[..., None]  # (n, v, 2) feet of perpendiculars
    d = np.stack([-aj[..., 1] * inv, aj[..., 0] * inv], axis=-1)  # unit directions
    ax, ay = ar[:, None, :, 0], ar[:, None, :, 1]  # (n, 1, K)
    coef = d[..., 0, None] * ax + d[..., 1, None] * ay  # (n, v, K): a_l . d_j
    rhs = cr[:, None, :] - (p[..., 0, None] * ax + p[..., 1, None] * ay)
    small = np.abs(coef) <= PARALLEL_TOL * nrm[:, None, :]
    ratio = rhs / np.where(small, np.nan, coef)
    t_hi = np.min(np.where(~small & (coef > 0), ratio, np.inf), axis=2)
    t_lo = np.max(np.where(~small & (coef < 0), ratio, -np.inf), axis=2)
    t = np.where(t_lo <= t_hi, np.clip(0.0, t_lo, t_hi), 0.5 * (t_lo + t_hi))
    cand = p + t[..., None] * d
    slack = cand[..., 0, None] * ax + cand[..., 1, None] * ay - cr[:, None, :]
    feas = np.all(slack <= tol, axis=2)  # NaN candidates compare False
    norm2 = np.where(feas, cand[..., 0] ** 2 + cand[..., 1] ** 2, np.inf)
    best = np.argmin(norm2, axis=1)
    rows = np.arange(ar.shape[0])
    return cand[rows, best], np.isfinite(norm2[rows, best])
