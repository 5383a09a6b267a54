"""The localiser's covariance carries the model errors (issue 22 §8): ES +/-30 % and the
contact's tension error. Data from the forward contact model at the TRUE ES, through the
sensors (studies/localiser_honesty.py's ``measure``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws import load_robot
from cdpr_ws import localisation as loc
from cdpr_ws.collision import admissible_force, contact_ranges
from cdpr_ws.errors import InputError

from .study_loader import load_study

ROOT = Path(__file__).resolve().parents[1]
CENTRE = np.array([1.9, 2.1, 1.3, 0.0, 0.0, 0.0])


def _study():
    return load_study("localiser_honesty")


@pytest.fixture(scope="module")
def study():
    return _study()


@pytest.fixture(scope="module")
def craft():
    return load_robot("craft")


def _campaign(study, craft, es, d_es, tared, friction, avg, draws=6, seed=0, errors=None):
    """(confident, confident and wrong) per model error (default: none and the
    default), over the centre and 12 circle poses, every reachable cable, ``draws`` x 8
    contacts."""
    f_adm = admissible_force(cable_diameter=craft.cable.diameter)
    rng = np.random.default_rng(seed)
    errors = errors or {"none": loc.ModelError.none(), "default": None}
    out = {name: [0, 0] for name in errors}
    for pose in study.circle_poses(craft):
        cr = contact_ranges(craft, pose, z_band=(0.5, 2.0), end_margin=0.1)
        for cable in range(1, craft.m + 1):
            if not cr.reachable[cable - 1]:
                continue
            for _ in range(draws):
                d = d_es if d_es is not None else float(rng.uniform(-0.3, 0.3))
                x = rng.uniform(cr.x_min[cable - 1], cr.x_max[cable - 1], 8)
                f = rng.uniform(0.2, 2.0, 8) * f_adm
                tau, lengths, noise, tare = study.measure(
                    craft, pose, cable, x, f, es, d, tared, friction, avg, rng
                )
                for name, me in errors.items():
                    est = loc.estimate_contact(
                        craft, pose, tau, lengths, cable, noise=noise, model_error=me,
                        tare_tension=tare,
                    )  # fmt: skip
                    wrong = ~(np.abs(est.x - x) <= est.x_tol) | ~(np.abs(est.f - f) <= est.f_tol)
                    out[name][0] += int(est.confident.sum())
                    out[name][1] += int((est.confident & wrong).sum())
    return out


def test_untared_es_error_is_never_confidently_wrong(study, craft):
    """The issue's case: the true ES 10 % lower, no tare. The sensor-noise bound alone is
    confidently wrong (the campaign can see the failure); with the model error, never."""
    out = _campaign(study, craft, craft.cable.es_calibrated, -0.1, False, False, 16)
    assert out["none"][1] > 10
    assert out["default"][1] == 0


def test_the_es_term_alone_covers_the_es_spread(study, craft):
    """ES +/-30 %, untared, no friction: the ES term alone (no contact term) is never
    confidently wrong, the sensor-noise bound is."""
    es_only = loc.ModelError(contact_rel_std=0.0)
    out = _campaign(study, craft, craft.cable.es_calibrated, None, False, False, 64,
                    errors={"none": loc.ModelError.none(), "es": es_only})  # fmt: skip
    assert out["none"][1] > 10
    assert out["es"][1] == 0


def test_tared_lengths_stay_confident_and_right(study, craft):
    """The detector's case: lengths tared at the pre-contact state, ES +/-30 % and the
    contact's friction, 64 samples averaged, the axial ES: never confidently wrong, and
    the flag is not simply off."""
    out = _campaign(study, craft, craft.cable.es_axial, None, True, True, 64)
    assert out["default"][1] == 0
    assert out["default"][0] > 20


def test_friction_is_carried_into_the_length(study, craft):
    """Friction at the contact misreads tau_k, and the elastic conversion carries that
    into the path length: with the calibrated ES (a soft conversion) the sensor-noise
    bound is confidently wrong, the default is not."""
    out = _campaign(study, craft, craft.cable.es_calibrated, None, True, True, 64, draws=4)
    assert out["none"][1] > 0
    assert out["default"][1] == 0


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(0.3, 0.95),
    f=st.floats(2.0, 40.0),
    es_rel=st.floats(0.0, 0.5),
    c_rel=st.floats(0.0, 0.3),
    tare=st.floats(0.0, 60.0),
)
def test_model_error_only_widens_the_covariance(craft, x, f, es_rel, c_rel, tare):
    """At the same data, adding model error never narrows the (x, f) covariance (the
    difference is positive semi-definite) and never turns an unconfident estimate
    confident through the flags it widens."""
    state = loc.contact_state(craft, CENTRE, 3, x, f)
    none = loc.estimate_contact(
        craft, CENTRE, state.tau, state.lengths, 3, model_error=loc.ModelError.none()
    )
    me = loc.ModelError(es_rel_std=es_rel, contact_rel_std=c_rel)
    est = loc.estimate_contact(
        craft, CENTRE, state.tau, state.lengths, 3, model_error=me, tare_tension=tare
    )
    if not (np.all(np.isfinite(none.cov)) and np.all(np.isfinite(est.cov))):
        return
    diff = est.cov[0] - none.cov[0]
    scale = max(abs(none.cov[0]).max(), 1e-12)
    assert np.linalg.eigvalsh(diff).min() >= -1e-6 * scale
    assert est.length_std[0] >= none.length_std[0] - 1e-15
    for bit in (loc.FLAG_SMALL_EXCESS, loc.FLAG_UNCERTAIN_X, loc.FLAG_UNCERTAIN_F):
        if none.flags[0] & bit:
            assert est.flags[0] & bit


def test_length_variance_is_the_stated_formula(craft):
    """sigma_L^2 = step^2/12 + (L sigma/ES)^2 + (e_ES L |tau_k - tare| / ES)^2
    + (e_c L tau_k / ES)^2, written out here from the docs."""
    state = loc.contact_state(craft, CENTRE, 5, 0.8, 12.0)
    noise = loc.SensorNoise.for_robot(craft)
    me = loc.ModelError(es_rel_std=0.2, contact_rel_std=0.07)
    est = loc.estimate_contact(
        craft, CENTRE, state.tau, state.lengths, 5, noise=noise, model_error=me, tare_tension=20.0
    )
    length, tau_k, es, sig = state.path_length, state.tau[4], noise.es, float(noise.tension_std)
    want = (
        noise.encoder_step**2 / 12
        + (length * sig / es) ** 2
        + (0.2 * length * (tau_k - 20.0) / es) ** 2
        + (0.07 * length * tau_k / es) ** 2
    )
    assert est.length_std[0] == pytest.approx(math.sqrt(float(want)), rel=1e-12)


def test_streaming_equals_batch_with_model_error_and_tare(craft):
    state = loc.contact_state(craft, CENTRE, 6, np.array([0.5, 0.8, 0.95]), 9.0)
    rng = np.random.default_rng(1)
    tau = state.tau + rng.uniform(-2, 2, state.tau.shape)
    me = loc.ModelError(es_rel_std=0.1, contact_rel_std=0.04)
    est = loc.estimate_contact(
        craft, CENTRE, tau, state.lengths, 6, model_error=me, tare_tension=15.0
    )
    streamer = loc.ContactLocaliser(craft, CENTRE, 6, model_error=me, tare_tension=15.0)
    for i in range(3):
        step = streamer.update(tau[i], state.lengths[i])
        assert step.x == pytest.approx(est.x[i], abs=1e-12)
        assert step.std_x == pytest.approx(est.std_x[i], rel=1e-10)
        assert step.std_f == pytest.approx(est.std_f[i], rel=1e-10)
        assert step.chi2 == pytest.approx(est.chi2[i], rel=1e-9, abs=1e-12)
        assert step.flags == est.flags[i]


def test_bad_model_error_is_refused(craft):
    state = loc.contact_state(craft, CENTRE, 2, 0.8, 10.0)
    with pytest.raises(InputError, match="es_rel_std"):
        loc.ModelError(es_rel_std=-0.1)
    with pytest.raises(InputError, match="contact_rel_std"):
        loc.ModelError(contact_rel_std=float("nan"))
    with pytest.raises(InputError, match="model_error"):
        loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, 2, model_error=0.1)
    with pytest.raises(InputError, match="tare_tension"):
        loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, 2, tare_tension=np.nan)
    with pytest.raises(InputError, match="tare_tension"):
        loc.ContactLocaliser(craft, CENTRE, 2, tare_tension=[1.0, 2.0])


def test_the_consistency_test_stays_the_sensor_noise_s(craft):
    """A tension misread by 8 % at the contact (friction), with the noise of a 64-sample
    mean: the wider variance of the tension constraint moves the force, but the chi^2
    test still weighs that misfit by the sensor noise, so the sample is inconsistent with
    the default model error as it is with none."""
    state = loc.contact_state(craft, CENTRE, 3, 0.8, 15.0)
    tau = state.tau.copy()
    tau[2] *= 1.08
    noise = loc.SensorNoise.for_robot(craft).averaged(64)
    none = loc.estimate_contact(
        craft, CENTRE, tau, state.lengths, 3, noise=noise, model_error=loc.ModelError.none()
    )
    est = loc.estimate_contact(craft, CENTRE, tau, state.lengths, 3, noise=noise)
    assert none.flags[0] & loc.FLAG_INCONSISTENT
    assert est.flags[0] & loc.FLAG_INCONSISTENT
    assert est.chi2[0] > est.chi2_limit
