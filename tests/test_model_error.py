"""The model-error estimate of the detector (issue 13 §2): a constant payload / bias / ES
error is removed, a step contact is not absorbed, a slow squeeze is detected.

The signals are synthetic, so the truth is known by construction: tau_ff moves along a
circle-like sine (16-32 N), the measurement carries an offset (bias, ES, lengths) and a
gain error (payload, ES) per cable, white noise of the paper's 0.7 N, and the contact's
tension increase comes from the exact contact model (cdpr_ws.collision), independent of
the detector's table."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ws import collision as col
from cdpr_ws.detection import FILTERS, CollisionDetector, EstimatorSpec
from cdpr_ws.errors import InputError

F_ADM, ES, X = 19.95, 625.0, 0.97  # the worst point of CRAFT's reachable band
M = 8


def _signals(duration: float, seed: int):
    """(t, tau_ff, e, tau_m): tau_ff (T, m) [N], the model error e (T, m) [N] (offset in
    -4..8 N plus 0..30 % of tau_ff), tau_m = tau_ff + e + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration * 1000)) / 1000.0
    phase = rng.uniform(0.0, 2.0 * np.pi, M)
    tau_ff = 24.0 + 8.0 * np.sin(2.0 * np.pi * t[:, None] / 10.0 + phase)
    e = rng.uniform(-4.0, 8.0, M) + rng.uniform(0.0, 0.3, M) * tau_ff
    tau_m = tau_ff + e + rng.normal(0.0, 0.7, tau_ff.shape)
    return t, tau_ff, e, tau_m


def _detector(name: str = "tolerant", **est) -> CollisionDetector:
    spec = FILTERS[name]
    if est:
        spec = spec.with_(estimator=EstimatorSpec(**est))
    return CollisionDetector(M, F_ADM, ES, filter=spec, contact=X)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_constant_model_error_is_removed(seed):
    t, tau_ff, e, tau_m = _signals(30.0, seed)
    # the error is large enough to matter: the detector without the estimate flags
    assert np.isfinite(_detector("fast").run(tau_m, tau_ff, t).t_detect).sum() >= 3
    det = _detector()
    flags = np.array([det.update(tau_m[k], tau_ff[k], t[k]).flags for k in range(len(t))])
    assert not flags.any()
    # the estimate is the model error (noise 0.7 N through the filter and the fit)
    np.testing.assert_allclose(det.estimator.estimate, e[-1], atol=0.5)
    # run() (offline) is the same detector
    trace = det.run(tau_m, tau_ff, t)
    assert not trace.flags.any()


def test_a_step_contact_of_f_adm_is_not_absorbed():
    t, tau_ff, _, tau_m = _signals(30.0, 2)
    k, t0 = 2, 20.0
    on = t >= t0
    # the tension increase of a hand pressing 20 % above f_adm at the threshold's point
    dtau = col.delta_tau_exact(tau_ff[:, k], 1.2 * F_ADM, ES, X)
    tau_m[on, k] += dtau[on]
    det = _detector()
    i0 = int(np.argmax(on))
    for i in range(i0):
        det.update(tau_m[i], tau_ff[i], t[i])
    before = det.estimator.estimate.copy()
    trace = det.run(tau_m, tau_ff, t)
    assert np.flatnonzero(np.isfinite(trace.t_detect)).tolist() == [k]
    assert t0 < trace.t_detect[k] < t0 + 0.03
    # held for 10 s, it stays above the threshold: the estimate froze
    after = t >= trace.t_detect[k]
    assert trace.above[after, k].all()
    for i in range(i0, len(t)):
        det.update(tau_m[i], tau_ff[i], t[i])
    assert det.estimator.frozen_updates >= 900
    np.testing.assert_allclose(det.estimator.estimate[k], before[k] + 0.0, atol=0.5)


@pytest.mark.parametrize("threshold_at_estimate", [False, True])
def test_a_slow_squeeze_is_detected(threshold_at_estimate):
    """A hand force ramp of 0.5 N/s on one cable (issue 13 §2's adversarial case), its
    tension increase at the true tension tau_ff + e."""
    t, tau_ff, e, tau_m = _signals(66.0, 0)
    k, t0, rate = 4, 10.0, 0.5
    force = np.clip((t - t0) * rate, 0.0, 1.3 * F_ADM)
    tau_m[:, k] += col.delta_tau_exact(tau_ff[:, k] + e[:, k], force, ES, X)
    det = _detector(threshold_at_estimate=threshold_at_estimate)
    trace = det.run(tau_m, tau_ff, t)
    if threshold_at_estimate:
        # its cost: before the gain is learnt (~5 s) the lowered thresholds of two other
        # cables are crossed in this draw (why it is off by default, docs/detection.md)
        assert np.isfinite(trace.t_detect[k])
    else:
        assert np.flatnonzero(np.isfinite(trace.t_detect)).tolist() == [k]
    f_at = force[np.searchsorted(t, trace.t_detect[k])]
    if threshold_at_estimate:
        # at the true tension: flagged at f_adm, within the noise and the absorbed part
        assert 0.9 * F_ADM < f_at <= 1.1 * F_ADM
    else:
        # at tau_ff: late by the model error's change of dtau(f_adm) (docs/detection.md)
        assert F_ADM < f_at <= 1.35 * F_ADM


def test_without_the_freeze_the_squeeze_would_be_absorbed():
    """The freeze is what keeps the squeeze visible: a detector that keeps learning
    (freeze at 99 % of dtau_adm and a 5 s window) follows it."""
    t, tau_ff, e, tau_m = _signals(66.0, 0)
    k, t0, rate = 4, 10.0, 0.5
    force = np.clip((t - t0) * rate, 0.0, 1.3 * F_ADM)
    tau_m[:, k] += col.delta_tau_exact(tau_ff[:, k] + e[:, k], force, ES, X)
    det = _detector(window=5.0, freeze_fraction=0.99)
    trace = det.run(tau_m, tau_ff, t)
    assert not np.isfinite(trace.t_detect[k])


def test_estimator_settings_are_checked():
    with pytest.raises(InputError, match="window"):
        EstimatorSpec(window=0.0)
    with pytest.raises(InputError, match="freeze_fraction"):
        EstimatorSpec(freeze_fraction=1.0)
    with pytest.raises(InputError, match="residual"):
        FILTERS["paper"].with_(estimator=EstimatorSpec())


# ------------------------------------------------------------------- the tare
def _first_sample_off(seed: int, off: float, duration: float = 20.0):
    """Signals whose first sample reads ``off`` [N] from the rest on every cable (the
    one false alarm of the realistic study: a first sample 3 N below the next ones)."""
    t, tau_ff, e, tau_m = _signals(duration, seed)
    tau_m[0] += off
    return t, tau_ff, e, tau_m


@pytest.mark.parametrize("off", [-3.0, -4.5, 5.0])
def test_a_first_sample_off_sets_no_tare(off):
    """The tare is the median of the first 20 ms: a first sample 3 N low (above the
    freeze level, below dtau_adm), 4.5 N low (above dtau_adm) or a +5 N spike neither
    sets the offsets nor freezes the fit. With a one-sample tare (the code before) the
    two low readings are a false alarm: 3 N freezes the fit from its first update, and
    the model error's slow change (its gain part) then takes the innovation over
    dtau_adm; 4.5 N is over it at once."""
    t, tau_ff, e, tau_m = _first_sample_off(3, off, 10.0)
    det = _detector()
    for i in range(len(t)):
        flags = det.update(tau_m[i], tau_ff[i], t[i]).flags
    assert not flags.any(), np.flatnonzero(flags)
    assert det.estimator.frozen_updates == 0 and not det.estimator.taring
    np.testing.assert_allclose(det.estimator.estimate, e[-1], atol=0.5)
    one_sample = _detector(tare_time=1e-3).run(tau_m, tau_ff, t)
    if off < 0:
        assert one_sample.flags.any()  # the test can fail: the old tare alarms


def test_the_tare_is_the_median_and_a_contact_is_still_caught():
    """After a robust tare the offsets are the median residual of the first 20 samples
    (not the first sample's), and a contact of 1.2 f_adm later is flagged on its cable
    within 30 ms; a contact that starts in the second half of the tare window (fewer than
    half its samples) is not taken into the tare either."""
    t, tau_ff, _, tau_m = _first_sample_off(4, -4.0, 10.0)
    det = _detector()
    for i in range(20):
        det.update(tau_m[i], tau_ff[i], t[i])
    np.testing.assert_allclose(
        det.estimator.b, np.median(tau_m[:20] - tau_ff[:20], axis=0), atol=1e-12
    )
    k, t0 = 5, 8.0
    on = t >= t0
    hit = tau_m.copy()
    hit[on, k] += col.delta_tau_exact(tau_ff[on, k], 1.2 * F_ADM, ES, X)
    trace = _detector().run(hit, tau_ff, t)
    assert np.flatnonzero(np.isfinite(trace.t_detect)).tolist() == [k]
    assert t0 < trace.t_detect[k] < t0 + 0.03
    # a hand arriving 12 ms into the tare (8 of its 20 samples)
    early = tau_m.copy()
    late_start = t >= 0.012
    early[late_start, k] += col.delta_tau_exact(tau_ff[late_start, k], 1.2 * F_ADM, ES, X)
    trace = _detector().run(early, tau_ff, t)
    assert np.isfinite(trace.t_detect[k]) and trace.t_detect[k] < 0.1
