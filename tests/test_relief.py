"""Relief at once, and never pressed again (issue 22 §3), as properties over starts near
the RSFW_k boundary on CRAFT, inside and just outside, for the release in place and the
retreat. Checked with code independent of cdpr_ws.model: W from numpy
(tests/geometry_reference.py and test_retreat's helpers), the smallest reachable tension
from scipy's linprog, tau_k's running minimum from the sampled arrays."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from cdpr_ws.errors import InputError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.release import make_profile, release_trajectory
from cdpr_ws.retreat import RetreatLimits, plan_retreat
from cdpr_ws.robot import load_robot
from cdpr_ws.workspace import Grid

from .geometry_reference import wrench_matrix
from .test_retreat import _check_plan, _craft_file, _in_rsfw_lp

TOL = 1e-6  # tau_k may exceed its running minimum by this much [N] (MONO_TOL)
LIM = RetreatLimits(dt=0.005)


@functools.lru_cache(maxsize=1)
def _robot():
    return load_robot("craft")


@functools.lru_cache(maxsize=1)
def _near_boundary() -> tuple[list, list]:
    """(inside, outside): (pose, cable) pairs of CRAFT's 0.1 m grid in the SFW whose
    smallest reachable tau_k at rest is 0 with an RSFW_k margin under 3 N (inside), or
    between 0 and 6 N (just outside). Only chooses the starts; the tests decide inside
    or outside with their own LP."""
    robot = _robot()
    poses = Grid.default(robot, 0.1).poses()
    feas = classify_poses(robot, poses)
    ok = feas.sfw & (feas.margin_sfw > 1.0)
    inside, outside = [], []
    for i in np.nonzero(ok)[0]:
        for k in range(robot.m):
            mu, rm = feas.min_tension[i, k], feas.margin_rsfw[i, k]
            if 0.0 <= rm < 3.0:
                inside.append((poses[i].tolist(), k + 1))
            elif 0.0 < mu < 6.0:
                outside.append((poses[i].tolist(), k + 1))
    return inside, outside


def _rise(tau_k: np.ndarray) -> tuple[float, int]:
    """(largest tau_k - running minimum [N], its first sample above TOL or -1)."""
    above = tau_k - np.minimum.accumulate(tau_k)
    up = np.nonzero(above > TOL)[0]
    return float(above.max()), int(up[0]) if up.size else -1


def _pick(data, which: str):
    inside, outside = _near_boundary()
    pool = inside if which == "inside" else outside
    pose, cable = pool[data.draw(st.integers(0, len(pool) - 1), label="pair")]
    dx = data.draw(st.tuples(*[st.floats(-0.02, 0.02)] * 3), label="offset")
    return np.array(pose) + np.array([*dx, 0.0, 0.0, 0.0]), cable


def test_the_pools_hold_both_kinds():
    inside, outside = _near_boundary()
    assert len(inside) > 20 and len(outside) > 20


@settings(
    max_examples=16, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data(), which=st.sampled_from(["inside", "outside"]))
def test_release_in_place_never_presses_again(data, which):
    robot = _robot()
    pose, cable = _pick(data, which)
    k = cable - 1
    prof = make_profile("trapezoid", 0.2, 0.2, 0.2)
    traj = release_trajectory(robot, pose, cable, prof, 0.001, partial=True, uniform=True)
    if not traj.found.any():  # the offset left the SFW
        event("left the SFW")
        return
    event(f"release {which}")
    assert traj.found.all()
    held = traj.t <= prof.rise + prof.hold + 1e-12  # the fall winds the cable in again
    rise, _ = _rise(traj.tau[held, k])
    assert rise <= TOL, (pose.tolist(), cable, rise)
    assert traj.tau_k_rise <= TOL
    w = np.zeros(6)
    w[2] = -robot.mass * robot.gravity
    w[3:] = np.cross(robot.com, w[:3])
    W = wrench_matrix(robot, pose)
    assert np.max(np.linalg.norm(traj.tau @ W.T + w, axis=1)) <= 1e-6
    hi = np.broadcast_to(robot.t_max, traj.tau.shape).copy()
    hi[:, k] = traj.t_max_k
    assert np.all(traj.tau >= robot.t_min - 1e-9) and np.all(traj.tau <= hi + 1e-9)
    steps = np.max(np.abs(np.diff(traj.tau, axis=0)), axis=1)
    if traj.rate_violation_t is None:
        assert steps.max() <= traj.tau_rate * 0.001 + 1e-6


@settings(
    max_examples=16, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data(), which=st.sampled_from(["inside", "outside"]))
def test_retreat_relieves_at_once_and_never_presses_again(data, which):
    robot = _robot()
    geo = _craft_file()
    pose, cable = _pick(data, which)
    k = cable - 1
    try:
        plan = plan_retreat(robot, pose, cable, LIM)
    except InputError as err:  # the offset left the SFW: an input error that says so
        assert "outside the SFW" in str(err)
        event("left the SFW")
        return
    if not plan.found:
        assert plan.reason
        event("no retreat found")
        return
    event(f"retreat {which}, {'moved' if plan.moved else 'in place'}")
    inside = _in_rsfw_lp(geo, pose, k)
    assert plan.moved == (not inside) or plan.min_tau_k_start <= 1e-9
    # never pressed again: tau_k at most its running minimum + TOL, flag to end
    rise, first = _rise(plan.tau[:, k])
    assert rise <= TOL, (pose.tolist(), cable, rise, plan.t[first])
    # relief at once: within the ramp time tau_k is on its way down at the relief rate,
    # and the relief rate is within the rate limit
    assert 0.0 < plan.relief_rate <= LIM.tau_rate
    # equilibrium, bounds, the rate limit, the margin, the LP's lowest monotone tau_k
    _check_plan(plan, geo, LIM)


def test_a_pointwise_bound_would_press_again():
    """The property above is not vacuous: on the retreat of the rate-limit study, the
    pointwise lowest bound of the plan's own mu (the schedule before issue 22 §3) gives a
    tau_k that climbs back by more than a newton while the platform decelerates."""
    robot = _robot()
    plan = plan_retreat(robot, [2.04, 3.35, 0.47, 0, 0, 0], 5, LIM)
    assert plan.found and plan.moved
    mu = np.maximum(np.nan_to_num(plan.mu), 0.0)
    assert float(np.max(mu - np.minimum.accumulate(mu))) > 1.0
    rise, _ = _rise(plan.tau[:, 4])
    assert rise <= TOL


@pytest.mark.parametrize("margin", [1.0, 30.0])
def test_the_margin_is_kept_or_its_first_loss_named(margin):
    robot = _robot()
    geo = _craft_file()
    lim = RetreatLimits(dt=0.005, margin=margin)
    plan = plan_retreat(robot, [1.0, 1.0, 0.5, 0, 0, 0], 1, lim)
    assert plan.found
    _check_plan(plan, geo, lim)  # the margin where kept, an LP that fails where not
    if margin == 1.0:
        assert plan.margin_short_t is None
    else:  # 30 N on an 80 N range cannot hold where the platform hangs low
        assert plan.margin_short_t is not None
    assert plan.summary()["margin_short_t"] == plan.margin_short_t
    assert "max_step_change" in plan.summary()


def test_cli_names_where_the_margin_is_lost_and_has_the_relief_fields(capsys):
    import json

    from cdpr_ws.cli import main

    argv = ["release", "--pose", "1", "1", "0.5", "0", "0", "0", "--cable", "1", "--retreat"]
    code = main([*argv, "--dt", "0.005", "--margin", "30", "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    r = json.loads(out)["retreat"]
    assert r["margin"] == 30.0 and r["margin_short_t"] is not None
    assert f"cannot keep 30 N to their bounds from t = {r['margin_short_t']:.4g} s" in err
    assert r["relief_monotone"] is True and r["tau_k_rise_t"] is None
    assert r["max_step_change"] <= 2000.0 * 0.005 + 1e-6
    assert "rises again" not in err
    bad = ["release", "--pose", "1", "1", "0.5", "0", "0", "0", "--cable", "1", "--margin", "1"]
    assert main(bad) == 2
    assert "--margin needs --retreat" in capsys.readouterr().err
