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

import numpy as np

__all__ = [
    "FEAS_TOL",
    "ConstraintLine",
    "Decomposition",
    "FeasibilityPolygon",
    "MinNormResult",
    "decompose",
    "feasibility_polygon",
    "halfplanes",
    "min_norm_point",
    "polygon_from_decomposition",
    "polygon_from_halfplanes",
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
            tscale = 1.0 + np.abs(tau_p).max(axis=1)
            err_p = np.abs(np.einsum("nij,ni->nj", nb, tau_p)).max(axis=1) / tscale
            # a huge W_a^{-1} W_b means W_a is near-singular (or W itself is): use QR
            cond = np.abs(x[:, :, :r]).max(axis=(1, 2)) < 1e8
            bad = ~((err_n < 1e-11) & (err_t < 1e-11) & (orth < 1e-11) & (err_p < 1e-11) & cond)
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
    rows = np.arange(ar.shape[0])
    return cand[rows, best], np.isfinite(norm2[rows, best])


# --------------------------------------------------------------------------------------
# The full feasibility polygon of one pose (paper section 6.3, Fig. 24)
# --------------------------------------------------------------------------------------

VERTEX_TOL = 1e-9
"""Relative distance [-] (times max(1, |lam|)) under which two candidate vertices are
one vertex, and under which a vertex is on the chord of its neighbours (then dropped)."""

DIRECTION_TOL = 1e-12
"""Tolerance [-] on ``a_hat . d <= 0`` when testing a unit direction d for recession."""


@dataclass(frozen=True)
class ConstraintLine:
    """One constraint line ``normal . lam = offset`` of the polygon; feasible side ``<=``.

    Attributes:
        index: row in the polygon's ``A``/``c`` (0-based, row 2i = cable i+1's max bound).
        cable: cable number 1..m.
        bound: ``"max"`` (tau_i <= t_max,i) or ``"min"`` (tau_i >= t_min,i).
        normal: (2,) row of A [-].
        offset: right-hand side c [N]; +inf for a bound at infinity (no line).
    """

    index: int
    cable: int
    bound: str
    normal: np.ndarray
    offset: float

    @property
    def finite(self) -> bool:
        """The line exists (finite offset, non-zero normal)."""
        return bool(np.isfinite(self.offset) and np.any(self.normal != 0.0))


@dataclass(frozen=True, eq=False)
class FeasibilityPolygon:
    """The feasibility polygon ``{lam : t_min <= tau_p + N lam <= t_max}`` of one pose.

    This is the paper's Omega ∩ Sigma (section 6.3) in the lambda-space [N], with the
    2m constraint half-planes ``A lam <= c`` of :func:`halfplanes`.

    Attributes:
        A: (2m, 2) constraint normals; row 2i is cable i+1's max bound, 2i+1 its min.
        c: (2m,) right-hand sides [N]; +inf where t_max is infinite.
        cable: (2m,) int, the cable number 1..m of each row.
        bound: (2m,) tuple of ``"max"`` / ``"min"``.
        vertices: (V, 2) [N], counter-clockwise for a 2-D region (dimension 2); the two
            end points of a segment (dimension 1, lexicographic order); one point
            (dimension 0); (0, 2) when empty. When ``bounded`` is False these are the
            vertices of the region clipped to the box ``|lam_1|, |lam_2| <= clip``;
            ``vertex_on_clip`` flags those created by the box.
        vertex_on_clip: (V,) bool.
        dimension: -1 empty, 0 point, 1 segment, 2 region with interior.
        area: [N^2]; 0 for a point or segment, inf when unbounded with an interior.
        clipped_area: area of the drawn (clipped) region [N^2]; equals ``area`` when
            bounded.
        empty: no feasible lam.
        bounded: the polygon is bounded. False only when the recession cone
            ``{d : A d <= 0}`` (finite rows) is not {0}, which needs an infinite t_max.
        recession: (R, 2) unit extreme rays of the recession cone (empty when bounded).
        clip: half-width of the clip box [N], None when bounded.
        lam: (2,) minimum-norm point lambda* [N] (paper Eq. 19), NaN when empty.
        active: (2m,) bool, rows with ``|A lam* - c| <= tol``.
        tau: (m,) tensions at lambda*, tau_p + N lambda* [N]; NaN when empty.
        tau_p: (m,) pseudo-inverse tensions [N]; N: (m, 2) orthonormal null-space basis.
        t_min, t_max: (m,) the bounds [N].
        tol: feasibility tolerance on ``A lam - c`` [N].
    """

    A: np.ndarray
    c: np.ndarray
    cable: np.ndarray
    bound: tuple[str, ...]
    vertices: np.ndarray
    vertex_on_clip: np.ndarray
    dimension: int
    area: float
    clipped_area: float
    empty: bool
    bounded: bool
    recession: np.ndarray
    clip: float | None
    lam: np.ndarray
    active: np.ndarray
    tau: np.ndarray
    tau_p: np.ndarray
    N: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    tol: float = FEAS_TOL

    @property
    def m(self) -> int:
        """Number of cables."""
        return self.A.shape[0] // 2

    @property
    def found(self) -> bool:
        """A feasible tension vector exists (not empty)."""
        return not self.empty

    @property
    def lines(self) -> tuple[ConstraintLine, ...]:
        """The 2m constraint lines, tagged with cable (1..m) and bound (max/min)."""
        return tuple(
            ConstraintLine(j, int(self.cable[j]), self.bound[j], self.A[j].copy(), float(self.c[j]))
            for j in range(self.A.shape[0])
        )

    def active_constraints(self) -> list[tuple[int, str]]:
        """Active constraints at lambda* as (cable 1..m, "max" | "min"), sorted."""
        return sorted((int(self.cable[j]), self.bound[j]) for j in np.nonzero(self.active)[0])

    def tension(self, lam: object) -> np.ndarray:
        """tau = tau_p + N lam [N] for lam (2,) or (K, 2) [N]."""
        lam = np.asarray(lam, dtype=float)
        return self.tau_p + lam @ self.N.T

    def contains(self, lam: object, tol: float | None = None) -> np.ndarray | bool:
        """lam (2,) or (K, 2) [N] satisfies every bound to ``tol`` [N] (default self.tol)."""
        lam = np.asarray(lam, dtype=float)
        t = self.tol if tol is None else tol
        with np.errstate(invalid="ignore"):
            ok = np.all(lam @ self.A.T - self.c <= t, axis=-1)
        return bool(ok) if ok.ndim == 0 else ok

    def min_tension(self, cable: int) -> tuple[float, np.ndarray]:
        """The smallest tension of ``cable`` (1..m) over the polygon: an exact LP.

        A linear function bounded below on a pointed polygon reaches its minimum at a
        vertex, so the minimum over the vertices is exact (also when unbounded: tau_i >=
        t_min,i, so tau_i does not decrease along a recession direction, and the clipped
        region keeps every true vertex).

        Returns:
            (min tau_cable [N], the lam [N] reaching it); (nan, [nan, nan]) when empty.
        """
        k = _cable_index(cable, self.m)
        if self.empty:
            return float("nan"), np.full(2, np.nan)
        values = self.tau_p[k] + self.vertices @ self.N[k]
        best = int(np.argmin(values))
        return float(values[best]), self.vertices[best].copy()

    def summary(self) -> dict:
        """JSON-ready description: vertices, area, lambda*, active constraints."""
        return {
            "empty": self.empty,
            "bounded": self.bounded,
            "dimension": self.dimension,
            "area": self.area,
            "clipped_area": self.clipped_area,
            "clip": self.clip,
            "vertices": self.vertices.tolist(),
            "vertex_on_clip": self.vertex_on_clip.tolist(),
            "lambda": self.lam.tolist(),
            "tensions": self.tau.tolist(),
            "active": [{"cable": c, "bound": b} for c, b in self.active_constraints()],
        }


def _cable_index(cable: int, m: int) -> int:
    from .errors import InputError

    if isinstance(cable, bool) or not isinstance(cable, (int, np.integer)):
        raise InputError(f"cable: expected a cable number 1..{m}, got {cable!r}")
    if not 1 <= int(cable) <= m:
        raise InputError(f"cable: no cable {int(cable)}; cables are numbered 1..{m}")
    return int(cable) - 1


def _pair_vertices(
    a: np.ndarray, c: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feasible pairwise intersections of the finite lines ``a . lam = c``.

    Same candidate formula and determinant test as :func:`min_norm_point`.

    Returns (points (P, 2), row i (P,), row j (P,)).
    """
    k = a.shape[0]
    i, j = np.triu_indices(k, 1)
    with np.errstate(all="ignore"):
        n2 = a[:, 0] ** 2 + a[:, 1] ** 2
        cf = np.where(np.isfinite(c), c, np.nan)
        a1, a2 = a[i], a[j]
        c1, c2 = cf[i], cf[j]
        det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
        det = np.where(np.abs(det) > 1e-12 * np.sqrt(n2[i] * n2[j]), det, np.nan)
        vx = (c1 * a2[:, 1] - c2 * a1[:, 1]) / det
        vy = (a1[:, 0] * c2 - a2[:, 0] * c1) / det
        v = np.stack([vx, vy], axis=1)
        slack = v @ a.T - c[None, :]
        feas = np.all(slack <= tol, axis=1)  # NaN compares False
    return v[feas], i[feas], j[feas]


def _dedupe(points: np.ndarray, vtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy clustering of points closer than vtol; returns (unique points, source index)."""
    keep: list[int] = []
    for p in range(points.shape[0]):
        if not keep or np.min(np.linalg.norm(points[keep] - points[p], axis=1)) > vtol:
            keep.append(p)
    idx = np.array(keep, dtype=int)
    return points[idx], idx


def _hull_ccw(points: np.ndarray, vtol: float) -> np.ndarray:
    """Indices of the convex hull of distinct points, counter-clockwise (Andrew's
    monotone chain); a point within vtol of the chord of its neighbours is dropped."""
    order = np.lexsort((points[:, 1], points[:, 0]))

    def chain(seq: np.ndarray) -> list[int]:
        out: list[int] = []
        for q in seq:
            while len(out) >= 2:
                o, a_ = points[out[-2]], points[out[-1]]
                d = points[q] - o
                cross = (a_[0] - o[0]) * d[1] - (a_[1] - o[1]) * d[0]
                if cross <= vtol * np.hypot(d[0], d[1]):
                    out.pop()
                else:
                    break
            out.append(int(q))
        return out

    lower = chain(order)
    upper = chain(order[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=int)


def _shoelace(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _recession_rays(a: np.ndarray) -> np.ndarray:
    """Unit extreme rays of {d : a d <= 0} for the given (non-zero) rows; (0, 2) if {0}.

    A non-trivial polyhedral cone in the plane other than the plane itself has its
    boundary rays along +-perp(a_j) for some row j; with no rows it is the plane.
    """
    if a.shape[0] == 0:
        return np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    ah = a / np.linalg.norm(a, axis=1)[:, None]
    perp = np.stack([-ah[:, 1], ah[:, 0]], axis=1)
    cand = np.concatenate([perp, -perp])
    ok = np.all(cand @ ah.T <= DIRECTION_TOL, axis=1)
    rays, _ = _dedupe(cand[ok], 1e-9)
    return rays


def polygon_from_halfplanes(
    a: object,
    c: object,
    *,
    tau_p: object = None,
    N: object = None,
    t_min: object = None,
    t_max: object = None,
    tol: float = FEAS_TOL,
    clip: float | None = None,
) -> FeasibilityPolygon:
    """The polygon ``{lam : a lam <= c}`` for 2m rows in the :func:`halfplanes` layout.

    Args:
        a: (2m, 2) normals; row 2i is cable i+1's max bound, 2i+1 its min bound.
        c: (2m,) right-hand sides [N]; +inf rows are absent.
        tau_p, N, t_min, t_max: the decomposition and bounds the rows came from, stored
            in the result (used by :meth:`FeasibilityPolygon.tension`); when None, the
            identity-like placeholders ``tau_p = 0``, ``N = a[0::2]`` are used.
        tol: feasibility tolerance [N] on ``a lam - c`` (the one of min_norm_point).
        clip: half-width [N] of the box that clips an unbounded polygon; default twice
            the largest of 1 N, |c| (finite rows), the true vertices and lambda*.

    Vertices are the feasible pairwise intersections of the lines (exact up to
    rounding: coincident lines, such as the max and min lines of a cable with
    t_max = t_min, give the same intersection points, so the polygon collapses to the
    segment exactly). Points closer than VERTEX_TOL * max(1, |lam|) are merged.
    """
    a = np.array(a, dtype=float)
    c = np.array(c, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] % 2 or c.shape != (a.shape[0],):
        raise ValueError(f"expected a (2m, 2) and c (2m,), got {a.shape} and {c.shape}")
    k = a.shape[0]
    m = k // 2
    cable = np.repeat(np.arange(1, m + 1), 2)
    bound = tuple("max" if j % 2 == 0 else "min" for j in range(k))
    tau_p = np.zeros(m) if tau_p is None else np.asarray(tau_p, dtype=float)
    nb = a[0::2].copy() if N is None else np.asarray(N, dtype=float)
    lo = np.full(m, np.nan) if t_min is None else np.asarray(t_min, dtype=float)
    hi = np.full(m, np.nan) if t_max is None else np.asarray(t_max, dtype=float)

    mn = min_norm_point(a[None], c[None], tol)
    lam = mn.lam[0]
    found = bool(mn.found[0])
    active = mn.active[0]

    nrm = np.hypot(a[:, 0], a[:, 1])
    finite = np.isfinite(c)
    live = finite & (nrm > 1e-12)
    # a row with (near-)zero normal is 0 <= c: always true, or the polygon is empty
    if np.any(finite & ~live & (c < -tol)):
        found = False
    rays = _recession_rays(a[live])
    bounded = rays.shape[0] == 0

    def result(vertices, on_clip, dim, area, clipped_area, box):
        empty = dim < 0
        return FeasibilityPolygon(
            A=a,
            c=c,
            cable=cable,
            bound=bound,
            vertices=vertices,
            vertex_on_clip=on_clip,
            dimension=dim,
            area=area,
            clipped_area=clipped_area,
            empty=empty,
            bounded=bounded,
            recession=np.zeros((0, 2)) if empty else rays,
            clip=box,
            lam=np.full(2, np.nan) if empty else lam,
            active=np.zeros(k, dtype=bool) if empty else active,
            tau=np.full(m, np.nan) if empty else tau_p + nb @ lam,
            tau_p=tau_p,
            N=nb,
            t_min=lo,
            t_max=hi,
            tol=tol,
        )

    if not found:
        return result(np.zeros((0, 2)), np.zeros(0, dtype=bool), -1, 0.0, 0.0, None)

    aa, cc = a[live], c[live]
    box = None
    if not bounded:
        true_v, _, _ = _pair_vertices(aa, cc, tol)
        scale = [1.0, float(np.max(np.abs(lam)))]
        if cc.size:
            scale.append(float(np.max(np.abs(cc))))
        if true_v.size:
            scale.append(float(np.max(np.abs(true_v))))
        box = float(clip) if clip is not None else 2.0 * max(scale)
        aa = np.concatenate([aa, [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]])
        cc = np.concatenate([cc, np.full(4, box)])
    pts, ri, rj = _pair_vertices(aa, cc, tol)
    n_live = int(live.sum())
    if pts.shape[0] == 0:
        # min_norm_point found a point feasible to tol but no pair of lines meets within
        # tol (a polygon thinner than the tolerance): report that point
        pts, ri, rj = lam[None, :], np.array([0]), np.array([0])
    vtol = VERTEX_TOL * max(1.0, float(np.max(np.abs(pts))))
    uniq, src = _dedupe(pts, vtol)
    # a vertex is on the clip box when one of the lines through it is a box edge
    on_clip_all = (ri >= n_live) | (rj >= n_live)
    on_clip = on_clip_all[src]
    if uniq.shape[0] == 1:
        dim, verts, flags = 0, uniq, on_clip
    else:
        d = np.linalg.norm(uniq[:, None, :] - uniq[None, :, :], axis=2)
        p, q = np.unravel_index(int(np.argmax(d)), d.shape)
        u = (uniq[q] - uniq[p]) / d[p, q]
        off = np.abs((uniq[:, 0] - uniq[p, 0]) * u[1] - (uniq[:, 1] - uniq[p, 1]) * u[0])
        if np.max(off) <= vtol:
            ends = sorted([p, q], key=lambda s: (uniq[s, 0], uniq[s, 1]))
            dim, verts, flags = 1, uniq[ends], on_clip[ends]
        else:
            h = _hull_ccw(uniq, vtol)
            if h.size < 3:  # pragma: no cover - guarded by the chord test above
                dim, verts, flags = 1, uniq[h], on_clip[h]
            else:
                dim, verts, flags = 2, uniq[h], on_clip[h]
    carea = _shoelace(verts) if dim == 2 else 0.0
    if bounded:
        area = carea
    else:
        area = float("inf") if dim == 2 else 0.0
    return result(verts, flags, dim, area, carea, box)


def polygon_from_decomposition(
    tau_p: object,
    N: object,
    t_min: object,
    t_max: object,
    *,
    tol: float = FEAS_TOL,
    clip: float | None = None,
) -> FeasibilityPolygon:
    """The feasibility polygon of ``t_min <= tau_p + N lam <= t_max`` (one pose).

    Args:
        tau_p: (m,) pseudo-inverse tensions [N]; N: (m, 2) orthonormal null-space basis.
        t_min, t_max: (m,) bounds [N]; t_max may be +inf.
        tol, clip: see :func:`polygon_from_halfplanes`.
    """
    tau_p = np.asarray(tau_p, dtype=float)
    nb = np.asarray(N, dtype=float)
    m = tau_p.shape[0]
    lo = np.broadcast_to(np.asarray(t_min, dtype=float), (m,)).copy()
    hi = np.broadcast_to(np.asarray(t_max, dtype=float), (m,)).copy()
    a, c = halfplanes(tau_p[None], nb[None], lo[None], hi[None])
    return polygon_from_halfplanes(
        a[0], c[0], tau_p=tau_p, N=nb, t_min=lo, t_max=hi, tol=tol, clip=clip
    )


def feasibility_polygon(
    robot: object,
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
    from .errors import InputError
    from .model import as_poses
    from .tension import build_problem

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
