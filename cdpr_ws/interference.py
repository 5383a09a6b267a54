"""Cable interference: cable-cable clearance and platform-cable intersections, batched.

A pose is **interference-free** when

* no two cable segments A_i B_i, A_j B_j come closer than a clearance (default: the
  cable diameter, ``robot.cable.diameter``: the axes of two round cables of that
  diameter are then at least one diameter apart, so the cables do not touch), and
* no cable cuts the platform shape, other than at its own anchor.

Geometry (docs/conventions.md): cable i is the straight segment from its platform anchor
``B_i = p + R b_i`` to its exit point ``A_i = a_i`` [m], with ``R = Rz(yaw) Ry(pitch)
Rx(roll)``. Cable sag is ignored. With swivelling pulleys (``robot.pulleys``) the free
segment starts where the cable leaves its pulley, the tangent point C_i
(:meth:`cdpr_ws.model.Model.exit_points`, docs/workspace.md#pulleys), not at A_i.

Distances are exact: the minimum distance between two segments is the minimum of a
convex quadratic over the square of their two parameters, attained either at the
interior critical point (when it lies in the square) or on one of the four edges, where
it is the distance from an end point of one segment to the other segment. Every one of
these five candidates is the distance of a real pair of points, so their minimum is
exact, and parallel or zero-length segments need no special case
(:func:`segment_distances`).

Shared end points. Cables that share an exit point (NIST RoboCrane) or an anchor meet
there by design. For such a pair the first ``shared_trim`` metres of each cable from the
shared point (default :data:`SHARED_TRIM`, 5 cm: the size of the hardware that holds
them there) are left out, and the exact distance of the remaining segments must respect
the clearance. So two cables leaving a shared point must diverge: at an angle theta
(< 90 deg) their trimmed distance is ``shared_trim sin(theta)``, and a cable that lies
along another (theta near 0) is caught, which skipping the pair would miss.

Platform shape. The platform is the convex solid ``robot.platform_shape``
(docs/robot-file.md#platform-shape): the ``[platform.shape]`` box (centre and
half-sizes in the platform frame) or the convex hull of its mesh, and without one the
box over the anchors' envelope. It is a set of half-spaces ``n_k . y <= d_k`` in the
platform frame (six for a box). A cable cuts it when a piece of it of positive length
lies deeper than ``box_tol`` inside (default :data:`BOX_TOL`, 1 cm), i.e. in the solid
shrunk by ``box_tol`` on every side: an exact Cyrus-Beck clipping of the segment against
the shrunk half-spaces (the slab method for a box). This is how the anchor end is
excluded: an anchor on the surface, or at most ``box_tol`` inside it, is at depth
<= box_tol, and the depth along a straight segment is concave, so a cable that leaves its
anchor outwards only gets shallower, while one that leaves inwards, or passes through the
solid, reaches the shrunk one. An anchor deeper than ``box_tol`` inside makes its cable
cut the shape at every pose. A non-convex mesh is taken as its convex hull: a cable
through a notch of the platform is reported as a cut (conservative).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import InputError
from .model import as_poses, get_model, rotation_matrix
from .robot import Robot

__all__ = [
    "BOX_TOL",
    "SHARED_TRIM",
    "CableClearance",
    "cable_cable_clearance",
    "interference_free",
    "platform_cable_intersections",
    "segment_distances",
]

BOX_TOL = 0.01
"""Depth [m] inside the platform shape a cable may reach before it cuts it (see the module
docstring)."""

SHARED_TRIM = 0.05
"""Length [m] of each cable, from an end point it shares with the other cable of a pair,
left out of the clearance test."""

SHARED_ATOL = 1e-9
"""Two exit points (base frame) or two anchors (platform frame) closer than this [m] are
the same point."""

PAIR_BUDGET = 1 << 15
"""Pose-pair evaluations per vectorised block: keeps the temporaries (8 bytes each) in
cache, and memory bounded for any number of poses and cables."""

_TINY = np.finfo(float).tiny


# ---------------------------------------------------------------------- kernel
def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _norm2_of(r: np.ndarray, s, d1: np.ndarray, t, d2: np.ndarray) -> np.ndarray:
    """|r + s d1 - t d2|^2 for component-first (3, ...) vectors; s, t arrays or None (0)."""
    out = None
    for k in range(3):
        v = r[k]
        if s is not None:
            v = v + s * d1[k]
        if t is not None:
            v = v - t * d2[k]
        out = v * v if out is None else out + v * v
    return out


def _segment_dist2(p: np.ndarray, d1: np.ndarray, q: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Squared minimum distance between segments p + s d1 and q + t d2, s, t in [0, 1].

    Arguments are component-first, (3, ...); returns (...). See the module docstring.
    """
    r = p - q
    a = _dot(d1, d1)
    e = _dot(d2, d2)
    b = _dot(d1, d2)
    c = _dot(d1, r)
    f = _dot(d2, r)
    # a = 0 means d1 = 0 and c = 0: s = 0, and any s gives the same point (no 0/0)
    ia = 1.0 / np.maximum(a, _TINY)
    ie = 1.0 / np.maximum(e, _TINY)
    # the four edges: an end point of one segment against the other segment
    best = _norm2_of(r, None, d1, np.clip(f * ie, 0.0, 1.0), d2)  # s = 0
    t1 = np.clip((f + b) * ie, 0.0, 1.0)  # s = 1
    np.minimum(best, _norm2_of(r + d1, None, d1, t1, d2), out=best)
    s0 = np.clip(-c * ia, 0.0, 1.0)  # t = 0
    np.minimum(best, _norm2_of(r, s0, d1, None, d2), out=best)
    s1 = np.clip((b - c) * ia, 0.0, 1.0)  # t = 1
    np.minimum(best, _norm2_of(r - d2, s1, d1, None, d2), out=best)
    # the interior critical point of the two lines, clipped into the square: always the
    # distance of two real points, exact when the critical point is inside
    n = _cross(d1, d2)
    inn = 1.0 / np.maximum(_dot(n, n), _TINY)  # parallel: n = 0, numerators 0
    # with w = q - p = -r: s = ((w x d2) . n) / |n|^2 = det(w, d2, n) / |n|^2,
    # t = det(w, d1, n) / |n|^2; det(w, u, n) = w . (u x n)
    s_c = -_dot(r, _cross(d2, n)) * inn
    t_c = -_dot(r, _cross(d1, n)) * inn
    np.minimum(
        best,
        _norm2_of(r, np.clip(s_c, 0.0, 1.0), d1, np.clip(t_c, 0.0, 1.0), d2),
        out=best,
    )
    return best


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack(
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    )


def _points(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name}: expected numbers, got {value!r}") from err
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise InputError(f"{name}: expected shape (..., 3) [m], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: points must be finite [m]")
    return arr


def segment_distances(p0: object, p1: object, q0: object, q1: object) -> np.ndarray:
    """Exact minimum distance [m] between the segments [p0, p1] and [q0, q1].

    Args:
        p0, p1: end points of the first segments, (..., 3) [m].
        q0, q1: end points of the second segments, (..., 3) [m]; the leading axes
            broadcast against those of p0, p1.

    Returns:
        (...) distances [m] (the broadcast leading shape). Parallel, collinear and
        zero-length (point) segments are handled by the same formula.
    """
    p0, p1, q0, q1 = (_points(v, n) for v, n in ((p0, "p0"), (p1, "p1"), (q0, "q0"), (q1, "q1")))
    try:
        p0, p1, q0, q1 = np.broadcast_arrays(p0, p1, q0, q1)
    except ValueError as err:
        raise InputError(
            f"segment end points do not broadcast: {p0.shape}, {p1.shape}, {q0.shape}, {q1.shape}"
        ) from err
    shape = p0.shape[:-1]
    p, p_end, q, q_end = (v.reshape(-1, 3).T for v in (p0, p1, q0, q1))
    return np.sqrt(_segment_dist2(p, p_end - p, q, q_end - q)).reshape(shape)


# ---------------------------------------------------------------------- cables
@dataclass(frozen=True)
class CableClearance:
    """The closest pair of cables at each of N poses.

    Attributes:
        distance: (N,) minimum distance between two cable segments [m] (+inf with fewer
            than two cables to compare).
        pair: (N, 2) int, the two cables (0-based, i < j) at that distance; cable
            ``pair + 1`` in user numbering.
    """

    distance: np.ndarray
    pair: np.ndarray

    def __len__(self) -> int:
        return self.distance.shape[0]


@lru_cache(maxsize=16)
def _pairs(a_bytes: bytes, b_bytes: bytes, m: int):
    """Pairs i < j, and which of them share an exit point (ea) or an anchor (eb)."""
    a = np.frombuffer(a_bytes).reshape(m, 3)
    b = np.frombuffer(b_bytes).reshape(m, 3)
    ii, jj = np.triu_indices(m, k=1)
    ea = np.all(np.abs(a[ii] - a[jj]) <= SHARED_ATOL, axis=1)
    eb = np.all(np.abs(b[ii] - b[jj]) <= SHARED_ATOL, axis=1)
    return ii, jj, ea, eb


def _cable_pairs(robot: Robot):
    a = np.ascontiguousarray(robot.a, dtype=float)
    b = np.ascontiguousarray(robot.b, dtype=float)
    return _pairs(a.tobytes(), b.tobytes(), int(a.shape[0]))


@dataclass(frozen=True)
class _Cables:
    """Cable segments at n validated poses, component-first.

    rot (n, 3, 3); bb: anchors B_i, base frame (3, m, n) [m]; dd = A_i - B_i (3, m, n)
    [m]; lengths (m, n) [m].
    """

    rot: np.ndarray
    bb: np.ndarray
    dd: np.ndarray
    lengths: np.ndarray


def _cables(robot: Robot, x: np.ndarray) -> _Cables:
    rot = rotation_matrix(x[:, 3], x[:, 4], x[:, 5])
    b = np.asarray(robot.b, dtype=float)
    a = np.asarray(robot.a, dtype=float)
    bb = np.empty((3, b.shape[0], x.shape[0]))
    for k in range(3):
        bb[k] = (
            x[None, :, k]
            + b[:, 0:1] * rot[None, :, k, 0]
            + b[:, 1:2] * rot[None, :, k, 1]
            + b[:, 2:3] * rot[None, :, k, 2]
        )
    if robot.pulleys is None:
        dd = a.T[:, :, None] - bb
    else:  # the free segments start where the cables leave their pulleys
        exits, _ = get_model(robot).exit_points(x)  # (n, m, 3)
        dd = np.transpose(exits, (2, 1, 0)) - bb
    return _Cables(rot=rot, bb=bb, dd=dd, lengths=np.sqrt(_dot(dd, dd)))


def _trimmed_dist2(
    p: np.ndarray,
    d1: np.ndarray,
    q: np.ndarray,
    d2: np.ndarray,
    len_p: np.ndarray,
    len_q: np.ndarray,
    cut_a: np.ndarray,
    cut_b: np.ndarray,
    trim: float,
) -> np.ndarray:
    """Squared distances of segments p + s d1, q + t d2 (3, ...) with ``trim`` metres
    removed at the exit end (s, t = 1) where ``cut_a`` and at the anchor end (s, t = 0)
    where ``cut_b`` (both broadcast to (...)); len_p, len_q: |d1|, |d2| [m]. A segment
    trimmed away entirely has no point to check: +inf."""
    with np.errstate(divide="ignore", invalid="ignore"):  # zero-length cables
        tp = trim / len_p
        tq = trim / len_q
        lo_p, hi_p = np.where(cut_b, tp, 0.0), np.where(cut_a, 1.0 - tp, 1.0)
        lo_q, hi_q = np.where(cut_b, tq, 0.0), np.where(cut_a, 1.0 - tq, 1.0)
        out = _segment_dist2(p + lo_p * d1, (hi_p - lo_p) * d1, q + lo_q * d2, (hi_q - lo_q) * d2)
    np.copyto(out, np.inf, where=(hi_p < lo_p) | (hi_q < lo_q))
    return out


def _pair_dist2(cab: _Cables, ii, jj, ea, eb, trim: float) -> np.ndarray:
    """Squared distances (P, n) of the cable pairs (ii, jj), trimmed where they share an
    exit point (ea) or an anchor (eb)."""
    p, d1 = cab.bb[:, ii], cab.dd[:, ii]
    q, d2 = cab.bb[:, jj], cab.dd[:, jj]
    shared = np.nonzero(ea | eb)[0]
    out = _segment_dist2(p, d1, q, d2)
    if shared.size:
        out[shared] = _trimmed_dist2(
            p[:, shared],
            d1[:, shared],
            q[:, shared],
            d2[:, shared],
            cab.lengths[ii[shared]],
            cab.lengths[jj[shared]],
            ea[shared][:, None],
            eb[shared][:, None],
            trim,
        )
    return out


def _check_length(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"{name}: expected a number [m], got {value!r}")
    out = float(value)
    if not (np.isfinite(out) and out >= 0):
        raise InputError(f"{name}: must be finite and >= 0 [m], got {value!r}")
    return out


def _pose_chunk(robot: Robot) -> int:
    m = robot.m
    return max(1, PAIR_BUDGET // max(1, m * (m - 1) // 2, m))


def _pair_blocks(n_pairs: int, n_poses: int):
    step = max(1, PAIR_BUDGET // max(1, n_poses))
    for start in range(0, n_pairs, step):
        yield slice(start, start + step)


def cable_cable_clearance(
    robot: Robot, poses: object, *, shared_trim: float = SHARED_TRIM
) -> CableClearance:
    """Minimum distance between any two cable segments A_i B_i, A_j B_j, per pose.

    Every pair is computed exactly (:func:`segment_distances`).

    Args:
        robot: the robot (exit points a, anchors b).
        poses: (N, 6) or (6,) poses [m, rad].
        shared_trim: length [m] of each cable, from an end point shared with the other
            cable of the pair (same exit point or same anchor), left out of that pair's
            distance (module docstring).

    Returns:
        A :class:`CableClearance`: distance (N,) [m] and the closest pair (N, 2),
        0-based.
    """
    x = as_poses(poses)
    trim = _check_length(shared_trim, "shared_trim")
    ii, jj, ea, eb = _cable_pairs(robot)
    n = x.shape[0]
    best = np.full(n, np.inf)
    arg = np.zeros(n, dtype=np.intp)
    chunk = _pose_chunk(robot)
    for start in range(0, n, chunk):
        sl = slice(start, start + chunk)
        cab = _cables(robot, x[sl])
        k = cab.lengths.shape[1]
        for blk in _pair_blocks(ii.size, k):
            d2 = _pair_dist2(cab, ii[blk], jj[blk], ea[blk], eb[blk], trim)
            low = np.argmin(d2, axis=0)
            val = d2[low, np.arange(k)]
            better = val < best[sl]
            best[sl] = np.where(better, val, best[sl])
            arg[sl] = np.where(better, low + blk.start, arg[sl])
    if ii.size == 0:
        pair = np.zeros((n, 2), dtype=np.intp)
    else:
        pair = np.stack([ii[arg], jj[arg]], axis=1)
    return CableClearance(distance=np.sqrt(best), pair=pair)


PARALLEL = 1e-10
"""Pairs whose |d_i x d_j|^2 <= PARALLEL |d_i|^2 |d_j|^2 (directions within 1e-5 rad)
skip the line-distance bound of :func:`interference_free` and are computed exactly."""


def _too_close_chunk(cab: _Cables, pairs, clear: float, trim: float) -> np.ndarray:
    """(n,) bool: some pair of cables is closer than ``clear`` [m].

    The distance between the two infinite lines, |r . n| / |n| with n = d_i x d_j, is a
    lower bound of the segments' distance (trimmed segments lie on the same lines). Only
    the pairs and poses where it is below the clearance, or where the lines are nearly
    parallel, go to the exact distance.
    """
    ii, jj, ea, eb = pairs
    n_poses = cab.lengths.shape[1]
    out = np.zeros(n_poses, dtype=bool)
    if clear == 0.0 or ii.size == 0:
        return out  # distances are >= 0
    clear2 = clear * clear
    len2 = cab.lengths * cab.lengths
    for blk in _pair_blocks(ii.size, n_poses):
        i, j = ii[blk], jj[blk]
        r = cab.bb[:, i] - cab.bb[:, j]
        d1, d2 = cab.dd[:, i], cab.dd[:, j]
        n = _cross(d1, d2)
        nn = _dot(n, n)
        rn = _dot(r, n)
        # the 1e-9 keeps rounding of the bound from passing a pair at the clearance
        near = (rn * rn < clear2 * (1.0 + 1e-9) * nn) | (nn <= PARALLEL * len2[i] * len2[j])
        k, pose = np.nonzero(near)
        if k.size == 0:
            continue
        p, q = cab.bb[:, i[k], pose], cab.bb[:, j[k], pose]
        dist2 = _trimmed_dist2(
            p,
            d1[:, k, pose],
            q,
            d2[:, k, pose],
            cab.lengths[i[k], pose],
            cab.lengths[j[k], pose],
            ea[blk][k],
            eb[blk][k],
            trim,
        )
        out[pose[dist2 < clear2]] = True
    return out


def _shape_planes(robot: Robot, box_tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The platform shape's half-spaces ``normals @ y <= offsets`` (platform frame), the
    offsets shrunk by ``box_tol`` [m] (which must be below the shape's inradius)."""
    shape = robot.platform_shape
    if box_tol >= shape.inradius:
        raise InputError(
            f"box_tol: must be smaller than the platform shape's inradius ({shape.inradius:g} "
            f"m: the {shape.kind}'s largest inscribed ball; a box's smallest half-size, "
            f"half_sizes = {shape.half_sizes.tolist()}), got {box_tol!r}"
        )
    return shape.normals, shape.offsets - box_tol


def _box_cuts_chunk(robot: Robot, cab: _Cables, planes: tuple[np.ndarray, np.ndarray]):
    """(m, n) bool: cable i has a piece of positive length in the convex solid
    ``normals @ y <= offsets`` of the platform frame (Cyrus-Beck clipping of the segment
    b_i + s (R^T (a_i - p) - b_i), s in [0, 1]; for a box, the slab method)."""
    normals, offsets = planes
    rot = cab.rot
    b = np.asarray(robot.b, dtype=float)
    # cable vectors A_i - B_i in the platform frame, component k: (R^T dd)_k, (3, m, n)
    dp = np.stack(
        [
            rot[None, :, 0, k] * cab.dd[0]
            + rot[None, :, 1, k] * cab.dd[1]
            + rot[None, :, 2, k] * cab.dd[2]
            for k in range(3)
        ]
    )
    enter = np.zeros(cab.lengths.shape)
    leave = np.ones(cab.lengths.shape)
    start = b @ normals.T  # (m, K): n_k . b_i
    for k in range(normals.shape[0]):
        nk = normals[k]
        rate = nk[0] * dp[0] + nk[1] * dp[1] + nk[2] * dp[2]  # d/ds of n_k . y(s)
        room = (offsets[k] - start[:, k])[:, None]  # n_k . y <= offset: s * rate <= room
        moving = rate != 0.0
        bound = room / np.where(moving, rate, 1.0)
        inside = room >= 0.0
        np.maximum(
            enter,
            np.where(moving & (rate < 0), bound, np.where(moving | inside, 0, np.inf)),
            out=enter,
        )
        np.minimum(leave, np.where(moving & (rate > 0), bound, 1.0), out=leave)
    return enter < leave


def platform_cable_intersections(
    robot: Robot, poses: object, *, box_tol: float = BOX_TOL
) -> np.ndarray:
    """Which cables cut the platform shape, other than at their own anchor.

    The shape is ``robot.platform_shape`` (a box or a mesh's convex hull, platform
    frame). Cable i cuts it when a piece of the segment A_i B_i of positive length lies
    deeper than ``box_tol`` inside it (module docstring: this excludes the anchor end of
    a cable leaving outwards).

    Args:
        robot: the robot.
        poses: (N, 6) or (6,) poses [m, rad].
        box_tol: depth [m], 0 <= box_tol < the shape's inradius (a box's smallest
            half-size).

    Returns:
        (N, m) bool, column i is cable i + 1.
    """
    x = as_poses(poses)
    planes = _shape_planes(robot, _check_length(box_tol, "box_tol"))
    n = x.shape[0]
    out = np.empty((n, robot.m), dtype=bool)
    chunk = max(1, PAIR_BUDGET // robot.m)
    for start in range(0, n, chunk):
        sl = slice(start, start + chunk)
        out[sl] = _box_cuts_chunk(robot, _cables(robot, x[sl]), planes).T
    return out


def interference_free(
    robot: Robot,
    poses: object,
    clearance: float | None = None,
    *,
    box_tol: float = BOX_TOL,
    shared_trim: float = SHARED_TRIM,
) -> np.ndarray:
    """Poses where no two cables come closer than ``clearance`` and no cable cuts the
    platform shape (module docstring).

    Equal to ``(cable_cable_clearance(...).distance >= clearance) &
    ~platform_cable_intersections(...).any(axis=1)``, but faster: a pair whose infinite
    lines are already ``clearance`` apart needs no segment distance.

    Args:
        robot: the robot.
        poses: (N, 6) or (6,) poses [m, rad].
        clearance: least distance between two cable segments [m]; None: the cable
            diameter ``robot.cable.diameter``.
        box_tol: see :func:`platform_cable_intersections` [m].
        shared_trim: see :func:`cable_cable_clearance` [m].

    Returns:
        (N,) bool. Computed in chunks of poses, so memory stays bounded for any N.
    """
    x = as_poses(poses)
    if clearance is None:
        clearance = robot.cable.diameter
    clear = _check_length(clearance, "clearance")
    trim = _check_length(shared_trim, "shared_trim")
    planes = _shape_planes(robot, _check_length(box_tol, "box_tol"))
    pairs = _cable_pairs(robot)
    n = x.shape[0]
    out = np.empty(n, dtype=bool)
    chunk = _pose_chunk(robot)
    for start in range(0, n, chunk):
        sl = slice(start, start + chunk)
        cab = _cables(robot, x[sl])
        bad = _box_cuts_chunk(robot, cab, planes).any(axis=0)
        bad |= _too_close_chunk(cab, pairs, clear, trim)
        out[sl] = ~bad
    return out
