"""Batched static-feasibility tests per pose: SFW, pseudo-inverse, RSFW_k, partial release.

Every equilibrium tension vector at a pose is ``tau = tau_p + N lam`` (paper Eq. 18),
with ``N`` (m x r) an orthonormal basis of ker W and ``lam`` in R^r. Cable i's bounds
``t_min_i <= tau_i <= t_max_i`` are a *strip* of the lam-space,

    S_i = { lam : |e_i + N_i . lam| <= h_i },   mid_i = (t_min_i + t_max_i) / 2,
          h_i = (t_max_i - t_min_i) / 2,         e_i = tau_p_i - mid_i,

and the feasibility polygon (paper section 6.3) is the intersection of the m strips.
This module answers, per pose and exactly for redundancy r = 2 (m = 8):

* ``margin_sfw`` [N]: ``max over equilibrium tau of min_i min(tau_i - t_min_i,
  t_max_i - tau_i)``. The pose is in the SFW iff it is >= 0 (to ``tol``). Positive:
  every cable can move that far from both bounds, and the polygon contains a disc of
  that radius in lam-units (|N_i| <= 1). Negative: minus the smallest widening of all
  bounds that would make the pose feasible;
* ``margin_pinv`` [N]: the same slack at lam = 0 only (the pseudo-inverse tensions);
* ``margin_rsfw[:, k]`` [N]: the least of ``margin_sfw`` and the released margin, as
  ``margin_sfw`` with cable k released, tau_k = 0 exactly (bounds [0, 0], not shrunk),
  the slack taken over the other cables. The robot operates in the SFW, and releasing
  cable k takes it from there to tau_k = 0: so RSFW_k is inside the SFW, also when
  t_min_k > 0 (where the released polygon alone can be non-empty outside the SFW);
* ``min_tension[:, k]`` [N]: min tau_k over equilibrium tensions with every other
  cable within its bounds and 0 <= tau_k <= t_max_k (a partial release; t_min_k is
  dropped because releasing means going below it). NaN where no such tension exists;
  exactly 0 inside RSFW_k.

How (r = 2, see docs/workspace.md for the derivation):

* Helly's theorem in the plane: convex sets have a common point iff every three do.
  For three strips i, j, k the cross products ``g_i = N_j x N_k``, ``g_j = N_k x N_i``,
  ``g_k = N_i x N_j`` satisfy ``sum g_l N_l = 0``, hence ``sum g_l u_l = E`` with
  ``u_l = e_l + N_l . lam`` and ``E = sum g_l e_l`` for every lam. The three strips
  shrunk by t meet iff ``|E| <= sum |g_l| (h_l - t)``, so their margin is
  ``(sum |g_l| h_l - |E|) / sum |g_l|`` and ``margin_sfw`` is the least such value
  over the C(m, 3) triples (and min h_i). It is evaluated relative to the bounds, as
  ``min(sum g+_l d_lo_l + g-_l d_hi_l, sum g+_l d_hi_l + g-_l d_lo_l) / sum |g_l|`` with
  ``d_lo = tau_p - t_min``, ``d_hi = t_max - tau_p``, ``g+ = max(g, 0)``,
  ``g- = max(-g, 0)``: sums of terms of one sign, so no bound-sized number is ever
  subtracted from another and t_max = 1e20 or 1e300 N stays exact.
* RSFW_k: the feasible set lies on the line tau_k = 0; intervals on a line meet iff
  every two do (Helly in 1-D), which is the triple formula with u_k = 0 and cable k
  not shrunk: ``(|g_i| h_i + |g_j| h_j - |E_k|) / (|g_i| + |g_j|)`` with
  ``E_k = g_i e_i + g_j e_j + g_k tau_p_k``, least over the pairs (i, j) of other cables.
* min tau_k over a 2-D polygon is attained at a vertex, so it is the largest, over
  pairs (i, j), of min tau_k over the parallelogram S_i and S_j:
  ``tau_p_k + (g_i e_i + g_j e_j) / g_k - (|g_i| h_i + |g_j| h_j) / |g_k|``, clipped at
  0. It is valid iff the line tau_k = value meets the polygon (the RSFW formula at that
  value), which also detects an empty polygon.

Each is a closed form on m * C(m-1, 2) = 168 (m = 8) oriented triples per pose,
vectorised over poses. With m = 6 (r = 0) the tensions are unique, ``-W^-1 w``: the SFW
margin is their bound slack and no cable can be released. Other redundancies, and poses
where W is rank-deficient, fall back to one scipy HiGHS LP per quantity and pose
(:func:`lp_margins`).

Load sets and orientation sets (:mod:`cdpr_ws.sets`, :func:`classify_set`): a pose is
in a set when it is at every vertex wrench and every sampled orientation; the margins
are the least over them and ``min_tension`` the largest. W and N do not depend on the
wrench, so the closed forms share their cross products across the vertices.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations

import numpy as np

from . import polygon_kernel
from .errors import Cancelled, InputError, SolverError, UnknownNameError
from .lambda_space import DECOMP_TOL, FEAS_TOL, decompose, least_norm_tensions, range_equations
from .model import as_poses, get_model
from .robot import Robot
from .sets import LoadSet

__all__ = [
    "METHODS",
    "Feasibility",
    "classify_decomposed",
    "classify_poses",
    "classify_set",
    "compiled_kernel",
    "lp_margins",
    "polygon_margins",
    "vertex_statics",
]

METHODS = ("auto", "polygon", "lp")
"""``polygon``: the exact closed forms (redundancy 2 only); ``lp``: scipy HiGHS per pose;
``auto``: polygon when m - 6 = 2, else lp."""

KERNEL_CHUNK = 256
"""Poses per call of the numpy kernel (the C kernel takes any number): keeps the
(168, chunk) temporaries (344 KB each) in the L2 cache, and their peak (a few MB) under
glibc's heap trim threshold. At 1,024 the temporaries (1.4 MB each, about 25 MB per
call) were returned to the kernel and faulted back in on every call until a large free
raised the threshold: 3.5 page faults per pose, +75 % CPU time in a fresh process
(docs/benchmarks.md, "Fine grids")."""

KERNELS = ("auto", "c", "numpy")
"""Implementations of :func:`polygon_margins`: ``c`` compiled (:mod:`.polygon_kernel`),
``numpy`` the vectorised reference and fallback, ``auto`` c when it compiles."""

DEFAULT_KERNEL = "auto"
"""The kernel :func:`polygon_margins` uses when none is given (so every classification,
``compute_workspace`` included); set it to ``numpy`` to time or check the reference."""

BOUND_CAP = 1e300
"""[N] An infinite t_max is classified as this one (the margins then read up to
BOUND_CAP / 2 instead of inf): the bound-relative closed forms are exact there."""

DEGENERATE = 1e-12
"""Triples and pairs whose denominator (``sum |g_l|``, ``|g_i| + |g_j|``, ``|g_k|``) is
below this are skipped (NaN, which the least/largest over them ignores): their null-space
rows are parallel (or nearly 0), the quotient is round-off over round-off, and the strips
they bound are bounded by the triples that hold a crossing strip. Exactly parallel rows
occur at symmetric poses of symmetric robots (IPAnema 1 at (0.5, 0.5, 0): cables 1-4),
where a quotient of 1e-17 by 1e-17 gave a margin 1.7 N low (tests/test_caspr.py)."""


@lru_cache(maxsize=8)
def _layout(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Index arrays of the oriented triples.

    Returns (I, J, KU, PU): I, J (m, P) are, for cable k, the P = C(m-1, 2) pairs i < j
    of the other cables, ordered so that the C(k, 2) pairs with j < k come first; the
    entries (KU[q], PU[q]) pick each unordered triple i < j < k once.
    """
    rows_i, rows_j = [], []
    for k in range(m):
        others = [q for q in range(m) if q != k]
        pairs = sorted(combinations(others, 2), key=lambda p: (p[1] > k, p))
        rows_i.append([p[0] for p in pairs])
        rows_j.append([p[1] for p in pairs])
    ku = [k for k in range(m) for _ in range(k * (k - 1) // 2)]
    pu = [p for k in range(m) for p in range(k * (k - 1) // 2)]
    return (
        np.array(rows_i, dtype=np.intp),
        np.array(rows_j, dtype=np.intp),
        np.array(ku, dtype=np.intp),
        np.array(pu, dtype=np.intp),
    )


def _check_bounds(t_min: np.ndarray, t_max: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(t_min, dtype=float).reshape(-1)
    hi = np.asarray(t_max, dtype=float).reshape(-1)
    if lo.shape != (m,) or hi.shape != (m,):
        raise InputError(f"t_min and t_max must have shape ({m},), got {lo.shape}, {hi.shape}")
    if not (np.all(np.isfinite(lo)) and not np.any(np.isnan(hi))):
        raise InputError("t_min must be finite and t_max a number or +inf")
    if np.any(lo > hi) or np.any(lo < 0):
        raise InputError("tension bounds must satisfy 0 <= t_min <= t_max")
    # +inf acts as BOUND_CAP: exact, since the closed forms never subtract bound-sized
    # numbers (and HiGHS takes any bound >= 1e20 as infinite)
    return lo, np.minimum(hi, BOUND_CAP)


def compiled_kernel() -> bool:
    """True when :func:`polygon_margins` runs the compiled C kernel by default (it is not
    set to ``numpy`` by :data:`DEFAULT_KERNEL`, and it compiles)."""
    return DEFAULT_KERNEL != "numpy" and polygon_kernel.load() is not None


def _kernel_r2(
    tau_p: np.ndarray,
    n0: np.ndarray,
    n1: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float,
    release_map: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Closed forms of the module docstring on one chunk, poses along the LAST axis.

    Every slack is a sum of non-negative-weighted distances to the bounds,
    ``g+ (tau_p - t_min) + g- (t_max - tau_p)`` (``g+ = max(g, 0)``, ``g- = max(-g, 0)``),
    never a difference of two bound-sized numbers: exact at any scale of the bounds
    (t_max = 1e20 or 1e300 N against tensions of 100 N).

    Args:
        tau_p: (V, m, n) [N], one per vertex wrench of a load set (the cross products
            depend on W only, so they are shared); n0, n1: (m, n), the two columns of
            N; lo, hi: (m,) [N].

    Returns:
        (sfw (n,), rsfw (m, n), min_tension (m, n) or None) [N], the least margins and
        the largest minimum tension over the V vertices.
    """
    m = tau_p.shape[1]
    ii, jj, ku, pu = _layout(m)
    kk = np.arange(m)[:, None]
    h = 0.5 * (hi - lo)
    others_h = np.where(np.eye(m, dtype=bool), np.inf, h).min(axis=1)[:, None]  # min_{i!=k}
    cross = n0[:, None, :] * n1[None, :, :]  # cross[a, b] = N_a x N_b
    cross -= n1[:, None, :] * n0[None, :, :]
    g_k = cross[ii, jj]  # (m, P, n): N_i x N_j
    g_i = cross[jj, kk]  # N_j x N_k
    g_j = cross[kk, ii]  # N_k x N_i
    del cross
    gp_i = np.maximum(g_i, 0.0)
    gn_i = gp_i - g_i
    gp_j = np.maximum(g_j, 0.0)
    gn_j = gp_j - g_j
    del g_i, g_j
    d_ij = gp_i + gn_i
    d_ij += gp_j
    d_ij += gn_j
    gk = g_k[ku, pu]  # (C(m,3), n): each unordered triple once
    gkp = np.maximum(gk, 0.0)
    gkn = gkp - gk
    den = gkp + gkn
    den += d_ij[ku, pu]
    den = np.where(den < DEGENERATE, np.nan, den)  # parallel rows: skipped (DEGENERATE)
    abs_gk = None
    if release_map:
        abs_gk = np.abs(g_k)
        abs_gk[abs_gk < DEGENERATE] = np.nan
    d_line = np.where(d_ij < DEGENERATE, np.nan, d_ij)
    geom = (g_k, gp_i, gn_i, gp_j, gn_j, d_ij, gkp, gkn, den, abs_gk, d_line)
    sfw, rsfw, low = _vertex_r2(tau_p[0], geom, lo, hi, h, others_h, tol, release_map)
    for v in range(1, tau_p.shape[0]):
        a, b, c = _vertex_r2(tau_p[v], geom, lo, hi, h, others_h, tol, release_map)
        np.minimum(sfw, a, out=sfw)
        np.minimum(rsfw, b, out=rsfw)
        if low is not None:
            np.maximum(low, c, out=low)  # NaN (no partial release at a vertex) stays
    return sfw, rsfw, low


def _vertex_r2(tau_p, geom, lo, hi, h, others_h, tol, release_map):
    """The margins of :func:`_kernel_r2` for one vertex's tau_p (m, n) [N]."""
    g_k, gp_i, gn_i, gp_j, gn_j, _, gkp, gkn, den, abs_gk, d_line = geom
    ii, jj, ku, pu = _layout(tau_p.shape[0])
    d_lo = tau_p - lo[:, None]  # distances to the bounds, (m, n) [N]
    d_hi = hi[:, None] - tau_p
    # pair slacks: up_ij = sum over l in {i, j} of g+ d_lo + g- d_hi, dn_ij with the
    # bounds swapped
    lo_i, hi_i, lo_j, hi_j = d_lo[ii], d_hi[ii], d_lo[jj], d_hi[jj]
    up_ij = gp_i * lo_i
    up_ij += gn_i * hi_i
    up_ij += gp_j * lo_j
    up_ij += gn_j * hi_j
    dn_ij = gp_i * hi_i
    dn_ij += gn_i * lo_i
    dn_ij += gp_j * hi_j
    dn_ij += gn_j * lo_j
    del lo_i, hi_i, lo_j, hi_j
    # SFW: each unordered triple once
    up = gkp * d_lo[ku]
    up += gkn * d_hi[ku]
    up += up_ij[ku, pu]
    dn = gkp * d_hi[ku]
    dn += gkn * d_lo[ku]
    dn += dn_ij[ku, pu]
    np.minimum(up, dn, out=up)
    up /= den
    sfw = np.minimum(np.fmin.reduce(up, axis=0), h.min())
    del up, dn
    # RSFW_k: the line tau_k = 0
    gt = g_k * tau_p[:, None, :]
    rsfw = _line_margin(up_ij, dn_ij, d_line, gt, others_h)
    if not release_map:
        return sfw, rsfw, None
    # min tau_k: largest pairwise parallelogram minimum, clipped at 0
    val = np.where(g_k > 0, dn_ij, up_ij)
    val /= abs_gk
    low = np.fmax.reduce(-val, axis=1)
    low += tau_p
    np.maximum(low, 0.0, out=low)  # NaN stays NaN: no pair bounded it
    released = rsfw >= -tol
    if np.any(lo > 0):
        # t_min > 0: the polygon with cable k in [0, t_max_k] may be non-empty outside
        # the SFW: the value is valid iff the line tau_k = low meets the other strips
        gt = g_k * (tau_p - low)[:, None, :]
        line = _line_margin(up_ij, dn_ij, d_line, gt, others_h)
        valid = (line >= -tol) & (low <= hi[:, None] + tol)
        valid |= sfw >= -tol  # the SFW polygon lies inside the relaxed one
    else:
        # t_min = 0: that polygon is the SFW polygon itself
        valid = np.broadcast_to(sfw >= -tol, low.shape)
    valid = valid | released
    low[released] = 0.0
    low[~valid] = np.nan
    return sfw, rsfw, low


def _line_margin(
    up_ij: np.ndarray, dn_ij: np.ndarray, d_ij: np.ndarray, gt: np.ndarray, others_h: np.ndarray
) -> np.ndarray:
    """Margin on the line tau_k = v (m, n) [N]: least over the pairs (i, j) of
    ``min(up_ij + g_k (tau_p_k - v), dn_ij - g_k (tau_p_k - v)) / d_ij`` (``gt`` is
    ``g_k (tau_p_k - v)``; pairs whose d_ij is NaN are skipped) and min h of the others."""
    a = up_ij + gt
    np.subtract(dn_ij, gt, out=gt)
    np.minimum(a, gt, out=a)
    a /= d_ij
    return np.minimum(np.fmin.reduce(a, axis=1), others_h)  # NaN-propagating min


def polygon_margins(
    tau_p: np.ndarray,
    nb: np.ndarray,
    t_min: np.ndarray,
    t_max: np.ndarray,
    *,
    release_map: bool = True,
    tol: float = FEAS_TOL,
    kernel: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Exact margins for redundancy 2 from the decomposition, batched.

    Args:
        tau_p: pseudo-inverse tensions (N, m) [N], or (V, N, m): one per vertex wrench
            of a load set (W and N do not depend on the wrench); the margins are then
            the least over the vertices and ``min_tension`` the largest (NaN if NaN at
            any vertex), which is exact for the convex hull of the vertices.
        nb: orthonormal null-space bases (N, m, 2).
        t_min, t_max: bounds (m,) [N], finite.
        release_map: also compute ``min_tension``.
        tol: feasibility tolerance [N] used to validate ``min_tension``.
        kernel: None (:data:`DEFAULT_KERNEL`), ``auto`` (the compiled C kernel of
            :mod:`cdpr_ws.polygon_kernel`, or numpy when it cannot be compiled), ``c``
            (the C kernel; InputError if it cannot be compiled) or ``numpy`` (the
            vectorised reference). Both give the same margins (the same operations in
            the same order).

    Returns:
        ``(margin_sfw (N,), margin_rsfw (N, m), min_tension (N, m) or None)`` [N], as
        defined in the module docstring.
    """
    tau_p = np.asarray(tau_p, dtype=float)
    nb = np.asarray(nb, dtype=float)
    if tau_p.ndim == 2:
        tau_p = tau_p[None]
    if tau_p.ndim != 3 or tau_p.shape[0] < 1:
        raise InputError(f"tau_p must have shape (N, m) or (V, N, m), got {tau_p.shape}")
    _, n, m = tau_p.shape
    if nb.shape != (n, m, 2):
        raise InputError(
            f"polygon_margins needs r = 2 bases of shape ({n}, {m}, 2), got {nb.shape}"
        )
    lo, hi = _check_bounds(t_min, t_max, m)
    kernel = DEFAULT_KERNEL if kernel is None else kernel
    if kernel not in KERNELS:
        raise UnknownNameError("polygon kernel", kernel, KERNELS)
    if kernel != "numpy" and m <= polygon_kernel.MAX_CABLES:
        fun = polygon_kernel.load()
        if fun is not None:
            return polygon_kernel.polygon_r2(fun, tau_p, nb, lo, hi, tol, DEGENERATE, release_map)
    if kernel == "c":
        raise InputError(
            f"kernel 'c': the C polygon kernel is not available (no C compiler, or m = {m} "
            f"> {polygon_kernel.MAX_CABLES})"
        )
    sfw = np.empty(n)
    rsfw = np.empty((m, n))
    low = np.empty((m, n)) if release_map else None
    tp_t = np.ascontiguousarray(np.swapaxes(tau_p, 1, 2))  # (V, m, N)
    n0 = np.ascontiguousarray(nb[:, :, 0].T)
    n1 = np.ascontiguousarray(nb[:, :, 1].T)
    with np.errstate(divide="ignore", invalid="ignore"):
        for start in range(0, n, KERNEL_CHUNK):
            sl = slice(start, min(start + KERNEL_CHUNK, n))
            a, b, c = _kernel_r2(tp_t[:, :, sl], n0[:, sl], n1[:, sl], lo, hi, tol, release_map)
            sfw[sl] = a
            rsfw[:, sl] = b
            if low is not None:
                low[:, sl] = c
    return sfw, rsfw.T, None if low is None else low.T


def _linprog(c, a_ub, b_ub, a_eq, b_eq, bounds):
    from scipy.optimize import linprog

    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status not in (0, 2, 3):
        raise SolverError(f"scipy HiGHS LP failed: status {res.status}, {res.message}")
    return res


def _lp_margin(a_eq: np.ndarray, b_eq: np.ndarray, lo: np.ndarray, hi: np.ndarray, shrink):
    """max t s.t. a_eq tau = b_eq (the equilibrium W tau = -w, in the rank-revealing form
    of :func:`cdpr_ws.lambda_space.range_equations`), lo + shrink t <= tau <= hi -
    shrink t; -inf if infeasible.

    HiGHS takes bounds of 1e20 and more as infinite, so with such a t_max the LP may be
    unbounded: t is then at its true upper limit, half the narrowest shrunk interval.
    """
    m = a_eq.shape[1]
    eye = np.eye(m)
    a_ub = np.block([[eye, shrink[:, None]], [-eye, shrink[:, None]]])
    b_ub = np.concatenate([hi, -lo])
    a_eq = np.hstack([a_eq, np.zeros((a_eq.shape[0], 1))])
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    cap = float(np.max(hi - lo)) + 1.0
    res = _linprog(cost, a_ub, b_ub, a_eq, b_eq, [(None, None)] * m + [(None, cap)])
    if res.status == 3:
        return float(np.min(0.5 * (hi - lo)[shrink > 0], initial=cap))
    return -res.fun if res.status == 0 else -np.inf


def lp_margins(
    W: np.ndarray,
    w: np.ndarray,
    t_min: np.ndarray,
    t_max: np.ndarray,
    *,
    sfw: bool = True,
    rsfw: bool | Sequence[int] = True,
    release_map: bool = True,
    tol: float = FEAS_TOL,
    cancel: threading.Event | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The margins of :func:`polygon_margins` by scipy HiGHS, one LP per quantity and pose.

    Any redundancy, and rank-deficient W. Slow (about a millisecond per LP): it is the
    fallback, not the fast path.

    Args:
        W: wrench matrices (N, 6, m); w: external wrenches (N, 6) [N, N m].
        t_min, t_max: bounds (m,) [N].
        sfw: compute ``margin_sfw`` (else NaN).
        rsfw: compute ``margin_rsfw``: True (every cable), False, or the 0-based cables
            to compute (the others are NaN); release_map: compute ``min_tension`` (it
            needs, and computes, every column of ``margin_rsfw``).
        tol: feasibility tolerance [N]; min_tension is 0 where margin_rsfw >= -tol.
        cancel: checked before every LP; when set, :class:`cdpr_ws.errors.Cancelled` is
            raised.
    """
    W = np.asarray(W, dtype=float)
    w = np.asarray(w, dtype=float)
    n, _, m = W.shape
    lo, hi = _check_bounds(t_min, t_max, m)
    if release_map or rsfw is True:
        cols = list(range(m))
    elif rsfw is False:
        cols = []
    else:
        cols = sorted({int(k) for k in rsfw})
        if any(k < 0 or k >= m for k in cols):
            raise InputError(f"rsfw: cable indices must be in 0..{m - 1}, got {cols}")
    out_s = np.full(n, np.nan)
    out_r = np.full((n, m), np.nan)
    low = np.full((n, m), np.nan) if release_map else None
    ones = np.ones(m)

    def check() -> None:
        if cancel is not None and cancel.is_set():
            raise Cancelled("LP classification cancelled")

    for p in range(n):
        eq = range_equations(W[p], w[p])
        if eq is None:  # w is outside the range of W: no tensions balance it
            out_s[p] = -np.inf if sfw else np.nan
            out_r[p, cols] = -np.inf
            continue
        if sfw:
            check()
            out_s[p] = _lp_margin(*eq, lo, hi, ones)
        for k in cols:
            check()
            lo_k, hi_k, s_k = lo.copy(), hi.copy(), ones.copy()
            lo_k[k] = hi_k[k] = s_k[k] = 0.0
            out_r[p, k] = _lp_margin(*eq, lo_k, hi_k, s_k)
        if low is not None:
            for k in range(m):
                if out_r[p, k] >= -tol:
                    low[p, k] = 0.0
                    continue
                check()
                bounds = [(lo[i], hi[i]) for i in range(m)]
                bounds[k] = (0.0, hi[k])
                res = _linprog(np.eye(m)[k], None, None, eq[0], eq[1], bounds)
                if res.status == 0:  # (bounded below by 0: never unbounded)
                    low[p, k] = max(float(res.fun), 0.0)
    return out_s, out_r, low


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Per-pose classification and margins (see the module docstring for definitions).

    Attributes:
        margin_sfw: (N,) [N]. margin_pinv: (N,) [N]. margin_rsfw: (N, m) [N], column k
            is cable k + 1 released. min_tension: (N, m) [N] or None; NaN where no
            partial release of that cable exists.
        lp: (N,) bool, poses classified by the LP fallback (other redundancy or
            rank-deficient W).
        tol: a set contains a pose when its margin is >= -tol [N].
        method: ``polygon``, ``lp`` or ``mixed``. solve_time: wall time [s].
    """

    margin_sfw: np.ndarray
    margin_pinv: np.ndarray
    margin_rsfw: np.ndarray
    min_tension: np.ndarray | None
    lp: np.ndarray
    tol: float
    method: str
    solve_time: float

    @property
    def sfw(self) -> np.ndarray:
        """(N,) bool: the pose is in the static feasible workspace."""
        return self.margin_sfw >= -self.tol

    @property
    def pinv(self) -> np.ndarray:
        """(N,) bool: the pseudo-inverse (lam = 0) tensions are within the bounds."""
        return self.margin_pinv >= -self.tol

    @property
    def rsfw(self) -> np.ndarray:
        """(N, m) bool: column k, the pose is in RSFW of cable k + 1 (it can be released)."""
        return self.margin_rsfw >= -self.tol

    @property
    def release_safe(self) -> np.ndarray:
        """(N,) bool: every single cable can be released (intersection of all RSFW_k)."""
        return np.all(self.rsfw, axis=1)

    @property
    def releasable_count(self) -> np.ndarray:
        """(N,) int: how many cables can be released at the pose."""
        return np.count_nonzero(self.rsfw, axis=1)

    def releasable(self, pose: int = 0) -> list[int]:
        """Cables (numbered 1..m) that can be released at pose index ``pose``."""
        return [int(k) + 1 for k in np.nonzero(self.rsfw[pose])[0]]

    def __len__(self) -> int:
        return self.margin_sfw.shape[0]


def _margins_r0(tau_p: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float, release_map: bool):
    """m = 6 (no redundancy): the tensions are unique, tau = tau_p = -W^-1 w (V, N, m).

    SFW margin: the bound slack of tau. RSFW_k: releasing needs tau_k = 0 exactly, which
    no other tension can compensate (-inf, unless |tau_k| <= tol). min_tension_k: tau_k
    itself where the other cables are within bounds and 0 <= tau_k <= t_max_k.
    """
    slack = np.minimum(tau_p - lo, hi - tau_p)  # (V, N, m)
    sfw = slack.min(axis=2)
    m = tau_p.shape[2]
    others = np.stack([np.delete(slack, k, axis=2).min(axis=2) for k in range(m)], axis=2)
    rsfw = np.where(np.abs(tau_p) <= tol, others, -np.inf)
    low = None
    if release_map:
        ok = (others >= -tol) & (tau_p >= -tol) & (tau_p <= hi + tol)
        low = np.where(ok, np.maximum(tau_p, 0.0), np.nan)
        low[rsfw >= -tol] = 0.0
        low = np.max(low, axis=0)  # NaN at any vertex stays NaN
    return sfw.min(axis=0), rsfw.min(axis=0), low


def _vertices(a: np.ndarray, ndim: int) -> np.ndarray:
    """``a`` with a leading vertex axis (V, ...), given the per-vertex rank ``ndim``."""
    a = np.asarray(a, dtype=float)
    return a[None] if a.ndim == ndim else a


def classify_decomposed(
    W: np.ndarray,
    w: np.ndarray,
    tau_p: np.ndarray,
    nb: np.ndarray,
    ok: np.ndarray,
    t_min: np.ndarray,
    t_max: np.ndarray,
    *,
    method: str = "auto",
    release_map: bool = True,
    tol: float = FEAS_TOL,
    sfw: bool = True,
    rsfw: bool | Sequence[int] = True,
    cancel: threading.Event | None = None,
) -> Feasibility:
    """Classify poses given their statics and decomposition (see :func:`classify_poses`).

    Args:
        W: (N, 6, m); w: (N, 6) or (V, N, 6) [N, N m], the total external wrench, or one
            per vertex of a load set; tau_p: (N, m) or (V, N, m) [N], likewise; nb:
            (N, m, r); ok: (N,) bool, W has rank 6 (where False, the pose goes to the LP).
        t_min, t_max: (m,) [N].
        sfw, rsfw, cancel: what the LP fallback computes and its cancel event, as in
            :func:`lp_margins` (the closed forms compute everything: they are cheap).
            Margins not computed are NaN, so their sets are empty.

    With V vertices a pose is in a set when it is at every vertex: the margins are the
    least over the vertices, ``min_tension`` the largest (exact for the convex hull of
    the vertices: the margins are concave and min_tension convex in the wrench).
    Redundancy r = 2 takes the polygon closed forms, r = 0 (m = 6) the unique tensions
    ``-W^-1 w`` and a bounds check; other r, and rank-deficient poses, the LP.
    """
    t0 = time.perf_counter()
    if method not in METHODS:
        raise UnknownNameError("classification method", method, METHODS)
    if not (np.isscalar(tol) and np.isfinite(tol) and tol >= 0):
        raise InputError(f"tol must be a finite number >= 0 [N], got {tol!r}")
    tau_v = _vertices(tau_p, 2)
    w_v = _vertices(w, 2)
    _, n, m = tau_v.shape
    lo, hi = _check_bounds(t_min, t_max, m)
    r = m - 6
    if method == "polygon" and r != 2:
        raise InputError(f"method 'polygon' needs m - 6 = 2 cables of redundancy, got m = {m}")
    use_lp = ~np.asarray(ok, dtype=bool)
    if method == "lp" or r not in (0, 2):
        use_lp[:] = True
    out_s = np.empty(n)
    out_r = np.empty((n, m))
    low = np.empty((n, m)) if release_map else None
    fast = ~use_lp
    if np.any(fast):
        if r == 2:
            a, b, c = polygon_margins(
                tau_v[:, fast], nb[fast], lo, hi, release_map=release_map, tol=tol
            )
        else:
            a, b, c = _margins_r0(tau_v[:, fast], lo, hi, tol, release_map)
        out_s[fast], out_r[fast] = a, b
        if low is not None:
            low[fast] = c
    if np.any(use_lp):
        for v in range(w_v.shape[0]):
            a, b, c = lp_margins(
                W[use_lp],
                w_v[v, use_lp],
                lo,
                hi,
                sfw=sfw or release_map or rsfw is True or bool(rsfw),  # rsfw_k is inside it
                rsfw=rsfw,
                release_map=release_map,
                tol=tol,
                cancel=cancel,
            )
            if v == 0:
                out_s[use_lp], out_r[use_lp] = a, b
                if low is not None:
                    low[use_lp] = c
            else:
                out_s[use_lp] = np.minimum(out_s[use_lp], a)
                out_r[use_lp] = np.minimum(out_r[use_lp], b)
                if low is not None:
                    low[use_lp] = np.maximum(low[use_lp], c)
    np.minimum(out_r, out_s[:, None], out=out_r)  # RSFW_k is inside the SFW
    singular = ~np.asarray(ok, dtype=bool)
    if np.any(singular):  # rank < 6: the least-norm tensions -W^+ w by SVD, if they balance w
        tau_v = tau_v.copy()
        for v in range(tau_v.shape[0]):
            tau_s, balanced = least_norm_tensions(W[singular], w_v[v, singular])
            tau_s[~balanced] = np.nan
            tau_v[v, singular] = tau_s
    with np.errstate(invalid="ignore"):
        pinv = np.minimum(hi - tau_v, tau_v - lo).min(axis=(0, 2))
    pinv = np.where(np.isnan(pinv), -np.inf, pinv)  # unbalanced: no pseudo-inverse solution
    if use_lp.all():
        name = "lp"
    elif use_lp.any():
        name = "mixed"
    else:
        name = "polygon" if r == 2 else "unique"
    return Feasibility(
        margin_sfw=out_s,
        margin_pinv=pinv,
        margin_rsfw=out_r,
        min_tension=low,
        lp=use_lp,
        tol=tol,
        method=name,
        solve_time=time.perf_counter() - t0,
    )


def decomposed_statics(
    robot: Robot, poses: np.ndarray, *, codegen: bool = True, w_ext: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(W, w, tau_p, N, ok) at validated poses (N, 6), via ``Model.tda``: under gravity,
    or under the total external wrench ``w_ext`` (6,) or (N, 6) [N, N m] when given.

    Poses where the fast symbolic decomposition is inaccurate are redone by QR
    (:func:`cdpr_ws.lambda_space.decompose`); ``ok`` is False where W is rank-deficient.
    """
    W, w, tau_p, nb, err = get_model(robot, codegen=codegen).tda(poses, w_ext)
    ok = np.ones(poses.shape[0], dtype=bool)
    bad = ~(err < DECOMP_TOL)
    if np.any(bad):
        sub = decompose(W[bad], w[bad])
        tau_p[bad] = sub.tau_p
        nb[bad] = sub.N
        ok[bad] = sub.ok
    return W, w, tau_p, nb, ok


def vertex_statics(
    robot: Robot, poses: np.ndarray, vertices: np.ndarray, *, codegen: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(W, w (V, N, 6), tau_p (V, N, m), N, ok) at validated poses (N, 6) under every
    vertex wrench of a load set, ``vertices`` (V, 6) or (V, N, 6) [N, N m] (totals,
    gravity included; :meth:`cdpr_ws.sets.LoadSet.vertices`).

    W and N do not depend on the wrench, and tau_p is linear in it: the model runs once
    (vertex 0), and each other vertex's tau_p is vertex 0's plus the minimum-norm
    solution of W dtau = -(w_v - w_0), by the model's own formula (dtau0 = [W_a^-1
    (w_0 - w_v); 0], then its component along ker W removed). Each is checked a
    posteriori as the model checks its own (|W tau_p + w| and |N^T tau_p|, relative, <
    DECOMP_TOL); poses that fail, or where vertex 0 needed the QR path, are redone by
    :func:`cdpr_ws.lambda_space.decompose` with that vertex's wrench.
    """
    verts = np.asarray(vertices, dtype=float)
    n = poses.shape[0]
    W, w0, tp0, nb, ok = decomposed_statics(robot, poses, codegen=codegen, w_ext=verts[0])
    v_count = verts.shape[0]
    m = W.shape[2]
    w = np.empty((v_count, n, 6))
    w[:] = verts if verts.ndim == 3 else verts[:, None, :]
    tau_p = np.empty((v_count, n, m))
    tau_p[0] = tp0
    if v_count == 1:
        return W, w, tau_p, nb, ok
    r = m - 6
    dw = np.moveaxis(w[1:] - w0[None], 0, 2)  # (N, 6, V-1)
    with np.errstate(all="ignore"):
        try:
            sol = np.linalg.solve(W[:, :, :6], -dw)  # (N, 6, V-1)
        except np.linalg.LinAlgError:  # a singular W_a somewhere: all by QR below
            sol = np.full_like(dw, np.nan)
        dt = np.concatenate([sol, np.zeros((n, r, v_count - 1))], axis=1)  # (N, m, V-1)
        if r:
            dt -= nb @ (np.swapaxes(nb, 1, 2) @ dt)
        tv = np.moveaxis(tp0[:, :, None] + dt, 2, 0)  # (V-1, N, m)
        res = np.abs(np.einsum("nij,vnj->vni", W, tv) + w[1:]).max(axis=2)
        err = res / (1.0 + np.abs(w[1:]).max(axis=2))
        if r:
            par = np.abs(np.einsum("nji,vnj->vni", nb, tv)).max(axis=2)
            err = np.fmax(err, par / (1.0 + np.abs(tv).max(axis=2)))
    tau_p[1:] = tv
    redo = ~(err < DECOMP_TOL) | ~(ok & (np.abs(sol).max(axis=(1, 2)) < 1e8))[None]
    for v in range(1, v_count):
        bad = redo[v - 1]
        if np.any(bad):
            tau_p[v][bad] = decompose(W[bad], w[v][bad]).tau_p
    return W, w, tau_p, nb, ok


def classify_set(
    robot: Robot,
    positions: np.ndarray,
    *,
    orientations: object = None,
    loads: LoadSet | None = None,
    method: str = "auto",
    release_map: bool = True,
    tol: float = FEAS_TOL,
    codegen: bool = True,
    sfw: bool = True,
    rsfw: bool | Sequence[int] = True,
    cancel: threading.Event | None = None,
    statics: list | None = None,
) -> Feasibility:
    """Classify positions under a load set, at every orientation of a set.

    Args:
        robot: the robot.
        positions: (N, 3) platform positions [m].
        orientations: (K, 3) roll, pitch, yaw [rad] (default: one, zero); a position is
            in a set when it is at every orientation (margins: the least over them).
        loads: the load set; None means the robot's (``robot.loads``, gravity alone when
            it has none), ``LoadSet()`` gravity alone; every kind uses all of its
            vertices (:meth:`cdpr_ws.sets.LoadSet.vertices`).
        method, release_map, tol, codegen, sfw, rsfw, cancel: as in
            :func:`classify_decomposed` and :func:`classify_poses`.
        statics: a list to which the decomposed statics ``(W, w, tau_p, N, ok)`` of each
            orientation are appended, in order (w and tau_p with a leading vertex axis
            under a load set), for other per-pose quantities (the capacity margin) to
            reuse instead of evaluating the model again.

    The model is evaluated once per orientation and vertex; nothing is recompiled.
    """
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    rpys = np.zeros((1, 3)) if orientations is None else np.asarray(orientations, float)
    rpys = rpys.reshape(-1, 3)
    loads = robot.loads if loads is None else loads
    plain = loads is None or loads.empty
    total: Feasibility | None = None
    for rpy in rpys:
        x = as_poses(np.hstack([p, np.broadcast_to(rpy, p.shape)]))
        if plain:
            W, w, tau_p, nb, ok = decomposed_statics(robot, x, codegen=codegen)
        else:
            W, w, tau_p, nb, ok = vertex_statics(
                robot, x, loads.vertices(robot, rpy), codegen=codegen
            )
        if statics is not None:
            statics.append((W, w, tau_p, nb, ok))
        res = classify_decomposed(
            W,
            w,
            tau_p,
            nb,
            ok,
            robot.t_min,
            robot.t_max,
            method=method,
            release_map=release_map,
            tol=tol,
            sfw=sfw,
            rsfw=rsfw,
            cancel=cancel,
        )
        total = res if total is None else _least(total, res)
    assert total is not None  # rpys has at least one row
    return total


def _least(a: Feasibility, b: Feasibility) -> Feasibility:
    """Both classifications at once: least margins, largest min_tension."""
    low = None
    if a.min_tension is not None and b.min_tension is not None:
        low = np.maximum(a.min_tension, b.min_tension)
    return Feasibility(
        margin_sfw=np.minimum(a.margin_sfw, b.margin_sfw),
        margin_pinv=np.minimum(a.margin_pinv, b.margin_pinv),
        margin_rsfw=np.minimum(a.margin_rsfw, b.margin_rsfw),
        min_tension=low,
        lp=a.lp | b.lp,
        tol=a.tol,
        method=a.method if a.method == b.method else "mixed",
        solve_time=a.solve_time + b.solve_time,
    )


def classify_poses(
    robot: Robot,
    poses: object,
    *,
    method: str = "auto",
    release_map: bool = True,
    tol: float = FEAS_TOL,
    codegen: bool = True,
    loads: LoadSet | None = None,
) -> Feasibility:
    """Classify poses into SFW, pinv, RSFW_k under gravity and a load set, with margins.

    Args:
        robot: the robot (its t_min, t_max [N], mass and centre of mass).
        poses: (N, 6) or (6,) poses [m, rad].
        method: ``auto``, ``polygon`` (exact, m = 8) or ``lp`` (scipy HiGHS per pose).
        release_map: also compute ``min_tension`` (the partial-release map).
        tol: a set contains a pose when its margin is >= -tol [N].
        codegen: evaluate the model through generated C code.
        loads: the load set; None means the robot's (``robot.loads``, gravity alone when
            the robot file has no ``[loads]``), ``LoadSet()`` gravity alone.

    Returns:
        A :class:`Feasibility`.
    """
    x = as_poses(poses)
    loads = robot.loads if loads is None else loads
    if loads is None or loads.empty:
        W, w, tau_p, nb, ok = decomposed_statics(robot, x, codegen=codegen)
    else:
        W, w, tau_p, nb, ok = vertex_statics(
            robot, x, loads.vertices(robot, x[:, 3:]), codegen=codegen
        )
    return classify_decomposed(
        W,
        w,
        tau_p,
        nb,
        ok,
        robot.t_min,
        robot.t_max,
        method=method,
        release_map=release_map,
        tol=tol,
    )
