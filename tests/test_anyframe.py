"""Workspaces for any real frame (issue 11): huge tension bounds, released cables with
t_min > 0, load sets, orientation sets, 6-cable robots, results that carry the robot.

Every reference is independent of cdpr_ws's kernels: W and the gravity wrench are
rebuilt with numpy (tests/test_workspace.py's ``_statics``) and scipy HiGHS solves the
per-pose LPs.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr_ws.feasibility import classify_poses
from cdpr_ws.workspace import Grid, compute_workspace

from .conftest import asymmetric_robot
from .test_workspace import MARGIN_TOL, _block_lp, _grid_sample, _released, _statics

CAP = 1e3
"""[N] Cap on the margin in the lower-bounds-only LP (a t_max too large to ever bind)."""


def _lower_only_margin(W: np.ndarray, w: np.ndarray, lo: np.ndarray, cap: float = CAP):
    """Per pose: max t <= cap s.t. W tau = -w, tau >= lo + t (no upper bound); -inf when
    infeasible. One scipy HiGHS LP per pose."""
    n, _, m = W.shape
    out = np.empty(n)
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    a_ub = np.hstack([-np.eye(m), np.ones((m, 1))])
    for p in range(n):
        res = linprog(
            cost,
            A_ub=a_ub,
            b_ub=-lo,
            A_eq=np.hstack([W[p], np.zeros((6, 1))]),
            b_eq=-w[p],
            bounds=[(None, None)] * m + [(None, cap)],
            method="highs",
        )
        assert res.status in (0, 2), res.message
        out[p] = -res.fun if res.status == 0 else -np.inf
    return out


@pytest.mark.parametrize("t_max", [1e20, 1e300])
@pytest.mark.parametrize("which", ["craft", "asym"])
def test_huge_t_max_keeps_the_closed_forms_exact(which: str, t_max: float, craft) -> None:
    """t_max = 1e20 or 1e300 N never binds: the margins must equal the LP with lower
    bounds only (where that LP's margin is below the cap), and the SFW must be the LP's,
    not every pose (the box reaches 1 m beyond the exit points, where cables cannot hold
    the platform)."""
    base = craft if which == "craft" else asymmetric_robot()
    robot = base.with_bounds(t_max=t_max)
    a = robot.a
    box = (a[:, 0].min() - 1, a[:, 0].max() + 1, a[:, 1].min() - 1, a[:, 1].max() + 1, 0.1, 2.5)
    poses = _grid_sample(Grid.from_box(box, 0.1), 300, seed=5)
    W, w = _statics(robot, poses)
    ref = _lower_only_margin(W, w, robot.t_min)
    ours = classify_poses(robot, poses, method="polygon")
    clear = np.abs(ref) > MARGIN_TOL
    np.testing.assert_array_equal(ours.sfw[clear], ref[clear] > 0)
    assert 0 < np.count_nonzero(ours.sfw) < len(poses) - 20
    below = ref < CAP - 1.0
    assert np.count_nonzero(below & (ref > -np.inf)) > 50
    finite = below & np.isfinite(ref)
    np.testing.assert_allclose(ours.margin_sfw[finite], ref[finite], rtol=1e-9, atol=1e-7)
    assert np.all(ours.margin_sfw[~below] > CAP - 1.0)


# ------------------------------------------------------------------ released cable, t_min > 0
def test_rsfw_is_inside_the_sfw_with_positive_t_min() -> None:
    """The asymmetric robot (t_min up to 2 N) has poses where the released polygon alone
    is non-empty outside the SFW; RSFW_k must exclude them, so fractions stay <= 1 and
    the release histogram sums to the SFW count."""
    robot = asymmetric_robot()
    grid = Grid.from_box((0.6, 4.6, 0.4, 4.0, 0.2, 2.6), 0.2, (0.05, -0.08, 0.1))
    poses = grid.poses()
    n, m = poses.shape[0], robot.m
    W, w = _statics(robot, poses)
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    sfw = _block_lp(W, w, *full)
    ours = classify_poses(robot, poses)
    outside = 0
    for k in range(m):
        released = _block_lp(W, w, *_released(robot, n, k))
        outside += int(np.count_nonzero((released > MARGIN_TOL) & (sfw < -MARGIN_TOL)))
        want = np.minimum(released, sfw)
        clear = np.abs(want) > MARGIN_TOL
        np.testing.assert_array_equal(ours.rsfw[clear, k], want[clear] > 0)
        assert not np.any(ours.rsfw[:, k] & ~ours.sfw)
    assert outside > 0  # the robot shows the difference
    res = compute_workspace(robot, grid, workers=1)
    assert max(res.fraction(f"rsfw_{k}") for k in range(1, m + 1)) <= 1.0
    hist = res.releasable_histogram()
    assert hist.sum() == res.count("sfw")
    assert hist[0] == res.count("sfw") - np.count_nonzero(res.releasable[res.mask("sfw")])
