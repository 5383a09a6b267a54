"""Tests of cdpr_ws.workspace and cdpr_ws.feasibility.

The reference for the classification is an independent LP: the wrench matrix and the
gravity wrench are rebuilt here with numpy from the robot's points, and scipy HiGHS
solves, per pose, ``max t s.t. W tau + w_g = 0, t_min + t <= tau <= t_max - t`` (the
margin, whose sign is feasibility) and ``min tau_k`` (the partial release). Several
hundred independent per-pose LPs are stacked block-diagonally in one sparse LP: the
blocks share no variable, so each block's optimum is the pose's optimum.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws import workspace as workspace_module
from cdpr_ws.errors import DataFileError, InputError, UnknownNameError
from cdpr_ws.feasibility import Feasibility, classify_poses
from cdpr_ws.lambda_space import decompose, halfplanes, min_norm_point
from cdpr_ws.robot import Robot
from cdpr_ws.tension import solve_tensions
from cdpr_ws.workspace import (
    Grid,
    WorkspaceResult,
    compute_workspace,
    expand_kinds,
    load_workspace,
)

from .conftest import asymmetric_robot, random_poses

MARGIN_TOL = 1e-6
"""[N] Poses whose LP margin is within this of 0 are "near the boundary": there the
classification may legitimately differ (solver tolerances); everywhere else it must
agree 100 %."""

N_POSES = 2000


# ------------------------------------------------------------------ references
def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), written out independently of cdpr_ws.model."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp_ = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp_], [0, 1, 0], [-sp_, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _statics(robot: Robot, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W (n, 6, m) with columns [u_i; (R b_i) x u_i], u_i from B_i to A_i; w_g (n, 6)."""
    n, m = poses.shape[0], robot.m
    W = np.empty((n, 6, m))
    w = np.empty((n, 6))
    force = np.array([0.0, 0.0, -robot.mass * robot.gravity])
    for q, x in enumerate(poses):
        rot = _rotation(*x[3:])
        rb = robot.b @ rot.T
        cable = robot.a - x[:3] - rb
        u = cable / np.linalg.norm(cable, axis=1, keepdims=True)
        W[q, :3] = u.T
        W[q, 3:] = np.cross(rb, u).T
        w[q, :3] = force
        w[q, 3:] = np.cross(rot @ robot.com, force)
    return W, w


def _block_lp(W, w, lo, hi, shrink, objective=None, blocks=100):
    """Per-block LP optima, blocks stacked diagonally (``blocks`` per sparse LP).

    Block p: variables (tau (m), t). Default objective: max t subject to W tau = -w,
    lo + shrink t <= tau <= hi - shrink t (returns t). With ``objective`` (n, m): min
    objective . tau subject to W tau = -w, lo <= tau <= hi (shrink ignored; returns the
    minimum). lo, hi, shrink: (n, m).
    """
    n = W.shape[0]
    out = np.empty(n)
    for s in range(0, n, blocks):
        sl = slice(s, min(s + blocks, n))
        out[sl] = _one_block_lp(
            W[sl], w[sl], lo[sl], hi[sl], shrink[sl], None if objective is None else objective[sl]
        )
    return out


def _one_block_lp(W, w, lo, hi, shrink, objective):
    n, _, m = W.shape
    nv = m + 1
    p = np.arange(n)
    r_eq = np.broadcast_to(6 * p[:, None, None] + np.arange(6)[None, :, None], (n, 6, m))
    c_eq = np.broadcast_to(nv * p[:, None, None] + np.arange(m)[None, None, :], (n, 6, m))
    a_eq = sp.csr_matrix(
        (W.reshape(-1), (r_eq.reshape(-1), c_eq.reshape(-1))), shape=(6 * n, nv * n)
    )
    lb = np.full(n * nv, -np.inf)
    ub = np.full(n * nv, np.inf)
    cost = np.zeros(n * nv)
    if objective is None:
        i = np.arange(m)
        rows = np.concatenate([i, i, m + i, m + i])
        cols = np.concatenate([i, np.full(m, m), i, np.full(m, m)])
        vals = np.concatenate([np.ones((n, m)), shrink, -np.ones((n, m)), shrink], axis=1)
        a_ub = sp.csr_matrix(
            (
                vals.reshape(-1),
                ((2 * m * p[:, None] + rows).reshape(-1), (nv * p[:, None] + cols).reshape(-1)),
            ),
            shape=(2 * m * n, nv * n),
        )
        b_ub = np.concatenate([hi, -lo], axis=1).reshape(-1)
        cost[m::nv] = -1.0
        ub[m::nv] = float(np.max(hi - lo)) + 1.0
    else:
        a_ub = b_ub = None
        cost.reshape(n, nv)[:, :m] = objective
        lb.reshape(n, nv)[:, :m] = lo
        ub.reshape(n, nv)[:, :m] = hi
        lb[m::nv] = ub[m::nv] = 0.0
    res = linprog(
        cost,
        A_ub=a_ub,
        b_ub=b_ub,
        A_eq=a_eq,
        b_eq=-w.reshape(-1),
        bounds=np.stack([lb, ub], axis=1),
        method="highs",
        options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    )
    assert res.status == 0, res.message
    x = res.x.reshape(n, nv)
    if objective is None:
        return x[:, m]
    return np.einsum("nm,nm->n", objective, x[:, :m])


def _released(robot: Robot, n: int, k: int, lower: float = 0.0, upper: float = 0.0):
    lo = np.tile(robot.t_min, (n, 1))
    hi = np.tile(robot.t_max, (n, 1))
    shrink = np.ones((n, robot.m))
    lo[:, k], hi[:, k] = lower, upper
    if upper == lower:
        shrink[:, k] = 0.0
    return lo, hi, shrink


def _grid_sample(grid: Grid, n: int, seed: int) -> np.ndarray:
    idx = np.sort(np.random.default_rng(seed).choice(grid.n_points, n, replace=False))
    every = grid.poses()
    return every[idx]


class Reference:
    """LP margins of N_POSES random grid poses of a robot."""

    def __init__(self, robot: Robot, grid: Grid, seed: int) -> None:
        self.robot = robot
        self.poses = _grid_sample(grid, N_POSES, seed)
        self.W, self.w = _statics(robot, self.poses)
        n, m = N_POSES, robot.m
        full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
        self.sfw = _block_lp(self.W, self.w, *full)
        released = np.stack(
            [_block_lp(self.W, self.w, *_released(robot, n, k)) for k in range(m)], axis=1
        )
        # RSFW_k is inside the SFW (released from an SFW pose): the least of both margins
        self.rsfw = np.minimum(released, self.sfw[:, None])
        tau = -np.einsum("nij,nj->ni", np.linalg.pinv(self.W), self.w)
        self.pinv = np.minimum(tau - robot.t_min, robot.t_max - tau).min(axis=1)
        self.ours = classify_poses(robot, self.poses)


@pytest.fixture(scope="module")
def craft_ref(craft: Robot) -> Reference:
    return Reference(craft, Grid.default(craft, 0.05), seed=11)


@pytest.fixture(scope="module")
def asym_ref(asym: Robot) -> Reference:
    # a central box and a tilted platform, so that every set has members
    grid = Grid.from_box((0.6, 4.6, 0.4, 4.0, 0.2, 2.6), 0.05, (0.05, -0.08, 0.1))
    return Reference(asym, grid, seed=12)


def _agree(ours: np.ndarray, ref_margin: np.ndarray, tol: float) -> None:
    """Our membership equals the LP's at every pose whose LP margin is clear of 0 by
    more than ``tol`` [N] (poses closer to the boundary may go either way)."""
    clear = np.abs(ref_margin) > tol
    assert np.count_nonzero(clear) >= 0.9 * clear.size, "too few clear poses to compare"
    want = ref_margin > 0
    bad = np.nonzero(clear & (ours != want))[0]
    assert bad.size == 0, (
        f"{bad.size} clear poses disagree, e.g. {bad[:5]}, LP {ref_margin[bad[:5]]}"
    )


# ------------------------------------------------------------------ grids
def test_grid_points_follow_the_formula() -> None:
    g = Grid((0.0, 0.0, 0.0), (1.0, 0.3, 0.25), 0.1)
    # 0.3 / 0.1 = 2.9999999999999996 in floating point: the 1e-9 slack counts 4 points
    assert g.shape == (11, 4, 3)
    assert g.n_points == 11 * 4 * 3
    xs, ys, zs = g.axes()
    np.testing.assert_allclose(ys, [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(zs, [0.0, 0.1, 0.2])
    p = g.positions()
    assert p.shape == (g.n_points, 3)
    # C order of an (nx, ny, nz) array
    np.testing.assert_allclose(p.reshape(11, 4, 3, 3)[3, 2, 1], [xs[3], ys[2], zs[1]])
    np.testing.assert_allclose(g.positions(5, 9), p[5:9])
    poses = Grid((0, 0, 0), (1, 1, 1), 0.5, (0.1, 0.2, 0.3)).poses()
    np.testing.assert_allclose(poses[:, 3:], np.tile([0.1, 0.2, 0.3], (27, 1)))


def test_default_box_is_the_exit_point_footprint(craft: Robot) -> None:
    g = Grid.default(craft, 0.1)
    a = craft.a
    np.testing.assert_allclose(g.box_min, [a[:, 0].min(), a[:, 1].min(), 0.0])
    np.testing.assert_allclose(g.box_max, [a[:, 0].max(), a[:, 1].max(), a[:, 2].min()])
    n = [math.floor((g.box_max[i] - g.box_min[i]) / 0.1 + 1e-9) + 1 for i in range(3)]
    assert list(g.shape) == n
    assert Grid.from_box([0, 1, 2, 3, 0, 0.5], 0.25).shape == (5, 5, 3)


def test_default_box_of_a_fully_constrained_robot_spans_its_exit_points() -> None:
    from scipy.optimize import linprog

    from cdpr_ws.robot import load_robot

    robot = load_robot("ipanema2")  # exit points at z = 1 m and z = 5 m
    g = Grid.default(robot, 0.5)
    # anchors x in +-0.75, y in +-0.125, z in [0.25, 0.75] m reach the exit points' box
    # [-4, 4] x [-3, 3] x [0 (the ground), 5]
    np.testing.assert_allclose(g.box_min, [-4.75, -3.125, 0.0])
    np.testing.assert_allclose(g.box_max, [4.75, 3.125, 4.75])
    res = compute_workspace(robot, g, "sfw")
    assert res.count("sfw") > 0  # the old [0, lowest exit point] box held none
    # One classified point, checked by an independent LP (HiGHS) on W from the model.
    from cdpr_ws.model import get_model

    pose = res.points("sfw")[res.count("sfw") // 2]
    full = np.concatenate([pose, g.orientation])
    st = get_model(robot).statics(full[None])
    lp = linprog(
        np.zeros(8),
        A_eq=st.W[0],
        b_eq=-st.w_g[0],
        bounds=list(zip(robot.t_min, robot.t_max, strict=True)),
    )
    assert lp.status == 0


def test_default_box_from_the_ground_up_when_low_exit_points_sit_on_it() -> None:
    from dataclasses import replace

    from cdpr_ws.robot import load_robot

    base = load_robot("ipanema2")
    robot = replace(base, a=base.a - [0.0, 0.0, 1.0])  # the low exit points at z = 0
    g = Grid.default(robot, 0.5)
    assert (g.box_min[2], g.box_max[2]) == (0.0, 3.75)  # top anchors (0.25 m) at 4 m
    assert g.shape[2] == 8  # not a single layer


def test_default_box_holds_every_sfw_layer_a_wide_box_finds() -> None:
    """IPAnema 2 (issue 24 section 2): the old default box bounded the platform origin by
    the exit points' heights, [1, 5] m, and missed the SFW layers below z = 1 m where
    the platform hangs from all eight cables. Every SFW point that a box twice as wide
    finds above the ground must lie in the default box."""
    from cdpr_ws.robot import load_robot

    robot = load_robot("ipanema2")
    default = Grid.default(robot, 0.5)
    wide = Grid.from_box([-8.0, 8.0, -6.0, 6.0, 0.0, 9.0], 0.5)
    res = compute_workspace(robot, wide, "sfw", margins=False, release_map=False)
    pts = res.points("sfw")
    assert len(pts) > 500 and pts[:, 2].min() < 1.0  # layers below the lowest exit point
    inside = np.all((pts >= default.box_min - 1e-9) & (pts <= default.box_max + 1e-9), axis=1)
    assert inside.all(), pts[~inside][:5]
    # and the default grid finds them: its SFW spans the same heights
    own = compute_workspace(robot, default, "sfw", margins=False, release_map=False)
    z = own.points("sfw")[:, 2]
    assert z.min() <= pts[:, 2].min() + 0.5 and z.max() >= pts[:, 2].max() - 0.5


def test_workspace_box_in_the_robot_file(tmp_path) -> None:
    from cdpr_ws.errors import RobotFileError
    from cdpr_ws.robot import load_robot

    text = load_robot("ipanema2").to_toml() + "\n[workspace]\nbox = [-1, 1, -0.5, 0.5, 2, 4]\n"
    path = tmp_path / "r.toml"
    path.write_text(text)
    robot = load_robot(path)
    g = Grid.default(robot, 0.5)
    np.testing.assert_allclose([*g.box_min, *g.box_max], [-1, -0.5, 2, 1, 0.5, 4])
    # it survives the round trip of saved results
    assert "box = [-1.0, 1.0, -0.5, 0.5, 2.0, 4.0]" in robot.to_toml()
    path.write_text(text.replace("2, 4]", "4, 2]"))
    with pytest.raises(RobotFileError, match=r"workspace.box.*z range must be increasing"):
        load_robot(path)


@pytest.mark.parametrize(
    "args",
    [
        ((0, 0, 0), (1, 1, 1), 0.0),
        ((0, 0, 0), (1, 1, 1), -0.1),
        ((0, 0, 0), (1, 1, 1), float("nan")),
        ((0, 0, 0), (1, -1, 1), 0.1),
        ((0, 0), (1, 1, 1), 0.1),
        ((0, 0, float("inf")), (1, 1, 1), 0.1),
        ((0, 0, 0), (1, 1, 1), "a"),
    ],
)
def test_bad_grids_raise(args) -> None:
    with pytest.raises(InputError):
        Grid(*args)


def test_bad_orientation_and_box_raise() -> None:
    with pytest.raises(InputError):
        Grid((0, 0, 0), (1, 1, 1), 0.1, (0, 0))
    with pytest.raises(InputError):
        Grid.from_box([0, 1, 0, 1, 0], 0.1)


def test_kinds_expand_and_validate() -> None:
    names = expand_kinds(None, 8)
    assert names == ("sfw", "pinv", *[f"rsfw_{k}" for k in range(1, 9)], "release_safe")
    assert expand_kinds(["rsfw_3", "sfw"], 8) == ("sfw", "rsfw_3")
    assert expand_kinds("rsfw", 8) == tuple(f"rsfw_{k}" for k in range(1, 9))
    for bad in ("rsfw_0", "rsfw_9", "volume", "rsfw_"):
        with pytest.raises(UnknownNameError):
            expand_kinds([bad], 8)


# ------------------------------------------------------------------ correctness vs LP
@pytest.mark.parametrize("which", ["craft_ref", "asym_ref"])
def test_classification_agrees_with_an_independent_lp(which: str, request) -> None:
    ref: Reference = request.getfixturevalue(which)
    ours: Feasibility = ref.ours
    assert ours.method == "polygon"
    assert len(ours) >= 2000
    _agree(ours.sfw, ref.sfw, MARGIN_TOL)
    _agree(ours.pinv, ref.pinv, MARGIN_TOL)
    for k in range(ref.robot.m):
        _agree(ours.rsfw[:, k], ref.rsfw[:, k], MARGIN_TOL)
    clear = np.all(np.abs(ref.rsfw) > MARGIN_TOL, axis=1)
    np.testing.assert_array_equal(ours.release_safe[clear], np.all(ref.rsfw > 0, axis=1)[clear])
    # every set is represented, so agreement is not trivial
    assert 0.05 < ours.sfw.mean() < 0.95
    assert ours.pinv.sum() > 50 and np.all(ours.rsfw.sum(axis=0) > 20)
    assert ours.releasable_count.max() >= 4


@pytest.mark.parametrize("which", ["craft_ref", "asym_ref"])
def test_margins_equal_the_lp_optimum(which: str, request) -> None:
    ref: Reference = request.getfixturevalue(which)
    ours = ref.ours
    scale = 1.0 + np.abs(ref.sfw)
    np.testing.assert_array_less(np.abs(ours.margin_sfw - ref.sfw) / scale, MARGIN_TOL)
    scale = 1.0 + np.abs(ref.rsfw)
    np.testing.assert_array_less(np.abs(ours.margin_rsfw - ref.rsfw) / scale, MARGIN_TOL)
    np.testing.assert_allclose(ours.margin_pinv, ref.pinv, atol=1e-7, rtol=1e-9)
    # the margin never exceeds half the narrowest bound interval
    assert np.all(ours.margin_sfw <= 0.5 * np.min(ref.robot.t_max - ref.robot.t_min) + 1e-9)


@pytest.mark.parametrize("which", ["craft_ref", "asym_ref"])
def test_min_tension_is_the_lp_partial_release(which: str, request) -> None:
    ref: Reference = request.getfixturevalue(which)
    robot, ours = ref.robot, ref.ours
    n, m = 300, robot.m
    W, w = ref.W[:n], ref.w[:n]
    low = ours.min_tension[:n]
    for k in range(m):
        # polygon with cable k in [0, t_max_k]: its margin says where min tau_k exists
        lo, hi, shrink = _released(robot, n, k, 0.0, robot.t_max[k])
        exists = _block_lp(W, w, lo, hi, shrink)
        clear_in = exists > MARGIN_TOL
        clear_out = exists < -MARGIN_TOL
        assert np.all(np.isfinite(low[clear_in, k]))
        assert np.all(np.isnan(low[clear_out, k]))
        objective = np.zeros((n, m))
        objective[:, k] = 1.0
        sel = np.nonzero(clear_in)[0]
        want = _block_lp(W[sel], w[sel], lo[sel], hi[sel], shrink[sel], objective[sel])
        np.testing.assert_allclose(low[sel, k], want, atol=1e-6)
        # equals 0 exactly inside RSFW_k
        inside = ours.rsfw[:n, k]
        assert np.all(low[inside, k] == 0.0)
        assert np.all(low[clear_in & ~inside, k] > 0.0)


CRAFT_T_MIN = [15.0, 3.0, 10.0, 0.0, 12.0, 0.0, 8.0, 2.0]
"""[N] Unequal lower bounds, some 0: min_tension outside the SFW takes the line test."""


def test_min_tension_and_rsfw_with_positive_t_min(craft: Robot) -> None:
    robot = craft.with_bounds(t_min=CRAFT_T_MIN, t_max=80.0)
    poses = Grid.default(robot, 0.3).poses()  # every point of a coarse grid
    n, m = poses.shape[0], robot.m
    W, w = _statics(robot, poses)
    ours = classify_poses(robot, poses)
    full = (np.tile(robot.t_min, (n, 1)), np.tile(robot.t_max, (n, 1)), np.ones((n, m)))
    sfw = _block_lp(W, w, *full)
    _agree(ours.sfw, sfw, MARGIN_TOL)
    outside = 0
    for k in range(m):
        rsfw = np.minimum(_block_lp(W, w, *_released(robot, n, k)), sfw)
        np.testing.assert_array_less(
            np.abs(ours.margin_rsfw[:, k] - rsfw), MARGIN_TOL * (1 + abs(rsfw))
        )
        lo, hi, shrink = _released(robot, n, k, 0.0, robot.t_max[k])
        exists = _block_lp(W, w, lo, hi, shrink)
        clear_in = exists > MARGIN_TOL
        assert np.all(np.isfinite(ours.min_tension[clear_in, k]))
        assert np.all(np.isnan(ours.min_tension[exists < -MARGIN_TOL, k]))
        sel = np.nonzero(clear_in)[0]
        objective = np.zeros((sel.size, m))
        objective[:, k] = 1.0
        want = _block_lp(W[sel], w[sel], lo[sel], hi[sel], shrink[sel], objective)
        np.testing.assert_allclose(ours.min_tension[sel, k], want, atol=1e-6)
        # partial releases of poses outside the SFW: the t_min > 0 branch
        outside += int(np.count_nonzero(clear_in & (sfw < -MARGIN_TOL)))
    assert outside >= 50


def test_min_tension_inside_the_sfw_with_a_nearly_zero_null_space_row() -> None:
    from cdpr_ws.feasibility import polygon_margins

    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(200):
        ang, rad = rng.uniform(0, np.pi, 8), rng.uniform(0.05, 1.0, 8)
        rad[6] = 10.0 ** rng.uniform(-12, -2)  # cable 7 barely moves with lam
        nb, _ = np.linalg.qr(np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))
        lo = rng.uniform(0, 5, 8) * (rng.random(8) < 0.5)
        lo[0] = 1.0  # some t_min > 0
        hi = lo + rng.uniform(5, 80, 8)
        tau_p = rng.uniform(-10, 60, 8)
        sfw, _, low = polygon_margins(tau_p[None], nb[None], lo, hi)
        if sfw[0] < 1e-6:
            continue
        # independent: min tau_7 over lam with the other cables in bounds, 0 <= tau_7
        a_lo, a_hi = lo.copy(), hi.copy()
        a_lo[6] = 0.0
        scale = np.linalg.norm(nb[6])
        res = linprog(
            nb[6] / scale,
            A_ub=np.vstack([nb, -nb]),
            b_ub=np.concatenate([a_hi - tau_p, tau_p - a_lo]),
            bounds=[(None, None)] * 2,
            method="highs",
        )
        assert res.status == 0
        assert np.isfinite(low[0, 6])
        assert low[0, 6] == pytest.approx(max(tau_p[6] + scale * res.fun, 0.0), abs=1e-6)
        checked += 1
    assert checked >= 10


def test_sfw_agrees_with_the_core_vertex_enumeration(craft_ref: Reference) -> None:
    ref = craft_ref
    robot = ref.robot
    dec = decompose(ref.W, ref.w)
    a, c = halfplanes(dec.tau_p, dec.N, robot.t_min, robot.t_max)
    found = min_norm_point(a, c).found
    clear = np.abs(ref.sfw) > MARGIN_TOL
    np.testing.assert_array_equal(ref.ours.sfw[clear], found[clear])


def test_lp_fallback_matches_the_closed_forms(asym: Robot) -> None:
    poses = _grid_sample(Grid.from_box((0.6, 4.6, 0.4, 4.0, 0.2, 2.6), 0.1), 40, seed=5)
    fast = classify_poses(asym, poses)
    slow = classify_poses(asym, poses, method="lp")
    assert slow.method == "lp" and slow.lp.all()
    np.testing.assert_allclose(fast.margin_sfw, slow.margin_sfw, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(fast.margin_rsfw, slow.margin_rsfw, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(fast.min_tension, slow.min_tension, atol=1e-6)  # NaN == NaN


def test_seven_cables_use_the_lp_and_agree_with_the_qp(craft: Robot) -> None:
    seven = Robot(
        name="craft7",
        a=craft.a[:7],
        b=craft.b[:7],
        mass=craft.mass,
        com=craft.com,
        t_min=0.0,
        t_max=80.0,
    )
    poses = _grid_sample(Grid.default(seven, 0.2), 20, seed=2)
    res = classify_poses(seven, poses, codegen=False)
    assert res.method == "lp"
    qp = solve_tensions(seven, poses, method="qp")
    clear = np.abs(res.margin_sfw) > 1e-4
    np.testing.assert_array_equal(res.sfw[clear], qp.found[clear])
    assert 0 < res.sfw.sum() < len(res)
    with pytest.raises(InputError):
        classify_poses(seven, poses, method="polygon", codegen=False)
    with pytest.raises(UnknownNameError):
        classify_poses(seven, poses, method="simplex", codegen=False)


# ------------------------------------------------------------------ invariants
def _permuted(robot: Robot, perm: list[int]) -> Robot:
    return Robot(
        name=f"{robot.name}-perm",
        a=robot.a[perm],
        b=robot.b[perm],
        mass=robot.mass,
        com=robot.com,
        t_min=robot.t_min[perm],
        t_max=robot.t_max[perm],
    )


@settings(max_examples=8, deadline=None)
@given(perm=st.permutations(list(range(8))), seed=st.integers(0, 2**16))
def test_renumbering_cables_permutes_the_release_results(perm: list[int], seed: int) -> None:

    robot = asymmetric_robot()
    poses = random_poses(robot, 60, seed, angle=0.1)
    base = classify_poses(robot, poses, codegen=False)
    other = classify_poses(_permuted(robot, perm), poses, codegen=False)
    np.testing.assert_allclose(other.margin_sfw, base.margin_sfw, atol=1e-8, rtol=1e-8)
    np.testing.assert_allclose(other.margin_rsfw, base.margin_rsfw[:, perm], atol=1e-8, rtol=1e-8)
    np.testing.assert_allclose(other.min_tension, base.min_tension[:, perm], atol=1e-8)


@settings(max_examples=10, deadline=None)
@given(
    t_max=st.floats(20.0, 200.0),
    seed=st.integers(0, 2**16),
)
def test_set_inclusions_and_monotonicity(craft: Robot, t_max: float, seed: int) -> None:

    poses = random_poses(craft, 200, seed, angle=0.15)
    res = classify_poses(craft.with_bounds(t_max=t_max), poses, codegen=False)
    assert np.all(res.sfw[res.pinv])  # pinv is inside the SFW
    for k in range(craft.m):  # t_min = 0: a released cable is a feasible one
        assert np.all(res.sfw[res.rsfw[:, k]])
    np.testing.assert_array_equal(res.release_safe, np.all(res.rsfw, axis=1))
    wider = classify_poses(craft.with_bounds(t_max=t_max * 1.2), poses, codegen=False)
    assert np.all(wider.sfw[res.sfw]) and np.all(wider.rsfw[res.rsfw])
    assert np.all(wider.margin_sfw >= res.margin_sfw - 1e-9)


# ------------------------------------------------------------------ the paper's sanity check
@pytest.fixture(scope="module")
def craft_ws(craft: Robot) -> WorkspaceResult:
    return compute_workspace(craft, Grid.default(craft, 0.1))


def test_rsfw1_is_about_half_of_the_sfw(craft_ws: WorkspaceResult) -> None:
    # paper section 6.1: "only half of the nominal SFW remains accessible"
    ratio = craft_ws.fraction("rsfw_1")
    assert 0.4 < ratio < 0.6, ratio
    assert craft_ws.volume("sfw") > 0


def test_workspace_masks_match_per_pose_classification(
    craft: Robot, craft_ws: WorkspaceResult
) -> None:
    g = craft_ws.grid
    idx = np.random.default_rng(0).choice(g.n_points, 500, replace=False)
    direct = classify_poses(craft, g.poses()[idx])
    flat = {k: v.reshape(-1) for k, v in craft_ws.masks.items()}
    np.testing.assert_array_equal(flat["sfw"][idx], direct.sfw)
    np.testing.assert_array_equal(flat["pinv"][idx], direct.pinv)
    for k in range(craft.m):
        np.testing.assert_array_equal(flat[f"rsfw_{k + 1}"][idx], direct.rsfw[:, k])
    np.testing.assert_array_equal(flat["release_safe"][idx], direct.release_safe)
    np.testing.assert_array_equal(craft_ws.releasable.reshape(-1)[idx], direct.releasable_count)
    np.testing.assert_allclose(
        craft_ws.min_tension.reshape(craft.m, -1)[:, idx].T, direct.min_tension, rtol=1e-6
    )
    np.testing.assert_allclose(
        craft_ws.margins["sfw"].reshape(-1)[idx], direct.margin_sfw, rtol=1e-6, atol=1e-5
    )
    pts = craft_ws.points("sfw")
    assert pts.shape == (craft_ws.count("sfw"), 3)
    assert np.all(classify_poses(craft, np.hstack([pts, np.zeros_like(pts)])).sfw)


def test_volumes_counts_fractions(craft_ws: WorkspaceResult) -> None:
    ws = craft_ws
    step3 = ws.grid.step**3
    assert ws.volume("sfw") == pytest.approx(ws.count("sfw") * step3)
    assert ws.count("sfw") == int(ws.mask("sfw").sum())
    assert ws.fraction("sfw") == 1.0
    assert ws.fraction("pinv") == ws.count("pinv") / ws.count("sfw")
    vols = ws.volumes()
    assert set(vols) == {"sfw", "pinv", "rsfw", "release_safe"}
    assert list(vols["rsfw"]) == [str(k) for k in range(1, 9)]
    hist = ws.releasable_histogram()
    assert hist.shape == (9,) and hist.sum() == ws.count("sfw")  # SFW points only
    assert hist[8] == ws.count("release_safe")
    with pytest.raises(UnknownNameError):
        ws.mask("rsfw_9")


def test_workers_and_kinds_do_not_change_results(craft: Robot) -> None:
    grid = Grid.default(craft, 0.15)
    one = compute_workspace(craft, grid, workers=1)
    two = compute_workspace(craft, grid, workers=2)
    part = compute_workspace(craft, grid, kinds=["sfw", "rsfw_2"], margins=False, workers=2)
    for k in one.kinds:
        np.testing.assert_array_equal(one.mask(k), two.mask(k))
    assert part.kinds == ("sfw", "rsfw_2")
    np.testing.assert_array_equal(part.mask("rsfw_2"), one.mask("rsfw_2"))
    assert part.releasable is None and part.min_tension is None and not part.margins
    with pytest.raises(InputError):
        part.releasable_histogram()
    with pytest.raises(InputError):
        compute_workspace(craft, grid, tol=-1.0)
    with pytest.raises(InputError):
        compute_workspace(craft, grid, workers=0)
    lp = compute_workspace(craft, Grid.from_box([1.5, 2.0, 1.8, 2.2, 0.4, 2.0], 0.3), method="lp")
    fast = compute_workspace(craft, lp.grid)
    assert lp.method == "lp" and lp.lp_points == lp.grid.n_points
    for k in fast.kinds:
        np.testing.assert_array_equal(lp.mask(k), fast.mask(k))


def test_progress_callback_and_cancel(craft: Robot) -> None:
    grid = Grid.default(craft, 0.1)
    seen: list[float] = []
    compute_workspace(craft, grid, kinds="sfw", progress=seen.append, margins=False)
    assert seen[0] == 0.0 and seen[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(seen)) and len(seen) > 3

    class Stop(Exception):
        pass

    def cancel(fraction: float) -> None:
        if fraction > 0:
            raise Stop

    with pytest.raises(Stop):
        compute_workspace(craft, grid, progress=cancel, workers=2)


def _seven(craft: Robot) -> Robot:
    return Robot(
        name="craft7",
        a=craft.a[:7],
        b=craft.b[:7],
        mass=craft.mass,
        com=craft.com,
        t_min=0.0,
        t_max=80.0,
    )


class _CountingLP:
    """Wraps feasibility._linprog, counting the calls (thread-safe enough: GIL)."""

    def __init__(self, monkeypatch) -> None:
        from cdpr_ws import feasibility

        self.calls = 0
        self._real = feasibility._linprog
        monkeypatch.setattr(feasibility, "_linprog", self)

    def __call__(self, *args):
        self.calls += 1
        return self._real(*args)


def test_lp_path_solves_only_the_requested_kinds(craft: Robot, monkeypatch) -> None:
    seven = _seven(craft)
    grid = Grid.from_box([1.5, 2.0, 1.8, 2.2, 0.4, 2.0], 0.3)
    n = grid.n_points
    lp = _CountingLP(monkeypatch)
    sfw = compute_workspace(seven, grid, kinds="sfw", workers=1, codegen=False)
    assert sfw.method == "lp" and lp.calls == n  # one LP per point, not 1 + m
    lp.calls = 0
    one = compute_workspace(seven, grid, kinds="rsfw_3", workers=1, codegen=False)
    assert lp.calls == 2 * n  # the released LP, and the SFW's that RSFW_3 lies in
    lp.calls = 0
    full = compute_workspace(seven, grid, kinds="all", release_map=False, workers=1, codegen=False)
    assert lp.calls == 8 * n  # the SFW LP and one per released cable
    np.testing.assert_array_equal(sfw.mask("sfw"), full.mask("sfw"))
    np.testing.assert_array_equal(one.mask("rsfw_3"), full.mask("rsfw_3"))
    np.testing.assert_array_equal(one.margin("rsfw_3"), full.margin("rsfw_3"))
    assert 0 < full.count("sfw") < n


def test_lp_cancel_event_stops_within_one_lp(craft: Robot, monkeypatch) -> None:
    import threading

    from cdpr_ws.errors import Cancelled
    from cdpr_ws.feasibility import lp_margins

    seven = _seven(craft)
    poses = _grid_sample(Grid.default(seven, 0.2), 10, seed=3)
    W, w = _statics(seven, poses)
    event = threading.Event()
    lp = _CountingLP(monkeypatch)
    real = lp._real

    def stop_after_five(*args):
        if lp.calls == 5:
            event.set()
        return real(*args)

    lp._real = stop_after_five
    with pytest.raises(Cancelled):
        lp_margins(W, w, seven.t_min, seven.t_max, cancel=event)
    assert lp.calls == 5


def test_lp_run_stops_promptly_when_the_progress_callback_raises(craft: Robot, monkeypatch) -> None:
    import threading

    from cdpr_ws import workspace

    seven = _seven(craft)
    grid = Grid.default(seven, 0.25)
    monkeypatch.setattr(workspace, "LP_POSES_PER_CHUNK", 16)
    lp = _CountingLP(monkeypatch)
    at_cancel: list[int] = []

    class Stop(Exception):
        pass

    def cancel(fraction: float) -> None:
        if fraction > 0:
            at_cancel.append(lp.calls)
            raise Stop

    with pytest.raises(Stop):
        compute_workspace(seven, grid, kinds="all", progress=cancel, workers=2, codegen=False)
    for t in threading.enumerate():
        if t.name.startswith("cdpr-ws_"):  # the pool's workers (thread_name_prefix)
            t.join(timeout=60)
            assert not t.is_alive()
    # the other worker stops before its next LP: far fewer than the rest of its chunk
    # (16 points x 8 LPs) and than the whole grid
    assert lp.calls - at_cancel[0] < 2 * 8
    assert lp.calls < grid.n_points


# ------------------------------------------------------------------ meshes
def _blob_result(mask: np.ndarray, step: float, origin) -> WorkspaceResult:
    grid = Grid(origin, np.asarray(origin) + step * (np.array(mask.shape) - 1), step)
    return WorkspaceResult(
        grid=grid,
        robot_name="blob",
        robot_digest="0",
        m=8,
        t_min=np.zeros(8),
        t_max=np.ones(8),
        kinds=("sfw",),
        masks={"sfw": mask},
        margins={},
        releasable=None,
        min_tension=None,
    )


def test_mesh_is_closed_in_world_coordinates_with_the_set_volume() -> None:
    step, origin = 0.05, (1.0, -2.0, 0.5)
    grid_idx = np.indices((40, 40, 40)).transpose(1, 2, 3, 0)
    centre = np.array([20.0, 18.0, 21.0])
    mask = np.linalg.norm(grid_idx - centre, axis=-1) <= 14.0
    res = _blob_result(mask, step, origin)
    mesh = res.mesh("sfw")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(res.volume("sfw"), rel=0.03)
    np.testing.assert_allclose(mesh.centroid, np.asarray(origin) + step * centre, atol=step / 4)
    lo, hi = mesh.bounds
    assert np.all(lo >= res.grid.box_min - step) and np.all(hi <= res.grid.box_max + step)
    # a set touching the box faces is closed there too
    full = _blob_result(np.ones((6, 5, 4), dtype=bool), step, origin)
    assert full.mesh("sfw").is_watertight
    empty = _blob_result(np.zeros((4, 4, 4), dtype=bool), step, origin)
    assert len(empty.mesh("sfw").faces) == 0


def test_signed_volume_of_a_box_is_its_volume_with_the_winding_sign() -> None:
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    box.apply_translation((5.0, -7.0, 11.0))  # the sum over faces is translation-invariant
    assert workspace_module._signed_volume(box.vertices, box.faces) == pytest.approx(6.0)
    box.invert()
    assert workspace_module._signed_volume(box.vertices, box.faces) == pytest.approx(-6.0)


def test_craft_sfw_mesh_volume(craft_ws: WorkspaceResult) -> None:
    mesh = craft_ws.mesh("sfw")
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(craft_ws.volume("sfw"), rel=0.1)


# ------------------------------------------------------------------ files
def test_save_and_load_roundtrip(craft_ws: WorkspaceResult, tmp_path) -> None:
    files = craft_ws.save(tmp_path / "ws")
    folder = tmp_path / "ws"
    names = sorted(p.name for p in folder.iterdir())
    assert not [n for n in names if n.endswith(".tmp")]
    assert "workspace.npz" in names and "summary.json" in names and "mesh_sfw.stl" in names
    assert "mesh_release_safe.stl" not in names or craft_ws.count("release_safe") > 0
    assert set(files) >= {"npz", "summary", "mesh_sfw"}
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["poses"] == craft_ws.grid.n_points
    assert summary["volumes"]["rsfw"]["1"] == pytest.approx(craft_ws.volume("rsfw_1"))
    back = load_workspace(folder)
    assert back.kinds == craft_ws.kinds and back.grid.shape == craft_ws.grid.shape
    for k in craft_ws.kinds:
        np.testing.assert_array_equal(back.mask(k), craft_ws.mask(k))
        np.testing.assert_array_equal(back.margin(k), craft_ws.margin(k))
    np.testing.assert_array_equal(back.min_tension, craft_ws.min_tension)
    np.testing.assert_array_equal(back.releasable, craft_ws.releasable)
    assert back.summary()["counts"] == craft_ws.summary()["counts"]
    import trimesh

    stl = trimesh.load(folder / "mesh_sfw.stl")
    assert stl.volume == pytest.approx(craft_ws.mesh("sfw").volume, rel=1e-4)


def test_saved_npz_stores_margins_and_deflates_the_rest(craft_ws, tmp_path) -> None:
    import zipfile

    craft_ws.save(tmp_path, meshes=False)
    with zipfile.ZipFile(tmp_path / "workspace.npz") as zf:
        info = {i.filename: i for i in zf.infolist()}
    assert {f"margin_{k}.npy" for k in craft_ws.kinds} <= set(info)
    for name, i in info.items():
        want = zipfile.ZIP_STORED if name.startswith("margin_") else zipfile.ZIP_DEFLATED
        assert i.compress_type == want, name
    # a mask of 44,548 points is 44 kB raw; deflated, the blocky sets take far less
    assert info["mask_sfw.npy"].compress_size < info["mask_sfw.npy"].file_size / 10
    assert info["min_tension.npy"].compress_size < info["min_tension.npy"].file_size / 2


@pytest.fixture()
def saved(tmp_path):
    res = _blob_result(np.ones((3, 3, 3), dtype=bool), 0.1, (0, 0, 0))
    res.save(tmp_path, meshes=False)
    return tmp_path


def _rewrite_npz(folder, **changes) -> None:
    with np.load(folder / "workspace.npz") as z:
        data = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            del data[k]
        else:
            data[k] = v
    np.savez(folder / "workspace.npz", **data)


@pytest.mark.parametrize(
    "changes",
    [
        {"mask_sfw": None},
        {"mask_sfw": np.ones((2, 3, 3), dtype=bool)},
        {"mask_sfw": np.ones((3, 3, 3), dtype=float)},
        {"version": np.array(99)},
        {"format": np.array("something else")},
        {"step": np.array(0.2)},
        {"kinds": np.array(["sfw", "volume"])},
        {"run_id": np.array("other")},
        {"box_min": np.array([0.0, 0.0])},
        {"m": np.array(10**8)},  # must not expand 10^8 kind names
        {"m": np.array(0)},
        {"t_min": np.zeros((2, 4))},
        {"kinds": np.array("sfw")},  # 0-d
    ],
)
def test_malformed_npz_raises_data_file_error(saved, changes) -> None:
    _rewrite_npz(saved, **changes)
    with pytest.raises(DataFileError, match=r"workspace\.npz|summary\.json"):
        load_workspace(saved)


def test_corrupt_or_missing_files_raise_data_file_error(saved, tmp_path) -> None:
    load_workspace(saved)  # intact
    raw = (saved / "workspace.npz").read_bytes()
    (saved / "workspace.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DataFileError, match=r"workspace\.npz"):
        load_workspace(saved)
    (saved / "workspace.npz").write_bytes(raw)
    (saved / "summary.json").write_text("{not json")
    with pytest.raises(DataFileError, match=r"summary\.json"):
        load_workspace(saved)
    with pytest.raises(DataFileError, match="missing"):
        load_workspace(tmp_path / "nowhere")


def test_a_garbage_or_pickled_npz_is_refused_without_numpys_pickle_hint(saved) -> None:
    """Issue 25: a garbage workspace.npz passed on numpy's hint to load it with
    allow_pickle; it must say what the file is instead, and never suggest unpickling."""
    import zipfile

    npz = saved / "workspace.npz"
    npz.write_bytes(b"garbage" * 100)
    with pytest.raises(DataFileError, match=r"workspace\.npz: not an npz archive") as err:
        load_workspace(saved)
    assert "allow_pickle" not in str(err.value) and "pickle.load" not in str(err.value)
    buf = saved / "obj.npy"
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(npz, "w") as z:
        z.write(buf, "sfw.npy")
    with pytest.raises(DataFileError, match="holds an object") as err:
        load_workspace(saved)
    assert "allow_pickle" not in str(err.value)


def test_interrupted_save_leaves_previous_files_intact(saved, monkeypatch) -> None:
    before = {p.name: p.read_bytes() for p in saved.iterdir()}
    res = _blob_result(np.zeros((3, 3, 3), dtype=bool), 0.1, (0, 0, 0))

    def boom(*args, **kwargs):
        args[0].write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(workspace_module, "_write_npz", boom)
    with pytest.raises(KeyboardInterrupt):
        res.save(saved)
    after = {p.name: p.read_bytes() for p in saved.iterdir()}
    assert after == before
    load_workspace(saved)


def _two_kind_result(mask: np.ndarray) -> WorkspaceResult:
    res = _blob_result(mask, 0.1, (0, 0, 0))
    return WorkspaceResult(
        grid=res.grid,
        robot_name="blob",
        robot_digest="0",
        m=8,
        t_min=np.zeros(8),
        t_max=np.ones(8),
        kinds=("sfw", "pinv"),
        masks={"sfw": mask, "pinv": mask.copy()},
        margins={},
        releasable=None,
        min_tension=None,
        run_id="second",
    )


def test_interrupt_while_writing_meshes_keeps_the_previous_result(tmp_path, monkeypatch) -> None:
    mask = np.zeros((5, 5, 5), dtype=bool)
    mask[1:4, 1:4, 1:4] = True
    first = _two_kind_result(mask)
    object.__setattr__(first, "run_id", "first")
    first.save(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert {"mesh_sfw.stl", "mesh_pinv.stl"} <= set(before)
    second = _two_kind_result(~mask)
    real_mesh = WorkspaceResult.mesh
    made: list[str] = []

    def mesh_then_interrupt(self, kind):
        if made:  # the npz and the first mesh are written: interrupt before the second
            raise KeyboardInterrupt
        made.append(kind)
        return real_mesh(self, kind)

    monkeypatch.setattr(WorkspaceResult, "mesh", mesh_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        second.save(tmp_path)
    assert made == ["sfw"]
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # no temporary file left, nothing replaced
    assert load_workspace(tmp_path).run_id == "first"


def test_save_removes_the_meshes_of_an_earlier_run(tmp_path) -> None:
    mask = np.zeros((5, 5, 5), dtype=bool)
    mask[1:4, 1:4, 1:4] = True
    _two_kind_result(mask).save(tmp_path)
    assert (tmp_path / "mesh_pinv.stl").is_file()
    only_sfw = _blob_result(mask, 0.1, (0, 0, 0))
    only_sfw.save(tmp_path)
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"workspace.npz", "summary.json", "mesh_sfw.stl"}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["files"]["meshes"] == {"sfw": "mesh_sfw.stl"}
    only_sfw.save(tmp_path, meshes=False)
    assert {p.name for p in tmp_path.iterdir()} == {"workspace.npz", "summary.json"}
    assert load_workspace(tmp_path).kinds == ("sfw",)
