"""Streaming detection: SOS state-space against scipy, filter delay/noise against theory,
thresholds against the model, all m cables, persistence, latching, fail-safe, evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from cdpr_ws import collision as col
from cdpr_ws.detection import (
    FILTERS,
    CollisionDetector,
    FilterSpec,
    SosBank,
    ThresholdTable,
    evaluate_detection,
    filter_spec,
)
from cdpr_ws.errors import InputError, UnknownNameError

FS = 1000.0


def stream(det: CollisionDetector, tau_m: np.ndarray, tau_ff: np.ndarray, t: np.ndarray):
    flags = np.empty(tau_m.shape, dtype=bool)
    t_col = math.nan
    for k in range(len(t)):
        step = det.update(tau_m[k], tau_ff[k], t[k])
        flags[k] = step.flags
        t_col = step.t_col
    return flags, t_col


# ----------------------------------------------------------------- SOS filtering
@pytest.mark.parametrize("name", ["paper", "matched", "fast"])
def test_sos_bank_matches_scipy_sosfilt(name):
    sos = filter_spec(name).sos()
    rng = np.random.default_rng(1)
    u = 30 + rng.normal(0, 2, (1500, 8)).cumsum(axis=0) * 0.1
    bank = SosBank(sos, 8)
    y_stream = np.array([bank.step(row) for row in u])
    zi = signal.sosfilt_zi(sos)[:, :, None] * u[0][None, None, :]
    y_ref, _ = signal.sosfilt(sos, u, axis=0, zi=zi)
    np.testing.assert_allclose(y_stream, y_ref, rtol=1e-11, atol=1e-9)
    np.testing.assert_allclose(bank.filter(u), y_ref, rtol=0, atol=0)


def test_sos_bank_steady_state_is_scipy_zi():
    sos = filter_spec("paper").sos()
    bank = SosBank(sos, 3)
    u0 = np.array([1.0, 20.0, -3.0])
    bank.initialize(u0)
    zi = signal.sosfilt_zi(sos)  # (n_sections, 2), unit step steady state
    np.testing.assert_allclose(bank.state, u0[:, None] * zi.reshape(1, -1), rtol=1e-10)
    # and a constant input stays constant at the output (DC gain 1)
    for _ in range(5):
        y = bank.step(u0)
    np.testing.assert_allclose(y, u0, rtol=1e-10)


def test_paper_filter_delay_matches_butterworth_theory():
    # analog Butterworth: DC group delay = sum_k sin((2k - 1) pi / (2 n)) / omega_c
    n, fc = 5, 10.0
    theory = sum(math.sin((2 * k - 1) * math.pi / (2 * n)) for k in range(1, n + 1))
    theory /= 2 * math.pi * fc
    assert filter_spec("paper").dc_group_delay() == pytest.approx(theory, rel=0.01)
    assert theory == pytest.approx(0.0515, abs=1e-4)


def test_noise_gain_matches_simulation_and_matched_filter():
    rng = np.random.default_rng(2)
    noise = rng.normal(0, 1, 400_000)
    for name in ("paper", "matched", "fast"):
        spec = filter_spec(name)
        y = signal.sosfilt(spec.sos(), noise)[5000:]
        assert np.std(y) == pytest.approx(spec.noise_gain(), rel=0.03)
    paper, matched = filter_spec("paper"), filter_spec("matched")
    assert matched.noise_gain() <= paper.noise_gain()
    assert matched.noise_gain() == pytest.approx(paper.noise_gain(), rel=0.02)
    assert matched.dc_group_delay() < 0.55 * paper.dc_group_delay()


def test_filter_spec_errors():
    with pytest.raises(UnknownNameError, match="paper"):
        filter_spec("kalman")
    with pytest.raises(InputError, match="cutoff"):
        FilterSpec("x", cutoff=600.0)
    with pytest.raises(InputError, match="persistence"):
        filter_spec("paper", persistence=0)
    assert filter_spec("paper", persistence=4).persistence == 4
    assert set(FILTERS) >= {"paper", "residual", "matched", "fast", "none"}


# -------------------------------------------------------------------- thresholds
@pytest.mark.parametrize("contact", ["mid", (0.3, 0.97), 0.2])
def test_threshold_table_is_conservative_and_close(contact):
    table = ThresholdTable(3, 19.95, 625.0, contact, tau_max=160.0)
    tau = np.random.default_rng(3).uniform(0, 159.99, (2000, 3))
    got = table.batch(tau)
    model = col.admissible_tension_increase(tau, 19.95, 625.0, contact)
    assert np.all(got <= model + 1e-12)
    assert np.max(model - got) <= table.max_error + 1e-12
    assert table.max_error < 0.02  # [N]
    np.testing.assert_array_equal(table(tau[7]), got[7])


def test_threshold_table_ends_and_unreachable_cables():
    x0 = np.array([0.3, np.nan])
    x1 = np.array([0.9, np.nan])
    table = ThresholdTable(2, 20.0, 1e4, (x0, x1), tau_max=100.0)
    out = table.batch(np.array([[-5.0, 10.0], [100.0, 10.0], [np.nan, 10.0], [np.inf, 1.0]]))
    at0 = table.batch(np.array([[0.0, 0.0]]))[0, 0]
    assert out[0, 0] == at0 and out[2, 0] == at0  # negative and NaN use tau = 0
    assert out[1, 0] == 0.0 and out[3, 0] == 0.0  # at or beyond tau_max: most sensitive
    assert np.all(np.isinf(out[:, 1]))  # unreachable cable: no human-contact threshold


# ---------------------------------------------------------------------- detector
def scenario(m=8, n=3000, cable=7, seed=0, slope=40.0, sigma=0.5):
    """tau_ff varying, noise, a tension ramp on one cable from t = 1.5 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    tau_ff = 30 + 10 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(m))
    tau_true = tau_ff.copy()
    tau_true[:, cable] += slope * np.maximum(t - 1.5, 0)
    tau_m = tau_true + rng.normal(0, sigma, (n, m))
    return t, tau_true, tau_m, tau_ff


@pytest.mark.parametrize("name", list(FILTERS))
@pytest.mark.parametrize("persistence", [None, 4])
def test_update_equals_offline_run(craft, name, persistence):
    t, _, tau_m, tau_ff = scenario()
    det = CollisionDetector.from_robot(craft, filter=name, persistence=persistence)
    flags, t_col = stream(det, tau_m, tau_ff, t)
    trace = det.run(tau_m, tau_ff, t)
    np.testing.assert_array_equal(flags, trace.flags)
    assert t_col == trace.t_col
    assert np.isfinite(t_col)


@pytest.mark.parametrize("cable", [0, 3, 7])
def test_every_cable_is_checked_including_the_last(craft, cable):
    # Algorithm 1's "i <- 1; while i < m" never looks at cable m: we must
    t, _, tau_m, tau_ff = scenario(cable=cable, sigma=0.0)
    det = CollisionDetector.from_robot(craft, filter="none")
    flags, t_col = stream(det, tau_m, tau_ff, t)
    assert flags[-1].tolist() == [i == cable for i in range(8)]
    assert 1.5 < t_col < 3.0


def test_persistence_rule():
    m, n = 2, 200
    t = np.arange(n) / FS
    tau_ff = np.full((n, m), 30.0)
    dt_adm = float(col.delta_tau_paper(30.0, 20.0, 1e4))
    tau_m = tau_ff.copy()
    tau_m[50:53, 0] += dt_adm + 1.0  # 3 samples above
    tau_m[100:104, 1] += dt_adm + 1.0  # 4 samples above
    det = CollisionDetector(m, 20.0, 1e4, filter="none", persistence=4)
    flags, t_col = stream(det, tau_m, tau_ff, t)
    assert flags[-1].tolist() == [False, True]
    assert t_col == pytest.approx(t[103])


def test_latch_reset_and_first_time():
    m, n = 3, 400
    t = np.arange(n) / FS
    tau_ff = np.full((n, m), 20.0)
    tau_m = tau_ff.copy()
    tau_m[100:150, 1] += 100.0
    tau_m[200:250, 2] += 100.0
    det = CollisionDetector(m, 20.0, 625.0, filter="none")
    flags, t_col = stream(det, tau_m, tau_ff, t)
    assert flags[-1].tolist() == [False, True, True]  # latched, both cables
    assert t_col == pytest.approx(t[100])  # the first detection
    det.reset()
    step = det.update(tau_ff[0], tau_ff[0], 0.0)
    assert not step.flags.any() and not step.collided and math.isnan(det.t_col)


def test_fail_safe_on_non_finite_input():
    det = CollisionDetector(3, 20.0, 625.0, filter="fast")  # persistence k = 3
    assert det.spec.persistence == 3
    tau = np.array([30.0, 30.0, 30.0])
    for _ in range(5):
        det.update(tau, tau, 0.0)
    bad = np.array([30.0, np.nan, 30.0])
    flags = [det.update(bad, tau, 0.005 + k * 1e-3).flags.tolist() for k in range(3)]
    assert flags[0] == flags[1] == [False, False, False]  # not yet k samples
    assert flags[2] == [False, True, False]  # a dead sensor stops the robot
    nan_ff = np.array([30.0, 30.0, np.nan])
    det.reset()
    det2 = CollisionDetector(3, 20.0, 625.0, filter="none")
    assert det2.update(tau, nan_ff, 0.0).flags.tolist() == [False, False, True]


def test_from_robot_defaults(craft):
    det = CollisionDetector.from_robot(craft)
    assert det.m == craft.m
    assert det.f_adm == pytest.approx(19.95)
    assert det.es == craft.cable.es_calibrated
    assert det.spec.name == "paper"
    assert det.table.tau_max == pytest.approx(2 * craft.t_max.max())
    np.testing.assert_allclose(
        det.threshold_at(np.full(8, 30.0)),
        col.tension_threshold(np.full(8, 30.0), 19.95, 625.0),
        atol=det.table.max_error,
    )


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.floats(-50.0, 400.0),
            st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e300, 159.999999]),
        ),
        min_size=8,
        max_size=8,
    )
)
def test_threshold_at_one_sample_is_the_batch_lookup(craft, values):
    """threshold_at of one sample (m,) takes the streaming lookup (ThresholdTable's
    __call__, cheaper on a stop's start); it is the batch lookup it replaced, bit for
    bit, NaN, inf and beyond-the-table tensions included."""
    det = _THRESHOLD_DET.setdefault("det", CollisionDetector.from_robot(craft))
    tau = np.array(values)
    old = tau + det.table.batch(np.atleast_2d(tau)).reshape(tau.shape)  # the code before
    new = det.threshold_at(tau)
    assert new.shape == (8,)
    np.testing.assert_array_equal(new, old)
    many = np.stack([tau, tau[::-1]])  # (T, m) still the batch
    np.testing.assert_array_equal(det.threshold_at(many)[0], new)


_THRESHOLD_DET: dict = {}


def test_configure_with_contact_ranges(craft):
    pose = np.array([1.8, 2.1, 1.3, 0, 0, 0])
    cr = col.contact_ranges(craft, pose)
    det = CollisionDetector.from_robot(craft, filter="fast")
    mid = det.threshold_at(np.full(8, 30.0))
    det.configure(contact=cr)
    worst = det.threshold_at(np.full(8, 30.0))
    assert np.all(worst < mid)  # contacts near the platform are harder to see
    np.testing.assert_allclose(
        worst, col.tension_threshold(np.full(8, 30.0), 19.95, 625.0, cr), atol=0.02
    )


def test_run_rejects_bad_shapes():
    det = CollisionDetector(2, 20.0, 625.0)
    with pytest.raises(InputError, match=r"\(T, 2\)"):
        det.run(np.zeros((10, 3)), np.zeros((10, 3)), np.arange(10.0))
    with pytest.raises(InputError, match="t must be"):
        det.run(np.zeros((10, 2)), np.zeros((10, 2)), np.arange(9.0))


# -------------------------------------------------------------------- evaluation
def test_reaction_time_of_a_ramp_is_the_filter_delay():
    t = np.arange(3000) / FS
    cable = 7
    tau_ff = np.full((3000, 8), 30.0)  # constant feed-forward: a constant threshold
    tau_true = tau_ff.copy()
    tau_true[:, cable] += 40.0 * np.maximum(t - 1.5, 0)  # [N/s] ramp
    tau_m = tau_true.copy()
    reactions = {}
    for name in ("paper", "residual", "fast"):
        ev = evaluate_detection(t, tau_true, tau_m, tau_ff, f_adm=19.95, es=625.0, filter=name)
        assert ev.detected.tolist() == [i == cable for i in range(8)]
        assert not ev.missed.any() and not ev.false_alarm.any()
        assert ev.t_cross_measured[cable] == ev.t_cross_true[cable]  # noise-free
        reactions[name] = ev.reaction_time[cable]
    delay = filter_spec("paper").dc_group_delay()
    assert reactions["paper"] == pytest.approx(delay, abs=0.003)
    assert reactions["residual"] == reactions["paper"]
    assert reactions["fast"] < reactions["paper"] / 3
    assert ev.to_dict()["cables"] == list(range(1, 9))


def test_raw_filtering_lags_the_feed_forward():
    # no collision, no noise: tau_m = tau_ff. The paper's filter on the raw tension lags
    # tau_ff by its group delay D, so its decision value is about -D dtau_ff/dt; the
    # residual filter sees exactly 0.
    t, _, _, tau_ff = scenario(sigma=0.0)
    det = CollisionDetector(8, 19.95, 625.0, filter="paper")
    value = det.run(tau_ff, tau_ff, t).value
    rate = np.gradient(tau_ff, t, axis=0)
    delay = filter_spec("paper").dc_group_delay()
    sl = slice(500, 2500)
    err = value[sl] + delay * rate[sl]
    assert np.max(np.abs(err)) < 0.1 * np.max(np.abs(delay * rate[sl]))
    det_r = CollisionDetector(8, 19.95, 625.0, filter="residual")
    assert np.max(np.abs(det_r.run(tau_ff, tau_ff, t).value)) < 1e-12


def test_false_alarms_and_missed_detections():
    n, m = 20000, 2
    rng = np.random.default_rng(5)
    t = np.arange(n) / FS
    tau_ff = np.full((n, m), 80.0)  # stiff pre-tension: a small dtau_adm
    tau_true = tau_ff.copy()
    dt_adm = float(col.delta_tau_paper(80.0, 19.95, 625.0))
    tau_true[10000:10003, 1] += 2 * dt_adm  # a 3 ms impact: over the threshold
    tau_m = tau_true + rng.normal(0, dt_adm / 2.5, (n, m))
    raw = evaluate_detection(t, tau_true, tau_m, tau_ff, f_adm=19.95, es=625.0, filter="none")
    assert raw.false_alarm_events[0] > 10 and raw.false_alarm[0]
    assert raw.false_alarm_rate > 0
    paper = evaluate_detection(t, tau_true, tau_m, tau_ff, f_adm=19.95, es=625.0, filter="paper")
    assert paper.false_alarm_events.sum() == 0 and not paper.false_alarm.any()
    assert paper.missed.tolist() == [False, True]  # the filter smooths the impact away
    assert np.isnan(paper.reaction_time[1])


@pytest.mark.parametrize("name", ["paper", "fast", "residual"])
def test_a_spike_on_the_first_sample_is_not_a_collision(craft, name):
    """The filter starts from tau_ff (the model), not from the first measurement: a
    +5 N spike on the first sample of every cable, then exact tensions, flags nothing
    (it used to set the filter's start 5 N high: every cable whose dtau_adm is below
    5 N was flagged). Contact over the reachable band of the paper circle's cables."""
    det = CollisionDetector.from_robot(craft, filter=name, contact=(0.5, 0.97))
    tau_ff = np.linspace(20.0, 60.0, 8)
    assert np.sum(det.threshold_at(tau_ff) - tau_ff < 5.0) >= 6  # the spike would flag
    flags = det.update(tau_ff + 5.0, tau_ff, 0.0).flags
    for k in range(1, 500):
        flags = det.update(tau_ff, tau_ff, k * 1e-3).flags
    assert not flags.any()


def test_a_contact_present_at_start_is_seen(craft):
    """Starting from tau_ff, a tension above the threshold from the first sample on is
    still flagged, and only on its cable (a guard on the start-up change)."""
    det = CollisionDetector.from_robot(craft, filter="paper", contact="mid")
    tau_ff = np.full(8, 30.0)
    tau_m = det.threshold_at(tau_ff) + np.where(np.arange(8) == 2, 3.0, -3.0)
    for k in range(300):
        flags = det.update(tau_m, tau_ff, k * 1e-3).flags
    assert flags.tolist() == [i == 2 for i in range(8)]


def test_rearm_starts_from_the_measurement(craft):
    """rearm(): the filter starts where the measurement is (the controller's re-arm
    during a release): 20 N above tau_ff is flagged at once; reset(): from tau_ff, so
    the filter's output rises to it with the filter's lag."""
    det = CollisionDetector.from_robot(craft, filter="paper", contact="mid")
    tau_ff = np.full(8, 30.0)
    tau_m = tau_ff + 20.0  # well above every threshold
    assert np.all(det.threshold_at(tau_ff) < tau_m)
    det.rearm()
    assert det.update(tau_m, tau_ff, 0.0).flags.all()
    det.reset()
    flags = [det.update(tau_m, tau_ff, k * 1e-3).flags.all() for k in range(200)]
    assert not flags[0] and flags[-1]
