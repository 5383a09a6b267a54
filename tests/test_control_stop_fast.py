"""The controlled stop's compiled period (:class:`cdpr_ws.control.stoplaw._StopLaw`)
against the reference code it replaces (``ControlledStop.period_reference``, kept).

Two controllers of the same configuration are fed the same random periods through a
whole stop (deceleration, hold, verify, braked): pushes that make a cable yield, slack
readings that wind it back, implausible, stuck and non-finite readings, sensor offsets
the drums contradict. One runs the compiled call, the other (``_stop_law = None``) the
reference code; every torque, status and the stop's memory agree to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.drive import home_pose
from cdpr_ws.trajectory import Hold, paper_circle

TOL = {"rtol": 1e-9, "atol": 1e-9}


class _FlagAt:
    """A detector stub: flags cable ``cable`` from t_on on, in every run (reset)."""

    def __init__(self, cable: int, t_on: float) -> None:
        self.cable, self.t_on = cable, t_on

    def update(self, tau_measured, tau_ff, t):
        flags = np.zeros(8, dtype=bool)
        flags[self.cable - 1] = t >= self.t_on
        return flags

    def reset(self) -> None:
        pass


_PAIRS: dict = {}


def _pair(craft, moving: bool, **cfg):
    """(fast, reference) controllers of one configuration (built once per module)."""
    key = (moving, tuple(sorted(cfg.items())))
    if key not in _PAIRS:
        if moving:
            traj = paper_circle(craft, radius=0.5, period=10.0, turns=math.inf)
        else:
            traj = Hold(home_pose(craft))
        made = []
        for _ in range(2):
            ctrl = Controller(craft, traj, ControllerConfig(**cfg), detector=_FlagAt(2, 0.05))
            made.append(ctrl)
        made[1]._stop_law = None  # the reference code
        assert made[0]._stop_law is not None
        _PAIRS[key] = tuple(made)
    return _PAIRS[key]


def _close(a, b, what: str) -> None:
    """a and b agree to 1e-9 (relative, and absolute near 0), NaN where the other is."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    nan = np.isnan(a)
    assert (nan == np.isnan(b)).all(), what
    gap = np.abs(a[~nan] - b[~nan])
    assert (gap <= TOL["atol"] + TOL["rtol"] * np.abs(b[~nan])).all(), (what, a, b)


def _same(a, b) -> None:
    (torque_a, sa), (torque_b, sb) = a, b
    assert (sa.state, sa.mode, sa.fault, sa.brake) == (sb.state, sb.mode, sb.fault, sb.brake)
    assert sa.reason == sb.reason
    _close(
        np.concatenate((torque_a, sa.tau_ff, sa.t_max, sa.q_d, sa.e, sa.x_d)),
        np.concatenate((torque_b, sb.tau_ff, sb.t_max, sb.q_d, sb.e, sb.x_d)),
        "torque, tau_ff, t_max, q_d, e, x_d",
    )


def _memory(c) -> np.ndarray:
    s = c._stop
    return np.concatenate(
        (s.pay, s.y, s.t_drum, s.contradicted, s.last_ff, c._ie, c._fcount, c._stuck.same,
         c._residual)
    )  # fmt: skip


def _run(craft, moving: bool, seed: int, events: list, n: int, cfg: dict) -> None:
    """One stop of each controller on the same inputs; compared at every period."""
    fast, ref = _pair(craft, moving, **cfg)
    rng = np.random.default_rng(seed)
    calls = {"reference": 0}
    inner = fast._stop.period_reference

    def counted(*args):
        calls["reference"] += 1
        return inner(*args)

    fast._stop.period_reference = counted
    try:
        for ctrl in (fast, ref):
            ctrl.reset()
        dt = fast.config.dt
        q = fast.initial_angles(0.0)
        qd = np.zeros(8)
        tau = fast.solver.solve(fast.trajectory.sample(0.0)[0]).tau
        kinds = {}
        for start, length, kind in events:  # intervals of periods: the later one wins
            kinds.update(dict.fromkeys(range(start, start + length), kind))
        prev_tm = tau
        for i in range(n):
            t = i * dt
            tm = tau + rng.normal(0.0, 0.5, 8)
            kind = kinds.get(i)
            if kind is not None:
                what, cable, size = kind
                if what == "push":  # a hand: the reading and (in part) the drum see it
                    tm[cable] += size
                elif what == "slack":
                    tm[cable] = 0.3 * tau[cable]
                elif what == "implausible":
                    tm[cable] = 1e5 if size > 0 else -50.0
                elif what == "stuck":
                    tm = prev_tm.copy()
                elif what == "nan":
                    tm[cable] = math.nan
            out_f = fast.step(t, q.copy(), qd.copy(), tm.copy())
            out_r = ref.step(t, q.copy(), qd.copy(), tm.copy())
            _same(out_f, out_r)
            status = out_f[1]
            if status.state == "braked":
                break
            if status.mode == "stop":
                _close(_memory(fast), _memory(ref), "pay, y, t_drum, counters, ie, residual")
            if np.isfinite(status.q_d).all():
                # the drums follow their targets with a lag (a step would be an encoder
                # fault: the angle jumps by more than its rate explains)
                q_new = q + 0.3 * (status.q_d - q) + rng.normal(0.0, 2e-5, 8)
                qd = (q_new - q) / dt
                q = q_new
            if np.isfinite(status.tau_ff).all():
                tau = status.tau_ff
            prev_tm = tm
        # the compiled call ran every stop period (plain inputs, accurate decomposition)
        assert calls["reference"] == 0
    finally:
        del fast._stop.period_reference


_EVENT = st.tuples(
    st.integers(40, 1200),
    st.integers(1, 300),
    st.tuples(
        st.sampled_from(["push"] * 6 + ["slack"] * 2 + ["implausible", "stuck", "nan"]),
        st.integers(0, 7),
        st.floats(-10.0, 60.0),
    ),
)


@settings(max_examples=10, deadline=None)
@given(
    moving=st.booleans(),
    seed=st.integers(0, 2**31),
    events=st.lists(_EVENT, max_size=6),
    n=st.integers(60, 1500),
    confirm=st.sampled_from([5, 0]),
    margin=st.sampled_from([15.0, math.inf]),
)
def test_the_compiled_stop_period_is_the_reference_code(
    craft, moving, seed, events, n, confirm, margin
):
    cfg = {"yield_confirm_samples": confirm, "stop_yield_margin": margin}
    _run(craft, moving, seed, events, n, cfg)


@pytest.mark.parametrize("moving", [False, True])
def test_a_long_push_yields_and_winds_back_alike(craft, moving):
    """A push of 25 N on the flagged cable 2 from before the stop for 350 periods (paid
    out; with the drums' witness on, a reading they contradict: a sensor fault), then
    its reading slack for a while (wound back only once taut again), through to the
    brakes."""
    events = [(45, 350, ("push", 1, 25.0)), (395, 30, ("slack", 1, 0.0))]
    _run(craft, moving, 7, events, 2500, {"yield_confirm_samples": 0})
    _run(craft, moving, 8, events, 2500, {})


def _flagged_offsets_before(c, tau_measured) -> np.ndarray:
    """ControlledStop.flagged_offsets as it was (nan_to_num always; the detector's
    threshold_at by its batch lookup), a collision's."""
    off = np.full(8, math.inf)
    tm = np.asarray(tau_measured, dtype=float).reshape(-1)
    ff = np.nan_to_num(c._last.tau_ff, nan=0.0, posinf=0.0, neginf=0.0)
    if not np.isfinite(tm).all():
        return off
    margin = c.config.stop_yield_margin
    at = np.minimum(tm, ff + margin)
    table = c.detector.table
    a = ff + table.batch(np.atleast_2d(ff)).reshape(ff.shape)
    at = np.fmin(at, a)
    at = np.maximum(at, ff + 0.5 * margin)
    return np.where(c._detected, at - ff, off)


_VALUE = st.one_of(st.floats(-20.0, 200.0), st.sampled_from([math.nan, math.inf, -math.inf, 0.0]))


@settings(max_examples=60, deadline=None)
@given(
    ff=st.lists(_VALUE, min_size=8, max_size=8),
    excess=st.lists(st.floats(-30.0, 60.0), min_size=8, max_size=8),
    flags=st.lists(st.booleans(), min_size=8, max_size=8),
)
def test_the_flagged_offsets_are_the_code_before(craft, ff, excess, flags):
    """The stop's flagged offsets (nan_to_num only for a non-finite distribution, the
    detector's one-sample threshold lookup) are the code before, bit for bit."""
    if "flagged" not in _PAIRS:
        traj = Hold(home_pose(craft))
        _PAIRS["flagged"] = Controller(craft, traj, ControllerConfig())
    c = _PAIRS["flagged"]
    c._last = c._status(0.0, np.zeros(6), np.array(ff), c.t_max, np.zeros(8), np.zeros(8), False)
    c._detected = np.array(flags)
    tm = np.nan_to_num(np.array(ff), nan=30.0, posinf=30.0, neginf=30.0) + np.array(excess)
    np.testing.assert_array_equal(
        c._stop.flagged_offsets("collision", tm), _flagged_offsets_before(c, tm)
    )
