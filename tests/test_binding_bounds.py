"""Tests where the bounds bind (issue 24 section 7): cases the rest of the suite's data
never reaches, each checked against an independent reference (scipy's LP on W built
here with numpy, or the closed form of a release profile).

* m = 6 with an upper tension bound that binds (RoboCrane's own SFW tensions stay
  below 77 N against 1,000-5,000 N);
* partial release with t_min,k > 0 (elsewhere only CRAFT with t_min = 0);
* validation through the API, not only through the file parser.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr_ws.errors import InputError
from cdpr_ws.feasibility import classify_poses, lp_margins, polygon_margins
from cdpr_ws.release import release_trajectory, trapezoid
from cdpr_ws.robot import load_robot
from cdpr_ws.sets import MAX_ORIENTATIONS, LoadSet, OrientationSet


def _statics(robot, p):
    """W (6, m) and the gravity wrench (6,) at a level pose p (3,), from the definition."""
    rel = robot.a - (p + robot.b)
    u = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    f = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    return np.vstack([u.T, np.cross(robot.b, u).T]), np.concatenate([f, np.cross(robot.com, f)])


def _lp_margin(W, w, lo, hi):
    """max t: W tau = -w, lo + t <= tau <= hi - t (-inf if infeasible)."""
    m = W.shape[1]
    res = linprog(
        np.r_[np.zeros(m), -1.0],
        A_ub=np.block([[np.eye(m), np.ones((m, 1))], [-np.eye(m), np.ones((m, 1))]]),
        b_ub=np.r_[hi, -lo],
        A_eq=np.hstack([W, np.zeros((6, 1))]),
        b_eq=-w,
        bounds=[(None, None)] * m + [(None, float(hi.max()))],
        method="highs",
    )
    return -res.fun if res.status == 0 else -np.inf


def test_six_cables_with_a_binding_upper_bound_match_an_lp():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        crane = load_robot("robocrane")
    # 1 kg platform: tensions of a few N; t_max = 6 N binds over part of the SFW
    robot = crane.with_bounds(t_min=0.0, t_max=6.0)
    g = np.mgrid[-1.5:1.51:0.5, -1.0:2.51:0.5, 0.5:2.51:0.5].reshape(3, -1).T
    res = classify_poses(robot, np.hstack([g, np.zeros_like(g)]))
    assert res.method == "unique"  # the m = 6 closed form, not the LP
    upper_bound_cut = 0
    for p in range(len(g)):
        W, w = _statics(robot, g[p])
        ref = _lp_margin(W, w, robot.t_min, robot.t_max)
        assert abs(res.margin_sfw[p] - ref) < 1e-7 or (ref < -1e-9 and res.margin_sfw[p] < -1e-9)
        tau = np.linalg.solve(W, -w)
        if np.all(tau >= 0) and np.any(tau > 6.0):  # infeasible by the upper bound only
            upper_bound_cut += 1
            assert not res.sfw[p]
            assert res.margin_sfw[p] == pytest.approx(6.0 - tau.max(), abs=1e-9)
    # the upper bound decides a fair share of the poses, and the SFW is not empty
    assert upper_bound_cut >= 10 and res.sfw.sum() >= 10


def _min_tau_lp(robot, p, k, lo, hi):
    W, w = _statics(robot, p)
    cost = np.zeros(robot.m)
    cost[k] = 1.0
    res = linprog(cost, A_eq=W, b_eq=-w, bounds=list(zip(lo, hi, strict=True)), method="highs")
    return res.fun if res.status == 0 else np.nan


def test_partial_release_with_a_positive_t_min():
    """CRAFT with t_min = 5 N: the release lowers cable 1's bound from 80 N to t_min,1 =
    5 N, so the exact limit of a linear rise of 0.2 s is 0.2 (80 - min tau_1) / 75 s;
    with t_min = 0 it would be / 80 (the bug the suite could not see)."""
    robot = load_robot("craft").with_bounds(t_min=5.0)
    pose = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])
    lo, hi = robot.t_min, robot.t_max
    ref = _min_tau_lp(robot, pose[:3], 0, lo, hi)
    assert ref > 5.0 + 1.0  # cable 1 cannot go down to its t_min here
    tr = release_trajectory(robot, pose, 1, trapezoid(0.2, 0.1, 0.2), 0.001)
    assert tr.min_tau_k == pytest.approx(ref, abs=1e-7)
    assert not tr.full_release_feasible and not tr.inside_rsfw
    assert tr.release_limit_t == pytest.approx(0.2 * (80.0 - ref) / 75.0, rel=1e-9)
    # the bound follows t_max - s (t_max - t_min): from 80 N down to 5 N, not to 0
    np.testing.assert_allclose(tr.t_max_k, 80.0 - tr.s * 75.0, atol=1e-12)
    feasible = tr.t_max_k >= ref - 1e-9
    np.testing.assert_array_equal(tr.found, feasible)
    first = tr.t[np.nonzero(~feasible)[0][0]]
    assert tr.first_infeasible_t == pytest.approx(first)
    assert tr.t[np.nonzero(~feasible)[0][0] - 1] <= tr.release_limit_t <= first
    # every found sample is in equilibrium within the bounds, t_min = 5 N included
    W, w = _statics(robot, pose[:3])
    f = tr.found
    assert np.abs(tr.tau[f] @ W.T + w).max() < 1e-8
    assert tr.tau[f].min() >= 5.0 - 1e-9
    # partial: the bound stops at min tau_1 and every sample is feasible
    part = release_trajectory(robot, pose, 1, trapezoid(0.2, 0.1, 0.2), 0.001, partial=True)
    assert part.samples_feasible and part.first_infeasible_t is None
    assert part.t_max_k.min() == pytest.approx(ref, abs=1e-7)


def test_partial_release_with_a_positive_t_min_inside_the_release_range():
    """A pose where cable 1 can go down to t_min,1 = 5 N but not to 0: the full release
    (to t_min) is feasible, and it is not in RSFW_1 (tau_1 = 0 needs more)."""
    robot = load_robot("craft").with_bounds(t_min=5.0)
    lo, hi = robot.t_min, robot.t_max
    for p in ([2.5, 3.0, 0.5], [2.0, 2.0, 1.0], [1.8, 2.5, 0.8]):
        pose = np.array([*p, 0.0, 0.0, 0.0])
        ref = _min_tau_lp(robot, pose[:3], 0, lo, hi)
        lo0 = lo.copy()
        lo0[0] = 0.0
        hi0 = hi.copy()
        hi0[0] = 0.0
        at_zero = np.isfinite(_min_tau_lp(robot, pose[:3], 0, lo0, hi0))
        tr = release_trajectory(robot, pose, 1, trapezoid(0.2, 0.1, 0.2), 0.001)
        assert tr.full_release_feasible == (ref <= 5.0 + 1e-9)
        assert tr.inside_rsfw == at_zero
        if tr.full_release_feasible:
            assert tr.release_limit_t is None and tr.found_all


# ------------------------------------------------------------------ validation
def test_margin_functions_reject_t_min_above_t_max():
    rng = np.random.default_rng(0)
    tau_p = rng.normal(size=(3, 8))
    nb = np.linalg.qr(rng.normal(size=(3, 8, 2)))[0]
    lo, hi = np.full(8, 10.0), np.full(8, 80.0)
    lo[3] = 90.0  # cable 4: t_min > t_max
    with pytest.raises(InputError, match="t_min <= t_max"):
        polygon_margins(tau_p, nb, lo, hi)
    W = rng.normal(size=(3, 6, 8))
    with pytest.raises(InputError, match="t_min <= t_max"):
        lp_margins(W, rng.normal(size=(3, 6)), lo, hi)
    with pytest.raises(InputError, match="t_min <= t_max"):
        polygon_margins(tau_p, nb, np.full(8, -1.0), hi)  # cables cannot push


def test_load_set_rejects_payload_min_above_max():
    with pytest.raises(InputError, match=r"loads\.payload.*MIN <= MAX"):
        LoadSet(payload=(3.0, 1.0))
    with pytest.raises(InputError, match=r"loads\.payload"):
        LoadSet(payload=(-1.0, 1.0))
    assert LoadSet(payload=(1.0, 1.0)).payload_masses() == [1.0]


def test_orientation_set_over_the_limit_counts_yaw():
    n = round(MAX_ORIENTATIONS ** (1 / 3)) + 1  # n^3 > MAX, n^2 < MAX
    assert n**3 > MAX_ORIENTATIONS >= n**2
    # roll and pitch alone stay within the limit; yaw makes it n^3
    assert OrientationSet([-0.1, 0.1, -0.1, 0.1, 0.0, 0.0], n).orientations().shape == (n * n, 3)
    with pytest.raises(InputError, match=f"{n**3} orientations, more than the maximum"):
        OrientationSet([-0.1, 0.1, -0.1, 0.1, -0.2, 0.2], n)
    with pytest.raises(InputError, match="more than the maximum"):
        OrientationSet([0.0, 0.0, 0.0, 0.0, -3.0, 3.0], MAX_ORIENTATIONS + 1)  # yaw alone
