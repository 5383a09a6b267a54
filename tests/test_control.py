"""Tests of cdpr_ws.control and cdpr_ws.trajectory: gains, trajectories, the length/angle
model, the computed-torque law against an independent implementation, the modes and
every fault (no simulator here: synthetic measurements)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.control import TABLE1_GAINS, Controller, ControllerConfig, Gains
from cdpr_ws.drive import WinchModel, home_pose
from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.model import CodegenWarning, get_model
from cdpr_ws.release import ReleaseBounds
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Circle, Hold, Quintic, paper_circle

RELEASE_POSE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])


# ------------------------------------------------------------------------- gains
def test_table1_gains_are_a_triple_pole_near_116():
    kp, kv, ki = TABLE1_GAINS
    a = kv / 3.0
    # (s + a)^3 = s^3 + 3a s^2 + 3a^2 s + a^3: Table 1 matches to its printed 5 digits
    assert abs(3 * a * a - kp) / kp < 2e-5
    assert abs(a**3 - ki) / ki < 2e-5
    poles = Gains().poles()
    assert np.all(poles.real < 0)
    # the rounding of Table 1 splits the (ill-conditioned) triple root slightly
    assert np.max(np.abs(poles + a)) < 8.0
    assert abs(np.mean(poles.real) + 116.23) < 0.01  # sum of roots = -K_v exactly


def test_triple_pole_gains_decay_like_the_closed_form():
    a = 116.23
    g = Gains.triple_pole(a)
    # e''' + kv e'' + kp e' + ki e = 0 with e(0) = 1, e'(0) = -a, e''(0) = a^2 is e^{-at}
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        return [y[1], y[2], -g.ki * y[0] - g.kp * y[1] - g.kv * y[2]]

    ts = np.linspace(0, 0.05, 11)
    sol = solve_ivp(rhs, (0, 0.05), [1.0, -a, a * a], t_eval=ts, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.y[0], np.exp(-a * ts), rtol=1e-6, atol=1e-9)


def test_gains_validation():
    with pytest.raises(InputError):
        Gains(kp=-1.0)
    with pytest.raises(InputError):
        Gains(kv=math.nan)


# ------------------------------------------------------------------- trajectories
def _fd(traj, t, h=1e-5):
    x0 = traj.sample(t - h)[0]
    x1 = traj.sample(t + h)[0]
    v0 = traj.sample(t - h)[1]
    v1 = traj.sample(t + h)[1]
    return (x1 - x0) / (2 * h), (v1 - v0) / (2 * h)


@pytest.mark.parametrize("t", [0.3, 1.0, 1.49, 2.7, 6.0, 11.2])
def test_circle_derivatives_match_finite_differences(craft, t):
    traj = paper_circle(craft, radius=0.5, period=10.0, ramp=1.5)
    _, xd, xdd = traj.sample(t)
    fd_v, fd_a = _fd(traj, t)
    np.testing.assert_allclose(xd, fd_v, atol=1e-7)
    np.testing.assert_allclose(xdd, fd_a, atol=1e-5)


def test_circle_geometry_and_rest_at_the_ends(craft):
    traj = paper_circle(craft, radius=0.4, period=8.0, ramp=1.0, turns=1)
    ts = np.linspace(0, traj.duration, 400)
    X, _, _ = traj.sample_many(ts)
    c = craft.a.mean(axis=0)
    np.testing.assert_allclose(X[:, 2], 1.3)  # 1.3 m above the ground (paper 5.1)
    np.testing.assert_allclose(np.hypot(X[:, 0] - c[0], X[:, 1] - c[1]), 0.4, atol=1e-12)
    np.testing.assert_allclose(X[:, 3:], 0.0)
    assert np.allclose(traj.sample(0.0)[1], 0) and np.allclose(traj.sample(traj.duration)[1], 0)
    # exactly one turn: back to the start
    np.testing.assert_allclose(traj.sample(traj.duration)[0], traj.sample(0.0)[0], atol=1e-12)
    # cruise speed r * 2 pi / T
    assert np.isclose(np.linalg.norm(traj.sample(4.0)[1][:2]), 0.4 * 2 * np.pi / 8.0)


@given(st.floats(0.0, 1.0))
@settings(max_examples=40, deadline=None)
def test_quintic_derivatives_and_ends(u):
    q = Quintic([1, 2, 1, 0, 0.1, 0], [1.5, 2.2, 1.3, 0.05, 0, -0.1], duration=2.0, t0=0.5)
    t = 0.5 + 2.0 * u
    x, xd, xdd = q.sample(t)
    if 1e-4 < u < 1 - 1e-4:
        fd_v, fd_a = _fd(q, t, 1e-6)
        np.testing.assert_allclose(xd, fd_v, atol=1e-7)
        np.testing.assert_allclose(xdd, fd_a, atol=1e-4)
    X, Xd, Xdd = q.sample_many([t])
    np.testing.assert_allclose(X[0], x)
    np.testing.assert_allclose(Xd[0], xd)
    np.testing.assert_allclose(Xdd[0], xdd, atol=1e-12)
    np.testing.assert_allclose(q.sample(0.0)[0], q.start)
    np.testing.assert_allclose(q.sample(9.0)[0], q.goal)


def test_trajectory_validation():
    with pytest.raises(InputError):
        Quintic([0] * 6, [0] * 5, 1.0)
    with pytest.raises(InputError):
        Circle([0, 0, 1], radius=-1, period=1)
    with pytest.raises(InputError):
        Circle([0, 0, 1], radius=1, period=1, turns=0.1, ramp=1.0)  # too short
    with pytest.raises(InputError):
        Hold([0, 0, math.nan, 0, 0, 0])


# ------------------------------------------------------------------- winch model
@given(st.floats(0.0, 80.0), st.floats(0.5, 6.0))
@settings(max_examples=50, deadline=None)
def test_winch_angles_invert_the_elastic_law(tau, length):
    w = WinchModel(np.full(8, 0.03), np.full(8, 2.5), 1.0e4, np.full(8, 7.0))
    lengths = np.full(8, length)
    q = w.angles(lengths, np.full(8, tau))
    # the definition: tau = ES (l + l_d - L0) / L0, L0 = L_zero - r_d q
    l0 = 7.0 - 0.03 * q
    np.testing.assert_allclose(1.0e4 * (length + 2.5 - l0) / l0, tau, atol=1e-9)
    np.testing.assert_allclose(w.tension(lengths, q), tau, atol=1e-9)


def test_winch_zero_at_home_pose(craft):
    w = WinchModel.from_robot(craft)
    lengths = get_model(craft).cable_lengths(home_pose(craft))[0]
    np.testing.assert_allclose(w.angles(lengths), 0.0, atol=1e-12)
    assert w.es == craft.cable.es_axial
    np.testing.assert_allclose(w.drum_radius, craft.drive.drum_radius)


def test_winch_needs_a_drive(asym):
    with pytest.raises(InputError, match="drive"):
        WinchModel.from_robot(asym)


# ------------------------------------------------------------------ control law
def _ctrl(robot, traj, **cfg):
    cfg.setdefault("detector", "none")
    return Controller(robot, traj, ControllerConfig(**cfg))


def _reference_torque(robot, ctrl, x, xd, xdd, q, q_dot, ie, tau_ff):
    """Eq. 20 written independently: lengths and their rates by finite differences."""
    model = get_model(robot)
    h = 1e-5

    def lengths(p):
        return model.cable_lengths(p)[0]

    ldot = (lengths(x + h * xd) - lengths(x - h * xd)) / (2 * h)
    # d2/dt2 l(x(t)) = J xdd + xd^T H xd: second difference along x(t) ~ x + xd s + xdd s^2/2
    lddot = (
        lengths(x + h * xd + 0.5 * h * h * xdd)
        - 2 * lengths(x)
        + lengths(x - h * xd + 0.5 * h * h * xdd)
    ) / (h * h)
    w = ctrl.winch
    c = 1.0 + tau_ff / w.es
    q_d = (w.length_zero - (lengths(x) + w.drum_to_exit) / c) / w.drum_radius
    qd_d = -ldot / c / w.drum_radius
    qdd_d = -lddot / c / w.drum_radius
    kp, kv, ki = TABLE1_GAINS
    e = q_d - q
    ie = ie + e * 1e-3
    d = robot.drive
    band = ctrl.config.friction_band
    return (
        d.motor_inertia * (qdd_d + kv * (qd_d - q_dot) + kp * e + ki * ie)
        + d.coulomb_friction * np.clip(q_dot / band, -1, 1)
        + d.viscous_friction * q_dot
        + d.drum_radius * tau_ff
    ), q_d


def test_step_matches_an_independent_eq20(craft):
    traj = Quintic([1.6, 1.9, 1.1, 0, 0, 0], [2.1, 2.4, 1.4, 0.05, -0.03, 0.1], duration=3.0)
    ctrl = _ctrl(craft, traj, watchdog_gap=math.inf)  # isolated periods, far apart
    rng = np.random.default_rng(4)
    q = ctrl.initial_angles(0.0)
    ie = np.zeros(8)
    for t in (0.0, 0.7, 1.5, 2.2):
        x, xd, xdd = traj.sample(t)
        q_meas = q + rng.normal(0, 1e-3, 8)
        qd_meas = rng.normal(0, 0.3, 8)
        tau_m = rng.uniform(5, 40, 8)
        torque, status = ctrl.step(t, q_meas, qd_meas, tau_m)
        assert status.mode == "nominal", status.reason
        tau_ff = solve_tensions(craft, x).tau[0]  # the batched solver, independently
        np.testing.assert_allclose(status.tau_ff, tau_ff, atol=1e-7)
        ref, q_d = _reference_torque(craft, ctrl, x, xd, xdd, q_meas, qd_meas, ie, tau_ff)
        np.testing.assert_allclose(status.q_d, q_d, atol=1e-9)
        np.testing.assert_allclose(
            torque, np.clip(ref, -ctrl.torque_limit, ctrl.torque_limit), rtol=1e-5, atol=1e-5
        )
        ie = ie + (q_d - q_meas) * 1e-3


def test_inelastic_model_option(craft):
    pose = np.array([1.9, 2.0, 1.2, 0, 0, 0])
    ctrl = _ctrl(craft, Hold(pose), elastic_compensation=False)
    lengths = get_model(craft).cable_lengths(pose)[0]
    np.testing.assert_allclose(ctrl.initial_angles(), ctrl.winch.angles(lengths), atol=1e-12)


def test_torque_is_clipped(craft):
    # (a 5 rad step of q in one period is an encoder fault: that check is off here)
    ctrl = _ctrl(craft, Hold(home_pose(craft)), encoder_tolerance=1e3)
    q = ctrl.initial_angles()
    ctrl.step(0.0, q, np.zeros(8), np.full(8, 20.0))  # started on the path
    torque, status = ctrl.step(0.001, q + 5.0, np.zeros(8), np.full(8, 20.1))  # huge error
    assert status.mode == "nominal"
    np.testing.assert_allclose(np.abs(torque), ctrl.torque_limit)


# ------------------------------------------------------------------------ faults
@pytest.fixture(scope="module")
def hold_ctrl(craft):
    return _ctrl(craft, Hold(home_pose(craft)), stuck_samples=5)


def _good(ctrl, craft):
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, home_pose(craft)).tau[0]
    return q, np.zeros(8), tau


def _assert_stopped(torque, status, fault, text):
    assert status.mode == "stop" and status.brake
    assert status.fault == fault
    assert text in status.reason, status.reason
    assert np.all(np.isfinite(torque)) and np.all(torque == 0)


@pytest.mark.parametrize(
    "sample, text",
    [
        (None, "missing"),
        ("nan", "non-finite"),
        ("inf", "non-finite"),
        ("short", "shape"),
        ("text", "not numbers"),
    ],
)
def test_bad_sensor_sample_stops(hold_ctrl, craft, sample, text):
    ctrl = hold_ctrl
    ctrl.reset()
    q, qd, tau = _good(ctrl, craft)
    torque, status = ctrl.step(0.0, q, qd, tau + 0.1)
    assert status.mode == "nominal"
    bad = {
        None: None,
        "nan": np.where(np.arange(8) == 3, np.nan, tau),
        "inf": np.where(np.arange(8) == 6, np.inf, tau),
        "short": tau[:7],
        "text": ["a"] * 8,
    }[sample]
    torque, status = ctrl.step(0.001, q, qd, bad)
    _assert_stopped(torque, status, "sensor", text)
    if sample == "nan":
        assert "cable(s) 4" in status.reason
    # latched: good samples do not resume
    torque, status = ctrl.step(0.002, q, qd, tau)
    _assert_stopped(torque, status, "sensor", text)
    ctrl.reset()
    assert ctrl.step(0.003, q, qd, tau + 0.2)[1].mode == "nominal"


def test_stuck_sensor_stops(hold_ctrl, craft):
    ctrl = hold_ctrl
    ctrl.reset()
    q, qd, tau = _good(ctrl, craft)
    rng = np.random.default_rng(1)
    for i in range(5):
        sample = tau + rng.normal(0, 0.5, 8)
        sample[2] = 17.25  # cable 3 stuck
        torque, status = ctrl.step(i * 1e-3, q, qd, sample)
        assert status.mode == "nominal"
    sample[:] = tau + rng.normal(0, 0.5, 8)
    sample[2] = 17.25
    torque, status = ctrl.step(0.005, q, qd, sample)
    _assert_stopped(torque, status, "sensor", "cable 3 stuck at 17.25 N")


def test_saturated_torque_held_too_long_stops(craft):
    """A drum held 0.3 rad (9 mm of cable) off its desired angle: the corrector saturates
    the torque; after saturation_samples (100) periods at the limit it is an actuator
    fault (at the n-th saturated period), not before, and the stop's torque is 0. (The
    0.3 rad step of q in one period is also an encoder jump: that check is off here.)"""
    ctrl = _ctrl(craft, Hold(home_pose(craft)), encoder_tolerance=1e3)
    q, qd, tau = _good(ctrl, craft)
    ctrl.step(0.0, q, qd, tau)  # started on the path (else the restart winds it in)
    q = q.copy()
    q[4] -= 0.3
    rng = np.random.default_rng(3)
    n = 100  # the default saturation_samples (docs/control.md#faults)
    for i in range(1, n):  # the first n - 1 saturated periods
        torque, status = ctrl.step(i * 1e-3, q, qd, tau + rng.normal(0, 0.5, 8))
        assert status.mode == "nominal", status.reason
        assert abs(torque[4]) == pytest.approx(ctrl.torque_limit[4])
    torque, status = ctrl.step(n * 1e-3, q, qd, tau + rng.normal(0, 0.5, 8))
    _assert_stopped(torque, status, "actuator", "motor torque of cable 5 saturated")


def test_an_overload_reading_is_a_sensor_fault_not_a_collision(craft):
    """900 N on one cable is beyond the default plausible range [-5, 10 t_max] = [-5,
    800] N: a sensor fault after 3 samples, before the paper filter (51 ms of delay)
    could call it a collision."""
    ctrl = _ctrl(craft, Hold(home_pose(craft)), detector="paper")
    assert ctrl.tension_range == (-5.0, 10.0 * float(craft.t_max.max())) == (-5.0, 800.0)
    q, qd, tau = _good(ctrl, craft)
    rng = np.random.default_rng(8)
    for i in range(3):
        sample = tau + rng.normal(0, 0.5, 8)
        sample[1] = 900.0
        torque, status = ctrl.step(i * 1e-3, q, qd, sample)
    _assert_stopped(torque, status, "sensor", "cable 2: implausible reading 900 N")


def test_fault_limits_validation():
    with pytest.raises(InputError, match="tension_range"):
        ControllerConfig(tension_range=(10.0, -5.0))
    with pytest.raises(InputError, match="saturation_samples"):
        ControllerConfig(saturation_samples=-1)
    with pytest.raises(InputError, match="encoder_tolerance"):
        ControllerConfig(encoder_tolerance=math.nan)


@pytest.mark.parametrize("value", [1e308, -1e301])
def test_huge_measurement_is_out_of_range_not_non_finite(hold_ctrl, craft, value):
    """A finite but absurd value (its sum overflows) is "out of range", on the cable
    that carries it, for the drum angles and the tension sensor alike."""
    ctrl = hold_ctrl
    q, qd, tau = _good(ctrl, craft)
    ctrl.reset()
    torque, status = ctrl.step(0.0, np.full(8, value), qd, tau)
    _assert_stopped(torque, status, "input", "drum angle q: value out of range on cable(s) 1")
    assert "non-finite" not in status.reason
    ctrl.reset()
    bad = tau.copy()
    bad[4] = value
    torque, status = ctrl.step(0.0, q, qd, bad)
    _assert_stopped(torque, status, "sensor", "tension: value out of range on cable(s) 5 ")


def test_bad_drum_measurement_stops(hold_ctrl, craft):
    ctrl = hold_ctrl
    ctrl.reset()
    q, qd, tau = _good(ctrl, craft)
    torque, status = ctrl.step(0.0, np.full(8, np.nan), qd, tau)
    _assert_stopped(torque, status, "input", "drum angle")
    ctrl.reset()
    torque, status = ctrl.step(math.nan, q, qd, tau)
    _assert_stopped(torque, status, "input", "clock")


class _NoSolution:
    """A tension solver that finds nothing (a stand-in for an infeasible solve)."""

    def __init__(self, real):
        self.real = real
        self.fail = False

    def solve(self, pose, t_min=None, t_max=None, w_ext=None):
        res = self.real.solve(pose, t_min, t_max, w_ext)
        if self.fail:
            from dataclasses import replace

            return replace(res, tau=np.full(8, np.nan), found=False)
        return res


def test_tension_solve_without_solution_stops(craft):
    from cdpr_ws.tension.realtime import RealtimeSolver

    solver = _NoSolution(RealtimeSolver(craft))
    ctrl = Controller(
        craft, Hold(home_pose(craft)), ControllerConfig(detector="none"), solver=solver
    )
    q, qd, tau = _good(ctrl, craft)
    assert ctrl.step(0.0, q, qd, tau)[1].mode == "nominal"
    solver.fail = True
    torque, status = ctrl.step(0.001, q, qd, tau)
    _assert_stopped(torque, status, "solver", "no feasible tensions")


def test_trajectory_leaving_the_sfw_stops_before_the_exit(craft):
    # from the centre towards a pose far outside the exit-point frame
    start = home_pose(craft)
    goal = start.copy()
    goal[0] = -1.5
    traj = Quintic(start, goal, duration=4.0)
    # the synthetic drums stand still while the trajectory moves: their torque saturates
    # and their angle disagrees with the tensions, faults that are not tested here; and
    # their tensions stay those of the start, far from the stop pose's distribution, so
    # the stop's yielding (tests/test_control_stop.py) is off
    ctrl = _ctrl(
        craft,
        traj,
        saturation_samples=0,
        disagreement_samples=0,
        stop_yield_margin=math.inf,
    )
    ts = np.arange(0.0, 4.0, 0.001)
    rng = np.random.default_rng(2)
    feasible = solve_tensions(craft, traj.sample_many(ts)[0]).found
    t_exit = ts[np.argmin(feasible)]
    assert 0.5 < t_exit < 4.0  # the pose does leave the SFW
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, start).tau[0]
    stop_t = None
    stopping = []  # desired poses of the controlled stop, before the brakes engage
    for t in ts:
        torque, status = ctrl.step(float(t), q, np.zeros(8), tau + rng.normal(0, 0.5, 8))
        assert np.all(np.isfinite(torque))
        if status.mode == "stop":
            stop_t = t if stop_t is None else stop_t
            if status.brake:
                break
            assert status.fault == "sfw" and np.all(np.isfinite(status.tau_ff))
            stopping.append(status.x_d)
    assert stop_t is not None and stop_t < t_exit
    _assert_stopped(torque, status, "sfw", "leaves the static feasible workspace")
    # a controlled stop: decelerated along the path over more than one period, every
    # desired pose statically feasible, and at rest before the exit
    assert len(stopping) > 100
    assert solve_tensions(craft, np.array(stopping)).found.all()
    # at rest before the controller's (5 ms) scan's exit less the lookahead; the goal is
    # at -x
    x_exit = traj.sample(ctrl.t_sfw_exit - ctrl.config.sfw_lookahead)[0]
    assert stopping[-1][0] > x_exit[0]
    assert ctrl.t_sfw_exit - t_exit < 0.0051
    np.testing.assert_allclose(stopping[-1], stopping[-2], atol=1e-6)  # at rest


def test_sfw_stop_without_deceleration_brakes_at_once(craft):
    start = home_pose(craft)
    goal = start.copy()
    goal[0] = -1.5
    traj = Quintic(start, goal, duration=4.0)
    ctrl = _ctrl(craft, traj, saturation_samples=0, disagreement_samples=0, stop_decel=0.0)
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, start).tau[0]
    rng = np.random.default_rng(2)
    for t in np.arange(0.0, 4.0, 0.001):
        torque, status = ctrl.step(float(t), q, np.zeros(8), tau + rng.normal(0, 0.5, 8))
        if status.mode == "stop":
            break
    _assert_stopped(torque, status, "sfw", "leaves the static feasible workspace")
    assert t >= ctrl.t_sfw_exit - ctrl.config.sfw_lookahead - 1e-3


def test_internal_error_is_caught(craft):
    class Broken:
        def update(self, *a):
            raise ZeroDivisionError("boom")

        def reset(self):
            pass

    ctrl = Controller(craft, Hold(home_pose(craft)), ControllerConfig(), detector=Broken())
    q, qd, tau = _good(ctrl, craft)
    torque, status = ctrl.step(0.0, q, qd, tau)
    _assert_stopped(torque, status, "internal", "ZeroDivisionError")


# ------------------------------------------------------------------------ modes
class _Flag:
    """A detector stub that flags one cable from a given time on (latched)."""

    def __init__(self, cable: int, t_on: float):
        self.cable, self.t_on = cable, t_on
        self.resets = 0
        self.fired = False

    def update(self, tau_measured, tau_ff, t):
        flags = np.zeros(8, dtype=bool)
        if t >= self.t_on:
            flags[self.cable - 1] = True
            self.fired = True
        return flags

    def reset(self):  # a reset after the collision clears it for good
        self.resets += 1
        if self.fired:
            self.t_on = math.inf


def test_stop_mode_on_detection(craft):
    # the paper's experiment (stop_decel = 0): brakes at once
    cfg = ControllerConfig(stop_decel=0.0)
    ctrl = Controller(craft, Hold(home_pose(craft)), cfg, detector=_Flag(2, 0.01))
    q, qd, tau = _good(ctrl, craft)
    for i in range(10):  # one call per period (the watchdog)
        assert ctrl.step(i * 1e-3, q, qd, tau + 0.01 * i)[1].mode == "nominal"
    torque, status = ctrl.step(0.01, q, qd, tau)
    _assert_stopped(torque, status, "collision", "cable 2")
    assert status.t_col == 0.01


def test_stop_at_rest_holds_then_brakes_once_settled(craft):
    # the default: a controlled stop even at rest; the drives hold the platform (finite
    # tensions, no brake) for stop_decel + stop_hold, and the brakes go on once the
    # tensions have settled (here: steady from the start)
    cfg = ControllerConfig()
    ctrl = Controller(craft, Hold(home_pose(craft)), cfg, detector=_Flag(2, 0.01))
    q, qd, tau = _good(ctrl, craft)
    for i in range(10):  # one call per period (the watchdog)
        ctrl.step(i * 1e-3, q, qd, tau)
    t, status, i = 0.01, None, 0
    while t < 2.0:
        i += 1  # a +-0.1 N dither: the stuck-sensor check runs during the stop too
        torque, status = ctrl.step(t, q, qd, tau + (0.1 if i % 2 else -0.1))
        assert status.mode == "stop" and status.fault == "collision"
        if status.brake:
            break
        assert np.all(np.isfinite(status.tau_ff)) and np.all(torque != 0.0)
        t = round(t + 0.001, 6)
    _assert_stopped(torque, status, "collision", "settled and braked")
    # not before the hold is over, and soon after (the settling window)
    earliest = 0.01 + cfg.stop_decel + cfg.stop_hold
    assert earliest - 1e-9 <= t <= earliest + cfg.settle_time + 0.01


def test_release_mode_follows_fig22(craft):
    det = _Flag(1, 0.01)
    # the synthetic drums stand still while the release winds them: their torque
    # saturates, an actuator fault that is not tested here
    # a synthetic sample with one cable above plan on a straight cable is no contact for
    # the wrench isolation (no bend); the residual rule picks that cable
    cfg = ControllerConfig(reaction="release", saturation_samples=0, isolation="residual")
    ctrl = Controller(craft, Hold(RELEASE_POSE), cfg, detector=det)
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, RELEASE_POSE).tau[0]
    profile = cfg.release_profile
    bounds = ReleaseBounds(profile, 1, craft.t_min, craft.t_max, t_start=0.01)
    seen_s1 = False
    t = 0.0
    rng = np.random.default_rng(0)
    while t < 0.01 + profile.duration + 0.01:
        sample = tau + rng.normal(0, 0.5, 8)
        sample[0] += 30.0  # cable 1 carries more than planned: isolation picks it
        torque, status = ctrl.step(t, q, np.zeros(8), sample)
        assert status.mode != "stop", status.reason
        if 0.01 <= t < 0.01 + profile.duration - 1e-9:
            assert status.mode == "release" and status.released == 1
            np.testing.assert_allclose(status.t_max, bounds(t))
            np.testing.assert_allclose(status.s, profile(t - 0.01))
            ref = solve_tensions(craft, RELEASE_POSE, t_max=bounds(t)).tau[0]
            np.testing.assert_allclose(status.tau_ff, ref, atol=1e-7)
            if status.s == 1.0:
                seen_s1 = True
                # the selector removed cable 1's corrector: feed-forward only (q_dot = 0)
                assert abs(torque[0] - craft.drive.drum_radius[0] * status.tau_ff[0]) < 1e-12
                assert status.tau_ff[0] <= 1e-6  # released to t_min = 0
        t = round(t + 0.001, 9)
    assert seen_s1
    assert status.mode == "nominal" and "released and restored" in status.reason
    assert det.resets >= 2  # re-armed in the hold and at the end


def test_release_outside_rsfw_stops(craft):
    # cable 1 cannot be released at the workspace centre (RSFW_1 is about half the SFW)
    pose = np.array([0.6, 0.5, 1.3, 0, 0, 0])
    res = solve_tensions(craft, pose, t_max=np.where(np.arange(8) == 0, 0.0, 80.0))
    assert not res.found[0]
    # one cable above plan on a straight cable: the residual rule picks it (the wrench
    # rule sees no bend, no contact)
    cfg = ControllerConfig(reaction="release", isolation="residual")
    ctrl = Controller(craft, Hold(pose), cfg, detector=_Flag(1, 0.0))
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, pose).tau[0]
    tau[0] += 20
    torque, status = ctrl.step(0.0, q, np.zeros(8), tau)
    # a controlled stop at rest: the drives hold the platform where it is
    assert status.mode == "stop" and status.fault == "collision" and not status.brake
    assert "outside RSFW_1" in status.reason and "controlled stop (at rest)" in status.reason
    np.testing.assert_array_equal(status.x_d, pose)
    assert np.all(np.isfinite(torque)) and np.all(torque != 0.0)


def test_config_validation():
    with pytest.raises(UnknownNameError):
        ControllerConfig(reaction="run away")
    with pytest.raises(UnknownNameError):
        ControllerConfig(detector="magic")
    with pytest.raises(InputError):
        ControllerConfig(dt=0.0)


def test_controller_does_not_import_the_simulator():
    code = "import sys, cdpr_ws.control; print('cdpr_ws.sim' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_winch_model_sits_below_controller_and_plant():
    """cdpr_ws.drive, shared by the controller and the plant, imports neither."""
    code = (
        "import sys, cdpr_ws.drive; "
        "print([m for m in ('cdpr_ws.control', 'cdpr_ws.sim') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_fast_path_equals_the_reference_path(craft):
    """The fused C call (solve + law + checks) and the reference path (a given solver,
    then the law) give the same torques, through nominal motion and a release."""
    from cdpr_ws.tension.realtime import RealtimeSolver

    goal = RELEASE_POSE + np.array([0.1, -0.1, 0.05, 0, 0, 0.05])
    traj = Quintic(RELEASE_POSE, goal, duration=0.3)
    # the synthetic drums do not follow the trajectory: their torque saturates and their
    # angles disagree with the tensions, faults that are not tested here; the synthetic
    # tensions are static solves along a 0.3 s quintic (up to 9.6 m/s^2, 96 N of inertia
    # they do not hold), which the wrench rules read as no contact on cable 1: the
    # residual rule picks the cable raised by 5 N (the isolation is the same call in
    # both paths; tests/test_control_isolation.py tests the wrench rules)
    cfg = ControllerConfig(reaction="release", saturation_samples=0, disagreement_samples=0,
                           isolation="residual")  # fmt: skip
    fast = Controller(craft, traj, cfg, detector=_Flag(1, 0.2))
    ref = Controller(craft, traj, cfg, detector=_Flag(1, 0.2), solver=RealtimeSolver(craft))
    assert fast._fused is not None and ref._fused is None
    rng = np.random.default_rng(5)
    q = fast.initial_angles()
    states = set()
    for i in range(1400):
        t = i * 1e-3
        tau = solve_tensions(craft, traj.sample(t)[0]).tau[0] + rng.normal(0, 0.5, 8)
        tau[0] += 5.0 if t > 0.15 else 0.0
        tau[3] = 0.3 if i % 7 == 0 else tau[3]  # now and then slack (anti-windup gate)
        qm = q + rng.normal(0, 1e-3, 8)
        qd = rng.normal(0, 0.2, 8)
        g1, s1 = fast.step(t, qm, qd, tau)
        g2, s2 = ref.step(t, qm, qd, tau)
        assert s1.mode == s2.mode and s1.reason == s2.reason
        np.testing.assert_allclose(g1, g2, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(s1.tau_ff, s2.tau_ff, atol=1e-8)
        states.add(s1.state)
    # the drums stand still while the platform moves: cable 1 ends the hold paid out
    # beyond its path and both paths wind it back (docs/control.md#wind-in) the same way
    assert "release_wind_in" in states
    assert s1.mode == "nominal" and "released and restored" in s1.reason, s1.reason


# ------------------------------------------------------------------- compilation
def _failing_compiler(monkeypatch, tmp_path):
    """A C compiler that always fails (``false``), and an empty library cache, so no
    library built earlier can be loaded instead."""
    monkeypatch.setenv("CC", "false")
    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))


def test_controller_warns_and_flags_a_failed_compilation(craft, monkeypatch, tmp_path):
    compiled = _ctrl(craft, Hold(home_pose(craft)))
    if not compiled.codegen_used:
        pytest.skip("no working C compiler on this machine: nothing falls back")
    _failing_compiler(monkeypatch, tmp_path)
    with pytest.warns(CodegenWarning, match="could not be compiled"):
        fallback = _ctrl(craft, Hold(home_pose(craft)))
    assert not fallback.codegen_used
    assert not any(tmp_path.glob("*.so"))
    # the interpreted functions compute the same period
    q, q_dot, tau = _good(compiled, craft)
    t_c, s_c = compiled.step(0.0, q + 1e-3, q_dot, tau)
    t_f, s_f = fallback.step(0.0, q + 1e-3, q_dot, tau)
    assert s_c.mode == s_f.mode == "nominal"
    np.testing.assert_allclose(t_f, t_c, rtol=1e-12, atol=1e-9)


def test_controller_without_codegen_is_silent(craft, recwarn):
    ctrl = _ctrl(craft, Hold(home_pose(craft)), codegen=False)
    assert not ctrl.codegen_used
    assert not [w for w in recwarn if issubclass(w.category, CodegenWarning)]


@pytest.mark.parametrize("direction", ["leaving", "entering"])
def test_release_decides_on_the_hold_pose(craft, direction):
    """A fast move across the boundary of RSFW_1: a release decided at t holds cable 1 at
    t_min while the trajectory is brought to rest, at trajectory times up to t + 0.15 s.
    Leaving RSFW_1: the detection pose is inside, the hold pose outside: stop. Entering:
    the detection pose is outside, the hold pose (and every pose from s = 1) inside:
    release."""
    from cdpr_ws.feasibility import classify_poses

    inside = RELEASE_POSE.copy()
    outside = np.array([0.6, 0.5, 1.3, 0.0, 0.0, 0.0])
    a, b = (inside, outside) if direction == "leaving" else (outside, inside)
    traj = Quintic(a, b, duration=3.0)
    ts = np.arange(0.0, 3.0, 0.001)
    feas = classify_poses(craft, traj.sample_many(ts)[0], release_map=False)
    assert feas.sfw.all()
    rsfw1 = feas.rsfw[:, 0]
    t_c = ts[np.argmax(rsfw1 != rsfw1[0])]  # the crossing
    t_d = round(t_c - 0.05, 3)  # detection 50 ms before it, hold pose 100 ms after
    i_d, i_h = round(t_d * 1000), round((t_d + 0.15) * 1000)
    assert rsfw1[i_d] == (direction == "leaving") and rsfw1[i_h] == (direction == "entering")
    # the synthetic drums stand still while the trajectory moves: the wrench isolation's
    # pose estimate from them is meaningless, so the residual rule picks cable 1 here
    cfg = ControllerConfig(
        reaction="release", saturation_samples=0, disagreement_samples=0, isolation="residual"
    )
    ctrl = Controller(craft, traj, cfg, detector=_Flag(1, t_d))
    q = ctrl.initial_angles()
    rng = np.random.default_rng(1)
    status = None
    for t in ts[ts <= t_d + 1e-9]:
        sample = solve_tensions(craft, traj.sample(float(t))[0]).tau[0]
        sample = sample + rng.normal(0, 0.5, 8)
        sample[0] += 30.0  # cable 1 carries more than planned: isolation picks it
        _, status = ctrl.step(float(t), q, np.zeros(8), sample)
    assert status.t == pytest.approx(t_d)
    if direction == "leaving":
        assert status.mode == "stop" and status.fault == "collision"
        assert "hold pose" in status.reason and "outside RSFW_1" in status.reason
    else:
        assert status.mode == "release" and status.released == 1, status.reason


def test_endless_circle_thresholds_cover_one_period(craft):
    """The reachable-contact thresholds of an endless circle hold at every pose of its
    period, not only at the start pose: at no pose around the circle is the pose's own
    exact-model threshold (its reachable band alone) below the controller's."""
    from cdpr_ws.collision import contact_ranges
    from cdpr_ws.detection import CollisionDetector

    traj = paper_circle(craft, radius=0.5, period=10.0, turns=math.inf)
    ctrl = Controller(craft, traj, ControllerConfig(detector="paper"))
    tau = np.linspace(5.0, 75.0, 15)[:, None] * np.ones(8)
    mine = ctrl.detector.threshold_at(tau)
    worst_gap = -np.inf
    for t in np.linspace(traj.ramp, traj.ramp + traj.period, 13):
        pose = traj.sample(float(t))[0]
        at_pose = CollisionDetector.from_robot(
            craft,
            f_adm=ctrl.f_adm,
            es=ctrl.detector_es,
            contact=contact_ranges(craft, pose[None], ctrl.config.z_band).union(),
        ).threshold_at(tau)
        worst_gap = max(worst_gap, float(np.max((mine - tau) / (at_pose - tau))))
    assert worst_gap <= 1.0 + 1e-9, worst_gap


def test_release_table_of_an_endless_circle_wraps_onto_its_period(craft):
    """The release decision's RSFW table covers one period of an endless circle: a
    window ten turns later reads the same poses, and agrees with classify_poses on the
    window's own poses (a circle radius that crosses RSFW_1's boundary)."""
    from cdpr_ws.feasibility import classify_poses

    traj = paper_circle(craft, radius=1.0, period=10.0, turns=math.inf)
    ctrl = Controller(craft, traj, ControllerConfig(reaction="release", detector="none"))
    seen = set()
    for t in np.arange(traj.ramp, traj.ramp + traj.period, 0.37):
        t0, t1 = t + 0.09, t + 0.15
        ts = np.linspace(t0 - 0.005, t1 + 0.005, 30)
        direct = classify_poses(craft, traj.sample_many(ts)[0], release_map=False).rsfw[:, 0]
        for shift in (0.0, 10 * traj.period):
            got = ctrl._rsfw_over(0, t0 + shift, t1 + shift)
            if direct.all() or not direct.any():  # away from the boundary: must agree
                assert got == direct.all(), (t, shift)
            seen.add(got)
    assert seen == {True, False}  # the circle does cross the boundary


class _Rearms(_Flag):
    """_Flag that records the clock time of every rearm()."""

    def __init__(self, cable: int, t_on: float):
        super().__init__(cable, t_on)
        self.rearms: list[float] = []
        self.t = 0.0

    def update(self, tau_measured, tau_ff, t):
        self.t = t
        flags = super().update(tau_measured, tau_ff, t)
        return flags if not self.rearms else np.zeros(8, dtype=bool)

    def rearm(self):
        self.rearms.append(self.t)


def test_detector_rearms_once_the_residuals_settle(craft):
    """A release at t = 0.01 s; from t = 0.2 s (in the hold) cable 3's reading rings
    (8 N at 12 Hz, decaying with 0.1 s): the detector is not re-armed while it rings,
    and is re-armed once it has settled, well before the timeout."""
    det = _Rearms(1, 0.01)
    # +30 N on a straight cable is no bend for the wrench rules: the residual rule
    # releases the cable the test loads (docs/control.md#isolation)
    cfg = ControllerConfig(reaction="release", saturation_samples=0, isolation="residual")
    ctrl = Controller(craft, Hold(RELEASE_POSE), cfg, detector=det)
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, RELEASE_POSE).tau[0]
    rng = np.random.default_rng(3)
    for i in range(700):
        t = i * 1e-3
        sample = tau + rng.normal(0, 0.5, 8)
        sample[0] += 30.0
        if t >= 0.05:
            u = t - 0.05
            sample[2] += 8.0 * math.exp(-u / 0.1) * math.sin(2 * math.pi * 12 * u)
        _, status = ctrl.step(t, q, np.zeros(8), sample)
        assert status.mode == ("release" if t >= 0.01 - 1e-9 else "nominal"), status.reason
    assert det.rearms, "never re-armed"
    first = det.rearms[0]
    # the ringing's envelope 8 exp(-u / 0.1) falls below the 1 N tolerance at u = 0.21 s
    assert 0.05 + 0.15 < first < 0.05 + 0.45, first
