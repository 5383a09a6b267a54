"""Adaptive refinement beyond the uniform grid's size limit: packed classes whose masks
and counts are the refinement's, and a grid limit that only --adaptive lifts."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_ws import load_robot
from cdpr_ws.cli import main
from cdpr_ws.errors import InputError
from cdpr_ws.refine import PackedMasks, refine_classes, refine_workspace
from cdpr_ws.workspace import ADAPTIVE_MAX_POINTS, MAX_POINTS, Grid


def test_packed_masks_are_the_refinement_s_masks_and_counts() -> None:
    rng = np.random.default_rng(1)
    centres = rng.uniform(0, 20, size=(3, 3))

    def classify(ijk):
        d = np.linalg.norm(ijk[None, :, :] - centres[:, None, :], axis=2)
        return 6.0 - d  # three balls of radius 6 (in index units)

    shape = (21, 18, 23)
    masks, _, _ = refine_classes(shape, classify, 3, levels=2, finest=1, band=0.1)
    codes, _, _ = refine_classes(shape, classify, 3, levels=2, finest=1, band=0.1, packed=True)
    for keep in (True, False):
        packed = PackedMasks(codes, ["a", "b", "c"], keep=keep)
        assert list(packed) == ["a", "b", "c"]
        for q, k in enumerate(packed):
            np.testing.assert_array_equal(packed[k], masks[q])
            assert packed.count(k) == np.count_nonzero(masks[q]) > 0
    with pytest.raises(KeyError):
        PackedMasks(codes, ["a", "b", "c"], keep=True)["d"]


def test_only_an_adaptive_grid_may_exceed_the_uniform_limit(capsys) -> None:
    craft = load_robot("craft")
    with pytest.raises(InputError, match=r"more than the maximum 5e\+07.*--adaptive"):
        Grid.default(craft, 0.005)
    big = Grid.default(craft, 0.005, max_points=ADAPTIVE_MAX_POINTS)
    assert big.n_points > MAX_POINTS
    # --out would save dense masks: refused in one line, exit 2
    code = main(["workspace", "--step", "0.005", "--adaptive", "5", "--out", "x"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out saves one mask per kind" in err[0]


def test_a_refinement_s_volumes_come_from_the_packed_counts() -> None:
    craft = load_robot("craft")
    grid = Grid.default(craft, 0.1)
    ref = refine_workspace(craft, grid, ["sfw", "rsfw_2"], levels=2)
    assert isinstance(ref.result.masks, PackedMasks)
    for k in ("sfw", "rsfw_2"):
        assert ref.result.count(k) == np.count_nonzero(ref.result.mask(k))
        assert ref.volume(k) == ref.result.count(k) * grid.cell_volume
