"""Capacity margin (cdpr_ws.capacity) against independent LPs, closed cases and invariants.

The reference is scipy HiGHS on W and w_g rebuilt with numpy (independently of the
CasADi model), in the same scaled wrench space [f; m / L]:

* the ray LP ``max t s.t. S W tau = -S w + t d, t_min <= tau <= t_max``: how far the
  applied wrench can be pushed along the unit direction d before leaving the available
  wrench set Z. A ball of radius ``margin`` inside Z means every ray reaches at least
  ``margin``, and along the limiting facet's outward normal exactly ``margin``;
* the slack LP ``max s s.t. W tau = -w, t_min + s <= tau <= t_max - s``: positive iff
  some tensions are strictly inside their bounds, i.e. -w is in the interior of Z.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws.capacity import (
    CapacityResult,
    capacity_decomposed,
    capacity_margin,
    default_length_scale,
    margin_distribution,
    zonotope_margin,
)
from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.model import get_model
from cdpr_ws.robot import Robot

from .conftest import asymmetric_robot, random_poses
from .test_workspace import _statics  # the independent numpy W and w_g

N_DIRECTIONS = 24
"""Random unit directions per pose for the ray-LP bound."""

LP_TOL = 1e-7
"""[N] absolute tolerance added to LP comparisons (HiGHS works to about 1e-9)."""


# ------------------------------------------------------------------ references
def _scaling(length: float) -> np.ndarray:
    return np.array([1, 1, 1, 1 / length, 1 / length, 1 / length])


def _ray_lp(ws: np.ndarray, p: np.ndarray, d: np.ndarray, lo, hi) -> float:
    """max t s.t. ws tau - t d = p, lo <= tau <= hi; -inf when the line misses Z."""
    m = ws.shape[1]
    cap = 10.0 * float(np.sum(np.linalg.norm(ws, axis=0) * np.maximum(np.abs(lo), hi)))
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    a_eq = np.hstack([ws, -d[:, None]])
    bounds = [(float(a), float(b)) for a, b in zip(lo, hi, strict=True)] + [(-cap, cap)]
    res = linprog(cost, A_eq=a_eq, b_eq=p, bounds=bounds, method="highs")
    if res.status == 2:
        return -np.inf
    assert res.status == 0, res.message
    return -float(res.fun)


def _slack_lp(W: np.ndarray, w: np.ndarray, lo, hi) -> float:
    """max s s.t. W tau = -w, lo + s <= tau <= hi - s (s <= max width); -inf if infeasible."""
    m = W.shape[1]
    eye = np.eye(m)
    ones = np.ones((m, 1))
    a_ub = np.block([[eye, ones], [-eye, ones]])
    b_ub = np.concatenate([hi, -lo])
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    bounds = [(None, None)] * m + [(None, float(np.max(hi - lo)) + 1.0)]
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=np.hstack([W, np.zeros((6, 1))]),
        b_eq=-w,
        bounds=bounds,
        method="highs",
    )
    if res.status == 2:
        return -np.inf
    assert res.status == 0, res.message
    return -float(res.fun)


def fully_constrained_robot() -> Robot:
    """8 cables, 4 exit points high and 4 low on a 4 x 4 x 3 m frame, crossed anchors."""
    top = [[0.0, 0.0, 3.0], [4.0, 0.0, 3.0], [4.0, 4.0, 3.0], [0.0, 4.0, 3.0]]
    low = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 4.0, 0.0], [0.0, 4.0, 0.0]]
    sq = [[-0.15, -0.15], [0.15, -0.15], [0.15, 0.15], [-0.15, 0.15]]
    b_top = [[*sq[(i + 1) % 4], 0.1] for i in range(4)]  # each cable to the next corner
    b_low = [[*sq[(i + 3) % 4], -0.1] for i in range(4)]
    return Robot(
        name="fc8",
        a=top + low,
        b=b_top + b_low,
        mass=5.0,
        com=[0.0, 0.0, 0.0],
        t_min=5.0,
        t_max=150.0,
        source="tests/test_capacity.py",
    )


def _fc_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform([0.8, 0.8, 0.6], [3.2, 3.2, 2.4], size=(n, 3))
    return np.hstack([p, rng.uniform(-0.35, 0.35, size=(n, 3))])


def _robot_and_poses(which: str, craft: Robot, n: int, seed: int) -> tuple[Robot, np.ndarray]:
    if which == "craft":
        return craft, random_poses(craft, n, seed, angle=0.2)
    if which == "asym":
        robot = asymmetric_robot()
        return robot, random_poses(robot, n, seed, angle=0.1, margin=1.5)
    return fully_constrained_robot(), _fc_poses(n, seed)


# ------------------------------------------------------------------ against LPs
@pytest.mark.parametrize("which", ["craft", "asym", "fc8"])
def test_margin_against_ray_and_slack_lps(which: str, craft: Robot) -> None:
    robot, poses = _robot_and_poses(which, craft, 40, seed=11)
    res = capacity_margin(robot, poses, codegen=False)
    assert isinstance(res, CapacityResult) and len(res) == 40 and res.method == "nullspace"
    length = default_length_scale(robot)
    assert res.length_scale == length
    W, w = _statics(robot, poses)
    np.testing.assert_allclose(res.w, w, atol=1e-10)
    ws = W * _scaling(length)[None, :, None]
    p = -w * _scaling(length)
    lo, hi = robot.t_min, robot.t_max
    rng = np.random.default_rng(5)
    inside = outside = 0
    for q in range(len(poses)):
        margin = res.margin[q]
        slack = _slack_lp(W[q], w[q], lo, hi)
        # (c) the sign: interior of Z <=> tensions strictly inside the bounds
        if abs(slack) > 1e-6 and abs(margin) > 1e-6:
            assert (margin > 0) == (slack > 0), (q, margin, slack)
        normal = res.normal[q]
        np.testing.assert_allclose(np.linalg.norm(normal), 1.0, rtol=1e-12)
        along = _ray_lp(ws[q], p[q], normal, lo, hi)
        if margin > 1e-6:
            inside += 1
            # (b) along the limiting facet's outward normal the ray stops at the margin
            np.testing.assert_allclose(along, margin, rtol=1e-6, atol=LP_TOL)
            # (a) no direction leaves Z sooner than the margin (a ball fits inside)
            d = rng.normal(size=(N_DIRECTIONS, 6))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            rays = [_ray_lp(ws[q], p[q], dd, lo, hi) for dd in d]
            assert margin <= min(rays) + LP_TOL, (q, margin, min(rays))
        elif margin < -1e-6:
            outside += 1
            # Z lies behind the violated facet: nothing along its normal beyond it
            assert along <= margin + LP_TOL
    assert inside >= 5 and outside >= 3, (inside, outside)


def test_limiting_facet_and_bounds_are_consistent(asym: Robot) -> None:
    """On the limiting facet the non-spanning cables sit at the reported bounds."""
    poses = random_poses(asym, 60, 3, angle=0.1)
    res = capacity_margin(asym, poses, codegen=False)
    W, w = _statics(asym, poses)
    length = res.length_scale
    ws = W * _scaling(length)[None, :, None]
    for q in range(len(poses)):
        facet = res.facet[q]
        assert sorted(set(facet.tolist())) == facet.tolist() and len(facet) == 5
        assert res.facet_cables(q) == [int(k) + 1 for k in facet]
        # the facet's normal is orthogonal to its 5 spanning columns
        np.testing.assert_allclose(res.normal[q] @ ws[q][:, facet], 0.0, atol=1e-9)
        assert np.all(res.bound[q][facet] == 0)
        others = np.setdiff1d(np.arange(asym.m), facet)
        assert np.all(np.abs(res.bound[q][others]) == 1)
        # the tensions at the reported bounds reach the facet's offset: the support
        # value of Z along the normal minus the normal's component of -w is the margin
        tau = np.where(res.bound[q] > 0, asym.t_max, asym.t_min)
        y = res.normal[q] @ ws[q]
        support = float(y[others] @ tau[others]) + float(
            np.maximum(y[facet] * asym.t_min[facet], y[facet] * asym.t_max[facet]).sum()
        )
        offset = support - float(res.normal[q] @ (-w[q] * _scaling(length)))
        np.testing.assert_allclose(offset, res.margin[q], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("which", ["craft", "asym", "fc8"])
def test_nullspace_and_direct_paths_agree(which: str, craft: Robot) -> None:
    robot, poses = _robot_and_poses(which, craft, 300, seed=2)
    fast = capacity_margin(robot, poses, codegen=False)
    slow = capacity_margin(robot, poses, method="direct", codegen=False)
    assert fast.method == "nullspace" and slow.method == "direct" and slow.direct.all()
    scale = np.abs(robot.t_max).max()
    np.testing.assert_allclose(fast.margin, slow.margin, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.normal, slow.normal, atol=1e-8)
    np.testing.assert_array_equal(fast.bound, slow.bound)


def test_a_given_decomposition_gives_the_same_margins(asym: Robot) -> None:
    poses = random_poses(asym, 50, 9, angle=0.1)
    ref = capacity_margin(asym, poses, length_scale=0.4, codegen=False)
    W, w, tau_p, nb, _ = get_model(asym).tda(poses)
    ok = np.ones(50, dtype=bool)
    ok[::7] = False  # declared rank-deficient: those poses take the direct path
    res = capacity_decomposed(W, w, tau_p, nb, ok, asym.t_min, asym.t_max, length_scale=0.4)
    assert res.method == "mixed"
    np.testing.assert_array_equal(res.direct, ~ok)
    np.testing.assert_allclose(res.margin, ref.margin, atol=1e-9)
    np.testing.assert_array_equal(res.bound, ref.bound)
    with pytest.raises(InputError, match="tau_p"):
        capacity_decomposed(W, w, tau_p[:, :7], nb, ok, asym.t_min, asym.t_max, length_scale=0.4)


def test_sign_agrees_with_the_sfw_classification(craft: Robot) -> None:
    poses = random_poses(craft, 2000, 8, angle=0.3)
    res = capacity_margin(craft, poses, codegen=False)
    feas = classify_poses(craft, poses, release_map=False, codegen=False)
    clear = (np.abs(res.margin) > 1e-6) & (np.abs(feas.margin_sfw) > 1e-6)
    assert clear.sum() > 1900
    assert 100 < np.count_nonzero(res.margin[clear] > 0) < clear.sum() - 100
    np.testing.assert_array_equal(res.margin[clear] > 0, feas.margin_sfw[clear] > 0)


def test_seven_cables_take_the_direct_path(craft: Robot) -> None:
    seven = Robot(name="craft7", a=craft.a[:7], b=craft.b[:7], mass=craft.mass, t_min=0, t_max=80)
    poses = random_poses(seven, 12, 4, angle=0.05)
    res = capacity_margin(seven, poses, length_scale=0.5, codegen=False)
    assert res.method == "direct" and res.length_scale == 0.5
    W, w = _statics(seven, poses)
    ws = W * _scaling(0.5)[None, :, None]
    for q in range(len(poses)):
        along = _ray_lp(ws[q], -w[q] * _scaling(0.5), res.normal[q], seven.t_min, seven.t_max)
        if res.margin[q] > 1e-6:
            np.testing.assert_allclose(along, res.margin[q], rtol=1e-6, atol=LP_TOL)
        else:
            assert along <= res.margin[q] + LP_TOL
    with pytest.raises(InputError, match="nullspace"):
        capacity_margin(seven, poses, method="nullspace", codegen=False)


# ------------------------------------------------------------------ closed cases
def _box_zonotope() -> np.ndarray:
    """W = [I_6 | e_1 | e_2]: with tau in [0, 2], Z = [0,4]^2 x [0,2]^4 (parallel
    columns and zero null-space rows: many degenerate combinations)."""
    W = np.zeros((6, 8))
    W[:, :6] = np.eye(6)
    W[0, 6] = W[1, 7] = 1.0
    return W


@pytest.mark.parametrize("method", ["auto", "nullspace", "direct"])
@pytest.mark.parametrize(
    ("point", "length", "expected", "axis"),
    [
        # distances to the faces of [0,4]^2 x [0,2]^4 by hand; x5 = 0.5 is the closest
        ([1.0, 2.0, 1.0, 1.0, 0.5, 1.0], 1.0, 0.5, -5),
        # L = 2 halves the moment coordinates: Z = [0,4]^2 x [0,2] x [0,1]^3, the
        # point (1, 2, 1, 0.5, 0.25, 0.5): the x5 face at 0.25
        ([1.0, 2.0, 1.0, 1.0, 0.5, 1.0], 2.0, 0.25, -5),
        # x1 = 3.7 of [0, 4]: 0.3 from the upper face
        ([3.7, 2.0, 1.0, 1.0, 1.0, 1.0], 1.0, 0.3, 1),
        # outside: x5 = -0.3, 0.3 beyond the face x5 = 0
        ([1.0, 2.0, 1.0, 1.0, -0.3, 1.0], 1.0, -0.3, -5),
    ],
)
def test_box_zonotope_closed_form(method, point, length, expected, axis) -> None:
    W = _box_zonotope()
    res = zonotope_margin(
        W, -np.array(point), np.zeros(8), 2 * np.ones(8), length_scale=length, method=method
    )
    np.testing.assert_allclose(res.margin, [expected], atol=1e-12)
    normal = np.zeros(6)
    normal[abs(axis) - 1] = np.sign(axis)
    np.testing.assert_allclose(res.normal[0], normal, atol=1e-12)
    # the cable along that axis sits at the bound the facet is made of
    assert res.bound[0][abs(axis) - 1] == (1 if axis > 0 else -1)


def test_rank_deficient_w_gives_a_flat_zonotope() -> None:
    """Columns with no z-moment: Z lies in the hyperplane w6 = 0 and has no interior."""
    rng = np.random.default_rng(1)
    W = rng.normal(size=(6, 8))
    W[5] = 0.0
    lo, hi = np.zeros(8), np.full(8, 10.0)
    tau = np.full(8, 5.0)  # an interior point of the box, mapped into Z's relative interior
    inside = -(W @ tau)
    res = zonotope_margin(W, inside, lo, hi)
    assert res.method == "direct"  # no rank-6 null space
    np.testing.assert_allclose(res.margin, [0.0], atol=1e-9)
    off = inside.copy()
    off[5] = -0.7  # 0.7 off the hyperplane, right above the relative interior
    res = zonotope_margin(W, off, lo, hi)
    np.testing.assert_allclose(res.margin, [-0.7], atol=1e-9)
    np.testing.assert_allclose(np.abs(res.normal[0]), np.eye(6)[5], atol=1e-9)
    W[4] = 0.0  # rank 4: no 5-cable combination spans a hyperplane
    res = zonotope_margin(W, inside, lo, hi)
    assert np.all(res.facet[0] == -1) and np.all(res.bound[0] == 0)
    # the margin is still minus the distance to Z: ``inside`` projects onto W tau (in Z)
    # along w5, so its distance is |inside[4]|; a point of Z itself is at 0
    np.testing.assert_allclose(res.margin, [-abs(inside[4])], atol=1e-9)
    res = zonotope_margin(W, -(W @ tau), lo, hi)
    np.testing.assert_allclose(res.margin, [0.0], atol=1e-9)


# ------------------------------------------------------------------ invariants
@settings(max_examples=15, deadline=None)
@given(perm=st.permutations(list(range(8))), seed=st.integers(0, 2**16))
def test_margin_is_invariant_to_cable_renumbering(perm: list[int], seed: int) -> None:
    robot = asymmetric_robot()
    poses = random_poses(robot, 40, seed, angle=0.2)
    W, w = _statics(robot, poses)
    base = zonotope_margin(W, w, robot.t_min, robot.t_max, length_scale=0.3)
    other = zonotope_margin(
        W[:, :, perm], w, robot.t_min[perm], robot.t_max[perm], length_scale=0.3
    )
    np.testing.assert_allclose(other.margin, base.margin, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(other.normal, base.normal, atol=1e-7)
    np.testing.assert_array_equal(other.bound, base.bound[:, perm])
    for q in range(len(poses)):  # cable k of the permuted robot is cable perm[k]
        assert sorted(np.asarray(perm)[other.facet[q]].tolist()) == base.facet[q].tolist()


@settings(max_examples=15, deadline=None)
@given(k=st.floats(0.05, 20.0), seed=st.integers(0, 2**16))
def test_scaling_the_bounds_scales_the_margin_without_gravity(k: float, seed: int) -> None:
    robot = fully_constrained_robot()
    poses = _fc_poses(30, seed)
    zero = np.zeros(6)
    base = capacity_margin(robot, poses, w_ext=zero, codegen=False)
    scaled = capacity_margin(
        robot.with_bounds(k * robot.t_min, k * robot.t_max), poses, w_ext=zero, codegen=False
    )
    assert np.all(np.abs(base.margin) > 1e-3)  # a non-trivial check at every pose
    np.testing.assert_allclose(scaled.margin, k * base.margin, rtol=1e-9, atol=1e-9 * k)


def test_external_wrench_per_pose_and_gravity_default(asym: Robot) -> None:
    poses = random_poses(asym, 20, 6, angle=0.1)
    _, w = _statics(asym, poses)
    default = capacity_margin(asym, poses, codegen=False)
    given_w = capacity_margin(asym, poses, w_ext=w, codegen=False)
    np.testing.assert_allclose(given_w.margin, default.margin, atol=1e-9)
    # pushing the applied wrench along the limiting normal by delta shrinks the margin
    # by exactly delta (while the facet stays the nearest)
    delta = 0.25 * np.clip(default.margin, 0.0, None)
    push = default.normal * delta[:, None] / _scaling(default.length_scale)  # unscaled
    pushed = capacity_margin(asym, poses, w_ext=w - push, codegen=False)
    np.testing.assert_allclose(pushed.margin, default.margin - delta, atol=1e-8)


# ------------------------------------------------------------------ distribution, errors
def test_margin_distribution_reports_n_and_quartiles() -> None:
    margin = np.array([5.0, 1.0, 4.0, -np.inf, 2.0, 3.0, -7.0])
    mask = np.array([True, True, True, True, True, True, False])
    out = margin_distribution(margin, mask)
    assert out["n"] == 5 and out["excluded"] == 1
    assert (out["min"], out["q1"], out["median"], out["q3"], out["max"]) == (1, 2, 3, 4, 5)
    assert out["mean"] == 3.0
    empty = margin_distribution(margin, np.zeros(7, dtype=bool))
    assert empty["n"] == 0 and math.isnan(empty["median"])
    with pytest.raises(InputError, match="mask"):
        margin_distribution(margin, np.ones(3, dtype=bool))


def test_default_length_scale_is_the_platform_radius(craft: Robot) -> None:
    radius = max(math.sqrt(sum(c * c for c in b)) for b in craft.b.tolist())
    assert default_length_scale(craft) == pytest.approx(radius, rel=1e-15)


def test_bad_inputs_raise(craft: Robot) -> None:
    pose = np.array([2.0, 2.0, 1.0, 0.0, 0.0, 0.0])
    for bad in (0.0, -1.0, float("nan"), "long"):
        with pytest.raises(InputError, match="length_scale"):
            capacity_margin(craft, pose, length_scale=bad, codegen=False)
    with pytest.raises(InputError, match="w_ext"):
        capacity_margin(craft, pose, w_ext=np.zeros(5), codegen=False)
    with pytest.raises(UnknownNameError, match="nullspace"):
        capacity_margin(craft, pose, method="simplex", codegen=False)
    with pytest.raises(InputError, match="poses"):
        capacity_margin(craft, np.zeros(5), codegen=False)
    with pytest.raises(InputError, match="W"):
        zonotope_margin(np.zeros((5, 8)), np.zeros(6), np.zeros(8), np.ones(8))
    with pytest.raises(InputError, match="t_min"):
        zonotope_margin(np.ones((6, 8)), np.zeros(6), np.ones(8), np.zeros(8))
