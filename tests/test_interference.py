"""Tests of cdpr_ws.interference.

References, independent of the module's formulas:

* segment distance: the squared distance |P(s) - Q(t)|^2 is a convex quadratic on
  [0, 1]^2; a dense grid of (s, t) picks a start and scipy L-BFGS-B (bounds, analytic
  gradient) polishes it. Convexity makes the polished point the global minimum;
* cable segments: rebuilt here with scipy's Rotation ("xyz" extrinsic = Rz Ry Rx);
* platform box: the largest depth of a cable inside the box, max over s of
  min_k (h_k - |y_k(s)|), is a 2-variable LP solved with scipy HiGHS; a cable cuts the
  box iff that depth exceeds box_tol;
* closed cases: crossing, parallel, collinear, touching segments, and a hand-built robot
  whose cables cross at a known distance, run parallel at a known offset, or run through
  the platform.
"""

from __future__ import annotations

import ast
import itertools
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from cdpr_ws import interference
from cdpr_ws.errors import InputError
from cdpr_ws.interference import (
    BOX_TOL,
    SHARED_TRIM,
    cable_cable_clearance,
    interference_free,
    platform_cable_intersections,
    segment_distances,
)
from cdpr_ws.robot import CableProperties, PlatformShape, Robot

from .conftest import asymmetric_robot, random_poses


# ---------------------------------------------------------------------- references
def brute_distance(p0, p1, q0, q1, n: int = 61) -> float:
    """Minimum distance between two segments: dense (s, t) grid, then L-BFGS-B."""
    p0, p1, q0, q1 = (np.asarray(v, dtype=float) for v in (p0, p1, q0, q1))
    d1, d2 = p1 - p0, q1 - q0
    s = np.linspace(0.0, 1.0, n)
    grid = cdist(p0 + s[:, None] * d1, q0 + s[:, None] * d2)
    i, j = np.unravel_index(np.argmin(grid), grid.shape)

    def fun(st_):
        v = p0 + st_[0] * d1 - q0 - st_[1] * d2
        return float(v @ v), np.array([2.0 * v @ d1, -2.0 * v @ d2])

    res = minimize(
        fun,
        np.array([s[i], s[j]]),
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, 1.0), (0.0, 1.0)],
        options={"ftol": 1e-15, "gtol": 1e-13, "maxiter": 500},
    )
    return float(np.sqrt(max(min(res.fun, grid[i, j] ** 2), 0.0)))


def assert_matches_brute(ours: float, p0, p1, q0, q1) -> None:
    ref = brute_distance(p0, p1, q0, q1)
    scale = 1.0 + max(np.abs(np.concatenate([p0, p1, q0, q1])).max(), 1.0)
    # the reference is the distance of two real points: ours, the minimum, is never above
    assert ours <= ref + 1e-12 * scale
    # and the polished reference reaches the minimum (squared distance to ~1e-13)
    assert ours**2 >= ref**2 - 1e-11 * scale**2


def cable_segments(robot, pose):
    """(B (m, 3), A (m, 3)) in the base frame [m], built with scipy's Rotation."""
    rot = Rotation.from_euler("xyz", pose[3:]).as_matrix()
    return pose[:3] + robot.b @ rot.T, np.asarray(robot.a, dtype=float)


def brute_clearance(robot, pose, trim: float = 0.0) -> tuple[float, tuple[int, int]]:
    """Least distance over the cable pairs, each pair by :func:`brute_distance`; a pair
    sharing an exit point (or an anchor) loses ``trim`` metres of both cables at it."""
    bb, aa = cable_segments(robot, pose)
    best = (np.inf, (-1, -1))
    for i, j in itertools.combinations(range(robot.m), 2):
        ends = []
        for k in (i, j):
            u = (aa[k] - bb[k]) / np.linalg.norm(aa[k] - bb[k])
            lo = bb[k] + trim * u if np.array_equal(robot.b[i], robot.b[j]) else bb[k]
            hi = aa[k] - trim * u if np.array_equal(robot.a[i], robot.a[j]) else aa[k]
            ends.append((lo, hi))
        d = brute_distance(*ends[0], *ends[1])
        best = min(best, (d, (i, j)))
    return best


def max_depth(robot, pose) -> np.ndarray:
    """(m,) largest depth [m] of each cable inside the platform box (LP per cable)."""
    rot = Rotation.from_euler("xyz", pose[3:]).as_matrix()
    shape = robot.platform_shape
    assert shape.kind == "box"
    half = shape.half_sizes
    out = np.empty(robot.m)
    for i in range(robot.m):
        o = robot.b[i] - shape.centre  # box-centred coordinates
        d = rot.T @ (robot.a[i] - pose[:3]) - robot.b[i]  # platform frame, y(s) = o + s d
        # max z s.t. z <= h_k - y_k(s), z <= h_k + y_k(s), 0 <= s <= 1
        a_ub = np.vstack([np.c_[d, np.ones(3)], np.c_[-d, np.ones(3)]])
        b_ub = np.concatenate([half - o, half + o])
        res = linprog(
            [0.0, -1.0], A_ub=a_ub, b_ub=b_ub, bounds=[(0, 1), (None, None)], method="highs"
        )
        assert res.status == 0
        out[i] = -res.fun
    return out


# ---------------------------------------------------------------------- segments
@pytest.mark.parametrize(
    ("p0", "p1", "q0", "q1", "expected"),
    [
        # crossing at right angles, 0.3 apart along z
        ([-1, 0, 0], [1, 0, 0], [0, -1, 0.3], [0, 1, 0.3], 0.3),
        # crossing exactly
        ([-1, -1, 0], [1, 1, 0], [-1, 1, 0], [1, -1, 0], 0.0),
        # skew lines whose closest points lie outside one segment: end point to line
        ([0, 0, 0], [1, 0, 0], [2, -1, 0.5], [2, 1, 0.5], np.hypot(1.0, 0.5)),
        # parallel, overlapping in projection, 0.3 apart
        ([0, 0, 0], [1, 0, 0], [0.2, 0.3, 0], [0.8, 0.3, 0], 0.3),
        # parallel and opposite, not overlapping: end point to end point
        ([0, 0, 0], [1, 0, 0], [3, 0.3, 0], [2, 0.3, 0], np.hypot(1.0, 0.3)),
        # collinear, overlapping
        ([0, 0, 0], [2, 0, 0], [1, 0, 0], [3, 0, 0], 0.0),
        # collinear, disjoint: the gap
        ([0, 0, 0], [1, 0, 0], [1.5, 0, 0], [4, 0, 0], 0.5),
        # touching end points at an angle
        ([0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 1], 0.0),
        # an end point on the interior of the other segment (a T)
        ([0, 0, 0], [2, 0, 0], [1, 0, 0], [1, 0, 5], 0.0),
        # zero-length segments: point to point, point to segment
        ([1, 2, 3], [1, 2, 3], [1, 2, 5], [1, 2, 5], 2.0),
        ([0, 0.4, 0], [0, 0.4, 0], [-1, 0, 0], [1, 0, 0], 0.4),
        ([0, 0, 0], [1, 0, 0], [3, 4, 0], [3, 4, 0], np.hypot(2.0, 4.0)),
        # identical segments
        ([0, 0, 0], [1, 2, 3], [0, 0, 0], [1, 2, 3], 0.0),
    ],
)
def test_segment_distance_closed_cases(p0, p1, q0, q1, expected):
    got = segment_distances(p0, p1, q0, q1)
    assert got.shape == ()
    assert got == pytest.approx(expected, abs=1e-14)
    # symmetric in the two segments and in each segment's direction
    for args in ((q0, q1, p0, p1), (p1, p0, q0, q1), (p0, p1, q1, q0)):
        assert segment_distances(*args) == pytest.approx(expected, abs=1e-14)


def test_segment_distance_is_batched_and_broadcasts():
    rng = np.random.default_rng(3)
    p0, p1 = rng.normal(size=(2, 4, 5, 3))
    q0, q1 = rng.normal(size=(2, 5, 3))  # broadcast over the leading 4
    got = segment_distances(p0, p1, q0, q1)
    assert got.shape == (4, 5)
    for i, j in itertools.product(range(4), range(5)):
        assert got[i, j] == pytest.approx(
            float(segment_distances(p0[i, j], p1[i, j], q0[j], q1[j])), abs=0
        )
        assert_matches_brute(got[i, j], p0[i, j], p1[i, j], q0[j], q1[j])


coord = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord, coord).map(np.array)
ipoint = st.tuples(*[st.integers(-2, 2)] * 3).map(lambda v: np.array(v, dtype=float))


@st.composite
def segment_pairs(draw):
    """General segments, and the special families: parallel, collinear, zero-length,
    sharing an end point, tiny, and small integers (which make all of these common)."""
    kind = draw(st.sampled_from(["general", "parallel", "collinear", "point", "shared", "tiny"]))
    pt = ipoint if draw(st.booleans()) else point
    p0, p1, q0, q1 = (draw(pt) for _ in range(4))
    if kind == "parallel":
        q1 = q0 + draw(st.floats(-2.0, 2.0)) * (p1 - p0)
    elif kind == "collinear":
        a, b = draw(st.floats(-2.0, 3.0)), draw(st.floats(-2.0, 3.0))
        q0, q1 = p0 + a * (p1 - p0), p0 + b * (p1 - p0)
    elif kind == "point":
        p1 = p0.copy()
        if draw(st.booleans()):
            q1 = q0.copy()
    elif kind == "shared":
        q0 = p1.copy()
    elif kind == "tiny":
        p1 = p0 + 1e-7 * draw(point)
    return p0, p1, q0, q1


@settings(max_examples=300, deadline=None)
@given(segment_pairs())
def test_segment_distance_matches_brute_force(seg):
    p0, p1, q0, q1 = seg
    ours = float(segment_distances(p0, p1, q0, q1))
    assert_matches_brute(ours, p0, p1, q0, q1)


@settings(max_examples=100, deadline=None)
@given(segment_pairs(), st.tuples(coord, coord, coord), point)
def test_segment_distance_is_invariant_under_rigid_motions(seg, angles, shift):
    rot = Rotation.from_euler("xyz", angles).as_matrix()
    moved = [v @ rot.T + shift for v in seg]
    assert float(segment_distances(*moved)) == pytest.approx(
        float(segment_distances(*seg)), abs=1e-9
    )


def test_segment_distance_rejects_bad_input():
    with pytest.raises(InputError, match="p1: expected shape"):
        segment_distances([0, 0, 0], [0, 0], [0, 0, 0], [1, 1, 1])
    with pytest.raises(InputError, match="q0: points must be finite"):
        segment_distances([0, 0, 0], [1, 0, 0], [np.nan, 0, 0], [1, 1, 1])
    with pytest.raises(InputError, match="do not broadcast"):
        segment_distances(np.zeros((2, 3)), np.ones((3, 3)), [0, 0, 0], [1, 1, 1])


# ---------------------------------------------------------------------- a robot by hand
HALF_Z = 0.05


def hand_robot(**changes) -> Robot:
    """Eight cables, all anchored on the top face (z = +0.05) of a 0.4 x 0.4 x 0.1 m box:

    * cables 1 and 2 lie in the planes y = 0 and y = 0.05 and cross in projection at
      the platform origin pose: their distance is 0.05 m;
    * cables 7 and 8 are parallel, 0.03 m apart along x: distance 0.03 m;
    * cables 3..6 go from the box corners diagonally outwards.
    """
    z = HALF_Z
    b = [
        [-0.1, 0.0, z],
        [0.1, 0.05, z],
        [0.2, 0.2, z],
        [-0.2, 0.2, z],
        [-0.2, -0.2, z],
        [0.2, -0.2, z],
        [0.0, 0.15, z],
        [0.03, 0.15, z],
    ]
    a = [
        [1.0, 0.0, 3.0],
        [-1.0, 0.05, 3.0],
        [2.0, 2.0, 3.0],
        [-2.0, 2.0, 3.0],
        [-2.0, -2.0, 3.0],
        [2.0, -2.0, 3.0],
        [0.0, 2.0, 3.0],
        [0.03, 2.0, 3.0],
    ]
    args = dict(
        name="hand8",
        a=a,
        b=b,
        mass=5.0,
        platform_size=[0.4, 0.4, 2 * z],
        shape=PlatformShape(kind="box", half_sizes=[0.2, 0.2, z]),
        cable=CableProperties(diameter=0.001),
        source="tests/test_interference.py",
    )
    args.update(changes)
    return Robot(**args)


ZERO = np.zeros(6)


def test_hand_robot_clearance_is_the_parallel_pair():
    robot = hand_robot()
    res = cable_cable_clearance(robot, ZERO)
    assert res.distance.shape == (1,) and res.pair.shape == (1, 2)
    assert res.distance[0] == pytest.approx(0.03, abs=1e-12)
    assert res.pair[0].tolist() == [6, 7]
    assert brute_clearance(robot, ZERO)[0] == pytest.approx(0.03, abs=1e-9)
    # without cable 8 the crossing pair (1, 2) is the closest, at 0.05 m
    b7 = np.array(robot.b)
    a7 = np.array(robot.a)
    b7[7], a7[7] = [0.0, -0.15, HALF_Z], [0.0, -2.0, 3.0]
    moved = hand_robot(a=a7, b=b7)
    res = cable_cable_clearance(moved, ZERO)
    assert res.distance[0] == pytest.approx(0.05, abs=1e-12)
    assert res.pair[0].tolist() == [0, 1]


def test_hand_robot_interference_free_flips_at_the_clearance():
    robot = hand_robot()
    assert not platform_cable_intersections(robot, ZERO).any()
    assert interference_free(robot, ZERO, 0.029).tolist() == [True]
    assert interference_free(robot, ZERO, 0.031).tolist() == [False]
    # default clearance: the cable diameter, 1 mm
    assert interference_free(robot, ZERO).tolist() == [True]
    thick = replace(robot, cable=CableProperties(diameter=0.04))
    assert interference_free(thick, ZERO).tolist() == [False]


def test_platform_box_closed_cases():
    """Anchors on the top face; the corner anchors (cables 3..6) sit on the box's vertical
    edges too, so their cables, which head outwards in x, leave the box at once."""
    robot = hand_robot()
    interior = [0, 1, 6, 7]
    corners = [2, 3, 4, 5]
    cases = {
        # platform above the exit points: cables 1, 2, 7, 8 run down through the box
        "above": np.array([0.0, 0.0, 3.5, 0.0, 0.0, 0.0]),
        # upside down (roll = pi): the anchors face the floor, the cables go up through it
        "flipped": np.array([0.0, 0.0, 1.0, np.pi, 0.0, 0.0]),
    }
    for name, pose in cases.items():
        cuts = platform_cable_intersections(robot, pose)[0]
        assert cuts[interior].all() and not cuts[corners].any(), name
        assert cuts.tolist() == (max_depth(robot, pose) > BOX_TOL).tolist(), name
        assert not interference_free(robot, pose)[0]
    # rolled by pi/2: the top face points to -y; cables 7 and 8 (exit points at y = 2)
    # enter the box 26 mm deep; cables 1 and 2 run nearly along the face (5-7 mm deep,
    # within box_tol); 5 and 6 head to -y, away from the box
    side = np.array([0.0, 0.0, 1.0, np.pi / 2, 0.0, 0.0])
    cuts = platform_cable_intersections(robot, side)[0]
    assert cuts.tolist() == [False] * 6 + [True] * 2
    assert cuts.tolist() == (max_depth(robot, side) > BOX_TOL).tolist()
    assert platform_cable_intersections(robot, side, box_tol=0.0)[0, [0, 1]].all()


def test_box_tol_excludes_anchors_just_inside_the_box():
    base = hand_robot()
    b = np.array(base.b)
    b[:, 2] = HALF_Z - 0.003  # every anchor 3 mm under the top face, like CRAFT's
    robot = hand_robot(b=b)
    assert not platform_cable_intersections(robot, ZERO).any()  # default 1 cm
    assert not platform_cable_intersections(robot, ZERO, box_tol=0.004).any()
    # with no tolerance the first 3 mm of the cables 1, 2, 7, 8 are inside the box; the
    # corner anchors (cables 3..6) lie on the box's vertical edges, at depth 0
    for tol in (0.0, 0.002):
        cuts = platform_cable_intersections(robot, ZERO, box_tol=tol)[0]
        assert cuts.tolist() == [True, True, False, False, False, False, True, True]
        assert cuts.tolist() == (max_depth(robot, ZERO) > tol).tolist()


def test_box_tol_is_checked():
    robot = hand_robot()
    with pytest.raises(InputError, match=r"box_tol: must be smaller .*inradius"):
        platform_cable_intersections(robot, ZERO, box_tol=0.05)
    with pytest.raises(InputError, match="box_tol"):
        interference_free(robot, ZERO, box_tol=-1e-3)
    with pytest.raises(InputError, match="clearance"):
        interference_free(robot, ZERO, clearance=float("nan"))
    with pytest.raises(InputError, match="clearance"):
        interference_free(robot, ZERO, clearance=True)
    with pytest.raises(InputError, match="shared_trim"):
        cable_cable_clearance(robot, ZERO, shared_trim=-0.1)
    with pytest.raises(InputError, match="poses"):
        interference_free(robot, np.zeros((3, 5)))


# ---------------------------------------------------------------------- real robots
def varied_poses(robot, n: int, seed: int) -> np.ndarray:
    """Poses over the whole exit-point box (walls included) with large angles, so that
    cables cross, touch and cut the platform."""
    return random_poses(robot, n, seed, angle=1.2, margin=0.0)


@pytest.mark.parametrize("which", ["craft", "asym"])
def test_clearance_matches_brute_force_on_robots(which, craft):
    robot = craft if which == "craft" else asymmetric_robot()
    x = varied_poses(robot, 12, seed=11)
    res = cable_cable_clearance(robot, x)
    for k in range(x.shape[0]):
        ref, _ = brute_clearance(robot, x[k])
        assert res.distance[k] == pytest.approx(ref, abs=1e-7)
        bb, aa = cable_segments(robot, x[k])
        i, j = res.pair[k]
        assert i < j
        # the reported pair is at the reported distance (ties between pairs allowed)
        assert brute_distance(bb[i], aa[i], bb[j], aa[j]) == pytest.approx(
            res.distance[k], abs=1e-7
        )


def _display_box(robot: Robot) -> Robot:
    """``robot`` with the box of its ``platform.size`` centred on P as its shape (CRAFT's
    anchors lie up to 4.7 mm inside it)."""
    return replace(robot, shape=PlatformShape(kind="box", half_sizes=robot.platform_size / 2))


def _offset_box(robot: Robot) -> Robot:
    """``robot`` with a box shape whose centre is off the platform origin."""
    env = robot.platform_shape
    return replace(
        robot,
        shape=PlatformShape(
            kind="box",
            centre=env.centre + np.array([0.03, -0.02, 0.05]),
            half_sizes=env.half_sizes * 1.1,
        ),
    )


@pytest.mark.parametrize(
    ("which", "tol"),
    [
        # the default shape: the anchors' envelope (anchors on its surface, depth 0)
        ("craft", BOX_TOL),
        ("asym", BOX_TOL),
        # the display box centred on P, with no tolerance: anchors up to 4.7 mm inside
        ("craft_size", 0.0),
        # a box off the platform origin, over the anchors
        ("craft_offset", BOX_TOL),
    ],
)
def test_platform_cuts_match_the_depth_lp(which, tol, craft):
    robot = {
        "craft": craft,
        "asym": asymmetric_robot(),
        "craft_size": _display_box(craft),
        "craft_offset": _offset_box(craft),
    }[which]
    x = varied_poses(robot, 150, seed=5)
    cuts = platform_cable_intersections(robot, x, box_tol=tol)
    assert cuts.shape == (150, robot.m)
    depth = np.array([max_depth(robot, pose) for pose in x])
    clear = np.abs(depth - tol) > 1e-9  # exactly at the tolerance: either answer
    assert clear.sum() == clear.size  # none was that close, so nothing was skipped
    np.testing.assert_array_equal(cuts, depth > tol)
    # both answers occur, so the comparison can fail
    assert 0 < cuts.sum() < cuts.size


def test_interference_free_equals_its_definition(craft):
    """The line-distance shortcut of interference_free gives the exact answer, at
    clearances that split the poses (quantiles of their clearance)."""
    for robot in (craft, asymmetric_robot(), hand_robot()):
        x = varied_poses(robot, 3000, seed=2)
        dist = cable_cable_clearance(robot, x).distance
        cuts = platform_cable_intersections(robot, x).any(axis=1)
        for c in [0.0, robot.cable.diameter, *np.quantile(dist, [0.01, 0.2, 0.5, 0.9])]:
            expected = (dist >= c) & ~cuts
            np.testing.assert_array_equal(interference_free(robot, x, c), expected)
        assert (
            interference_free(robot, x).tolist()
            == ((dist >= robot.cable.diameter) & ~cuts).tolist()
        )


def test_parallel_cables_go_to_the_exact_distance():
    """Cables 7 and 8 of the hand robot are translates of each other by o = (0.03, 0, 0)
    at every translated pose, so exactly parallel (their line-distance bound is 0/0),
    at the distance |o x u| with u their direction."""
    robot = hand_robot()
    x = np.zeros((5, 6))
    x[:, :3] = [[0, 0, 0], [0.3, 0.1, 0.2], [-0.5, 0.4, 1.0], [0.2, -0.3, 1.5], [1, 1, 0.5]]
    d = robot.a[6] - (x[:, :3] + robot.b[6])
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    expected = np.linalg.norm(np.cross([0.03, 0.0, 0.0], u), axis=1)
    res = cable_cable_clearance(robot, x)
    np.testing.assert_allclose(res.distance, expected, rtol=0, atol=1e-13)
    assert (res.pair == [6, 7]).all()
    for k in range(x.shape[0]):
        assert interference_free(robot, x[k], expected[k] * (1 - 1e-6))[0]
        assert not interference_free(robot, x[k], expected[k] * (1 + 1e-6))[0]


def test_craft_home_pose_is_interference_free(craft):
    home = np.array([1.87, 2.13, 1.0, 0.0, 0.0, 0.0])  # the frame's centre, z = 1 m
    assert interference_free(craft, home).tolist() == [True]
    assert not platform_cable_intersections(craft, home).any()
    ref, _ = brute_clearance(craft, home)
    assert cable_cable_clearance(craft, home).distance[0] == pytest.approx(ref, abs=1e-9)
    assert ref > 0.1


def test_chunking_gives_the_same_answers(craft, monkeypatch):
    x = varied_poses(craft, 500, seed=9)
    full = cable_cable_clearance(craft, x)
    cuts = platform_cable_intersections(craft, x)
    c = float(np.quantile(full.distance, 0.3))
    free = interference_free(craft, x, c)
    # 5 pose-pairs per block: one pose per chunk and six blocks of pairs per pose
    monkeypatch.setattr(interference, "PAIR_BUDGET", 5)
    small = cable_cable_clearance(craft, x)
    np.testing.assert_array_equal(small.distance, full.distance)
    np.testing.assert_array_equal(small.pair, full.pair)
    np.testing.assert_array_equal(platform_cable_intersections(craft, x), cuts)
    np.testing.assert_array_equal(interference_free(craft, x, c), free)


def test_memory_stays_bounded_for_many_poses(craft):
    n = 200_000
    x = np.tile(np.array([1.87, 2.13, 1.0, 0.0, 0.0, 0.0]), (n, 1))
    x[:, 0] += np.linspace(-1.0, 1.0, n)
    tracemalloc.start()
    try:
        out = interference_free(craft, x)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert out.shape == (n,)
    # the input copy (9.6 MB) plus the chunks' temporaries; all pairs of all poses at
    # once would be 200,000 x 28 pairs x 8 bytes = 45 MB per temporary
    assert peak < 25e6


# ---------------------------------------------------------------------- shared end points
def test_shared_anchor_pairs_are_trimmed():
    base = hand_robot()
    b = np.array(base.b)
    a = np.array(base.a)
    # cables 3 and 4 share the anchor (0.2, 0.2, z) and leave it at a wide angle
    b[3] = b[2]
    robot = hand_robot(a=a, b=b)
    x = ZERO
    bb, aa = cable_segments(robot, x)
    res = cable_cable_clearance(robot, x, shared_trim=0.0)
    assert res.distance[0] == 0.0 and res.pair[0].tolist() == [2, 3]
    assert not interference_free(robot, x, shared_trim=0.0)[0]
    # trimmed by 5 cm from the shared anchor: the distance of the remaining segments
    u2 = (aa[2] - bb[2]) / np.linalg.norm(aa[2] - bb[2])
    u3 = (aa[3] - bb[3]) / np.linalg.norm(aa[3] - bb[3])
    ref = brute_distance(bb[2] + SHARED_TRIM * u2, aa[2], bb[3] + SHARED_TRIM * u3, aa[3])
    assert ref > 0.03  # wide angle: farther than the parallel pair (7, 8)
    assert interference_free(robot, x).tolist() == [True]
    # without cable 8 the parallel pair is gone: the closest pair over all, by brute force
    robot7 = hand_robot(a=a[:7], b=b[:7])
    got = cable_cable_clearance(robot7, x)
    want, pair = brute_clearance(robot7, x, trim=SHARED_TRIM)
    assert got.distance[0] == pytest.approx(want, abs=1e-9)
    assert got.pair[0].tolist() == list(pair)
    assert want <= ref


def test_shared_anchor_cable_along_another_is_caught():
    base = hand_robot()
    b = np.array(base.b)
    a = np.array(base.a)
    # cable 4 shares cable 3's anchor and its exit point lies on cable 3: it runs along it
    b[3] = b[2]
    a[3] = b[2] + 0.6 * (a[2] - b[2])
    robot = hand_robot(a=a, b=b)
    res = cable_cable_clearance(robot, ZERO)
    assert res.distance[0] == pytest.approx(0.0, abs=1e-12)
    assert res.pair[0].tolist() == [2, 3]
    assert not interference_free(robot, ZERO)[0]


def shared_exit_robot() -> Robot:
    """Cables 1 and 2 leave from the same exit point (a RoboCrane-like pair)."""
    a = np.array(hand_robot().a)
    a[1] = a[0]
    return hand_robot(a=a)


def test_shared_exit_point_pairs_are_trimmed():
    robot = shared_exit_robot()
    bb, aa = cable_segments(robot, ZERO)
    # untrimmed, the two cables meet at the exit point
    assert cable_cable_clearance(robot, ZERO, shared_trim=0.0).distance[0] == 0.0
    u0 = (aa[0] - bb[0]) / np.linalg.norm(aa[0] - bb[0])
    u1 = (aa[1] - bb[1]) / np.linalg.norm(aa[1] - bb[1])
    for trim in (SHARED_TRIM, 0.2):
        ref = brute_distance(bb[0], aa[0] - trim * u0, bb[1], aa[1] - trim * u1)
        got = cable_cable_clearance(robot, ZERO, shared_trim=trim)
        # the parallel pair (7, 8) is 0.03 m apart; the trimmed shared pair is closer
        assert ref < 0.03
        assert got.distance[0] == pytest.approx(ref, abs=1e-9)
        assert got.pair[0].tolist() == [0, 1]
        assert brute_clearance(robot, ZERO, trim=trim)[0] == pytest.approx(ref, abs=1e-12)
        assert interference_free(robot, ZERO, ref * 0.999, shared_trim=trim)[0]
        assert not interference_free(robot, ZERO, ref * 1.001, shared_trim=trim)[0]


def test_interference_imports_stay_low():
    """interference is geometry: numpy and the robot's points, nothing above the model."""
    tree = ast.parse(Path(interference.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add("." * node.level + (node.module or ""))
    assert imported == {
        "__future__",
        "dataclasses",
        "functools",
        "numpy",
        ".errors",
        ".model",
        ".robot",
    }
