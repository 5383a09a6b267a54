"""Adaptive refinement (cdpr_ws.refine): against the uniform grid and analytic sets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_ws.errors import InputError
from cdpr_ws.refine import refine_classes, refine_workspace
from cdpr_ws.sets import LoadSet, OrientationSet
from cdpr_ws.workspace import Grid, compute_workspace

from .conftest import asymmetric_robot


# ------------------------------------------------------------------ analytic sets
def _counting(fun):
    """A classifier that records every index it is asked for."""
    seen: list[np.ndarray] = []

    def classify(ijk: np.ndarray) -> np.ndarray:
        seen.append(ijk.copy())
        return fun(ijk.astype(float))

    return classify, seen


def _uniform(shape, fun) -> np.ndarray:
    ijk = np.indices(shape).reshape(3, -1).T
    return (fun(ijk.astype(float)) >= 0).reshape(-1, *shape)


def _half_space(ijk: np.ndarray) -> np.ndarray:
    # an affine margin: no grid point lies on the plane (irrational offset)
    return (0.3 * ijk[:, 0] - 0.7 * ijk[:, 1] + 0.2 * ijk[:, 2] + math.sqrt(2))[None, :]


@pytest.mark.parametrize("finest", [0, 1, 2])
@pytest.mark.parametrize("shape", [(33, 29, 17), (40, 1, 23), (9, 9, 9)])
def test_half_space_is_exact_at_every_point(shape, finest) -> None:
    # a cell with its 8 corners on one side of a plane lies on that side (both sides
    # are convex), and the trilinear interpolation of an affine margin is exact
    levels = 3
    classify, seen = _counting(_half_space)
    masks, evaluated, stats = refine_classes(
        shape, classify, 1, levels=levels, finest=finest, tol=0.0
    )
    np.testing.assert_array_equal(masks, _uniform(shape, _half_space))
    assert 0 < evaluated.sum() < np.prod(shape)
    # every classified point was asked for exactly once, and the stats count them
    asked = np.concatenate(seen)
    assert len(np.unique(asked, axis=0)) == len(asked) == evaluated.sum()
    assert sum(s.evaluated_points for s in stats) == evaluated.sum()
    assert [s.level for s in stats] == list(range(levels, finest - 1, -1))


def _ball(radius: float, centre: np.ndarray):
    def margin(ijk: np.ndarray) -> np.ndarray:
        return (radius - np.linalg.norm(ijk - centre, axis=1))[None, :]

    return margin


def test_ball_inferred_inside_only_where_it_is_inside() -> None:
    # a ball is convex: a cell whose corners are all inside lies inside, so no point
    # is wrongly put in; points can be missed only where the ball pokes into a cell
    shape = (48, 44, 40)
    fun = _ball(14.3, np.array([22.1, 20.4, 18.7]))
    masks, evaluated, _ = refine_classes(shape, _counting(fun)[0], 1, levels=3, tol=0.0)
    uniform = _uniform(shape, fun)
    assert not np.any(masks & ~uniform)
    np.testing.assert_array_equal(masks[:, evaluated], uniform[:, evaluated])
    assert uniform.sum() - masks.sum() <= 1e-3 * uniform.sum()
    assert evaluated.sum() < 0.3 * np.prod(shape)


@pytest.mark.parametrize("finest", [0, 1])
def test_ball_volume_converges_to_four_thirds_pi_r_cubed(finest) -> None:
    radius = 1.0
    errors = []
    for n in (12, 24, 48):  # points per radius
        h = radius / n
        shape = (2 * n + 5,) * 3
        centre = np.full(3, n + 2.37)  # off the lattice, in index units
        fun = _ball(radius / h, centre)
        masks, _, _ = refine_classes(shape, _counting(fun)[0], 1, levels=3, finest=finest, tol=0.0)
        errors.append(abs(masks.sum() * h**3 / (4 / 3 * math.pi * radius**3) - 1))
    assert errors[2] < errors[0]
    assert errors[2] < 0.01, errors


# ------------------------------------------------------------------ robots
@pytest.mark.parametrize(
    ("which", "step", "kinds", "orientation"),
    [
        ("craft", 0.12, "all", (0, 0, 0)),
        ("asym", 0.15, "all", (0.05, -0.04, 0.1)),  # t_min > 0, tilted platform
    ],
)
def test_classified_points_have_the_uniform_grid_class(
    craft, which, step, kinds, orientation
) -> None:
    robot = craft if which == "craft" else asymmetric_robot()
    grid = Grid.default(robot, step, orientation)
    uni = compute_workspace(robot, grid, kinds, margins=False, release_map=False)
    ref = refine_workspace(robot, grid, kinds, levels=3)
    ev = ref.evaluated
    assert 0 < ev.sum() < grid.n_points
    assert ref.result.kinds == uni.kinds
    for k in uni.kinds:
        np.testing.assert_array_equal(ref.result.mask(k)[ev], uni.mask(k)[ev], err_msg=k)
        if uni.count(k) > 100:
            assert ref.volume(k) == pytest.approx(uni.volume(k), rel=0.01), k


def test_level_zero_is_the_uniform_grid(craft) -> None:
    grid = Grid.default(craft, 0.2)
    uni = compute_workspace(craft, grid, margins=False, release_map=False)
    ref = refine_workspace(craft, grid, "all", levels=0, workers=1)
    assert ref.evaluated.all()
    for k in uni.kinds:
        np.testing.assert_array_equal(ref.result.mask(k), uni.mask(k))


def test_refined_volumes_approach_the_uniform_ones(craft) -> None:
    grid = Grid.default(craft, 0.08)
    uni = compute_workspace(craft, grid, ["sfw", "rsfw"], margins=False, release_map=False)
    cost, err = [], []
    for levels in (1, 2, 3):
        ref = refine_workspace(craft, grid, levels=levels)
        cost.append(ref.evaluated_points)
        err.append(max(abs(ref.volume(k) / uni.volume(k) - 1) for k in uni.kinds))
    assert cost[2] < cost[0] < grid.n_points
    assert max(err) < 2e-3, err
    summary = ref.summary()["adaptive"]
    assert summary["evaluated_points"] == cost[2] and summary["levels"] == 3


def test_sets_reach_the_refinement_as_they_reach_the_uniform_grid(craft) -> None:
    """A payload range and a tilt box: level 0 is the uniform grid under the same sets,
    point for point; the sets shrink the SFW (so a refinement that ignored them would
    fail); a deeper refinement agrees on every classified point; the result carries the
    robot and the sets."""
    grid = Grid.default(craft, 0.25)
    sets = {
        "loads": LoadSet(payload=(0.0, 4.0), wrenches=[[5, 0, 0, 0, 0, 0], [0, -5, 0, 0, 0, 0]]),
        "orientations": OrientationSet((-0.08, 0.08, 0.0, 0.0, -0.05, 0.05), samples=2),
    }
    plain = compute_workspace(craft, grid, ["sfw", "rsfw"], margins=False, release_map=False)
    uni = compute_workspace(craft, grid, ["sfw", "rsfw"], margins=False, release_map=False, **sets)
    assert uni.count("sfw") < plain.count("sfw")
    ref0 = refine_workspace(craft, grid, levels=0, workers=1, **sets)
    for k in uni.kinds:
        np.testing.assert_array_equal(ref0.result.mask(k), uni.mask(k), err_msg=k)
    ref = refine_workspace(craft, grid, levels=2, **sets)
    ev = ref.evaluated
    assert 0 < ev.sum() < grid.n_points
    for k in uni.kinds:
        np.testing.assert_array_equal(ref.result.mask(k)[ev], uni.mask(k)[ev], err_msg=k)
    res = ref.result
    assert res.loads is not None and res.loads == uni.loads
    assert res.orientation_set == uni.orientation_set
    again = res.robot()  # rebuilt from the TOML the result carries
    assert again.digest() == craft.digest()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"levels": -1}, "levels"),
        ({"levels": 11}, "levels"),
        ({"levels": 1.5}, "levels"),
        ({"levels": True}, "levels"),
        ({"levels": 2, "finest": 3}, "finest"),
        ({"levels": 2, "finest": -1}, "finest"),
        ({"levels": 2, "workers": 0}, "workers"),
        ({"levels": 2, "tol": -1.0}, "tol"),
    ],
)
def test_bad_arguments_raise_input_error(craft, kwargs, match) -> None:
    with pytest.raises(InputError, match=match):
        refine_workspace(craft, Grid.default(craft, 0.5), **kwargs)
