"""The reaction's state machine, driven through the public ``step`` (issue 21 §1, §4-§6,
§8): one test per transition of the table, faults injected during a stop, the watchdog,
the restart.

Measurements are synthetic and consistent: the tensions of the distribution plus a
null-space vector (a load that the platform's equilibrium balances, as a hand on a
cable leaves it), a +-0.1 N alternating dither so that no sensor is stuck, one call
per period.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cdpr_ws.control import (
    REARM_CONFIRM_TIME,
    REARM_RESUME_TIME,
    TABLE,
    Controller,
    ControllerConfig,
)
from cdpr_ws.drive import home_pose
from cdpr_ws.model import get_model
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Hold

from .test_control_stop_support import hand

DT = 1e-3


class Flag:
    """A detector stub: flags ``cable`` (1..m) at the times in ``times`` [s] (one period
    each, or latched from the first with ``latch``)."""

    def __init__(self, cable: int, times, latch: bool = True):
        self.cable, self.times, self.latch = cable, list(times), latch
        self.fired = False

    def update(self, tau_measured, tau_ff, t):
        flags = np.zeros(8, dtype=bool)
        if self.latch:
            flags[self.cable - 1] = bool(self.times) and t >= self.times[0] - 1e-9
        else:
            flags[self.cable - 1] = any(abs(t - s) < 0.5 * DT for s in self.times)
        self.fired = self.fired or bool(flags.any())
        self.below = ~flags  # the unlatched decision (the stub's flags are that)
        return flags

    def reset(self):
        if self.latch and self.fired:
            self.times = []  # a reset after a flag clears it (not the constructor's)

    def rearm(self):
        pass


def consistent(robot, pose, tau, cable, value=None):
    """Tensions [N] with cable (1..m) at ``value`` (or ``cable`` a dict {cable: value},
    at most two) and the others moved along the null space of W(pose), so that
    W tau + w_g stays as it was (minimum-norm change)."""
    want = {cable: value} if value is not None else dict(cable)
    w = get_model(robot).wrench_matrix(pose)[0]
    _, _, vt = np.linalg.svd(w)
    null = vt[6:].T  # (m, 2)
    rows = [k - 1 for k in want]
    d = np.array([want[k] - tau[k - 1] for k in want])
    lam = np.linalg.lstsq(null[rows], d, rcond=None)[0]
    out = tau + null @ lam
    for k, v in want.items():
        out[k - 1] = v
    return out


class Rig:
    """A controller holding ``pose`` and the inputs of a healthy robot there."""

    def __init__(self, robot, pose=None, detector=None, follow=False, **cfg):
        self.robot = robot
        self.follow = follow  # the drums follow the desired angles (an ideal plant)
        self.pose = home_pose(robot) if pose is None else np.asarray(pose, dtype=float)
        self.ctrl = Controller(robot, Hold(self.pose), ControllerConfig(**cfg), detector=detector)
        self.q = self.ctrl.initial_angles()
        self.tau = solve_tensions(robot, self.pose).tau[0]
        self.t = 0.0
        self.n = 0
        self.seen: list[tuple[str, str, str]] = []
        self.ctrl.fsm.on_change = lambda a, e, b: self.seen.append((a, e, b))
        self.status = None
        self.torque = None

    def step(self, tau=None, q=None, t=None, q_dot=None):
        tm = (self.tau if tau is None else np.asarray(tau, dtype=float)).copy()
        tm += 0.1 if self.n % 2 else -0.1  # dither: no sensor is stuck
        self.n += 1
        if t is not None:
            self.t = t
        q_dot = np.zeros(8) if q_dot is None else q_dot
        if q is None and self.follow and self.status is not None:
            if np.isfinite(self.status.q_d).all():
                q_dot = (self.status.q_d - self.q) / DT
                self.q = self.status.q_d.copy()
        self.torque, self.status = self.ctrl.step(self.t, self.q if q is None else q, q_dot, tm)
        self.t = round(self.t + DT, 9)
        return self.status

    def until(self, state, limit=10.0, **kw):
        """Step until ``status.state == state`` (at most ``limit`` s)."""
        end = self.t + limit
        while self.t < end:
            if self.step(**kw).state == state:
                return self.status
        raise AssertionError(f"not {state} after {limit} s: {self.status.state}, {self.seen}")


def _release_rig(robot, det):
    """A release controller at RELEASE_POSE whose drums follow their desired angles, a
    hand on cable 1 (20 N over plan: a release needs a cable above its plan)."""
    from cdpr_ws.experiments import RELEASE_POSE

    rig = Rig(robot, pose=RELEASE_POSE, detector=det, follow=True, reaction="release")
    rig.tau = hand(robot, rig.pose, rig.tau, 1, rig.tau[0] + 20.0)
    return rig


def _stop_run(robot, **cfg):
    rig = Rig(robot, detector=Flag(2, [0.05]), **cfg)
    rig.until("stop_decel")
    return rig


# ----------------------------------------------------------------------- scenarios
def _scenario_stop(robot):
    """Start, a collision stop, its whole sequence, a restart, back to nominal."""
    rig = _stop_run(robot)
    assert not rig.status.brake and rig.status.mode == "stop"
    rig.until("braked")
    assert rig.status.brake and np.all(rig.torque == 0.0)
    assert "settled and braked" in rig.status.reason
    rig.ctrl.rearm()
    rig.until("rearm_wind_in")
    rig.until("nominal", limit=REARM_RESUME_TIME + 1.0)
    assert rig.status.mode == "nominal" and not rig.status.brake
    return rig


def _timeout_run(robot, hold, timeout):
    """A hand keeps cable 5 over its yield tension (paid out to stop_yield_length, it
    cannot give more; the drums follow): braked at the timeout, not settled."""
    rig = _stop_run(robot, stop_hold=hold, stop_brake_timeout=timeout, stop_yield_length=1e-4)
    rig.follow = True
    over = hand(robot, rig.pose, rig.tau, 5, rig.tau[4] + 20.0)
    rig.until("braked", tau=over)
    assert "timeout" in rig.status.reason and "not settled" in rig.status.reason
    return rig


def _scenario_timeout_in_hold(robot):
    """The timeout (0.2 s) before stop_hold (0.5 s) is over: (stop_hold, timeout)."""
    return _timeout_run(robot, 0.5, 0.2)


def _scenario_timeout_in_verify(robot):
    """stop_hold 0.1 s, then not quiet until the timeout 0.3 s: (stop_verify, timeout)."""
    return _timeout_run(robot, 0.1, 0.3)


def _scenario_resume_stop(robot):
    """A collision flagged while a restart's trajectory comes back to speed: braked at
    once (resume, stop1), not a controlled stop along the path."""
    det = Flag(2, [0.05])
    rig = Rig(robot, detector=det)
    rig.until("braked")
    rig.ctrl.rearm()
    rig.until("resume", limit=REARM_CONFIRM_TIME + 2.0)
    det.times, det.fired = [round(rig.t + 0.01, 9)], False
    rig.until("braked")
    assert rig.status.fault == "collision" and ("resume", "stop1", "braked") in rig.seen
    return rig


def _scenario_misaligned(robot):
    """The first period after reset() finds cable 3 paid out by 5 mm: the restart."""
    rig = Rig(robot)
    q = rig.q.copy()
    q[2] -= 5e-3 / rig.ctrl.winch.drum_radius[2]
    s = rig.step(q=q)
    assert s.state == "rearm_confirm" and s.brake
    return rig


def _scenario_release(robot):
    """A release in place, its sequence to paused, a second release, a second
    collision on another cable once the detector is re-armed in the hold (stop)."""
    det = Flag(1, [0.05, 2.5, 2.9], latch=False)
    rig = _release_rig(robot, det)
    rig.until("release_decel")
    rig.until("paused")
    rig.until("release_hold")
    det.cable = 2  # re-armed in the hold from 0.275 s after it began (at 2.6 s)
    rig.until("braked")
    assert "while releasing cable 1" in rig.status.reason
    return rig


def _scenario_paused_stop(robot):
    """Paused after a release, the hand gone and every cable 2 N below its plan: a flag
    then names no cable above plan, it cannot be released: braked at once (paused,
    stop1), the motion being at rest already."""
    det = Flag(1, [0.05], latch=False)
    rig = _release_rig(robot, det)
    rig.until("paused")
    rig.tau = solve_tensions(robot, rig.pose).tau[0] - 2.0
    det.times = [round(rig.t + 0.3, 9)]
    rig.until("braked")
    assert "cannot isolate it" in rig.status.reason
    return rig


PAY_TIME = 0.25  # [s] a hand pulls cable off a released drum (within the 0.35 s hold)


def _wind_in_rig(robot, paid=0.05, slack=True):
    """A release in place whose cable 1 is paid out by ``paid`` [m] when the hold ends
    (a hand pulled cable off the backdrivable drum), reading slack (0 N, the others
    balancing the platform) or still taut: the rig in its first ``release_wind_in``
    period, the drums held where they are."""
    rig = _release_rig(robot, Flag(1, [0.05], latch=False))
    rig.until("release_hold")
    rig.follow = False
    if slack:
        rig.tau = consistent(robot, rig.pose, solve_tensions(robot, rig.pose).tau[0], 1, 0.0)
    rd = rig.ctrl.winch.drum_radius[0]
    q0 = rig.q.copy()
    n = round(PAY_TIME / DT)
    for i in range(1, n + 1):  # a quintic payout, the encoder's rate agreeing
        u = i / n
        rig.q = q0.copy()
        rig.q[0] -= paid / rd * u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
        rate = np.zeros(8)
        rate[0] = -paid / rd * 30.0 * u * u * (1.0 - u) ** 2 / PAY_TIME
        assert rig.step(q_dot=rate).state == "release_hold"
    rig.until("release_wind_in")
    return rig


def _scenario_wind_in(robot):
    """The hold over with cable 1 paid out by 50 mm: wound back (release_hold,
    hold_over_slack), then restored (release_wind_in, wound_in) and paused."""
    rig = _wind_in_rig(robot)
    rig.follow = True
    rig.until("release_verify")
    rig.until("paused")
    return rig


def _restored_rig(robot, **cfg):
    """A release in place of cable 1, over: the rig in its first ``restored`` period,
    the detector stub firing no more."""
    det = Flag(1, [0.05], latch=False)
    from cdpr_ws.experiments import RELEASE_POSE

    rig = Rig(robot, pose=RELEASE_POSE, detector=det, follow=True, reaction="release", **cfg)
    base = rig.tau.copy()
    rig.tau = hand(robot, rig.pose, base, 1, base[0] + 20.0)
    rig.until("restored")
    return rig, det, base


def _press(det, cable, rig):
    """From now on the stub fires on ``cable`` every period (a hand still there)."""
    det.cable, det.latch, det.times, det.fired = cable, True, [rig.t], False


def _scenario_still_pressed(robot):
    """After the release of cable 1 is restored, a hand on cable 2 (releasable in place
    at RELEASE_POSE) keeps the detector firing: released in turn (restored, release)."""
    rig, det, base = _restored_rig(robot)
    rig.tau = hand(robot, rig.pose, base, 2, base[1] + 20.0)
    _press(det, 2, rig)
    rig.until("release_decel", limit=0.5)
    assert rig.status.released == 2
    assert "still firing" not in rig.status.reason  # the release's own reason
    assert rig.ctrl._restored.events[0][1:] == (1, "2")
    return rig


def _scenario_still_pressed_stop(robot):
    """After the release is restored, every cable 2 N below plan and the stub firing on
    cable 3: no cable above plan, none to release: a stop at rest (restored, stop1),
    its hold and verify, then braked; the desired pose does not move."""
    rig, det, base = _restored_rig(robot)
    rig.tau = base - 2.0
    _press(det, 3, rig)
    x0 = rig.step().x_d.copy()
    rig.until("stop_hold", limit=0.5)  # (at rest: at_rest in the stop's first period)
    assert "still firing" in rig.status.reason and "controlled stop (at rest)" in rig.status.reason
    assert rig.seen[-2:] == [
        ("restored", "stop1", "stop_decel"),
        ("stop_decel", "at_rest", "stop_hold"),
    ]
    xs = [rig.status.x_d.copy()]
    c = rig.ctrl
    paused = c._pause_t - c._shift + 0.5 * c._decel  # the trajectory time at rest
    taus = [c._tau_now]
    while rig.status.state != "braked":
        xs.append(rig.step().x_d.copy())
        taus.append(c._tau_now)
        assert rig.t < 20.0, rig.seen
    assert [e for _, e, _ in rig.seen[-2:]] == ["hold_elapsed", "quiet"]
    assert np.abs(np.array(xs[:-1]) - x0).max() < 1e-12  # (the last period: braked)
    # the trajectory time stayed where it paused (a Hold's pose would hide a jump)
    assert np.abs(np.array(taus[:-1]) - paused).max() < 1e-12
    c.rearm()  # a restart resumes from there
    rig.step()
    assert c._restart.tau_rest == pytest.approx(paused, abs=1e-12)
    return rig


SCENARIOS = {
    "still_pressed": _scenario_still_pressed,
    "still_pressed_stop": _scenario_still_pressed_stop,
    "wind_in": _scenario_wind_in,
    "stop": _scenario_stop,
    "timeout_in_hold": _scenario_timeout_in_hold,
    "timeout_in_verify": _scenario_timeout_in_verify,
    "resume_stop": _scenario_resume_stop,
    "misaligned": _scenario_misaligned,
    "release": _scenario_release,
    "paused_stop": _scenario_paused_stop,
}


@pytest.fixture(scope="module")
def observed(craft):
    """Every transition each scenario took: {(state, event): next}."""
    seen = {}
    for run in SCENARIOS.values():
        for a, e, b in run(craft).seen:
            seen[(a, e)] = b
    return seen


def _fault_in(robot, state):
    """Drive a rig into ``state`` and inject a NaN tension there; the rig."""
    if state == "start":
        rig = Rig(robot)
    elif state == "nominal":
        rig = Rig(robot)
        rig.until("nominal")
    elif state.startswith("stop_"):
        rig = _stop_run(robot)
        # a hand on cable 5 (over its yield tension at rest) keeps the stop from being
        # quiet: stop_verify lasts, not one period
        pushed = hand(robot, rig.pose, rig.tau, 5, rig.tau[4] + 20.0)
        rig.follow = state == "stop_verify"  # (the drums pay out as the stop yields)
        rig.until(state, tau=pushed if state == "stop_verify" else None)
    elif state in ("rearm_confirm", "rearm_wind_in", "resume"):
        rig = _stop_run(robot)
        rig.until("braked")
        rig.ctrl.rearm()
        rig.until(state)
    elif state == "release_wind_in":
        rig = _wind_in_rig(robot)
    else:
        rig = _release_rig(robot, Flag(1, [0.05], latch=False))
        rig.until(state)
    bad = rig.tau.copy()
    bad[3] = math.nan
    rig.step(tau=bad)
    return rig


FAULT_ROWS = sorted(s for (s, e) in TABLE if e == "stop0" and s != "retreat")
OTHER_ROWS = sorted(k for k in TABLE if k[1] != "stop0" and "retreat" not in k)


@pytest.mark.parametrize("state", FAULT_ROWS)
def test_a_fault_in_every_state_brakes_at_once(craft, state):
    """(state, stop0) -> braked: a NaN tension in any state gives zero torque and the
    brakes on in that same period, with a sensor reason."""
    rig = _fault_in(craft, state)
    assert (state, "stop0", "braked") in rig.seen
    assert rig.status.state == "braked" and rig.status.brake
    assert np.all(rig.torque == 0.0)
    assert "non-finite" in rig.status.reason


@pytest.mark.parametrize("row", OTHER_ROWS, ids=lambda r: f"{r[0]}-{r[1]}")
def test_every_transition_is_taken(observed, row):
    """Each row of the table is taken by one of the scenarios, to the table's state."""
    assert row in observed, f"{row} never taken"
    assert observed[row] == TABLE[row][0]


# ----------------------------------------------------------------------- watchdog (§5)
@pytest.mark.parametrize(
    ("dt_next", "text"),
    [
        (0.150, "150 ms since the last period"),
        (0.003, "3 ms since the last period"),
        (-0.001, "went backwards by 1 ms"),
        (0.0, "repeated t"),
    ],
)
def test_clock_gaps_and_repeats_are_watchdog_stops(craft, dt_next, text):
    """A gap over 1.5 periods, a clock going backwards, a repeated t: a category-0
    fault stop of kind watchdog, in the period it happens; 1.5 periods is accepted."""
    rig = Rig(craft)
    for _ in range(3):
        rig.step()
    last = rig.t - DT
    s = rig.step(t=round(last + 0.0015, 9))  # 1.5 periods: still fine
    assert s.state == "nominal", s.reason
    last = rig.t - DT
    s = rig.step(t=round(last + dt_next, 9))
    assert s.fault == "watchdog" and s.state == "braked" and s.brake, s.reason
    assert text in s.reason
    assert np.all(rig.torque == 0.0)


def test_heartbeat_counts_the_periods(craft):
    rig = Rig(craft)
    beats = [rig.step().heartbeat for _ in range(5)]
    assert beats == [1, 2, 3, 4, 5]
    rig.ctrl.reset()
    assert rig.step().heartbeat == 1


def test_encoder_jump_reports_the_real_jump_and_scales_with_the_gap(craft):
    """Without the gap check (a replay), the encoder check spans the gap: a drum that
    turns at its measured rate across 3 ms is fine (its tolerance scales with the gap),
    a 0.5 rad jump is an encoder fault whose reason reports 0.5 rad (it read 0 rad
    when the previous angle was overwritten first)."""
    ctrl = Controller(craft, Hold(home_pose(craft)), ControllerConfig(watchdog_gap=math.inf))
    q = ctrl.initial_angles()
    tau = solve_tensions(craft, home_pose(craft)).tau[0]
    rate = np.zeros(8)
    rate[2] = 1.0  # [rad/s]
    ctrl.step(0.0, q, rate, tau)
    q1 = q + 0.003 * rate  # 3 ms at 1 rad/s: 3 mrad, what the rate explains
    _, s = ctrl.step(0.003, q1, rate, tau + 0.1)
    assert s.mode == "nominal", s.reason
    q2 = q1.copy()
    q2[5] += 0.5
    _, s = ctrl.step(0.006, q2, rate, tau)
    assert s.fault == "encoder" and "cable 6" in s.reason, s.reason
    assert "changed by 0.5 rad in 3 ms" in s.reason


# ----------------------------------------------------------------- faults in a stop (§4)
def test_a_sensor_offset_during_a_stop_is_not_paid_out(craft):
    """In a stop, cable 5 reads +50 N with the others at their distribution: one sensor's
    word, which the platform's equilibrium contradicts. The cable is not paid out, and
    after yield_confirm_samples it is a sensor fault: braked. Before, the stop paid it
    out by up to stop_yield_length."""
    rig = _stop_run(craft)
    q_d0 = rig.status.q_d.copy()
    bad = rig.tau.copy()
    bad[4] += 50.0
    n = rig.ctrl.config.yield_confirm_samples
    for _ in range(n + 2):
        s = rig.step(tau=bad)
        if s.state == "braked":
            break
        np.testing.assert_allclose(s.q_d, q_d0, atol=1e-12)  # nothing paid out
    assert s.state == "braked" and s.brake
    assert "cable 5" in s.reason and "not paid out on its word" in s.reason


def test_a_hand_on_a_cable_during_a_stop_is_paid_out(craft):
    """The negative control: cable 5 pushed 20 N over its distribution (over its yield
    tension at rest, tau_ff + stop_yield_margin = tau_ff + 15 N) with the others
    balancing it as a bent cable does (the equilibrium of a hand's push): paid out."""
    rig = _stop_run(craft)
    rig.until("stop_hold")  # at rest: the yield tension is tau_ff + stop_yield_margin
    q_d0 = rig.status.q_d.copy()
    pushed = hand(craft, rig.pose, rig.tau, 5, rig.tau[4] + 20.0)
    # the drums move under the law's torques and the cables' tensions (the winch
    # equation): the stop's witness is the tension its drum's dynamics show
    d = craft.drive
    rd = np.asarray(rig.ctrl.winch.drum_radius, dtype=float)
    inertia = np.asarray(d.motor_inertia, dtype=float)
    torque, q_dot = rig.torque, np.zeros(8)
    for i in range(10):
        fric = d.coulomb_friction * np.clip(q_dot / 1e-3, -1.0, 1.0) + d.viscous_friction * q_dot
        q_dot = q_dot + DT * (torque - rd * pushed - fric) / inertia
        rig.q = rig.q + DT * q_dot
        torque, s = rig.ctrl.step(rig.t, rig.q, q_dot, pushed + (0.1 if i % 2 else -0.1))
        rig.t = round(rig.t + DT, 9)
    assert s.mode == "stop" and not s.brake, s.reason
    assert s.q_d[4] < q_d0[4] - 1e-6  # paid out (a smaller angle is a longer cable)


def test_a_tension_step_the_drum_shows_is_not_a_sensor_fault(craft):
    """Cable 5's tension steps by 70 N within one period (campaign seed 1107: a held
    hand's contact that came back on), its sensor reads it and its drum follows the
    winch equation, so the drum's unfiltered tension shows the step at once. The drum
    witness's filter (DRUM_OBSERVER_TIME) lags it by more than the yield's margin
    (max(SENSOR_SHARE x excess, YIELD_FLOOR) = 40 N) for 5 periods. That is no sensor
    fault: the stop does not brake, and once the filter has caught up it pays the cable
    out. Before, it counted the lag as a contradiction and braked on the 5th period
    (seed 1107: the braked drum under the pushing hand then reached 139 N). Only the
    witness is under test: the other cables keep their readings."""
    rig = _stop_run(craft)
    rig.until("stop_hold")
    q_d0 = rig.status.q_d.copy()
    pushed = rig.tau.copy()
    pushed[4] += 70.0
    d = craft.drive
    rd = np.asarray(rig.ctrl.winch.drum_radius, dtype=float)
    inertia = np.asarray(d.motor_inertia, dtype=float)
    torque, q_dot = rig.torque, np.zeros(8)
    n = rig.ctrl.config.yield_confirm_samples
    for i in range(4 * n):
        fric = d.coulomb_friction * np.clip(q_dot / 1e-3, -1.0, 1.0) + d.viscous_friction * q_dot
        q_dot = q_dot + DT * (torque - rd * pushed - fric) / inertia
        rig.q = rig.q + DT * q_dot
        torque, s = rig.ctrl.step(rig.t, rig.q, q_dot, pushed + (0.1 if i % 2 else -0.1))
        rig.t = round(rig.t + DT, 9)
        assert s.fault != "sensor" and not s.brake, (i, s.reason)
    assert s.mode == "stop"
    assert s.q_d[4] < q_d0[4] - 1e-6  # paid out once confirmed


def test_a_stuck_sensor_during_a_stop_brakes(craft):
    """The stuck check runs in every state: cable 3 stuck at 17.25 N during the stop's
    deceleration is a sensor fault after stuck_samples, and the stop brakes (before,
    the check was off while stopping)."""
    rig = _stop_run(craft)
    n = rig.ctrl.config.stuck_samples
    states = []
    for i in range(n + 1):
        stuck = rig.tau + (0.1 if i % 2 else -0.1)
        stuck[2] = 17.25
        _, s = rig.ctrl.step(rig.t, rig.q, np.zeros(8), stuck)
        rig.t = round(rig.t + DT, 9)
        states.append(s.state)
    assert states[: n - 2] == ["stop_decel"] * (n - 2)
    assert s.state == "braked" and "cable 3 stuck at 17.25 N" in s.reason, s.reason
    assert s.fault == "collision" and "braked at t" in s.reason  # appended to the stop


# ----------------------------------------------------------------------- restart (§6)
def test_restart_winds_in_at_a_bounded_rate(craft):
    """A drum 5 mm off its path at the first period: brakes on and zero torque for
    REARM_CONFIRM_TIME, then the target moves to the path at REARM_WIND_SPEED (never a
    step), then the trajectory resumes."""
    from cdpr_ws.control import REARM_WIND_SPEED

    rig = _scenario_misaligned(craft)
    q = rig.q.copy()
    rd = rig.ctrl.winch.drum_radius[2]
    q[2] -= 5e-3 / rd
    n_confirm = 0
    while True:
        s = rig.step(q=q)
        if s.state != "rearm_confirm":
            break
        assert s.brake and np.all(rig.torque == 0.0)
        n_confirm += 1
    assert n_confirm * DT == pytest.approx(REARM_CONFIRM_TIME, abs=2 * DT)
    targets = []  # (the period that confirmed the sensors has the brakes still on)
    rig.q, rig.follow = q, True  # the drums follow the target from here
    while s.state == "rearm_wind_in":
        s = rig.step()
        targets.append(s.q_d[2])
    steps = np.diff(targets) * rd  # [m] of cable per period
    assert np.all(np.abs(steps) <= REARM_WIND_SPEED * DT * (1 + 1e-9))
    assert len(targets) * DT > 0.9 * 5e-3 / REARM_WIND_SPEED  # it took ~0.5 s
    assert s.state == "resume"


# -------------------------------------------------- a release's wind-in (docs/control.md#wind-in)
def _wind_targets(rig):
    """Cable 1's target [rad] and its measured tension [N] over the wind-in (the drums
    following their targets), until the fall begins; the rig then in release_verify."""
    rig.follow = True
    targets = [rig.status.q_d[0]]
    while rig.status.state == "release_wind_in":
        targets.append(rig.step().q_d[0])
    assert rig.status.state == "release_verify"
    return np.array(targets)


@settings(max_examples=6, deadline=None)
@given(paid=st.floats(0.002, 0.25), slack=st.booleans())
@example(paid=0.05, slack=True)
@example(paid=0.05, slack=False)
def test_a_paid_out_cable_is_wound_back_at_a_bounded_speed(craft, paid, slack):
    """A released cable off its path by ``paid`` when the hold ends is never wound in
    at once (the fall's corrector would, at the torque limit): its target moves from
    the drum onto the path monotonically, at most WIND_IN_SPEED of cable per second,
    and at most SLACK_WIND_SPEED once taut or within WIND_IN_NEAR of the path; it takes
    the time those speeds give; then the fall starts from its beginning (s = 1)."""
    from cdpr_ws.control import SLACK_WIND_SPEED, WIND_IN_NEAR, WIND_IN_SPEED

    rig = _wind_in_rig(craft, paid, slack)
    rd = rig.ctrl.winch.drum_radius[0]
    path = rig.ctrl._last.q_d[0] + rig.ctrl._release.wind.offset  # (the first period's)
    targets = _wind_targets(rig)
    steps = np.diff(targets) * rd  # [m] of cable per period, positive: wound in
    assert np.all(steps >= -1e-12)
    assert np.all(steps <= WIND_IN_SPEED * DT * (1 + 1e-9))
    near = np.abs(path - targets[:-1]) * rd <= WIND_IN_NEAR
    if not slack:
        near[:] = True
    assert np.all(steps[near] <= SLACK_WIND_SPEED * DT * (1 + 1e-9))
    assert abs(targets[-1] - path) * rd < 1e-6
    fast = max(paid - WIND_IN_NEAR, 0.0) if slack else 0.0
    expected = fast / WIND_IN_SPEED + (paid - fast) / SLACK_WIND_SPEED
    assert (targets.size - 1) * DT == pytest.approx(expected, abs=3 * DT)
    assert rig.status.s == pytest.approx(1.0, abs=0.02)  # the fall's first period


def test_a_cable_on_its_path_is_not_wound(craft):
    """A drum within REARM_ALIGNED of its path when the hold ends goes straight to the
    fall (release_hold, hold_over): a wind-in is for a paid-out cable only."""
    seen = _scenario_release(craft).seen
    assert ("release_hold", "hold_over", "release_verify") in seen
    assert not any(e == "hold_over_slack" for _, e, _ in seen)


# ------------------------------------------------------- a slack cable under a contact (§4)
def test_a_slack_reading_during_a_contact_is_not_a_sensor_fault(craft):
    """Cable 6 reads 0.5 N (slack) while its drum implies ~56 N (a pose near its anchor,
    where the equilibrium too says the sensor reads low; at home it carries 24 N, below
    ``disagreement_tension``, and no reading disagrees). In nominal motion, with
    no contact, that is a tension/encoder disagreement after disagreement_samples (the
    negative control); in a collision stop it is a slack cable (monitor.CONTACT_SLACK:
    a hand moves the platform off the desired pose, where both witnesses are computed),
    held for 3x as long without a fault. The other checks stay on: a NaN still brakes."""
    n = ControllerConfig().disagreement_samples
    pose = np.array([3.0, 3.08, 1.85, 0.0, 0.0, 0.0])
    nominal = Rig(craft, pose=pose, detector=Flag(1, []))  # (no flag: the fault alone)
    assert nominal.tau[5] > 50.0
    slack = nominal.tau.copy()
    slack[5] = 0.5
    for _ in range(n + 5):
        s = nominal.step(tau=slack)
        if s.state == "braked":
            break
    assert s.fault == "sensor" and "cable 6 disagrees with its encoder" in s.reason

    rig = _stop_run(craft, pose=pose, stop_hold=5.0)
    for _ in range(3 * n):
        s = rig.step(tau=slack)
    assert s.state == "stop_hold" and not s.brake, s.reason
    bad = slack.copy()
    bad[3] = math.nan
    assert rig.step(tau=bad).state == "braked"


# ------------------------------------------------------------- restored: still pressed
def test_a_cable_still_firing_after_the_restore_is_not_a_transient(craft):
    """The hand stays on the released cable 1 (the stub fires on it): the reaction
    takes the isolation's runner-up, not cable 1 again, and only after
    still_pressed_time of firing without a break. Here the runner-up is cable 1's
    length partner 5, outside RSFW_5 at RELEASE_POSE: a stop at rest that names it."""
    rig, det, _ = _restored_rig(craft)
    t0 = rig.t
    _press(det, 1, rig)
    while rig.step().state == "restored":
        assert rig.t < t0 + 0.5
    order = np.argsort(rig.ctrl.isolation_misfit)
    assert order[0] == 0 and order[1] == 4  # cable 1 named, its partner 5 next
    assert rig.status.state == "stop_hold" and rig.status.released == 0
    assert "collision on cable 5" in rig.status.reason and "outside RSFW_5" in rig.status.reason
    cfg = rig.ctrl.config
    assert rig.t - t0 == pytest.approx(cfg.still_pressed_time + DT, abs=1.5 * DT)


def test_a_break_in_the_firing_restarts_the_count(craft):
    """Fired for 0.09 s, a 1-period break, 0.09 s again: no reaction yet (0.1 s)."""
    rig, det, _ = _restored_rig(craft, rearm_timeout=5.0, settle_time=5.0)
    t0 = rig.t
    det.latch = False
    det.cable = 2
    det.times = [round(t0 + i * DT, 9) for i in range(181) if i != 90]
    for _ in range(181):
        assert rig.step().state == "restored"


def test_no_re_arm_while_a_cable_fires(craft):
    """rearm_timeout (0.2 s) passes with cable 2 firing: the detector is not re-armed
    (the hand would become its baseline) while still_pressed_time is longer; with
    still_pressed_time 0 (off) it is, as before."""
    rig, det, _ = _restored_rig(craft, rearm_timeout=0.2, still_pressed_time=5.0)
    _press(det, 2, rig)
    for _ in range(1000):
        assert rig.step().state == "restored"
    det.times = []  # the hand leaves: re-armed at once (the timeout has passed)
    assert rig.step().state == "paused"
    rig, det, _ = _restored_rig(craft, rearm_timeout=0.2, still_pressed_time=0.0)
    _press(det, 2, rig)
    rig.until("paused", limit=0.3)


def test_firing_now_is_the_unlatched_decision(craft):
    """firing_now reads the detector's present decision: a flag latches, firing_now
    falls back once the residual is below the threshold again; a localised detector's
    own ``fire``; None for a detector with neither."""
    from cdpr_ws.control.restored import firing_now
    from cdpr_ws.detection import CollisionDetector

    det = CollisionDetector.from_robot(craft, f_adm=20.0, es=1e4, filter="fast")
    tau = solve_tensions(craft, home_pose(craft)).tau[0]
    over = tau.copy()
    over[2] += 200.0
    t = 0.0
    for _ in range(50):
        step = det.update(tau, tau, t)
        t += DT
    for _ in range(50):
        step = det.update(over, tau, t)
        t += DT
    flags = np.asarray(step.flags)
    assert flags[2] and firing_now(det)[2]
    for _ in range(500):
        step = det.update(tau, tau, t)
        t += DT
    flags = np.asarray(step.flags)
    assert flags[2] and not firing_now(det).any()
    assert firing_now(object()) is None  # no unlatched decision: the rule is off

    class Localised:  # (LocalisedDetector's per-period decision, no `below` of its own)
        fire = np.array([False, True] + [False] * 6)

    assert firing_now(Localised()) is Localised.fire


@pytest.mark.parametrize(("pick", "released"), [("firing", 7), ("misfit", 0)])
def test_the_still_pressed_pick_is_among_the_cables_firing(craft, pick, released):
    """The hand stays on the released cable 1 and the stub fires on cables 1 and 7:
    ``firing`` releases 7 (the only other cable firing; releasable in place at
    RELEASE_POSE), ``misfit`` the best fit of all the others, cable 5, which is not
    releasable there: a stop at rest."""
    rig, det, _ = _restored_rig(craft, still_pressed_pick=pick)
    _press(det, np.array([1, 7]), rig)
    while rig.step().state == "restored":
        assert rig.t < 5.0
    assert np.argsort(rig.ctrl.isolation_misfit)[:2].tolist() == [0, 4]
    assert rig.status.released == released
    if released == 0:
        assert "collision on cable 5" in rig.status.reason and rig.status.state == "stop_hold"
    else:
        assert rig.status.state == "release_decel"
        assert rig.ctrl._restored.events[-1][1:] == (1, "1, 7")


def test_a_bad_still_pressed_pick_names_the_field():
    from cdpr_ws.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="still-pressed pick"):
        ControllerConfig(still_pressed_pick="nearest")


def test_no_release_is_tried_twice_while_the_hand_stays(craft):
    """The hand stays on cable 1 and the stub fires on 1 and 2: cable 2 is released
    (the other cable firing), restored, and the hand still there. Cable 1 was tried
    already, so the next pick is among the untried cables (3..8), not cable 1 again
    (which the first rule did in pinch 141: 2, 5, 2)."""
    rig, det, _ = _restored_rig(craft)
    _press(det, np.array([1, 2]), rig)
    rig.until("release_decel", limit=0.5)
    assert rig.status.released == 2
    det.times = []  # (quiet while cable 2 is released: no second-collision stop)
    rig.until("restored")
    _press(det, np.array([1, 2]), rig)
    while rig.step().state == "restored":
        assert rig.t < 20.0
    assert rig.ctrl._restored.tried == {0, 1}
    assert rig.status.released not in (1, 2)
    assert [e[1] for e in rig.ctrl._restored.events] == [1, 2]
    if rig.status.state != "release_decel":  # the pick is not releasable here: a stop
        assert rig.status.state == "stop_hold" and "collision on cable" in rig.status.reason


def test_one_cable_must_fire_for_the_whole_time(craft):
    """Cable 2 fires for 60 ms, then cable 7 for 60 ms: some cable fires for 120 ms
    without a break, but none for 100 ms: no reaction (a ringing that moves from cable
    to cable is not a hand)."""
    rig, det, _ = _restored_rig(craft, rearm_timeout=5.0, settle_time=5.0)
    t0 = rig.t
    det.latch = False
    hop = [(2, i) for i in range(60)] + [(7, i) for i in range(60, 120)]
    for cable, i in hop:
        det.cable, det.times = cable, [round(t0 + i * DT, 9)]
        assert rig.step().state == "restored"


def test_tried_cables_are_forgotten_once_re_armed_or_restarted(craft):
    """The cables tried are the contact's: cleared when the detector re-arms in
    ``restored`` (settled, no cable firing) and when a restart begins."""
    rig, det, _ = _restored_rig(craft, rearm_timeout=0.2)
    assert rig.ctrl._restored.tried == {0}
    rig.until("paused", limit=0.5)
    assert rig.ctrl._restored.tried == set()
    rig, det, base = _restored_rig(craft)
    rig.tau = base - 2.0  # no cable above plan: the still-pressed stop
    _press(det, 3, rig)
    rig.until("braked", limit=20.0)
    assert rig.ctrl._restored.tried == {0}
    det.times = []
    rig.ctrl.rearm()
    rig.step()
    assert rig.status.state == "rearm_confirm" and rig.ctrl._restored.tried == set()


def test_a_detector_without_an_unlatched_decision_keeps_the_old_restore(craft):
    """A detector with only latched flags (no ``below``, no ``fire``): the rule is off;
    the fall's flags are transients and the detector re-arms at rearm_timeout."""

    class Latched(Flag):
        def update(self, tau_measured, tau_ff, t):
            flags = super().update(tau_measured, tau_ff, t)
            del self.below
            return flags

    from cdpr_ws.experiments import RELEASE_POSE

    det = Latched(1, [0.05], latch=False)
    rig = Rig(craft, pose=RELEASE_POSE, detector=det, follow=True, reaction="release",
              rearm_timeout=0.3)  # fmt: skip
    rig.tau = hand(craft, rig.pose, rig.tau, 1, rig.tau[0] + 20.0)
    rig.until("restored")
    _press(det, 2, rig)
    rig.until("paused", limit=0.4)
    assert rig.ctrl._restored.events == []
