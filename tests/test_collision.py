"""Collision model: closed forms against numeric roots, the exact model against independent
equilibrium checks, the worst-case contact position, thresholds, contact ranges, calibration."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from cdpr_ws import collision as col
from cdpr_ws.errors import CdprWarning, DataFileError, InputError
from cdpr_ws.model import rotation_matrix

mpmath.mp.dps = 60


# ------------------------------------------------------------------ references
def ref_deflection_eq9(tau: float, f_c: float, es: float) -> mpmath.mpf:
    """The real root of Eq. 9, g(d) = d^3 + tau_R/2 d - f_CR/8 = 0, numerically (60 digits).

    Newton's method from an upper bound (the root is below both cbrt(f_CR/8) and
    f_CR/(4 tau_R)); g is increasing and convex for d > 0, so the iterates decrease
    monotonically to the root.
    """
    tau_r = mpmath.mpf(tau) / mpmath.mpf(es)
    f_r = mpmath.mpf(f_c) / mpmath.mpf(es)
    if f_r == 0:
        return mpmath.mpf(0)
    d = mpmath.cbrt(f_r / 8)
    if tau_r > 0:
        d = min(d, f_r / (4 * tau_r))
    for _ in range(500):
        step = (d**3 + tau_r / 2 * d - f_r / 8) / (3 * d**2 + tau_r / 2)
        d -= step
        if abs(step) <= mpmath.mpf(10) ** -50 * d:
            break
    else:
        raise AssertionError("reference Newton did not converge")
    return d


def ref_delta_tau_paper(tau: float, f_c: float, es: float) -> float:
    """Eq. 4 + Eq. 7 applied to the numeric root of Eq. 9 (60-digit arithmetic)."""
    d = ref_deflection_eq9(tau, f_c, es)
    # Eq. 7, -1 + 2 sqrt(d^2 + 1/4), written as 4 d^2 / (1 + sqrt(1 + 4 d^2)) so that
    # 60 digits suffice even for d ~ 1e-56
    return float(mpmath.mpf(es) * 4 * d * d / (1 + mpmath.sqrt(1 + 4 * d * d)))


def ref_force_exact(d: float, x: float, tau_r: float) -> tuple[float, float]:
    """Normalised contact force and elongation of the exact model, straight from vectors."""
    a = np.array([0.0, 0.0])
    b = np.array([1.0, 0.0])
    i = np.array([x, d])
    la, lb = np.linalg.norm(a - i), np.linalg.norm(b - i)
    t = tau_r + (la + lb - 1.0)  # Hooke on the total elongation, uniform tension
    f = t * ((a - i) / la + (b - i) / lb)  # pull of the two segments on the point I
    return float(np.linalg.norm(f)), la + lb - 1.0


# -------------------------------------------------------------- admissible force
def test_admissible_force_defaults():
    # 190 N/cm^2 = 190e4 N/m^2, times 0.7 mm x 15 mm
    assert col.admissible_force() == pytest.approx(190e4 * 0.0007 * 0.015)
    assert col.admissible_force() == pytest.approx(19.95)
    hand = col.BODY_REGIONS["back_of_hand"]
    assert col.admissible_force(hand.pressure, hand.contact_length) == pytest.approx(19.95)
    assert "Rousseau" in hand.source


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_admissible_force_rejects_bad_values(bad):
    with pytest.raises(InputError, match="pressure"):
        col.admissible_force(pressure=bad)


# ------------------------------------------------------ Cardano root of Eq. 9-10
def test_hand_checked_value():
    # tau = 50 N, f_c = 20 N, ES = 1e4 N: d = 0.05 solves Eq. 9 exactly
    # (0.05^3 + 0.0025 * 0.05 = 2.5e-4 = 0.002 / 8), so dtau = 1e4 (sqrt(1.01) - 1).
    assert col.deflection_paper(50 / 1e4, 20 / 1e4) == pytest.approx(0.05, rel=1e-14)
    assert col.delta_tau_paper(50.0, 20.0, 1e4) == pytest.approx(1e4 * (math.sqrt(1.01) - 1))


def _box_grid() -> list[tuple[float, float, float]]:
    taus = [0.0, 1e-6, 0.5, 10.0, 30.0, 80.0, 200.0]
    forces = [0.0, 1e-12, 1e-6, 0.01, 1.0, 20.0, 50.0]
    ess = [100.0, 625.0, 1e4, 1e5]
    return [(t, f, e) for t in taus for f in forces for e in ess]


def test_closed_form_matches_numeric_root_on_grid():
    cases = _box_grid()
    tau, f_c, es = (np.array(v) for v in zip(*cases, strict=True))
    got = col.delta_tau_paper(tau, f_c, es)  # one vectorised call
    ref = np.array([ref_delta_tau_paper(*c) for c in cases])
    zero = ref == 0
    assert np.all(got[zero] == 0)
    rel = np.abs(got[~zero] - ref[~zero]) / ref[~zero]
    assert rel.max() < 1e-10, cases[int(np.argmax(np.where(zero, 0, np.abs(got - ref) / ref)))]


@settings(max_examples=150, deadline=None)
@given(
    tau=st.floats(0.0, 200.0),
    # f_c = 0 exactly, or >= 1e-200 N: below that f_c / ES is a subnormal number, whose
    # own rounding exceeds 1e-10 (no force of physical meaning is that small)
    f_c=st.one_of(st.just(0.0), st.floats(1e-200, 50.0)),
    log_es=st.floats(2.0, 5.0),
)
def test_closed_form_matches_numeric_root_random(tau, f_c, log_es):
    es = 10.0**log_es
    ref = ref_delta_tau_paper(tau, f_c, es)
    got = float(col.delta_tau_paper(tau, f_c, es))
    if ref == 0:
        assert got == 0
    else:
        # 1e-300 N absolute: a result that is itself subnormal (f_c = 4e-162 N gave
        # 2e-322 N, returned as 0) carries no relative precision
        assert abs(got - ref) <= 1e-10 * ref + 1e-300


def test_naive_cardano_loses_digits_stable_form_does_not():
    # small force, stiff cable: v ~ -u in Eq. 10 and the sum cancels
    tau, f_c, es = 200.0, 1e-9, 1e5
    tau_r, f_r = tau / es, f_c / es
    a = f_r / 16
    sd = math.sqrt(f_r**2 / 256 + tau_r**3 / 216)
    naive = np.cbrt(a + sd) + np.cbrt(a - sd)
    ref = float(ref_deflection_eq9(tau, f_c, es))
    assert abs(naive - ref) / ref > 1e-8  # the textbook form is visibly wrong here
    stable = float(col.deflection_paper(tau_r, f_r))
    assert abs(stable - ref) / ref < 1e-14


def test_depressed_cubic_root_both_signs_and_zero():
    p = np.array([0.0, 0.0, 1.0, 2.5, 1e-8])
    q = np.array([0.0, -8.0, 3.0, -1e-9, 5.0])
    t = col.depressed_cubic_root(p, q)
    resid = np.abs(t**3 + p * t + q)
    assert np.all(resid <= 1e-14 * np.maximum(1, np.abs(q)))
    assert t[0] == 0.0 and t[1] == pytest.approx(2.0)
    with pytest.raises(InputError):
        col.depressed_cubic_root(-1.0, 1.0)


def test_delta_tau_paper_broadcasts():
    tau = np.linspace(0, 80, 9)[:, None]
    f = np.array([5.0, 10.0, 20.0])[None, :]
    out = col.delta_tau_paper(tau, f, 625.0)
    assert out.shape == (9, 3)
    assert np.all(np.diff(out, axis=0) < 0)  # decreasing in tau
    assert np.all(np.diff(out, axis=1) > 0)  # increasing in f_c


@pytest.mark.parametrize("bad", [{"tau": -1.0}, {"f_c": -0.1}, {"es": 0.0}, {"es": math.inf}])
def test_delta_tau_paper_rejects_bad_input(bad):
    kw = {"tau": 30.0, "f_c": 20.0, "es": 1e4, **bad}
    with pytest.raises(InputError):
        col.delta_tau_paper(**kw)


# ------------------------------------------------------------------------ Eq. 11
def test_corrected_eq11_is_the_composition():
    tau = np.array([0.5, 10.0, 30.0, 80.0, 150.0])
    for es in (625.0, 1e4):
        for f in (2.0, 20.0, 50.0):
            ref = np.array([ref_delta_tau_paper(t, f, es) for t in tau])
            np.testing.assert_allclose(col.eq11_corrected(tau, f, es), ref, rtol=1e-8)


def test_printed_eq11_is_wrong():
    # tau = 30 N, f_c = 20 N, ES = 1e4 N: the composition gives 60.55 N
    ref = ref_delta_tau_paper(30.0, 20.0, 1e4)
    assert ref == pytest.approx(60.5506, abs=1e-4)
    printed = complex(col.eq11_printed(30.0, 20.0, 1e4))
    assert abs(printed.imag) > 1e3  # square root of a negative number: not a tension at all
    # flipping the sign of 1/4 alone is not enough: the cross term -tau_R/3 is missing
    tau_r, f_r = 30.0 / 1e4, 20.0 / 1e4
    a, sd = f_r / 16, math.sqrt(f_r**2 / 256 + tau_r**3 / 216)
    u, v = np.cbrt(a + sd), np.cbrt(a - sd)
    sign_fixed = 1e4 * (-1 + 2 * math.sqrt(u * u + v * v + 0.25))
    assert sign_fixed / ref > 1.3


# ------------------------------------------------------------------- exact model
@settings(max_examples=150, deadline=None)
@given(
    tau=st.floats(0.0, 200.0),
    f_c=st.floats(1e-3, 50.0),
    log_es=st.floats(2.0, 5.0),
    x=st.floats(0.01, 0.99),
)
def test_exact_model_round_trip_with_closed_form_inverse(tau, f_c, log_es, x):
    es = 10.0**log_es
    dt = float(col.delta_tau_exact(tau, f_c, es, x))
    assert dt > 0
    f_back = float(col.contact_force_exact(tau, dt, es, x))
    assert f_back == pytest.approx(f_c, rel=1e-10)


@pytest.mark.parametrize(
    ("tau", "f_c", "es", "x"),
    [(30.0, 20.0, 1e4, 0.5), (30.0, 20.0, 625.0, 0.1), (0.0, 20.0, 625.0, 0.03), (80, 5, 1e3, 0.8)],
)
def test_exact_model_against_vector_equilibrium(tau, f_c, es, x):
    d = float(col.deflection_exact(tau / es, f_c / es, x))
    f_vec, e_vec = ref_force_exact(d, x, tau / es)
    assert f_vec * es == pytest.approx(f_c, rel=1e-10)
    assert float(col.delta_tau_exact(tau, f_c, es, x)) == pytest.approx(es * e_vec, rel=1e-9)
    # and an independent scalar root of the same equilibrium
    d_ref = brentq(lambda z: ref_force_exact(z, x, tau / es)[0] - f_c / es, 0, 10, xtol=1e-15)
    assert d == pytest.approx(d_ref, rel=1e-9)


def test_exact_midpoint_satisfies_appendix_a_without_approximation():
    tau, f_c, es, l_cable = 30.0, 20.0, 625.0, 2.7  # any length: the model is normalised
    dt = float(col.delta_tau_exact(tau, f_c, es, 0.5))
    dl = dt * l_cable / es  # A.2
    dc = float(col.deflection_exact(tau / es, f_c / es, 0.5)) * l_cable
    assert math.hypot(dc, l_cable / 2) == pytest.approx(0.5 * (l_cable + dl), rel=1e-12)  # A.5
    sin_a = dc / (0.5 * (l_cable + dl))  # A.3
    assert 2 * (tau + dt) * sin_a == pytest.approx(f_c, rel=1e-12)  # A.1


def test_paper_model_is_the_small_deflection_limit_of_the_exact_one():
    tau = np.array([0.0, 5.0, 30.0, 80.0, 200.0])[:, None]
    f = np.array([0.01, 1.0, 5.0, 20.0, 50.0])[None, :]
    for es in (625.0, 1e4, 1e5):
        d = col.deflection_paper(tau / es, f / es)
        ex = col.delta_tau_exact(tau, f, es, 0.5)
        pa = col.delta_tau_paper(tau, f, es)
        rel = np.abs(ex - pa) / ex
        assert np.all(rel <= 4.0 * d**2 + 1e-12)
        assert np.all(pa <= ex)  # the paper's mid-point threshold errs on the safe side


def test_exact_model_is_symmetric_and_easiest_to_detect_at_mid():
    x = np.linspace(0.005, 0.5, 200)
    for es in (625.0, 1e4):
        for tau in (0.0, 10.0, 30.0, 80.0, 150.0):
            for f in (1.0, 20.0, 50.0):
                dt = col.delta_tau_exact(tau, f, es, x)
                np.testing.assert_allclose(dt, col.delta_tau_exact(tau, f, es, 1 - x), rtol=1e-11)
                assert np.all(np.diff(dt) > 0)  # increasing towards the mid-point
    # the paper's argument holds for a fixed displacement (Fig. 6) - and only then
    e = col.elongation_at_deflection(0.05, np.linspace(0.01, 0.99, 99))
    assert np.argmin(e) == 49


def _contact_equilibrium(tau: float, es: float, x: float, d: float) -> tuple[float, float]:
    """Contact force [N] and tension increase [N] of a cable A = (0, 0), B = (1, 0)
    (normalised length) pushed to I = (x, d): the cable tension tau + ES e, e = |AI| +
    |IB| - 1, pulls I along both unit vectors towards A and B; the hand balances their
    sum (plain vector geometry, independent of cdpr_ws.collision)."""
    i = np.array([x, d])
    ia, ib = -i, np.array([1.0, 0.0]) - i
    e = np.linalg.norm(ia) + np.linalg.norm(ib) - 1.0
    pull = ia / np.linalg.norm(ia) + ib / np.linalg.norm(ib)
    return (tau + es * e) * float(np.linalg.norm(pull)), es * e


def _ref_delta_tau(tau: float, f_c: float, es: float, x: float) -> float:
    d = brentq(
        lambda d: _contact_equilibrium(tau, es, x, d)[0] - f_c, 1e-12, 2.0, xtol=1e-15, rtol=1e-14
    )
    return _contact_equilibrium(tau, es, x, d)[1]


def _ref_contact_force(tau: float, delta_tau: float, es: float, x: float) -> float:
    d = brentq(
        lambda d: _contact_equilibrium(tau, es, x, d)[1] - delta_tau,
        1e-12,
        2.0,
        xtol=1e-15,
        rtol=1e-14,
    )
    return _contact_equilibrium(tau, es, x, d)[0]


def test_worst_case_is_near_the_ends_with_numbers():
    # tau = 30 N, f_c = 20 N, ES = 625 N (CRAFT calibrated): the exact model against an
    # independent root solve of the contact equilibrium at the mid-point and near an end
    tau, f_c, es = 30.0, 20.0, 625.0
    mid = float(col.delta_tau_exact(tau, f_c, es, 0.5))
    near_end = float(col.delta_tau_exact(tau, f_c, es, 0.05))
    assert mid == pytest.approx(_ref_delta_tau(tau, f_c, es, 0.5), rel=1e-9)
    assert near_end == pytest.approx(_ref_delta_tau(tau, f_c, es, 0.05), rel=1e-9)
    assert mid == pytest.approx(15.6, abs=0.05) and near_end == pytest.approx(5.5, abs=0.05)
    assert near_end < 0.4 * mid  # the worst case (least increase) is near the ends
    # the force needed at x = 0.05 to reach the paper's mid-point increase (Eq. 9 by
    # numpy.roots, independent of delta_tau_paper)
    r = np.roots([1.0, 0.0, tau / es / 2, -f_c / es / 8])
    d_mid = float(r[np.argmin(np.abs(r.imag))].real)
    paper_mid = es * (np.sqrt(1 + 4 * d_mid * d_mid) - 1)
    assert float(col.delta_tau_paper(tau, f_c, es)) == pytest.approx(paper_mid, rel=1e-10)
    f_needed = float(col.contact_force_exact(tau, paper_mid, es, 0.05))
    assert f_needed == pytest.approx(_ref_contact_force(tau, paper_mid, es, 0.05), rel=1e-9)
    assert f_needed > 1.5 * f_c


def test_exact_model_rejects_end_points():
    for x in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(InputError, match="fraction"):
            col.delta_tau_exact(30.0, 20.0, 1e4, x)


def test_exact_zero_force_and_nan():
    assert float(col.delta_tau_exact(30.0, 0.0, 1e4, 0.3)) == 0.0
    assert np.isnan(col.delta_tau_exact(np.nan, 1.0, 1e4, 0.3))


# --------------------------------------------------------------------- thresholds
def test_threshold_mid_is_paper_model():
    tau = np.linspace(0, 80, 17)
    thr = col.tension_threshold(tau, 20.0, 1e4)
    np.testing.assert_allclose(thr, tau + col.delta_tau_paper(tau, 20.0, 1e4), rtol=0, atol=0)


def test_threshold_range_is_the_minimum_over_the_range():
    tau = np.array([0.0, 20.0, 60.0])
    for lo, hi in [(0.1, 0.6), (0.3, 0.95), (0.45, 0.55), (0.2, 0.3)]:
        xs = np.linspace(lo, hi, 401)
        dense = col.delta_tau_exact(tau[:, None], 19.95, 625.0, xs[None, :]).min(axis=1)
        got = col.admissible_tension_increase(tau, 19.95, 625.0, (lo, hi))
        np.testing.assert_allclose(got, dense, rtol=1e-12)


def test_threshold_per_cable_ranges_and_unreachable():
    x0 = np.array([0.2, 0.5, np.nan])
    x1 = np.array([0.9, 0.6, np.nan])
    out = col.admissible_tension_increase(np.full((4, 3), 30.0), 20.0, 625.0, (x0, x1))
    assert out.shape == (4, 3)
    np.testing.assert_allclose(out[:, 0], col.delta_tau_exact(30.0, 20.0, 625.0, 0.9))
    np.testing.assert_allclose(out[:, 1], col.delta_tau_exact(30.0, 20.0, 625.0, 0.6))
    assert np.all(np.isinf(out[:, 2]))


@pytest.mark.parametrize("bad", ["middle", (0.6, 0.4), (0.0, 0.5), 1.2])
def test_threshold_rejects_bad_contact(bad):
    with pytest.raises(InputError):
        col.tension_threshold(30.0, 20.0, 1e4, contact=bad)


# ------------------------------------------------------------------ contact ranges
def _anchors(robot, pose):
    r = rotation_matrix(*pose[3:])
    return np.asarray(pose[:3]) + robot.b @ r.T  # B_i = p + R b_i


def test_contact_ranges_match_heights(craft):
    pose = np.array([2.0, 2.2, 1.2, 0.05, -0.03, 0.1])
    cr = col.contact_ranges(craft, pose, z_band=(0.5, 2.0), end_margin=0.1)
    b_pts = _anchors(craft, pose)
    za, zb = craft.a[:, 2], b_pts[:, 2]
    length = np.linalg.norm(craft.a - b_pts, axis=1)
    np.testing.assert_allclose(cr.length, length, rtol=1e-12)
    assert np.all(cr.reachable)
    z_at_min = za + cr.x_min * (zb - za)
    np.testing.assert_allclose(z_at_min, 2.0, atol=1e-12)  # exit points are above the band
    # the platform anchors are inside the band: the range stops 0.1 m before B_i
    np.testing.assert_allclose((1 - cr.x_max) * length, 0.1, rtol=1e-12)
    np.testing.assert_allclose(cr.x_worst, cr.x_max)  # the platform end is farther from 1/2


def test_contact_ranges_unreachable_and_union(craft):
    poses = np.array([[1.8, 2.0, 2.4, 0, 0, 0], [1.8, 2.0, 1.0, 0, 0, 0]])
    cr = col.contact_ranges(craft, poses)
    assert cr.x_min.shape == (2, craft.m)
    assert not np.any(cr.reachable[0])  # platform above 2.0 m: nothing to touch
    assert np.all(np.isnan(cr.x_min[0]))
    u = cr.union()
    assert u.x_min.shape == (craft.m,)
    np.testing.assert_array_equal(u.x_min, cr.x_min[1])
    high = col.contact_ranges(craft, poses[0])
    thr = col.admissible_tension_increase(np.full(craft.m, 30.0), 20.0, 625.0, high)
    assert np.all(np.isinf(thr))


def test_contact_ranges_rejects_bad_band(craft):
    with pytest.raises(InputError, match="z_band"):
        col.contact_ranges(craft, np.zeros(6), z_band=(2.0, 0.5))
    with pytest.raises(InputError, match="end_margin"):
        col.contact_ranges(craft, np.zeros(6), end_margin=-1)


# --------------------------------------------------------------------- calibration
def synthetic(es=625.0, n=60, sigma=0.3, seed=0, outliers=(), offset=0.0):
    rng = np.random.default_rng(seed)
    tau = rng.uniform(5, 80, n)
    f = rng.choice([5.0, 10.0, 15.0, 20.0], n)
    meas = tau + col.delta_tau_paper(tau, f, es) + offset + rng.normal(0, sigma, n)
    for i in outliers:
        meas[i] += 8.0
    return col.CalibrationData(tau=tau, f_c=f, tau_total=meas, source="synthetic")


def test_calibration_recovers_es_with_outliers():
    data = synthetic(outliers=(3, 17, 41))
    res = col.calibrate_es(data)
    assert res.es_ci[0] < 625.0 < res.es_ci[1]
    assert res.es == pytest.approx(625.0, rel=0.02)
    assert sorted(res.outlier_rows.tolist()) == [4, 18, 42]  # rows are 1-based
    assert res.dof == 60 - 3 - 1
    assert 0 < res.mean_rel_error < res.max_rel_error
    # relative error as in section 2.3
    i = np.nonzero(res.inliers)[0][0]
    model = col.delta_tau_paper(data.tau[i], data.f_c[i], res.es)
    assert res.rel_error[i] == pytest.approx(abs(model - data.delta_tau[i]) / model)


def test_calibration_with_offset():
    data = synthetic(es=1e4, offset=1.5, seed=3, outliers=(5,))
    plain = col.calibrate_es(data)
    res = col.calibrate_es(data, fit_offset=True)
    assert res.es_ci[0] < 1e4 < res.es_ci[1]
    assert res.offset_ci[0] < 1.5 < res.offset_ci[1]
    assert res.rmse < plain.rmse


def test_calibration_interval_coverage():
    """The 95 % interval covers the true ES in a binomial share of independent data sets:
    hits ~ Binomial(trials, 0.95). The acceptance region is the central 99.9 % of that
    law (364..393 of 400), so a correct interval passes but for 1 seed set in 1000, and
    one too narrow (a 90 % quantile: 353 hits) or too wide (99.9 %: 399) fails. (A 99 %
    quantile gives 390 and passes: the realised coverage at n = 25 with outlier
    rejection is about 93 %, below the nominal 95 %, so 400 sets cannot tell it apart.)"""
    from scipy.stats import binom

    trials = 400
    hits = 0
    for seed in range(trials):
        res = col.calibrate_es(synthetic(n=25, sigma=0.5, seed=100 + seed))
        assert res.confidence == 0.95
        hits += res.es_ci[0] < 625.0 < res.es_ci[1]
    lo, hi = binom.ppf(0.0005, trials, 0.95), binom.isf(0.0005, trials, 0.95)
    assert hi < trials  # the check has an upper side
    assert lo <= hits <= hi, f"{hits}/{trials} intervals cover ES (accepted {lo:g}..{hi:g})"


def test_exact_fit_is_flagged_not_a_zero_width_interval():
    """Two identical rows fit ES exactly: RSS = 0, so the interval has zero width. That
    is flagged and warned, not reported as a certainty; noisy data are not flagged."""
    tau, f = np.array([20.0, 20.0]), np.array([10.0, 10.0])
    meas = tau + col.delta_tau_paper(tau, f, 625.0)
    data = col.CalibrationData(tau=tau, f_c=f, tau_total=meas, source="twins.csv")
    with pytest.warns(CdprWarning, match="twins.csv: the 2 samples used fit the model exactly"):
        res = col.calibrate_es(data)
    assert res.exact_fit and res.to_dict()["exact_fit"] is True
    assert res.es == pytest.approx(625.0, rel=1e-6)
    assert res.es_ci[1] - res.es_ci[0] < 1e-6 * res.es  # the zero width it warns about
    assert not col.calibrate_es(synthetic(seed=4)).exact_fit


def test_offset_fit_covers_the_true_es_on_the_fixture_design():
    """The fixture's design (its tau and f_c columns, sigma 0.4 N, ES = 625 N, no
    offset) with the offset fitted: the 95 % interval covers 625 N in about 95 % of
    seeded repetitions. The fixture's own draw, whose --offset interval [644, 677] N
    excludes 625 N, is one of the unlucky ~5 % (docs/collision.md, section 9)."""
    from pathlib import Path

    fixture = col.read_calibration_csv(Path(__file__).parent / "data" / "calibration_craft.csv")
    rng = np.random.default_rng(12)
    trials, hits = 60, 0
    for _ in range(trials):
        meas = fixture.tau + col.delta_tau_paper(fixture.tau, fixture.f_c, 625.0)
        meas = meas + rng.normal(0, 0.4, fixture.n)
        data = col.CalibrationData(tau=fixture.tau, f_c=fixture.f_c, tau_total=meas)
        res = col.calibrate_es(data, fit_offset=True)
        hits += res.es_ci[0] <= 625.0 <= res.es_ci[1]
    assert 0.85 <= hits / trials <= 1.0


def _write(tmp_path, text, name="cal.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_calibration_csv(tmp_path):
    p = _write(tmp_path, "# bench, 2024\ntau,f_c,tau_total,note\n10,5,20.5,a\n\n30,20,45,b\n")
    data = col.read_calibration_csv(p)
    np.testing.assert_array_equal(data.tau, [10, 30])
    np.testing.assert_array_equal(data.rows, [3, 5])
    assert data.x is None


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("tau,tau_total\n1,2\n", r"missing column\(s\) 'f_c'"),
        ("tau,f_c,tau_total\n1,2,abc\n", r"line 2, column 'tau_total': not a number: 'abc'"),
        ("tau,f_c,tau_total\n1,2,3\n1,x2,3\n", r"line 3, column 'f_c': not a number: 'x2'"),
        ("tau,f_c,tau_total\n1,-2,3\n", r"line 2, column 'f_c': must be >= 0"),
        ("tau,f_c,tau_total\n1,2,nan\n", r"line 2, column 'tau_total': not finite"),
        ("tau,f_c,tau_total\n1,2\n", r"line 2: 2 fields, expected 3"),
        ("tau,f_c,tau_total\n", "no data rows"),
        ("# only a comment\n", "empty"),
        ("tau,f_c,tau_total,x\n1,2,3,1.5\n", "column 'x'"),
    ],
)
def test_bad_calibration_files(tmp_path, text, pattern):
    p = _write(tmp_path, text)
    with pytest.raises(DataFileError, match=pattern) as info:
        col.read_calibration_csv(p)
    assert str(p) in str(info.value)


def test_too_few_points(tmp_path):
    p = _write(tmp_path, "tau,f_c,tau_total\n10,20,40\n")
    data = col.read_calibration_csv(p)
    with pytest.raises(DataFileError, match=r"1 sample\(s\), but fitting 1 parameter") as info:
        col.calibrate_es(data)
    assert str(p) in str(info.value)
    p2 = _write(tmp_path, "tau,f_c,tau_total\n10,20,40\n20,20,45\n", "two.csv")
    with pytest.raises(DataFileError, match="2 parameter"):
        col.calibrate_es(col.read_calibration_csv(p2), fit_offset=True)


def test_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="cannot read"):
        col.read_calibration_csv(tmp_path / "nope.csv")


def test_calibration_fixture_file(tmp_path):
    from pathlib import Path

    data = col.read_calibration_csv(Path(__file__).parent / "data" / "calibration_craft.csv")
    res = col.calibrate_es(data)
    # the fixture was generated from ES = 625 N with 0.4 N noise and two outliers
    assert res.es_ci[0] < 625.0 < res.es_ci[1]
    assert len(res.outlier_rows) == 2


def test_exact_deflection_converges_at_the_rounding_floor():
    """Inputs where Newton used to oscillate by a few ulps until the iteration cap; the
    root must satisfy the contact equilibrium, computed here independently."""
    from cdpr_ws.collision import deflection_exact

    rng = np.random.default_rng(7)
    n = 20000
    tr = np.concatenate([[10.75, 11.75, 0.0, 10.0], rng.uniform(0, 20, n)])
    fr = np.concatenate([[19.95, 19.95, 19.95, 10.0], rng.uniform(1e-6, 20, n)])
    x = np.concatenate(
        [[0.9700082489384741, 0.970069891029607, 0.97, 6.26e-5], rng.uniform(1e-5, 1 - 1e-5, n)]
    )
    d = deflection_exact(tr, fr, x)
    la, lb = np.hypot(x, d), np.hypot(1 - x, d)
    tension = tr + (la + lb - 1.0)  # normalised Hooke's law on the total elongation
    force = tension * np.hypot(x / la - (1 - x) / lb, d / la + d / lb)
    np.testing.assert_allclose(force, fr, rtol=1e-9)


def test_transversal_force_convention_gives_up_to_8_percent_more():
    """delta_tau_exact takes f_c along the bisector (a frictionless hand). With f_c the
    component normal to A-B instead, the same force gives a larger dtau: +7 to +8 % at
    x = 0.05 for ES = 625 N, nothing at x = 1/2 (docs/collision.md#force-convention).
    Both conventions solved here with brentq, independently of deflection_exact."""

    def terms(d, x):
        la, lb = math.hypot(x, d), math.hypot(1 - x, d)
        normal = d * (1 / la + 1 / lb)
        return la + lb - 1, math.hypot((1 - x) / lb - x / la, normal), normal

    def dtau(tau, f, es, x, which):
        d = brentq(lambda d: (tau / es + terms(d, x)[0]) * terms(d, x)[which] - f / es, 1e-14, 0.5)
        return es * terms(d, x)[0]

    for tau in (0.0, 5.0, 20.0):
        bisector = dtau(tau, 20.0, 625.0, 0.05, 1)
        assert float(col.delta_tau_exact(tau, 20.0, 625.0, 0.05)) == pytest.approx(bisector)
        ratio = dtau(tau, 20.0, 625.0, 0.05, 2) / bisector
        assert 1.07 < ratio < 1.085
    mid = dtau(20.0, 20.0, 625.0, 0.5, 2)
    assert mid == pytest.approx(float(col.delta_tau_exact(20.0, 20.0, 625.0, 0.5)), rel=1e-9)
