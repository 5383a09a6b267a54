"""The feasibility polygon in the lambda-space (paper section 6.3), batched.

For a pose with wrench matrix W (6 x m) and external wrench w, every equilibrium
tension vector is ``tau = tau_p + N lam`` with ``tau_p = -W^+ w`` and N an orthonormal
basis (m x r) of ker W (paper Eq. 18). With orthonormal N and ``tau_p`` orthogonal to
ker W, ``|tau|^2 = |tau_p|^2 + |lam|^2``, so the minimum-norm feasible tension
(paper Eq. 19) is the point of the feasible set nearest the origin of the
lambda-space.

The bounds ``t_min <= tau <= t_max`` become 2m half-planes ``A lam <= c``:

* row ``2i``   (cable i, upper): ``N_i . lam <= t_max_i - tau_p_i``;
* row ``2i+1`` (cable i, lower): ``-N_i . lam <= tau_p_i - t_min_i``.

For r = 2 the nearest feasible point is found exactly: it is the origin when that is
feasible, and otherwise the least-norm of the minimum-norm feasible points of the lines
the origin violates (each found by an exact 1-D interval computation along its line;
see :func:`_min_norm_chunk`). Everything is vectorised over poses.

Shared by ``tension`` (the ``polygon`` method), ``workspace`` and ``release``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "FEAS_TOL",
    "Decomposition",
    "MinNormResult",
    "decompose",
    "halfplanes",
    "min_norm_point",
]

FEAS_TOL = 1e-9
"""Absolute tolerance [N] on a tension bound when a candidate is tested for feasibility."""

CHUNK = 2048


@dataclass(frozen=True)
class Decomposition:
    """``tau = tau_p + N lam`` at N poses.

    Attributes:
        tau_p: minimum-norm (pseudo-inverse) equilibrium tensions -W^+ w, (N, m) [N].
        N: orthonormal null-space bases of W, (N, m, r).
        ok: W has full row rank 6 at the pose, (N,) bool. Where False the other fields
            are NaN.
    """

    tau_p: np.ndarray
    N: np.ndarray
    ok: np.ndarray


def _decompose_qr(W: np.ndarray, w: np.ndarray, r: int) -> Decomposition:
    q, rr = np.linalg.qr(np.swapaxes(W, 1, 2), mode="complete")  # W^T = Q R
    diag = np.abs(np.diagonal(rr[:, :6, :6], axis1=1, axis2=2))
    scale = np.maximum(diag.max(axis=1), 1e-300)
    ok = diag.min(axis=1) > 1e-10 * scale
    r1 = rr[:, :6, :6]
    safe = np.where(ok[:, None, None], r1, np.eye(6))
    # W = R1^T Q1^T, so W^+ w = Q1 R1^{-T} w.
    y = np.linalg.solve(np.swapaxes(safe, 1, 2), -w[..., None])[..., 0]
    tau_p = np.einsum("nij,nj->ni", q[:, :, :6], y)
    nb = q[:, :, 6 : 6 + r].copy()
    tau_p[~ok] = np.nan
    nb[~ok] = np.nan
    return Decomposition(tau_p=tau_p, N=nb, ok=ok)


def decompose(W: np.ndarray, w: np.ndarray) -> Decomposition:
    """Pseudo-inverse tensions and orthonormal null-space basis, batched.

    Args:
        W: wrench matrices (N, 6, m).
        w: external wrenches (N, 6) [N, N m] (gravity included).

    The fast path partitions ``W = [W_a | W_b]`` (6 x 6 and 6 x r), takes the null-space
    basis ``[-W_a^{-1} W_b; I]`` and orthonormalises it; poses where that is inaccurate
    (checked a posteriori through ``|W N|`` and ``|W tau_p + w|``) are redone with a
    complete QR factorisation of ``W^T``.
    """
    W = np.asarray(W, dtype=float)
    w = np.asarray(w, dtype=float)
    n, six, m = W.shape
    if six != 6:
        raise ValueError(f"W must be (N, 6, m), got {W.shape}")
    r = m - 6
    if r < 1:
        return _decompose_qr(W, w, max(r, 0))
    wa = W[:, :, :6]
    rhs = np.concatenate([W[:, :, 6:], -w[:, :, None]], axis=2)
    with np.errstate(all="ignore"):
        try:
            x = np.linalg.solve(wa, rhs)
            solved = True
        except np.linalg.LinAlgError:
            solved = False
        if solved:
            nraw = np.concatenate(
                [-x[:, :, :r], np.broadcast_to(np.eye(r), (n, r, r))], axis=1
            )  # (N, m, r)
            gram = np.swapaxes(nraw, 1, 2) @ nraw  # (N, r, r)
            if r == 2:
                g00, g01, g11 = gram[:, 0, 0], gram[:, 0, 1], gram[:, 1, 1]
                l00 = np.sqrt(g00)
                l10 = g01 / l00
                l11 = np.sqrt(g11 - l10 * l10)
                # N = nraw L^{-T}: columns e0 = n0 / l00, e1 = (n1 - l10 e0) / l11
                e0 = nraw[:, :, 0] / l00[:, None]
                e1 = (nraw[:, :, 1] - l10[:, None] * e0) / l11[:, None]
                nb = np.stack([e0, e1], axis=2)
            else:
                chol = np.linalg.cholesky(gram)
                nb = np.swapaxes(np.linalg.solve(chol, np.swapaxes(nraw, 1, 2)), 1, 2)
            tau0 = np.concatenate([x[:, :, r], np.zeros((n, r))], axis=1)
            tau_p = tau0 - np.einsum("nij,nj->ni", nb, np.einsum("nji,nj->ni", nb, tau0))
            wscale = 1.0 + np.abs(w).max(axis=1)
            err_n = np.abs(W @ nb).max(axis=(1, 2))
            err_t = np.abs(np.einsum("nij,nj->ni", W, tau_p) + w).max(axis=1) / wscale
            orth = np.abs(np.swapaxes(nb, 1, 2) @ nb - np.eye(r)).max(axis=(1, 2))
            bad = ~((err_n < 1e-11) & (err_t < 1e-11) & (orth < 1e-11))
        else:
            bad = np.ones(n, dtype=bool)
            tau_p = np.empty((n, m))
            nb = np.empty((n, m, r))
    ok = np.ones(n, dtype=bool)
    if np.any(bad):
        sub = _decompose_qr(W[bad], w[bad], r)
        tau_p[bad] = sub.tau_p
        nb[bad] = sub.N
        ok[bad] = sub.ok
    return Decomposition(tau_p=tau_p, N=nb, ok=ok)


def halfplanes(
    tau_p: np.ndarray, nb: np.ndarray, t_min: np.ndarray, t_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The 2m constraint half-planes ``A lam <= c`` in lambda-space.

    Args:
        tau_p: (N, m) [N]; nb: (N, m, r); t_min, t_max: (N, m) [N] (may hold +inf).

    Returns:
        A (N, 2m, r) and c (N, 2m) [N]. Row 2i is cable i's upper bound, row 2i+1 its
        lower bound (cables 0-based).
    """
    n, m, r = nb.shape
    a = np.empty((n, 2 * m, r))
    a[:, 0::2] = nb
    a[:, 1::2] = -nb
    c = np.empty((n, 2 * m))
    c[:, 0::2] = t_max - tau_p
    c[:, 1::2] = tau_p - t_min
    return a, c


@lru_cache(maxsize=8)
def _pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(k, 1)
    keep = (i // 2) != (j // 2)  # the two bounds of one cable are parallel
    return i[keep], j[keep]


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
    n, k, dim = a.shape
    if dim != 2:
        raise ValueError("min_norm_point is for a 2-D lambda-space")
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
            nrm = np.sqrt(ar[..., 0] ** 2 + ar[..., 1] ** 2)
            # only the lines the origin violates can carry the optimum: take, per pose,
            # the v most violated lines (v = the largest violated count in the chunk)
            v = int(np.max(np.sum(cr < -tol, axis=1)))
            sel = np.argsort(cr, axis=1)[:, :v]
            aj = np.take_along_axis(ar, sel[..., None], axis=1)  # (n, v, 2)
            cj = np.take_along_axis(cr, sel, axis=1)
            nj = np.take_along_axis(nrm, sel, axis=1)
            inv = np.where(nj > 1e-12, 1.0 / nj, np.nan)
            cfin = np.where(np.isfinite(cj), cj, np.nan)  # lines at infinity: no candidate
            p = aj * (cfin * inv * inv)[..., None]  # (n, v, 2) feet of perpendiculars
            d = np.stack([-aj[..., 1] * inv, aj[..., 0] * inv], axis=-1)  # unit directions
            ax, ay = ar[:, None, :, 0], ar[:, None, :, 1]  # (n, 1, K)
            coef = d[..., 0, None] * ax + d[..., 1, None] * ay  # (n, v, K): a_l . d_j
            rhs = cr[:, None, :] - (p[..., 0, None] * ax + p[..., 1, None] * ay)
            small = np.abs(coef) <= 1e-12 * nrm[:, None, :]
            ratio = rhs / np.where(small, np.nan, coef)
            t_hi = np.min(np.where(~small & (coef > 0), ratio, np.inf), axis=2)
            t_lo = np.max(np.where(~small & (coef < 0), ratio, -np.inf), axis=2)
            t = np.where(t_lo <= t_hi, np.clip(0.0, t_lo, t_hi), 0.5 * (t_lo + t_hi))
            cand = p + t[..., None] * d
            slack = cand[..., 0, None] * ax + cand[..., 1, None] * ay - cr[:, None, :]
            feas = np.all(slack <= tol, axis=2)  # NaN candidates compare False
            norm2 = np.where(feas, cand[..., 0] ** 2 + cand[..., 1] ** 2, np.inf)
            best = np.argmin(norm2, axis=1)
            rows = np.arange(rest.size)
            ok = np.isfinite(norm2[rows, best])
            lam[rest[ok]] = cand[rows[ok], best[ok]]
        found = ~np.isnan(lam[:, 0])
        slack = np.einsum("nkd,nd->nk", a, np.where(found[:, None], lam, 0.0)) - c
        act = (np.abs(slack) <= tol) & found[:, None]
    return lam, found, act
