"""The viewer (cdpr_ws_viz), driven through its GUI handles without a browser.

A session is built on ``server.gui`` / ``server.scene`` of a server bound to
127.0.0.1 on a free port; setting a handle's ``value`` runs its callbacks, as a browser
edit does. Expected values come from the library's public functions and from
independent formulas (scipy's rotation, matplotlib's colour map, the trapezoid written
out here), never from the viewer itself.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import viser  # in the test extra: a missing viser is a failure, never a skip
from scipy.spatial.transform import Rotation

from cdpr_ws.collision import tension_threshold
from cdpr_ws.polygon import feasibility_polygon
from cdpr_ws.tension import solve_tensions
from cdpr_ws_viz import colors
from cdpr_ws_viz.session import ViewerContext, ViewerSession
from cdpr_ws_viz.workspace_store import WorkspaceStore

PAPER_POSE = np.array([2.5, 3.0, 0.5, 0.0, 0.0, 0.0])  # paper section 6.2


@pytest.fixture(scope="module")
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def session(craft, server):
    ctx = ViewerContext(robot=craft, initial_pose=PAPER_POSE, store=WorkspaceStore(craft))
    s = ViewerSession(ctx, server.gui, server.scene)
    yield s
    s.close()


def expected_rgb(tau, t_min, t_max):
    """Viridis colour of each tension on [t_min, t_max], straight from matplotlib."""
    from matplotlib import colormaps

    frac = np.clip((tau - t_min) / (t_max - t_min), 0.0, 1.0)
    return np.round(colormaps["viridis"](frac)[:, :3] * 255.0)


def anchors(robot, pose):
    """B_i = p + R b_i, with R = Rz(yaw) Ry(pitch) Rx(roll) from scipy."""
    rot = Rotation.from_euler("xyz", pose[3:]).as_matrix()  # extrinsic x, then y, then z
    return pose[:3] + robot.b @ rot.T


def test_pose_slider_moves_cables_and_recolours_them(session, craft):
    scene = session.cables
    before_pts = scene.cables.points.copy()
    before_rgb = scene.state.rgb.copy()
    sliders = session.pose_panel.sliders
    sliders["x"].value = 1.6
    sliders["yaw"].value = 0.2
    sliders["roll"].value = -0.1
    pose = np.array([1.6, 3.0, 0.5, -0.1, 0.0, 0.2])
    np.testing.assert_allclose(session.pose_panel.pose(), pose)

    pts = scene.cables.points
    assert pts.shape == (craft.m, 2, 3)
    np.testing.assert_allclose(pts[:, 0], craft.a, atol=1e-6)  # exit points
    np.testing.assert_allclose(pts[:, 1], anchors(craft, pose), atol=1e-6)  # anchors moved
    assert np.abs(pts - before_pts).max() > 0.5

    ref = solve_tensions(craft, pose)
    assert ref.found[0]
    np.testing.assert_allclose(scene.state.tau, ref.tau[0], atol=1e-9)
    rgb = scene.state.rgb.astype(float)
    # colour map sampled at 256 levels: at most half a level off matplotlib's own value
    np.testing.assert_allclose(rgb, expected_rgb(ref.tau[0], craft.t_min, craft.t_max), atol=2.0)
    assert np.abs(rgb - before_rgb).max() > 5  # the colours changed with the tensions
    # the handle holds the same colours, linearised for three.js, at both segment ends
    sent = scene.cables.colors
    assert sent.shape == (craft.m, 2, 3)
    lin = ((rgb / 255.0 + 0.055) / 1.055) ** 2.4 * 255.0
    np.testing.assert_allclose(sent[:, 0], lin, atol=1.0)
    np.testing.assert_array_equal(sent[:, 0], sent[:, 1])

    # platform box at the pose
    np.testing.assert_allclose(scene.platform.position, pose[:3], atol=1e-9)
    q = Rotation.from_quat(np.roll(scene.platform.wxyz, -1))  # scipy is xyzw
    np.testing.assert_allclose(
        q.as_matrix(), Rotation.from_euler("xyz", pose[3:]).as_matrix(), atol=1e-9
    )


def test_cable_table_shows_tension_bounds_and_threshold(session, craft):
    session.pose_panel.sliders["y"].value = 2.0
    pose = session.pose_panel.pose()
    ref = solve_tensions(craft, pose)
    adm = tension_threshold(ref.tau[0], session.default_f_adm(), craft.cable.es_calibrated)
    rows = session.pose_panel.rows
    assert [r[0] for r in rows] == [str(i + 1) for i in range(craft.m)]  # cables 1..m
    for i, row in enumerate(rows):
        assert float(row[1]) == pytest.approx(ref.tau[0, i], abs=0.006)
        assert float(row[2]) == pytest.approx(craft.t_min[i], abs=0.06)
        assert float(row[3]) == pytest.approx(craft.t_max[i], abs=0.06)
        assert float(row[4]) == pytest.approx(adm[i], abs=0.006)
        assert float(row[4]) > float(row[1])
    assert "τ_adm [N]" in session.pose_panel.table.content
    # a new f_adm changes the thresholds, not the tensions
    session.pose_panel.f_adm.value = "5"
    adm5 = tension_threshold(ref.tau[0], 5.0, craft.cable.es_calibrated)
    for i, row in enumerate(session.pose_panel.rows):
        assert float(row[4]) == pytest.approx(adm5[i], abs=0.006)
        assert float(row[1]) == pytest.approx(ref.tau[0, i], abs=0.006)


def test_infeasible_pose_is_drawn_red(session, craft):
    sliders = session.pose_panel.sliders
    sliders["x"].value = 1.9
    sliders["y"].value = 2.1
    sliders["z"].value = 2.7  # just under the exit points: the cables pull sideways
    pose = session.pose_panel.pose()
    assert not solve_tensions(craft, pose).found[0]
    state = session.cables.state
    assert not state.found
    assert np.all(state.rgb == np.array(colors.INFEASIBLE_COLOR))
    assert "infeasible" in session.pose_panel.status.content
    assert all("infeasible" in r[5] for r in session.pose_panel.rows)
    sliders["z"].value = 0.8  # back to a feasible pose: the session goes on
    ref = solve_tensions(craft, session.pose_panel.pose())
    assert ref.found[0] and session.cables.state.found


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("9 3 0.5 0 0 0", "outside the frame"),
        ("2 3 -0.5 0 0 0", "outside the frame"),
        ("2 3 0.5 0 0", "6 numbers"),
        ("2 3 abc 0 0 0", "not a number"),
        ("2 3 0.5 0 0 2.0", "outside ±"),
    ],
)
def test_bad_typed_pose_gives_a_message_and_keeps_the_pose(session, text, expect):
    panel = session.pose_panel
    before = panel.pose()
    panel.pose_text.value = text
    panel.set_pose_button.value = True  # a click
    assert expect in panel.message.text
    assert panel.message.handle.visible
    np.testing.assert_array_equal(panel.pose(), before)
    panel.pose_text.value = "1.5 2.5 1.0 0 0.1 0"  # a good pose is then accepted
    panel.set_pose_button.value = True
    assert panel.message.text == ""
    np.testing.assert_allclose(panel.pose(), [1.5, 2.5, 1.0, 0, 0.1, 0])
    np.testing.assert_allclose(
        session.cables.cables.points[:, 1],
        anchors(session.robot, np.array([1.5, 2.5, 1.0, 0, 0.1, 0])),
        atol=1e-6,
    )


def _trapezoid(t, rise, hold, fall):
    """The paper's trapezoidal profile written out independently."""
    return np.interp(t, [0, rise, rise + hold, rise + hold + fall], [0, 1, 1, 0])


def test_release_time_slider_updates_polygon_and_cables(session, craft):
    rp = session.release_panel
    rp.cable.value = "1"
    rp.profile.value = "trapezoid"
    rp.rise.value, rp.hold.value, rp.fall.value, rp.dt.value = "0.2", "0.1", "0.2", "0.01"
    assert rp.plan(), rp.message.text
    assert rp.message.text == ""
    k = 0
    for t in (0.0, 0.09, 0.17, 0.25):
        rp.time.value = t
        s = _trapezoid(t, 0.2, 0.1, 0.2)
        hi = craft.t_max.copy()
        hi[k] = craft.t_max[k] - s * (craft.t_max[k] - craft.t_min[k])
        ref = feasibility_polygon(craft, PAPER_POSE, craft.t_min, hi)
        fig = rp.polygon_plot.figure
        traces = {tr.name: tr for tr in fig.data}
        # lambda* of the figure = the polygon's = the tension solver's
        lam = np.array([traces["lambda*"].x[0], traces["lambda*"].y[0]])
        np.testing.assert_allclose(lam, ref.lam, atol=1e-7)
        sol = solve_tensions(craft, PAPER_POSE, t_max=hi, method="polygon")
        np.testing.assert_allclose(lam, sol.lam[0], atol=1e-6)
        # the filled polygon has the polygon's vertices (closed ring)
        poly = traces["feasible polygon"]
        pts = np.column_stack([poly.x, poly.y])
        if ref.dimension == 2:
            np.testing.assert_allclose(pts[0], pts[-1])
            pts = pts[:-1]
        np.testing.assert_allclose(np.sort(pts, axis=0), np.sort(ref.vertices, axis=0), atol=1e-7)
        # every drawn constraint line lies on its line normal . lam = offset
        lines = {(ln.cable, ln.bound): ln for ln in ref.lines}
        for name, tr in traces.items():
            if name.startswith("cable "):
                _, c, b = name.split()
                ln = lines[(int(c), b)]
                xy = np.column_stack([tr.x, tr.y])
                np.testing.assert_allclose(xy @ ln.normal, ln.offset, atol=1e-6)
        assert "cable 1 max" in traces  # the released cable's moving line is in view
        # the 3-D cables show tau(t)
        np.testing.assert_allclose(session.cables.state.tau, sol.tau[0], atol=1e-6)
        assert session.shown == "release"
    # tension figure: tau_i(t) for every cable and the moving bound
    tf = {tr.name: tr for tr in rp.tension_plot.figure.data}
    assert {f"tau {i + 1}" for i in range(craft.m)} <= set(tf)
    tt = np.asarray(tf["t_max,k"].x)
    np.testing.assert_allclose(
        tf["t_max,k"].y, craft.t_max[0] * (1 - _trapezoid(tt, 0.2, 0.1, 0.2)), atol=1e-9
    )
    # at the end of the hold the released cable is slack: drawn grey
    rp.time.value = 0.3
    assert session.cables.state.tau[0] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_array_equal(session.cables.state.rgb[0], colors.SLACK_COLOR)
    # moving the pose drops the plan and shows the pose's tensions again
    session.pose_panel.sliders["z"].value = 0.6
    assert rp.trajectory is None and session.shown == "pose"


def test_infeasible_release_and_bad_values_give_messages(session, craft):
    rp = session.release_panel
    rp.rise.value = "0"
    assert not rp.plan()
    assert "rise" in rp.message.text
    rp.rise.value = "0.2"
    rp.dt.value = "0"
    assert not rp.plan()
    assert "dt" in rp.message.text
    rp.dt.value = "0.01"
    # a pose near a corner, feasible, but cable 1 cannot be released there
    session.pose_panel.set_pose(np.array([0.8, 0.8, 1.2, 0, 0, 0]))
    assert session.cables.state.found
    rp.cable.value = "1"
    assert rp.plan()  # planned, but not feasible to the end
    traj = rp.trajectory
    assert not traj.found_all
    assert "infeasible release" in rp.message.text and rp.message.level == "error"
    rp.time.value = float(traj.t[-1] * 0.5)
    i = traj.sample_at(rp.time.value)
    assert session.cables.state.found == bool(traj.found[i])
    # partial release stays feasible and says so
    rp.partial.value = True
    assert rp.plan()
    assert rp.trajectory.samples_feasible and rp.trajectory.outcome == "partial"
    assert not rp.trajectory.found_all  # a partial release is not the full release
    assert "partial release" in rp.message.text and rp.message.level != "error"


def test_play_advances_the_time_slider(session):
    rp = session.release_panel
    rp.speed.value = "10"
    assert rp.plan()
    rp.play_button.value = True  # click: play
    deadline = time.monotonic() + 20.0
    while rp.time.value < rp.trajectory.t[-1] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert rp.time.value == pytest.approx(rp.trajectory.t[-1])
    rp.stop()


def test_colour_scale_and_legend(craft):
    tau = np.array([0.0, 0.2, 10.0, 40.0, 79.0, 80.0, 100.0, 5.0])
    rgb = colors.tension_colors(tau, craft.t_min, craft.t_max, True)
    np.testing.assert_array_equal(rgb[0], colors.SLACK_COLOR)
    np.testing.assert_array_equal(rgb[1], colors.SLACK_COLOR)
    np.testing.assert_allclose(rgb[2:].astype(float), expected_rgb(tau[2:], 0.0, 80.0), atol=2.0)
    bad = colors.tension_colors(np.full(8, np.nan), craft.t_min, craft.t_max, False)
    assert np.all(bad == np.array(colors.INFEASIBLE_COLOR))
    html = colors.legend_html(craft.t_min, craft.t_max)
    assert "linear-gradient" in html and ">80<" in html and "slack" in html


# ---------------------------------------------------------------- workspace tab
def _shell(mask):
    """Points of a 3-D mask with a 6-neighbour outside it (or off the grid)."""
    p = np.pad(mask, 1)
    inner = p[1:-1, 1:-1, 1:-1].copy()
    for ax in range(3):
        for d in (-1, 1):
            inner &= np.roll(p, d, axis=ax)[1:-1, 1:-1, 1:-1]
    return mask & ~inner


def _wait(store, timeout=120.0):
    store.wait(timeout)  # joins the thread: its result event has reached every tab
    deadline = time.monotonic() + timeout
    while store.running and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not store.running, "the workspace computation did not finish"


def test_workspace_compute_button_runs_in_background_then_layers_toggle(session, craft):
    import threading

    from cdpr_ws.workspace import Grid, compute_workspace

    wp = session.workspace_panel
    store = session.context.store
    assert all(cb.disabled for cb in wp.toggles.values())  # nothing to show yet
    # hold the computation at its first progress report, to show the server is free
    gate = threading.Event()
    reported = threading.Event()

    def hold(event):
        if event == "progress" and store.running and store.progress > 0:
            reported.set()
            gate.wait(30)

    store.subscribe(hold)
    wp.step.value = "0.25"
    assert wp.compute()
    assert reported.wait(60), "no progress report"
    assert store.running and wp.compute_button.disabled
    assert not wp.compute()  # one computation at a time
    assert "already running" in wp.message.text
    session.pose_panel.sliders["x"].value = 2.0  # the GUI still answers
    np.testing.assert_allclose(session.cables.state.pose[0], 2.0)
    gate.set()
    store.unsubscribe(hold)
    _wait(store)
    assert store.error == ""
    assert wp.progress.value == pytest.approx(100.0)
    assert not wp.compute_button.disabled

    ref = compute_workspace(craft, Grid.default(craft, step=0.25))
    rows = {r[0]: r for r in wp.rows}
    assert set(rows) == {"sfw", "pinv", *(f"rsfw_{k}" for k in range(1, 9)), "release_safe"}
    for kind, row in rows.items():
        assert int(row[1]) == int(ref.mask(kind).sum())
        assert float(row[2]) == pytest.approx(ref.mask(kind).sum() * 0.25**3, abs=6e-4)
        assert float(row[3]) == pytest.approx(
            ref.mask(kind).sum() / ref.mask("sfw").sum(), abs=6e-4
        )

    # toggling a layer shows it, untoggling hides it
    assert wp.node("sfw") is None
    wp.toggles["sfw"].value = True
    node = wp.node("sfw")
    assert node is not None and node.visible
    g = ref.grid
    want = g.box_min + g.step * np.argwhere(_shell(ref.mask("sfw")))
    np.testing.assert_allclose(
        np.sort(node.points, axis=0), np.sort(want, axis=0).astype(np.float32), atol=1e-5
    )
    wp.toggles["sfw"].value = False
    assert not node.visible
    # rsfw_k with the cable selector
    wp.toggles["rsfw_k"].value = True
    wp.rsfw_cable.value = "3"
    n3 = wp.node("rsfw_k")
    want3 = g.box_min + g.step * np.argwhere(_shell(ref.mask("rsfw_3")))
    assert n3.visible and n3.points.shape == want3.shape
    wp.rsfw_cable.value = "5"
    assert not n3.visible and wp.node("rsfw_k").visible
    # semi-transparent marching-cubes mesh
    wp.style.value = "mesh"
    mesh_node = wp.node("rsfw_k")
    mesh = ref.mesh("rsfw_5")
    assert mesh_node.visible and 0 < mesh_node.opacity < 1
    np.testing.assert_allclose(mesh_node.vertices, mesh.vertices, atol=1e-5)
    assert not wp.nodes[("rsfw_k", "rsfw_5", "points")].visible


def test_workspace_loaded_from_a_folder(craft, asym, server, tmp_path):
    from cdpr_ws.errors import InputError
    from cdpr_ws.workspace import Grid, compute_workspace

    res = compute_workspace(craft, Grid.default(craft, step=0.3), kinds=["sfw", "pinv", "rsfw_2"])
    res.save(tmp_path / "ws")
    store = WorkspaceStore(craft)
    store.load(tmp_path / "ws")
    s = ViewerSession(ViewerContext(robot=craft, store=store), server.gui, server.scene)
    try:
        wp = s.workspace_panel
        assert "loaded from" in wp.source.content
        assert [r[0] for r in wp.rows] == ["sfw", "pinv", "rsfw_2"]
        assert int(wp.rows[1][1]) == int(res.mask("pinv").sum())
        assert wp.toggles["release_safe"].disabled  # not in the file
        wp.toggles["pinv"].value = True
        assert wp.node("pinv").visible
        assert wp.toggles["rsfw_k"].disabled  # cable 1 selected, only rsfw_2 saved
        wp.rsfw_cable.value = "2"
        assert not wp.toggles["rsfw_k"].disabled
        wp.toggles["rsfw_k"].value = True
        assert wp.node("rsfw_k").visible
        wp.step.value = "0"
        assert not wp.compute()
        assert "step" in wp.message.text
    finally:
        s.close()
    with pytest.raises(InputError, match="computed for robot"):
        WorkspaceStore(asym).load(tmp_path / "ws")


# ---------------------------------------------------------------- CLI
@pytest.mark.parametrize(
    ("argv", "expect"),
    [
        (["--port", "70000"], "--port"),
        (["--pose", "9", "9", "9", "0", "0", "0"], "outside the frame"),
        (["--pose", "1", "2", "x", "0", "0", "0"], "not a number"),
        (["--workspace", "no/such/folder"], "no/such/folder"),
        (["--robot", "nosuchrobot"], "unknown robot"),
    ],
)
def test_view_cli_rejects_bad_arguments(argv, expect, capsys):
    from cdpr_ws.cli import main

    assert main(["view", *argv]) == 2
    err = capsys.readouterr().err
    assert expect in err and err.count("\n") == 1


def test_release_over_the_iso_transient_limit_warns(session):
    rp = session.release_panel
    rp.rise.value, rp.hold.value = "0.4", "0.3"  # 0.7 s > 500 ms (ISO/TS 15066)
    assert rp.plan()
    assert rp.message.level == "warning" and "ISO/TS 15066" in rp.message.text


def test_bad_threshold_input_gives_a_message(session):
    panel = session.pose_panel
    panel.es.value = "0"  # ES must be > 0
    assert "τ_adm not computed" in panel.message.text
    assert all(r[4] == "–" for r in panel.rows)  # no thresholds shown
    assert session.cables.state.found  # the tensions are still shown
    panel.es.value = "625"
    panel.sliders["x"].value = 2.4
    assert panel.message.text == "" and all(r[4] != "–" for r in panel.rows)


# ---------------------------------------------------------------- issue 15
@pytest.fixture(scope="module")
def ws_all(craft):
    """CRAFT's workspace at a 0.25 m step, every kind and the release map."""
    from cdpr_ws.workspace import Grid, compute_workspace

    return compute_workspace(craft, Grid.default(craft, step=0.25))


@pytest.fixture
def shown(session, ws_all):
    """The session with ``ws_all`` in its store."""
    session.context.store.show(ws_all, "given by the test")
    return session


def _cmap(name, frac):
    from matplotlib import colormaps

    return np.round(colormaps[name](np.clip(frac, 0, 1))[:, :3] * 255.0)


def test_layer_colours_reach_viser_as_the_palette(shown, ws_all):
    # the documented palette, written out (docs/viewer.md), not read from the code
    want = {
        "sfw": (44, 160, 44),
        "pinv": (31, 119, 180),
        "rsfw_k": (255, 127, 14),
        "release_safe": (148, 103, 189),
    }
    from cdpr_ws.palette import LAYER_COLORS

    assert want == LAYER_COLORS
    import dataclasses

    # CRAFT's release-safe set is empty; give it points so that it is drawn
    masks = dict(ws_all.masks, release_safe=ws_all.masks["pinv"])
    shown.context.store.show(dataclasses.replace(ws_all, masks=masks), "test")
    wp = shown.workspace_panel
    for layer, rgb in want.items():
        wp.toggles[layer].value = True
        for style in ("points", "mesh"):
            wp.style.value = style
            node = wp.node(layer)
            assert node is not None and node.visible, (layer, style)
            if style == "points":
                # viser draws point colours as given: sRGB in, no linearisation
                np.testing.assert_array_equal(np.asarray(node.colors).reshape(-1, 3)[0], rgb)
            else:
                assert tuple(int(v) for v in node.color) == rgb
                assert node.opacity == pytest.approx(0.35)
        wp.toggles[layer].value = False
    # the mesh opacity slider sets every mesh's opacity
    wp.toggles["sfw"].value = True
    wp.style.value = "mesh"
    wp.opacity.value = 0.8
    assert wp.node("sfw").opacity == pytest.approx(0.8)


def test_release_map_layer_colours_points_by_count_and_min_tension(shown, ws_all, craft):
    wp = shown.workspace_panel
    assert not wp.toggles["release_map"].disabled
    wp.toggles["release_map"].value = True
    node = wp.node("release_map")
    assert node.visible and wp.map_legend.visible
    sfw = ws_all.mask("sfw")
    sel = _shell(sfw)
    g = ws_all.grid
    pts = g.box_min + g.step * np.argwhere(sel)
    np.testing.assert_allclose(node.points, pts.astype(np.float32), atol=1e-5)
    count = ws_all.releasable[sel].astype(float)
    assert len(set(count)) >= 3  # several classes on the map
    np.testing.assert_allclose(node.colors, _cmap("viridis", count / craft.m), atol=1.5)
    # one legend swatch per count 0..m
    for c in range(craft.m + 1):
        assert f"</span>{c}</span>" in wp.map_legend.content
    # min_tension_k of cable 3, continuous in N, magma_r over [0, t_max,3]
    wp.rsfw_cable.value = "3"
    wp.map_mode.value = "min_tension_k"
    node3 = wp.node("release_map")
    assert node3.visible and not node.visible
    low = ws_all.min_tension[2][sel]
    good = np.isfinite(low)
    np.testing.assert_allclose(node3.points, pts[good].astype(np.float32), atol=1e-5)
    # a 256-level table of a steep map: at most half a level (3 units) off
    np.testing.assert_allclose(node3.colors, _cmap("magma_r", low[good] / craft.t_max[2]), atol=3.0)
    assert "min_tension_3" in wp.map_legend.content and "[N]" in wp.map_legend.content


def test_capacity_margin_map_and_geometry_compute(session, craft):
    """A result with the capacity kind colours the SFW points by the capacity margin
    (magma_r over [0, the largest margin]); the compute box asks for the geometry kinds."""
    from cdpr_ws.capacity import capacity_margin
    from cdpr_ws.workspace import Grid, compute_workspace

    grid = Grid.default(craft, step=0.3)
    res = compute_workspace(craft, grid, ["all", "capacity", "interference_free"])
    session.context.store.show(res, "given by the test")
    wp = session.workspace_panel
    wp.toggles["release_map"].value = True
    wp.map_mode.value = "capacity margin"
    node = wp.node("release_map")
    assert node is not None and node.visible
    sel = _shell(res.mask("sfw"))
    ref = capacity_margin(craft, grid.poses()).margin.reshape(grid.shape)  # independent
    top = ref[res.mask("sfw")].max()
    np.testing.assert_allclose(node.colors, _cmap("magma_r", ref[sel] / top), atol=3.0)
    assert "capacity margin" in wp.map_legend.content and "[N]" in wp.map_legend.content
    # interference_free is offered as an "other set"
    assert "interference_free" in wp.other_kind.options
    # the compute box: the store is started with the geometry kinds
    started = []
    wp.store.start = lambda g, kinds=None, owner="", **_sets: started.append(kinds) or True
    wp.geometry.value = True
    assert wp.compute()
    assert started and {"all", "capacity", "interference_free"} <= set(started[-1])


def test_slice_tool_cross_section_hide_and_translucent(shown, ws_all):
    wp = shown.workspace_panel
    g = ws_all.grid
    wp.toggles["rsfw_k"].value = True
    wp.rsfw_cable.value = "2"
    mask = ws_all.mask("rsfw_2")
    wp.slice_axis.value = "z"
    nz = g.shape[2]
    assert wp.slice_at.min == pytest.approx(g.box_min[2])
    assert wp.slice_at.max == pytest.approx(g.box_min[2] + g.step * (nz - 1))
    iz = nz // 2
    z = float(g.box_min[2] + g.step * iz)
    wp.slice_at.value = z + 0.3 * g.step  # nearest grid plane: iz
    wp.slice_mode.value = "cross-section"
    node = wp.node("rsfw_k")
    # every point of the set in that plane, interior included
    want = g.box_min + g.step * np.argwhere(mask[:, :, iz : iz + 1])
    want[:, 2] = z
    assert node.visible and len(node.points) == int(mask[:, :, iz].sum()) > 0
    np.testing.assert_allclose(np.sort(node.points, axis=0), np.sort(want, axis=0), atol=1e-5)
    # hide beyond: the part up to the plane, closed by the cut face
    wp.slice_mode.value = "hide beyond"
    near = mask.copy()
    near[:, :, iz + 1 :] = False
    want = g.box_min + g.step * np.argwhere(_shell(near))
    pts = wp.node("rsfw_k").points
    assert pts[:, 2].max() == pytest.approx(z, abs=1e-5)
    np.testing.assert_allclose(np.sort(pts, axis=0), np.sort(want, axis=0), atol=1e-5)
    # translucent beyond: the far side as a faint surface above the plane
    wp.slice_mode.value = "translucent beyond"
    far = wp.far_node("rsfw_k")
    assert far is not None and far.visible and far.opacity < 0.2
    assert np.asarray(far.vertices)[:, 2].min() > z
    # moving the slider replaces the nodes, it does not pile them up
    for k in range(nz):
        wp.slice_at.value = float(g.box_min[2] + g.step * k)
    assert len(wp.nodes) <= 2
    wp.slice_axis.value = "off"
    assert len(wp.node("rsfw_k").points) == int(_shell(mask).sum())


def test_an_empty_layer_says_so(session, ws_all):
    import dataclasses

    masks = dict(ws_all.masks, release_safe=np.zeros_like(ws_all.masks["sfw"]))
    empty = dataclasses.replace(ws_all, masks=masks)
    session.context.store.show(empty, "test")
    wp = session.workspace_panel
    wp.toggles["release_safe"].value = True
    assert "release_safe has 0 points" in wp.message.text
    wp.toggles["release_safe"].value = False
    assert wp.message.text == ""


def test_a_computation_in_one_tab_is_announced_in_the_others(craft, server, ws_all):
    store = WorkspaceStore(craft)
    store.show(ws_all, "given")
    ctx = ViewerContext(robot=craft, store=store)
    a = ViewerSession(ctx, server.gui, server.scene, label="tab A")
    b = ViewerSession(ctx, server.gui, server.scene, label="tab B")
    try:
        a.workspace_panel.step.value = "0.5"
        assert a.workspace_panel.compute()
        _wait(store)
        assert "tab A replaced the workspace" in b.workspace_panel.message.text
        src = b.workspace_panel.source.content
        assert "computed by tab A:" in src and src.count("step 0.5 m") == 1, src
        assert a.workspace_panel.message.text == ""  # no notice for its own computation
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("1e9", "step = 1e9 m is outside [0.005, 1] m"),
        ("0.001", "step = 0.001 m is outside [0.005, 1] m"),
        # kept as typed (not 0.01 or 0), then too many points, with the GUI's own limit
        ("0.005", "step = 0.005 m gives 344120076 grid points on the default box (at most 6000000"),
        ("abc", "'abc' is not a number"),
        ("nan", "not a finite number"),
    ],
)
def test_step_field_bounds(session, text, expect):
    wp = session.workspace_panel
    wp.step.value = text
    assert not wp.compute()
    assert expect in wp.message.text
    assert not session.context.store.running and session.context.store.result is None


def test_release_fields_keep_typed_precision_and_bounds(session):
    rp = session.release_panel
    rp.rise.value, rp.hold.value, rp.fall.value = "0.01", "0", "0.01"
    rp.dt.value = "1e-4"
    assert rp.plan(), rp.message.text
    assert rp.trajectory.dt == 1e-4  # not rounded to 0 or to 1 ms
    np.testing.assert_allclose(np.diff(rp.trajectory.t), 1e-4, rtol=1e-9)
    for field, text, expect in [
        ("dt", "1e-5", "dt = 1e-5 s is outside [0.0001, 0.1] s"),
        ("rise", "1e9", "rise = 1e9 s is outside (0, 10] s"),
        ("hold", "-1", "hold = -1 s is outside [0, 10] s"),
    ]:
        getattr(rp, field).value = text
        assert not rp.plan()
        assert expect in rp.message.text, rp.message.text
        getattr(rp, field).value = {"dt": "1e-4", "rise": "0.01", "hold": "0"}[field]
    rp.rise.value, rp.fall.value, rp.dt.value = "2", "2", "1e-4"
    assert not rp.plan()
    assert "40000 samples" in rp.message.text


def test_a_pose_change_clears_the_release_plots(session):
    rp = session.release_panel
    assert rp.plan()
    assert len(rp.polygon_plot.figure.data) > 0 and len(rp.tension_plot.figure.data) > 0
    # an infeasible pose: the old plots must not stay beside the red platform
    session.pose_panel.set_pose(np.array([1.9, 2.1, 2.7, 0, 0, 0]))
    assert not session.cables.state.found
    assert len(rp.polygon_plot.figure.data) == 0 and len(rp.tension_plot.figure.data) == 0
    assert "pose changed" in rp.polygon_plot.figure.layout.title.text
    assert rp.time.disabled and rp.play_button.disabled
    # a failed plan leaves no plot either
    session.pose_panel.set_pose(PAPER_POSE)
    assert rp.plan()
    rp.dt.value = "0"
    assert not rp.plan()
    assert len(rp.polygon_plot.figure.data) == 0


def test_polygon_plot_fills_its_box(session):
    rp = session.release_panel
    assert rp.plan()
    lay = rp.polygon_plot.figure.layout
    # equal scales by shrinking the domain, not by widening the x range
    assert lay.xaxis.constrain == "domain" and lay.yaxis.scaleanchor == "x"
    assert lay.showlegend is False  # the cable key above the plots names the colours
    assert rp.tension_plot.figure.layout.showlegend is False


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_fifty_sessions_opened_and_closed_do_not_leak(craft, server):
    """A session that kept its GUI and layer nodes after closing leaks about 0.7 MB
    here (34 MB over 50, measured while writing this test); one that removes them,
    about 0.1 MB (viser's own bookkeeping)."""
    import gc

    from cdpr_ws.workspace import Grid, compute_workspace

    store = WorkspaceStore(craft)
    store.show(compute_workspace(craft, Grid.default(craft, step=0.1)), "given")
    ctx = ViewerContext(robot=craft, store=store, initial_pose=PAPER_POSE)

    def one():
        s = ViewerSession(ctx, server.gui, server.scene)
        s.workspace_panel.toggles["sfw"].value = True
        s.workspace_panel.toggles["release_map"].value = True
        assert s.release_panel.plan()
        s.close()

    for _ in range(5):  # warm up: compiled functions, caches
        one()
    gc.collect()
    before = _rss_mb()
    listeners = len(store._listeners)
    for _ in range(50):
        one()
    gc.collect()
    after = _rss_mb()
    assert len(store._listeners) == listeners
    assert after < 1.2 * before, f"RSS {before:.0f} -> {after:.0f} MB over 50 sessions"
    assert after - before < 15.0, f"RSS {before:.0f} -> {after:.0f} MB over 50 sessions"


# ---------------------------------------------------------------- the command, served
CLI_POSE = ["2.5", "3", "0.5", "0", "0", "0"]


def _reader(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put(None)


def _start_viewer() -> tuple[subprocess.Popen, str, queue.Queue]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "cdpr_ws", "view", "--host", "127.0.0.1", "--port", "0"]
    proc = subprocess.Popen(
        [*cmd, "--pose", *CLI_POSE],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc.stdout, lines), daemon=True).start()
    deadline = time.monotonic() + 120.0
    seen = []
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        if line is None:
            break
        seen.append(line)
        m = re.search(r"at (http://127\.0\.0\.1:\d+) ", line)
        if m:
            return proc, m.group(1), lines
    proc.kill()
    proc.wait(timeout=10)
    pytest.fail("the viewer printed no URL:\n" + "".join(seen))


def _stop_viewer(proc: subprocess.Popen, lines: queue.Queue) -> tuple[int, str]:
    """SIGINT (Ctrl-C), then wait; kill if it does not stop. Returns (code, output)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
        code = -9
    out = []
    while True:
        try:
            line = lines.get(timeout=2.0)
        except queue.Empty:
            break
        if line is None:
            break
        out.append(line)
    return code, "".join(out)


def test_view_cli_serves_on_loopback_and_stops_on_sigint():
    """``cdpr-ws view --port 0`` serves the page on 127.0.0.1, and SIGINT (Ctrl-C) stops
    it with exit code 0 (the browser tests drive an in-process viewer)."""
    import urllib.request

    proc, url, lines = _start_viewer()
    try:
        with urllib.request.urlopen(url, timeout=30) as resp:
            page = resp.read().decode("utf-8", "replace")
        assert resp.status == 200 and "<html" in page.lower()
    finally:
        code, out = _stop_viewer(proc, lines)
    assert code == 0, out
    assert "cdpr-ws view: stopped" in out
    assert "Traceback" not in out, out


# ---------------------------------------------------------------- files and designs
def _heavier_craft_toml(tmp_path, mass=12.0):
    from importlib import resources

    text = (resources.files("cdpr_ws") / "robots" / "craft.toml").read_text()
    text = text.replace('name = "craft"', 'name = "craft_heavy"')
    text = text.replace("mass = 10.0 ", f"mass = {mass} ", 1)
    assert 'name = "craft_heavy"' in text and f"mass = {mass}" in text
    path = tmp_path / "craft_heavy.toml"
    path.write_text(text)
    return path


def _coords(res, kind):
    """The points of a set as a Python set of grid coordinates in millimetres."""
    return {tuple(p) for p in np.round(res.points(kind) * 1000).astype(int)}


def test_load_a_workspace_folder_from_the_gui(session, craft, asym, tmp_path):
    from cdpr_ws.workspace import Grid, compute_workspace

    res = compute_workspace(craft, Grid.default(craft, step=0.3), kinds=["sfw", "pinv"])
    res.save(tmp_path / "ws")
    fp = session.files_panel
    for text, expect in [
        ("", "type a path"),
        (str(tmp_path / "nope"), "is not a folder"),
        (str(tmp_path), "workspace.npz"),  # a folder, but no saved workspace in it
    ]:
        fp.path.value = text
        assert not fp.load_workspace()
        assert expect in fp.message.text, fp.message.text
        assert session.context.store.result is None
    other = compute_workspace(asym, Grid.default(asym, step=0.5), kinds=["sfw"])
    other.save(tmp_path / "asym")
    fp.path.value = str(tmp_path / "asym")
    assert not fp.load_workspace()
    assert "computed for robot" in fp.message.text
    fp.path.value = str(tmp_path / "ws")
    assert fp.load_workspace(), fp.message.text
    wp = session.workspace_panel
    assert [r[0] for r in wp.rows] == ["sfw", "pinv"]
    assert int(wp.rows[0][1]) == int(res.mask("sfw").sum())
    assert "loaded from" in wp.source.content and "by this viewer" in wp.source.content


def test_load_a_robot_toml_from_the_gui(session, craft, tmp_path):
    fp = session.files_panel
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[platform]\nmass = -1\n')
    fp.path.value = str(bad)
    assert not fp.load_robot()
    assert "robot not loaded" in fp.message.text and "bad.toml" in fp.message.text
    assert session.robot.name == "craft"
    fp.path.value = str(_heavier_craft_toml(tmp_path))
    tabs, tab = session.tabs, dict(session.tab)
    assert fp.load_robot(), fp.message.text
    assert session.robot.name == "craft_heavy" and session.context.robot is session.robot
    # the tab group and its tabs are kept (the browser stays on the tab it showed)
    assert session.tabs is tabs and all(session.tab[n] is t for n, t in tab.items())
    assert session.context.store.result is None  # the old workspace was another robot's
    note = session.notice.text  # above the tabs, not in a collapsed folder
    assert "loaded robot 'craft_heavy'" in note and "Reset: the workspace" in note
    assert "craft_heavy" in session.header.content
    # the rebuilt tab shows the new robot's tensions at the kept pose
    pose = session.pose_panel.pose()
    np.testing.assert_allclose(pose, PAPER_POSE)
    ref = solve_tensions(session.robot, pose)
    old = solve_tensions(craft, pose)
    assert np.abs(ref.tau[0] - old.tau[0]).max() > 1.0  # 2 kg more: other tensions
    for i, row in enumerate(session.pose_panel.rows):
        assert float(row[1]) == pytest.approx(ref.tau[0, i], abs=0.006)
    np.testing.assert_allclose(session.cables.state.tau, ref.tau[0], atol=1e-9)


def test_compare_two_designs(session, craft, tmp_path):
    from cdpr_ws import load_robot
    from cdpr_ws.workspace import Grid, compute_workspace

    heavy = load_robot(_heavier_craft_toml(tmp_path, mass=30.0))
    a = compute_workspace(craft, Grid.default(craft, step=0.25), kinds=["sfw"])
    box = np.column_stack([a.grid.box_min, a.grid.box_max]).reshape(-1)
    box[0:2] += 2 * 0.25  # B's grid shifted by two steps along x
    b = compute_workspace(heavy, Grid.from_box(box, 0.25), kinds=["sfw"])
    a.save(tmp_path / "a")
    b.save(tmp_path / "b")
    fp = session.files_panel
    fp.search.value = str(tmp_path)
    assert fp.rescan() >= 2
    assert {str(tmp_path / "a"), str(tmp_path / "b")} <= set(fp.path_b.options)
    fp.path_b.value = "/not/a/listed/folder"  # what a forged message could send
    assert fp.path_b.value == "current" and "is not one of" in fp.message.text
    fp.path_a.value, fp.path_b.value, fp.compare_kind.value = str(tmp_path / "a"), "current", "sfw"
    assert not fp.compare() and "design B: no workspace is shown yet" in fp.message.text
    fp.path_b.value = str(tmp_path / "b")
    fp.compare_kind.value = "pinv"
    assert not fp.compare() and "no set 'pinv'" in fp.message.text
    fp.compare_kind.value = "sfw"
    assert fp.compare(), fp.message.text
    sa, sb = _coords(a, "sfw"), _coords(b, "sfw")
    want = {"only_a": sa - sb, "only_b": sb - sa, "both": sa & sb}
    assert want["only_a"] and want["both"]  # a heavier platform: a smaller SFW
    rows = {r[0]: r for r in fp.compare_rows}
    for part, pts in want.items():
        assert int(rows[part.replace("_", " ")][1]) == len(pts)
        assert float(rows[part.replace("_", " ")][2]) == pytest.approx(len(pts) * 0.25**3, abs=6e-4)
        node = fp.nodes().get(part)
        if pts:
            got = {tuple(p) for p in np.round(np.asarray(node.points) * 1000).astype(int)}
            assert got == pts
            np.testing.assert_array_equal(
                np.asarray(node.colors).reshape(-1, 3)[0],
                {"only_a": (23, 190, 207), "only_b": (227, 119, 194), "both": (127, 127, 127)}[
                    part
                ],
            )
    assert int(rows["A: sfw"][1]) == len(sa) and int(rows["B: sfw"][1]) == len(sb)
    # design B's frame is drawn: its exit points are B's robot's
    assert len(fp.frame_b) == 2
    np.testing.assert_allclose(fp.frame_b[1].points, heavy.a, atol=1e-6)
    assert ("only in B", (227, 119, 194)) in fp.key_rows()
    assert "only in B" in session.workspace_panel.key.content  # the colour key has it
    fp.show_compare.value = False
    assert fp.nodes() == {} and fp.frame_b == []
    fp.show_compare.value = True
    # a comparison with the shown workspace is dropped when that workspace changes
    session.context.store.show(a, "test")
    fp.path_a.value = "current"
    assert fp.compare()
    assert fp.nodes()
    session.context.store.show(b, "another")
    assert fp.comparison is None and fp.nodes() == {} and fp.compare_table.content == ""
    assert "comparison dropped" in fp.message.text
    fp.path_a.value = str(tmp_path / "a")
    # a grid off the lattice is refused
    box[0:2] += 0.1
    c = compute_workspace(heavy, Grid.from_box(box, 0.25), kinds=["sfw"])
    c.save(tmp_path / "c")
    fp.rescan()
    fp.path_b.value = str(tmp_path / "c")
    assert not fp.compare() and "do not coincide" in fp.message.text


def test_export_the_release_plots_as_html(session):
    fp = session.files_panel
    from cdpr_ws.errors import InputError

    with pytest.raises(InputError, match="no release is planned"):
        fp.plots_html()
    assert session.release_panel.plan()
    html = fp.plots_html().decode()
    assert html.startswith("<!DOCTYPE html>") and "release of cable 1" in html
    assert html.count("Plotly.newPlot") == 2  # both figures
    assert "cable 1 max" in html and "feasible polygon" in html and "tau 8" in html
    # plotly.js inlined (several MB), not fetched: the page opens offline
    assert 'src="http' not in html and len(html) > 1_000_000


def test_retreat_path_in_3d_with_polygon_and_tensions(session, craft):
    from cdpr_ws.release import make_profile
    from cdpr_ws.retreat import plan_retreat

    start = np.array([0.8, 0.8, 1.2, 0, 0, 0])  # outside RSFW_1 (see above)
    session.pose_panel.set_pose(start)
    rp = session.release_panel
    rp.cable.value = "1"
    rp.retreat.value = True
    assert rp.plan(), rp.message.text
    ref = plan_retreat(
        craft,
        start,
        1,
        profile=make_profile("trapezoid", 0.2, 0.2, 0.2),
        f_adm=session.default_f_adm(),
        es=craft.cable.es_calibrated,
    )
    assert ref.found and ref.moved
    assert "retreat: the platform moves" in rp.message.text
    # the path in 3-D: the plan's positions, ending at its target
    path, target = session.path_nodes
    seg = np.asarray(path.points)
    np.testing.assert_allclose(seg[:, 0], ref.pose[:-1, :3], atol=1e-5)
    np.testing.assert_allclose(seg[:, 1], ref.pose[1:, :3], atol=1e-5)
    np.testing.assert_allclose(np.asarray(target.points)[0], ref.target_pose[:3], atol=1e-5)
    for frac in (0.3, 0.7, 1.0):
        i = int(frac * (ref.samples - 1))
        rp.time.value = float(ref.t[i])
        np.testing.assert_allclose(session.cables.state.pose, ref.pose[i], atol=1e-9)
        np.testing.assert_allclose(session.cables.state.tau, ref.tau[i], atol=1e-6)
        # the polygon of that sample: lambda* of the solver with its wrench and bound
        hi = craft.t_max.copy()
        hi[0] = ref.t_max_k[i]
        sol = solve_tensions(craft, ref.pose[i], w_ext=ref.w_ext[i], t_max=hi, method="polygon")
        traces = {tr.name: tr for tr in rp.polygon_plot.figure.data}
        lam = np.array([traces["lambda*"].x[0], traces["lambda*"].y[0]])
        np.testing.assert_allclose(lam, sol.lam[0], atol=1e-6)
    tf = {tr.name: tr for tr in rp.tension_plot.figure.data}
    np.testing.assert_allclose(tf["t_max,k"].y, ref.t_max_k, atol=1e-9)
    # a pose change removes the path and the plots
    session.pose_panel.set_pose(PAPER_POSE)
    assert session.path_nodes == [] and len(rp.polygon_plot.figure.data) == 0


# ---------------------------------------------------------------- issue 25
def test_a_failing_layer_shows_a_message_logs_and_leaves_no_stale_layer(shown, monkeypatch, caplog):
    """§1: an exception in a callback becomes a red message and a log line, and the
    layers drawn before it are removed (no stale layer under a new label)."""
    wp = shown.workspace_panel
    wp.toggles["sfw"].value = True
    assert wp.node("sfw") is not None

    def boom(*_a, **_k):
        raise RuntimeError("boom")

    monkeypatch.setattr(wp, "_build", boom)
    with caplog.at_level("ERROR", logger="cdpr_ws_viz"):
        wp.toggles["pinv"].value = True
    assert "RuntimeError: boom (written to the server log)" in wp.message.text
    assert wp.message.level == "error"
    assert any(r.exc_info and "boom" in str(r.exc_info[1]) for r in caplog.records)
    assert wp.nodes == {} and not wp.key.visible  # the sfw layer drawn before is gone


def test_capacity_margin_without_capacity_data_says_what_it_needs(shown):
    """§1: the issue's uncaught UnknownNameError: now a message, and no layer drawn."""
    wp = shown.workspace_panel
    wp.toggles["release_map"].value = True
    assert wp.node("release_map") is not None  # the count map, before
    wp.map_mode.value = "capacity margin"
    assert "needs the capacity kind" in wp.message.text
    assert wp.node("release_map") is None and not wp.map_legend.visible


@pytest.mark.parametrize(
    ("slider", "value", "expect"),
    [
        ("z", 6.0, "z = 6 m is outside"),
        ("yaw", 3.0, "yaw = 3 rad is outside"),
        ("x", -5.0, "x = -5 m is outside"),
        ("roll", -5.0, "roll = -5 rad is outside"),
        ("x", float("nan"), "not a finite number"),
    ],
)
def test_a_pose_slider_value_is_checked_on_the_server(session, slider, value, expect):
    """§1: what a number box (or a forged message) sends is checked on the server; the
    slider goes back to its last good value."""
    pp = session.pose_panel
    before = pp.pose()
    pp.sliders[slider].value = value
    assert expect in pp.message.text and "kept" in pp.message.text
    np.testing.assert_array_equal(pp.pose(), before)


def test_mesh_opacity_and_dropdowns_are_checked_on_the_server(shown):
    wp = shown.workspace_panel
    for bad in (-1.0, 19.0):
        wp.opacity.value = bad
        assert f"mesh opacity = {bad:g} is outside [0.05, 1]" in wp.message.text
        assert wp.opacity.value == pytest.approx(0.35)
    wp.style.value = "cubes"  # not an option: only a forged message sends it
    assert "draw as: 'cubes' is not one of points, mesh" in wp.message.text
    assert wp.style.value == "points"


def test_every_layer_has_a_colour_key(shown):
    """§2: the key lists each drawn layer with its palette colour (written out here)."""
    from cdpr_ws_viz.colors import hex_color

    wp = shown.workspace_panel
    want = {
        "sfw": (44, 160, 44),
        "pinv": (31, 119, 180),
        "rsfw_1": (255, 127, 14),
        "release_safe": (148, 103, 189),
    }
    for layer in ("sfw", "pinv", "rsfw_k", "release_safe"):
        wp.toggles[layer].value = True
    assert wp.key.visible
    for name, rgb in want.items():
        assert name in wp.key.content and hex_color(np.array(rgb)) in wp.key.content, name
    for layer in ("sfw", "pinv", "rsfw_k", "release_safe"):
        wp.toggles[layer].value = False
    assert not wp.key.visible


def test_axes_have_ticks_every_half_metre_labelled_in_metres(session, craft):
    """§2: ticks at the multiples of 0.5 m inside the frame box, a label every metre."""
    from cdpr_ws_viz.scene import axis_ticks, frame_box

    np.testing.assert_allclose(axis_ticks(0.05316, 3.698), [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5])
    np.testing.assert_allclose(axis_ticks(-1.0, 0.4), [-1.0, -0.5, 0.0])
    lo, hi = frame_box(craft)
    labels = [n for n in session.axes_nodes if hasattr(n, "text")]
    texts = {n.text for n in labels}
    for k, name in enumerate("xyz"):
        metres = [t for t in np.arange(np.ceil(lo[k]), np.floor(hi[k]) + 1)]
        for t in metres:
            assert f"{name} {t:g} m" in texts, (name, t, texts)
    session.show_axes.value = False
    assert not any(n.visible for n in session.axes_nodes)
    session.show_axes.value = True


def test_click_readout_gives_coordinates_and_the_layers_values(shown, ws_all):
    """§2: a ray through a drawn point reads its coordinates, sets and values (from the
    result's own arrays at that grid index)."""
    wp = shown.workspace_panel
    assert "no layer is drawn" in shown.show_readout(np.zeros(3), np.ones(3))
    wp.toggles["sfw"].value = True
    g = ws_all.grid
    idx = np.argwhere(ws_all.mask("sfw"))
    ijk = tuple(idx[len(idx) // 2])
    p = g.box_min + g.step * np.array(ijk)
    origin = p + np.array([0.0, 0.0, 20.0])  # straight down onto the point
    text = shown.show_readout(origin, np.array([0.0, 0.0, -1.0]))
    # the nearest drawn point along the ray (the points above p on the SFW's shell, or p)
    first = re.search(r"x = ([-\d.]+) m, y = ([-\d.]+) m, z = ([-\d.]+) m", text)
    q = np.array([float(v) for v in first.groups()])
    assert q[:2] == pytest.approx(p[:2], abs=1e-3) and q[2] >= p[2] - 1e-3
    qi = tuple(np.round((q - g.box_min) / g.step).astype(int))
    assert ws_all.mask("sfw")[qi] and "sfw" in text
    assert f"releasable cables: {int(ws_all.releasable[qi])} of 8" in text
    v = float(ws_all.min_tension[0][qi])
    assert (f"min_tension_1: {v:.2f} N" if np.isfinite(v) else "min_tension_1: undefined") in text
    assert "no drawn point under the click" in shown.show_readout(
        np.array([-50.0, -50.0, 50.0]), np.array([0.0, 0.0, 1.0])
    )


def test_dots_are_shaded_by_default_and_flat_on_request(shown):
    """§2: the depth cue: viser's gradient-shaded dots by default, flat discs (the
    palette's exact colour) when chosen."""
    wp = shown.workspace_panel
    wp.toggles["sfw"].value = True
    assert wp.node("sfw").point_shading == "gradient"
    wp.shading.value = "flat discs"
    assert wp.node("sfw").point_shading == "flat"
    wp.shading.value = "shaded spheres"


@pytest.mark.parametrize(
    ("preset", "direction"),
    [("top", (0, 0, 1)), ("front", (0, -1, 0)), ("side", (1, 0, 0))],
)
def test_camera_presets_and_the_near_orthographic_view(craft, preset, direction):
    """§2: the camera looks at the frame box's centre from the preset's side, far
    enough to hold the whole box in its field of view; the orthographic view is a 2°
    field of view from far away."""
    from cdpr_ws_viz.scene import camera_preset, frame_box

    lo, hi = frame_box(craft)
    centre, radius = 0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo)
    for ortho, fov_deg in ((False, 50.0), (True, 2.0)):
        cam = camera_preset(craft, preset, ortho)
        off = np.asarray(cam["position"]) - centre
        dist = np.linalg.norm(off)
        np.testing.assert_allclose(off / dist, direction, atol=1e-12)
        np.testing.assert_allclose(cam["look_at"], centre)
        assert cam["fov"] == pytest.approx(np.deg2rad(fov_deg))
        assert np.arctan(radius / dist) < 0.5 * cam["fov"]  # the whole box in view
        assert cam["far"] > dist + radius


def test_along_the_slice_axis_picks_the_preset_normal_to_the_slice(shown):
    wp = shown.workspace_panel
    from cdpr_ws.errors import InputError

    with pytest.raises(InputError, match="choose a slice axis"):
        shown.set_camera("along slice axis")
    for axis, direction in (("x", (1, 0, 0)), ("y", (0, -1, 0)), ("z", (0, 0, 1))):
        wp.slice_axis.value = axis
        cam = shown.set_camera("along slice axis")
        off = np.asarray(cam["position"]) - np.asarray(cam["look_at"])
        np.testing.assert_allclose(off / np.linalg.norm(off), direction, atol=1e-12)
    wp.slice_axis.value = "off"


def test_the_slice_plane_is_drawn_and_cuts_the_comparison(shown, ws_all):
    """§2: the plane lies on the grid plane nearest the slider and spans the grid; the
    comparison's points are those of the same plane."""
    wp, fp = shown.workspace_panel, shown.files_panel
    wp.toggles["sfw"].value = True
    fp.path_a.value = fp.path_b.value = "current"
    assert fp.compare(), fp.message.text
    assert wp.slice_plane() is None
    wp.slice_axis.value = "y"
    wp.slice_mode.value = "cross-section"
    g = ws_all.grid
    wp.slice_at.value = float(g.box_min[1] + 3.4 * g.step)  # nearest plane: index 3
    at = g.box_min[1] + 3 * g.step
    plane = wp.slice_plane()
    v = np.asarray(plane.vertices)
    np.testing.assert_allclose(v[:, 1], at, atol=1e-6)
    top = g.box_min + g.step * (np.array(g.shape) - 1)
    for k in (0, 2):
        assert v[:, k].min() == pytest.approx(g.box_min[k], abs=1e-6)
        assert v[:, k].max() == pytest.approx(top[k], abs=1e-6)
    pts = np.asarray(fp.nodes()["both"].points)
    np.testing.assert_allclose(pts[:, 1], at, atol=1e-5)
    sfw = ws_all.mask("sfw")
    assert len(pts) == int(sfw[:, 3, :].sum())  # A = B: every SFW point of the plane
    wp.slice_axis.value = "off"
    assert wp.slice_plane() is None


def test_the_compute_fields_reach_the_grid_loads_and_orientations(session, craft):
    """§4: --box, --orientation-box, --wrench and --payload from the GUI."""
    wp = session.workspace_panel
    wp.step.value = "0.25"
    wp.box.value = "0.5 3 0.5 3.5 0.25 2"
    wp.orientation_box.value = "0 0 0 0 -0.1 0.1"
    wp.orientation_samples.value = "3"
    wp.wrenches.value = "0 0 -10 0 0 0; 5 0 0 0 0 1"
    wp.payload.value = "0 2.5"
    grid, loads, orientations = wp.compute_request()
    np.testing.assert_allclose(grid.box_min, [0.5, 0.5, 0.25])
    assert grid.step == 0.25 and tuple(grid.shape) == (11, 13, 8)  # 2.5/0.25+1, ...
    np.testing.assert_allclose(
        np.asarray(loads.wrenches), [[0, 0, -10, 0, 0, 0], [5, 0, 0, 0, 0, 1]]
    )
    assert tuple(loads.payload) == (0.0, 2.5)
    yaws = sorted({round(float(o[2]), 6) for o in orientations.orientations()})
    assert yaws == [-0.1, 0.0, 0.1]
    for field, text, expect in (
        ("box", "0 1 2", "box: type 6 numbers"),
        ("payload", "3 1", "payload: expected 0 <= MIN <= MAX"),
        ("wrenches", "0 0 nan 0 0 0", "not a finite number"),
        ("orientation_samples", "2.5", "not a whole number"),
    ):
        old = getattr(wp, field).value
        getattr(wp, field).value = text
        assert not wp.compute() and expect in wp.message.text, (field, wp.message.text)
        getattr(wp, field).value = old


def test_the_gizmo_drags_the_platform_within_the_frame(session):
    """§4: dragging the gizmo sets the pose (position and roll-pitch-yaw); a drag out of
    the frame is refused and the gizmo goes back."""
    from cdpr_ws_viz.scene import pose_transform

    session.drag.value = True
    assert session.gizmo.visible
    target = np.array([2.0, 2.5, 1.0, 0.1, -0.05, 0.2])
    position, wxyz = pose_transform(target)
    session.gizmo.wxyz = wxyz
    session.gizmo.position = position
    session._on_gizmo(None)  # what the drag's update message from the browser runs
    np.testing.assert_allclose(session.pose_panel.pose(), target, atol=1e-9)
    rot = Rotation.from_euler("xyz", target[3:]).as_quat()  # x y z w
    np.testing.assert_allclose(np.abs(np.dot(rot[[3, 0, 1, 2]], session.gizmo.wxyz)), 1.0)
    session.gizmo.position = (2.0, 2.5, 6.0)  # above the frame
    session._on_gizmo(None)
    assert "the platform was not moved" in session.pose_panel.message.text
    np.testing.assert_allclose(session.pose_panel.pose(), target, atol=1e-9)
    np.testing.assert_allclose(session.gizmo.position, target[:3], atol=1e-9)
    session.drag.value = False
    assert not session.gizmo.visible


def test_the_png_takes_the_chosen_background_and_the_html_has_legends(session):
    """§5: transparent pixels of the rendered view take the chosen background; the
    exported HTML shows each figure's legend and the cable key."""
    import io
    import json

    from PIL import Image

    from cdpr_ws_viz.panels.files import composite_png

    rgba = np.zeros((4, 5, 4), dtype=np.uint8)
    rgba[0, 0] = (10, 20, 30, 255)  # a drawn pixel
    rgba[1, 1] = (200, 0, 0, 128)  # half transparent
    img = np.asarray(Image.open(io.BytesIO(composite_png(rgba, (240, 230, 220)))))
    assert tuple(img[3, 4]) == (240, 230, 220) and tuple(img[0, 0]) == (10, 20, 30)
    np.testing.assert_allclose(img[1, 1], [220, 115, 110], atol=1)  # 200*.5+240*.5, ...
    assert tuple(session.files_panel.background.value) == (255, 255, 255)  # light default
    assert session.release_panel.plan()
    html = session.files_panel.plots_html().decode()
    assert 'class="cdpr-cable-key"' in html
    layouts = re.findall(r'"showlegend":\s*(true|false)', html)
    assert layouts.count("true") >= 2, layouts  # both figures' layouts (and traces)
    assert json.dumps("traces") in html


def test_minor_items(session, craft, tmp_path):
    """§7: the source line names the step once; the slice slider's end labels are
    rounded to the mm; the fraction of SFW is an en dash for a set not inside it."""
    from cdpr_ws.workspace import Grid, compute_workspace

    res = compute_workspace(
        craft, Grid.default(craft, step=0.5), kinds=("all", "capacity", "interference_free")
    )
    wp = session.workspace_panel
    session.context.store.show(res, "given by the test")
    assert wp.source.content.count("step 0.5 m") == 1
    rows = {r[0]: r for r in wp.rows}
    inside = res.mask("interference_free") & ~res.mask("sfw")
    assert inside.any()  # the case: interference_free has points outside the SFW
    assert rows["interference_free"][3] == "–"
    assert float(rows["pinv"][3]) == pytest.approx(res.count("pinv") / res.count("sfw"), abs=1e-3)
    wp.slice_axis.value = "y"
    marks = [m.label for m in wp.slice_at._marks]  # viser keeps them private
    for label in marks:
        assert re.fullmatch(r"-?\d+\.\d{3}", label), marks
    wp.slice_axis.value = "off"


def test_exports_are_direct_downloads_without_stacked_toasts(session):
    """§5: both buttons send the file to the browser to save at once (no link in a
    toast); a second click replaces the panel's note instead of adding one."""
    from PIL import Image

    from cdpr_ws_viz.panels.files import EXPORT_SIZE

    sent = []

    class Client:  # the two calls a browser tab's handle gets
        def send_file_download(self, name, content, save_immediately=False):
            sent.append((name, bytes(content[:15]), save_immediately))

        def get_render(self, height, width, transport_format="png", timeout=0.0):
            return np.zeros((height, width, 4), dtype=np.uint8)  # nothing drawn

    fp = session.files_panel
    assert session.release_panel.plan()
    for _ in range(2):
        fp._download_view(Client())
        fp._download_plots(Client())
    assert [(n, s) for n, _, s in sent] == [
        ("cdpr-ws-view.png", True),
        ("cdpr-ws-release.html", True),
    ] * 2
    assert sent[0][1].startswith(b"\x89PNG") and sent[1][1].startswith(b"<!DOCTYPE html>")
    assert fp.message.text == "plots exported: cdpr-ws-release.html"
    img = fp.view_png(Client())
    import io

    px = np.asarray(Image.open(io.BytesIO(img)))
    assert px.shape[:2] == EXPORT_SIZE and np.all(px == 255)  # the white default


def test_rescue_time_map_layer(session, craft):
    """A result with the rescue_time kind colours the SFW points by the rescue time of
    cable k, or of the worst cable, one colour per class of the palette's bins (written
    out here), with a discrete legend in s; the readout gives both times."""
    from cdpr_ws.rescue import RescueSettings, compute_rescue_workspace
    from cdpr_ws.workspace import Grid

    grid = Grid.default(craft, step=0.3)
    res = compute_rescue_workspace(craft, grid, settings=RescueSettings(retreat="none"))
    session.context.store.show(res, "given by the test")
    wp = session.workspace_panel
    wp.toggles["release_map"].value = True
    wp.rsfw_cable.value = "2"
    wp.map_mode.value = "rescue time, cable k"
    node = wp.node("release_map")
    assert node is not None and node.visible
    sel = _shell(res.mask("sfw"))
    t = res.rescue_time[1][sel].astype(float)
    edges = [0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0]
    table = [
        "#1a9850", "#66bd63", "#a6d96a", "#d9ef8b", "#fee08b", "#fdae61", "#f46d43",
        "#d73027", "#3f007d",
    ]  # fmt: skip
    want = [table[8] if np.isinf(v) else table[int(np.sum(v >= np.array(edges)))] for v in t]
    want_rgb = np.array([[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in want])
    np.testing.assert_array_equal(node.colors, want_rgb)
    assert len(set(map(tuple, want_rgb))) >= 2
    assert "cable 2 [s]" in wp.map_legend.content and "never" in wp.map_legend.content
    wp.map_mode.value = "rescue time, worst cable"
    worst = wp.node("release_map")
    assert worst is not None and worst.visible and not node.visible
    assert "the worst cable" in wp.map_legend.content
    i, j, k = np.argwhere(res.mask("sfw"))[0]
    p = grid.box_min + grid.step * np.array([i, j, k])
    text = wp.readout_at(p + np.array([0.0, 0.0, 10.0]), np.array([0.0, 0.0, -1.0]))
    assert "rescue time, cable 2" in text and "worst cable" in text


def test_rescue_time_map_says_what_it_needs(shown):
    wp = shown.workspace_panel
    wp.toggles["release_map"].value = True
    wp.map_mode.value = "rescue time, worst cable"
    assert "rescue_time" in wp.message.text
