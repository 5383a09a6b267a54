"""Rate-limited plans (cdpr_ws.tension.rate, issue 22 §4): every tension step within
tau_rate * dt, checked against an independent whole-window QP in cvxpy on tensions (W
built with numpy from the robot file), equilibrium and bounds at every sample, and the
steps that no rate-limited path can smooth reported, not hidden."""

from __future__ import annotations

import subprocess
import sys

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.release import make_profile, release_trajectory
from cdpr_ws.retreat import RetreatLimits, inertial_wrench, plan_retreat
from cdpr_ws.robot import load_robot
from cdpr_ws.tension.rate import RATE_TOL, limit_tension_rate

from .geometry_reference import rot_rpy, wrench_matrix

START, CABLE = np.array([2.04, 3.35, 0.47, 0.0, 0.0, 0.0]), 5  # a retreat with a 8.4 N step


@pytest.fixture(scope="module")
def craft():
    return load_robot("craft")


@pytest.fixture(scope="module")
def plans(craft):
    return {
        rate: plan_retreat(craft, START, CABLE, RetreatLimits(tau_rate=rate))
        for rate in (2000.0, 1.0e6)
    }


def test_the_default_plan_keeps_2_n_per_period_where_the_unlimited_one_steps(craft, plans):
    fast, slow = plans[1.0e6], plans[2000.0]
    assert fast.summary()["max_step_change"] > 5.0  # the unlimited optimum jumps
    assert slow.rate_violation_t is None
    assert slow.summary()["max_step_change"] <= 2.0 + RATE_TOL
    w = inertial_wrench(craft, rot_rpy(*START[3:]), slow.acceleration)
    for j in range(slow.samples):
        W = wrench_matrix(craft, slow.pose[j])
        assert np.linalg.norm(W @ slow.tau[j] + w[j]) < 1e-6
    hi = np.broadcast_to(craft.t_max, slow.tau.shape).copy()
    hi[:, CABLE - 1] = slow.t_max_k
    assert np.all(slow.tau >= craft.t_min - 1e-9) and np.all(slow.tau <= hi + 1e-9)
    # where the rate limit does not bind, the plan is the per-sample optimum
    same = np.all(np.isclose(slow.tau, fast.tau, atol=1e-9), axis=1)
    assert same.mean() > 0.95
    assert slow.time_to_release == pytest.approx(fast.time_to_release, abs=0.01)


def test_the_smoothed_window_is_the_whole_window_qp(craft, plans):
    """The changed run of samples solves min sum |tau|^2 under statics, bounds and the
    rate, with its neighbours held, as an independent cvxpy problem on tau does."""
    slow, fast = plans[2000.0], plans[1.0e6]
    diff = ~np.all(np.isclose(slow.tau, fast.tau, atol=1e-9), axis=1)
    idx = np.nonzero(diff)[0]
    a, b = int(idx[0]), int(idx[0])
    while b + 1 < slow.samples and diff[b + 1]:
        b += 1
    b += 1  # [a, b) changed; a - 1 and b held at the optimum
    m, d = craft.m, 2000.0 * slow.limits.dt
    w = inertial_wrench(craft, rot_rpy(*START[3:]), slow.acceleration)
    hi = np.broadcast_to(craft.t_max, slow.tau.shape).copy()
    hi[:, CABLE - 1] = slow.t_max_k
    tau = cp.Variable((b - a, m))
    cons = [tau >= craft.t_min, tau <= hi[a:b]]
    for i, j in enumerate(range(a, b)):
        cons.append(wrench_matrix(craft, slow.pose[j]) @ tau[i] + w[j] == 0)
    step = tau[1:] - tau[:-1]
    cons += [step <= d, step >= -d]
    cons += [tau[0] - fast.tau[a - 1] <= d, tau[0] - fast.tau[a - 1] >= -d]
    cons += [fast.tau[b] - tau[-1] <= d, fast.tau[b] - tau[-1] >= -d]
    prob = cp.Problem(cp.Minimize(cp.sum_squares(tau)), cons)
    prob.solve(solver=cp.CLARABEL, canon_backend=cp.SCIPY_CANON_BACKEND)
    assert prob.status == cp.OPTIMAL
    np.testing.assert_allclose(slow.tau[a:b], tau.value, atol=1e-4)


def test_a_step_no_path_can_smooth_is_reported_and_kept():
    """Bounds that pin the tensions 100 N away four periods after the held start: no
    2 N-per-period path exists, so the step is reported and the optimum kept."""
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(8, 8)))
    nb = np.broadcast_to(q[:, :2], (6, 8, 2)).copy()
    tau_p = np.broadcast_to(q[:, 2:] @ rng.uniform(20, 40, 6), (6, 8)).copy()
    lo, hi = np.zeros((6, 8)), np.full((6, 8), 200.0)
    lam_far = np.array([100.0, 0.0])
    pin = tau_p[5] + nb[5] @ lam_far
    lo[5], hi[5] = pin, pin  # sample 5 is one point, 100 N from where sample 0 sits
    tau = tau_p.copy()
    tau[5] = pin
    lam = np.zeros((6, 2))
    lam[5] = lam_far
    t = np.arange(6) * 0.001
    r = limit_tension_rate(t, tau_p, nb, lo, hi, tau, lam, 2000.0)
    assert r.violation == 5
    np.testing.assert_allclose(r.tau[5], pin, atol=1e-9)
    np.testing.assert_array_equal(r.tau[0], tau[0])  # the tensions at the flag are held


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    drop_at=st.integers(2, 30),
    drop=st.floats(1.0, 60.0),
    cable=st.integers(0, 7),
)
def test_rate_limited_sequences_stay_feasible_and_within_the_rate(seed, drop_at, drop, cable):
    """A drifting polygon whose one bound drops by up to 60 N at once: the output stays
    in the null-space affine set and the bounds at every sample, keeps the rate at every
    step unless a violation is reported, and leaves unchanged samples bit for bit."""
    rng = np.random.default_rng(seed)
    n, m = 40, 8
    q, _ = np.linalg.qr(rng.normal(size=(m, m)))
    nb = np.broadcast_to(q[:, :2], (n, m, 2)).copy()
    base = q[:, 2:] @ rng.uniform(20, 40, 6)
    drift = np.cumsum(rng.normal(scale=0.05, size=(n, 6)), axis=0) @ q[:, 2:].T
    tau_p = base + drift
    lo = np.zeros((n, m))
    hi = np.full((n, m), 120.0)
    level = tau_p[:, cable] + 5.0
    hi[drop_at:, cable] = np.maximum(level[drop_at:] - drop, 0.5)
    # the per-sample optimum: minimum-norm lam by cvxpy, one sample at a time
    lam = np.full((n, 2), np.nan)
    for j in range(n):
        v = cp.Variable(2)
        prob = cp.Problem(
            cp.Minimize(cp.sum_squares(v)),
            [tau_p[j] + nb[j] @ v >= lo[j], tau_p[j] + nb[j] @ v <= hi[j]],
        )
        prob.solve(solver=cp.CLARABEL)
        if prob.status == cp.OPTIMAL:
            lam[j] = v.value
    tau = tau_p + np.einsum("nmr,nr->nm", nb, lam)
    t = np.arange(n) * 0.001
    r = limit_tension_rate(t, tau_p, nb, lo, hi, tau, lam, 2000.0)
    ok = np.isfinite(r.tau).all(axis=1)
    proj = np.eye(m) - q[:, :2] @ q[:, :2].T
    assert np.allclose((r.tau[ok] - tau_p[ok]) @ proj.T, 0.0, atol=1e-8)
    assert np.all(r.tau[ok] >= lo[ok] - RATE_TOL) and np.all(r.tau[ok] <= hi[ok] + RATE_TOL)
    steps = np.max(np.abs(np.diff(r.tau, axis=0)), axis=1)
    if r.violation is None:
        assert np.all(steps[np.isfinite(steps)] <= 2.0 + RATE_TOL)
    else:
        assert steps[r.violation - 1] > 2.0
    np.testing.assert_array_equal(r.tau[~r.changed], tau[~r.changed])


def test_a_release_faster_than_the_rate_says_so(craft):
    pose = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
    slow = release_trajectory(craft, pose, 1, make_profile("trapezoid", 0.05, 0.1, 0.05), 0.001)
    assert slow.rate_violation_t is None and slow.max_step_change <= 2.0 + RATE_TOL
    fast = release_trajectory(
        craft, pose, 1, make_profile("trapezoid", 0.001, 0.1, 0.001), 0.001, uniform=True
    )
    # the bound falls 80 N in one period, and cable 1, above 2 N at the flag, must stay
    # under it: no plan can start earlier than the flag
    assert fast.tau[0, 0] > 2.0
    assert fast.rate_violation_t == pytest.approx(0.001)
    assert fast.summary()["tau_rate"] == 2000.0


@pytest.mark.parametrize("value", ["0", "-5", "nan", "abc", "inf"])
def test_cli_tau_rate_is_checked(value):
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "cdpr_ws",
            "release",
            "--pose",
            "2.5",
            "3",
            "0.5",
            "0",
            "0",
            "0",
            "--cable",
            "1",
            "--tau-rate",
            value,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 2 and "--tau-rate" in res.stderr and res.stdout == ""
    assert res.stderr.count("\n") == 1
