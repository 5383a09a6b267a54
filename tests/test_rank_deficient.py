"""Robots whose wrench matrix is rank-deficient at every pose (docs/workspace.md#rank).

Two designs: six cables to one point (every b_i = 0: W has rank 3, the moment rows are
zero) and eight cables from exit points on one line (every cable wrench meets that line:
rank 5). Every classification is checked against scipy's LP on W built here with numpy
from its definition (docs/conventions.md), not from the model: the SFW and RSFW_k
margins, the pinv set, the capacity kind and the tension distribution.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr_ws.capacity import capacity_margin
from cdpr_ws.errors import CdprWarning
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions
from cdpr_ws.workspace import Grid, compute_workspace


def _point_robot() -> Robot:
    """The issue's case: 6 cables to one point, exit points at z = 3 m around a 4 x 4 m
    square, 5 kg, 0..100 N."""
    a = [[-2, -2, 3], [2, -2, 3], [2, 2, 3], [-2, 2, 3], [0, -2, 3], [0, 2, 3]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CdprWarning)
        return Robot(name="point6", a=a, b=np.zeros((6, 3)), mass=5.0, t_min=0.0, t_max=100.0)


def _line_robot() -> Robot:
    """8 cables from exit points on the line y = 0, z = 3 m to a small box platform."""
    a = [[x, 0.0, 3.0] for x in (-2.0, -1.5, -1.0, -0.5, 0.5, 1.0, 1.5, 2.0)]
    b = [
        [-0.1, -0.1, 0.05],
        [0.1, -0.1, 0.05],
        [0.1, 0.1, 0.05],
        [-0.1, 0.1, 0.05],
        [-0.1, -0.1, -0.05],
        [0.1, -0.1, -0.05],
        [0.1, 0.1, -0.05],
        [-0.1, 0.1, -0.05],
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CdprWarning)
        return Robot(name="line8", a=a, b=b, mass=3.0, t_min=1.0, t_max=60.0)


def _statics(robot: Robot, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W (6, m) and the gravity wrench w (6,) at a level pose p (3,), from the definition."""
    rel = robot.a - (p + robot.b)
    u = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    W = np.vstack([u.T, np.cross(robot.b, u).T])
    f = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    return W, np.concatenate([f, np.cross(robot.com, f)])


def _lp(W, w, lo, hi, shrink) -> float:
    """max t: W tau = -w, lo + shrink t <= tau <= hi - shrink t (-inf if infeasible)."""
    m = W.shape[1]
    res = linprog(
        np.r_[np.zeros(m), -1.0],
        A_ub=np.block([[np.eye(m), shrink[:, None]], [-np.eye(m), shrink[:, None]]]),
        b_ub=np.r_[hi, -lo],
        A_eq=np.hstack([W, np.zeros((6, 1))]),
        b_eq=-w,
        bounds=[(None, None)] * m + [(None, float(hi.max()))],
        method="highs",
    )
    return -res.fun if res.status == 0 else -np.inf


def _lp_sfw(robot, W, w) -> float:
    return _lp(W, w, robot.t_min, robot.t_max, np.ones(robot.m))


def _lp_rsfw(robot, W, w, k) -> float:
    lo, hi, s = robot.t_min.copy(), robot.t_max.copy(), np.ones(robot.m)
    lo[k] = hi[k] = s[k] = 0.0
    return min(_lp(W, w, lo, hi, s), _lp_sfw(robot, W, w))


def _agree(code: float, ref: float, atol: float = 1e-6) -> bool:
    """Same margin to ``atol`` [N], or both infeasible."""
    return bool(code == ref or abs(code - ref) <= atol or (code < -1e-9 and ref < -1e-9))


def test_point_platform_sfw_pinv_and_tensions_match_an_lp():
    robot = _point_robot()
    g = np.mgrid[-2:2.01:1.0, -2:2.01:1.0, 0:2.01:1.0].reshape(3, -1).T
    poses = np.hstack([g, np.zeros_like(g)])
    res = classify_poses(robot, poses)
    assert res.lp.all()  # every pose is rank-deficient: none through a closed form
    assert not np.isnan(res.margin_sfw).any()
    tens = solve_tensions(robot, poses)
    refs = []
    for p in range(len(poses)):
        W, w = _statics(robot, g[p])
        ref = _lp_sfw(robot, W, w)
        refs.append(ref)
        assert _agree(res.margin_sfw[p], ref), (g[p], res.margin_sfw[p], ref)
        # pinv: the least-norm tensions -W^+ w, where they balance w and keep the bounds
        tau = -np.linalg.pinv(W) @ w
        ok = np.allclose(W @ tau, -w, atol=1e-9) and np.all((tau >= -1e-9) & (tau <= 100 + 1e-9))
        assert res.pinv[p] == ok, g[p]
        # tensions: found exactly where the LP is feasible, and then in equilibrium
        assert tens.found[p] == (ref >= -1e-9), g[p]
        if tens.found[p]:
            assert np.abs(W @ tens.tau[p] + w).max() < 1e-8
            assert np.all(tens.tau[p] >= -1e-7) and np.all(tens.tau[p] <= 100 + 1e-7)
    refs = np.array(refs)
    assert (refs > 1.0).sum() >= 10 and res.pinv.sum() >= 5  # the test reaches both sets


def test_point_platform_poses_the_symbolic_path_got_wrong():
    """(-2, -2, 0): W_a is singular there, the symbolic decomposition gave NaN with a zero
    error estimate. The LP holds the platform on cable 1 alone (49.05 N)."""
    robot = _point_robot()
    pose = np.array([[-2.0, -2.0, 0.0, 0, 0, 0]])
    res = classify_poses(robot, pose)
    W, w = _statics(robot, pose[0, :3])
    np.testing.assert_allclose(res.margin_sfw, [_lp_sfw(robot, W, w)], atol=1e-6)
    tens = solve_tensions(robot, pose)
    assert tens.found[0] and np.isfinite(tens.residual[0]) and tens.residual[0] < 1e-8


def test_collinear_exit_points_every_kind_matches_an_lp():
    robot = _line_robot()
    assert "rank 5" in robot.rank_deficiency()
    grid = Grid.from_box([-1.0, 1.0, -0.5, 0.5, 1.0, 2.0], 0.5)
    ws = compute_workspace(robot, grid, ["all", "capacity"], workers=1)
    pts = grid.positions()
    margins = {k: v.reshape(-1).astype(float) for k, v in ws.margins.items()}
    masks = {k: v.reshape(-1) for k, v in ws.masks.items()}
    near = 1e-4  # the workspace keeps float32 margins
    sfw_ref = np.empty(len(pts))
    for p in range(len(pts)):
        W, w = _statics(robot, pts[p])
        assert np.linalg.matrix_rank(W, tol=1e-9) == 5
        sfw_ref[p] = _lp_sfw(robot, W, w)
        assert _agree(margins["sfw"][p], sfw_ref[p], near), pts[p]
        for k in range(robot.m):
            ref = _lp_rsfw(robot, W, w, k)
            assert _agree(margins[f"rsfw_{k + 1}"][p], ref, near), (pts[p], k)
        tau = -np.linalg.pinv(W) @ w
        ok = np.allclose(W @ tau, -w, atol=1e-9) and np.all((tau >= 1 - 1e-9) & (tau <= 60 + 1e-9))
        assert masks["pinv"][p] == ok
    feasible = sfw_ref >= -1e-9
    # only the vertical plane of the line holds the platform: its moment about the line
    assert feasible.sum() >= 3 and np.all(np.abs(pts[feasible, 1]) < 1e-9)
    np.testing.assert_array_equal(masks["sfw"], feasible)
    # Z has no interior: the capacity margin is 0 on the SFW and negative off it
    assert np.all(np.abs(margins["capacity"][feasible]) < 1e-6)
    assert np.all(margins["capacity"][~feasible] < -1e-6)
    np.testing.assert_array_equal(masks["capacity"], feasible)


def test_capacity_of_a_flat_zonotope_is_minus_its_distance():
    """Off the line's vertical plane the moment about the line cannot be balanced: the
    distance from -w to Z is at least that moment (scaled by 1/L), and the bounded
    least-squares distance is checked by a point of Z that reaches it."""
    robot = _line_robot()
    pose = np.array([[0.2, 0.3, 1.5, 0, 0, 0]])
    W, w = _statics(robot, pose[0, :3])
    res = capacity_margin(robot, pose)
    length = res.length_scale
    scale = np.r_[1, 1, 1, 1 / length, 1 / length, 1 / length]
    # the scaled moment about the line's direction x is out of the range of W
    assert res.margin[0] <= -abs(w[3]) * scale[3] + 1e-9
    # and the margin is attained: a feasible tau gives a point of Z at that distance
    lo, hi = robot.t_min, robot.t_max
    from scipy.optimize import minimize

    sol = minimize(
        lambda t: np.sum((scale * (W @ t + w)) ** 2),
        np.full(robot.m, 10.0),
        bounds=list(zip(lo, hi, strict=True)),
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    assert abs(-np.sqrt(sol.fun) - res.margin[0]) < 1e-4


def test_the_warning_is_one_line_naming_the_robot_and_the_rank(tmp_path):
    from cdpr_ws.cli import main

    robot = _point_robot()
    path = tmp_path / "point6.toml"
    path.write_text(robot.to_toml())
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        assert main(["tensions", "--robot", str(path), "--pose", "0", "0", "1", "0", "0", "0"]) == 0
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1, lines
    assert "robot point6" in lines[0] and "rank 3 < 6" in lines[0]
    assert ".py" not in lines[0] and "return robot_from_dict" not in lines[0]


@pytest.mark.parametrize("method", ["pinv", "qp"])
def test_point_platform_explicit_methods_do_not_crash(method):
    robot = _point_robot()
    res = solve_tensions(robot, [0.5, 0.5, 1.0, 0, 0, 0], method=method)
    assert res.found[0]
