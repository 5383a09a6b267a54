"""The controller's release_mode "retreat" (issue 14 §2): a collision detected where the
hold pose is outside RSFW_k starts a retreat planned at construction.

Checked with code independent of the controller and the planner: W rebuilt from the
robot file (tests/test_retreat.py), the acceleration by finite differences of the
desired poses the controller put out, the smallest reachable tension by scipy's linprog,
the release profile by its definition.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.experiments import RELEASE_POSE, RETREAT_TOLERANCE
from cdpr_ws.release import ReleaseBounds
from cdpr_ws.retreat import RetreatLimits
from cdpr_ws.tension import solve_tensions
from cdpr_ws.tension.rate import MONO_TOL
from cdpr_ws.trajectory import Hold, Quintic

from .test_control import _Flag
from .test_retreat import _craft_file, _inertial, _lp_min_tau_k, _newton_residual, _wrench_matrix

OUTSIDE = np.array([1.0, 1.0, 0.5, 0.0, 0.0, 0.0])  # cable 1 cannot go below 27.3 N here


def _config(**kw) -> ControllerConfig:
    # the synthetic drums stand still while the law moves them: their torque saturates,
    # an actuator fault that is not tested here; a synthetic sample with one cable above
    # plan on a straight cable is no contact for the wrench isolation (no bend): the
    # residual rule picks that cable (tests/test_control_isolation.py tests the rule)
    return ControllerConfig(
        reaction="release", saturation_samples=0, **{"isolation": "residual", **kw}
    )


def _run(ctrl, craft, pose, cable, t_end):
    """Steps with synthetic measurements (cable ``cable`` 30 N above plan, so the
    isolation picks it); the statuses and torques."""
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, pose).tau[0]
    tau[cable - 1] += 30.0
    rng = np.random.default_rng(0)
    out = []
    n = round(t_end / 1e-3)
    for i in range(n):
        t = i * 1e-3
        torque, status = ctrl.step(t, q, np.zeros(8), tau + rng.normal(0, 0.5, 8))
        out.append((torque, status))
    return out


@pytest.fixture(scope="module")
def retreat_run(craft):
    det = _Flag(1, 0.01)
    ctrl = Controller(craft, Hold(OUTSIDE), _config(release_mode="retreat"), detector=det)
    plan = ctrl.planned_retreat(1)
    assert plan is not None and plan.found and plan.moved
    prof = ctrl.config.release_profile
    t_end = 0.01 + plan.duration + prof.hold + prof.fall + 0.05
    return ctrl, plan, det, _run(ctrl, craft, OUTSIDE, 1, t_end)


def test_retreat_moves_the_platform_and_frees_the_cable(craft, retreat_run):
    ctrl, plan, det, steps = retreat_run
    geo = _craft_file()
    statuses = [s for _, s in steps]
    assert all(s.mode != "stop" for s in statuses), [s.reason for s in statuses][-1]
    t = np.array([s.t for s in statuses])
    x_d = np.array([s.x_d for s in statuses])
    tau = np.array([s.tau_ff for s in statuses])
    hi = np.array([s.t_max for s in statuses])
    s_val = np.array([s.s for s in statuses])
    rel = np.array([s.mode == "release" for s in statuses])
    i0 = int(np.argmax(rel))
    assert t[i0] == pytest.approx(0.01) and statuses[i0].released == 1
    assert "retreating" in statuses[i0].reason and "outside RSFW_1" in statuses[i0].reason
    # the platform moves to a target inside RSFW_1 (scipy's LP: tau_1 = 0 reachable)
    target = x_d[-1]
    assert np.linalg.norm(target[:3] - OUTSIDE[:3]) > 0.05
    W = _wrench_matrix(geo, target)
    w = _inertial(geo, target, np.zeros(3))
    lo, top = np.zeros(8), np.full(8, geo["t_max"])
    assert _lp_min_tau_k(W, w, lo, top, 0) == pytest.approx(0.0, abs=1e-7)
    w0 = _inertial(geo, OUTSIDE, np.zeros(3))
    assert _lp_min_tau_k(_wrench_matrix(geo, OUTSIDE), w0, lo, top, 0) > 20.0
    # every cable within its bounds, tau_1 under its bound, at every step
    assert np.all(tau >= geo["t_min"] - 1e-9) and np.all(tau <= hi + 1e-9)
    assert np.all(hi <= geo["t_max"] + 1e-12)
    # the relief (docs/release.md#relief): from the flag, cable 1's bound never rises,
    # tau_1 falls at once and never rises above its running minimum (+1e-6 N), and no
    # tension steps by more than tau_rate dt in a period (before, the controller
    # re-solved within its own bounds, and tau_1 rose 2.3 N while the platform braked)
    rise = ctrl.config.release_profile.rise
    during = rel & (t < 0.01 + plan.duration + 1e-9)
    span = np.flatnonzero(during)
    assert np.all(np.diff(hi[span, 0]) <= 1e-12)
    k1 = tau[span, 0]
    assert np.all(k1 <= np.minimum.accumulate(k1) + MONO_TOL)
    assert k1[5] < k1[0] - 2.0  # relieved within 5 ms of the flag
    step = np.abs(np.diff(tau[span], axis=0)).max()
    assert step <= ctrl.config.retreat_limits.tau_rate * 1e-3 + 1e-6, step
    # equilibrium with the inertial wrench, the acceleration by finite differences of
    # the desired poses (exact inside each cubic piece of the jerk-limited law; a piece
    # boundary between samples costs at most m j_max dt)
    lim = ctrl.config.retreat_limits
    acc = (x_d[2:, :3] - 2 * x_d[1:-1, :3] + x_d[:-2, :3]) / 1e-6
    slack = geo["mass"] * lim.j_max * 1e-3 + 1e-6
    for i in range(1, len(steps) - 1):
        r = _newton_residual(geo, x_d[i], acc[i - 1], tau[i])
        assert r <= slack, (t[i], r)
    # never below the smallest reachable tension (LP at the moving pose, FD acceleration)
    idx = np.flatnonzero(during)
    for i in idx[:: max(1, idx.size // 30)]:
        if 0 < i < len(steps) - 1:
            W = _wrench_matrix(geo, x_d[i])
            mu = _lp_min_tau_k(W, _inertial(geo, x_d[i], acc[i - 1]), lo, hi[i], 0)
            assert tau[i, 0] >= mu - 0.05, (t[i], tau[i, 0], mu)
    # released: tau_1 at t_min from the plan's time_to_release, through the hold
    j = i0 + round(plan.time_to_release / 1e-3)
    hold_end = i0 + round((plan.duration + ctrl.config.release_profile.hold) / 1e-3)
    assert np.all(tau[j:hold_end, 0] <= 1e-6)
    assert tau[j - 1, 0] > 1e-6
    assert np.all(s_val[i0 + round(rise / 1e-3) : hold_end] == 1.0)
    # the selector: cable 1's corrector gone at s = 1, feed-forward + friction only
    torque = steps[j + 5][0]
    assert abs(torque[0] - craft.drive.drum_radius[0] * tau[j + 5, 0]) < 1e-12
    # after the fall: nominal, holding at the target, cable 1 restored
    last = statuses[-1]
    assert last.mode == "nominal" and "after a retreat" in last.reason, last.reason
    np.testing.assert_allclose(last.x_d, plan.target_pose, atol=1e-12)
    np.testing.assert_allclose(last.t_max, craft.t_max)
    assert det.resets >= 2  # re-armed in the hold at the target and at the end
    assert ctrl.retreat is plan


def test_retreat_start_step_is_the_nominal_period(craft, retreat_run):
    """The step that starts the retreat is at s = 0 at rest: its tensions and torques are
    the nominal period's (nothing is solved twice); the desired pose is continuous."""
    _, _, _, steps = retreat_run
    before, start = steps[9][1], steps[10][1]
    assert before.mode == "nominal" and start.mode == "release"
    np.testing.assert_allclose(start.tau_ff, before.tau_ff, atol=1e-9)
    np.testing.assert_allclose(start.x_d, before.x_d, atol=0)
    x_d = np.array([s.x_d for _, s in steps])
    assert np.max(np.abs(np.diff(x_d[:, :3], axis=0))) <= 0.5 * 1e-3 + 1e-12  # v_max dt


def test_default_release_mode_still_stops_outside_rsfw(craft):
    ctrl = Controller(craft, Hold(OUTSIDE), _config(), detector=_Flag(1, 0.0))
    assert ctrl.config.release_mode == "in_place" and ctrl.planned_retreat(1) is None
    steps = _run(ctrl, craft, OUTSIDE, 1, 0.003)
    status = steps[0][1]
    assert status.mode == "stop" and status.fault == "collision"
    assert "outside RSFW_1" in status.reason and "retreat" not in status.reason
    # a controlled stop at rest: held where it is, no retreat motion
    for _, st in steps:
        assert st.mode == "stop" and not st.brake
        np.testing.assert_array_equal(st.x_d, OUTSIDE)


def test_retreat_mode_inside_rsfw_is_a_plain_release(craft):
    """At the paper's release pose (inside RSFW_1) the retreat mode plans nothing for
    cable 1 and releases in place: the same steps as the default mode, no motion."""
    pose = np.array(RELEASE_POSE)
    a = Controller(craft, Hold(pose), _config(release_mode="retreat"), detector=_Flag(1, 0.01))
    b = Controller(craft, Hold(pose), _config(), detector=_Flag(1, 0.01))
    assert a.planned_retreat(1) is None
    t_end = 0.01 + a.config.release_profile.duration + 0.01
    sa, sb = _run(a, craft, pose, 1, t_end), _run(b, craft, pose, 1, t_end)
    bounds = ReleaseBounds(a.config.release_profile, 1, craft.t_min, craft.t_max, t_start=0.01)
    for (ta, xa), (tb, xb) in zip(sa, sb, strict=True):
        assert xa.mode == xb.mode and xa.mode != "stop", xa.reason
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(xa.x_d, pose)
        if xa.mode == "release":
            np.testing.assert_allclose(xa.t_max, bounds(xa.t))
    assert a.retreat is None


def test_retreat_from_a_moving_trajectory_starts_at_rest_at_the_hold_pose(craft):
    """A move into the region outside RSFW_1: the trajectory is brought to rest over
    release_decel with the nominal bounds, then the retreat planned from the nearest
    table pose runs from the actual hold pose (the gap faded out over its motion)."""
    start = np.array([1.6, 1.6, 0.5, 0, 0, 0])
    traj = Quintic(start, OUTSIDE, 1.0)
    # the synthetic drums stand still while the trajectory moves: the wrench isolation's
    # pose estimate from them is meaningless, so the residual rule picks cable 1 here
    cfg = _config(release_mode="retreat", disagreement_samples=0)
    ctrl = Controller(craft, traj, cfg, detector=_Flag(1, 0.7))
    geo = _craft_file()
    plan = ctrl.planned_retreat(1, 0.7)
    assert plan is not None and plan.moved
    steps = _run(ctrl, craft, traj.sample(0.7)[0], 1, 0.7 + 0.3 + plan.duration + 0.05)
    st = [s for _, s in steps]
    assert all(s.mode != "stop" for s in st), next(s.reason for s in st if s.mode == "stop")
    t = np.array([s.t for s in st])
    x_d = np.array([s.x_d for s in st])
    tau = np.array([s.tau_ff for s in st])
    hi = np.array([s.t_max for s in st])
    decel = (t >= 0.7 - 1e-9) & (t < 1.0 - 1e-9)
    assert np.all(hi[decel] == craft.t_max)  # nominal bounds while coming to rest
    hold_pose = traj.sample(0.7 + 0.15)[0]
    i_rest = int(np.searchsorted(t, 1.0 - 1e-9))
    np.testing.assert_allclose(x_d[i_rest], hold_pose, atol=1e-9)
    # smooth: no jump of the desired pose, bounded acceleration
    assert np.max(np.linalg.norm(np.diff(x_d[:, :3], axis=0), axis=1)) < 2.0 * 1e-3
    acc = (x_d[2:, :3] - 2 * x_d[1:-1, :3] + x_d[:-2, :3]) / 1e-6
    assert np.max(np.linalg.norm(acc[i_rest:], axis=1)) <= 1.05 * ctrl.config.retreat_limits.a_max
    assert np.all(tau >= -1e-9) and np.all(tau <= hi + 1e-9)
    # released at the plan's time_to_release after the rest, and from then on
    j = i_rest + round(plan.time_to_release / 1e-3)
    assert np.all(tau[j:, 0] <= 1e-6) and tau[j - 1, 0] > 1e-6
    # the gap between the hold pose and the table's pose is gone at the target
    assert np.linalg.norm(hold_pose[:3] - plan.start_pose[:3]) > 1e-3
    np.testing.assert_allclose(x_d[-1], plan.target_pose, atol=1e-12)
    target = x_d[-1]
    W = _wrench_matrix(geo, target)
    lo, top = np.zeros(8), np.full(8, geo["t_max"])
    assert _lp_min_tau_k(W, _inertial(geo, target, np.zeros(3)), lo, top, 0) <= 1e-7


def test_retreat_config_validation():
    with pytest.raises(UnknownNameError, match="release mode"):
        ControllerConfig(release_mode="backwards")
    with pytest.raises(InputError, match="retreat_limits"):
        ControllerConfig(retreat_limits={"v_max": 1.0})
    with pytest.raises(InputError, match="retreat_table_step"):
        ControllerConfig(retreat_table_step=0.0)
    cfg = ControllerConfig(dt=2e-3, retreat_limits=RetreatLimits(v_max=0.3))
    assert cfg.retreat_limits.dt == 2e-3 and cfg.retreat_limits.v_max == 0.3


def test_simulated_retreat_frees_the_hand(craft):
    """The release experiment from outside RSFW_1 on the plant: the hand moves into cable
    1 and stays until 0.1 s into the hold at the target; the controller retreats; before
    the hand leaves, the plant's tension of cable 1 is at t_min + tolerance and the hand
    force under f_adm / 2, then ~0."""
    from cdpr_ws.experiments import Bench, BenchConfig, run_one

    bench = Bench(craft, BenchConfig(detector="paper", detector_contact="mid", retreat=True))
    out = run_one(bench, "release", 0, keep=True)
    assert out.detected and out.released_cables == [1], (out.flagged, out.stop_reason)
    assert out.retreat_target is not None and out.retreat_path_length > 0.1
    assert out.final_mode == "nominal", out.stop_reason
    res = out.sim
    plan = bench._controllers[("release",)].retreat
    # independent of _retreat_metrics: from the recorded plant, up to the hand leaving
    full = np.flatnonzero((res.released == 1) & (res.s >= 1.0))
    full_t = plan.t[np.flatnonzero(plan.s >= 1.0)[0]]  # the relief's ramp is over
    wait = 0.1 + plan.duration - full_t
    leave = int(np.searchsorted(res.t, res.t[full[0]] + wait - 1e-9))
    i0 = int(np.searchsorted(res.t, out.t_detect - 1e-9))
    tau = res.tau[i0:leave, 0]
    f = res.hand_force[i0:leave, 0]
    assert res.hand_force[i0 - 50 : i0, 0].max() > 0.5 * bench.f_adm  # pressed before
    assert tau[-1] <= RETREAT_TOLERANCE and f[-50:].mean() < 1.0
    j = round(out.time_to_release / 1e-3)
    assert np.all(tau[j:] <= RETREAT_TOLERANCE) and tau[j - 1] > RETREAT_TOLERANCE
    h = round(out.time_to_half_f_adm / 1e-3)
    assert np.all(f[h:] <= 0.5 * bench.f_adm) and f[h - 1] > 0.5 * bench.f_adm
    # the platform moved with the cable, most of the way to the target when the hand
    # leaves (the plant overshoots it by a few cm: docs/release.md)
    moved = np.linalg.norm(res.pose[leave, :3] - res.pose[0, :3])
    assert moved > 0.5 * out.retreat_path_length, moved


def test_simulate_retreat_option_needs_the_release_experiment(capsys):
    from cdpr_ws.cli import main

    assert main(["simulate", "nominal", "--retreat"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--retreat: only with the release experiment" in err and "\n" not in err


def _rename_run(craft, first, then, t_then, t_end, **kw):
    """A move into the region outside RSFW_1, a flag at 0.7 s with cable ``first``
    30 N above plan, then from ``t_then`` cable ``then`` 30 N above plan instead (the
    isolation's residual rule follows the larger residual), rename_samples 20 unless
    given (the default is 0). The controller and its statuses."""
    start = np.array([1.6, 1.6, 0.5, 0, 0, 0])
    traj = Quintic(start, OUTSIDE, 1.0)
    cfg = _config(release_mode="retreat", disagreement_samples=0, **{"rename_samples": 20, **kw})
    ctrl = Controller(craft, traj, cfg, detector=_Flag(1, 0.7))
    seen = []
    ctrl.fsm.on_change = lambda a, e, b: seen.append((a, e, b))
    q = ctrl.initial_angles()
    base = solve_tensions(craft, traj.sample(0.7)[0]).tau[0]
    rng = np.random.default_rng(0)
    out = []
    for i in range(round(t_end / 1e-3)):
        t = i * 1e-3
        tau = base.copy()
        tau[(first if t < t_then else then) - 1] += 30.0
        out.append(ctrl.step(t, q, np.zeros(8), tau + rng.normal(0, 0.5, 8))[1])
    return ctrl, seen, out


def test_a_retreat_renames_its_cable_while_the_motion_comes_to_rest(craft):
    """Cable 1 named at the flag (0.7 s), the evidence then on cable 4 (from 0.72 s):
    within the deceleration (nothing lowered: the nominal bounds) cable 4 replaces cable
    1, along cable 4's own plan from the same hold pose, which starts when the motion
    comes to rest (1.0 s); cable 1 is never lowered, cable 4 is released at the target."""
    ctrl, seen, st = _rename_run(craft, 1, 4, 0.72, 2.0)  # (cable 4's plan: 0.93 s)
    assert ("retreat", "renamed", "retreat") in seen
    assert ctrl._release.renamed and ctrl._release.renamed[0][1:] == (1, 4)
    t_ren = ctrl._release.renamed[0][0]
    # the residual follows within its 20 ms low-pass, then 20 periods in a row
    assert 0.72 + 0.02 <= t_ren <= 0.72 + 0.06
    t = np.array([s.t for s in st])
    hi = np.array([s.t_max for s in st])
    rel = np.array([s.released for s in st])
    assert np.all(rel[(t >= 0.7 - 1e-9) & (t < t_ren - 1e-9)] == 1)
    assert np.all(rel[t >= t_ren - 1e-9] == 4)
    decel = (t >= 0.7 - 1e-9) & (t < 1.0 - 1e-9)
    assert np.all(hi[decel] == craft.t_max)  # nothing lowered while coming to rest
    assert np.all(hi[:, 0] == craft.t_max[0])  # cable 1 never
    plan = ctrl.planned_retreat(4, 0.7)
    j = int(np.searchsorted(t, 1.0 + plan.time_to_release - 1e-9))
    tau = np.array([s.tau_ff for s in st])
    assert np.all(tau[j:, 3] <= 1e-6) and tau[j - 1, 3] > 1e-6  # on cable 4's plan time
    x_d = np.array([s.x_d for s in st])
    assert np.max(np.linalg.norm(np.diff(x_d[:, :3], axis=0), axis=1)) < 2.0 * 1e-3
    np.testing.assert_allclose(x_d[-1], plan.target_pose, atol=1e-12)


def test_a_retreat_renamed_to_a_cable_releasable_in_place_releases_it_there(craft):
    """The evidence moves to cable 3, whose hold pose is inside RSFW_3: the retreat
    becomes a release of cable 3 in place, its profile from the rename, and no motion
    beyond the hold pose."""
    ctrl, seen, st = _rename_run(craft, 1, 3, 0.72, 1.3)
    assert ("retreat", "renamed_in_place", "release_decel") in seen
    t_ren = ctrl._release.renamed[0][0]
    prof = ctrl.config.release_profile
    bounds = ReleaseBounds(prof, 3, craft.t_min, craft.t_max, t_start=t_ren)
    after = [s for s in st if s.t >= t_ren - 1e-9]
    assert all(s.released == 3 and s.mode == "release" for s in after)
    for s in after:
        np.testing.assert_allclose(s.t_max, bounds(s.t))
    hold = Quintic(np.array([1.6, 1.6, 0.5, 0, 0, 0]), OUTSIDE, 1.0).sample(0.85)[0]
    np.testing.assert_allclose(st[-1].x_d, hold, atol=1e-9)


def test_a_retreat_keeps_its_cable_once_its_plan_has_started(craft):
    """The evidence moves to cable 4 only after the motion has come to rest (1.05 s):
    cable 1's plan has begun lowering it, and it stays the released cable; and with
    rename_samples = 0 the first pick stays whatever the isolation says."""
    ctrl, seen, st = _rename_run(craft, 1, 4, 1.05, 1.3)
    assert not ctrl._release.renamed and all(e != "renamed" for _, e, _ in seen)
    assert all(s.released == 1 for s in st if s.t >= 0.7 - 1e-9)
    ctrl, seen, st = _rename_run(craft, 1, 4, 0.72, 1.1, rename_samples=0)
    assert ControllerConfig().rename_samples == 0  # the default keeps the first pick
    assert not ctrl._release.renamed
    assert all(s.released == 1 for s in st if s.t >= 0.7 - 1e-9)


def test_still_pressed_at_a_retreat_s_target_is_a_stop_at_rest_there(craft):
    """The retreat of cable 1 is over (``restored``, at its target) and the detector
    fires on cable 1 again for still_pressed_time: the target has no plans, so a stop at
    rest (no deceleration) whose desired pose stays the target until braked; before,
    the detector re-armed with the hand in its baseline (docs/control.md#still-pressed)."""

    class Deciding(_Flag):  # (its flags are its unlatched decision)
        def update(self, tau_measured, tau_ff, t):
            flags = super().update(tau_measured, tau_ff, t)
            self.below = ~flags
            return flags

    det = Deciding(1, 0.01)
    ctrl = Controller(craft, Hold(OUTSIDE), _config(release_mode="retreat"), detector=det)
    target = ctrl.planned_retreat(1).target_pose
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, OUTSIDE).tau[0]
    tau[0] += 30.0
    rng = np.random.default_rng(1)
    t, states, x_d = 0.0, [], []
    while t < 12.0:
        status = ctrl.step(t, q, np.zeros(8), tau + rng.normal(0, 0.5, 8))[1]
        if status.state == "restored" and det.t_on == math.inf:
            det.t_on, det.fired, t_restored = t, False, t  # the hand is still there
        states.append(status.state)
        x_d.append(status.x_d)
        t = round(t + 1e-3, 9)
        if status.state == "braked":
            break
    assert states[-1] == "braked"
    i = states.index("stop_hold")
    assert "restored" in states[:i] and "stop_decel" not in states
    assert t_restored + ctrl.config.still_pressed_time <= i * 1e-3 <= t_restored + 0.102
    assert "at a retreat's target" in status.reason
    assert "controlled stop (at rest)" in status.reason
    np.testing.assert_allclose(
        np.array(x_d[i - 5 : -1]), np.tile(target, (len(x_d) - i + 4, 1)), atol=1e-12
    )
