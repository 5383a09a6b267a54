"""ParametricModel: one compiled function for a family of robots, equal to each robot's
own Model (built from a standalone robot file)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdpr_ws import load_robot
from cdpr_ws.errors import InputError
from cdpr_ws.model import (
    Model,
    get_model,
    get_parametric_model,
    robot_parameters,
    use_parametric_model,
)


def _poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = [0.6, 0.6, 0.3, -0.2, -0.2, -0.3]
    hi = [3.0, 3.6, 2.2, 0.2, 0.2, 0.3]
    return rng.uniform(lo, hi, (n, 6))


def _moved(seed: int):
    """CRAFT with every exit and anchor point, the mass and the com moved at random."""
    base = load_robot("craft")
    rng = np.random.default_rng(seed)
    return replace(
        base,
        name=f"moved{seed}",
        a=base.a + rng.uniform(-0.3, 0.3, base.a.shape),
        b=base.b * rng.uniform(0.6, 1.4, base.b.shape),
        mass=float(rng.uniform(2.0, 15.0)),
        com=rng.uniform(-0.05, 0.05, 3),
        source=None,
    )


@pytest.mark.parametrize("seed", [1, 2])
def test_a_bound_model_equals_the_model_of_the_standalone_robot_file(tmp_path, seed) -> None:
    robot = _moved(seed)
    path = tmp_path / "robot.toml"
    path.write_text(robot.to_toml(), encoding="utf-8")
    standalone = Model(load_robot(path), codegen=False)
    bound = get_parametric_model(8, codegen=False).bind(robot)
    x = _poses(300, seed)
    ref, got = standalone.statics(x), bound.statics(x)
    np.testing.assert_allclose(got.W, ref.W, rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.w_g, ref.w_g, rtol=0, atol=1e-11)
    np.testing.assert_allclose(got.lengths, ref.lengths, rtol=0, atol=1e-13)
    for u, v in zip(bound.tda(x), standalone.tda(x), strict=True):
        np.testing.assert_allclose(u, v, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(
        bound.wrench_jacobian(x[:20]), standalone.wrench_jacobian(x[:20]), atol=1e-12
    )


def test_the_family_is_independent_numpy_statics() -> None:
    """W's columns [u_i; (R b_i) x u_i] from numpy at yaw-only poses (no CasADi)."""
    robot = _moved(3)
    bound = get_parametric_model(8, codegen=False).bind(robot)
    x = _poses(50, 3)
    x[:, 3:5] = 0.0
    yaw = x[:, 5]
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((50, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1
    rb = np.einsum("nij,mj->nmi", rot, robot.b)
    li = robot.a[None] - x[:, None, :3] - rb
    u = li / np.linalg.norm(li, axis=2, keepdims=True)
    w_ref = np.concatenate([u, np.cross(rb, u)], axis=2).transpose(0, 2, 1)
    np.testing.assert_allclose(bound.wrench_matrix(x), w_ref, atol=1e-12)
    g = bound.gravity_wrench(x)
    np.testing.assert_allclose(g[:, 2], -robot.mass * robot.gravity)


def test_use_parametric_model_serves_get_model_and_compiles_once() -> None:
    family = get_parametric_model(8, codegen=False)
    for seed in (4, 5):
        robot = _moved(seed)
        bound = use_parametric_model(robot, codegen=False)
        assert get_model(robot, codegen=False) is bound
        assert bound.family is family
    assert get_parametric_model(8, codegen=False) is family


def test_parameters_layout_and_cable_count() -> None:
    robot = load_robot("craft")
    q = robot_parameters(robot)
    assert q.shape == (6 * 8 + 5,)
    np.testing.assert_array_equal(q[:3], robot.a[0])
    assert q[-2] == robot.mass and q[-1] == robot.gravity
    with pytest.raises(InputError, match="cables"):
        get_parametric_model(7, codegen=False).bind(robot)
