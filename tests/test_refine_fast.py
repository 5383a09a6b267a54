"""The fast bookkeeping of the adaptive refinement (cdpr_ws.refine) against the code it
replaced, kept here verbatim as the reference: the same classes, the same points
classified, the same stats, on random sets, grids, levels and bands."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr_ws import refine

from .test_refine import _blobs, _counting


# ------------------------------------------------------------------ the reference
def _bottom_reference(
    classify: Callable[[np.ndarray], np.ndarray],
    lat: list[np.ndarray],
    cells: np.ndarray,
    corner_codes: np.ndarray,
    corner_rows: np.ndarray,
    margin: np.ndarray,
    evaluated: np.ndarray,
    writes: list[tuple[np.ndarray, np.ndarray]],
    bits: np.ndarray,
    tol: float,
    band: float,
) -> int:
    """Classes of the unclassified points held by the mixed cells (K, 3) of the finest
    level ``lat``: in each set in which a cell's 8 corners (codes and margin columns,
    (8, K)) agree, their class; in each other one, the sign of the trilinear
    interpolation v of the corners' margins [N], unless |v + tol| <= band * (the
    spread of those 8 margins) in one of them, or a margin is not finite: then the
    point is classified. Appends to ``writes``, marks ``evaluated``; returns the number
    of points classified."""
    if not len(cells):
        return 0
    n_kinds = len(bits)
    both = np.bitwise_and.reduce(corner_codes, axis=0)
    mix = both ^ np.bitwise_or.reduce(corner_codes, axis=0)  # sets the corners disagree in
    # the points each cell holds, not classified yet
    lo = [lat[a][cells[:, a]] for a in range(3)]
    width = [
        np.maximum(lat[a][np.minimum(cells[:, a] + 1, len(lat[a]) - 1)] - lo[a], 1)
        for a in range(3)
    ]
    held = [refine._held(lat[a])[cells[:, a]] for a in range(3)]
    steps = np.arange(max(int(h.max()) for h in held))
    fits = [steps[None, :] < h[:, None] for h in held]  # (K, steps)
    k, ox, oy, oz = np.nonzero(
        fits[0][:, :, None, None] & fits[1][:, None, :, None] & fits[2][:, None, None, :]
    )
    ijk = np.stack([lo[0][k] + ox, lo[1][k] + oy, lo[2][k] + oz], axis=1)
    keep = ~evaluated[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    k, ijk = k[keep], ijk[keep]
    if not len(k):
        return 0
    t = [(ijk[:, a] - lo[a][k]) / width[a][k] for a in range(3)]
    # one entry per (cell, set the cell is mixed in), in cell order
    pair_cell, pair_set = np.nonzero((mix[:, None] & bits[None, :]) != 0)
    per_cell = np.bincount(pair_cell, minlength=len(cells))  # >= 1: the cells are mixed
    first = np.cumsum(per_cell) - per_cell
    corner = margin[pair_set[None, :], corner_rows[:, pair_cell]]  # (8, pairs)
    with np.errstate(invalid="ignore"):  # inf - inf: nan, a margin not finite
        spread = corner.max(axis=0) - corner.min(axis=0)
    # one entry per (point, set its cell is mixed in), in point order
    reps = per_cell[k]
    starts = np.cumsum(reps) - reps
    point = np.repeat(np.arange(len(k)), reps)
    pair = np.repeat(first[k], reps) + np.arange(len(point)) - np.repeat(starts, reps)
    v = np.zeros(len(point))
    with np.errstate(invalid="ignore"):  # a margin not finite: v or the band is nan
        for c, (dx, dy, dz) in enumerate(np.ndindex(2, 2, 2)):
            w = (t[0] if dx else 1 - t[0]) * (t[1] if dy else 1 - t[1]) * (t[2] if dz else 1 - t[2])
            v += w[point] * corner[c, pair]
        near = ~(np.abs(v + tol) > band * spread[pair])  # nan compares False: near
    exact = np.logical_or.reduceat(near, starts)
    inside = np.where(v >= -tol, bits[pair_set[pair]], bits.dtype.type(0))
    codes = both[k] | np.bitwise_or.reduceat(inside, starts)
    writes.append((ijk[~exact], codes[~exact]))
    todo = ijk[exact]
    if len(todo):
        values = np.asarray(classify(todo), dtype=float).reshape(n_kinds, len(todo))
        writes.append((todo, refine._pack(values >= -tol, bits)))
        evaluated[todo[:, 0], todo[:, 1], todo[:, 2]] = True
    return len(todo)


def _reference(classify, lat, cells, codes, rows, margin, evaluated, fine, writes, *rest):
    """The reference in the place of today's ``_bottom``, whose interpolated points go
    into ``fine`` (the reference's go to ``writes``, applied on top of it)."""
    return _bottom_reference(classify, lat, cells, codes, rows, margin, evaluated, writes, *rest)


# ------------------------------------------------------------------ the comparison
def _both(monkeypatch, shape, fun, n_kinds, **kw):
    out = []
    for bottom in (refine._bottom, _reference):
        with monkeypatch.context() as mp:
            mp.setattr(refine, "_bottom", bottom)
            classify, seen = _counting(fun)
            codes, evaluated, stats = refine.refine_classes(
                shape, classify, n_kinds, packed=True, **kw
            )
            asked = np.concatenate(seen) if seen else np.zeros((0, 3), dtype=int)
            out.append((codes, evaluated, stats, asked))
    return out


def _check(fast, ref) -> None:
    np.testing.assert_array_equal(fast[0], ref[0])
    np.testing.assert_array_equal(fast[1], ref[1])
    assert fast[2] == ref[2]
    # the same points asked for (in any order), each once
    a, b = (np.unique(x[3], axis=0) for x in (fast, ref))
    np.testing.assert_array_equal(a, b)
    assert len(fast[3]) == len(a)


@settings(max_examples=60, deadline=None)
@given(
    _blobs(),
    st.integers(1, 4),
    st.integers(1, 3),
    st.sampled_from([0.0, 0.05, 0.1, 0.5, 3.0]),
    st.sampled_from([0.0, 1e-9, 0.3]),
)
def test_the_bottom_level_is_the_reference_s(case, levels, finest, band, tol) -> None:
    shape, n_kinds, fun = case
    finest = min(finest, levels)
    assert refine._interp_kernel() is not None  # the compiled loop is under test
    for compiled in (True, False):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(refine, "INTERP_KERNEL", compiled)
            fast, ref = _both(
                mp, shape, fun, n_kinds, levels=levels, finest=finest, tol=tol, band=band
            )
        _check(fast, ref)


def test_the_bottom_level_in_small_batches_and_with_margins_not_finite(monkeypatch) -> None:
    # batches of a few cells (the batch boundaries), and corner margins inf and nan
    monkeypatch.setattr(refine, "BOTTOM_ENTRIES", 200)
    monkeypatch.setattr(refine, "BOTTOM_CELLS", 7)
    shape = (29, 17, 22)
    centre = np.array([12.3, 8.1, 10.7])

    def fun(ijk: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(ijk - centre, axis=1)
        a = 7.5 - d
        b = np.where(ijk[:, 0] > 20, np.inf, 0.4 * ijk[:, 1] - 3.3)
        c = np.where((ijk[:, 2] % 5) == 0, np.nan, 6.0 - np.abs(ijk[:, 0] - 14.2))
        return np.array([a, b, c])

    for compiled in (True, False):
        monkeypatch.setattr(refine, "INTERP_KERNEL", compiled)
        for finest, band in ((1, 0.1), (2, 0.0), (2, 0.3), (3, 0.1)):
            _check(*_both(monkeypatch, shape, fun, 3, levels=3, finest=finest, tol=0.0, band=band))
