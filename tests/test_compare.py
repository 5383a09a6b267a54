"""cdpr_ws.compare and ``cdpr-ws compare``: two workspaces side by side, checked against
point sets built independently from each result's own point positions."""

from __future__ import annotations

import doctest
import json

import numpy as np
import pytest

import cdpr_ws.compare
from cdpr_ws.cli import main
from cdpr_ws.compare import PARTS, compare_results, compare_workspaces
from cdpr_ws.errors import InputError
from cdpr_ws.workspace import Grid, compute_workspace

STEP = 0.25


@pytest.fixture(scope="module")
def pair(craft_module):
    """CRAFT on a box, and a lower t_max on a box shifted by whole steps (3 along x,
    -2 along z): the grids overlap in part and share a lattice."""
    robot = craft_module
    box_a = (0.5, 3.0, 0.5, 3.5, 0.25, 2.0)
    box_b = (0.5 + 3 * STEP, 3.5, 0.5, 3.5, 0.25 - 2 * STEP, 1.5)
    a = compute_workspace(robot, Grid.from_box(box_a, STEP), "all", codegen=False)
    b = compute_workspace(
        robot.with_bounds(t_max=65.0), Grid.from_box(box_b, STEP), "all", codegen=False
    )
    return a, b


@pytest.fixture(scope="module")
def craft_module():
    from cdpr_ws import load_robot

    return load_robot("craft")


def _keys(res, kind):
    return {tuple(k) for k in np.round(res.points(kind) / STEP).astype(int).tolist()}


@pytest.mark.parametrize("kind", ["sfw", "rsfw_3", "release_safe"])
def test_pointwise_parts_match_the_point_sets(pair, kind):
    a, b = pair
    ka, kb = _keys(a, kind), _keys(b, kind)
    comp = compare_results(a, b, kind, "A", "B")
    want = {"only_a": ka - kb, "only_b": kb - ka, "both": ka & kb}
    for part in PARTS:
        assert comp.count(part) == len(want[part]), part
        got = {tuple(k) for k in np.round(comp.points(part) / STEP).astype(int).tolist()}
        assert got == want[part], part
    assert comp.volume("both") == pytest.approx(len(ka & kb) * STEP**3)


def test_workspace_rows(pair):
    a, b = pair
    comp = compare_workspaces(a, b)
    assert comp.pointwise is None
    assert comp.kinds == a.kinds
    for row in comp.rows:
        assert row.volume_a == pytest.approx(a.count(row.kind) * STEP**3)
        assert row.volume_b == pytest.approx(b.count(row.kind) * STEP**3)
        assert row.difference == pytest.approx(row.volume_b - row.volume_a)
        assert row.fraction_a == pytest.approx(a.count(row.kind) / a.count("sfw"))
        # the parts partition each volume
        assert row.only_a + row.both == pytest.approx(row.volume_a)
        assert row.only_b + row.both == pytest.approx(row.volume_b)
    assert comp.row("sfw").ratio == pytest.approx(b.count("sfw") / a.count("sfw"))
    with pytest.raises(InputError, match="nope"):
        comp.row("nope")


def test_other_step_compares_volumes_only(pair, craft_module):
    a, _ = pair
    c = compute_workspace(craft_module, Grid.from_box((0.5, 3, 0.5, 3.5, 0.2, 2), 0.3), "sfw")
    comp = compare_workspaces(a, c, name_a="A", name_b="C")
    assert "step 0.3 m differs" in comp.pointwise
    sfw = comp.row("sfw")
    assert sfw.volume_b == pytest.approx(c.count("sfw") * 0.3**3)
    assert sfw.only_a is None and sfw.both is None
    # sets only in A have no B side
    assert comp.row("rsfw_1").volume_b is None and comp.row("rsfw_1").difference is None
    with pytest.raises(InputError, match="step"):
        compare_results(a, c, "sfw", "A", "C")
    with pytest.raises(InputError, match="no set 'pinv'"):
        compare_results(a, c, "pinv", "A", "C")


def test_offset_lattice_is_refused(pair, craft_module):
    a, _ = pair
    c = compute_workspace(craft_module, Grid.from_box((0.6, 3, 0.5, 3.5, 0.25, 2), STEP), "sfw")
    assert "offset" in compare_workspaces(a, c, ["sfw"]).pointwise


def test_cli_compare(pair, tmp_path, capsys):
    a, b = pair
    a.save(tmp_path / "a")
    b.save(tmp_path / "b")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ref = compare_workspaces(a, b)
    assert [r["kind"] for r in out["rows"]] == list(ref.kinds)
    for got, want in zip(out["rows"], ref.rows, strict=True):
        assert got["volume_a"] == pytest.approx(want.volume_a)
        assert got["only_b"] == pytest.approx(want.only_b)
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--kinds", "sfw"]) == 0
    text = capsys.readouterr().out
    sfw_line = next(line for line in text.splitlines() if line.startswith("sfw "))
    assert f"{ref.row('sfw').volume_a:.4f}" in sfw_line
    assert f"{ref.row('sfw').difference:+.4f}" in sfw_line
    assert "rsfw_1" not in text


def test_cli_compare_errors(pair, tmp_path, capsys):
    a, _ = pair
    a.save(tmp_path / "a")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "missing" in err
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "a"), "--kinds", "nope"]) == 2
    assert "no set 'nope'" in capsys.readouterr().err


def test_doctest_and_viewer_reexport():
    result = doctest.testmod(cdpr_ws.compare)
    assert result.attempted > 0 and result.failed == 0
    from cdpr_ws_viz import compare as viz_compare

    assert viz_compare.compare_results is compare_results
