"""Release profiles, controller bounds and release trajectories (paper section 6.2-6.3).

Independent references: closed forms of the profiles and their derivatives checked by
finite differences; the lambda = 0 tensions from numpy's pinv of W; tensions from the
cvxpy QP; min tau_k from scipy's linprog in tension space; the frame's corners from the
exit-point coordinates.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.model import get_model
from cdpr_ws.release import (
    ISO_TRANSIENT_LIMIT,
    IsoTransientWarning,
    ReleaseBounds,
    make_profile,
    release_times,
    release_trajectory,
    smooth,
    tension_lipschitz_bound,
    trapezoid,
)
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

PAPER_POSE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
OUTSIDE_POSE = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])  # outside RSFW_1 on CRAFT


# ------------------------------------------------------------------------ profiles
def test_trapezoid_closed_form():
    p = trapezoid(0.1, 0.2, 0.3)
    t = np.array([-1.0, 0.0, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.7])
    want = [0, 0, 0.5, 1, 1, 1, 0.5, 0, 0]
    np.testing.assert_allclose(p(t), want, atol=1e-15)
    for ti, wi in zip(t, want, strict=True):
        assert p(float(ti)) == pytest.approx(wi, abs=1e-15)
    assert p.duration == pytest.approx(0.6)
    assert p.name == "trapezoid"


@pytest.mark.parametrize("order,shape", [(1, "smoothstep"), (2, "smootherstep")])
def test_smooth_profile_is_smooth(order, shape):
    p = smooth(0.2, 0.1, 0.25, order=order)
    assert p.shape == shape and p.name == "smooth"
    t = np.linspace(-0.1, 0.7, 8001)
    s = p(t)
    assert np.all((s >= 0) & (s <= 1))
    assert s[0] == 0 and s[-1] == 0
    np.testing.assert_allclose(p(np.array([0.1, 0.3 + 0.125])), [0.5, 0.5], atol=1e-15)
    # ds/dt against central differences, and continuity of ds/dt (C^1) everywhere
    h = 1e-6
    fd = (p(t + h) - p(t - h)) / (2 * h)
    np.testing.assert_allclose(p.rate(t), fd, atol=1e-4)
    assert np.max(np.abs(np.diff(p.rate(t)))) < 50 * (t[1] - t[0]) / 0.2**2
    assert np.max(np.abs(p.rate(t))) <= p.max_rate + 1e-12
    assert np.max(np.abs(p.rate(t))) == pytest.approx(p.max_rate, rel=1e-3)
    # monotone rise
    rise = p(np.linspace(0, 0.2, 200))
    assert np.all(np.diff(rise) >= 0)


def test_profile_scalar_and_array_agree_and_time_at_inverts():
    for p in (trapezoid(0.15, 0.05, 0.2), smooth(0.15, 0.05, 0.2), smooth(0.1, 0, 0.1, 1)):
        t = np.linspace(-0.05, 0.45, 101)
        np.testing.assert_allclose([p(float(x)) for x in t], p(t), atol=1e-15)
        for s in (0.0, 0.1, 0.5, 0.8875, 1.0):
            assert p(p.time_at(s)) == pytest.approx(s, abs=1e-12)
        assert p(0.5 * p.rise) == pytest.approx(0.5, abs=1e-15)


def test_profile_validation():
    for bad in (
        dict(rise=0, hold=0.1, fall=0.1),
        dict(rise=-0.1, hold=0.1, fall=0.1),
        dict(rise=0.1, hold=-1e-3, fall=0.1),
        dict(rise=0.1, hold=0.1, fall=0),
        dict(rise=math.nan, hold=0.1, fall=0.1),
        dict(rise=0.1, hold=math.inf, fall=0.1),
        dict(rise="fast", hold=0.1, fall=0.1),
        dict(rise=True, hold=0.1, fall=0.1),
    ):
        with pytest.raises(InputError):
            trapezoid(**bad)
    with pytest.raises(InputError, match="order"):
        smooth(0.1, 0.1, 0.1, order=3)
    with pytest.raises(UnknownNameError, match="trapezoid, smooth"):
        make_profile("sigmoid", 0.1, 0.1, 0.1)
    with pytest.raises(InputError):
        trapezoid(0.1, 0.1, 0.1).time_at(1.5)


def test_iso_ts_15066_warning():
    with pytest.warns(IsoTransientWarning, match="500 ms"):
        trapezoid(0.3, 0.25, 0.1)
    with pytest.warns(IsoTransientWarning):
        make_profile("smooth", 0.6, 0.0, 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trapezoid(0.25, 0.25, 5.0)  # rise + hold = 0.5 s exactly: at the limit, not over
        smooth(0.1, 0.2, 0.3)
    assert ISO_TRANSIENT_LIMIT == 0.5


# ------------------------------------------------------------- controller bounds
def test_release_bounds_for_the_controller(craft):
    p = trapezoid(0.2, 0.1, 0.2)
    rb = ReleaseBounds(p, 3, craft.t_min, craft.t_max, t_start=12.0)
    assert rb.index == 2
    np.testing.assert_array_equal(rb(11.0), craft.t_max)
    b = rb(12.1)  # half-way up the rise
    assert b.shape == (craft.m,)
    want = craft.t_max.copy()
    want[2] = craft.t_max[2] - 0.5 * (craft.t_max[2] - craft.t_min[2])
    np.testing.assert_allclose(b, want, atol=1e-12)
    assert rb(12.25)[2] == craft.t_min[2]
    ts = np.array([11.9, 12.0, 12.1, 12.2, 12.4, 12.6])
    arr = rb(ts)
    assert arr.shape == (6, craft.m)
    np.testing.assert_allclose(arr, np.array([rb(float(x)) for x in ts]))
    np.testing.assert_array_equal(np.delete(arr, 2, axis=1), np.delete(rb(ts * 0), 2, axis=1))
    # a partial release never goes below its floor
    rf = ReleaseBounds(p, 3, craft.t_min, craft.t_max, floor=25.0)
    assert rf.t_max_k(0.2) == 25.0 and rf.t_max_k(0.0) == craft.t_max[2]
    assert rf(0.2)[2] == 25.0 and rf(0.05)[2] == craft.t_max[2] - 0.25 * 80.0
    assert rf(1)[2] == craft.t_max[2] and rf(np.float64(0.2))[2] == 25.0
    np.testing.assert_array_equal(rf(np.array([0.0, 0.2]))[:, 2], [craft.t_max[2], 25.0])


def test_release_bounds_validation(craft):
    p = trapezoid(0.2, 0.1, 0.2)
    for cable in (0, 9, -1, 1.5, True):
        with pytest.raises(InputError, match="cable"):
            ReleaseBounds(p, cable, craft.t_min, craft.t_max)
    hi = craft.t_max.copy()
    hi[0] = np.inf
    with pytest.raises(InputError, match="finite"):
        ReleaseBounds(p, 1, craft.t_min, hi)
    with pytest.raises(InputError, match="floor"):
        ReleaseBounds(p, 1, craft.t_min, craft.t_max, floor=-5.0)
    with pytest.raises(InputError, match="profile"):
        ReleaseBounds("trapezoid", 1, craft.t_min, craft.t_max)
    for t_start in ("x", None, True, math.inf):
        with pytest.raises(InputError, match="t_start"):
            ReleaseBounds(p, 1, craft.t_min, craft.t_max, t_start=t_start)
    with pytest.raises(InputError, match="floor"):
        ReleaseBounds(p, 1, craft.t_min, craft.t_max, floor="low")


# --------------------------------------------------------- release trajectories
@pytest.fixture(scope="module")
def paper_release(craft):
    return release_trajectory(craft, PAPER_POSE, 1, trapezoid(0.2, 0.1, 0.2), 0.002)


def check_equilibrium_and_bounds(traj, craft_like):
    model = get_model(craft_like)
    st_ = model.statics(traj.pose)
    W, w = st_.W[0], st_.w_g[0]
    f = traj.found
    assert np.all(np.linalg.norm(traj.tau[f] @ W.T + w, axis=1) <= 1e-8)
    assert np.all(traj.residual[f] <= 1e-8)
    assert np.all(traj.tau[f] >= traj.t_min - 1e-9)
    assert np.all(traj.tau[f] <= traj.t_max + 1e-9)
    assert np.all(traj.tau[f, traj.index] <= traj.t_max_k[f] + 1e-9)


def test_paper_release_equilibrium_and_bounds(craft, paper_release):
    tr = paper_release
    assert tr.found_all and tr.inside_rsfw and tr.min_tau_k == 0.0
    assert tr.samples == 251 and tr.t[-1] == pytest.approx(0.5)
    check_equilibrium_and_bounds(tr, craft)
    k = tr.index
    np.testing.assert_allclose(
        tr.t_max_k, craft.t_max[k] - tr.s * (craft.t_max[k] - craft.t_min[k]), atol=1e-12
    )


def test_paper_release_follows_the_bound_below_the_lambda0_tension(craft, paper_release):
    tr = paper_release
    st_ = get_model(craft).statics(PAPER_POSE)
    tau0 = -np.linalg.pinv(st_.W[0]) @ st_.w_g[0]  # lambda = 0 tensions (paper Eq. 18)
    assert np.all((tau0 > craft.t_min) & (tau0 < craft.t_max))  # lambda* = 0 at start
    below = tr.t_max_k < tau0[0]
    above = ~below
    assert below.sum() > 20 and above.sum() > 20
    # tau_1 follows t_max,1(t) once it drops below the lambda = 0 tension ...
    np.testing.assert_allclose(tr.tau[below, 0], tr.t_max_k[below], atol=1e-9)
    # ... and before that the distribution is unchanged (paper section 6.2)
    np.testing.assert_allclose(tr.tau[above], np.tile(tau0, (above.sum(), 1)), atol=1e-9)
    # end state of the rise: cable 1 fully released; after the fall, back to the start
    held = tr.s == 1.0
    assert held.sum() >= 10
    np.testing.assert_allclose(tr.tau[held, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(tr.tau[-1], tau0, atol=1e-9)


def test_paper_release_load_moves_to_neighbouring_corners(craft, paper_release):
    """Section 6.2: the cables at the neighbouring corners of the frame take more load,
    the cable opposite the released one takes less. Corners come from the exit points."""
    tr = paper_release
    xy = craft.a[:, :2]
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    quadrant = np.sign(xy - centre)  # the frame corner each exit point is at
    q1 = quadrant[0]
    same = np.all(quadrant == q1, axis=1)
    neighbour = np.sum(quadrant != q1, axis=1) == 1
    opposite_corner = np.all(quadrant == -q1, axis=1)
    assert same.sum() == 2 and neighbour.sum() == 4 and opposite_corner.sum() == 2
    # the cable opposite: exit point nearest the point reflection of A_1 in the centre
    opposite = int(np.argmin(np.linalg.norm(xy - (2 * centre - xy[0]), axis=1)))
    assert opposite_corner[opposite]
    start, end = tr.tau[0], tr.tau[tr.s == 1.0][0]
    gain = end - start
    assert np.all(gain[neighbour] > 0)
    assert gain[neighbour].sum() > 0.9 * start[0]  # most of cable 1's load
    assert gain[opposite] < -0.1 * start[0]


def test_paper_release_matches_qp_reference(craft, paper_release):
    tr = paper_release
    idx = [0, tr.sample_at(0.17), tr.sample_at(0.19), tr.sample_at(0.25)]
    hi = np.tile(craft.t_max, (len(idx), 1))
    hi[:, 0] = tr.t_max_k[idx]
    ref = solve_tensions(craft, np.tile(PAPER_POSE, (len(idx), 1)), t_max=hi, method="qp")
    assert ref.found.all()
    np.testing.assert_allclose(tr.tau[idx], ref.tau, atol=1e-5)


def test_polygons_along_the_release(craft, paper_release):
    tr = paper_release
    areas = []
    for i in range(0, tr.samples, 5):
        poly = tr.polygon(i)
        assert poly.found == tr.found[i]
        np.testing.assert_allclose(poly.lam, tr.lam[i], atol=1e-9)
        areas.append(poly.area)
    rise = [a for a, i in zip(areas, range(0, tr.samples, 5), strict=True) if tr.t[i] <= 0.2]
    assert np.all(np.diff(rise) <= 1e-9)  # the polygon only shrinks while the bound drops
    end = tr.polygon(tr.sample_at(0.25))
    assert end.dimension == 1  # fully released: a segment (paper, end of section 6.3)
    with pytest.raises(InputError):
        tr.polygon(tr.samples)


def test_one_batched_solve_for_all_samples(craft, monkeypatch):
    import cdpr_ws.release as release

    calls = []
    real = release.solve_tensions

    def spy(robot, poses, *args, **kwargs):
        calls.append(np.shape(poses))
        return real(robot, poses, *args, **kwargs)

    monkeypatch.setattr(release, "solve_tensions", spy)
    tr = release_trajectory(craft, PAPER_POSE, 2, trapezoid(0.1, 0.1, 0.1), 0.001)
    assert calls == [(tr.samples, 6)]


def min_tau_k_lp(robot, pose, k, t_min=None):
    """min tau_k s.t. W tau + w_g = 0, t_min <= tau <= t_max, in tension space."""
    st_ = get_model(robot).statics(pose)
    cost = np.zeros(robot.m)
    cost[k - 1] = 1.0
    lo = robot.t_min if t_min is None else t_min
    lp = linprog(
        cost,
        A_eq=st_.W[0],
        b_eq=-st_.w_g[0],
        bounds=list(zip(lo, robot.t_max, strict=True)),
        method="highs",
    )
    return lp.fun if lp.status == 0 else np.nan


def test_outside_rsfw_reports_first_infeasible_time_and_min_tension(craft):
    p = trapezoid(0.2, 0.1, 0.2)
    tr = release_trajectory(craft, OUTSIDE_POSE, 1, p, 0.001)
    ref = min_tau_k_lp(craft, OUTSIDE_POSE, 1)
    assert ref > 1.0
    assert not tr.inside_rsfw and not tr.found_all
    assert tr.min_tau_k == pytest.approx(ref, abs=1e-7)
    # the release is feasible exactly while t_max,1(t) >= min tau_1
    feasible = tr.t_max_k >= tr.min_tau_k - 1e-9
    np.testing.assert_array_equal(tr.found, feasible)
    first = tr.t[np.nonzero(~feasible)[0][0]]
    assert tr.first_infeasible_t == pytest.approx(first)
    assert tr.release_limit_t == pytest.approx(0.2 * (80 - ref) / 80, rel=1e-12)
    assert tr.t[np.nonzero(~feasible)[0][0] - 1] <= tr.release_limit_t <= first
    s = tr.summary()
    assert s["found_all"] is False and s["first_infeasible_t"] == pytest.approx(first)
    assert s["min_tau_k"] == pytest.approx(ref, abs=1e-7)
    check_equilibrium_and_bounds(tr, craft)


def test_partial_release_stops_at_the_smallest_reachable_tension(craft):
    tr = release_trajectory(craft, OUTSIDE_POSE, 1, smooth(0.2, 0.1, 0.2), 0.001, partial=True)
    assert tr.partial and tr.samples_feasible and tr.first_infeasible_t is None
    assert not tr.found_all and tr.outcome == "partial" and 0 < tr.released_fraction < 1
    assert tr.t_max_k.min() == pytest.approx(tr.min_tau_k, abs=1e-12)
    held = tr.s == 1.0
    np.testing.assert_allclose(tr.tau[held, 0], tr.min_tau_k, atol=1e-7)
    np.testing.assert_allclose(tr.t_max_k_nominal[held], 0.0, atol=1e-12)
    check_equilibrium_and_bounds(tr, craft)
    # the polygon at the floor is degenerate (the LP optimum is a vertex or an edge)
    assert tr.polygon(int(np.nonzero(held)[0][0])).dimension in (0, 1)


def test_pose_outside_sfw(craft):
    pose = [0.2, 0.2, 2.5, 0, 0, 0]  # a corner near the ceiling: not statically feasible
    assert not solve_tensions(craft, pose).found[0]
    tr = release_trajectory(craft, pose, 1, trapezoid(0.1, 0.1, 0.1), 0.01)
    assert np.isnan(tr.min_tau_k) and not tr.found.any() and tr.first_infeasible_t == 0.0
    assert tr.summary()["min_tau_k"] is None
    tr = release_trajectory(craft, pose, 1, trapezoid(0.1, 0.1, 0.1), 0.01, partial=True)
    assert not tr.found.any()


def test_feed_forward_torques(craft, asym, paper_release):
    np.testing.assert_allclose(
        paper_release.gamma_ff, paper_release.tau * craft.drive.drum_radius, rtol=1e-15
    )
    assert "gamma_ff_8" in paper_release.columns()
    assert asym.drive is None
    x = np.array([2.6, 2.2, 1.0, 0, 0, 0])
    tr = release_trajectory(asym, x, 4, trapezoid(0.1, 0.1, 0.1), 0.01)
    assert tr.gamma_ff is None and not any(c.startswith("gamma") for c in tr.columns())


def test_release_input_errors(craft):
    p = trapezoid(0.1, 0.1, 0.1)
    for cable in (0, 9):
        with pytest.raises(InputError, match=r"1\.\.8"):
            release_trajectory(craft, PAPER_POSE, cable, p, 0.01)
    for dt in (0.0, -0.01, math.nan):
        with pytest.raises(InputError, match="dt"):
            release_trajectory(craft, PAPER_POSE, 1, p, dt)
    with pytest.raises(InputError, match="samples"):
        release_trajectory(craft, PAPER_POSE, 1, p, 1e-9)
    with pytest.raises(InputError, match="profile"):
        release_trajectory(craft, PAPER_POSE, 1, "trapezoid", 0.01)
    hi = craft.t_max.copy()
    hi[0] = np.inf
    with pytest.raises(InputError, match="finite"):
        release_trajectory(craft, PAPER_POSE, 1, p, 0.01, t_max=hi)
    seven = Robot(name="seven", a=craft.a[:7], b=craft.b[:7], mass=craft.mass)
    with pytest.raises(InputError, match="redundancy 2"):
        release_trajectory(seven, PAPER_POSE, 1, p, 0.01)


# ------------------------------------------------------------------- continuity
def lipschitz_constant(nb: np.ndarray, k: int) -> float:
    """Bound on |d lambda* / d t_max,k| (= |d tau / d t_max,k|, N orthonormal).

    lambda* is piecewise affine in the bound. Where the max line of cable k is active
    alone, lambda* = c_k a_k / |a_k|^2: slope 1 / |a_k|. Where it is active with line j,
    lambda* solves [a_k; a_j] lambda = [c_k; c_j]: slope |a_j| / |det(a_k, a_j)| =
    1 / (|a_k| |sin angle(a_k, a_j)|). Elsewhere c_k is not active: slope 0. A
    continuous piecewise-affine map is Lipschitz with the largest slope of its pieces.
    """
    ak = nb[k]
    slopes = [1.0 / np.linalg.norm(ak)]
    for j in range(nb.shape[0]):
        if j == k:
            continue
        det = abs(ak[0] * nb[j, 1] - ak[1] * nb[j, 0])
        if det > 1e-12 * np.linalg.norm(ak) * np.linalg.norm(nb[j]):
            slopes.append(np.linalg.norm(nb[j]) / det)
    return max(slopes)


def check_continuity(traj) -> float:
    C = lipschitz_constant(traj.N, traj.index)
    dtau = np.linalg.norm(np.diff(traj.tau, axis=0), axis=1)
    dbound = np.abs(np.diff(traj.t_max_k))
    assert np.all(np.isfinite(dtau))
    assert np.all(dtau <= C * dbound + 1e-7)
    ratio = dtau[dbound > 0] / dbound[dbound > 0]
    return float(ratio.max()) if ratio.size else 0.0


def test_continuity_constant_at_the_paper_pose(paper_release):
    ratio = check_continuity(paper_release)
    assert tension_lipschitz_bound(paper_release.N, 1) == pytest.approx(
        lipschitz_constant(paper_release.N, 0), rel=1e-12
    )
    # the slope is attained: tau_1 follows the bound one for one, the others add to it
    assert 1.0 <= ratio <= lipschitz_constant(paper_release.N, 0)


@pytest.fixture(scope="module")
def rsfw_cases(craft):
    """(pose, cable) pairs well inside RSFW_k (LP margin > 1 N), drawn directly by the
    test below instead of filtering random poses with assume(): seeded random poses of
    the box x 0.6-3.1, y 0.6-3.6, z 0.2-1.6 m, angles within 0.15 rad, classified by
    the workspace's classification (a 1 N margin keeps clear of its boundary, where
    release_trajectory's own test may differ by rounding)."""
    rng = np.random.default_rng(2024)
    n = 600
    lo, hi = np.array([0.6, 0.6, 0.2]), np.array([3.1, 3.6, 1.6])
    poses = np.hstack([rng.uniform(lo, hi, (n, 3)), rng.uniform(-0.15, 0.15, (n, 3))])
    margins = classify_poses(craft, poses, release_map=False).margin_rsfw
    i, k = np.nonzero(margins > 1.0)
    assert i.size >= 100, f"only {i.size} (pose, cable) pairs inside RSFW_k"
    return [(poses[a], int(b) + 1) for a, b in zip(i, k, strict=True)]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), shape=st.sampled_from(["trapezoid", "smooth"]))
def test_release_is_continuous_inside_rsfw(craft, rsfw_cases, data, shape):
    pose, cable = data.draw(st.sampled_from(rsfw_cases), label="pose, cable")
    profile = make_profile(shape, 0.05, 0.02, 0.05)
    # the per-sample optimum (a rate limit no step reaches) is Lipschitz in the bound
    opt = release_trajectory(craft, pose, cable, profile, 0.001, tau_rate=1e12)
    assert opt.inside_rsfw
    assert opt.found_all
    check_equilibrium_and_bounds(opt, craft)
    check_continuity(opt)
    np.testing.assert_allclose(opt.tau[opt.s == 1.0, cable - 1], craft.t_min[cable - 1], atol=1e-9)
    # the default plan: every step within tau_rate dt, or the first violation is named
    tr = release_trajectory(craft, pose, cable, profile, 0.001)
    assert tr.found_all
    check_equilibrium_and_bounds(tr, craft)
    steps = np.abs(np.diff(tr.tau, axis=0)).max(axis=1)
    over = steps > tr.tau_rate * np.diff(tr.t) + 1e-6
    if tr.rate_violation_t is None:
        assert not over.any()
    else:
        assert over.any() and tr.rate_violation_t == pytest.approx(tr.t[1:][over][0])


# ------------------------------------------------------------------------ outputs
def test_csv_json_npz_round_trip(tmp_path, paper_release):
    tr = paper_release
    cols = tr.columns()
    m = tr.m
    assert cols[:3] == ["t", "s", "t_max_k"]
    assert cols[3 : 3 + m] == [f"tau_{i}" for i in range(1, m + 1)]
    assert cols[3 + m : 6 + m] == ["lam_1", "lam_2", "found"]
    assert cols[-2 * m : -m] == [f"gamma_ff_{i}" for i in range(1, m + 1)]

    p = tr.to_csv(tmp_path / "r.csv")
    with p.open() as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    assert rows[0] == cols and len(rows) == tr.samples + 1
    table = np.array([[float(v) for v in r] for r in rows[1:]])
    np.testing.assert_array_equal(table, tr.table())  # shortest round-trip floats
    assert {r[cols.index("found")] for r in rows[1:]} == {"1"}

    p = tr.to_json(tmp_path / "r.json")
    data = json.loads(p.read_text())
    assert data["columns"] == cols and data["format"] == "cdpr_ws.release/1"
    for key in ("found_all", "first_infeasible_t", "min_tau_k", "max_step_change", "samples"):
        assert key in data["summary"]
    np.testing.assert_array_equal(data["data"]["tau_3"], tr.tau[:, 2])
    assert data["data"]["found"] == [True] * tr.samples

    p = tr.to_npz(tmp_path / "r.npz")
    with np.load(p) as z:
        np.testing.assert_array_equal(z["tau"], tr.tau)
        np.testing.assert_array_equal(z["gamma_ff"], tr.gamma_ff)
        assert int(z["cable"]) == 1
        assert json.loads(str(z["meta"]))["summary"]["samples"] == tr.samples
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.csv", "r.json", "r.npz"]


def test_outputs_with_infeasible_samples_and_errors(tmp_path, craft):
    tr = release_trajectory(craft, OUTSIDE_POSE, 1, trapezoid(0.1, 0.1, 0.1), 0.01)
    data = json.loads(tr.to_json(tmp_path / "o.json").read_text())
    bad = np.nonzero(~tr.found)[0][0]
    assert data["data"]["tau_1"][bad] is None and data["data"]["found"][bad] is False
    with tr.to_csv(tmp_path / "o.csv").open() as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    assert rows[bad + 1][3] == "nan" and rows[bad + 1][rows[0].index("found")] == "0"
    with pytest.raises(InputError, match="does not exist"):
        tr.to_csv(tmp_path / "missing" / "o.csv")
    with pytest.raises(InputError, match="unknown output format"):
        tr.save(tmp_path / "o.txt")
    # an existing file is replaced, and no temporary file is left behind
    tr.save(tmp_path / "o.csv")
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o.csv", "o.json"]


def test_plot_release_tensions_and_animation(tmp_path, paper_release):
    from cdpr_ws.plotting import animate_release, plot_release_tensions

    tr = paper_release
    ax = plot_release_tensions(tr, instants=[0.0, 0.1], labels=["t1", "t2"])
    curves = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == tr.samples]
    assert len(curves) == tr.m + 1
    for i in range(tr.m):
        np.testing.assert_array_equal(curves[i].get_ydata(), tr.tau[:, i])
    np.testing.assert_array_equal(curves[-1].get_ydata(), tr.t_max_k)
    path = animate_release(tr, tmp_path / "a.gif", frames=4, dpi=40)
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 4


# ------------------------------------------- sample times: dt grid plus breakpoints
def test_sample_times_include_the_profile_breakpoints_and_the_release_limit(craft):
    """A coarse dt must not skip the release: the grid is merged with 0, rise, rise +
    hold, rise + hold + fall and the exact release-limit time."""
    pose = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # outside RSFW_1 on CRAFT
    ref = min_tau_k_lp(craft, pose, 1)
    assert ref > 20.0
    p = trapezoid(0.2, 0.2, 0.2)
    tr = release_trajectory(craft, pose, 1, p, 10.0)
    limit = 0.2 * (80.0 - ref) / 80.0  # t_max,1(t) = 80 - 400 t reaches ref
    assert tr.release_limit_t == pytest.approx(limit, rel=1e-9)
    assert np.all(np.diff(tr.t) > 0)
    for b in (0.0, p.rise, p.rise + p.hold, p.duration, 10.0, tr.release_limit_t):
        assert np.any(tr.t == b), b
    assert not tr.full_release_feasible and not tr.inside_rsfw
    assert not tr.found_all and tr.first_infeasible_t == pytest.approx(0.2)
    s = tr.summary()
    assert s["found_all"] is False and s["lowest_t_max_k"] == 0.0
    # at the exact limit the bound equals min tau_1 and it is still feasible
    i = int(np.nonzero(tr.t == tr.release_limit_t)[0][0])
    assert tr.found[i] and tr.t_max_k[i] == pytest.approx(ref, abs=1e-6)
    check_equilibrium_and_bounds(tr, craft)


def test_found_all_uses_the_exact_release_limit(craft):
    """found_all is False once the exact limit is crossed, whatever the samples say."""
    tr = release_trajectory(craft, OUTSIDE_POSE, 1, trapezoid(0.2, 0.1, 0.2), 0.05)
    assert tr.release_limit_t is not None and not tr.found_all
    faked = dataclasses.replace(tr, found=np.ones_like(tr.found))
    assert not faked.found_all
    # a horizon that ends before the limit is a feasible (shortened) release
    short = release_trajectory(
        craft, OUTSIDE_POSE, 1, trapezoid(0.2, 0.1, 0.2), 0.01, t_end=0.5 * tr.release_limit_t
    )
    assert short.t[-1] < tr.release_limit_t and short.found_all
    assert short.first_infeasible_t is None
    part = release_trajectory(craft, OUTSIDE_POSE, 1, trapezoid(0.2, 0.1, 0.2), 0.05, partial=True)
    assert part.samples_feasible and not part.found_all
    assert part.t_max_k.min() == pytest.approx(part.min_tau_k, abs=1e-12)


def test_zero_hold_reaches_the_end_state_at_any_dt(craft):
    """hold = 0 with dt = 3 ms: the sample at t = rise has t_max,1 = 0 and tau_1 = 0."""
    tr = release_trajectory(craft, PAPER_POSE, 1, trapezoid(0.2, 0.0, 0.2), 0.003)
    assert tr.found_all and tr.t_max_k.min() == 0.0
    i = int(np.nonzero(tr.t == 0.2)[0][0])
    assert tr.s[i] == 1.0 and tr.t_max_k[i] == 0.0
    assert abs(tr.tau[i, 0]) <= 1e-9
    assert tr.samples == math.ceil(0.4 / 0.003 - 1e-9) + 1 + 2  # + the rise and the end
    check_equilibrium_and_bounds(tr, craft)


def test_release_times_validation_and_overflow():
    p = trapezoid(0.2, 0.2, 0.2)
    with pytest.raises(InputError, match="samples"):
        release_times(p, 1e-300)
    with pytest.raises(InputError, match="overflows"):
        trapezoid(1e308, 1e308, 0.2)
    tiny = trapezoid(1e-320, 0.2, 0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = release_times(tiny, 0.1)
        s = tiny(t)
        tiny.rate(t)
    np.testing.assert_array_equal(t[:3], [0.0, 1e-320, 0.1])
    np.testing.assert_array_equal(s[:3], [0.0, 1.0, 1.0])


# ------------------------------------------- t_min,k > 0: the asymmetric robot
ASYM_POSE = np.array([2.328, 2.935, 0.838, 0.091, -0.088, 0.054])


def test_release_bound_with_a_positive_t_min(asym):
    """t_max,k(t) = t_max,k - s(t) (t_max,k - t_min,k) with t_min,1 = 1 N, t_max,1 = 90 N."""
    assert asym.t_min[0] == 1.0 and asym.t_max[0] == 90.0
    p = trapezoid(0.1, 0.1, 0.1)
    rb = ReleaseBounds(p, 1, asym.t_min, asym.t_max)
    assert rb.t_max_k(0.05) == pytest.approx(90.0 - 0.5 * 89.0, abs=1e-12)  # 45.5 N
    assert rb(0.15)[0] == 1.0 and rb(0.25)[0] == pytest.approx(45.5, abs=1e-12)
    tr = release_trajectory(asym, ASYM_POSE, 1, p, 0.01)
    np.testing.assert_allclose(tr.t_max_k, 90.0 - tr.s * 89.0, atol=1e-12)
    np.testing.assert_allclose(tr.t_max_k_nominal, 90.0 - tr.s * 89.0, atol=1e-12)
    held = tr.s == 1.0
    assert held.sum() >= 10 and np.all(tr.t_max_k[held] == 1.0)
    assert tr.found_all
    np.testing.assert_allclose(tr.tau[held, 0], 1.0, atol=1e-8)  # at t_min,1, not 0
    check_equilibrium_and_bounds(tr, asym)
    # cable 3: t_min,3 = 2 N, t_max,3 = 100 N, at a pose inside RSFW_3
    x3 = np.array([1.665, 1.265, 1.484, 0.041, -0.063, 0.065])
    tr3 = release_trajectory(asym, x3, 3, p, 0.01)
    np.testing.assert_allclose(tr3.t_max_k, 100.0 - tr3.s * 98.0, atol=1e-12)
    assert tr3.found_all and tr3.full_release_feasible and tr3.inside_rsfw
    np.testing.assert_allclose(tr3.tau[tr3.s == 1.0, 2], 2.0, atol=1e-8)
    check_equilibrium_and_bounds(tr3, asym)


def test_rsfw_flag_matches_the_workspace_when_t_min_is_positive(asym):
    """At this pose cable 1 can go down to t_min,1 = 1 N (the full release is feasible)
    but not to 0 N, so the pose is outside the workspace's RSFW_1 (tau_1 = 0)."""
    from cdpr_ws.feasibility import classify_poses

    f = classify_poses(asym, ASYM_POSE)
    tr = release_trajectory(asym, ASYM_POSE, 1, trapezoid(0.1, 0.1, 0.1), 0.01)
    assert bool(f.sfw[0]) and not bool(f.rsfw[0, 0])
    assert tr.inside_rsfw == bool(f.rsfw[0, 0])
    # independent LPs: min tau_1 is t_min,1 with the nominal bounds, > 0 with t_min,1 = 0
    assert min_tau_k_lp(asym, ASYM_POSE, 1) == pytest.approx(1.0, abs=1e-7)
    lo0 = asym.t_min.copy()
    lo0[0] = 0.0
    assert min_tau_k_lp(asym, ASYM_POSE, 1, t_min=lo0) > 0.1
    assert tr.full_release_feasible and tr.found_all and tr.release_limit_t is None
    assert tr.min_tau_k == pytest.approx(1.0, abs=1e-7)
    s = tr.summary()
    assert s["inside_rsfw"] is False and s["full_release_feasible"] is True
    # on CRAFT (t_min = 0) the two flags coincide
    for pose in (PAPER_POSE, OUTSIDE_POSE):
        from cdpr_ws.robot import load_robot

        craft = load_robot("craft")
        fc = classify_poses(craft, pose)
        tc = release_trajectory(craft, pose, 1, trapezoid(0.1, 0.1, 0.1), 0.05)
        assert tc.inside_rsfw == tc.full_release_feasible == bool(fc.rsfw[0, 0])
