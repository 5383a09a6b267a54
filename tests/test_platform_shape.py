"""The platform's shape (docs/robot-file.md#platform-shape) and the cuts made with it.

References, independent of the module's half-space clipping: a mesh's cuts are checked
by sampling each cable densely and measuring the depth of every sample below the planes
of the mesh's own triangles (trimesh's face normals), not the convex hull's equations
that the code uses; boxes off the platform origin are checked by the depth LP of
tests/test_interference.py.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from cdpr_ws.cli import main
from cdpr_ws.errors import RobotFileError
from cdpr_ws.interference import BOX_TOL, platform_cable_intersections
from cdpr_ws.robot import PlatformShape, load_robot, robot_from_toml
from cdpr_ws.workspace import Grid, compute_workspace

from .conftest import random_poses


def _mesh_robot(tmp_path, mesh: trimesh.Trimesh, anchors: np.ndarray, suffix: str = "stl"):
    """A robot whose platform is ``mesh`` (written as a file next to the robot file)."""
    mesh.export(tmp_path / f"plate.{suffix}")
    a = [
        [0, 0, 3],
        [4, 0, 3],
        [4, 4, 3],
        [0, 4, 3],
        [2, 0, 3.2],
        [4, 2, 2.9],
        [2, 4, 3.1],
        [0, 2, 3],
    ]
    cables = "\n".join(
        f"[[cables]]\na = {list(map(float, a[i]))}\nb = {anchors[i].tolist()}" for i in range(8)
    )
    text = (
        'name = "meshbot"\n[platform]\nmass = 5.0\n[platform.shape]\ntype = "mesh"\n'
        f'file = "plate.{suffix}"\n[tension]\nt_max = 200.0\n{cables}\n'
    )
    path = tmp_path / "meshbot.toml"
    path.write_text(text)
    return load_robot(path)


def _sampled_depth(mesh: trimesh.Trimesh, robot, pose, samples: int = 4001) -> np.ndarray:
    """(m,) the largest depth [m] of each cable below every triangle's plane, sampled."""
    rot = Rotation.from_euler("xyz", pose[3:]).as_matrix()
    normals = mesh.face_normals  # unit, outward
    points = mesh.triangles[:, 0, :]
    s = np.linspace(0.0, 1.0, samples)
    out = np.empty(robot.m)
    for i in range(robot.m):
        d = rot.T @ (robot.a[i] - pose[:3]) - robot.b[i]
        y = robot.b[i] + s[:, None] * d  # platform frame
        depth = np.min(np.einsum("fk,sfk->sf", normals, points[None] - y[:, None]), axis=1)
        out[i] = depth.max()
    return out


@pytest.mark.parametrize("suffix", ["stl", "obj"])
def test_mesh_cuts_match_sampled_geometry(tmp_path, suffix):
    # a convex, irregular plate: the hull of random points, anchors at 8 of its vertices
    rng = np.random.default_rng(3)
    mesh = trimesh.convex.convex_hull(rng.uniform([-0.3, -0.2, -0.1], [0.3, 0.2, 0.1], (40, 3)))
    anchors = mesh.vertices[rng.choice(len(mesh.vertices), 8, replace=False)]
    robot = _mesh_robot(tmp_path, mesh, anchors, suffix)
    assert robot.platform_shape.kind == "mesh"
    x = random_poses(robot, 60, 9, angle=1.2, margin=0.0)
    cuts = platform_cable_intersections(robot, x)
    depth = np.array([_sampled_depth(mesh, robot, pose) for pose in x])
    clear = np.abs(depth - BOX_TOL) > 2e-3  # sampling error < 1 mm; ties are skipped
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(cuts[clear], depth[clear] > BOX_TOL)
    assert 0 < cuts[clear].sum() < clear.sum()  # both answers occur


def test_mesh_round_trips_inline_and_its_errors_name_the_field(tmp_path):
    box = trimesh.creation.box(extents=[0.4, 0.3, 0.2])
    anchors = np.array(box.vertices)[[0, 1, 2, 3, 4, 5, 6, 7]]
    robot = _mesh_robot(tmp_path, box, anchors)
    again = robot_from_toml(robot.to_toml())
    np.testing.assert_array_equal(again.platform_shape.normals, robot.platform_shape.normals)
    np.testing.assert_array_equal(again.platform_shape.offsets, robot.platform_shape.offsets)
    assert robot.platform_shape.inradius == pytest.approx(0.1)
    text = (tmp_path / "meshbot.toml").read_text()
    for bad, match in [
        ('file = "plate.stl"', r"platform\.shape\.file.*no such mesh file"),
        ('type = "mesh"', r"platform\.shape\.type.*sphere"),
    ]:
        changed = text.replace(bad, 'file = "missing.stl"' if "file" in bad else 'type = "sphere"')
        path = tmp_path / "bad.toml"
        path.write_text(changed)
        with pytest.raises(RobotFileError, match=match):
            load_robot(path)
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], faces=[[0, 1, 2], [1, 3, 2]]
    )
    flat.export(tmp_path / "plate.stl")
    with pytest.raises(RobotFileError, match=r"platform\.shape"):
        load_robot(tmp_path / "meshbot.toml")
    # the CLI: one line, exit 2
    path = tmp_path / "bad.toml"
    path.write_text(text.replace('type = "mesh"', 'type = "sphere"'))
    assert main(["info", "--robot", str(path)]) == 2


def test_box_shape_keys_and_default_envelope():
    craft = load_robot("craft")
    env = replace(craft, shape=None).platform_shape
    np.testing.assert_allclose(env.centre + env.half_sizes, craft.b.max(axis=0))
    np.testing.assert_allclose(env.centre - env.half_sizes, craft.b.min(axis=0))
    # a flat plate of anchors gets SHAPE_THICKNESS
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        crane = load_robot("robocrane")
    flat = replace(crane, shape=None).platform_shape
    assert flat.half_sizes[2] == pytest.approx(0.025)
    with pytest.raises(RobotFileError, match=r"platform\.shape\.half_sizes"):
        PlatformShape(kind="box", half_sizes=[0.1, -0.1, 0.1])
    # the anchors are on or inside every shipped shape (within the cut tolerance)
    for name in ("craft", "robocrane", "cogiro", "ipanema2"):
        robot = load_robot(name)
        assert robot.platform_shape.contains(robot.b, depth=-BOX_TOL).all(), name


def test_shipped_anchors_outside_the_old_origin_box_are_inside_their_shapes():
    """The issue's cases: IPAnema 2's anchors 5-8 were 0.5 m outside a box centred on the
    origin, CoGiRo's upper anchors 0.5 m above it."""
    for name, cables in (("ipanema2", [4, 5, 6, 7]), ("cogiro", [1, 3, 5, 7])):
        robot = load_robot(name)
        old = PlatformShape(kind="box", half_sizes=robot.platform_size / 2)
        assert not old.contains(robot.b[cables], depth=-BOX_TOL).any(), name
        assert robot.platform_shape.contains(robot.b[cables], depth=-BOX_TOL).all(), name


def test_robocrane_sfw_is_nearly_interference_free():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robot = load_robot("robocrane")
    grid = Grid.default(robot, step=0.25)
    kinds = ["sfw", "sfw_interference_free"]
    plate = compute_workspace(robot, grid, kinds, margins=False)
    envelope = compute_workspace(replace(robot, shape=None), grid, kinds, margins=False)
    n_sfw = int(plate.masks["sfw"].sum())
    assert n_sfw > 1000
    assert plate.masks["sfw_interference_free"].sum() >= 0.98 * n_sfw
    # the box over the anchors flags cables that leave a triangle's vertex along its
    # sides, and the plate does not: fewer free poses with the box
    assert (
        envelope.masks["sfw_interference_free"].sum() < plate.masks["sfw_interference_free"].sum()
    )
