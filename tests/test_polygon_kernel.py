"""The compiled polygon kernel (cdpr_ws.polygon_kernel) against the numpy closed forms.

The numpy kernel is the reference (it is itself tested against HiGHS in
test_workspace.py and test_feasibility*.py, which now run the compiled kernel by
default); here both run on the same random inputs, degenerate ones included.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws import polygon_kernel
from cdpr_ws.errors import InputError, UnknownNameError
from cdpr_ws.feasibility import classify_poses, polygon_margins
from cdpr_ws.model import CodegenWarning

from .conftest import random_poses


def _bases(rng: np.random.Generator, n: int, m: int = 8) -> np.ndarray:
    """(n, m, 2) orthonormal bases, some with degenerate rows, kept exact (the basis is
    ``rows @ R^-1``, so a zero row stays zero and a row doubled stays doubled): a zero
    row (a cable that does not move with lam), two zero rows (0/0 in some triples),
    parallel rows, a nearly zero row, every row but one parallel."""
    nb = np.linalg.qr(rng.normal(size=(n, m, 2)))[0]
    kind = rng.integers(0, 7, n)
    for p in range(n):
        rows = rng.normal(size=(m, 2))
        if kind[p] == 1:
            rows[rng.integers(m)] = 0.0
        elif kind[p] == 2:
            rows[rng.choice(m, 2, replace=False)] = 0.0
        elif kind[p] == 3:
            rows[1] = 2.0 * rows[0]
            rows[5] = -rows[3]
        elif kind[p] == 4:
            rows[rng.integers(m)] *= 1e-13
        elif kind[p] == 5:
            rows[:, 1] = 0.0
            rows[rng.integers(m)] = (0.0, 1.0)
        else:
            continue
        nb[p] = rows @ np.linalg.inv(np.linalg.qr(rows)[1])
    return nb


def _compare(tau_p, nb, lo, hi, release_map=True, tol=1e-9):
    with np.errstate(all="ignore"):
        ref = polygon_margins(tau_p, nb, lo, hi, release_map=release_map, tol=tol, kernel="numpy")
    out = polygon_margins(tau_p, nb, lo, hi, release_map=release_map, tol=tol, kernel="c")
    for name, a, b in zip(("sfw", "rsfw", "min_tension"), ref, out, strict=True):
        if a is None:
            assert b is None
            continue
        assert a.shape == b.shape, name
        # the same operations in the same order: equal to the last bit (NaN where NaN)
        np.testing.assert_array_equal(b, a, err_msg=name)
    return ref


BOUNDS = {
    "zero t_min": (np.zeros(8), np.full(8, 100.0)),
    "t_min > 0, mixed": (
        np.array([5.0, 0.0, 2.0, 0.0, 10.0, 1.0, 0.0, 3.0]),
        np.array([150.0, 90.0, 200.0, 120.0, 80.0, 300.0, 100.0, 110.0]),
    ),
    "t_max 1e20": (np.full(8, 1.0), np.full(8, 1e20)),
    "t_max inf": (np.zeros(8), np.full(8, np.inf)),
    "t_min = t_max on a cable": (
        np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        np.array([100.0, 10.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]),
    ),
}


@pytest.mark.parametrize("bounds", list(BOUNDS), ids=list(BOUNDS))
@pytest.mark.parametrize("vertices", [1, 3])
def test_compiled_kernel_equals_numpy_on_random_inputs(bounds: str, vertices: int) -> None:
    rng = np.random.default_rng(11 + vertices)
    n = 600
    lo, hi = BOUNDS[bounds]
    nb = _bases(rng, n)
    tau_p = rng.uniform(-40.0, 140.0, size=(vertices, n, 8))
    tau_p[:, ::7] = rng.uniform(-1.0, 1.0, size=(vertices, len(range(0, n, 7)), 8))
    tau_p[:, 3::11, 2] = 0.0  # cable 3 already at zero
    sfw, rsfw, low = _compare(tau_p, nb, lo, hi)
    # the inputs reach every branch: feasible and not, releasable and not, NaN
    assert np.any(sfw >= 0) and np.any(sfw < 0)
    assert np.any(rsfw >= 0) and np.any(rsfw < 0)
    assert np.any(np.isnan(low)) and np.any(low == 0.0) and np.any(low > 0.0)


def test_compiled_kernel_without_release_map_and_a_large_tol() -> None:
    rng = np.random.default_rng(3)
    nb = _bases(rng, 300)
    tau_p = rng.uniform(-5.0, 60.0, size=(300, 8))
    lo, hi = BOUNDS["t_min > 0, mixed"]
    _compare(tau_p, nb, lo, hi, release_map=False)
    _compare(tau_p, nb, lo, hi, tol=0.5)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-3, 1.0, 1e3, 1e8]),
    n=st.integers(1, 40),
)
def test_compiled_kernel_equals_numpy_at_any_scale(seed: int, scale: float, n: int) -> None:
    rng = np.random.default_rng(seed)
    lo = scale * rng.uniform(0, 5, 8) * (rng.random(8) < 0.5)
    hi = lo + scale * rng.uniform(1, 80, 8)
    _compare(scale * rng.uniform(-10, 60, (2, n, 8)), _bases(rng, n), lo, hi)


def test_compiled_kernel_on_craft_poses_matches_numpy(craft) -> None:
    from cdpr_ws.feasibility import decomposed_statics

    x = random_poses(craft, 2000, seed=4)
    _, _, tau_p, nb, ok = decomposed_statics(craft, x)
    assert ok.all()
    sfw, _, _ = _compare(tau_p, nb, craft.t_min, craft.t_max)
    assert np.any(sfw >= 0) and np.any(sfw < 0)
    _compare(tau_p, nb, craft.t_min + 20.0, craft.t_max)


def test_no_compiler_falls_back_to_numpy_with_one_warning(craft, monkeypatch) -> None:
    x = random_poses(craft, 300, seed=9)
    with_c = classify_poses(craft, x)
    monkeypatch.setattr(polygon_kernel, "_STATE", {})
    monkeypatch.setattr("cdpr_ws.polygon_kernel.compile_c_source", lambda *a, **k: None)
    with pytest.warns(CodegenWarning, match="polygon kernel"):
        fallback = classify_poses(craft, x)
    np.testing.assert_allclose(fallback.margin_sfw, with_c.margin_sfw, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fallback.margin_rsfw, with_c.margin_rsfw, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(fallback.min_tension, with_c.min_tension, rtol=1e-9, atol=1e-9)
    with pytest.raises(InputError, match="kernel 'c'"):
        polygon_margins(np.zeros((1, 8)), _bases(np.random.default_rng(0), 1), craft.t_min,
                        craft.t_max, kernel="c")  # fmt: skip


def test_unknown_kernel_name_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match="numpy"):
        polygon_margins(
            np.zeros((1, 8)), np.zeros((1, 8, 2)), np.zeros(8), np.ones(8), kernel="fortran"
        )


@pytest.mark.parametrize("name", ["craft", "asym"])
def test_workspace_is_the_same_with_either_kernel(name, craft, asym, monkeypatch) -> None:
    from cdpr_ws import feasibility, workspace

    robot = craft if name == "craft" else asym
    grid = workspace.Grid.default(robot, 0.25)
    assert workspace.closed_form_chunk() == workspace.POSES_PER_CHUNK
    fast = workspace.compute_workspace(robot, grid, workers=2)
    monkeypatch.setattr(feasibility, "DEFAULT_KERNEL", "numpy")
    assert workspace.closed_form_chunk() == workspace.NUMPY_POSES_PER_CHUNK
    ref = workspace.compute_workspace(robot, grid, workers=2)
    assert fast.kinds == ref.kinds
    assert fast.count("sfw") > 0
    for k in ref.kinds:
        np.testing.assert_array_equal(fast.masks[k], ref.masks[k], err_msg=k)
        np.testing.assert_allclose(fast.margins[k], ref.margins[k], rtol=1e-6, err_msg=k)
    np.testing.assert_array_equal(fast.releasable, ref.releasable)
    np.testing.assert_allclose(fast.min_tension, ref.min_tension, rtol=1e-6)


def _lp_lambda_margin(tau_p, nb, lo, hi, keep=None):
    """max t over lambda: lo + t <= tau_p + N lambda <= hi - t on the rows ``keep``
    (all by default), by scipy's HiGHS; -inf when infeasible."""
    from scipy.optimize import linprog

    rows = np.arange(len(tau_p)) if keep is None else np.asarray(keep)
    n, tp, l_, h_ = nb[rows], tau_p[rows], lo[rows], hi[rows]
    ones = np.ones((len(rows), 1))
    a_ub = np.vstack([np.hstack([n, ones]), np.hstack([-n, ones])])
    b_ub = np.concatenate([h_ - tp, tp - l_])
    res = linprog([0, 0, -1], A_ub=a_ub, b_ub=b_ub, bounds=[(None, None)] * 3, method="highs")
    return -res.fun if res.status == 0 else -np.inf


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_par=st.integers(3, 5))
def test_margins_with_exactly_parallel_null_space_rows_match_an_lp(seed, n_par) -> None:
    """Rows of N that are parallel (symmetric poses of symmetric robots: IPAnema 1 at
    (0.5, 0.5, 0)) make triples whose cross products are round-off; their quotient once
    gave a margin 1.7 N below the LP's. Both kernels must match the LP."""
    rng = np.random.default_rng(seed)
    m = 8
    d = rng.normal(size=2)
    raw = rng.normal(size=(m, 2))
    raw[:n_par] = rng.uniform(-2, 2, size=(n_par, 1)) * d  # exactly parallel rows
    q = np.linalg.qr(raw)[0]  # orthonormal columns; rows stay parallel to round-off
    nb = q[None]
    lo, hi = np.zeros(m), np.full(m, 720.0)
    tau_p = rng.uniform(-50, 400, size=(1, m))
    ref = _lp_lambda_margin(tau_p[0], q, lo, hi)
    for kernel in ("c", "numpy"):
        sfw = polygon_margins(tau_p, nb, lo, hi, kernel=kernel)[0]
        if np.isfinite(ref):
            assert sfw[0] == pytest.approx(ref, abs=1e-6), kernel
        else:
            assert sfw[0] < 0, kernel
