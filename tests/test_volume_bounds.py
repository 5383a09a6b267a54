"""Error bars of grid volumes (docs/design.md, "Error bars"): the boundary-point
bracket holds the true volume of shapes whose volume is known, at several steps, and
narrows as the step shrinks on CRAFT."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import binary_dilation, binary_erosion

from cdpr_ws import load_robot
from cdpr_ws.design import ERR_SUFFIX, evaluate_design, load_spec, spec_from_dict
from cdpr_ws.workspace import Grid, _neighbourhood, compute_workspace, volume_bounds

from .design_helpers import write_spec


def _grid_points(box: tuple[float, ...], step: float) -> tuple[np.ndarray, ...]:
    g = Grid.from_box(box, step)
    return np.meshgrid(*g.axes(), indexing="ij"), g


@pytest.mark.parametrize("step", [0.2, 0.13, 0.07, 0.04])
def test_a_ball_s_volume_is_inside_the_bracket_at_every_step(step) -> None:
    centre, radius = np.array([0.03, -0.02, 0.05]), 0.7
    (x, y, z), _ = _grid_points((-1, 1, -1, 1, -1, 1), step)
    mask = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2 <= radius**2
    lo, hi = volume_bounds(mask, step)
    true = 4.0 / 3.0 * math.pi * radius**3
    assert lo <= true <= hi
    v = mask.sum() * step**3
    err = max(v - lo, hi - v)
    assert v - err <= true <= v + err
    assert lo < v < hi  # a ball's boundary points are on both sides


@pytest.mark.parametrize("step", [0.3, 0.17, 0.1, 0.06])
def test_a_half_space_s_volume_inside_the_box_is_inside_the_bracket(step) -> None:
    """x + 0.3 y + 0.2 z <= c inside the hull of the grid's points, whose faces the set
    touches (so the face points' half cubes matter): the exact volume is the hull's
    (y, z) area times the mean depth c - 0.3 y - 0.2 z - x0 (the plane never leaves
    the hull in x)."""
    c = 0.15
    (x, y, z), g = _grid_points((-1, 1.05, -1, 0.97, -1, 1.01), step)
    mask = x + 0.3 * y + 0.2 * z <= c
    lo_pt, hi_pt = g.box_min, g.box_min + g.step * (np.array(g.shape) - 1)
    area = (hi_pt[1] - lo_pt[1]) * (hi_pt[2] - lo_pt[2])
    mean_y, mean_z = 0.5 * (lo_pt[1] + hi_pt[1]), 0.5 * (lo_pt[2] + hi_pt[2])
    true = area * (c - 0.3 * mean_y - 0.2 * mean_z - lo_pt[0])
    lo, hi = volume_bounds(mask, step)
    assert lo <= true <= hi
    # the boundary points lie in a slab about the plane: its thickness is at most
    # 3 h |n|_1 / |n| (two layers of points, plus half a cube each side), its area
    # that of the plane inside the hull, area |n| / n_x
    n = np.array([1.0, 0.3, 0.2])
    assert hi - lo <= 3 * step * n.sum() / np.linalg.norm(n) * area * np.linalg.norm(n)


@settings(max_examples=25, deadline=None)
@given(
    st.floats(0.25, 0.8),
    st.floats(0.05, 0.25),
    st.tuples(*[st.floats(-0.1, 0.1)] * 3),
)
def test_any_resolved_ball_is_inside_the_bracket(radius, step, centre) -> None:
    (x, y, z), _ = _grid_points((-1, 1, -1, 1, -1, 1), step)
    c = np.array(centre)
    mask = (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 <= radius**2
    lo, hi = volume_bounds(mask, step)
    assert lo <= 4.0 / 3.0 * math.pi * radius**3 <= hi


def test_the_separable_neighbourhood_is_the_3x3x3_morphology() -> None:
    rng = np.random.default_rng(4)
    block = np.ones((3, 3, 3), dtype=bool)
    for shape in [(5, 6, 7), (1, 4, 3), (2, 2, 2), (9, 1, 1)]:
        mask = rng.random(shape) < 0.6
        near, every = _neighbourhood(mask)
        np.testing.assert_array_equal(near, binary_dilation(mask, block, border_value=0))
        np.testing.assert_array_equal(every, binary_erosion(mask, block, border_value=1))


def test_on_craft_the_bracket_narrows_as_the_step_shrinks() -> None:
    craft = load_robot("craft")
    widths, brackets, volumes = {}, {}, {}
    for step in (0.2, 0.1, 0.05):
        res = compute_workspace(craft, Grid.default(craft, step), ["sfw", "rsfw_1"], margins=False)
        for kind in ("sfw", "rsfw_1"):
            lo, hi = res.volume_bounds(kind)
            widths[kind, step], brackets[kind, step] = hi - lo, (lo, hi)
            volumes[kind, step] = res.volume(kind)
            assert res.volume_error(kind) >= 0.5 * (hi - lo)
    for kind in ("sfw", "rsfw_1"):
        assert widths[kind, 0.2] > widths[kind, 0.1] > widths[kind, 0.05] > 0
        # first order: halving the step about halves the bracket
        assert widths[kind, 0.05] < 0.7 * widths[kind, 0.1]
        # the finer grid's bracket overlaps the coarser one's (both hold the true volume)
        lo_c, hi_c = brackets[kind, 0.1]
        lo_f, hi_f = brackets[kind, 0.05]
        assert lo_f <= hi_c and lo_c <= hi_f


def test_every_design_metric_has_an_error_column(tmp_path) -> None:
    spec = load_spec(write_spec(tmp_path))
    row = evaluate_design(spec, spec.midpoint())
    cols = spec.columns()
    metrics = [c for c in cols[cols.index("eval_time") + 1 :] if not c.startswith("hist_")]
    values = [c for c in metrics if not c.endswith(ERR_SUFFIX)]
    assert {"sfw", "release_safe", "min_rsfw", "releasable_ge_6"} <= set(values)
    for c in values:
        assert cols.index(c + ERR_SUFFIX) == cols.index(c) + 1  # beside its metric
        assert row[c + ERR_SUFFIX] >= 0.0
    # empty sets are exact; a non-empty set has some boundary
    assert (row["release_safe_err"] == 0.0) == (row["release_safe"] == 0.0)
    assert row["sfw_err"] > 0.0


def test_capacity_quantiles_have_error_bars(tmp_path) -> None:
    text = write_spec(tmp_path).read_text(encoding="utf-8")
    import tomllib

    data = tomllib.loads(text)
    data["metrics"]["kinds"] = ["sfw", "capacity"]
    data["grid"]["step"] = 0.25
    spec = spec_from_dict(data, source="capacity.toml")
    row = evaluate_design(spec, spec.midpoint())
    for name in ("capacity_min", "capacity_median"):
        assert math.isfinite(row[name]) and row[name + ERR_SUFFIX] > 0.0
    # the least margin over the continuous set is 0 at its boundary: the bar reaches it
    assert row["capacity_min"] - row["capacity_min_err"] <= 1e-9
    assert row["capacity_err"] > 0.0 and row["sfw_err"] > 0.0


def test_packed_bounds_are_each_mask_s_own() -> None:
    from cdpr_ws.workspace import volumes_with_bounds

    rng = np.random.default_rng(9)
    (x, y, z), _ = _grid_points((-1, 1, -1, 1, -1, 1), 0.1)
    masks = {f"b{q}": (x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2 <= r**2
             for q, (c, r) in enumerate(zip(rng.uniform(-0.8, 0.8, (13, 3)),
                                            rng.uniform(0.1, 1.0, 13), strict=True))}  # fmt: skip
    masks["empty"] = np.zeros_like(masks["b0"])
    masks["full"] = np.ones_like(masks["b0"])
    packed = volumes_with_bounds(masks, 0.1)
    for k, mask in masks.items():
        v, lo, hi = packed[k]
        assert v == pytest.approx(mask.sum() * 1e-3)
        assert (lo, hi) == pytest.approx(volume_bounds(mask, 0.1), abs=1e-12)


def _packed_bounds_reference(masks: dict, step: float) -> dict:
    """The packed brackets as computed before the histograms of end slabs: one float
    weight per point (the code it was replaced by, kept verbatim)."""
    from cdpr_ws.workspace import _neighbourhood

    names = list(masks)
    shape = np.shape(masks[names[0]])
    codes = np.zeros(shape, dtype=np.uint16)
    for q, k in enumerate(names):
        codes |= np.asarray(masks[k], dtype=np.uint16) << np.uint16(q)
    near, every = _neighbourhood(codes)
    weight = np.ones(shape)
    for axis, n in enumerate(shape):
        if n > 1:
            w = np.ones(n)
            w[0] = w[-1] = 0.5
            weight *= w.reshape([-1 if a == axis else 1 for a in range(3)])
    values = np.arange(1 << len(names))
    cell = float(step) ** 3

    def per_bit(arr: np.ndarray, w: np.ndarray | None) -> np.ndarray:
        hist = np.bincount(arr.reshape(-1), weights=w, minlength=len(values))
        return np.array([hist[(values >> q) & 1 == 1].sum() for q in range(len(names))])

    flat_w = weight.reshape(-1)
    count = per_bit(codes, None)
    inside = per_bit(codes, flat_w)
    inner = per_bit(codes & ~every, flat_w)
    outer = per_bit(near & ~codes, flat_w)
    return {
        k: (
            float(count[q]) * cell,
            float(inside[q] - inner[q]) * cell if count[q] else 0.0,
            float(inside[q] + outer[q]) * cell if count[q] else 0.0,
        )
        for q, k in enumerate(names)
    }


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(1, 9)),
    n=st.integers(1, 16),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    step=st.sampled_from([0.1, 0.02, 0.37]),
)
def test_packed_bounds_equal_the_per_point_weights_exactly(shape, n, density, seed, step):
    from cdpr_ws.workspace import volumes_with_bounds

    rng = np.random.default_rng(seed)
    masks = {f"m{q}": rng.random(shape) < density for q in range(n)}
    assert volumes_with_bounds(masks, step) == _packed_bounds_reference(masks, step)


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 12), st.integers(1, 12), st.integers(1, 12)),
    n=st.integers(1, 16),
    density=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_compiled_histograms_equal_numpy_s(shape, n, density, seed) -> None:
    from cdpr_ws import workspace

    rng = np.random.default_rng(seed)
    codes = np.zeros(shape, dtype=np.uint16)
    for q in range(n):
        codes |= (rng.random(shape) < density).astype(np.uint16) << np.uint16(q)
    names = [f"m{q}" for q in range(n)]
    assert workspace._code_histograms(codes, n) is not None  # the kernel is there
    fast = workspace.code_volumes_with_bounds(codes, names, 0.05)
    try:
        workspace.CODE_HIST_KERNEL = False
        ref = workspace.code_volumes_with_bounds(codes, names, 0.05)
    finally:
        workspace.CODE_HIST_KERNEL = True
    assert fast == ref
    # and the raw counts: every point once per histogram, by its number of ends
    hist, _ = workspace._code_histograms(codes, n)
    assert hist.sum(axis=(1, 2)).tolist() == [codes.size] * 3
    ends = sum(
        np.isin(np.arange(s), [0, s - 1]).reshape([-1 if a == ax else 1 for a in range(3)])
        if s > 1
        else np.zeros([1, 1, 1], dtype=bool)
        for ax, s in enumerate(shape)
    )
    for e in range(4):
        assert hist[0, e].sum() == np.count_nonzero(np.broadcast_to(ends, shape) == e)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("src_bits", [5, 11])
def test_codes_through_a_table_are_the_mapped_codes(compiled, src_bits, monkeypatch) -> None:
    from cdpr_ws import workspace

    monkeypatch.setattr(workspace, "CODE_HIST_KERNEL", compiled)
    rng = np.random.default_rng(src_bits)
    dtype = np.uint8 if src_bits <= 8 else np.uint16
    src = rng.integers(0, 1 << src_bits, size=(13, 7, 10)).astype(dtype)
    src[:, :3] &= dtype(3)  # some structure: runs of few codes
    table = rng.integers(0, 1 << 9, size=1 << src_bits).astype(np.uint16)
    names = [f"m{q}" for q in range(9)]
    hist = np.full(1 << src_bits, -1, dtype=np.int64)
    got = workspace.code_volumes_with_bounds(src, names, 0.1, table=table, source_hist=hist)
    assert got == workspace.code_volumes_with_bounds(table[src], names, 0.1)
    np.testing.assert_array_equal(hist, np.bincount(src.reshape(-1), minlength=1 << src_bits))
