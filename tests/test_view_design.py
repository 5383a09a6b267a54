"""`cdpr-ws view --design DIR ID`: a sweep's or an optimisation's design opened with its
workspace and compared with the base robot's, through the viewer's Files comparison."""

from __future__ import annotations

import numpy as np
import pytest
import viser  # in the test extra: a missing viser is a failure, never a skip

from cdpr_ws.cli import main
from cdpr_ws.design import design_workspaces, evaluate_robot, load_spec, read_results
from cdpr_ws.workspace import load_workspace
from cdpr_ws_viz.session import ViewerContext, ViewerSession
from cdpr_ws_viz.workspace_store import WorkspaceStore

from .design_helpers import write_spec


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    path = write_spec(folder)
    out = folder / "sw"
    args = ["design", "sweep", str(path), "--out", str(out), "-n", "3", "--workers", "1"]
    assert main([*args, "--no-report"]) == 0
    return path, out


def test_a_design_s_workspace_and_the_base_s_are_its_rows(sweep) -> None:
    path, out = sweep
    spec = load_spec(path)
    row = read_results(out / "results.csv")[1]
    view = design_workspaces(out, row["id"])
    design, base = load_workspace(view.design_dir), load_workspace(view.base_dir)
    assert design.volume("sfw") == row["sfw"] and design.volume("rsfw_3") == row["rsfw_3"]
    assert base.volume("sfw") == evaluate_robot(spec, spec.base)["sfw"]
    assert design.robot_digest == view.robot.digest()
    stamp = (view.design_dir / "summary.json").stat().st_mtime_ns
    again = design_workspaces(out, "1")  # by index; the saved workspaces are kept
    assert again.row["id"] == row["id"]
    assert (view.design_dir / "summary.json").stat().st_mtime_ns == stamp


def test_the_viewer_opens_the_design_compared_with_the_base(sweep) -> None:
    _, out = sweep
    view = design_workspaces(out, "0")
    store = WorkspaceStore(view.robot)
    store.load(view.design_dir)
    ctx = ViewerContext(robot=view.robot, store=store, compare_with=str(view.base_dir))
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        session = ViewerSession(ctx, server.gui, server.scene)
        fp = session.files_panel
        assert fp.comparison is not None, fp.message.text
        rows = {r[0]: r for r in fp.compare_rows}
        a, b = load_workspace(view.design_dir), load_workspace(view.base_dir)
        assert int(rows["A: sfw"][1]) == a.count("sfw")
        assert int(rows["B: sfw"][1]) == b.count("sfw")
        both = np.count_nonzero(a.mask("sfw") & b.mask("sfw"))
        assert int(rows["both"][1]) == both
        session.close()
    finally:
        server.stop()


def test_view_design_errors_are_one_line(sweep, tmp_path, capsys) -> None:
    _, out = sweep
    cases = [
        (["view", "--design", str(out), "dnope", "--port", "0"], "no design 'dnope'"),
        (["view", "--design", str(tmp_path), "0", "--port", "0"], "not a design sweep"),
        (["view", "--design", str(out), "0", "--workspace", str(out)], "drop --robot"),
    ]
    for argv, named in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err


def test_an_optimisation_s_trial_opens_by_its_number(tmp_path) -> None:
    from cdpr_ws.design_optimize import optimize
    from cdpr_ws.executor import LocalExecutor

    spec = load_spec(write_spec(tmp_path))
    res = optimize(spec, "sfw", 2, tmp_path / "o", executor=LocalExecutor(1))
    view = design_workspaces(tmp_path / "o", "1")
    assert view.row["id"] == res.history[1]["id"]
    assert load_workspace(view.design_dir).volume("sfw") == res.history[1]["sfw"]
