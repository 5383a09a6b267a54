"""The CasADi model against an independent numpy implementation and finite differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws.errors import InputError
from cdpr_ws.lambda_space import decompose
from cdpr_ws.model import CodegenWarning, Model, as_poses, get_model, rotation_matrix
from cdpr_ws.tension import build_problem

from .conftest import random_poses


def _rot_reference(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), from the elementary rotations."""
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _statics_reference(robot, pose):
    """Plain-numpy W (6, m), w_g (6,), lengths (m,) at one pose."""
    p, rot = pose[:3], _rot_reference(*pose[3:])
    cols, lengths = [], []
    for a, b in zip(robot.a, robot.b, strict=True):
        rb = rot @ b
        vec = a - p - rb
        u = vec / np.linalg.norm(vec)
        cols.append(np.concatenate([u, np.cross(rb, u)]))
        lengths.append(np.linalg.norm(vec))
    force = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    w_g = np.concatenate([force, np.cross(rot @ robot.com, force)])
    return np.array(cols).T, w_g, np.array(lengths)


@pytest.mark.parametrize("name", ["craft", "asym"])
def test_statics_match_numpy_reference(name, craft, asym):
    robot = {"craft": craft, "asym": asym}[name]
    poses = random_poses(robot, 200, seed=1, angle=0.6)
    st_ = get_model(robot).statics(poses)
    for k in range(len(poses)):
        W, w_g, lengths = _statics_reference(robot, poses[k])
        np.testing.assert_allclose(st_.W[k], W, atol=1e-13)
        np.testing.assert_allclose(st_.w_g[k], w_g, atol=1e-12)
        np.testing.assert_allclose(st_.lengths[k], lengths, atol=1e-13)
        np.testing.assert_allclose(st_.u[k], W[:3].T, atol=1e-13)


def test_com_offset_enters_gravity_moment(asym):
    pose = np.array([2.0, 2.0, 1.0, 0.2, -0.1, 0.4])
    w_g = get_model(asym).gravity_wrench(pose)[0]
    rc = _rot_reference(*pose[3:]) @ asym.com
    # the moment of the weight about P is (R c) x (m g): non-zero for an offset com
    assert np.linalg.norm(w_g[3:]) > 0.1
    np.testing.assert_allclose(w_g[3:], np.cross(rc, [0, 0, -asym.mass * asym.gravity]))


def test_rotation_matrix_numeric_matches_reference():
    rng = np.random.default_rng(3)
    for roll, pitch, yaw in rng.uniform(-3, 3, size=(50, 3)):
        np.testing.assert_allclose(
            rotation_matrix(roll, pitch, yaw), _rot_reference(roll, pitch, yaw), atol=1e-14
        )


def test_wrench_jacobian_matches_finite_differences(craft, asym):
    for robot in (craft, asym):
        poses = random_poses(robot, 20, seed=7, angle=0.5)
        model = get_model(robot)
        jac = model.wrench_jacobian(poses)
        h = 1e-6
        for c in range(6):
            dp = np.zeros(6)
            dp[c] = h
            fd = (model.wrench_matrix(poses + dp) - model.wrench_matrix(poses - dp)) / (2 * h)
            np.testing.assert_allclose(jac[..., c], fd, atol=1e-8)


def test_single_pose_and_batch_agree(craft):
    poses = random_poses(craft, 5000, seed=2)  # > one chunk, not a multiple of it
    model = get_model(craft)
    batch = model.statics(poses)
    for k in (0, 2047, 2048, 4999):
        W, w_g = model.statics_one(poses[k])
        np.testing.assert_array_equal(W, batch.W[k])
        np.testing.assert_array_equal(w_g, batch.w_g[k])
    np.testing.assert_array_equal(model.cable_lengths(poses), batch.lengths)


def _check_decomposition(W, w, tau_p, nb):
    n = W.shape[0]
    # N orthonormal and in ker W; tau_p balances w and is orthogonal to ker W
    np.testing.assert_allclose(
        np.swapaxes(nb, 1, 2) @ nb, np.broadcast_to(np.eye(2), (n, 2, 2)), atol=1e-11
    )
    assert np.abs(W @ nb).max() < 1e-11  # the decomposition's documented acceptance
    assert np.abs(np.einsum("nij,nj->ni", W, tau_p) + w).max() < 1e-9
    scale = 1 + np.abs(tau_p).max(axis=1, keepdims=True)
    assert (np.abs(np.einsum("nij,ni->nj", nb, tau_p)) / scale).max() < 1e-11
    # tau_p is the pseudo-inverse solution
    pinv = -np.einsum("nij,nj->ni", np.linalg.pinv(W), w)
    np.testing.assert_allclose(tau_p, pinv, atol=1e-9 * scale.max())


def test_tda_decomposition(craft, asym):
    for robot in (craft, asym):
        poses = random_poses(robot, 500, seed=4, angle=0.4)
        W, w, tau_p, nb, err = get_model(robot).tda(poses)
        good = err < 1e-11
        assert good.mean() > 0.98  # the rest is redone by QR in build_problem
        _check_decomposition(W[good], w[good], tau_p[good], nb[good])
        ref = decompose(W, w)
        _check_decomposition(W, w, ref.tau_p, ref.N)
        dec = build_problem(robot, poses).decomposition()
        assert dec.ok.all()
        _check_decomposition(W, w, dec.tau_p, dec.N)


def test_decompose_falls_back_when_first_six_columns_are_singular():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(3, 6, 8))
    W[:, :, 5] = W[:, :, 0]  # W_a singular, W still rank 6
    w = rng.normal(size=(3, 6))
    dec = decompose(W, w)
    assert dec.ok.all()
    assert np.abs(W @ dec.N).max() < 1e-12
    np.testing.assert_allclose(
        dec.tau_p, -np.einsum("nij,nj->ni", np.linalg.pinv(W), w), atol=1e-10
    )
    W[0, :, :] = 0.0  # rank 0: flagged, not an exception
    assert not decompose(W, w).ok[0]


def test_codegen_agrees_with_interpreted(craft, tmp_path, monkeypatch):
    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))
    compiled = Model(craft, codegen=True)
    if not compiled.codegen_used:
        pytest.fail("a C compiler is expected on the test machines; codegen failed")
    assert compiled.codegen_path is not None and compiled.codegen_path.exists()
    plain = Model(craft, codegen=False)
    poses = random_poses(craft, 3000, seed=5, angle=0.5)
    compiled._fast = False  # the generated C of the CasADi graph, not the hand-written
    # statics kernel (tests/test_statics_kernel.py)
    for a, b in zip(compiled.tda(poses), plain.tda(poses), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        compiled.wrench_jacobian(poses[:50]), plain.wrench_jacobian(poses[:50]), atol=1e-13
    )
    # the second build loads the cached library instead of compiling
    again = Model(craft, codegen=True)
    assert again.codegen_path == compiled.codegen_path


def test_realtime_solver_warns_when_it_cannot_compile(craft, tmp_path, monkeypatch):
    from cdpr_ws.tension import realtime

    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))
    monkeypatch.setattr("cdpr_ws.model._compiler", lambda: None)
    monkeypatch.setattr(realtime, "_FUNCTIONS", {})
    with pytest.warns(CodegenWarning, match="real-time solver .* could not be compiled"):
        solver = realtime.RealtimeSolver(craft, codegen=True)
    assert not solver.codegen_used
    assert solver.solve([2.5, 3, 0.5, 0, 0, 0]).found


def test_codegen_falls_back_without_compiler(craft, tmp_path, monkeypatch):
    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))
    monkeypatch.setattr("cdpr_ws.model._compiler", lambda: None)
    with pytest.warns(CodegenWarning, match="could not be compiled"):
        model = Model(craft, codegen=True)
    assert not model.codegen_used
    assert model.statics([2.5, 3, 0.5, 0, 0, 0]).W.shape == (1, 6, 8)


@pytest.mark.parametrize(
    "bad",
    [
        [1, 2, 3],
        [[1, 2, 3, 4, 5, 6, 7]],
        [1, 2, 3, 4, 5, np.nan],
        "pose",
        [[1, 2, 3, 4, 5, 6], [1, 2, 3, 4, 5, np.inf]],
    ],
)
def test_bad_poses_raise(bad):
    with pytest.raises(InputError, match="poses"):
        as_poses(bad)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.floats(0.3, 2.3),
    st.floats(0.3, 3.9),
    st.floats(0.2, 2.3),
)
def test_wrench_columns_are_unit_forces_with_moment_arms(craft, angles, x, y, z):
    pose = np.array([x, y, z, *angles])
    W = get_model(craft).wrench_matrix(pose)[0]
    np.testing.assert_allclose(np.linalg.norm(W[:3], axis=0), 1.0, atol=1e-14)
    rb = _rot_reference(*angles) @ craft.b.T
    # moment rows are orthogonal to both the force direction and the moment arm
    np.testing.assert_allclose(np.einsum("ij,ij->j", W[3:], W[:3]), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("ij,ij->j", W[3:], rb), 0.0, atol=1e-14)


def test_code_cache_is_keyed_by_the_generated_source(tmp_path, monkeypatch):
    """A changed function must never load a stale library; an unchanged one must not
    be compiled again."""
    import subprocess

    import casadi as ca

    from cdpr_ws.model import compile_functions

    monkeypatch.setenv("CDPR_WS_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    calls = []
    real_run = subprocess.run

    def counting_run(*args, **kwargs):
        calls.append(args)
        return real_run(*args, **kwargs)

    monkeypatch.setattr(subprocess, "run", counting_run)
    f2, lib2 = compile_functions([ca.Function("f", [x], [2 * x])], "t")
    f3, lib3 = compile_functions([ca.Function("f", [x], [3 * x])], "t")
    assert lib2 != lib3
    assert float(f2[0](1.0)) == 2.0 and float(f3[0](1.0)) == 3.0
    assert len(calls) == 2
    again, lib_again = compile_functions([ca.Function("f", [x], [2 * x])], "t")
    assert lib_again == lib2 and len(calls) == 2  # loaded from the cache, not compiled
    assert float(again[0](1.0)) == 2.0


def test_small_and_odd_batches_match_single_evaluations(craft):
    model = get_model(craft)
    poses = random_poses(craft, 2051, seed=15)
    for n in (1, 2, 3, 5, 2049, 2051):
        W, _, tau_p, _, _ = model.tda(poses[:n])
        for k in (0, n - 1):
            one = model.tda_one(poses[k])
            np.testing.assert_array_equal(W[k], one[0])
            np.testing.assert_array_equal(tau_p[k], one[2])


def test_rank_deficient_wrench_matrix_is_flagged():
    """W of numerical rank 5 (a 6th row that is a combination of the others, up to
    rounding) must not pass the fast path as full rank."""
    rng = np.random.default_rng(2)
    W = rng.normal(size=(4, 6, 8))
    W[:, 5] = W[:, 0] + W[:, 1] + 1e-17 * rng.normal(size=(4, 8))
    w = rng.normal(size=(4, 6))
    assert not decompose(W, w).ok.any()


def test_near_coincident_cables_keep_an_accurate_decomposition(craft):
    a = craft.a.copy()
    b = craft.b.copy()
    a[1] = a[0] + [1e-4, 0, 0]
    b[1] = b[0] + [0, 1e-4, 0]
    from cdpr_ws.robot import Robot

    robot = Robot(name="close", a=a, b=b, mass=10.0)
    poses = random_poses(robot, 200, seed=16, angle=0.2)
    dec = build_problem(robot, poses).decomposition()
    W = get_model(robot).wrench_matrix(poses)
    w = get_model(robot).gravity_wrench(poses)
    ok = dec.ok
    assert ok.mean() > 0.9
    _check_decomposition(W[ok], w[ok], dec.tau_p[ok], dec.N[ok])
