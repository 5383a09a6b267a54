"""Cable isolation (docs/control.md#isolation): which cable a release frees.

Open loop: tensions and drum angles synthesised from the exact contact model
(cdpr_ws.collision: a hand at fraction x of cable k bends it, the cable pulls the platform
along C -> B_k) on a platform displaced from its desired pose, with the equilibrium
solved by a numpy W rebuilt from the robot file (tests/test_retreat.py), not by the
controller's model. Closed loop: the retreat experiment at [1, 1, 0.5] m, where the old
rule (largest residual) picks cable 5, the pressed cable's pair.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws.collision import deflection_exact, elongation_at_deflection
from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.errors import UnknownNameError
from cdpr_ws.trajectory import Hold

from .test_retreat import _craft_file, _rot, _wrench_matrix

POSES = [
    (2.5, 3.0, 0.5, 0.0, 0.0, 0.0),  # the paper's release pose
    (1.0, 1.0, 0.5, 0.0, 0.0, 0.0),  # deep outside RSFW_1: the old rule picks cable 5
    (1.75, 2.0, 1.3, 0.0, 0.0, 0.1),
    (2.6, 1.2, 1.0, 0.05, -0.05, 0.0),
]
DISPLACEMENT = np.array([0.012, -0.02, 0.015, 0.06, -0.05, 0.02])  # the hand moves it


def _gravity(geo: dict, pose: np.ndarray, mass_scale: float) -> np.ndarray:
    force = np.array([0.0, 0.0, -mass_scale * geo["mass"] * geo["g"]])
    return np.concatenate([force, np.cross(_rot(*pose[3:]) @ geo["com"], force)])


def _min_norm_tensions(W: np.ndarray, w: np.ndarray, mid: float) -> np.ndarray:
    """Tensions with W tau + w = 0 closest to ``mid`` on every cable (numpy lstsq)."""
    t0 = np.full(W.shape[1], mid)
    return t0 + np.linalg.lstsq(W, -w - W @ t0, rcond=None)[0]


def _contact(geo, winch, pose, k, x, f, es, mass_scale=1.0, bias=None, acc=None):
    """(tau, q): tensions and drum angles of a platform held at ``pose`` with a hand
    pushing cable k (0-based) at fraction x with force f [N] (exact model, ES ``es``);
    with ``acc`` [m/s^2], of a platform accelerating so (Newton: W tau + w_g - m a = 0)."""
    W = _wrench_matrix(geo, pose)
    w = _gravity(geo, pose, mass_scale)
    if acc is not None:
        f_in = geo["mass"] * np.asarray(acc, dtype=float)
        w = w - np.concatenate([f_in, np.cross(_rot(*pose[3:]) @ geo["com"], f_in)])
    tau0 = _min_norm_tensions(W, w, 30.0)
    if tau0[k] <= 0.0:  # cable k slack before the hand: not a case for the rule
        return None, None
    rb = geo["b"] @ _rot(*pose[3:]).T
    b_pts = pose[:3] + rb
    a_k, b_k = geo["a"][k], b_pts[k]
    length = np.linalg.norm(a_k - b_k)
    u = (a_k - b_k) / length
    n = np.cross(u, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    d = float(deflection_exact(tau0[k] / es, f / es, x))
    c = a_k + x * (b_k - a_k) + d * length * n
    tau_k = tau0[k] + es * float(elongation_at_deflection(d, x))
    u_bc = (c - b_k) / np.linalg.norm(c - b_k)
    # the equilibrium with the bent cable: the most even distribution (the largest
    # smallest tension, scipy's LP), cable k carrying at least the exact model's tension
    Wb = W.copy()
    Wb[:, k] = np.concatenate([u_bc, np.cross(rb[k], u_bc)])
    for share in (1.0, 0.5, 0.25):  # the platform held: part of the rise where needed
        lo = tau0[k] + share * (tau_k - tau0[k])
        lp = linprog(
            np.r_[np.zeros(8), -1.0],
            A_ub=np.c_[-np.eye(8), np.ones(8)],
            b_ub=np.zeros(8),
            A_eq=np.c_[Wb, np.zeros(6)],
            b_eq=-w,
            bounds=[(lo, None) if i == k else (0.0, None) for i in range(8)] + [(None, 80.0)],
        )
        if lp.status == 0:
            break
    else:
        return None, None
    tau = lp.x[:8]
    # the drum angles that put these tensions in the cables' stretched paths
    path = np.linalg.norm(geo["a"] - b_pts, axis=1)
    path[k] = np.linalg.norm(a_k - c) + np.linalg.norm(c - b_k)
    q = winch.length_zero - (path + winch.drum_to_exit) / (1.0 + tau / winch.es)
    q /= winch.drum_radius
    if bias is not None:
        tau = tau + bias
    return tau, q


@pytest.fixture(scope="module")
def isolators(craft):
    return {
        rule: Controller(
            craft, Hold(POSES[0]), ControllerConfig(reaction="release", isolation=rule)
        )
        for rule in ("wrench_length", "wrench", "residual")
    }


@pytest.mark.parametrize("rule", ["wrench", "wrench_length"])
@pytest.mark.parametrize("mass_scale", [1.0, 1.2])
def test_wrench_rule_names_the_pressed_cable_open_loop(craft, isolators, mass_scale, rule):
    """Every cable, four poses, two contact fractions and two forces (f_adm, 2 f_adm;
    the bend of the exact model, the tensions the most even equilibrium with it), the
    platform displaced (1-2 cm, 3 degrees) from its desired pose, with and without a
    20 % payload error: the wrench rule names the pressed cable every time. The old rule
    does not (the other cables' share of the load is larger at some poses)."""
    geo = _craft_file()
    wrench = isolators[rule]
    old = isolators["residual"]
    f_adm = wrench.f_adm
    es = float(craft.cable.es_calibrated)
    rng = np.random.default_rng(7)
    n = wrong_new = wrong_old = 0
    for pose in POSES:
        x_d = np.array(pose)
        x_a = x_d + DISPLACEMENT
        for k in range(8):
            for x in (0.3, 0.7):
                for f in (f_adm, 2.0 * f_adm):
                    # +/-0.2 N per cable: twice the 20 ms low-pass of the paper's sensor
                    # noise (sigma 0.67 N -> 0.1 N); the realistic plant's +/-1 N sensor
                    # bias is in the closed-loop figure (docs/control.md#isolation)
                    bias = rng.uniform(-0.2, 0.2, 8)
                    tau, q = _contact(geo, wrench.winch, x_a, k, x, f, es, mass_scale, bias)
                    if tau is None or tau.min() < 1.0:  # a slack cable: not a case for the rule
                        continue
                    n += 1
                    wrong_new += wrench.isolate(x_d, tau, q) != k + 1
                    wrong_old += old.isolate(x_d, tau, q) != k + 1
    assert n >= 80, n  # of 128 (a slack cable leaves a case out)
    assert wrong_new == 0, (wrong_new, n)
    assert wrong_old > 0  # the cases discriminate between the rules


@pytest.mark.parametrize("rule", ["wrench", "wrench_length"])
def test_the_wrench_rules_take_the_platform_s_inertia_out(craft, isolators, rule):
    """A platform decelerating at 1.5 m/s^2 (a release's deceleration on the campaign's
    moves; 15 N on the 10 kg platform, as much as the hand): with the desired
    acceleration the rule names the pressed cable every time, as at rest; read as at
    rest it does not."""
    geo = _craft_file()
    iso = isolators[rule]
    es = float(craft.cable.es_calibrated)
    n = wrong_acc = wrong_rest = 0
    for pose in POSES:
        x_d = np.array(pose)
        x_a = x_d + DISPLACEMENT
        for acc in ([1.5, 0.0, 0.0], [0.0, -1.5, 0.0], [1.06, 1.06, 0.0]):
            for k in range(8):
                tau, q = _contact(geo, iso.winch, x_a, k, 0.5, 2.0 * iso.f_adm, es, acc=acc)
                if tau is None or tau.min() < 1.0:
                    continue
                n += 1
                wrong_acc += iso.isolate(x_d, tau, q, acc=acc) != k + 1
                wrong_rest += iso.isolate(x_d, tau, q) != k + 1
    assert n >= 50, n  # of 96
    assert wrong_acc == 0, (wrong_acc, n)
    assert wrong_rest > 0, n  # the inertia matters: the cases discriminate


def test_isolation_rule_is_validated():
    with pytest.raises(UnknownNameError, match="isolation"):
        ControllerConfig(isolation="largest")


def test_retreat_experiment_deep_outside_rsfw_releases_the_pressed_cable(craft):
    """The release experiment with a retreat at [1, 1, 0.5] m (cable 1 >= 27.3 N): the
    hand presses cable 1; the wrench rule releases cable 1, the retreat frees the hand
    and the run ends nominal. The old rule releases cable 5 (the hand stays pinched)."""
    from cdpr_ws.experiments import Bench, BenchConfig, run_one

    outcomes = {}
    for rule in ("wrench", "residual"):
        cfg = BenchConfig(
            detector="paper",
            detector_contact="mid",
            retreat=True,
            release_pose=(1.0, 1.0, 0.5, 0.0, 0.0, 0.0),
            isolation=rule,
        )
        outcomes[rule] = run_one(Bench(craft, cfg), "release", 0)
    new, old = outcomes["wrench"], outcomes["residual"]
    assert new.released_cables == [1], (new.released_cables, new.stop_reason)
    assert new.final_mode == "nominal", new.stop_reason
    assert np.isfinite(new.time_to_release) and new.final_hand_force < 1.0
    assert old.released_cables[0] == 5


def _lengths(geo: dict, pose: np.ndarray) -> np.ndarray:
    """Straight cable lengths |A_i - (p + R b_i)| (numpy, from the robot file)."""
    return np.linalg.norm(geo["a"] - (pose[:3] + geo["b"] @ _rot(*pose[3:]).T), axis=1)


def _length_term(geo: dict, winch, sigma: float, x_d, q, tm) -> np.ndarray:
    """The wrench_length rule's length part, per candidate k, by numpy: the stretched
    lengths dl = L0(q) (1 + tm / ES) - l_d - l(x_d), the other cables' linear pose fit
    (finite-difference Jacobian), their misfit and a cable k shorter than the fit."""
    stretched = (winch.length_zero - winch.drum_radius * q) * (1.0 + tm / winch.es)
    dl = stretched - winch.drum_to_exit - _lengths(geo, x_d)
    h = 1e-6
    jac = np.stack(
        [(_lengths(geo, x_d + h * e) - _lengths(geo, x_d - h * e)) / (2 * h) for e in np.eye(6)],
        axis=1,
    )
    out = np.zeros(8)
    for k in range(8):
        keep = np.arange(8) != k
        dx = np.linalg.lstsq(jac[keep], dl[keep], rcond=None)[0]
        r = dl - jac @ dx
        out[k] = (np.sum(r[keep] ** 2) + min(r[k], 0.0) ** 2) / sigma**2
    return out


def _misfits(ctrl: Controller, x_d, tau, q) -> np.ndarray:
    iso = ctrl._isolation if ctrl._isolation is not None else ctrl._make_isolation()
    ctrl._isolation = iso
    return iso(x_d, tau, q, tau)


@settings(max_examples=25, deadline=None)
@given(
    pose=st.tuples(st.floats(1.0, 2.8), st.floats(1.0, 3.2), st.floats(0.3, 1.5)),
    stretch=st.lists(st.floats(-0.02, 0.03), min_size=8, max_size=8),
    tension=st.lists(st.floats(0.0, 80.0), min_size=8, max_size=8),
)
def test_the_length_part_of_wrench_length_is_the_numpy_fit(
    craft, isolators, pose, stretch, tension
):
    """chi(wrench_length) - chi(wrench) on the same inputs is the length misfit computed
    independently (numpy geometry from the robot file, a finite-difference Jacobian,
    lstsq), for drum angles that put the cables 2 cm short to 3 cm long of straight."""
    geo = _craft_file()
    new, old = isolators["wrench_length"], isolators["wrench"]
    winch = new.winch
    x_d = np.array([*pose, 0.0, 0.0, 0.0])
    tm = np.array(tension)
    path = _lengths(geo, x_d) + np.array(stretch)
    q = (
        winch.length_zero - (path + winch.drum_to_exit) / (1.0 + tm / winch.es)
    ) / winch.drum_radius
    sigma = new.config.isolation_length_sigma
    want = _length_term(geo, winch, sigma, x_d, q, tm)
    got = _misfits(new, x_d, tm, q) - _misfits(old, x_d, tm, q)
    assert np.allclose(got, want, rtol=1e-5, atol=1e-4), (got, want)


def test_a_bent_cable_fits_the_lengths_and_a_shortened_one_does_not(craft, isolators):
    """A hand bends cable k (exact model, 2 f_adm at mid-cable) on a platform displaced
    1-2 cm and 3 degrees from x_d: the lengths fit candidate k (length term < 1, that is
    within sigma_l) and not most of the others (>= 5 of 7 above 4); the same drum angles
    with cable k's path 5 mm shorter than straight instead (no bend) are penalised on k."""
    geo = _craft_file()
    new, old = isolators["wrench_length"], isolators["wrench"]
    es = float(craft.cable.es_calibrated)
    for pose in POSES:
        x_d = np.array(pose)
        x_a = x_d + DISPLACEMENT
        for k in range(8):
            tau, q = _contact(geo, new.winch, x_a, k, 0.5, 2.0 * new.f_adm, es)
            if tau is None or tau.min() < 1.0:
                continue
            term = _misfits(new, x_d, tau, q) - _misfits(old, x_d, tau, q)
            assert term[k] < 1.0, (pose, k, term)
            assert np.sum(np.delete(term, k) > 4.0) >= 5, (pose, k, term)
            w = new.winch
            path = _lengths(geo, x_a)
            path[k] -= 0.005
            q_short = (w.length_zero - (path + w.drum_to_exit) / (1.0 + tau / w.es)) / w.drum_radius
            short = _misfits(new, x_d, tau, q_short) - _misfits(old, x_d, tau, q_short)
            assert short[k] > 4.0, (pose, k, short)
