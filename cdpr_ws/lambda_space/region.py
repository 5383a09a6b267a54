"""The full feasibility region of one pose in the lambda-space (paper section 6.3,
Fig. 24): vertices, area, boundedness, the minimum-norm point and its active lines.

The region ``{lam : A lam <= c}`` is built from the 2m half-planes of
:func:`~cdpr_ws.lambda_space.halfplanes`; its minimum-norm point is the one of
:func:`~cdpr_ws.lambda_space.min_norm_point`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .decomposition import halfplanes
from .min_norm import FEAS_TOL, PARALLEL_TOL, min_norm_point

__all__ = [
    "DIRECTION_TOL",
    "VERTEX_TOL",
    "ConstraintLine",
    "FeasibilityPolygon",
    "polygon_from_decomposition",
    "polygon_from_halfplanes",
]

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
        det = np.where(np.abs(det) > PARALLEL_TOL * np.sqrt(n2[i] * n2[j]), det, np.nan)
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
        raise InputError(f"a, c: expected a (2m, 2) and c (2m,), got {a.shape} and {c.shape}")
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
    live = finite & (nrm > PARALLEL_TOL)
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
