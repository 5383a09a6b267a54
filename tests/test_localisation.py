"""Contact localisation: the estimator against an independent equilibrium solve, the
Cramer-Rao bound against an independent Fisher information and Monte Carlo, the streaming
path against the batch path, invariance to the cable numbering, degenerate cases."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import null_space
from scipy.optimize import fsolve

from cdpr_ws import localisation as loc
from cdpr_ws.errors import InputError
from cdpr_ws.model import get_model
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions

from .conftest import asymmetric_robot

CENTRE = np.array([1.9, 2.1, 1.3, 0.0, 0.0, 0.0])
TILTED = np.array([2.2, 1.8, 1.0, 0.05, -0.04, 0.08])
NO_MODEL_ERROR = loc.ModelError.none()  # data with sensor noise only: the estimator's own bound


# --------------------------------------------------------- the independent forward model
def forward_fsolve(
    robot: Robot,
    pose: np.ndarray,
    k: int,
    x: float,
    f: float,
    es: float,
    push_angle: float = 0.0,
    null_mix: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tensions and path lengths with a hand on cable k (0-based), rigid platform.

    Solved as one nonlinear system with scipy's fsolve, from the definitions only:
    unknowns delta (lateral displacement of the contact point C along a normal n of the
    cable), tau_k, and mu (6), with the other cables at tau0 + W_-k^T mu + null_mix n1
    (n1 a unit vector of ker W_-k: any equilibrium distribution is allowed). Equations:
    Hooke on the path length (relative to the straight length at tau0, as the exact
    contact model); the hand force |tau_k (u_CA + u_CB)| = f; the platform's 6
    equilibrium equations with cable k pulling along B -> C.
    Returns (tau (m,), lengths (m,), C (3,)).
    """
    st_ = get_model(robot).statics(pose)
    W, w_g, lengths, u_all = st_.W[0], st_.w_g[0], st_.lengths[0], st_.u[0]
    tau0 = solve_tensions(robot, pose).tau[0]
    m = robot.m
    others = [i for i in range(m) if i != k]
    wo = W[:, others]
    n1 = null_space(wo)[:, 0]
    a = robot.a[k]
    b = a - lengths[k] * u_all[k]
    l0 = lengths[k]
    axis = (b - a) / l0
    # a normal of the cable: horizontal, rotated by push_angle about the cable
    nh = np.cross(axis, [0.0, 0.0, 1.0])
    nh /= np.linalg.norm(nh)
    nv = np.cross(axis, nh)
    n = math.cos(push_angle) * nh + math.sin(push_angle) * nv
    r_b = b - pose[:3]

    def unpack(z):
        delta, tau_k, mu = z[0], z[1], z[2:]
        c = a + x * (b - a) + delta * n
        tau_o = tau0[others] + wo.T @ mu + null_mix * n1
        return c, tau_k, tau_o

    def eqs(z):
        c, tau_k, tau_o = unpack(z)
        la, lb = np.linalg.norm(a - c), np.linalg.norm(b - c)
        hooke = tau_k - tau0[k] - es * (la + lb - l0) / l0
        hand = tau_k * np.linalg.norm((a - c) / la + (b - c) / lb) - f
        u_bc = (c - b) / lb
        wrench = wo @ tau_o + tau_k * np.concatenate([u_bc, np.cross(r_b, u_bc)]) + w_g
        return np.concatenate([[hooke, hand], wrench])

    delta0 = f * x * (1 - x) * l0 / max(tau0[k], 1.0)
    z0 = np.concatenate([[delta0, tau0[k] + f], np.zeros(6)])
    z, _, ier, msg = fsolve(eqs, z0, full_output=True, xtol=1e-13)
    # ier 5 means "no further improvement": the residual below is the real check
    assert ier in (1, 5) or np.max(np.abs(eqs(z))) < 1e-10, msg
    assert np.max(np.abs(eqs(z))) < 1e-10
    c, tau_k, tau_o = unpack(z)
    tau = np.empty(m)
    tau[others] = tau_o
    tau[k] = tau_k
    out_lengths = lengths.copy()
    out_lengths[k] = np.linalg.norm(a - c) + np.linalg.norm(b - c)
    return tau, out_lengths, c


CASES = [
    # (robot, pose, cable 1..m, x, f [N], push angle [rad], null mix [N])
    ("craft", CENTRE, 1, 0.5, 10.0, 0.0, 0.0),
    ("craft", CENTRE, 8, 0.9, 10.0, 0.0, 3.0),
    ("craft", CENTRE, 4, 0.2, 20.0, 1.0, -2.0),
    ("craft", TILTED, 6, 0.7, 5.0, -0.6, 1.0),
    ("asym", np.array([2.7, 2.2, 1.2, 0.1, -0.05, 0.2]), 3, 0.8, 15.0, 2.0, 0.5),
    ("asym", np.array([2.6, 2.1, 1.4, 0.0, 0.0, 0.1]), 7, 0.35, 8.0, 0.3, -1.0),
]


def _robot(name: str, craft: Robot) -> Robot:
    return craft if name == "craft" else asymmetric_robot()


@pytest.mark.parametrize("case", CASES)
def test_noise_free_recovery_against_independent_equilibrium(craft, case):
    name, pose, cable, x, f, push, mix = case
    robot = _robot(name, craft)
    es = robot.cable.es_calibrated
    tau, lengths, c = forward_fsolve(robot, pose, cable - 1, x, f, es, push, mix)
    est = loc.estimate_contact(robot, pose, tau, lengths, cable)
    assert abs(est.x[0] - x) < 1e-6
    assert abs(est.f[0] - f) < 1e-6 * f
    np.testing.assert_allclose(est.contact_point[0], c, atol=1e-6)
    assert abs(est.tension[0] - tau[cable - 1]) < 1e-6
    # noise-free data fit the model exactly: chi^2 ~ 0
    assert est.chi2[0] < 1e-12


def test_recovery_with_stiff_cable(craft):
    """The estimator needs no ES: the same holds for the axial 1e4 N (a small bend)."""
    tau, lengths, _ = forward_fsolve(craft, CENTRE, 2, 0.6, 20.0, 1e4, 0.4, 0.0)
    est = loc.estimate_contact(craft, CENTRE, tau, lengths, 3)
    assert abs(est.x[0] - 0.6) < 1e-6 and abs(est.f[0] - 20.0) < 1e-6 * 20


def test_contact_state_matches_the_independent_solve(craft):
    """The library's forward model (exact contact model + least-squares redistribution)
    equals the fsolve system with null_mix = 0."""
    for cable, x, f, push in ((2, 0.4, 12.0, 0.0), (7, 0.85, 6.0, 0.9)):
        tau, lengths, c = forward_fsolve(craft, CENTRE, cable - 1, x, f, 625.0, push, 0.0)
        state = loc.contact_state(craft, CENTRE, cable, x, f, push_angle=push)
        np.testing.assert_allclose(state.tau, tau, atol=1e-7)
        np.testing.assert_allclose(state.lengths, lengths, atol=1e-10)
        np.testing.assert_allclose(state.contact_point, c, atol=1e-9)


def test_batch_over_poses_and_samples(craft):
    """(N, 6) poses with (N, m) samples give the per-pose answers."""
    poses = np.array([CENTRE, TILTED])
    s1 = loc.contact_state(craft, CENTRE, 5, 0.7, 10.0)
    s2 = loc.contact_state(craft, TILTED, 5, 0.4, 14.0)
    tau = np.array([s1.tau, s2.tau])
    lengths = np.array([s1.lengths, s2.lengths])
    est = loc.estimate_contact(craft, poses, tau, lengths, 5)
    np.testing.assert_allclose(est.x, [0.7, 0.4], atol=1e-9)
    np.testing.assert_allclose(est.f, [10.0, 14.0], rtol=1e-9)
    one = loc.estimate_contact(craft, TILTED, s2.tau, s2.lengths, 5)
    np.testing.assert_allclose(one.cov[0], est.cov[1], rtol=1e-10)


# ------------------------------------------------------------------ derivatives
def test_geometry_jacobian_against_finite_differences():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.uniform(-1, 1, 3) + np.array([0, 0, 3.0])
        b = rng.uniform(-0.2, 0.2, 3)
        u_ab = (a - b) / np.linalg.norm(a - b)
        # a lower-segment direction a few degrees off B -> A, and a path a bit longer
        du = rng.normal(size=3) * 0.05
        fv = rng.uniform(10, 60) * (u_ab + du - u_ab * (u_ab @ du))
        length = np.linalg.norm(a - b) * (1 + rng.uniform(1e-3, 2e-2))

        def g(fv, length, a=a, b=b):
            n = np.linalg.norm(fv)
            out = loc._geometry(n, tuple(fv / n), length, tuple(a), tuple(b))
            return np.array([out[0], out[1]])

        out = loc._geometry(
            np.linalg.norm(fv), tuple(fv / np.linalg.norm(fv)), length, tuple(a), tuple(b)
        )
        jac = np.array([[*out[4], out[5]], [*out[6], out[7]]])
        num = np.empty((2, 4))
        for j in range(4):
            h = 1e-6 * (np.linalg.norm(fv) if j < 3 else length)
            e = np.zeros(3)
            if j < 3:
                e[j] = h
                num[:, j] = (g(fv + e, length) - g(fv - e, length)) / (2 * h)
            else:
                num[:, j] = (g(fv, length + h) - g(fv, length - h)) / (2 * h)
        np.testing.assert_allclose(jac, num, rtol=1e-5, atol=1e-7 * np.abs(num).max())


# ------------------------------------------------------------------ streaming
def test_streaming_equals_batch(craft):
    state = loc.contact_state(craft, TILTED, 6, np.array([0.2, 0.5, 0.8, 0.95]), 9.0)
    rng = np.random.default_rng(0)
    tau = state.tau + rng.uniform(-2, 2, state.tau.shape)
    est = loc.estimate_contact(craft, TILTED, tau, state.lengths, 6)
    streamer = loc.ContactLocaliser(craft, TILTED, 6)
    for i in range(4):
        step = streamer.update(tau[i], state.lengths[i])
        assert step.x == pytest.approx(est.x[i], abs=1e-12)
        assert step.f == pytest.approx(est.f[i], rel=1e-12)
        assert step.std_x == pytest.approx(est.std_x[i], rel=1e-10)
        assert step.std_f == pytest.approx(est.std_f[i], rel=1e-10)
        assert step.chi2 == pytest.approx(est.chi2[i], rel=1e-9, abs=1e-12)
        assert step.flags == est.flags[i]
        assert step.confident == bool(est.confident[i])


def test_streaming_nan_is_flagged_not_raised(craft):
    state = loc.contact_state(craft, CENTRE, 2, 0.8, 10.0)
    streamer = loc.ContactLocaliser(craft, CENTRE, 2)
    for bad in (0, 1, 7):
        tau = state.tau.copy()
        tau[bad] = np.nan
        step = streamer.update(tau, state.lengths)
        assert not step.confident and not step.observable
    est = loc.estimate_contact(craft, CENTRE, tau, state.lengths, 2)
    assert not est.confident[0] and not est.observable[0]


# ------------------------------------------------------------------ input checks
def test_input_errors(craft):
    state = loc.contact_state(craft, CENTRE, 2, 0.8, 10.0)
    for cable in (0, 9, 1.0, True):
        with pytest.raises(InputError, match="cable"):
            loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, cable)
    with pytest.raises(InputError, match="tau_measured"):
        loc.estimate_contact(craft, CENTRE, state.tau[:7], state.lengths, 2)
    with pytest.raises(InputError, match="samples"):
        loc.estimate_contact(craft, np.array([CENTRE] * 3), state.tau[None].repeat(2, 0),
                             state.lengths, 2)  # fmt: skip
    with pytest.raises(InputError, match="tension_std"):
        loc.SensorNoise(tension_std=-1.0)
    with pytest.raises(InputError, match="x_tol"):
        loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, 2, x_tol=0.0)
    with pytest.raises(InputError, match="SFW"):
        loc.contact_state(craft, [1.9, 2.1, 2.9, 0, 0, 0], 2, 0.5, 10.0)


# ------------------------------------------------------------ the Cramer-Rao bound
def fisher_crb_independent(robot, pose, state, noise, j_free):
    """The bound on (x, f) from the full measurement model, by finite differences.

    Parameters theta = (C (3), tau_k, tau_j): the contact point, the touched cable's
    tension and one other tension; the remaining m - 2 tensions follow from the platform's
    6 equilibrium equations (m = 8). Measurements h(theta) = (all m tensions, the path
    length |A C| + |C B|), independent noise diag(sigma^2, sigma_L^2); Fisher
    J^T Sigma^-1 J; (x, f) = ((C - A).(B - A)/|AB|^2, tau_k |u_CA + u_CB|).
    """
    st_ = get_model(robot).statics(pose)
    W, w_g, lengths, u_all = st_.W[0], st_.w_g[0], st_.lengths[0], st_.u[0]
    k = state.cable - 1
    a = robot.a[k]
    b = a - lengths[k] * u_all[k]
    r_b = b - pose[:3]
    m = robot.m
    rest = [i for i in range(m) if i not in (k, j_free)]

    def tensions(theta):
        c, tau_k, tau_j = theta[:3], theta[3], theta[4]
        u_bc = (c - b) / np.linalg.norm(c - b)
        w_k = tau_k * np.concatenate([u_bc, np.cross(r_b, u_bc)])
        rhs = -w_g - w_k - tau_j * W[:, j_free]
        tau = np.empty(m)
        tau[rest] = np.linalg.solve(W[:, rest], rhs)
        tau[k], tau[j_free] = tau_k, tau_j
        return tau

    def h(theta):
        c = theta[:3]
        return np.concatenate([tensions(theta), [np.linalg.norm(a - c) + np.linalg.norm(c - b)]])

    def g(theta):
        c, tau_k = theta[:3], theta[3]
        x = (c - a) @ (b - a) / ((b - a) @ (b - a))
        f = tau_k * np.linalg.norm(
            (a - c) / np.linalg.norm(a - c) + (b - c) / np.linalg.norm(b - c)
        )
        return np.array([x, f])

    def jac(fun, theta):
        cols = []
        for i in range(theta.size):
            hstep = 1e-6 * max(1.0, abs(theta[i]))
            e = np.zeros(theta.size)
            e[i] = hstep
            cols.append((fun(theta + e) - fun(theta - e)) / (2 * hstep))
        return np.array(cols).T

    theta = np.concatenate([state.contact_point, [state.tau[k], state.tau[j_free]]])
    np.testing.assert_allclose(tensions(theta), state.tau, atol=1e-8)  # same contact
    sig = np.full(m, noise.tension_std)
    length = state.path_length
    sig_l = math.sqrt(noise.encoder_step**2 / 12 + (length * sig[k] / noise.es) ** 2)
    winv = np.diag(1.0 / np.concatenate([sig, [sig_l]]) ** 2)
    jh = jac(h, theta)
    fisher = jh.T @ winv @ jh
    jg = jac(g, theta)
    return jg @ np.linalg.solve(fisher, jg.T)


@pytest.mark.parametrize(
    "cable, x, f, push, j_free",
    [(1, 0.5, 10.0, 0.0, 4), (8, 0.92, 10.0, 0.7, 2), (5, 0.7, 18.0, -1.2, 0)],
)
def test_crb_against_independent_fisher(craft, cable, x, f, push, j_free):
    noise = loc.SensorNoise.for_robot(craft)
    crb = loc.contact_crb(craft, CENTRE, cable, x, f, noise=noise, push_angle=push)
    ref = fisher_crb_independent(craft, CENTRE, crb.state, noise, j_free)
    np.testing.assert_allclose(crb.cov, ref, rtol=2e-4, atol=1e-12)


def test_crb_scales_with_samples_and_noise(craft):
    """n averaged samples divide the bound by n; with no quantisation, doubling the
    tension noise doubles the std (both terms scale with sigma_tau)."""
    base = loc.SensorNoise.for_robot(craft, encoder_step=0.0)
    one = loc.contact_crb(craft, CENTRE, 3, 0.8, 10.0, noise=base)
    ten = loc.contact_crb(craft, CENTRE, 3, 0.8, 10.0, noise=base, n_samples=10)
    np.testing.assert_allclose(ten.cov, one.cov / 10, rtol=1e-10)
    dbl = loc.contact_crb(
        craft, CENTRE, 3, 0.8, 10.0, noise=replace(base, tension_std=2 * base.tension_std)
    )
    np.testing.assert_allclose(dbl.std_x, 2 * one.std_x, rtol=1e-10)


@pytest.mark.parametrize("dist", ["gauss", "uniform"])
@pytest.mark.parametrize("cable, x, f", [(4, 0.9, 15.0), (1, 0.6, 10.0)])
def test_monte_carlo_spread_matches_the_bound(craft, dist, cable, x, f):
    """The estimator is efficient: over 600 noisy draws its std is within 10 % of the
    bound (3 sampling sigmas) and its bias below 0.2 std, for Gaussian and for uniform
    noise of the same variance (the paper's band is uniform). The noise is that of a
    16-sample mean, where the problem is close to linear; at the single-sample noise the
    spread exceeds the bound by up to ~20 % (x) and ~50 % (f) (docs/collision.md)."""
    noise = loc.SensorNoise.for_robot(craft).averaged(16)
    crb = loc.contact_crb(craft, CENTRE, cable, x, f, noise=noise)
    rng = np.random.default_rng(11)
    n = 600
    s = float(noise.tension_std)
    if dist == "gauss":
        e_tau = rng.normal(0, s, (n, craft.m))
    else:
        e_tau = rng.uniform(-s * math.sqrt(3), s * math.sqrt(3), (n, craft.m))
    sig_l = float(noise.length_std(crb.state.path_length, s))
    lengths = np.repeat(crb.state.lengths[None], n, 0)
    lengths[:, cable - 1] += rng.normal(0, sig_l, n)
    # sensor noise only: the bound is the Cramer-Rao one, without the model errors
    est = loc.estimate_contact(
        craft, CENTRE, crb.state.tau + e_tau, lengths, cable, noise=noise,
        model_error=loc.ModelError.none(),
    )  # fmt: skip
    for val, true, std in ((est.x, x, crb.std_x), (est.f, f, crb.std_f)):
        assert np.std(val) == pytest.approx(float(std), rel=0.10)
        assert abs(np.mean(val) - true) < 0.2 * float(std)
    # the reported covariance is the bound at the estimate: close to the true bound
    assert np.median(est.std_x) == pytest.approx(float(crb.std_x), rel=0.05)
    # chi^2 with 4 degrees of freedom has mean 4 (std of the mean 2.8 / sqrt(600))
    assert np.mean(est.chi2) == pytest.approx(4.0, abs=0.35)


def test_force_is_the_likelihood_minimum(craft):
    """The estimated force minimises the negative log-likelihood, written directly from
    W and the measurements and minimised by scipy (Nelder-Mead, no gradients)."""
    from scipy.optimize import minimize

    sig = math.sqrt(4 / 3)
    rng = np.random.default_rng(5)
    st_ = get_model(craft).statics(TILTED)
    W, w_g = st_.W[0], st_.w_g[0]
    for cable, x, f in ((3, 0.8, 10.0), (7, 0.55, 4.0), (2, 0.95, 25.0)):
        k = cable - 1
        state = loc.contact_state(craft, TILTED, cable, x, f)
        tau = state.tau + rng.uniform(-2, 2, craft.m)
        others = [i for i in range(craft.m) if i != k]
        w_k = -(w_g + W[:, others] @ tau[others])
        s_inv = np.linalg.inv(sig**2 * W[:, others] @ W[:, others].T)
        b = craft.a[k] - st_.lengths[0, k] * st_.u[0, k]
        r_b = b - TILTED[:3]

        def nll(fv, w_k=w_k, s_inv=s_inv, r_b=r_b, t=tau[k]):
            res = np.concatenate([fv, np.cross(r_b, fv)]) - w_k
            return res @ s_inv @ res + (np.linalg.norm(fv) - t) ** 2 / sig**2

        est = loc.estimate_contact(
            craft, TILTED, tau, state.lengths, cable, model_error=NO_MODEL_ERROR
        )
        ref = minimize(
            nll, est.force[0] + rng.normal(0, 1.0, 3), method="Nelder-Mead",
            options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 20000},
        )  # fmt: skip
        np.testing.assert_allclose(est.force[0], ref.x, atol=1e-6)
        assert nll(est.force[0]) <= ref.fun + 1e-10
        # chi^2 is that minimum plus nothing else
        assert est.chi2[0] == pytest.approx(ref.fun, rel=1e-7)


def test_chi2_quantile_matches_scipy():
    from scipy import stats

    for p in (0.5, 0.9, 0.99, 0.999, 0.999999):
        assert loc._chi2_quantile(p, 4) == pytest.approx(stats.chi2.ppf(p, 4), rel=1e-12)


def test_batch_of_three_samples(craft):
    """N = 3 samples (a (3, 3) stack of per-sample vectors) are not read as one matrix."""
    state = loc.contact_state(craft, CENTRE, 6, np.array([0.6, 0.8, 0.9]), 10.0)
    est = loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, 6)
    np.testing.assert_allclose(est.x, [0.6, 0.8, 0.9], atol=1e-9)
    for i in range(3):
        one = loc.estimate_contact(craft, CENTRE, state.tau[i], state.lengths[i], 6)
        np.testing.assert_allclose(one.cov[0], est.cov[i], rtol=1e-10)


# ------------------------------------------------------------------ correctness
def _permuted(robot: Robot, perm: np.ndarray) -> Robot:
    """The same robot with its cables renumbered: new cable i is old cable perm[i]."""
    return replace(
        robot,
        a=robot.a[perm],
        b=robot.b[perm],
        t_min=robot.t_min[perm],
        t_max=robot.t_max[perm],
        drive=None,
        name=f"{robot.name}-perm",
    )


@settings(max_examples=25, deadline=None)
@given(
    perm=st.permutations(range(8)),
    cable=st.integers(1, 8),
    x=st.floats(0.3, 0.97),
    f=st.floats(2.0, 25.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_estimate_is_invariant_to_the_cable_numbering(craft, perm, cable, x, f, seed):
    perm = np.array(perm)
    state = loc.contact_state(craft, TILTED, cable, x, f)
    rng = np.random.default_rng(seed)
    tau = state.tau + rng.uniform(-2, 2, (3, craft.m))
    lengths = state.lengths + np.eye(craft.m)[cable - 1] * rng.normal(0, 4e-3, (3, 1))
    ref = loc.estimate_contact(craft, TILTED, tau, lengths, cable)
    robot_p = _permuted(craft, perm)
    cable_p = int(np.nonzero(perm == cable - 1)[0][0]) + 1
    est = loc.estimate_contact(robot_p, TILTED, tau[:, perm], lengths[:, perm], cable_p)
    np.testing.assert_allclose(est.x, ref.x, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(est.f, ref.f, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.cov, ref.cov, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(est.chi2, ref.chi2, rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(est.flags, ref.flags)


def never_confidently_wrong(robot, pose, cable, x, f, *, est_cable=None, avg=1, n=400, seed=0):
    """Monte Carlo at the paper's noise (uniform tensions, Gaussian path length, both
    those of an avg-sample mean), no model error in the data nor in the estimate.
    Asserts that no confident estimate is off by more than its tolerances (x_tol,
    f_tol); returns the estimate for further checks."""
    noise = loc.SensorNoise.for_robot(robot).averaged(avg)
    state = loc.contact_state(robot, pose, cable, x, f)
    rng = np.random.default_rng(seed)
    s = float(noise.tension_std)
    tau = state.tau + rng.uniform(-s * math.sqrt(3), s * math.sqrt(3), (n, robot.m))
    sig_l = float(noise.length_std(state.path_length, s))
    lengths = np.repeat(state.lengths[None], n, 0)
    lengths[:, cable - 1] += rng.normal(0, sig_l, n)
    est = loc.estimate_contact(
        robot, pose, tau, lengths, est_cable or cable, noise=noise, model_error=NO_MODEL_ERROR
    )
    wrong = ~(np.abs(est.x - x) <= est.x_tol) | ~(np.abs(est.f - f) <= est.f_tol)
    assert not np.any(est.confident & wrong), est.reasons(int(np.argmax(est.confident & wrong)))
    return est


@pytest.mark.parametrize("avg", [1, 16])
def test_contact_at_the_very_ends(craft, avg):
    # next to the exit point the lower segment barely turns: never confident
    est = never_confidently_wrong(craft, CENTRE, 4, 0.002, 10.0, avg=avg)
    assert not np.any(est.confident)
    # next to the anchor the length excess vanishes: flagged, never confidently wrong
    est = never_confidently_wrong(craft, CENTRE, 4, 0.999, 10.0, avg=avg)
    assert np.mean(est.flags & loc.FLAG_SMALL_EXCESS > 0) > 0.9
    # the same case, well inside the band, is confident once averaged
    est = never_confidently_wrong(craft, CENTRE, 4, 0.9, 10.0, avg=avg)
    if avg == 16:
        assert np.mean(est.confident) > 0.9
    # no contact at all: no bend to see
    est = never_confidently_wrong(craft, CENTRE, 4, 0.5, 0.0, avg=avg)
    assert not np.any(est.confident)


def test_contact_at_the_end_noise_free_is_flagged(craft):
    for x in (1e-4, 1 - 1e-5):
        state = loc.contact_state(craft, CENTRE, 2, x, 10.0)
        est = loc.estimate_contact(craft, CENTRE, state.tau, state.lengths, 2)
        assert not est.confident[0]
        assert est.reasons(0)


def test_nearly_parallel_cables(craft):
    """A 9th cable 3.6 cm from cable 1, parallel to it: contacts on cable 1 are never
    confidently wrong, and the wrong hypothesis (cable 9) is never confident."""
    a = np.vstack([craft.a, craft.a[0] + [0.03, 0.02, 0.0]])
    b = np.vstack([craft.b, craft.b[0] + [0.03, 0.02, 0.0]])
    par = replace(craft, a=a, b=b, drive=None, name="craft-parallel", t_min=0.0, t_max=80.0)
    for x, f, avg in ((0.5, 10.0, 1), (0.9, 10.0, 16), (0.9, 20.0, 1)):
        est = never_confidently_wrong(par, CENTRE, 1, x, f, avg=avg)
        if (x, avg) == (0.9, 16):  # the flag does not hold back a well-posed case
            assert np.mean(est.confident) > 0.9
        other = never_confidently_wrong(par, CENTRE, 1, x, f, avg=avg, est_cable=9)
        assert not np.any(other.confident)


@pytest.mark.parametrize(
    "pose, cable",
    [
        # 0.01 m inside the SFW along +x: cables 2 and 4 carry ~0 N
        (np.array([3.36, 2.1, 1.3, 0.0, 0.0, 0.0]), 5),
        (np.array([3.36, 2.1, 1.3, 0.0, 0.0, 0.0]), 1),
        # 0.01 m below the top of the SFW: cable 8 at its 80 N bound
        (np.array([1.9, 2.1, 2.37, 0.0, 0.0, 0.0]), 3),
    ],
)
def test_pose_near_the_sfw_boundary(craft, pose, cable):
    assert solve_tensions(craft, pose).found[0]
    slack = []
    for x, f, avg in ((0.6, 10.0, 1), (0.9, 10.0, 16), (0.95, 20.0, 16)):
        est = never_confidently_wrong(craft, pose, cable, x, f, avg=avg)
        slack.append(np.mean(est.flags & loc.FLAG_SLACK > 0))
    if pose[2] < 2:  # near-zero tensions: the slack flag holds estimates back
        assert max(slack) > 0.5


def test_campaign_confident_is_never_wrong(craft):
    """Ordinary and degenerate cases together (4 cables, 2 poses near the SFW boundary,
    7 positions, 3 forces, 1 and 16 samples; 150 draws each = 50,400 estimates): no
    confident estimate is off by more than its tolerances at the default z = 4. With
    z = 3 some are (the plug-in bound at the estimate is too small when the estimate lands
    towards the anchor), which shows that the campaign can see the failure."""
    b1 = np.array([3.36, 2.1, 1.3, 0.0, 0.0, 0.0])
    bad = {3.0: 0, 4.0: 0}
    confident = {3.0: 0, 4.0: 0}
    for pose, cables in ((CENTRE, (1, 4)), (b1, (1, 5))):
        for cable in cables:
            for x in (0.002, 0.3, 0.6, 0.8, 0.9, 0.95, 0.999):
                for f in (5.0, 10.0, 20.0):
                    for avg in (1, 16):
                        noise = loc.SensorNoise.for_robot(craft).averaged(avg)
                        state = loc.contact_state(craft, pose, cable, x, f)
                        rng = np.random.default_rng(cable * 1000 + avg)
                        s = float(noise.tension_std) * math.sqrt(3)
                        n = 150
                        tau = state.tau + rng.uniform(-s, s, (n, craft.m))
                        sig_l = float(noise.length_std(state.path_length, noise.tension_std))
                        lengths = np.repeat(state.lengths[None], n, 0)
                        lengths[:, cable - 1] += rng.normal(0, sig_l, n)
                        for z in bad:
                            est = loc.estimate_contact(
                                craft, pose, tau, lengths, cable, noise=noise, z=z,
                                model_error=NO_MODEL_ERROR,
                            )  # fmt: skip
                            wrong = ~(np.abs(est.x - x) <= est.x_tol) | ~(
                                np.abs(est.f - f) <= est.f_tol
                            )
                            bad[z] += int(np.sum(est.confident & wrong))
                            confident[z] += int(np.sum(est.confident))
    assert bad[4.0] == 0
    assert confident[4.0] > 1000  # the flag is not simply always off (2466 seen)
    assert bad[3.0] > 0
