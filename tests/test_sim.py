"""Tests of cdpr_ws.sim (plant, integrator, hand contact, sensors) and of the closed loop
(cdpr_ws.experiments): independent references are the statics of cdpr_ws.model, the
exact contact model of cdpr_ws.collision, an energy minimisation and the energy."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize

from cdpr_ws import collision
from cdpr_ws.control import Controller, ControllerConfig
from cdpr_ws.drive import home_pose
from cdpr_ws.errors import InputError
from cdpr_ws.model import CodegenWarning, get_model
from cdpr_ws.sim import (
    Contact,
    HalfSine,
    HandTrapezoid,
    Plant,
    PlantConfig,
    Ramp,
    SensorFault,
    _expm_np,
    simulate,
)
from cdpr_ws.tension import solve_tensions
from cdpr_ws.trajectory import Hold

POSE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])
HIGH_POSE = np.array([2.5, 3.0, 2.0, 0.0, 0.0, 0.0])  # tau_ff up to 60 N (cable 6)


@pytest.fixture(scope="module")
def hold_ctrl(craft):
    return Controller(craft, Hold(POSE), ControllerConfig(detector="none"))


@pytest.fixture(scope="module")
def plant(craft, hold_ctrl):
    return Plant(craft, hold_ctrl.winch, PlantConfig())


def _normal(A, B):
    e = (B - A) / np.linalg.norm(B - A)
    n = np.cross(e, [0.0, 0.0, 1.0])
    return n / np.linalg.norm(n)


# -------------------------------------------------------------------- statics
def test_plant_tensions_are_the_tension_distribution(craft, plant, hold_ctrl):
    """Drums at the controller's angles: the plant's elastic tensions at the desired pose
    are tau_ff and the platform is in equilibrium (W tau + w_g = 0 of cdpr_ws.model)."""
    q = hold_ctrl.initial_angles()
    s = plant.state(POSE, q)
    T, f, _, wrench, _, _ = plant.sense(s)
    tau = solve_tensions(craft, POSE).tau[0]
    np.testing.assert_allclose(T, tau, atol=1e-8)
    np.testing.assert_allclose(f, 0.0)
    np.testing.assert_allclose(wrench, 0.0, atol=1e-8)
    # and the equilibrium solver agrees
    np.testing.assert_allclose(plant.equilibrium(q, POSE + 0.01), POSE, atol=1e-8)


def test_plant_wrench_matches_the_model_at_random_states(craft, plant, hold_ctrl):
    """Away from equilibrium the plant's net wrench is W tau + w_g, moments about the COM."""
    model = get_model(craft)
    rng = np.random.default_rng(2)
    q = hold_ctrl.initial_angles()
    for _ in range(5):
        pose = POSE + np.r_[rng.normal(0, 0.01, 3), rng.normal(0, 0.02, 3)]
        s = plant.state(pose, q)
        T, _, _, wrench, _, _ = plant.sense(s)
        st = model.statics(pose)
        w = st.W[0] @ T + st.w_g[0]  # about the platform origin (com = 0 for CRAFT)
        np.testing.assert_allclose(wrench, w, atol=1e-9)
        lengths = st.lengths[0]
        np.testing.assert_allclose(T, plant.winch.tension(lengths, q), atol=1e-9)


def test_slack_cable_pushes_nothing(craft, plant, hold_ctrl):
    q = hold_ctrl.initial_angles().copy()
    q[2] -= 1.0  # pay out 3 cm of cable 3
    s = plant.state(POSE, q)
    s[3:6] = [0.0, 0.0, 1.0]  # even while the cable shortens fast (damping term)
    T = plant.sense(s)[0]
    assert T[2] == 0.0 and np.all(T >= 0)


# --------------------------------------------------------------------- contact
@pytest.mark.parametrize("l_d", [0.0, 2.5])
@pytest.mark.parametrize("x", [0.5, 0.23, 0.9])
def test_contact_matches_the_exact_collision_model(craft, hold_ctrl, l_d, x):
    """Platform held, drums fixed: a hand force f at fraction x raises the tension by
    collision.delta_tau_exact(tau, f, ES_eff, x) with ES_eff = (ES + tau) l / (l + l_d)
    (strain on the unstretched length, the drum-to-exit cable in series), and a hand
    displacement gives collision.contact_force_exact."""
    cfg = PlantConfig(platform_fixed=True, drum_to_exit=l_d, cable_damping=0.0)
    plant = Plant(craft, hold_ctrl.winch, cfg)
    q = hold_ctrl.initial_angles()
    s = plant.state(POSE, q)
    T0 = plant.sense(s)[0]
    k = 0
    A, B = craft.a[k], plant.anchors(s)[k]
    length = np.linalg.norm(B - A)
    es_eff = (plant.winch.es + T0[k]) * length / (length + l_d)
    for f in (5.0, 19.95, 40.0):
        c = plant.contact_arrays()
        c["mode"][k], c["x"][k], c["n"][k], c["v1"][k] = 1.0, x, _normal(A, B), f
        st = s.copy()
        for _ in range(10):  # converge the warm-started Newton deflection
            T, fh, _, _, d, res = plant.sense(st, c)
            st[18 + 16 :] = d
        ref = collision.delta_tau_exact(T0[k], f, es_eff, x)
        assert abs(fh[k] - f) < 1e-9 and abs(res[k]) < 1e-9
        np.testing.assert_allclose(T[k] - T0[k], ref, rtol=1e-9)
        # the same contact point, now as a prescribed hand displacement
        c2 = plant.contact_arrays()
        c2["mode"][k], c2["n"][k] = 2.0, _normal(A, B)
        c2["p0"][k], c2["v1"][k] = A + x * (B - A), d[k]
        T2, fh2, F2, _, _, _ = plant.sense(s, c2)
        np.testing.assert_allclose(T2[k], T[k], rtol=1e-12)
        np.testing.assert_allclose(
            fh2[k], collision.contact_force_exact(T0[k], T2[k] - T0[k], es_eff, x), rtol=1e-9
        )
        # frictionless: the force on the hand bisects the two cable segments
        hand = A + x * (B - A) + d[k] * _normal(A, B)
        u = (A - hand) / np.linalg.norm(A - hand) + (B - hand) / np.linalg.norm(B - hand)
        np.testing.assert_allclose(F2[k], T2[k] * u, atol=1e-9)


def test_static_contact_equilibrium_is_the_energy_minimum(craft, hold_ctrl):
    """With a hand held still, the plant's net wrench vanishes at the minimum of the
    potential energy (gravity + cable strain energy), found independently by BFGS."""
    plant = Plant(craft, hold_ctrl.winch, PlantConfig(cable_damping=0.0))
    q = hold_ctrl.initial_angles()
    s0 = plant.state(POSE, q)
    k, x, depth = 2, 0.5, 0.3
    A, B = craft.a[k], plant.anchors(s0)[k]
    n = _normal(A, B)
    hand = A + x * (B - A) + depth * n
    w = plant.winch
    R0 = s0[6:15].reshape(3, 3)

    def energy(y):
        R = _expm_np(y[3:]) @ R0
        pc = s0[:3] + y[:3]
        Bs = pc + (craft.b - craft.com) @ R.T
        L = np.linalg.norm(craft.a - Bs, axis=1)
        L[k] = np.linalg.norm(hand - A) + np.linalg.norm(Bs[k] - hand)
        l0 = w.unstretched(q)
        stretch = np.maximum(L + w.drum_to_exit - l0, 0.0)
        return craft.mass * craft.gravity * pc[2] + np.sum(0.5 * w.es * stretch**2 / l0)

    y = minimize(energy, np.zeros(6), method="BFGS", options={"gtol": 1e-9}).x
    st = s0.copy()
    st[:3] += y[:3]
    st[6:15] = (_expm_np(y[3:]) @ R0).reshape(-1)
    c = plant.contact_arrays()
    c["mode"][k], c["n"][k], c["p0"][k], c["v1"][k] = 2.0, n, A + x * (B - A), depth
    _, fh, _, wrench, _, _ = plant.sense(st, c)
    assert np.max(np.abs(wrench)) < 1e-3  # N, N m (BFGS tolerance)
    assert fh[k] > 5.0  # the hand does press


# ----------------------------------------------------------------- integration
def test_energy_is_conserved_with_the_drums_braked(craft, hold_ctrl):
    """No damping, drums braked (the controller off): the platform oscillates on the
    elastic cables and the total energy shows no drift over 20 s (80,000 inner steps)."""
    plant = Plant(craft, hold_ctrl.winch, PlantConfig(cable_damping=0.0))
    q = hold_ctrl.initial_angles()
    s = plant.state(POSE + np.array([0.01, -0.005, 0.008, 0.01, 0.0, -0.01]), q)
    e_min = plant.energy(plant.state(plant.equilibrium(q, POSE), q))
    e0 = plant.energy(s)
    amplitude = e0 - e_min  # the oscillation energy
    assert amplitude > 0.05
    energies = []
    brake = np.ones(8)
    for _ in range(20_000):
        s, *_ = plant.advance(s, np.zeros(8), brake)
        energies.append(plant.energy(s))
    energies = np.array(energies)
    dev = np.abs(energies - e0) / amplitude
    assert dev.max() < 0.02  # bounded O(h) oscillation of the symplectic scheme
    drift = abs(energies[-2000:].mean() - energies[:2000].mean()) / amplitude
    assert drift < 2e-3
    np.testing.assert_allclose(plant.drums(s)[0], q, atol=0)  # braked exactly (Moreau)


def test_held_equilibrium_does_not_drift(craft, hold_ctrl):
    plant = Plant(craft, hold_ctrl.winch, PlantConfig())
    q = hold_ctrl.initial_angles()
    s = plant.state(plant.equilibrium(q, POSE), q)
    p0 = plant.pose(s)
    for _ in range(10_000):
        s, *_ = plant.advance(s, np.zeros(8), np.ones(8))
    assert np.max(np.abs(plant.pose(s) - p0)) < 1e-9


def test_coulomb_friction_sticks_and_slips(craft, hold_ctrl):
    """A drum with a slack cable: a torque below f_s does not move it (exact stick), a
    torque above gives I_m q'' = Gamma - f_s - f_v q'."""
    plant = Plant(craft, hold_ctrl.winch, PlantConfig())
    q = hold_ctrl.initial_angles().copy()
    q[4] -= 2.0  # cable 5 slack
    s = plant.state(POSE, q)
    d = craft.drive
    torque = np.zeros(8)
    torque[4] = 0.9 * d.coulomb_friction[4]
    s1, *_ = plant.advance(s, torque)
    assert plant.drums(s1)[1][4] == 0.0
    torque[4] = 3.0 * d.coulomb_friction[4]
    s2, *_ = plant.advance(s, torque)
    h = plant.config.h
    v, im, fs, fv = 0.0, d.motor_inertia[4], d.coulomb_friction[4], d.viscous_friction[4]
    for _ in range(plant.config.substeps):  # implicit Euler of the same law
        v = (v + h / im * (torque[4] - fs)) / (1 + h * fv / im)
    np.testing.assert_allclose(plant.drums(s2)[1][4], v, rtol=1e-12)


# -------------------------------------------------------------------- closed loop
def test_closed_loop_hold_reaches_tau_ff(craft, hold_ctrl, plant):
    # noise-free sensors repeat their value at rest: the stuck-sensor check is off
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="none", stuck_samples=0))
    res = simulate(craft, ctrl, 1.0, plant=replace_noise(plant, craft, hold_ctrl, 0.0))
    assert res.stop_time is None
    assert res.pose_error().max() < 1e-6
    np.testing.assert_allclose(res.tau[-1], res.tau_ff[-1], atol=1e-3)


def replace_noise(plant, craft, ctrl, noise):
    return Plant(craft, ctrl.winch, replace(plant.config, sensor_noise=noise))


def test_sensor_noise_is_the_paper_band(craft, plant):
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="none"))
    res = simulate(craft, ctrl, 2.0, plant=plant, seed=7)
    err = res.tau_measured - res.tau
    assert abs(err.std() - 2.0 / 3.0) < 0.02
    assert np.mean(np.abs(err) <= 2.0) > 0.995  # +/- 2 N (paper section 5.2)


@pytest.mark.parametrize(
    "fault, text",
    [
        (SensorFault("nan", cable=4, t_start=0.2), "non-finite value on cable(s) 4"),
        (SensorFault("missing", t_start=0.2), "sample missing"),
        (SensorFault("stuck", cable=6, t_start=0.2), "cable 6 stuck"),
    ],
)
def test_sensor_faults_stop_the_closed_loop(craft, plant, fault, text):
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="paper"))
    res = simulate(craft, ctrl, 0.6, plant=plant, faults=[fault], seed=3)
    assert res.stop_time is not None and res.stop_time >= 0.2
    assert text in res.stop_reason and res.stop_fault == "sensor"
    assert np.all(np.isfinite(res.torque))
    assert np.all(res.torque[res.mode == 2] == 0)


@pytest.mark.parametrize(
    "fault, kind, text",
    [
        # tau_ff at POSE is 6.5-31 N: a sign flip or a -60 N offset reads negative
        (SensorFault("gain", cable=3, t_start=0.2, value=-1.0), "sensor", "implausible"),
        (SensorFault("offset", cable=6, t_start=0.2, value=-60.0), "sensor", "implausible"),
        # (at HIGH_POSE) cable 6 carries 60 N: -40 N still reads 20 N, but its drum angle
        # implies 60 N
        (SensorFault("offset", cable=6, t_start=0.2, value=-40.0), "sensor", "disagrees"),
        # stuck, with a dither far below the sensor's noise
        (SensorFault("dither", cable=2, t_start=0.2, value=1e-9), "sensor", "cable 2 stuck"),
        (SensorFault("dither", cable=2, t_start=0.2, value=0.02), "sensor", "cable 2 stuck"),
        (SensorFault("encoder", cable=3, t_start=0.2, value=2 * math.pi), "encoder", "cable 3"),
        (SensorFault("encoder", cable=7, t_start=0.2, value=0.05), "encoder", "cable 7"),
    ],
)
def test_faults_are_faults_not_collisions(craft, plant, fault, kind, text):
    """Each sensor fault stops the robot as a fault with its own reason, soon after it
    starts: never as a "collision" and never with an exception."""
    pose = HIGH_POSE if text == "disagrees" else POSE
    ctrl = Controller(craft, Hold(pose), ControllerConfig(detector="paper"))
    res = simulate(craft, ctrl, 0.6, plant=plant, faults=[fault], seed=3)
    assert res.stop_time is not None and 0.2 <= res.stop_time <= 0.32, res.stop_reason
    assert res.stop_fault == kind and text in res.stop_reason, res.stop_reason
    assert np.all(np.isfinite(res.torque)) and np.all(res.torque[res.mode == 2] == 0)


def test_no_fault_in_nominal_motion(craft, plant):
    """The fault checks stay quiet on a healthy plant in a fast move (2.3 m/s^2 peak, up
    to 23 N of dynamic tension that the static model does not predict), with the
    paper's sensor noise (their false-alarm side)."""
    from cdpr_ws.trajectory import Quintic

    goal = POSE + np.array([0.4, -0.3, 0.3, 0.0, 0.0, 0.0])
    ctrl = Controller(craft, Quintic(POSE, goal, duration=1.0), ControllerConfig(detector="none"))
    res = simulate(craft, ctrl, 1.5, plant=plant, seed=11)
    assert res.stop_time is None, res.stop_reason


def test_hand_force_is_recorded_and_stop_on_crushing(craft, plant):
    """A slow crushing ramp on cable 1: detected, the controller stops (brakes), and the
    recorded force on the hand follows the prescribed profile."""
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="paper"))
    contact = Contact(1, 0.6, Ramp(15.0, 40.0, t0=0.2), mode="force")
    res = simulate(craft, ctrl, 3.0, plant=plant, contacts=[contact], seed=1, stop_after=0.2)
    assert res.detection_time is not None and res.stop_fault == "collision"
    i = np.searchsorted(res.t, 0.6)
    # max over the inner steps of [t, t + dt]: the profile at the end of the period
    np.testing.assert_allclose(res.hand_force[i, 0], 15.0 * (res.t[i] + 1e-3 - 0.2), atol=1e-6)


def test_release_experiment_lowers_the_hand_force(craft):
    from cdpr_ws.experiments import Bench, BenchConfig, run_one

    bench = Bench(craft, BenchConfig(detector="paper", detector_contact="mid"))
    out = run_one(bench, "release", 0, keep=True)
    assert out.detected and out.flagged == [1]
    assert out.category == "above"  # the hand force did exceed f_adm
    assert out.release_time < 0.5  # ... for less than the ISO/TS 15066 500 ms
    assert out.final_tension_released < 1.0
    res = out.sim
    released = res.mode == 1
    assert released.any()
    np.testing.assert_allclose(res.t_max[released, 0].min(), 0.0, atol=1e-12)


def test_profiles():
    h = HalfSine(10.0, 0.2, t0=1.0)
    assert h(1.0) == 0 and math.isclose(h(1.1), 10.0) and h(1.3) == 0 and h.end == 1.2
    r = Ramp(5.0, 20.0, t0=1.0, hold=0.5)
    assert r(2.0) == 5.0 and r(6.0) == 0.0 and r(5.2) == 20.0 and r.end == 5.5
    tz = HandTrapezoid(0.1, t0=0.0, rise=0.2, hold=1.0, fall=0.2)
    assert tz(0.1) == pytest.approx(0.05) and tz(0.5) == 0.1 and tz(1.5) == 0.0
    with pytest.raises(InputError):
        Contact(1, 1.2, h)
    with pytest.raises(InputError):
        HalfSine(-1.0, 0.2)


def test_simulate_validates_inputs(craft, plant):
    ctrl = Controller(craft, Hold(home_pose(craft)), ControllerConfig(detector="none"))
    with pytest.raises(InputError):
        simulate(craft, ctrl, -1.0, plant=plant)
    with pytest.raises(InputError):
        simulate(craft, ctrl, 0.1, plant=plant, contacts=[Contact(9, 0.5, HalfSine(1, 1))])


def test_plant_warns_and_flags_a_failed_compilation(craft, hold_ctrl, plant, monkeypatch, tmp_path):
    if not plant.codegen_used:
        pytest.skip("no working C compiler on this machine: nothing falls back")
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="none"))
    ref = simulate(craft, ctrl, 0.02, plant=plant, seed=2)
    assert ref.compiled
    # a C compiler that always fails, and an empty library cache
    monkeypatch.setenv("CC", "false")
    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))
    with pytest.warns(CodegenWarning, match="'plant'"):
        slow = Plant(craft, hold_ctrl.winch, PlantConfig())
    assert not slow.codegen_used
    res = simulate(craft, ctrl, 0.02, plant=slow, seed=2)
    assert not res.compiled
    np.testing.assert_allclose(res.tau, ref.tau, rtol=1e-10, atol=1e-8)


# ------------------------------------------------------------------------ mismatch
def test_sensor_gain_bias_and_delay(craft, hold_ctrl):
    """Noise-free sensor with gain 0.9, a per-cable bias and a 2-sample delay, in a small
    move: every sample is exactly 0.9 tau(k - 2) + bias (tau(0) before the start)."""
    from cdpr_ws.trajectory import Quintic

    bias = np.linspace(-1.0, 1.0, 8)
    cfg = PlantConfig(sensor_noise=0.0, sensor_gain=0.9, sensor_bias=tuple(bias), sensor_delay=2)
    plant = Plant(craft, hold_ctrl.winch, cfg)
    move = Quintic(POSE, POSE + np.array([0.05, 0.0, 0.02, 0.0, 0.0, 0.0]), duration=0.3)
    ctrl = Controller(craft, move, ControllerConfig(detector="none", stuck_samples=0))
    res = simulate(craft, ctrl, 0.3, plant=plant)
    tau, meas = res.tau, res.tau_measured
    expected = 0.9 * np.vstack([tau[:1], tau[:1], tau[:-2]]) + bias
    np.testing.assert_allclose(meas, expected, rtol=0, atol=1e-12)
    assert np.abs(np.diff(tau, axis=0)).max() > 1e-3  # the delay is visible


def test_sensor_quantisation_and_encoder_resolution(craft, hold_ctrl):
    cfg = PlantConfig(sensor_quantum=0.05, encoder_resolution=2 * math.pi / 2**14)
    plant = Plant(craft, hold_ctrl.winch, cfg)
    res = simulate(craft, Controller(craft, Hold(POSE)), 0.3, plant=plant, seed=2)
    steps = res.tau_measured / 0.05
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.abs(res.tau_measured - res.tau).max() < 0.025 + 6 * 2 / 3  # noise + half step
    ticks = res.q_measured / (2 * math.pi / 2**14)
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)
    assert np.abs(res.q_measured - res.q).max() <= 0.5 * 2 * math.pi / 2**14 + 1e-12
    assert not np.array_equal(res.q_measured, res.q)


def test_per_cable_es_and_length_errors(craft, hold_ctrl):
    """At a fixed state each cable's tension is es_i (l + l_d - L0_i) / L0_i with its own
    ES and zero error, from the geometry (cdpr_ws.model), not from the plant's winch."""
    scales = np.linspace(0.7, 1.3, 8)
    errors = np.linspace(-2e-3, 2e-3, 8)
    cfg = PlantConfig(es_scales=tuple(scales), length_errors=tuple(errors))
    plant = Plant(craft, hold_ctrl.winch, cfg)
    q = hold_ctrl.initial_angles()
    T = plant.sense(plant.state(POSE, q))[0]
    w = hold_ctrl.winch
    lengths = get_model(craft).cable_lengths(POSE)[0]
    l0 = w.length_zero + errors - w.drum_radius * q
    es = craft.cable.es_axial * scales
    np.testing.assert_allclose(
        T, np.maximum(es * (lengths + w.drum_to_exit - l0) / l0, 0), rtol=1e-12
    )


def test_per_run_draws_are_seeded_and_leave_the_noise_alone(craft, plant):
    """es_spread / sensor_bias_spread draw per cable and per run from the seed: within
    their ranges, repeatable, different between seeds; the bias draw shifts every
    sample by exactly the drawn bias (the noise stream is the same)."""
    cfg = replace(plant.config, es_spread=0.3, sensor_bias_spread=1.0)
    mis = Plant(craft, plant.winch, cfg)
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="none"))
    a = simulate(craft, ctrl, 0.2, plant=mis, seed=4)
    b = simulate(craft, ctrl, 0.2, plant=mis, seed=4)
    c = simulate(craft, ctrl, 0.2, plant=mis, seed=5)
    da, dc = a.config["mismatch_draws"], c.config["mismatch_draws"]
    es = np.array(da["es_cables"]) / craft.cable.es_axial
    assert np.all((0.7 <= es) & (es <= 1.3)) and np.ptp(es) > 0.05
    assert np.all(np.abs(da["sensor_bias"]) <= 1.0)
    assert da == b.config["mismatch_draws"] and da["es_cables"] != dc["es_cables"]
    np.testing.assert_array_equal(a.tau_measured, b.tau_measured)
    np.testing.assert_allclose(mis.run_parameters()[0], mis.es_cables)  # restored
    # bias only: the plant moves exactly as without it; the samples shift by the bias
    only_bias = Plant(craft, plant.winch, replace(plant.config, sensor_bias_spread=1.0))
    d = simulate(craft, ctrl, 0.2, plant=only_bias, seed=4)
    e = simulate(craft, ctrl, 0.2, plant=plant, seed=4)
    np.testing.assert_array_equal(d.tau, e.tau)
    np.testing.assert_allclose(
        d.tau_measured - e.tau_measured, np.tile(da["sensor_bias"], (200, 1)), atol=1e-12
    )


def test_amplifier_lag_is_a_first_order_step_response():
    from cdpr_ws.sim import _Amplifier

    amp = _Amplifier(0.004, 0.001, 2)
    out = [amp(np.array([1.0, -2.0])).copy() for _ in range(10)]
    k = np.arange(1, 11)
    np.testing.assert_allclose(np.array(out)[:, 0], 1 - np.exp(-k * 0.001 / 0.004), rtol=1e-12)
    np.testing.assert_allclose(np.array(out)[:, 1], -2 * (1 - np.exp(-k * 0.25)), rtol=1e-12)
    same = np.array([3.0, 4.0])
    assert _Amplifier(0.0, 0.001, 2)(same) is same


def test_payload_com_drum_and_friction_errors(craft, hold_ctrl):
    """One plant with payload +20 %, a 2 cm COM error, drums 1 % larger and friction x2:
    its static tensions satisfy W tau + w_g(1.2 m, c) = 0 (cdpr_ws.model's W), its
    tensions follow the larger drum, and a torque of 1.5 f_s no longer turns a drum."""
    cfg = PlantConfig(
        mass_scale=1.2, com_offset=(0.02, 0.0, 0.0), drum_radius_scale=1.01, friction_scale=2.0
    )
    plant = Plant(craft, hold_ctrl.winch, cfg)
    q = hold_ctrl.initial_angles()
    pose = plant.equilibrium(q, POSE)
    T = plant.sense(plant.state(pose, q))[0]
    st = get_model(craft).statics(pose)
    from cdpr_ws.model import rotation_matrix

    R = rotation_matrix(*pose[3:])
    force = np.array([0.0, 0.0, -1.2 * craft.mass * craft.gravity])
    w_g = np.r_[force, np.cross(R @ np.array([0.02, 0.0, 0.0]), force)]
    np.testing.assert_allclose(st.W[0] @ T + w_g, 0.0, atol=1e-6 * craft.mass * craft.gravity)
    nominal = solve_tensions(craft, POSE).tau[0]
    assert T.sum() > 1.1 * nominal.sum()
    # the drum radius: L0 = L_zero - 1.01 r_d q
    w = hold_ctrl.winch
    lengths = get_model(craft).cable_lengths(pose)[0]
    l0 = w.length_zero - 1.01 * w.drum_radius * q
    es = craft.cable.es_axial
    np.testing.assert_allclose(
        T, np.maximum(es * (lengths + w.drum_to_exit - l0) / l0, 0), rtol=1e-9
    )
    # friction x 2: a slack drum does not move under 1.5 f_s
    q_slack = q.copy()
    q_slack[4] -= 2.0
    torque = np.zeros(8)
    torque[4] = 1.5 * craft.drive.coulomb_friction[4]
    s1, *_ = plant.advance(plant.state(POSE, q_slack), torque)
    assert plant.drums(s1)[1][4] == 0.0


def test_mismatch_presets():
    from cdpr_ws.errors import UnknownNameError
    from cdpr_ws.sim import mismatch_preset

    assert mismatch_preset("none") == {}
    real = replace(PlantConfig(), **mismatch_preset("realistic"))
    assert (real.mass_scale, real.sensor_bias_spread, real.sensor_delay) == (1.2, 1.0, 2)
    assert (real.sensor_quantum, real.es_spread, real.friction_scale) == (0.05, 0.3, 2.0)
    with pytest.raises(UnknownNameError):
        mismatch_preset("awful")
    with pytest.raises(InputError, match="es_spread"):
        PlantConfig(es_spread=1.5)
    with pytest.raises(InputError, match="sensor_delay"):
        PlantConfig(sensor_delay=1.5)


def test_neutral_mismatch_values_are_the_default_plant(craft, plant):
    """Every mismatch field set explicitly to its neutral value (through the per-cable
    paths: ES and L_zero vectors, a per-cable bias and gain) gives the default plant's
    run bit for bit, with noise and a hand."""
    neutral = replace(
        plant.config,
        es_scales=(1.0,) * 8,
        length_errors=(0.0,) * 8,
        sensor_bias=(0.0,) * 8,
        sensor_gain=(1.0,) * 8,
        drum_radius_scale=1.0,
        com_offset=(0.0, 0.0, 0.0),
    )
    ctrl = Controller(craft, Hold(POSE), ControllerConfig(detector="paper"))
    hand = [Contact(2, 0.5, HalfSine(15.0, 0.2, t0=0.1))]
    a = simulate(craft, ctrl, 0.4, plant=plant, seed=9, contacts=hand)
    b = simulate(craft, ctrl, 0.4, plant=Plant(craft, plant.winch, neutral), seed=9, contacts=hand)
    for name in ("tau", "tau_measured", "torque", "pose", "q", "hand_force"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# ------------------------------------------ stops and releases that respect the bounds
class _FlagAt:
    """A detector stub: flags ``cable`` (1..m) from ``t_on`` on [s]."""

    def __init__(self, cable: int, t_on: float):
        self.cable, self.t_on = cable, t_on

    def update(self, tau_measured, tau_ff, t):
        flags = np.zeros(8, dtype=bool)
        flags[self.cable - 1] = t >= self.t_on
        return flags

    def reset(self):
        pass

    def rearm(self):
        pass


def test_stop_at_speed_keeps_the_tensions_and_the_sfw(craft):
    """A collision stop at 1.26 m/s on a circle (radius 1 m, period 5 s) with the
    realistic plant: braking at once swings the platform on its cables past t_max; the
    controlled stop decelerates along the path: at every sample the true tensions stay
    within [0, t_max] and the platform's pose in the SFW; then the brakes hold it."""
    from cdpr_ws.feasibility import classify_poses
    from cdpr_ws.sim import mismatch_preset
    from cdpr_ws.trajectory import paper_circle

    traj = paper_circle(craft, radius=1.0, period=5.0, turns=math.inf)
    ctrl = Controller(craft, traj, ControllerConfig(), detector=_FlagAt(1, 3.0))
    speed = np.linalg.norm(traj.sample(3.0)[1][:3])
    assert speed > 1.2  # at speed
    cfg = replace(PlantConfig(), **mismatch_preset("realistic"))
    res = simulate(craft, ctrl, 4.5, plant_config=cfg, seed=3)
    assert res.stop_fault == "collision" and abs(res.stop_time - 3.0) < 1e-9
    after = res.t >= 3.0
    assert np.all(res.tau[after] <= craft.t_max + 1e-9), res.tau[after].max()
    feas = classify_poses(craft, res.pose[after], release_map=False)
    assert feas.sfw.all(), feas.margin_sfw.min()
    assert np.all(res.mode[after] == 2)
    # decelerated to rest (1.5 v / 5 m/s^2 = 0.38 s), then braked: x_d no longer moves
    assert np.ptp(res.x_d[res.t >= 3.4], axis=0).max() < 1e-12
    # ... along the path: v T / 2 of it (0.24 m), the platform within 2 cm of x_d
    travel = np.linalg.norm(res.x_d[-1, :3] - res.x_d[after][0, :3])
    assert travel == pytest.approx(speed * 1.5 * speed / 5.0 / 2, rel=0.05)
    assert np.linalg.norm(res.pose[after, :3] - res.x_d[after, :3], axis=1).max() < 0.02


@pytest.mark.parametrize("seed", [0, 3])
def test_release_then_the_hand_leaves_ends_nominal(craft, seed):
    """The release experiment: a hand presses cable 1, the controller releases it, the
    hand leaves. The platform springs back and the tensions follow the restored
    distribution with the plant's lag: the detector waits for the residuals to settle
    before it re-arms, so the run ends nominal (trajectory held), with cable 1 the only
    release. Before, every such run ended in stop (seed 0: a 'collision on cable 6 while
    releasing cable 1'; seed 3: cable 2 released second, wrongly)."""
    from cdpr_ws.experiments import Bench, BenchConfig, _releases, run_one

    assert _releases(np.array([0, 1, 1, 0, 2, 2, 1, 0])) == [1, 2, 1]
    # a cable named but never lowered (s = 0 throughout its run) is no release: a
    # retreat renamed from 1 to 4 while it came to rest, then 4 lowered
    rel = np.array([0, 1, 1, 4, 4, 4, 0, 2, 2])
    s = np.array([0, 0, 0, 0, 0.5, 1, 0, 0, 0.2])
    assert _releases(rel, s) == [4, 2]
    assert _releases(rel) == [1, 4, 2]
    bench = Bench(craft, BenchConfig(detector="paper"))
    out = run_one(bench, "release", seed, keep=True)
    assert out.detected and out.released_cables == [1], out.stop_reason
    assert not out.wrong_release
    assert out.final_mode == "nominal" and out.stop_reason == ""
    res = out.sim
    t_hand_off = res.t[np.flatnonzero(res.hand_force[:, 0] > 0.1)[-1]]
    assert res.t[-1] > t_hand_off + 2.0  # the run goes on well after the hand left


# -------------------------------------------------------------------- obstacle
def test_obstacle_hand_force_is_its_spring_against_the_cable(craft, hold_ctrl):
    """The obstacle contact: a hand of stiffness K = 75 N/mm (ISO/TS 15066, hands)
    backed by a fixed surface, its face ``val`` past the cable's straight line at the
    middle of cable 1 (platform and drums held). No force without penetration; with
    it, the force f solves f = F(val - f / K): the hand gives way by f / K and the cable,
    deflected by the rest, pulls on it with the exact model's force, here from the
    geometry of the two segments (tension (ES + tau0) dL / l on top of tau0, times
    2 sin of the deflection angle). The force grows with the penetration."""
    from scipy.optimize import brentq

    from cdpr_ws.sim import HAND_STIFFNESS

    cfg = PlantConfig(platform_fixed=True, drum_to_exit=0.0, cable_damping=0.0)
    plant = Plant(craft, hold_ctrl.winch, cfg)
    s = plant.state(POSE, hold_ctrl.initial_angles())
    T0 = plant.sense(s)[0]
    k, x = 0, 0.5
    A, B = craft.a[k], plant.anchors(s)[k]
    n = _normal(A, B)
    length = np.linalg.norm(B - A)
    es_eff = plant.winch.es + T0[k]

    def f_cable(delta):  # the force of a cable deflected by delta at its middle [N]
        half = np.hypot(0.5 * length, delta)
        tension = T0[k] + es_eff * (2.0 * half - length) / length
        return tension * 2.0 * delta / half

    forces = []
    for val in (-0.02, 0.0, 0.01, 0.05, 0.15, 0.3):
        c = plant.contact_arrays()
        c["mode"][k], c["n"][k], c["p0"][k] = 3.0, n, A + x * (B - A)
        c["v1"][k], c["k"][k] = val, HAND_STIFFNESS
        st = s.copy()
        for _ in range(5):  # converge the warm-started compression
            T, fh, F, _, d, res = plant.sense(st, c)
            st[18 + 16 :] = d
        if val <= 0.0:
            assert fh[k] == 0.0 and T[k] == T0[k]
            continue
        ref = brentq(lambda f, v=val: f - f_cable(v - f / HAND_STIFFNESS), 0.0, 1e3)
        np.testing.assert_allclose(fh[k], ref, rtol=1e-9)
        np.testing.assert_allclose(d[k], ref / HAND_STIFFNESS, rtol=1e-9)  # compression
        np.testing.assert_allclose(-F[k] @ n, HAND_STIFFNESS * d[k], rtol=1e-9)
        assert abs(res[k]) < 1e-6
        forces.append(fh[k])
    assert np.all(np.diff(forces) > 0) and forces[-1] > 19.95


@pytest.fixture(scope="module")
def fast_bench(craft):
    from cdpr_ws.experiments import Bench, BenchConfig

    return Bench(craft, BenchConfig(detector="fast"))


def test_crushing_against_an_obstacle_is_relieved_by_the_robot(craft):
    """The crushing experiment: a hand placed in a cable's path during the circle. Its
    force is the robot's doing (the profile is only where the hand is, 0 m), the detector
    reacts, the controller's release relieves it, and the run ends only once the force
    has decayed (not a fixed time after the reaction). Without a reaction (monitor) the
    same hand is crushed far harder: the reaction is what bounds the force."""
    from cdpr_ws.experiments import RELIEF_FRACTION, RELIEF_TIME, Bench, BenchConfig, run_one

    # the residual isolation rule: this seed's crushing (cable 4 pressed, cable 8 flagged
    # first) is one the wrench rule isolates wrongly (cable 2; its accuracy is measured
    # in docs/control.md#isolation), and this test is about the obstacle's force
    bench = Bench(craft, BenchConfig(detector="fast", isolation="residual"))
    out = run_one(bench, "crushing", 5, keep=True)  # cable 4 (cable 8 flagged first)
    res = out.sim
    k = out.cable - 1
    f = res.hand_force[:, k]
    dt = 1e-3
    assert out.mode == "obstacle" and res.contacts[0].profile(out.t_detect) == 0.0
    assert out.detected and out.released_cables == [out.cable], out.stop_reason
    assert out.max_hand_force == f.max() > 0.0
    assert out.time_above_f_adm == pytest.approx(dt * np.count_nonzero(f > bench.f_adm))
    relief = RELIEF_FRACTION * bench.f_adm
    assert out.final_hand_force == f[-1] < relief
    # the run ends once the force has stayed below the relief level for RELIEF_TIME
    last_loaded = res.t[np.flatnonzero(f >= relief)[-1]]
    assert res.t[-1] >= last_loaded + RELIEF_TIME - dt
    assert res.t[-1] > out.t_detect + 0.5  # not cut 0.3 s after the reaction
    # the same hand with the controller only watching
    contact = res.contacts[0]
    mon = Controller(craft, bench.circle, ControllerConfig(reaction="monitor", detector="fast"))
    t_end = out.t_detect + 1.0
    res_m = simulate(craft, mon, t_end, plant=bench.plant(mon.winch), contacts=[contact])
    f_mon = res_m.hand_force[:, k].max()
    assert f_mon > 2.0 * out.max_hand_force
    # ... and with the stop: the controlled stop, then the brakes hold the cable where it
    # is: the force stops growing (the hand stays crushed: no decay without a release)
    stop = bench.controller(bench.circle, "stop", ("circle",))
    res_s = simulate(craft, stop, t_end, plant=bench.plant(stop.winch), contacts=[contact])
    f_s = res_s.hand_force[:, k]
    assert res_s.stop_fault == "collision" and f_s.max() < 0.5 * f_mon
    braked = res_s.t >= res_s.stop_time + 0.5
    assert f_s[braked].max() - f_s[braked].min() < 0.05 * bench.f_adm


def test_a_hand_trapped_under_reaction_stop_is_braked_on_at_the_timeout(craft):
    """Issue 21 §8: the crushing of seed 5 (cable 4 against an obstacle) under reaction
    ``stop``, run past the brake timeout. The controlled stop decelerates (0.3 s), holds
    the hand with the drives on, never settles (the hand stays pressed), and brakes at
    the timeout: stop_brake_timeout after the motion came to rest, with that reason.
    The brakes do not press harder than the drives did, and the hand stays clamped
    (the documented limitation of a stop: only a release frees it, docs/control.md)."""
    from cdpr_ws.experiments import Bench, BenchConfig, run_one

    bench = Bench(craft, BenchConfig(detector="fast", isolation="residual"))
    out = run_one(bench, "crushing", 5, keep=True)
    k, contact = out.cable - 1, out.sim.contacts[0]
    stop = bench.controller(bench.circle, "stop", ("circle",))
    seen = {}

    def until(t, status, f_max):
        if status.brake and "t" not in seen:
            seen.update(t=t, reason=status.reason, state=status.state)
        return False

    timeout = stop.config.stop_brake_timeout
    t_end = out.t_detect + timeout + 2.5
    res = simulate(craft, stop, t_end, plant=bench.plant(stop.winch), contacts=[contact],
                   until=until)  # fmt: skip
    assert res.stop_fault == "collision" and seen["state"] == "braked"
    assert "braked at the timeout" in seen["reason"] and "not settled" in seen["reason"]
    decel = float(res.stop_reason.split("controlled stop over ")[1].split(" s")[0])
    assert seen["t"] == pytest.approx(res.stop_time + decel + timeout, abs=2e-3)
    f = res.hand_force[:, k]
    i = int(np.searchsorted(res.t, seen["t"]))
    held = f[i - 500 : i]  # the last 0.5 s with the drives on
    assert held.min() > 0.1 * bench.f_adm  # the hand is held, pressed: not settled
    assert f[i:].max() <= held.max() + 0.05 * bench.f_adm  # the brakes press no harder
    assert f[-1] > 0.1 * bench.f_adm  # ... and it stays clamped


def test_a_second_release_from_the_paused_trajectory_does_not_jump(craft):
    """A release restored, the trajectory paused, and a second release from there. That
    release used to restart the trajectory's deceleration from the clock's time: in
    crushing seed 1 (residual isolation, a first release of the wrong cable 6) x_d
    jumped by 0.68 m along the circle and the platform crushed the hand with 170 N. With
    the release wind-in (docs/control.md#wind-in) that seed no longer releases twice
    (nor do seeds 0-16), so the case is built at the controller: the paper circle, the
    drums following their desired angles, cable 1 read 20 N over plan (the residual
    rule names it; the circle is inside RSFW_1 at 0.5 s), flagged at 0.5 s and again
    once paused. From the paused trajectory x_d stays where it is: steps of at most the
    circle's 0.31 m/s times dt (a restart from the clock would jump by ~0.5 m)."""
    from cdpr_ws.trajectory import paper_circle

    from .test_control_fsm import Flag

    traj = paper_circle(craft, radius=0.5, period=10.0, turns=float("inf"))
    cfg = ControllerConfig(reaction="release", isolation="residual", saturation_samples=0,
                           disagreement_samples=0)  # fmt: skip
    det = Flag(1, [0.5], latch=False)
    ctrl = Controller(craft, traj, cfg, detector=det)
    seen = []
    ctrl.fsm.on_change = lambda a, e, b: seen.append((a, e, b))
    q, qd = ctrl.initial_angles(), np.zeros(8)
    xs, second = [], None
    for i in range(8000):
        t = round(i * 1e-3, 9)
        x = traj.sample(0.0)[0] if ctrl._last is None else ctrl._last.x_d
        tau = solve_tensions(craft, np.asarray(x)).tau[0]
        tau[0] += 20.0
        tau += 0.1 if i % 2 else -0.1  # no sensor is stuck
        _, st = ctrl.step(t, q, qd, tau)
        xs.append(st.x_d.copy())
        if np.isfinite(st.q_d).all():  # (an ideal plant: the drums follow)
            qd, q = (st.q_d - q) / 1e-3, st.q_d.copy()
        if st.state == "paused" and second is None:
            second = round(t + 0.05, 9)
            det.times = [second]
        if second is not None and t > second + 1.5:
            break
    assert ("paused", "release", "release_decel") in seen  # the case: a second release
    assert st.mode != "stop", st.reason
    steps = np.linalg.norm(np.diff(np.array(xs)[:, :3], axis=0), axis=1)
    assert steps.max() < 1e-3, steps.max()
