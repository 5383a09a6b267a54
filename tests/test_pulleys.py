"""Swivelling pulleys at the exit points (docs/workspace.md#pulleys).

The geometry is checked against an independent numpy construction (the two tangents
from the anchor to the pulley's circle, the one the cable leaves along chosen by the
direction of travel), W against central finite differences of the cable lengths, the
small-radius limit against the point model, and a robot without pulleys against the
numbers the model gave before pulleys existed (``tests/data/point_model_reference.npz``,
written by the model of the commit before this feature; see test_no_pulleys_unchanged).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from cdpr_ws.errors import InputError, RobotFileError
from cdpr_ws.feasibility import classify_poses
from cdpr_ws.model import Model, get_model, get_parametric_model
from cdpr_ws.robot import Robot, load_robot, robot_from_dict, robot_from_toml

from .conftest import asymmetric_robot, random_poses

DATA = Path(__file__).parent / "data"


# --------------------------------------------------------------- independent numpy
def _rot(rpy: np.ndarray) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (docs/conventions.md), one pose."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _rpy(rot: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_rot` (|pitch| < pi / 2)."""
    return np.array(
        [
            np.arctan2(rot[2, 1], rot[2, 2]),
            -np.arcsin(rot[2, 0]),
            np.arctan2(rot[1, 0], rot[0, 0]),
        ]
    )


def _expm(phi: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(phi)
    k = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if th < 1e-15:
        return np.eye(3) + k
    return np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th**2 * (k @ k)


def numpy_pulley(a, axis, radius, anchor):
    """One cable over a swivelling pulley, built from tangents (not the model's formula).

    In the pulley's plane, coordinates (x, y) along e (from the axis towards B) and k
    (the direction the cable runs into the pulley, -axis): A = (0, 0), the centre
    M = (r, 0). The two tangent points from B sit at position angles alpha +- acos(r/D)
    around M; the cable runs clockwise (from A, angle pi, towards decreasing angles)
    and leaves at the one whose clockwise tangent points at B. Returns (C, length, u).
    """
    k = -np.asarray(axis, float) / np.linalg.norm(axis)
    d0 = np.asarray(anchor, float) - a
    y = float(d0 @ k)
    perp = d0 - y * k
    x = float(np.linalg.norm(perp))
    e = perp / x
    centre = np.array([radius, 0.0])
    bp = np.array([x, y])
    dist = float(np.linalg.norm(bp - centre))
    alpha = np.arctan2(y, x - radius)
    gap = np.arccos(radius / dist)
    best = None
    for theta in (alpha + gap, alpha - gap):
        t2 = centre + radius * np.array([np.cos(theta), np.sin(theta)])
        leave = np.array([np.sin(theta), -np.cos(theta)])  # clockwise tangent
        if (bp - t2) @ leave > 0:
            best = (theta, t2)
    assert best is not None
    theta, t2 = best
    beta = (np.pi - theta) % (2 * np.pi)
    free = float(np.linalg.norm(bp - t2))
    c = a + t2[0] * e + t2[1] * k
    return c, radius * beta + free, (c - anchor) / free


def numpy_cables(robot: Robot, pose: np.ndarray):
    """(lengths (m,), C (m, 3), W (6, m)) of ``robot`` at one pose, with numpy."""
    rot = _rot(pose[3:])
    rb = robot.b @ rot.T
    anchors = pose[:3] + rb
    lengths, exits, units = [], [], []
    for i in range(robot.m):
        if robot.pulleys is not None and robot.pulleys.radius[i] > 0:
            c, length, u = numpy_pulley(
                robot.a[i], robot.pulleys.axis[i], robot.pulleys.radius[i], anchors[i]
            )
        else:
            c = robot.a[i]
            length = float(np.linalg.norm(c - anchors[i]))
            u = (c - anchors[i]) / length
        lengths.append(length)
        exits.append(c)
        units.append(u)
    u = np.array(units)
    return np.array(lengths), np.array(exits), np.vstack([u.T, np.cross(rb, u).T])


# ------------------------------------------------------------------------ robots
def with_pulleys(robot: Robot, radius=0.03, axes=None, name=None) -> Robot:
    """``robot`` with a pulley table (a global radius, optional per-cable axes)."""
    table = robot.to_dict()
    table["name"] = name or f"{robot.name}_pulleys"
    table["pulley"] = {"radius": radius}
    if axes is not None:
        for row, ax in zip(table["cables"], axes, strict=True):
            row["pulley_axis"] = list(ax)
    return robot_from_dict(table, source="test")


@pytest.fixture(scope="module")
def craft_p() -> Robot:
    return with_pulleys(load_robot("craft"))


def _mixed() -> Robot:
    """The asymmetric robot with tilted axes of unequal length, 4 radii, one cable bare."""
    table = asymmetric_robot().to_dict()
    table["name"] = "asym8_pulleys"
    axes = [
        [0.0, 0.0, -2.0],
        [0.3, 0.0, -1.0],
        [0.0, 0.2, 1.0],  # the winch above: the cable comes down into the pulley
        [-0.1, -0.1, -1.0],
        [1.0, 0.0, 0.0],  # horizontal swivel axis
        [0.0, 0.0, -1.0],
        [0.0, -0.4, -1.0],
        None,
    ]
    radii = [0.03, 0.05, 0.04, 0.08, 0.03, 0.06, 0.02, 0.0]
    for row, ax, r in zip(table["cables"], axes, radii, strict=True):
        row["pulley_radius"] = r
        if ax is not None:
            row["pulley_axis"] = ax
    return robot_from_dict(table, source="test")


@pytest.fixture(scope="module")
def mixed() -> Robot:
    return _mixed()


POSES_CRAFT = random_poses(load_robot("craft"), 12, seed=221, angle=0.3)
POSES_ASYM = random_poses(asymmetric_robot(), 12, seed=222, angle=0.3)


# ---------------------------------------------------------------- no pulleys: as before
def _same(value: np.ndarray, ref: np.ndarray, key: str) -> None:
    np.testing.assert_allclose(value, ref, rtol=1e-13, atol=1e-13, err_msg=key)


def test_no_pulleys_unchanged(craft, asym):
    """A robot without pulleys gives the numbers it gave before pulleys existed: the
    reference file holds W, w_g, the lengths, u and the TDA outputs of the interpreted
    model of the previous commit (and the robots' digests, the compiled-code cache keys),
    at fixed poses. Bit-identical on the machine that wrote it; compared to 1e-13
    relative so that another compiler or CPU (contractions, libm) does not fail it, while
    any change of the formulas (a 1e-9 pulley term) still does."""
    ref = np.load(DATA / "point_model_reference.npz")
    for robot, poses in ((craft, POSES_CRAFT), (asym, POSES_ASYM)):
        assert robot.pulleys is None
        assert robot.digest() == str(ref[f"{robot.name}_digest"])
        np.testing.assert_array_equal(poses, ref[f"{robot.name}_poses"])
        model = Model(robot)
        s = model.statics(poses)
        for key, value in (("W", s.W), ("w_g", s.w_g), ("lengths", s.lengths), ("u", s.u)):
            _same(value, ref[f"{robot.name}_{key}"], key)
        _, _, tau_p, nb, err = model.tda(poses)
        for key, value in (("tda_tau_p", tau_p), ("tda_N", nb)):
            _same(value, ref[f"{robot.name}_{key}"], key)
        # err is a rounding residual (~1e-15): only its scale can be compared
        assert np.all(np.abs(err) < 1e-9) and np.all(np.abs(ref[f"{robot.name}_tda_err"]) < 1e-9)
        _same(model.wrench_jacobian(poses), ref[f"{robot.name}_dW"], "dW")
        # and the file text: no pulley key appears
        assert "pulley" not in robot.to_toml()


def test_zero_radii_are_no_pulleys(craft):
    table = craft.to_dict()
    table["cables"][0]["pulley_radius"] = 0.0
    robot = robot_from_dict(table)
    assert robot.pulleys is None
    assert robot.digest() == craft.digest()


# ------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("which", ["craft", "mixed"])
def test_lengths_and_exit_points_match_numpy(which, craft_p, mixed):
    robot, poses = (craft_p, POSES_CRAFT) if which == "craft" else (mixed, POSES_ASYM)
    model = Model(robot)
    s = model.statics(poses)
    c, free = model.exit_points(poses)
    for n, pose in enumerate(poses):
        lengths, exits, W = numpy_cables(robot, pose)
        np.testing.assert_allclose(s.lengths[n], lengths, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c[n], exits, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.W[n], W, rtol=0, atol=1e-11)
        anchors = pose[:3] + robot.b @ _rot(pose[3:]).T
        np.testing.assert_allclose(free[n], np.linalg.norm(exits - anchors, axis=1), atol=1e-12)
    # pulleys lengthen every cable (the arc is longer than the chord it replaces)
    point = Model(load_robot("craft") if which == "craft" else asymmetric_robot())
    longer = s.lengths - point.cable_lengths(poses)
    active = robot.pulleys.active
    assert np.all(longer[:, active] > 0)
    np.testing.assert_array_equal(longer[:, ~active], 0.0)


@pytest.mark.parametrize("which", ["craft", "mixed"])
def test_tangent_point_on_the_circle_and_segment_tangent(which, craft_p, mixed):
    robot, poses = (craft_p, POSES_CRAFT) if which == "craft" else (mixed, POSES_ASYM)
    model = Model(robot)
    c, _ = model.exit_points(poses)
    pul = robot.pulleys
    for n, pose in enumerate(poses):
        anchors = pose[:3] + robot.b @ _rot(pose[3:]).T
        for i in np.nonzero(pul.active)[0]:
            k = -pul.axis[i]
            d0 = anchors[i] - robot.a[i]
            e = d0 - (d0 @ k) * k
            e /= np.linalg.norm(e)
            centre = robot.a[i] + pul.radius[i] * e
            radial = c[n, i] - centre
            free = anchors[i] - c[n, i]
            assert np.linalg.norm(radial) == pytest.approx(pul.radius[i], abs=1e-12)
            assert radial @ free / np.linalg.norm(free) == pytest.approx(0.0, abs=1e-12)
            # C lies in the pulley's plane: the plane of the axis and B
            assert np.cross(k, e) @ radial == pytest.approx(0.0, abs=1e-12)


def test_numpy_reference_is_not_trivial():
    """The numpy construction itself: a cable that comes up a vertical post and runs
    horizontally to an anchor at the pulley's top height wraps a quarter turn."""
    a = np.zeros(3)
    r = 0.05
    c, length, u = numpy_pulley(a, [0, 0, -1], r, np.array([2.0, 0.0, r]))
    np.testing.assert_allclose(c, [r, 0, r], atol=1e-15)
    assert length == pytest.approx(r * np.pi / 2 + 2.0 - r)
    np.testing.assert_allclose(u, [-1, 0, 0], atol=1e-15)


def test_anchor_on_the_swivel_axis_is_finite(craft_p):
    """Where B lies on the swivel axis the swivel angle is undefined: the model takes the
    reference direction, and stays finite."""
    robot = craft_p
    pose = np.zeros(6)
    pose[:3] = robot.a[0] - robot.b[0] - [0.0, 0.0, 1.0]
    s = Model(robot).statics(pose)
    assert np.all(np.isfinite(s.W)) and np.all(np.isfinite(s.lengths))
    assert np.linalg.norm(s.u[0, 0]) == pytest.approx(1.0)


# -------------------------------------------------------------- W = -dL/dx (hypothesis)
_MIXED = _mixed()
_MIXED_MODEL = Model(_MIXED)


@settings(max_examples=25)
@given(
    frac=st.tuples(*[st.floats(0.15, 0.85)] * 3),
    rpy=st.tuples(*[st.floats(-0.35, 0.35)] * 3),
)
def test_wrench_matrix_is_minus_the_length_gradient(frac, rpy):
    robot, model = _MIXED, _MIXED_MODEL
    lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
    hi = hi.copy()
    hi[2] = robot.a[:, 2].min()
    lo = lo.copy()
    lo[2] = 0.2
    pose = np.concatenate([lo + np.array(frac) * (hi - lo), rpy])
    W = model.wrench_matrix(pose)[0]
    h = 1e-6
    rot = _rot(pose[3:])
    shifted = []
    for j in range(3):
        for sign in (1, -1):
            q = pose.copy()
            q[j] += sign * h
            shifted.append(q)
    for j in range(3):  # small rotations about the base axes: R -> exp(phi) R
        for sign in (1, -1):
            phi = np.zeros(3)
            phi[j] = sign * h
            shifted.append(np.concatenate([pose[:3], _rpy(_expm(phi) @ rot)]))
    lengths = model.cable_lengths(np.array(shifted))
    grad = (lengths[0::2] - lengths[1::2]) / (2 * h)  # (6, m): d L / d (p, phi)
    np.testing.assert_allclose(W, -grad, rtol=0, atol=2e-8)


# --------------------------------------------------------------------- the r -> 0 limit
def test_small_radius_recovers_the_point_model(craft):
    point = Model(craft).statics(POSES_CRAFT)
    errors = []
    for r in (1e-2, 1e-3, 1e-4):
        s = Model(with_pulleys(craft, r, name=f"craft_r{r:g}")).statics(POSES_CRAFT)
        errors.append((np.abs(s.W - point.W).max(), np.abs(s.lengths - point.lengths).max(), r))
    for w_err, l_err, r in errors:
        # the arc adds at most r * 2 pi and the exit point moves by at most 2 r
        assert l_err <= (2 * np.pi + 2) * r and w_err <= 10 * r
    # and the error shrinks with r, linearly
    assert errors[2][0] < errors[0][0] / 50 and errors[2][1] < errors[0][1] / 50


# ----------------------------------------------------------- every consumer: an LP check
def test_classification_uses_the_pulley_wrench_matrix(mixed):
    """The SFW of the pulley robot against an LP on the numpy W: a consumer of the model
    (feasibility) sees the pulleys with no special case."""
    robot = mixed
    poses = random_poses(robot, 40, seed=223, angle=0.1)
    res = classify_poses(robot, poses, codegen=False, release_map=False)
    w_g = get_model(robot).gravity_wrench(poses)
    checked = 0
    for n, pose in enumerate(poses):
        if abs(res.margin_sfw[n]) < 1e-6:  # on the boundary: either answer is right
            continue
        _, _, W = numpy_cables(robot, pose)
        lp = linprog(
            np.zeros(robot.m),
            A_eq=W,
            b_eq=-w_g[n],
            bounds=list(zip(robot.t_min, robot.t_max, strict=True)),
            method="highs",
        )
        assert bool(res.sfw[n]) == (lp.status == 0), n
        checked += 1
    assert checked >= 35
    assert 0 < res.sfw.sum() < len(poses)  # both answers occur


def test_parametric_pulley_family_matches_each_robot(craft_p, mixed):
    """One pulley family (radii and pulley frames as inputs) serves robots with different
    pulleys, a cable without one included (its radius 0 in the family's formula)."""
    family = get_parametric_model(8, codegen=False, pulleys=True)
    for robot, poses in ((craft_p, POSES_CRAFT), (mixed, POSES_ASYM)):
        bound, own = family.bind(robot), Model(robot)
        a, b = bound.statics(poses), own.statics(poses)
        np.testing.assert_allclose(a.W, b.W, rtol=0, atol=1e-13)
        np.testing.assert_allclose(a.lengths, b.lengths, rtol=0, atol=1e-13)
        np.testing.assert_allclose(bound.tda(poses)[2], own.tda(poses)[2], atol=1e-9)
    with pytest.raises(InputError, match="pulley family"):
        get_parametric_model(8, codegen=False).bind(craft_p)
    with pytest.raises(InputError, match="no pulleys"):
        family.bind(load_robot("craft"))


# -------------------------------------------------------------------- the robot file
def test_round_trip_keeps_the_pulleys(mixed):
    back = robot_from_toml(mixed.to_toml())
    np.testing.assert_array_equal(back.pulleys.radius, mixed.pulleys.radius)
    np.testing.assert_array_equal(back.pulleys.axis, mixed.pulleys.axis)
    assert back.digest() == mixed.digest()
    assert back.digest() != asymmetric_robot().digest()
    assert abs(float(np.linalg.norm(mixed.pulleys.axis[0])) - 1.0) < 1e-15


def _table(craft, **changes):
    table = craft.to_dict()
    for key, value in changes.items():
        if key == "pulley":
            table["pulley"] = value
        else:
            i, name = key.split("__")
            table["cables"][int(i[1:])][name] = value
    return table


@pytest.mark.parametrize(
    ("changes", "field", "text"),
    [
        ({"c2__pulley_radius": -0.01}, "cables[3].pulley_radius", ">= 0"),
        ({"c0__pulley_radius": "0.03"}, "cables[1].pulley_radius", "number"),
        ({"pulley": {"radius": -0.03}}, "pulley.radius", "> 0"),
        ({"pulley": {"radius": 0.0}}, "pulley.radius", "> 0"),
        ({"pulley": {"radius": 0.03, "axis": [0, 0, 0]}}, "pulley.axis", "nonzero"),
        ({"pulley": {"radius": 0.03, "axis": [0, "0", -1]}}, "pulley.axis", "string"),
        ({"pulley": {"radius": 0.03, "axes": [0, 0, -1]}}, "pulley.axes", "unknown key"),
        (
            {"c1__pulley_radius": 0.03, "c1__pulley_axis": [0.0, 0.0, 0.0]},
            "cables[2].pulley_axis",
            "nonzero",
        ),
        (
            {"c1__pulley_radius": 0.03, "c1__pulley_axis": [0.0, 1.0]},
            "cables[2].pulley_axis",
            "shape",
        ),
        ({"c4__pulley_axis": [0.0, 0.0, -1.0]}, "cables[5].pulley_axis", "without a pulley"),
        ({"c6__pulley_radius": 2.5}, "cables[7].pulley_radius", "cannot reach"),
    ],
)
def test_bad_pulleys_are_rejected(craft, changes, field, text):
    with pytest.raises(RobotFileError, match=text) as info:
        robot_from_dict(_table(craft, **changes), source="bad.toml")
    message = str(info.value)
    assert f"'{field}'" in message and "bad.toml" in message


def test_pulleys_object_validation():
    from cdpr_ws.robot import Pulleys

    with pytest.raises(RobotFileError, match=">= 0"):
        Pulleys(radius=[0.03, -0.01], axis=[[0, 0, -1], [0, 0, -1]])
    with pytest.raises(RobotFileError, match="nonzero"):
        Pulleys(radius=[0.03, 0.01], axis=[[0, 0, -1], [0, 0, 0]])
    p = Pulleys(radius=[0.03, 0.0], axis=[[0, 0, -3], [1, 1, 0]])
    np.testing.assert_allclose(p.axis[0], [0, 0, -1])
    np.testing.assert_array_equal(p.active, [True, False])


# ------------------------------------------------------------------------ the plant
def test_plant_pulls_along_the_pulley_model(craft_p):
    """The simulator's plant (its own cable model) sees the pulleys too: its tensions
    are ES times the strain of the model's total length (arc included), and the net
    wrench on the platform is W T + w_g with the pulley model's W."""
    from cdpr_ws.drive import home_pose
    from cdpr_ws.sim import Plant, PlantConfig

    robot = craft_p
    plant = Plant(robot, config=PlantConfig(codegen=False, cable_damping=0.0))
    pose = home_pose(robot) + np.array([0.005, -0.004, 0.003, 0.004, -0.003, 0.005])
    q = np.full(robot.m, 0.3)  # wound in from the zero pose (home): every cable taut
    T, _, _, wrench, _, _ = plant.sense(plant.state(pose, q))
    model = Model(robot)
    s = model.statics(pose)
    winch = plant.winch
    l0 = winch.length_zero - winch.drum_radius * q
    expected = plant.es_cables * (s.lengths[0] + winch.drum_to_exit - l0) / l0
    assert np.all(expected > 1.0)
    np.testing.assert_allclose(T, expected, rtol=1e-10)
    np.testing.assert_allclose(wrench, s.W[0] @ T + s.w_g[0], rtol=0, atol=1e-9 * T.max())
    # and the point-model plant does not pull along it: the check can fail
    bare = Model(load_robot("craft")).statics(pose)
    assert np.abs(bare.W[0] @ T + bare.w_g[0] - wrench).max() > 1e-3
    # the contact geometry starts where the cable leaves the pulley
    c, arcs = plant.exit_points(plant.state(pose, q))
    np.testing.assert_allclose(c, model.exit_points(pose)[0][0], atol=1e-12)
    np.testing.assert_allclose(arcs, s.lengths[0] - model.exit_points(pose)[1][0], atol=1e-12)


# ----------------------------------------------------------- straight-segment consumers
def test_interference_and_contact_ranges_start_at_the_tangent_points(craft_p):
    """The interference kinds and the collision contact ranges test the free segments
    C_i B_i: against numpy from the independent geometry (exact segment distances)."""
    from cdpr_ws.collision import contact_ranges
    from cdpr_ws.interference import cable_cable_clearance, segment_distances

    robot = craft_p
    poses = POSES_CRAFT
    got = cable_cable_clearance(robot, poses).distance
    bare = cable_cable_clearance(load_robot("craft"), poses).distance
    ii, jj = np.triu_indices(robot.m, k=1)
    for n, pose in enumerate(poses):
        _, exits, _ = numpy_cables(robot, pose)
        anchors = pose[:3] + robot.b @ _rot(pose[3:]).T
        exact = segment_distances(exits[ii], anchors[ii], exits[jj], anchors[jj]).min()
        assert got[n] == pytest.approx(exact, abs=1e-12)
    assert np.abs(got - bare).max() > 1e-4  # the pulleys move the segments
    ranges = contact_ranges(robot, poses, z_band=(0.5, 2.0), end_margin=0.0)
    for n, pose in enumerate(poses):
        _, exits, _ = numpy_cables(robot, pose)
        anchors = pose[:3] + robot.b @ _rot(pose[3:]).T
        np.testing.assert_allclose(ranges.length[n], np.linalg.norm(anchors - exits, axis=1))
        for i in np.nonzero(ranges.reachable[n])[0]:
            for x in (ranges.x_min[n, i], ranges.x_max[n, i]):
                z = exits[i, 2] + x * (anchors[i, 2] - exits[i, 2])
                assert 0.5 - 1e-9 <= z <= 2.0 + 1e-9


# ----------------------------------------------------------------------------- CLI
def test_info_and_tensions_on_a_pulley_robot_file(tmp_path, capsys, mixed):
    """A robot file with pulleys through the CLI: info lists them, tensions balances the
    platform with the pulley model's W (checked with the numpy W)."""
    import json

    from cdpr_ws.cli import main

    path = tmp_path / "pulleys.toml"
    path.write_text(mixed.to_toml())
    assert main(["info", "--robot", str(path)]) == 0
    text = capsys.readouterr().out
    assert "pulleys    cables 1, 2, 3, 4, 5, 6, 7: radius 20, 30, 40, 50, 60, 80 mm" in text
    assert main(["info", "--robot", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_array_equal(out["pulleys"]["radius"], mixed.pulleys.radius)
    pose = np.array([2.5, 2.0, 1.2, 0.05, -0.03, 0.1])  # in the SFW
    args = ["tensions", "--robot", str(path), "--pose", *map(str, pose), "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["found"]
    _, _, W = numpy_cables(mixed, pose)
    w_g = get_model(mixed).gravity_wrench(pose)[0]
    tau = np.array(out["tensions"])
    np.testing.assert_allclose(W @ tau + w_g, 0.0, atol=1e-6)
    _, _, w_bare = numpy_cables(asymmetric_robot(), pose)
    assert np.abs(w_bare @ tau + w_g).max() > 1e-3  # the point model would not balance


def test_saved_workspace_carries_the_pulleys(tmp_path, mixed):
    """A saved result reloads into the robot with its pulleys (the stored TOML text)."""
    from cdpr_ws.workspace import Grid, compute_workspace, load_workspace

    grid = Grid.from_box((1.5, 3.5, 1.0, 3.0, 0.5, 1.5), 0.5)
    res = compute_workspace(mixed, grid, ["sfw"], codegen=False, release_map=False)
    res.save(tmp_path / "ws", meshes=False)
    back = load_workspace(tmp_path / "ws").robot()
    np.testing.assert_array_equal(back.pulleys.radius, mixed.pulleys.radius)
    assert back.digest() == mixed.digest()
    poses = grid.poses()
    np.testing.assert_array_equal(
        res.mask("sfw").ravel(), classify_poses(mixed, poses, codegen=False).sfw
    )


def test_controller_winds_the_pulley_lengths(craft_p):
    """The controller's desired drum angles come from the model's symbolic lengths, so
    they wind the arc too: checked against the numpy lengths (wrapped arc included)."""
    from cdpr_ws.control import ControllerConfig, _ControlLaw
    from cdpr_ws.drive import WinchModel

    robot = craft_p
    winch = WinchModel.from_robot(robot)
    cfg = ControllerConfig(codegen=False)
    law = _ControlLaw(robot, winch, cfg, np.full(robot.m, 10.0))
    pose = np.array([1.8, 2.1, 1.2, 0.02, -0.01, 0.03])
    tau = np.linspace(10.0, 40.0, robot.m)
    zero6, zero_m, one_m = np.zeros(6), np.zeros(robot.m), np.ones(robot.m)
    out = law(pose, zero6, zero6, tau, zero_m, zero_m, zero_m, one_m, one_m)
    lengths, _, _ = numpy_cables(robot, pose)
    stretch = 1.0 + tau / winch.es if cfg.elastic_compensation else 1.0
    q_d = (winch.length_zero - (lengths + winch.drum_to_exit) / stretch) / winch.drum_radius
    np.testing.assert_allclose(out[4], lengths, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[1], q_d, rtol=0, atol=1e-9)
