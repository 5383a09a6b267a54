"""The null-space decomposition of the equilibrium (paper Eq. 18), batched.

For a pose with wrench matrix W (6 x m) and external wrench w, every equilibrium
tension vector is ``tau = tau_p + N lam`` with ``tau_p = -W^+ w`` and N an orthonormal
basis (m x r) of ker W. With orthonormal N and ``tau_p`` orthogonal to ker W,
``|tau|^2 = |tau_p|^2 + |lam|^2``. The bounds ``t_min <= tau <= t_max`` become the 2m
half-planes ``A lam <= c`` of :func:`halfplanes`:

* row ``2i``   (cable i, upper): ``N_i . lam <= t_max_i - tau_p_i``;
* row ``2i+1`` (cable i, lower): ``-N_i . lam <= tau_p_i - t_min_i``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = [
    "DECOMP_TOL",
    "PARTITION_LIMIT",
    "RANGE_TOL",
    "RANK_TOL",
    "Decomposition",
    "decompose",
    "halfplanes",
    "least_norm_tensions",
    "range_equations",
]

DECOMP_TOL = 1e-11
"""Largest accepted error [-] of a fast (partitioned) decomposition: max of |W N|,
|W tau_p + w| / (1 + |w|), |N^T N - I| and |N^T tau_p| / (1 + |tau_p|) (max norms).
Above it (and wherever ``Model.tda`` reports ``err >= DECOMP_TOL``) the pose is redone
by a complete QR factorisation."""

RANK_TOL = 1e-10
"""W has rank 6 when the smallest |diagonal| of the R factor of W^T exceeds RANK_TOL
times the largest [-]; else the pose has no decomposition (``ok = False``)."""

PARTITION_LIMIT = 1e8
"""The partitioned fast path is rejected when |W_a^{-1} W_b| (max norm) reaches this
[-]: W_a, or W itself, is near-singular there."""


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
    ok = diag.min(axis=1) > RANK_TOL * scale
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
        raise InputError(f"W: expected shape (N, 6, m), got {W.shape}")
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
            tscale = 1.0 + np.abs(tau_p).max(axis=1)
            err_p = np.abs(np.einsum("nij,ni->nj", nb, tau_p)).max(axis=1) / tscale
            # a huge W_a^{-1} W_b means W_a is near-singular (or W itself is): use QR
            cond = np.abs(x[:, :, :r]).max(axis=(1, 2)) < PARTITION_LIMIT
            err = np.maximum(np.maximum(err_n, err_t), np.maximum(orth, err_p))
            bad = ~((err < DECOMP_TOL) & cond)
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


RANGE_TOL = 1e-8
"""A wrench is in the range of a rank-deficient W when its component outside it is at
most RANGE_TOL (1 + |w|_max) [N, N m]: the cables can then balance it."""


def least_norm_tensions(W: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-norm least-squares tensions ``-W^+ w`` by SVD, for W of any rank.

    Args:
        W: (N, 6, m); w: (N, 6) [N, N m].

    Returns:
        ``(tau (N, m) [N], balanced (N,) bool)``: ``balanced`` where ``W tau + w`` is
        within :data:`RANGE_TOL` (w is in the range of W); elsewhere no tension vector
        balances w.
    """
    W = np.asarray(W, dtype=float)
    w = np.asarray(w, dtype=float)
    tau = -np.einsum("nij,nj->ni", np.linalg.pinv(W, rcond=RANK_TOL), w)
    residual = np.abs(np.einsum("nij,nj->ni", W, tau) + w).max(axis=1, initial=0.0)
    return tau, residual <= RANGE_TOL * (1.0 + np.abs(w).max(axis=1, initial=0.0))


def range_equations(W: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The equilibrium ``W tau = -w`` of one pose in a rank-revealing form.

    Args:
        W: (6, m); w: (6,) [N, N m].

    Returns:
        ``(A, b)`` with ``A tau = b`` equivalent to ``W tau = -w``: ``A = S_k V_k^T``
        (k, m) and ``b = -U_k^T w`` for the k singular values above RANK_TOL times the
        largest (``W`` and ``-w`` themselves at rank 6), so an LP never sees dependent
        or all-zero rows; None when w has a component outside the range of W beyond
        :data:`RANGE_TOL` (no tension vector balances it), or W is not finite.
    """
    if not (np.isfinite(W).all() and np.isfinite(w).all()):
        return None  # (a zero-length cable: no wrench matrix)
    u, s, vt = np.linalg.svd(W, full_matrices=False)
    k = int(np.sum(s > RANK_TOL * max(float(s[0]) if s.size else 0.0, 1e-300)))
    if k >= W.shape[0]:
        return W, -w
    coef = u.T @ w
    if np.abs(coef[k:]).max(initial=0.0) > RANGE_TOL * (1.0 + float(np.abs(w).max())):
        return None
    return s[:k, None] * vt[:k], -coef[:k]
