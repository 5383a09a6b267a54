"""The ``localised`` detector mode (issue 16 §3-4): against the closed-loop plant (a
dangerous contact is flagged before the hand force reaches f_adm, a light one that the
band rule flags is not, the estimate matches the plant's true contact within its stated
bound, the offline replay is the loop), and on synthetic signals (no estimate: exactly the
band rule; a confident estimate above f_adm flags where the band rule does not)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_ws.collision import admissible_force, contact_ranges
from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.detection import CollisionDetector
from cdpr_ws.drive import WinchModel
from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.localisation import LocalisedDetector, LocalisedSpec, contact_state
from cdpr_ws.model import get_model
from cdpr_ws.sim import Contact, HandTrapezoid, Plant, PlantConfig, simulate
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Hold, paper_circle

CABLE = 1  # a contact 30 % into cable 1's reachable band (x = 0.64): away from both ends
T_CONTACT = 1.0  # [s]: the tolerant model-error estimate has had a second to settle


@pytest.fixture(scope="module")
def setup(craft):
    pose = np.asarray(paper_circle(craft).sample(0.0)[0], dtype=float)
    cfg = ControllerConfig(reaction="monitor", detector="localised")
    ctrl = Controller(craft, Hold(pose), cfg)
    plant = Plant(craft, ctrl.winch, PlantConfig())
    cr = contact_ranges(craft, pose, z_band=cfg.z_band)
    k = CABLE - 1
    x = float(cr.x_min[k] + 0.3 * (cr.x_max[k] - cr.x_min[k]))
    f_adm = admissible_force(cable_diameter=craft.cable.diameter)
    return {"pose": pose, "ctrl": ctrl, "plant": plant, "x": x, "f_adm": f_adm}


def _run(craft, setup, ratio, duration, reaction="monitor"):
    ctrl = setup["ctrl"]
    if reaction != "monitor":
        ctrl = Controller(
            craft, Hold(setup["pose"]), ControllerConfig(reaction=reaction, detector="localised")
        )
    peak = ratio * setup["f_adm"]
    contact = Contact(CABLE, setup["x"], HandTrapezoid(peak, t0=T_CONTACT, rise=0.4))
    res = simulate(craft, ctrl, duration, plant=setup["plant"], contacts=[contact], seed=CABLE)
    return ctrl, res


@pytest.fixture(scope="module")
def light(craft, setup):
    """A light press, 0.3 f_adm, held: the controller monitors (no stop)."""
    ctrl, res = _run(craft, setup, 0.3, 1.9)
    band = ctrl.detector.band.run(res.tau_measured, res.tau_ff, res.t)
    trace = ctrl.detector.run(res.tau_measured, res.tau_ff, res.t, res.x_d, res.q_measured)
    return res, band, trace


def test_dangerous_contact_is_flagged_before_f_adm(craft, setup):
    """1.5 f_adm on cable 1: the localised mode stops the robot, on cable 1, while the
    hand force is still below f_adm (a detector that waited for its estimate past f_adm,
    or never fired, fails)."""
    _, res = _run(craft, setup, 1.5, 1.9, reaction="stop")
    assert res.stop_reason.startswith("collision"), res.stop_reason
    t_det = res.detection_time
    assert t_det is not None and t_det > T_CONTACT
    i = int(np.searchsorted(res.t, t_det))
    f = res.hand_force[:, CABLE - 1]
    assert res.detected[i, CABLE - 1]
    assert f[i] < setup["f_adm"], (f[i], setup["f_adm"])
    # the band rule would have fired at most one filter delay earlier: the estimate made
    # no confident decision to let the rising force pass
    crossing = np.flatnonzero(f > setup["f_adm"])
    assert crossing.size == 0 or res.t[crossing[0]] > t_det


def test_light_contact_flagged_by_band_not_by_localised(light, setup):
    """0.3 f_adm, 30 % into the band: the band rule (worst position over the band) flags
    it; the localised mode, which locates it, does not."""
    res, band, trace = light
    assert res.hand_force[:, CABLE - 1].max() == pytest.approx(0.3 * setup["f_adm"], rel=0.02)
    assert math.isfinite(band.t_col), "the band rule must flag this light contact"
    assert res.detection_time is None, f"localised flagged at {res.detection_time}"
    assert not res.detected.any()
    # the band rule fired, and a confident estimate held it back: not a silent detector
    k = CABLE - 1
    fired = trace.band_fire[:, k]
    assert fired.any() and np.all(trace.confident[fired, k] | ~trace.fire[fired, k])


def test_force_estimate_within_the_decision_bound(light, setup):
    """During the hold of the light press, every confident estimate of cable 1 lies
    within the bound the decision uses, z max(std(f), f_floor), of the plant's true hand
    force. (The position wanders beyond its stated std in the loop: the platform rocks,
    docs/detection.md#localised; it is not tested against it here.)"""
    res, _, trace = light
    k = CABLE - 1
    spec = LocalisedSpec()
    hold = (res.t > T_CONTACT + 0.5) & trace.confident[:, k]
    assert hold.sum() > 100
    err_f = np.abs(trace.f_hat[hold, k] - res.hand_force[hold, k])
    assert np.all(err_f <= spec.z * np.maximum(trace.std_f[hold, k], spec.f_floor)), err_f.max()
    assert np.median(err_f) < 1.5


def test_estimate_over_a_rocking_period_matches_the_plant(craft, setup):
    """Averaged over one period of the platform's rocking (300 samples), the estimate on
    the closed-loop plant's data of a light press on cable 3 lies within 4 of its stated
    std (the Cramer-Rao bound) of the true x and f at every sample of the hold."""
    pose = setup["pose"]
    ctrl = setup["ctrl"]
    cr = contact_ranges(craft, pose, z_band=(0.5, 2.0))
    k = 2
    x = float(cr.x_min[k] + 0.3 * (cr.x_max[k] - cr.x_min[k]))
    contact = Contact(k + 1, x, HandTrapezoid(0.3 * setup["f_adm"], t0=T_CONTACT, rise=0.4))
    res = simulate(craft, ctrl, 1.9, plant=setup["plant"], contacts=[contact], seed=k + 1)
    det = LocalisedDetector(craft, ctrl.detector.band, ctrl.winch, LocalisedSpec(window=300))
    trace = det.run(res.tau_measured, res.tau_ff, res.t, res.x_d, res.q_measured)
    hold = res.t >= T_CONTACT + 0.6  # the window holds only the hold's samples
    assert hold.sum() >= 250
    err_f = np.abs(trace.f_hat[hold, k] - res.hand_force[hold, k])
    err_x = np.abs(trace.x_hat[hold, k] - x)
    assert np.all(err_f <= 4.0 * trace.std_f[hold, k]), np.max(err_f / trace.std_f[hold, k])
    assert np.all(err_x <= 4.0 * trace.std_x[hold, k]), np.max(err_x / trace.std_x[hold, k])
    assert np.max(err_x) < 0.1 and np.max(err_f) < 0.5


def test_replay_is_the_loop(light):
    """The offline replay (the campaign's method for the band and mid-point rules, here
    for localised itself) gives the loop's flags sample by sample; and the band detector
    inside localised is the replayed band rule."""
    res, band, trace = light
    assert np.array_equal(trace.flags, res.detected)
    fired = np.flatnonzero(trace.band_fire.any(axis=1))
    assert fired.size and res.t[fired[0]] == band.t_col


# ------------------------------------------------------------------ synthetic signals
def _band(craft):
    return CollisionDetector.from_robot(craft, filter="tolerant", contact=(0.5, 0.97))


def test_without_pose_it_is_the_band_rule(craft):
    """No observe(): no estimate can be made, and the flags are the band rule's, sample
    by sample (a contact rising on cable 2, noisy tensions)."""
    rng = np.random.default_rng(4)
    n, m = 1500, craft.m
    tau_ff = np.full((n, m), 30.0)
    tau_m = tau_ff + rng.normal(0.0, 0.7, (n, m))
    tau_m[800:, 1] += np.linspace(0.0, 25.0, n - 800)
    t = np.arange(n) * 1e-3
    band = _band(craft)
    ref = band.run(tau_m, tau_ff, t)
    winch = WinchModel.from_robot(craft)
    det = LocalisedDetector(craft, _band(craft), winch)
    flags = np.array([det.update(tau_m[i], tau_ff[i], t[i]).flags for i in range(n)])
    assert ref.flags.any()
    assert np.array_equal(flags, ref.flags)


def _static_run(craft, f, x=0.7, cable=3, n0=1200, n1=300, seed=0):
    """A rigid platform at the frame centre: n0 samples without contact, then n1 with a
    hand (the exact contact model, :func:`contact_state`); noisy tensions (std 0.3 N)
    and the drum angles that give the path lengths through the winch model."""
    pose = np.array([1.9, 2.1, 1.3, 0.0, 0.0, 0.0])
    tau0 = solve_tensions(craft, pose).tau[0]
    st = contact_state(craft, pose, cable, x, f, tau0=tau0)
    straight = get_model(craft).cable_lengths(pose)[0]
    winch = WinchModel.from_robot(craft)
    tau = np.vstack([np.tile(tau0, (n0, 1)), np.tile(st.tau, (n1, 1))])
    lengths = np.vstack([np.tile(straight, (n0, 1)), np.tile(st.lengths, (n1, 1))])
    q = winch.angles(lengths, tau)
    tau_m = tau + np.random.default_rng(seed).normal(0.0, 0.3, tau.shape)
    n = n0 + n1
    return tau_m, np.tile(tau0, (n, 1)), np.arange(n) * 1e-3, np.tile(pose, (n, 1)), q, winch


def test_confident_estimate_flags_a_dangerous_force_the_band_would_not(craft):
    """A rigid platform; the band rule's thresholds set for 3 f_adm (it cannot fire
    here); a hand on cable 3 at x = 0.7: at 1.3 f_adm the localised mode flags it from
    its estimate alone, at 0.3 f_adm it does not (a mode that only followed the band
    rule, or ignored its estimate, fails one of the two)."""
    f_adm = admissible_force(cable_diameter=craft.cable.diameter)
    out = {}
    for ratio in (0.3, 1.3):
        tau_m, tau_ff, t, poses, q, winch = _static_run(craft, ratio * f_adm)
        band = CollisionDetector.from_robot(craft, f_adm=3.0 * f_adm, filter="tolerant")
        det = LocalisedDetector(craft, band, winch, LocalisedSpec(candidate=0.05), f_adm=f_adm)
        out[ratio] = det.run(tau_m, tau_ff, t, poses, q)
    k = 2
    assert not out[1.3].band_fire.any()
    assert out[1.3].flags[-1, k] and out[1.3].confident[out[1.3].fire[:, k], k].all()
    hold = out[0.3].confident[:, k]
    assert hold[-100:].all(), "the light contact's estimate must be confident"
    assert not out[0.3].flags.any()


def test_spec_and_config_validation(craft):
    with pytest.raises(InputError, match="window"):
        LocalisedSpec(window=0)
    with pytest.raises(InputError, match="candidate"):
        LocalisedSpec(candidate=1.5)
    with pytest.raises(InputError, match="chi2_max"):
        LocalisedSpec(chi2_max=-1.0)
    with pytest.raises(InputError, match="residual"):
        LocalisedDetector(
            craft, CollisionDetector.from_robot(craft, filter="paper"), WinchModel.from_robot(craft)
        )
    band = _band(craft)
    det = LocalisedDetector(craft, band, WinchModel.from_robot(craft))
    tau = np.full((3, craft.m), 25.0)
    assert np.array_equal(det.threshold_at(tau), band.threshold_at(tau))  # what it relaxes
    assert ControllerConfig(detector="localised").detector == "localised"
    with pytest.raises(UnknownNameError, match="localised"):
        ControllerConfig(detector="localized")
