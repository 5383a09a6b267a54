"""The controlled stop's yielding and its brakes (issue 13 §4: within t_max and the SFW
during every stop; docs/control.md#stops).

The rate law is checked against its definition with the winch model's numbers (the
cable's stiffness ES / L0), the yield tensions against the documented rule, and the
closed loop on the realistic plant against the same run with the brakes engaged at
rest (the behaviour before): the spring-back after an impact took a cable past t_max
there, and does not with the yielding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cdpr_ws.control import (
    SLACK_WIND_SPEED,
    TABLE1_GAINS,
    WIND_BACK_SPEED,
    WIND_BACK_TIME,
    YIELD_HEADROOM,
    YIELD_TIME,
    Controller,
    ControllerConfig,
)
from cdpr_ws.drive import home_pose
from cdpr_ws.errors import InputError
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Hold

from .test_control import _Flag, _reference_torque

RATE_LAW = {"yield_confirm_samples": 0}
"""The rate-law tests feed one cable's reading with the others at their distribution:
one sensor's word, which the stop now refuses to pay out on (the equilibrium gate,
tests/test_control_fsm.py); they switch the gate off to pin the law itself."""


def _on(craft, tau, cable, value=None):
    """tau with cable (1..m) reading ``value`` (a dict {cable: value} for several)."""
    out = tau.copy()
    for k, v in ({cable: value} if not isinstance(cable, dict) else cable).items():
        out[k - 1] = v
    return out


def _stopped(craft, **cfg):
    """A controller holding CRAFT's home pose, stopped at t = 0.01 s by a flag on
    cable 2 with the nominal tensions measured; (ctrl, q, tau_nominal, t)."""
    ctrl = Controller(
        craft,
        Hold(home_pose(craft)),
        ControllerConfig(**{**RATE_LAW, **cfg}),
        detector=_Flag(2, 0.01),
    )
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, home_pose(craft)).tau[0]
    for i in range(10):  # one call per period (the watchdog)
        ctrl.step(i * 1e-3, q, np.zeros(8), tau + 0.01 * i)
    _, status = ctrl.step(0.01, q, np.zeros(8), tau)
    assert status.mode == "stop" and not status.brake
    return ctrl, q, tau, 0.01


def _stiffness_rate(ctrl, q, cable, over):
    """d(pay)/dt [rad/s] by the documented law: the excess over the stiffness ES / L0,
    as length over YIELD_TIME, in drum angle."""
    w = ctrl.winch
    l0 = w.length_zero[cable] - w.drum_radius[cable] * q[cable]
    k = w.es / l0  # [N/m]
    return over / k / YIELD_TIME / w.drum_radius[cable]


def test_an_overloaded_cable_is_paid_out_at_the_documented_rate(craft):
    ctrl, q, tau, t = _stopped(craft)
    dt = ctrl.config.dt
    y = craft.t_max[4] - YIELD_HEADROOM  # cable 5, not flagged, decelerating: near t_max
    tm = _on(craft, tau, 5, y + 3.0)
    _, s0 = ctrl.step(t + dt, q, np.zeros(8), tm)
    _, s1 = ctrl.step(t + 2 * dt, q, np.zeros(8), tm)
    dq = s1.q_d - s0.q_d  # the target angle moves by -dt * rate on cable 5 only
    expected = -dt * _stiffness_rate(ctrl, q, 4, 3.0)
    assert dq[4] == pytest.approx(expected, rel=1e-9)
    assert expected < 0  # paid out: a smaller drum angle is a longer cable
    others = np.delete(dq, 4)  # the others, moved along the null space, stay below theirs
    np.testing.assert_allclose(others, 0.0, atol=1e-12)
    assert not s1.brake


@pytest.mark.parametrize(
    ("flagged_at", "yields_at"),
    [(12.0, 12.0), (20.0, 15.0), (3.0, 7.5)],  # within, capped at +margin, floored at half
)
def test_a_flagged_cable_yields_from_the_tension_it_was_flagged_at(craft, flagged_at, yields_at):
    """A flagged cable's yield tension: the tension it was flagged at, within [tau_ff +
    margin / 2, tau_ff + margin] (no admissible-tension table on the stub detector).
    It yields above that, not below; an unflagged cable at the same excess over its
    distribution holds while decelerating (its yield tension: t_max - YIELD_HEADROOM)."""
    cfg = ControllerConfig(**RATE_LAW)
    assert cfg.stop_yield_margin == 15.0
    ctrl = Controller(craft, Hold(home_pose(craft)), cfg, detector=_Flag(2, 0.01))
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, home_pose(craft)).tau[0]
    dt = ctrl.config.dt
    for i in range(10):  # one call per period (the watchdog)
        ctrl.step(i * dt, q, np.zeros(8), tau + 0.01 * i)
    at = _on(craft, tau, 2, tau[1] + flagged_at)
    ctrl.step(0.01, q, np.zeros(8), at)  # the stop, with cable 2 measured at tau + x
    # cable 6: not flagged, far below t_max - YIELD_HEADROOM
    below = _on(craft, tau, {2: tau[1] + yields_at - 1.0, 6: tau[5] + yields_at + 1.0})
    _, s0 = ctrl.step(0.01 + dt, q, np.zeros(8), below)
    _, s1 = ctrl.step(0.01 + 2 * dt, q, np.zeros(8), below)
    np.testing.assert_allclose(s1.q_d - s0.q_d, 0.0, atol=1e-12)
    above = _on(craft, tau, 2, tau[1] + yields_at + 1.0)
    _, s2 = ctrl.step(0.01 + 3 * dt, q, np.zeros(8), above)
    _, s3 = ctrl.step(0.01 + 4 * dt, q, np.zeros(8), above)
    rate = _stiffness_rate(ctrl, q, 1, 1.0)
    assert (s3.q_d - s2.q_d)[1] == pytest.approx(-dt * rate, rel=1e-9)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-72.0, 60.0), min_size=5, max_size=60))
@example([40.0, 40.0, 20.0, -70.0, -70.0, -70.0, -30.0, -30.0])  # paid out, slack, taut
def test_the_paid_out_length_stays_within_its_bounds(craft, excesses):
    """Whatever the tensions (0-132 N on cable 5: slack readings included), the
    paid-out length is >= 0 (never wound in beyond the path) and <= stop_yield_length;
    below the yield tension (by 2 N) and taut it is wound back by exactly dt (pay /
    WIND_BACK_TIME + WIND_BACK_SPEED) per period; slack (at most half its distribution)
    by the same, but at SLACK_WIND_SPEED at most (so it comes taut gently). The
    disagreement check is off: one slack reading with the others at their distribution
    is, to it, a sensor fault (this test pins the wind-back law)."""
    cfg = {"stop_yield_length": 0.05, "disagreement_samples": 0}
    ctrl, q, tau, t = _stopped(craft, **cfg)
    dt = ctrl.config.dt
    rd = ctrl.winch.drum_radius[4]
    y = craft.t_max[4] - YIELD_HEADROOM
    prev = ctrl.step(t + dt, q, np.zeros(8), tau)[1].q_d[4]
    pay = 0.0
    for i, ex in enumerate(excesses):
        tm = tau.copy()
        tm[4] = y + ex
        s = ctrl.step(t + (i + 2) * dt, q, np.zeros(8), tm)[1]
        new_pay = pay + (prev - s.q_d[4]) * rd  # [m]
        assert -1e-12 <= new_pay <= cfg["stop_yield_length"] + 1e-12
        if ex < -2.0 and tm[4] > 0.5 * s.tau_ff[4]:
            wound = max(pay * (1.0 - dt / WIND_BACK_TIME) - dt * WIND_BACK_SPEED, 0.0)
            assert new_pay == pytest.approx(wound, abs=1e-12)
        elif ex < -2.0:  # slack: wound back too, at SLACK_WIND_SPEED at most
            speed = min(pay / WIND_BACK_TIME + WIND_BACK_SPEED, SLACK_WIND_SPEED)
            assert new_pay == pytest.approx(max(pay - dt * speed, 0.0), abs=1e-12)
        elif -2.0 <= ex <= 0.0:
            assert new_pay == pytest.approx(pay, abs=1e-12)
        pay, prev = new_pay, s.q_d[4]


def test_config_rejects_bad_stop_fields():
    for name, value in (
        ("stop_yield_margin", -1.0),
        ("stop_yield_margin", math.nan),
        ("stop_yield_margin", 3.0),  # half of it must exceed the 2 N wind-back hysteresis
        ("stop_yield_length", 0.0),
        ("stop_hold", -0.1),
        ("stop_brake_timeout", -1.0),
    ):
        with pytest.raises(InputError, match=name):
            ControllerConfig(**{name: value})
    ControllerConfig(stop_yield_margin=math.inf, stop_brake_timeout=math.inf)


def test_brakes_wait_for_the_cables_to_be_wound_back(craft):
    # an overload after the hold: the brakes stay off while the cable is paid out, and go
    # on once it is wound back (within 1 mm) and the tensions have settled
    ctrl, q, tau, t = _stopped(craft)
    cfg = ctrl.config
    dt = cfg.dt
    tm = tau.copy()
    tm[4] = craft.t_max[4]  # 5 N over the yield tension for 0.1 s
    i = 1

    def dither(v):  # +-0.1 N: the stuck-sensor check runs during the stop too
        return v + (0.1 if i % 2 else -0.1)

    while i * dt < 0.1:
        assert not ctrl.step(t + i * dt, q, np.zeros(8), dither(tm))[1].brake
        i += 1
    t_overload = t + i * dt
    braked = None
    while (t + i * dt) < 20.0:
        status = ctrl.step(t + i * dt, q, np.zeros(8), dither(tau))[1]
        if status.brake:
            braked = t + i * dt
            break
        i += 1
    assert braked is not None, status.reason
    assert "settled and braked" in status.reason
    # the wind-back of the paid-out length p takes WIND_BACK_TIME ln(1 + p / (v T)) to
    # 0 (v = WIND_BACK_SPEED), a little less to 1 mm
    rd = ctrl.winch.drum_radius[4]
    p = 0.1 * _stiffness_rate(ctrl, q, 4, YIELD_HEADROOM) * rd  # [m]
    v, big_t = WIND_BACK_SPEED, WIND_BACK_TIME
    wind = big_t * math.log((p + v * big_t) / (1e-3 + v * big_t))
    assert p > 2e-3 and braked - t_overload > wind - 0.01
    assert braked - t < cfg.stop_brake_timeout


def _impact(craft, seed, extra=None):
    """Impact ``seed`` on the realistic plant, the tolerant detector, reaction stop."""
    from dataclasses import replace

    from cdpr_ws.experiments import Bench, BenchConfig, run_one
    from cdpr_ws.sim import PlantConfig, mismatch_preset

    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    cfg = BenchConfig(
        detector="tolerant", detector_contact="reachable", plant=plant, controller=extra
    )
    return run_one(Bench(craft, cfg), "impacts", seed, side="below")


@pytest.mark.parametrize("seed", [3, 8, 11, 13])
def test_the_spring_back_after_an_impact_stays_below_t_max(craft, seed):
    """Impacts on the realistic plant (seeds 3, 8, 11, 13: 16.9, 11.4, 13.1 and 14.5 N,
    the largest of seeds 0-13) detected and stopped; the hand lets go and the platform
    springs back. With the yielding every true tension of the stop stays below t_max and
    the plant's pose in the SFW (issue 21 §8: several seeds, not one)."""
    now = _impact(craft, seed)
    assert now.stop_reason.startswith("collision"), now.stop_reason
    assert now.stop_tension_excess < 0.0 and now.stop_sfw_margin > 0.0


def test_braking_at_rest_after_impact_13_went_past_t_max(craft):
    """The negative control of the test above: braked at rest (the stop before,
    ``stop_yield_margin=inf`` and the brakes on 0.3 s after rest) seed 13's spring-back
    drives a cable past t_max."""
    before = _impact(craft, 13, {"stop_yield_margin": math.inf, "stop_brake_timeout": 0.3})
    assert before.stop_reason.startswith("collision")
    assert before.stop_tension_excess > 1.0


def test_a_yielding_cable_tracks_its_paid_out_target_with_its_integrator_frozen(craft):
    """While cable 5 yields: e = q_d(reported) - q on every cable; cable 5's torque is
    Eq. 20 (tests/test_control.py's independent one) with the target q_d - pay and its
    rate, the friction compensation at the measured drum rate, and cable 5's integral
    frozen while the others' go on."""
    ctrl, q, tau, t = _stopped(craft)
    dt = ctrl.config.dt
    rd = ctrl.winch.drum_radius
    tm = tau.copy()
    tm[4] = craft.t_max[4] - YIELD_HEADROOM + 4.0
    q_meas = q + 1e-4  # an angle error, so the integrals move
    q_dot = np.full(8, 0.02)
    pose = home_pose(craft)
    d = craft.drive
    band = ctrl.config.friction_band

    def fric(v):
        return d.coulomb_friction * np.clip(v / band, -1, 1) + d.viscous_friction * v

    for i in range(1, 4):
        ie_before = ctrl._ie.copy()
        torque, s = ctrl.step(t + i * dt, q_meas, q_dot, tm)
        np.testing.assert_allclose(s.e, s.q_d - q_meas, atol=1e-12)
        assert ctrl._ie[4] == ie_before[4]  # frozen
        assert np.all(ctrl._ie[:4] != ie_before[:4])
        rate = _stiffness_rate(ctrl, q_meas, 4, 4.0)
        pay = i * dt * rate
        q_in, qd_in = q_meas.copy(), q_dot.copy()
        q_in[4] += pay
        qd_in[4] += rate
        gate_ie = ie_before.copy()
        ref, _ = _reference_torque(
            craft, ctrl, pose, np.zeros(6), np.zeros(6), q_in, qd_in, gate_ie, s.tau_ff
        )
        # the reference integrates every cable: cable 5's frozen integral differs by
        # K_i I_m e dt; compare cable 5 with the frozen integral
        e5 = s.e[4]
        ref5 = ref[4] - d.motor_inertia[4] * TABLE1_GAINS[2] * e5 * dt
        ref5 += fric(q_dot[4]) - fric(qd_in[4])
        assert torque[4] == pytest.approx(
            np.clip(ref5, -ctrl.torque_limit, ctrl.torque_limit), rel=1e-6, abs=1e-9
        )
        assert pay * rd[4] > 0


def test_a_distribution_near_t_max_does_not_yield(craft):
    """At a pose whose tension distribution loads cable 4 to 73.4 N (within
    YIELD_HEADROOM of t_max = 80 N), a stop with the nominal tensions measured pays out
    no cable and brakes as soon as it may: a cable yields only above min(tau_ff +
    margin / 2, t_max), never at its normal load."""
    pose = np.array([0.5, 2.129316, 2.05, 0.0, 0.0, 0.0])
    tau = solve_tensions(craft, pose).tau[0]
    assert craft.t_max[3] - YIELD_HEADROOM < tau.max() < craft.t_max[3]
    cfg = ControllerConfig()
    ctrl = Controller(craft, Hold(pose), cfg, detector=_Flag(8, 0.01))
    q = ctrl.initial_angles()
    for i in range(10):  # one call per period (the watchdog)
        ctrl.step(i * cfg.dt, q, np.zeros(8), tau + 0.01 * i)
    q_d0 = None
    t, status, i = 0.01, None, 0
    while t < 3.0:
        i += 1  # a +-0.1 N dither: the stuck-sensor check runs during the stop too
        _, status = ctrl.step(t, q, np.zeros(8), tau + (0.1 if i % 2 else -0.1))
        if status.brake:
            break
        q_d0 = status.q_d if q_d0 is None else q_d0
        np.testing.assert_allclose(status.q_d, q_d0, atol=1e-12)  # nothing paid out
        t = round(t + cfg.dt, 6)
    assert status.brake and "settled and braked" in status.reason
    earliest = 0.01 + cfg.stop_decel + cfg.stop_hold
    assert t <= earliest + cfg.settle_time + 0.01


def test_a_sensor_offset_in_closed_loop_is_not_paid_out(craft):
    """Closed loop, realistic plant: cable 4's tension sensor reads +50 N from t = 3 s
    on the paper circle (inside the plausible range; the detector takes it for a
    collision). The stop must not pay that cable out on its word: the witness refuses
    the yield and the sensor fault brakes. A version of the witness that only counted
    its verdict at rest (tried in review of issue 21 §3) paid cable 4 out by the whole
    1 m stop_yield_length here, the platform 213 mm off its path."""
    from dataclasses import replace

    from cdpr_ws.experiments import Bench, BenchConfig
    from cdpr_ws.experiments import _StopProbe as StopProbe
    from cdpr_ws.sim import PlantConfig, SensorFault, mismatch_preset, simulate

    plant = replace(PlantConfig(), **mismatch_preset("realistic"))
    bench = Bench(craft, BenchConfig(plant=plant))
    ctrl = bench.controller(bench.circle, "stop", ("offset", 4))
    duration = 4.0
    probe = StopProbe(ctrl, round(duration / ctrl.config.dt) + 2, 0.0, duration)
    fault = SensorFault("offset", cable=4, t_start=3.0, value=50.0)
    res = simulate(craft, ctrl, duration, plant=bench.plant(ctrl.winch), faults=[fault],
                   seed=4, until=probe)  # fmt: skip
    assert res.stop_time is not None and res.stop_time >= 3.0  # it did react
    paid = probe.pay[: res.t.size] * np.asarray(ctrl.winch.drum_radius)
    assert paid.max() <= 1e-3  # [m]: not paid out
    after = res.t >= 3.0
    off = np.linalg.norm(res.pose[after, :3] - res.x_d[after, :3], axis=1)
    assert off.max() <= 0.05  # [m]: the platform stays near its path
    assert "not paid out on its word" in ctrl._reason
