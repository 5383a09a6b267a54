"""Capacity margin: the largest disturbance wrench a pose can take and stay in equilibrium.

The available wrench set at a pose is the zonotope

    Z = { W tau : t_min <= tau <= t_max }   (6-D, one generator per cable),

and static equilibrium ``W tau + w = 0`` needs ``-w`` in Z (``w`` the applied wrench,
gravity by default). The **capacity margin** is the signed Euclidean distance from
``-w`` to the boundary of Z (Guay, Cardou, Cruz-Ruiz, Caro, "Measuring how well a
structure supports varying external wrenches", 2014; the hyperplane-shifting method of
Gouttefarde and Krut, "Characterization of parallel manipulator available wrench set
facets", 2010): positive inside, the radius of the largest ball of wrenches around
``-w`` that Z contains; negative outside.

**Units.** Forces and moments are made commensurable by a length scale L [m]: the
distance is measured on scaled wrenches ``[f; m / L]`` [N], i.e. in the scaled wrench
space ``S W`` with ``S = diag(1, 1, 1, 1/L, 1/L, 1/L)``. The default L is the platform
radius ``max_i |b_i|`` (the largest lever arm of an anchor point about the platform
origin): a force f applied at an anchor point then weighs at most as much through its
moment as through itself.

**Hyperplane shifting.** Every combination S of 5 cables whose scaled columns span a
hyperplane (rank 5) gives a unit normal c of that hyperplane and two facets of Z,
``c . z <= l_max`` and ``c . z >= l_min`` with
``l_max = sum_i max(c.w_i t_min_i, c.w_i t_max_i)`` and l_min likewise with min. With
``y_i = c . w_i``, ``mid = (t_min + t_max) / 2`` and ``h = (t_max - t_min) / 2``, the
distances from ``-w`` to the two facets are ``sum_i |y_i| h_i +- q`` with
``q = y . mid + c . w``, and the margin is the least ``sum_i |y_i| h_i - |q|`` over the
combinations. Combinations of rank < 5 span no hyperplane and give no facet: they are
skipped (every facet of Z is spanned by some 5 independent generators, so none is
missed). Outside Z the value is minus the largest violation of a facet inequality, a
lower bound on the Euclidean distance to Z (equal to it where the nearest point of Z is
inside a facet).

**Fast path (m = 8, W of rank 6).** The 5-column normals follow from the null space
instead of C(8, 5) = 56 cofactor expansions: ``y = W^T c`` lies in the row space of W,
the orthogonal complement of ker W = span(N) (m x 2), and vanishes on S, so on the three
other cables T = {i, j, k} it is orthogonal to the rows N_i, N_j, N_k: ``y_T`` is their
cross products ``g = (N_j x N_k, N_k x N_i, N_i x N_j)`` (the 2-D scalar cross product;
the Grassmann-Plucker duality between the 5 x 5 minors of W and the 2 x 2 minors of N).
Then ``q = -E``, ``E = sum_T g_l e_l``, ``e = tau_p - mid`` (tau_p any equilibrium
tension), and ``|c|^2 = g^T G_TT g`` with ``G = P^T P``, ``P = (S W W^T S)^{-1} S W``
(c = P y). Per pose: 56 triples of three cables, each
``(sum_T |g_l| h_l - |E|) / sqrt(g^T G_TT g)``, vectorised over poses; the same
triples as the SFW closed form of :mod:`cdpr_ws.feasibility` divided by a different
norm. A triple with ``max |g_l|`` < :data:`DEGENERATE` (three nearly parallel null-space
rows, a nearly rank-4 combination) is skipped.

**Direct path** (other m, and poses where W is rank-deficient): the normals by SVD of
each 6 x 5 scaled sub-matrix, C(m, 5) per pose, batched; a combination is degenerate when
its fifth singular value is below :data:`RANK_TOL` times its first.

**Rank-deficient W.** Z then lies in a subspace and has no interior: no ball of
disturbances fits, and the margin is minus the Euclidean distance from -w to Z, 0 on Z
(:func:`_zonotope_distance`, bounded least squares). The facets alone would be wrong
there: with rank 5 every hyperplane is the range itself (margin 0 for a wrench in the
range but outside Z), with rank < 5 there is none.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations

import numpy as np

from .errors import InputError, UnknownNameError
from .model import as_poses, get_model
from .robot import Robot

__all__ = [
    "METHODS",
    "CapacityResult",
    "capacity_decomposed",
    "capacity_margin",
    "default_length_scale",
    "margin_distribution",
    "zonotope_margin",
]

METHODS = ("auto", "nullspace", "direct")
"""``nullspace``: the fast closed form (m = 8 only); ``direct``: SVD of every 5-cable
combination (any m); ``auto``: nullspace when m = 8, direct otherwise and where W is
rank-deficient."""

KERNEL_CHUNK = 1024
"""Poses per vectorised call of the null-space kernel (its (56, chunk) temporaries stay
in cache)."""

DIRECT_CHUNK = 256
"""Poses per batched SVD call of the direct path."""

DECOMP_TOL = 1e-11
"""``Model.tda`` error above which a pose's null space is recomputed by SVD."""

DEGENERATE = 1e-8
"""Null-space triples with every cross product below this (rows of N have norm <= 1)
span no facet and are skipped."""

RANK_TOL = 1e-10
"""A 5-cable combination (direct path), or W itself, is rank-deficient when its smallest
singular value is below this times its largest."""


def default_length_scale(robot: Robot) -> float:
    """The default moment length scale L [m]: the platform radius ``max_i |b_i|``.

    1 m when every anchor point is at the platform origin (no lever arm to scale by).
    """
    radius = float(np.max(np.linalg.norm(robot.b, axis=1)))
    return radius if radius > 1e-9 else 1.0


@dataclass(frozen=True, eq=False)
class CapacityResult:
    """Capacity margins at N poses (see the module docstring for the definitions).

    Attributes:
        margin: signed distance from the applied wrench to the nearest facet of the
            available wrench set, in the scaled wrench space, (N,) [N]. Positive inside
            (the radius of the largest ball of scaled disturbance wrenches the pose can
            take), negative outside. Where W is rank-deficient the set has no interior:
            the margin is minus the Euclidean distance from -w to it (0 on it).
        facet: the 5 cables (0-based) whose columns span the limiting facet, (N, 5) int;
            -1 where there is none.
        bound: (N, m) int8, the tension of each cable on the limiting facet: +1 at
            t_max, -1 at t_min, 0 for the 5 spanning cables (free along the facet).
        normal: outward unit normal of the limiting facet in the scaled wrench space
            [f; m / L], (N, 6) [-]; a disturbance along it is the worst one.
        w: the applied (external) wrench at each pose, unscaled, (N, 6) [N, N m].
        length_scale: the moment length scale L [m].
        direct: (N,) bool, poses computed by the direct (SVD) path.
        method: ``nullspace``, ``direct`` or ``mixed``.
        solve_time: wall time [s].
    """

    margin: np.ndarray
    facet: np.ndarray
    bound: np.ndarray
    normal: np.ndarray
    w: np.ndarray
    length_scale: float
    direct: np.ndarray
    method: str
    solve_time: float

    def __len__(self) -> int:
        return self.margin.shape[0]

    def facet_cables(self, pose: int = 0) -> list[int]:
        """The cables (numbered 1..m) spanning the limiting facet at pose index ``pose``."""
        return [int(k) + 1 for k in self.facet[pose] if k >= 0]

    def distribution(self, mask: np.ndarray | None = None) -> dict[str, float | int]:
        """:func:`margin_distribution` of the margins over ``mask`` (N,) bool."""
        return margin_distribution(self.margin, mask)


def margin_distribution(margin: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """Distribution of margins [N] over the poses where ``mask`` is True (default: all).

    Returns:
        ``{"n", "excluded", "min", "q1", "median", "q3", "max", "mean"}``: ``n`` poses
        used, ``excluded`` poses of the mask left out because their margin is not finite
        (rank-deficient W); the statistics are NaN when n = 0.
    """
    margin = np.asarray(margin, dtype=float).reshape(-1)
    if mask is None:
        sel = np.ones(margin.shape, dtype=bool)
    else:
        sel = np.asarray(mask, dtype=bool).reshape(-1)
        if sel.shape != margin.shape:
            raise InputError(f"mask: expected shape {margin.shape}, got {sel.shape}")
    finite = sel & np.isfinite(margin)
    vals = margin[finite]
    out: dict[str, float | int] = {"n": int(vals.size), "excluded": int(sel.sum() - vals.size)}
    if vals.size:
        q = np.quantile(vals, [0.0, 0.25, 0.5, 0.75, 1.0])
        out.update(
            min=float(q[0]),
            q1=float(q[1]),
            median=float(q[2]),
            q3=float(q[3]),
            max=float(q[4]),
            mean=float(vals.mean()),
        )
    else:
        out.update({k: float("nan") for k in ("min", "q1", "median", "q3", "max", "mean")})
    return out


@lru_cache(maxsize=8)
def _triples(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(I, J, K) the C(m, 3) triples i < j < k, and the (C(m, 3), 5) complementary sets."""
    tri = np.array(list(combinations(range(m), 3)), dtype=np.intp)
    rest = np.array([[q for q in range(m) if q not in t] for t in tri.tolist()], dtype=np.intp)
    return tri[:, 0].copy(), tri[:, 1].copy(), tri[:, 2].copy(), rest


@lru_cache(maxsize=8)
def _fives(m: int) -> np.ndarray:
    """The C(m, 5) combinations of 5 cables, (K, 5)."""
    return np.array(list(combinations(range(m), 5)), dtype=np.intp)


def _check_bounds(t_min: object, t_max: object, m: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(t_min, dtype=float).reshape(-1)
    hi = np.asarray(t_max, dtype=float).reshape(-1)
    if lo.shape != (m,) or hi.shape != (m,):
        raise InputError(f"t_min and t_max must have shape ({m},), got {lo.shape}, {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise InputError("t_min and t_max must be finite for a capacity margin")
    if np.any(lo > hi):
        i = int(np.nonzero(lo > hi)[0][0])
        raise InputError(
            f"t_min must be <= t_max: cable {i + 1} has t_min={lo[i]:g} N > t_max={hi[i]:g} N"
        )
    return lo, hi


def _check_length_scale(length_scale: object) -> float:
    try:
        value = float(length_scale)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise InputError(f"length_scale: expected a number [m], got {length_scale!r}") from err
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"length_scale must be a finite number > 0 [m], got {length_scale!r}")
    return value


def _scale(length_scale: float) -> np.ndarray:
    return np.array([1.0, 1.0, 1.0, 1.0 / length_scale, 1.0 / length_scale, 1.0 / length_scale])


def _nullspace_kernel(
    ws: np.ndarray, e: np.ndarray, n0: np.ndarray, n1: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fast path on one chunk, poses along the LAST axis.

    Args:
        ws: scaled wrench matrices S W, (6, m, n); e: tau_p - mid, (m, n) [N];
        n0, n1: the two columns of the null-space basis, (m, n); h: half-widths (m,) [N].

    Returns:
        (margin (n,) [N], limiting triple index (n,), outward normal (6, n)).
    """
    m, n = e.shape
    ti, tj, tk, _ = _triples(m)
    # G = P^T P with P = (Ws Ws^T)^{-1} Ws, by Gauss-Jordan on [Ws Ws^T | Ws] (SPD: no
    # pivoting needed)
    aug = np.empty((6, 6 + m, n))
    np.einsum("imn,jmn->ijn", ws, ws, out=aug[:, :6])
    aug[:, 6:] = ws
    for k in range(6):
        aug[k] /= aug[k, k].copy()
        f = aug[:, k].copy()
        f[k] = 0.0
        aug -= f[:, None, :] * aug[k][None]
    p = aug[:, 6:]  # (6, m, n)
    gram = np.einsum("kin,kjn->ijn", p, p)  # (m, m, n)
    cross = n0[:, None, :] * n1[None, :, :]
    cross -= n1[:, None, :] * n0[None, :, :]
    g_i = cross[tj, tk]  # (K, n)
    g_j = cross[tk, ti]
    g_k = cross[ti, tj]
    big_e = g_i * e[ti]
    big_e += g_j * e[tj]
    big_e += g_k * e[tk]
    a_i, a_j, a_k = np.abs(g_i), np.abs(g_j), np.abs(g_k)
    num = a_i * h[ti][:, None]
    num += a_j * h[tj][:, None]
    num += a_k * h[tk][:, None]
    num -= np.abs(big_e)
    den = g_i * (g_i * gram[ti, ti] + 2.0 * (g_j * gram[ti, tj] + g_k * gram[ti, tk]))
    den += g_j * (g_j * gram[tj, tj] + 2.0 * g_k * gram[tj, tk])
    den += g_k * g_k * gram[tk, tk]
    np.sqrt(den, out=den)
    degenerate = np.maximum(np.maximum(a_i, a_j), a_k) < DEGENERATE
    num /= den
    num[degenerate] = np.inf
    best = np.argmin(num, axis=0)
    cols = np.arange(n)
    margin = num[best, cols]
    # outward normal of the limiting facet: sign(E) P_T g / |P_T g|
    bi, bj, bk = ti[best], tj[best], tk[best]
    gi, gj, gk = g_i[best, cols], g_j[best, cols], g_k[best, cols]
    c = p[:, bi, cols] * gi + p[:, bj, cols] * gj + p[:, bk, cols] * gk  # (6, n)
    c *= np.where(big_e[best, cols] >= 0, 1.0, -1.0) / den[best, cols]
    return margin, best, c


def _nullspace_margin(
    W: np.ndarray,
    scale: np.ndarray,
    tau_p: np.ndarray,
    nb: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fast path over (n, ...) arrays, W unscaled and ``scale`` the (6,) row scaling S.

    Returns (margin (n,), facet (n, 5), bound (n, m), normal (n, 6)).
    """
    n, m = tau_p.shape
    mid = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    _, _, _, rest = _triples(m)
    margin = np.empty(n)
    facet = np.empty((n, 5), dtype=np.intp)
    bound = np.empty((n, m), dtype=np.int8)
    normal = np.empty((n, 6))
    with np.errstate(divide="ignore", invalid="ignore"):
        for start in range(0, n, KERNEL_CHUNK):
            sl = slice(start, min(start + KERNEL_CHUNK, n))
            # poses to the last axis chunk by chunk, in cache
            ws = np.ascontiguousarray(W[sl].transpose(1, 2, 0))  # (6, m, k)
            ws *= scale[:, None, None]
            e = np.ascontiguousarray(tau_p[sl].T)
            e -= mid[:, None]
            n0 = np.ascontiguousarray(nb[sl, :, 0].T)
            n1 = np.ascontiguousarray(nb[sl, :, 1].T)
            margin[sl], best, c = _nullspace_kernel(ws, e, n0, n1, h)
            normal[sl] = c.T
            facet[sl] = rest[best]
            # on the facet, cable i sits at t_max where c . w_i > 0, else at t_min
            y = np.einsum("rk,rmk->km", c, ws)
            b = np.where(y >= 0, 1, -1).astype(np.int8)
            np.put_along_axis(b, facet[sl], 0, axis=1)
            bound[sl] = b
    return margin, facet, bound, normal


def _bounds(ws: np.ndarray, normal: np.ndarray, facet: np.ndarray) -> np.ndarray:
    """(n, m) int8: +1 / -1 where a cable sits at t_max / t_min on the facet, 0 spanning."""
    y = np.einsum("nr,nrm->nm", normal, ws)
    bound = np.where(y >= 0, 1, -1).astype(np.int8)
    rows = np.nonzero(facet[:, 0] >= 0)[0]
    bound[rows[:, None], facet[rows]] = 0
    bound[facet[:, 0] < 0] = 0
    return bound


def _direct_margin(
    ws: np.ndarray, ww: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Direct path: the normal of every 5-cable combination by SVD, batched.

    Args:
        ws: scaled wrench matrices (n, 6, m); ww: scaled applied wrenches (n, 6) [N].

    Returns:
        (margin (n,), facet (n, 5), bound (n, m), normal (n, 6)).
    """
    n, _, m = ws.shape
    mid = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    fives = _fives(m)
    margin = np.empty(n)
    facet = np.full((n, 5), -1, dtype=np.intp)
    normal = np.zeros((n, 6))
    for start in range(0, n, DIRECT_CHUNK):
        sl = slice(start, min(start + DIRECT_CHUNK, n))
        sub = ws[sl][:, :, fives].transpose(0, 2, 1, 3)  # (k, K, 6, 5)
        u, s, _ = np.linalg.svd(sub, full_matrices=True)
        c = u[..., :, 5]  # (k, K, 6), unit
        y = np.einsum("kcr,krm->kcm", c, ws[sl])
        q = y @ mid + np.einsum("kcr,kr->kc", c, ww[sl])
        dist = np.abs(y) @ h - np.abs(q)
        dist[s[..., 4] <= RANK_TOL * s[..., 0]] = np.inf
        best = np.argmin(dist, axis=1)
        rows = np.arange(best.shape[0])
        val = dist[rows, best]
        found = np.isfinite(val)
        margin[sl] = np.where(found, val, -np.inf)
        sign = np.where(q[rows, best] > 0, -1.0, 1.0)
        normal[sl] = np.where(found[:, None], c[rows, best] * sign[:, None], 0.0)
        facet[sl] = np.where(found[:, None], fives[best], -1)
    return margin, facet, _bounds(ws, normal, facet), normal


def _rank_deficient(ws: np.ndarray) -> np.ndarray:
    """(n,) bool: the scaled wrench matrices ``ws`` (n, 6, m) have rank < 6 (their sixth
    singular value is below RANK_TOL times their first)."""
    finite = np.isfinite(ws).all(axis=(1, 2))
    out = np.zeros(ws.shape[0], dtype=bool)  # (a non-finite W keeps the facets' answer)
    if np.any(finite):
        s = np.linalg.svd(ws[finite], compute_uv=False)
        out[finite] = ~(s[:, 5] > RANK_TOL * s[:, 0])
    return out


def _zonotope_distance(ws: np.ndarray, ww: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """(n,) Euclidean distance [N] from ``-ww`` to the zonotope {ws tau : lo <= tau <= hi},
    scaled wrench space: ``min |ws tau + ww|`` by bounded least squares (BVLS, exact for
    these sizes). A rank-deficient W spans a zonotope without interior, whose capacity
    margin is minus this distance (0 on Z: no ball of disturbances fits)."""
    from scipy.optimize import lsq_linear

    upper = np.where(hi >= 1e20, np.inf, hi)
    out = np.empty(ws.shape[0])
    for p in range(ws.shape[0]):
        res = lsq_linear(ws[p], -ww[p], bounds=(lo, upper), method="bvls")
        out[p] = float(np.linalg.norm(res.fun))
    return out


def _svd_decompose(W: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau_p (n, m), N (n, m, m - 6), ok (n,)): min-norm tensions and ker W by SVD."""
    u, s, vt = np.linalg.svd(W, full_matrices=True)
    ok = s[:, 5] > RANK_TOL * s[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        coef = np.einsum("nri,nr->ni", u, -w) / s
    coef[~ok] = 0.0
    tau_p = np.einsum("nim,ni->nm", vt[:, :6], coef)
    nb = vt[:, 6:].transpose(0, 2, 1)
    return tau_p, np.ascontiguousarray(nb), ok


def _margins(
    W: np.ndarray,
    w: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    length_scale: float,
    method: str,
    tau_p: np.ndarray | None,
    nb: np.ndarray | None,
    ok: np.ndarray | None,
) -> CapacityResult:
    t0 = time.perf_counter()
    if method not in METHODS:
        raise UnknownNameError("capacity margin method", method, METHODS)
    n, _, m = W.shape
    if method == "nullspace" and m != 8:
        raise InputError(f"method 'nullspace' needs m = 8 cables, got m = {m}")
    scale = _scale(length_scale)
    use_direct = np.zeros(n, dtype=bool) if ok is None else ~np.asarray(ok, dtype=bool)
    if method == "direct" or m != 8:
        use_direct[:] = True
    margin = np.empty(n)
    facet = np.empty((n, 5), dtype=np.intp)
    bound = np.empty((n, m), dtype=np.int8)
    normal = np.empty((n, 6))
    fast = ~use_direct
    if np.any(fast):
        if tau_p is None or nb is None:
            tau_p, nb, ok_svd = _svd_decompose(W[fast], w[fast])
            idx = np.nonzero(fast)[0]
            use_direct[idx[~ok_svd]] = True
            fast = ~use_direct
            tau_p, nb = tau_p[ok_svd], nb[ok_svd]
        elif not fast.all():
            tau_p, nb = tau_p[fast], nb[fast]
        if fast.all():
            out = _nullspace_margin(W, scale, tau_p, nb, lo, hi)
            margin, facet, bound, normal = out
        elif np.any(fast):
            out = _nullspace_margin(W[fast], scale, tau_p, nb, lo, hi)
            margin[fast], facet[fast], bound[fast], normal[fast] = out
    if np.any(use_direct):
        ws = W[use_direct] * scale[None, :, None]
        ww = w[use_direct] * scale[None, :]
        out = _direct_margin(ws, ww, lo, hi)
        margin[use_direct], facet[use_direct], bound[use_direct], normal[use_direct] = out
    deficient = _rank_deficient(W * scale[None, :, None])
    if np.any(deficient):
        margin[deficient] = -_zonotope_distance(
            W[deficient] * scale[None, :, None], w[deficient] * scale[None, :], lo, hi
        )
    if use_direct.all():
        name = "direct"
    elif use_direct.any():
        name = "mixed"
    else:
        name = "nullspace"
    return CapacityResult(
        margin=margin,
        facet=facet,
        bound=bound,
        normal=normal,
        w=np.array(w, dtype=float),
        length_scale=length_scale,
        direct=use_direct,
        method=name,
        solve_time=time.perf_counter() - t0,
    )


def zonotope_margin(
    W: object,
    w: object,
    t_min: object,
    t_max: object,
    *,
    length_scale: float = 1.0,
    method: str = "auto",
) -> CapacityResult:
    """Capacity margins from wrench matrices and applied wrenches, batched.

    Args:
        W: wrench matrices (N, 6, m) or (6, m) [-, m].
        w: applied (external) wrenches (N, 6) or (6,) [N, N m]; equilibrium is
            ``W tau + w = 0``.
        t_min, t_max: tension bounds (m,) [N], finite, t_min <= t_max.
        length_scale: moment length scale L [m] (> 0): distances are measured on
            ``[f; m / L]``.
        method: ``auto``, ``nullspace`` (m = 8 only) or ``direct``.

    Returns:
        A :class:`CapacityResult`; the null space comes from an SVD of W.
    """
    W = np.asarray(W, dtype=float)
    if W.ndim == 2:
        W = W[None]
    if W.ndim != 3 or W.shape[1] != 6 or W.shape[2] < 6:
        raise InputError(f"W: expected shape (N, 6, m) with m >= 6, got {np.shape(W)}")
    n, _, m = W.shape
    w = np.asarray(w, dtype=float)
    try:
        w = np.ascontiguousarray(np.broadcast_to(w, (n, 6)))
    except ValueError as err:
        raise InputError(f"w: expected shape ({n}, 6) or (6,), got {w.shape}") from err
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(w))):
        raise InputError("W and w must be finite")
    lo, hi = _check_bounds(t_min, t_max, m)
    length = _check_length_scale(length_scale)
    return _margins(W, w, lo, hi, length, method, None, None, None)


def capacity_decomposed(
    W: np.ndarray,
    w: np.ndarray,
    tau_p: np.ndarray,
    nb: np.ndarray,
    ok: np.ndarray,
    t_min: object,
    t_max: object,
    *,
    length_scale: float,
    method: str = "auto",
) -> CapacityResult:
    """Capacity margins from statics and a null-space decomposition already computed.

    The inputs of :func:`cdpr_ws.feasibility.classify_decomposed`, so a workspace pass can
    classify and measure capacity from one ``Model.tda`` call.

    Args:
        W: (N, 6, m) [-, m]; w: applied wrenches (N, 6) [N, N m]; tau_p: any equilibrium
            tensions (N, m) [N] (the pseudo-inverse ones); nb: orthonormal bases of ker W
            (N, m, m - 6); ok: (N,) bool, W has rank 6 (where False: the direct path).
        t_min, t_max: bounds (m,) [N]; length_scale: L [m]; method: as
            :func:`capacity_margin`.
    """
    W = np.asarray(W, dtype=float)
    n, _, m = W.shape
    w = np.asarray(w, dtype=float)
    tau_p = np.asarray(tau_p, dtype=float)
    nb = np.asarray(nb, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    if w.shape != (n, 6) or tau_p.shape != (n, m) or nb.shape != (n, m, m - 6):
        raise InputError(
            f"capacity_decomposed: expected w ({n}, 6), tau_p ({n}, {m}), nb ({n}, {m}, "
            f"{m - 6}); got {w.shape}, {tau_p.shape}, {nb.shape}"
        )
    if ok.shape != (n,):
        raise InputError(f"ok: expected shape ({n},), got {ok.shape}")
    lo, hi = _check_bounds(t_min, t_max, m)
    length = _check_length_scale(length_scale)
    return _margins(W, w, lo, hi, length, method, tau_p, nb, ok)


def capacity_margin(
    robot: Robot,
    poses: object,
    w_ext: object = None,
    *,
    length_scale: float | None = None,
    method: str = "auto",
    codegen: bool = True,
) -> CapacityResult:
    """Capacity margin of ``robot`` at ``poses`` under gravity or a given external wrench.

    Args:
        robot: the robot (geometry, t_min, t_max [N], mass, centre of mass).
        poses: (N, 6) or (6,) poses [m, rad].
        w_ext: None for gravity alone, else the *total* external wrench on the platform,
            (6,) or (N, 6) [N, N m] (as everywhere in cdpr_ws: ``W tau + w_ext = 0``).
        length_scale: moment length scale L [m]; None for
            :func:`default_length_scale` (the platform radius).
        method: ``auto``, ``nullspace`` (m = 8) or ``direct``.
        codegen: evaluate the model through generated C code.

    Returns:
        A :class:`CapacityResult`, margins in the scaled wrench space [N].
    """
    x = as_poses(poses)
    length = default_length_scale(robot) if length_scale is None else length_scale
    length = _check_length_scale(length)
    if w_ext is not None:
        w_arr = np.asarray(w_ext, dtype=float)
        if w_arr.shape not in ((6,), (x.shape[0], 6)) or not np.all(np.isfinite(w_arr)):
            raise InputError(
                f"w_ext: expected finite numbers of shape (6,) or ({x.shape[0]}, 6), "
                f"got shape {w_arr.shape}"
            )
        w_ext = w_arr
    lo, hi = _check_bounds(robot.t_min, robot.t_max, robot.m)
    model = get_model(robot, codegen=codegen)
    if robot.m == 8 and method != "direct":
        W, w, tau_p, nb, err = model.tda(x, w_ext)
        ok = np.ones(x.shape[0], dtype=bool)
        bad = ~(err < DECOMP_TOL)
        if np.any(bad):
            tau_p[bad], nb[bad], ok[bad] = _svd_decompose(W[bad], w[bad])
        return _margins(W, w, lo, hi, length, method, tau_p, nb, ok)
    st = model.statics(x)
    w = st.w_g if w_ext is None else np.ascontiguousarray(np.broadcast_to(w_ext, (x.shape[0], 6)))
    return _margins(st.W, w, lo, hi, length, method, None, None, None)
