"""Adaptive refinement (cdpr_ws.refine): against the uniform grid and analytic sets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def _plane_spread(levels_cell: int) -> float:
    """The spread of the half-space margin over a cell of 2^l steps per axis."""
    return 2**levels_cell * (0.3 + 0.7 + 0.2)


@pytest.mark.parametrize("finest", [1, 2])
def test_band_points_lie_in_the_band_of_a_half_space(finest) -> None:
    # trilinear interpolation is exact on an affine margin, so the band changes no
    # class; the points it classifies have |margin| <= band * spread of their cell
    shape, band = (37, 26, 19), 0.15
    classify, _ = _counting(_half_space)
    masks, evaluated, stats = refine_classes(
        shape, classify, 1, levels=3, finest=finest, tol=0.0, band=band
    )
    np.testing.assert_array_equal(masks, _uniform(shape, _half_space))
    axes = []
    for n in shape:  # multiples of 2^finest, and the last index
        on = np.arange(n) % 2**finest == 0
        on[-1] = True
        axes.append(on)
    on_lattice = axes[0][:, None, None] & axes[1][None, :, None] & axes[2][None, None, :]
    in_band = evaluated & ~on_lattice
    assert stats[-1].band_points == in_band.sum() > 0
    ijk = np.argwhere(in_band).astype(float)
    # the last cell along an axis may be shorter: its spread is smaller, not larger
    assert np.all(np.abs(_half_space(ijk)) <= band * _plane_spread(finest) + 1e-12)
    assert sum(s.evaluated_points for s in stats) == evaluated.sum()


def test_band_on_a_ball_removes_the_interpolation_bias() -> None:
    # the ball's margin r - |x - c| is concave, so the trilinear interpolation of its
    # corners lies below it: without a band the bottom puts boundary points out, never
    # in; the band classifies those near zero, and still no point is put in wrongly
    shape = (56, 50, 46)
    fun = _ball(17.3, np.array([26.1, 24.4, 21.7]))
    uniform = _uniform(shape, fun)
    wrong = {}
    for band in (0.0, 0.1, 10.0):
        masks, evaluated, stats = refine_classes(
            shape, _counting(fun)[0], 1, levels=3, finest=1, tol=0.0, band=band
        )
        assert not np.any(masks & ~uniform), band
        np.testing.assert_array_equal(masks[:, evaluated], uniform[:, evaluated])
        wrong[band] = int(np.count_nonzero(masks != uniform))
        if band == 0.0:
            assert stats[-1].band_points == 0
    assert wrong[0.0] > 100
    assert wrong[0.1] < wrong[0.0] / 10
    assert wrong[10.0] == 0  # every point held by a mixed bottom cell is classified


def test_band_classifies_where_a_corner_margin_is_not_finite() -> None:
    # a margin of -inf (an unsolvable pose) has no spread: the points of its cells are
    # classified, not interpolated (inf * 0 would make the interpolation nan)
    shape = (17, 17, 17)

    def fun(ijk: np.ndarray) -> np.ndarray:  # the half-space, -inf outside it
        out = _half_space(ijk)
        return np.where(out >= 0, out, -np.inf)

    truth = _uniform(shape, fun)
    for band in (0.0, 0.1):
        masks, evaluated, _ = refine_classes(
            shape, _counting(fun)[0], 1, levels=2, finest=1, band=band
        )
        np.testing.assert_array_equal(masks, truth)
        assert evaluated.sum() < evaluated.size


# the algorithm before the packed bookkeeping (whole-grid int8 state arrays), kept as
# the reference the new one must reproduce
def _reference(shape, classify, n_kinds, *, levels, finest=0, tol=0.0):
    from cdpr_ws.refine import _cell_of, _corner_indices, _corners, _held, _lattice

    state = np.full((n_kinds, *shape), -1, dtype=np.int8)
    evaluated = np.zeros(shape, dtype=bool)
    fine_lat = [_lattice(n, finest) for n in shape]
    margin = np.full((n_kinds, *[len(a) for a in fine_lat]), np.nan)
    where = [np.full(n, -1, dtype=np.intp) for n in shape]
    for a in range(3):
        where[a][fine_lat[a]] = np.arange(len(fine_lat[a]))
    active = None
    for level in range(levels, finest - 1, -1):
        lat = [_lattice(n, level) for n in shape]
        if active is None:
            active = np.ones([max(len(a) - 1, 1) for a in lat], dtype=bool)
        todo = _corners(active, [len(a) for a in lat]) & ~evaluated[np.ix_(*lat)]
        pts = np.argwhere(todo)
        ijk = np.stack([lat[a][pts[:, a]] for a in range(3)], axis=1)
        if len(ijk):
            values = classify(ijk)
            state[:, ijk[:, 0], ijk[:, 1], ijk[:, 2]] = values >= -tol
            margin[:, where[0][ijk[:, 0]], where[1][ijk[:, 1]], where[2][ijk[:, 2]]] = values
            evaluated[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        cells = np.argwhere(active)
        lo = hi = None
        for corner in _corner_indices(cells, lat):
            c = state[(slice(None), *corner)]
            lo = c if lo is None else np.minimum(lo, c)
            hi = c if hi is None else np.maximum(hi, c)
        mixed = np.zeros(active.shape, dtype=bool)
        mixed[tuple(cells.T)] = np.any(lo != hi, axis=0)
        if level > 0:  # fill the unknown points of uniform cells
            uniform, value = (
                active & ~mixed,
                state[(slice(None), *np.ix_(*[a[:-1] if len(a) > 1 else a for a in lat]))],
            )
            for a in range(3):
                uniform = np.repeat(uniform, _held(lat[a]), axis=a)
                value = np.repeat(value, _held(lat[a]), axis=a + 1)
            np.copyto(state, value, where=(uniform & (state[0] < 0))[None])
        if level == finest:
            if level > 0:  # interpolate the margins in the mixed cells
                cell = [_cell_of(lat[a], np.arange(shape[a])) for a in range(3)]
                pts = np.argwhere(mixed[np.ix_(*cell)] & (state[0] < 0))
                c = [cell[a][pts[:, a]] for a in range(3)]
                c1 = [np.minimum(c[a] + 1, len(lat[a]) - 1) for a in range(3)]
                t = [
                    (pts[:, a] - lat[a][c[a]]) / np.maximum(lat[a][c1[a]] - lat[a][c[a]], 1)
                    for a in range(3)
                ]
                v = 0.0
                for dx, dy, dz in np.ndindex(2, 2, 2):
                    w = (
                        (t[0] if dx else 1 - t[0])
                        * (t[1] if dy else 1 - t[1])
                        * (t[2] if dz else 1 - t[2])
                    )
                    v = (
                        v
                        + w
                        * margin[
                            :,
                            where[0][lat[0][(c1 if dx else c)[0]]],
                            where[1][lat[1][(c1 if dy else c)[1]]],
                            where[2][lat[2][(c1 if dz else c)[2]]],
                        ]
                    )
                state[:, pts[:, 0], pts[:, 1], pts[:, 2]] = v >= -tol
            break
        finer = [_lattice(n, level - 1) for n in shape]
        active = mixed[
            np.ix_(
                *[
                    _cell_of(lat[a], finer[a][:-1] if len(finer[a]) > 1 else finer[a])
                    for a in range(3)
                ]
            )
        ]
    assert np.all(state >= 0)
    return state == 1, evaluated


@st.composite
def _blobs(draw):
    """A grid shape and 1..3 sets, each a union of 1..3 balls (nonconvex, several
    boundaries crossing), with their margins in index units."""
    shape = tuple(draw(st.integers(1, 23)) for _ in range(3))
    n_kinds = draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    balls = [
        [
            (rng.uniform(-2, np.array(shape) + 2), rng.uniform(1, 9))
            for _ in range(rng.integers(1, 4))
        ]
        for _ in range(n_kinds)
    ]

    def fun(ijk: np.ndarray) -> np.ndarray:
        return np.array(
            [
                np.max([r - np.linalg.norm(ijk - c, axis=1) for c, r in kind], axis=0)
                for kind in balls
            ]
        )

    return shape, n_kinds, fun


@settings(max_examples=40, deadline=None)
@given(_blobs(), st.integers(0, 4), st.integers(0, 2))
def test_packed_bookkeeping_gives_the_reference_masks(case, levels, finest) -> None:
    # finest = 0 must give the old algorithm's masks and evaluated points exactly; at
    # finest > 0 with no band, the same interpolation (so the same masks)
    shape, n_kinds, fun = case
    finest = min(finest, levels)
    classify = _counting(fun)[0]
    masks, evaluated, stats = refine_classes(
        shape, classify, n_kinds, levels=levels, finest=finest, tol=0.0, band=0.0
    )
    ref_masks, ref_evaluated = _reference(shape, fun, n_kinds, levels=levels, finest=finest)
    np.testing.assert_array_equal(evaluated, ref_evaluated)
    np.testing.assert_array_equal(masks, ref_masks)
    assert masks.shape == (n_kinds, *shape) and masks.dtype == bool
    assert sum(s.evaluated_points for s in stats) == evaluated.sum()


def test_many_kinds_use_wider_codes() -> None:
    # 20 sets need more than 16 bits: set q is the half-space shifted by q
    shape = (21, 18, 15)

    def fun(ijk: np.ndarray) -> np.ndarray:
        return _half_space(ijk) + np.arange(-10, 10)[:, None] * 0.9

    masks, _, _ = refine_classes(shape, _counting(fun)[0], 20, levels=3, tol=0.0)
    truth = _uniform(shape, fun)
    np.testing.assert_array_equal(masks, truth)
    assert 0 < truth[0].sum() < truth[-1].sum() < truth[0].size
    with pytest.raises(InputError, match="n_kinds"):
        refine_classes(shape, _counting(fun)[0], 65, levels=2)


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


def test_band_meets_the_volume_target_on_a_craft_grid(craft) -> None:
    """Issue 11 §7's accuracy target (every set within 0.2 % of the uniform grid's
    volume) on a 0.06 m grid, where the plain interpolation (band 0) misses it by far;
    every classified point, the band's included, has the uniform grid's class, and the
    band errs only towards "out" on CRAFT as well."""
    grid = Grid.default(craft, 0.06)
    uni = compute_workspace(craft, grid, ["sfw", "rsfw"], margins=False, release_map=False)
    errors = {}
    for band in (0.0, 0.1):
        ref = refine_workspace(craft, grid, levels=2, finest=1, band=band)
        ev = ref.evaluated
        assert ev.sum() < 0.25 * grid.n_points
        for k in uni.kinds:
            np.testing.assert_array_equal(ref.result.mask(k)[ev], uni.mask(k)[ev], err_msg=k)
        errors[band] = {k: ref.volume(k) / uni.volume(k) - 1 for k in uni.kinds}
        if band:
            assert ref.stats[-1].band_points > 0
            assert not any(np.any(ref.result.mask(k) & ~uni.mask(k)) for k in uni.kinds)
    assert max(abs(v) for v in errors[0.1].values()) < 2e-3, errors[0.1]
    assert max(abs(v) for v in errors[0.0].values()) > 5e-3, errors[0.0]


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
        ({"levels": 2, "finest": 1, "band": -0.1}, "band"),
        ({"levels": 2, "finest": 1, "band": float("nan")}, "band"),
        ({"levels": 2, "finest": 1, "band": "0.1"}, "band"),
    ],
)
def test_bad_arguments_raise_input_error(craft, kwargs, match) -> None:
    with pytest.raises(InputError, match=match):
        refine_workspace(craft, Grid.default(craft, 0.5), **kwargs)
