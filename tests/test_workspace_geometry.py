"""The geometry kinds of compute_workspace: interference_free, sfw_interference_free and
capacity, checked point by point against the modules that compute them, with load and
orientation sets, through save/load and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cdpr_ws.capacity import capacity_margin
from cdpr_ws.cli import main
from cdpr_ws.interference import interference_free
from cdpr_ws.sets import LoadSet, OrientationSet
from cdpr_ws.workspace import Grid, compute_workspace, load_workspace

KINDS = ["sfw", "interference_free", "sfw_interference_free", "capacity"]


@pytest.fixture(scope="module")
def coarse(craft):
    grid = Grid.default(craft, 0.25)
    return grid, compute_workspace(craft, grid, KINDS)


def test_interference_kinds_are_the_module_point_by_point(craft, coarse) -> None:
    grid, res = coarse
    free = interference_free(craft, grid.poses()).reshape(grid.shape)
    np.testing.assert_array_equal(res.mask("interference_free"), free)
    np.testing.assert_array_equal(res.mask("sfw_interference_free"), free & res.mask("sfw"))
    assert 0 < res.count("interference_free") < grid.n_points  # both sides occur
    assert np.all(np.isnan(res.margin("interference_free")))  # a mask, no margin in N
    inside = res.mask("sfw_interference_free")
    np.testing.assert_array_equal(
        res.margin("sfw_interference_free")[inside], res.margin("sfw")[inside]
    )


def test_capacity_kind_is_the_capacity_margin(craft, coarse) -> None:
    grid, res = coarse
    ref = capacity_margin(craft, grid.poses()).margin.reshape(grid.shape)
    np.testing.assert_allclose(res.margin("capacity"), ref.astype(np.float32), rtol=1e-6)
    # positive capacity margin <=> the applied wrench lies inside the available set
    clear = np.abs(ref) > 1e-6
    np.testing.assert_array_equal(res.mask("capacity")[clear], res.mask("sfw")[clear])
    summary = res.margin_summary("capacity")
    assert summary["n"] == res.count("capacity") and summary["min"] >= -1e-9


def test_capacity_with_a_load_set_is_the_least_over_its_vertices(craft) -> None:
    grid = Grid.from_box([0.8, 2.8, 1.0, 3.2, 0.4, 1.6], 0.4)
    # the zero wrench and the empty payload are vertices: gravity alone is in the set
    loads = LoadSet(
        wrenches=[[0.0] * 6, [5.0, 0, 0, 0, 0, 0], [0, -5.0, 0, 0, 0, 1.0]], payload=(0.0, 2.0)
    )
    res = compute_workspace(craft, grid, ["sfw", "capacity"], loads=loads)
    poses = grid.poses()
    ref = np.min(
        [capacity_margin(craft, poses, w).margin for w in loads.vertices(craft, (0, 0, 0))],
        axis=0,
    )
    np.testing.assert_allclose(res.margin("capacity").ravel(), ref.astype(np.float32), rtol=1e-6)
    gravity_only = capacity_margin(craft, poses).margin
    assert np.all(ref <= gravity_only + 1e-9)  # a set holding gravity alone: never more


def test_interference_must_hold_at_every_orientation(craft) -> None:
    grid = Grid.from_box([0.5, 3.2, 0.5, 3.8, 0.3, 1.8], 0.5)
    orient = OrientationSet(box=(-0.3, 0.3, -0.3, 0.3, 0.0, 0.0), samples=2)
    res = compute_workspace(craft, grid, ["sfw", "interference_free"], orientations=orient)
    expected = np.ones(grid.n_points, dtype=bool)
    for rpy in orient.orientations():
        poses = np.hstack([grid.positions(), np.broadcast_to(rpy, (grid.n_points, 3))])
        expected &= interference_free(craft, poses)
    np.testing.assert_array_equal(res.mask("interference_free").ravel(), expected)


def test_geometry_kinds_survive_save_and_load(coarse, tmp_path) -> None:
    _, res = coarse
    res.save(tmp_path / "ws", meshes=False)
    again = load_workspace(tmp_path / "ws")
    for kind in KINDS:
        np.testing.assert_array_equal(again.mask(kind), res.mask(kind))
    np.testing.assert_array_equal(again.margin("capacity"), res.margin("capacity"))


def test_cli_reports_the_geometry_kinds(capsys) -> None:
    argv = ["workspace", "--step", "0.5", "--kinds", "sfw", "capacity", "interference_free"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"capacity", "interference_free"} <= set(out["volumes"])
    assert out["capacity_summary"]["n"] == out["counts"]["capacity"]
    assert main(argv) == 0
    assert "capacity margin [N]: min" in capsys.readouterr().out
