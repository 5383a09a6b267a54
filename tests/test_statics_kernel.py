"""The hand-written C ``Model.tda`` (cdpr_ws.statics_kernel) against the CasADi graph it
replaces and against numpy's pseudo-inverse: same W and w, the same decomposition to
rounding, the same poses flagged for the QR fallback."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ws import load_robot
from cdpr_ws.model import Model, compile_c_source, get_parametric_model
from cdpr_ws.robot import Robot

from .conftest import asymmetric_robot, random_poses


def _six_cable() -> Robot:
    a = [[0, 0, 3], [4, 0, 3], [4, 4, 3], [0, 4, 3], [2, -1, 3.2], [2, 5, 3.2]]
    b = [[-0.2, -0.2, 0.1], [0.2, -0.2, 0.1], [0.2, 0.2, 0.1], [-0.2, 0.2, 0.1], [0, -0.3, 0.0],
         [0, 0.3, 0.0]]  # fmt: skip
    return Robot(name="six", a=np.array(a, float), b=np.array(b, float), mass=5.0)


@pytest.mark.parametrize("robot", [load_robot("craft"), asymmetric_robot(), _six_cable()])
@pytest.mark.parametrize("external", [False, True])
def test_the_kernel_gives_the_casadi_decomposition(robot, external) -> None:
    model = Model(robot, codegen=True)
    assert model._fast_tda() is not None, "a C compiler is expected on the test machines"
    poses = random_poses(robot, 2000, seed=11, angle=0.4, margin=0.1)
    rng = np.random.default_rng(3)
    w_ext = rng.normal(scale=20.0, size=(len(poses), 6)) if external else None
    fast = model.tda(poses, w_ext)
    model._fast = False
    slow = model.tda(poses, w_ext)
    np.testing.assert_allclose(fast[0], slow[0], rtol=0, atol=1e-15)  # W
    np.testing.assert_allclose(fast[1], slow[1], rtol=0, atol=1e-13)  # w
    good = (fast[4] < 1e-11) & (slow[4] < 1e-11)
    assert good.mean() > 0.95
    assert np.array_equal(fast[4] < 1e-11, slow[4] < 1e-11) or good.mean() > 0.99
    W, w, tau_p, nb = (v[good] for v in fast[:4])
    scale = np.abs(tau_p).max()
    np.testing.assert_allclose(tau_p, slow[2][good], rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(nb, slow[3][good], rtol=0, atol=1e-10)
    # against numpy: tau_p is the pseudo-inverse solution, N an orthonormal basis of ker W
    pinv = -np.einsum("nij,nj->ni", np.linalg.pinv(W), w)
    np.testing.assert_allclose(tau_p, pinv, rtol=0, atol=1e-10 * scale)
    r = robot.m - 6
    if r:
        np.testing.assert_allclose(
            np.swapaxes(nb, 1, 2) @ nb, np.broadcast_to(np.eye(r), (len(nb), r, r)), atol=1e-12
        )
        assert np.abs(W @ nb).max() < 1e-11


def test_a_bound_parametric_model_takes_the_kernel_with_its_design_s_geometry() -> None:
    craft = load_robot("craft")
    family = get_parametric_model(8, codegen=True)
    moved = Robot(name="moved", a=craft.a + np.array([0.1, -0.2, 0.05]), b=craft.b * 1.3, mass=12.0)
    bound = family.bind(moved)
    poses = random_poses(moved, 500, seed=2)
    fast = bound.tda(poses)
    own = Model(moved, codegen=True)
    own._fast = False
    slow = own.tda(poses)
    np.testing.assert_allclose(fast[0], slow[0], atol=1e-15)
    np.testing.assert_allclose(fast[1], slow[1], atol=1e-12)  # the 12 kg weight
    np.testing.assert_allclose(fast[2], slow[2], atol=1e-9)


def test_a_singular_first_block_is_flagged_for_the_qr_path() -> None:
    """Cables 1 and 2 made one (a geometry no robot file accepts, so given to the kernel
    directly): W_a has two equal columns, the partitioned solve is meaningless, and
    every pose must be flagged (err not < 1e-11) for the QR path to redo it."""
    from types import SimpleNamespace

    from cdpr_ws import statics_kernel

    craft = load_robot("craft")
    a, b = craft.a.copy(), craft.b.copy()
    a[1], b[1] = a[0], b[0]
    twin = SimpleNamespace(m=8, a=a, b=b, com=np.zeros(3), mass=10.0, gravity=9.81)
    kernel = statics_kernel.Tda(statics_kernel.load(compile_c_source), twin)
    err = kernel(random_poses(craft, 50, seed=5))[4]
    assert not np.any(err < 1e-11)
