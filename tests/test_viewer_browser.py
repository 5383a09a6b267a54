"""End to end: the viewer in a real headless Debian chromium, driven by playwright.

One chromium (the system binary, never a downloaded one; every request to a host other
than 127.0.0.1 aborted) and one :class:`~cdpr_ws_viz.app.ViewerApp` in this process (so
the tests can hide scene nodes and read what it sent), with a saved workspace, serve
every test of the module through one page (one session), in file order:

* the GUI panels are there; the robot's nodes change the canvas (rendered with and
  without them); the exported view is a PNG on a light background with the frame's
  dark pixels (and the PNG check itself fails on an all-black and an all-white image);
* bad values typed in the page, one kind of input after another (slider number boxes,
  text fields, a dropdown), are refused on the server with a red message, and the
  value stays as it was;
* the SFW mesh, a comparison and a retreat path each change the canvas (rendered with
  and without their nodes);
* a layer's pixels have the palette's colour; the Workspace tab's release-map checkbox
  and the Release tab's Plan button, clicked in the page, draw the release map and the
  polygon plot; a second tab has its own pose;
* the checks fail on nodes that draw nothing (a mesh at opacity 0, points of size 0, a
  hidden scene root): they see what they check.

docs/viewer.md ("What the browser test catches") lists the deliberate breaks of the
viewer's code each test was seen to catch. Screenshots go to ``test-artifacts/``
(git-ignored). Every process started is stopped. ``cdpr-ws view`` itself (a subprocess,
stopped by SIGINT) is tested without a browser in ``tests/test_viewer.py``.

Chromium must be installed (``apt-get install chromium``; ``.ci/run`` does it); the
test fails, it does not skip, when it is missing.
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from cdpr_ws_viz.util import CHROMIUM, CHROMIUM_ARGS

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
VIEWPORT = {"width": 1400, "height": 900}
PAPER_POSE = ["2.5", "3", "0.5", "0", "0", "0"]


def _local_only(route) -> None:
    host = urlparse(route.request.url).hostname
    if host in ("127.0.0.1", None) or route.request.url.startswith(("data:", "blob:")):
        route.continue_()
    else:
        route.abort()


def _dismiss_notifications(page) -> None:
    """Close the 'Software WebGL rendering' toast so that it does not cover the scene."""
    buttons = page.locator(".mantine-Notification-root button")
    for i in range(buttons.count()):
        try:
            buttons.nth(i).click(timeout=2000)
        except Exception:  # a toast may close by itself meanwhile
            pass


def _open(ctx, url: str):
    page = ctx.new_page()
    page.set_default_timeout(120000)  # software WebGL on a loaded 2-core machine is slow
    page.goto(url, wait_until="domcontentloaded", timeout=60000)
    page.locator("canvas").first.wait_for(state="visible", timeout=60000)
    page.locator("table.cdpr-cable-table").wait_for(timeout=60000)
    return page


def _cell(page, cable: int, column: int) -> str:
    row = page.locator("table.cdpr-cable-table tbody tr").nth(cable - 1)
    return row.locator("td").nth(column).inner_text().strip()


@pytest.fixture(scope="module")
def browser():
    """One headless chromium for the module."""
    if not Path(CHROMIUM).exists():
        pytest.fail(
            f"{CHROMIUM} is missing: install Debian chromium (apt-get install -y chromium); "
            ".ci/run installs it"
        )
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=list(CHROMIUM_ARGS))
        try:
            yield b
        finally:
            b.close()


# ------------------------------------------------------------ a test that sees
SCENE_DIFF = 0.002
"""The robot's nodes (frame, cables, platform) change at least this fraction of the
canvas pixels (by more than 40 levels in some channel)."""

MIN_LAYER_PIXELS = 150
"""A drawn layer has at least this many canvas pixels of its colour."""


def _rgb(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)


def _near(img: np.ndarray, rgb, tol: int = 6) -> int:
    """Number of pixels within ``tol`` levels of ``rgb`` in every channel."""
    return int(np.count_nonzero(np.all(np.abs(img - np.asarray(rgb)) <= tol, axis=-1)))


def _settle(seconds: float = 0.8) -> None:
    time.sleep(seconds)  # a scene update reaches the canvas within a few frames


def _session(app, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if app.sessions:
            return next(iter(app.sessions.values()))
        time.sleep(0.1)
    pytest.fail("no session was created for the browser tab")


def check_scene(page, app, tries: int = 6) -> float:
    """Render the canvas with and without the robot's scene nodes and require a
    difference; returns the fraction of pixels that changed. Raises AssertionError
    when the robot is not drawn."""
    session = _session(app)
    canvas = page.locator("canvas").first
    nodes = session.robot_nodes()
    was = [n.visible for n in nodes]
    diff = 0.0
    for _ in range(tries):
        _settle()
        with_robot = _rgb(canvas.screenshot())
        for n in nodes:
            n.visible = False
        _settle()
        without = _rgb(canvas.screenshot())
        for n, v in zip(nodes, was, strict=True):
            n.visible = v
        changed = np.any(np.abs(with_robot - without) > 40, axis=-1)
        diff = float(changed.mean())
        if diff > SCENE_DIFF:
            return diff
    raise AssertionError(f"scene not drawn: the robot's nodes change {diff:.2%} of the canvas")


def check_layers(page, app, tries: int = 12) -> dict:
    """The SFW layer's pixels have the palette's colour (not its linearised value); the
    release map, ticked in the page's Workspace tab, draws several of its classes. Each
    is looked for in up to ``tries`` screenshots, 0.5 s apart."""
    from cdpr_ws.palette import LAYER_COLORS
    from cdpr_ws_viz.colors import display_colors, releasable_colors

    session = _session(app)
    canvas = page.locator("canvas").first
    wp = session.workspace_panel
    wp.shading.value = "flat discs"  # the palette's exact colour (spheres are shaded)
    wp.toggles["sfw"].value = True
    for _ in range(tries):
        _settle(0.5)
        png = canvas.screenshot()
        img = _rgb(png)
        green = _near(img, LAYER_COLORS["sfw"])
        dark = _near(img, display_colors(np.array(LAYER_COLORS["sfw"])))  # the old bug's
        if green > MIN_LAYER_PIXELS and green > 10 * dark:
            break
    (ARTIFACTS / "viewer-sfw-canvas.png").write_bytes(png)
    assert green > MIN_LAYER_PIXELS and green > 10 * dark, (
        f"the sfw points are not drawn in the palette's green: {green} px of "
        f"{LAYER_COLORS['sfw']}, {dark} px of its linearised value"
    )
    wp.toggles["sfw"].value = False
    # the release map, through the page
    page.get_by_role("tab", name="Workspace").click()
    page.get_by_text("release map", exact=True).first.click()
    page.locator(".cdpr-map-legend").first.wait_for(timeout=30000)
    m = session.robot.m
    classes = releasable_colors(np.arange(m + 1), m)
    for _ in range(tries):
        _settle(0.5)
        img = _rgb(canvas.screenshot())
        per_class = [_near(img, c) for c in classes]
        drawn = [c for c, n in enumerate(per_class) if n > MIN_LAYER_PIXELS // 3]
        if len(drawn) >= 3:
            break
    assert len(drawn) >= 3, f"release map not drawn: pixels per count {per_class}"
    return {"sfw_pixels": green, "release_map_pixels": per_class}


def check_polygon_plot(page) -> None:
    """Plan a release in the page's Release tab: the polygon plot renders its filled
    polygon in the palette's green and its constraint lines."""
    page.get_by_role("tab", name="Release").click()
    page.get_by_text("Plan release at the current pose").click()
    page.get_by_text("polygon area").wait_for(timeout=60000)
    fill = page.locator(".js-plotly-plot path.js-fill").first
    fill.wait_for(timeout=30000)
    style = fill.get_attribute("style") or ""
    assert "fill: rgb(44, 160, 44)" in style and "fill-opacity: 0.45" in style, style
    assert page.locator(".js-plotly-plot .scatterlayer .trace").count() >= 17  # 16 lines + fill


@pytest.fixture(scope="module")
def saved_workspace(tmp_path_factory):
    from cdpr_ws import load_robot
    from cdpr_ws.workspace import Grid, compute_workspace

    craft = load_robot("craft")
    out = tmp_path_factory.mktemp("ws") / "craft"
    compute_workspace(craft, Grid.default(craft, step=0.2)).save(out, meshes=False)
    return out


def _app(saved_workspace, **kw):
    from cdpr_ws import load_robot
    from cdpr_ws_viz.app import ViewerApp

    return ViewerApp(
        load_robot("craft"),
        workspace_dir=saved_workspace,
        host="127.0.0.1",
        port=0,
        initial_pose=np.array([float(v) for v in PAPER_POSE]),
        **kw,
    )


def _page(browser, app):
    ctx = browser.new_context(viewport=VIEWPORT)
    ctx.route("**/*", _local_only)
    page = _open(ctx, app.url)
    _dismiss_notifications(page)
    return ctx, page


LIGHT_BACKGROUND = 0.3
"""At least this fraction of an exported view's pixels are the light background."""

MIN_DARK_PIXELS = 500
"""An exported view has at least this many dark pixels (frame edges, exit points)."""


def check_png(img: np.ndarray) -> None:
    """An exported view (H, W, 3): mostly its light background, with the frame's dark
    pixels on it. Fails on an all-black image (no background) and on an all-white one
    (nothing drawn)."""
    light = float(np.mean(img.min(axis=-1) > 235))
    dark = int(np.count_nonzero(img.max(axis=-1) < 120))
    assert light > LIGHT_BACKGROUND, f"the exported view has no light background ({light:.1%})"
    assert dark > MIN_DARK_PIXELS, f"the exported view is blank: {dark} dark pixels"


def check_export(app) -> None:
    """*Export view as PNG* renders the tab's view: a PNG of the export size, on the
    default white background, with the frame's dark edges on it."""
    from cdpr_ws_viz.panels.files import EXPORT_SIZE

    session = _session(app)
    png = session.files_panel.view_png(session.client)
    (ARTIFACTS / "viewer-export.png").write_bytes(png)
    img = _rgb(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and img.shape[:2] == EXPORT_SIZE
    check_png(img)


def test_the_png_check_fails_on_black_and_white():
    for value in (0, 255):
        with pytest.raises(AssertionError, match=r"no light background|blank"):
            check_png(np.full((90, 140, 3), value, dtype=int))


def _solid(changed: np.ndarray) -> np.ndarray:
    """The pixels of ``changed`` (H, W) whose 3 x 3 neighbourhood all changed: a
    1-pixel dot (a point of size 0 is drawn as one) and the 1-pixel fringe of an edge
    that moved by a fraction of a pixel do not count, a disc, a face or a 3-pixel line
    does."""
    core = changed[1:-1, 1:-1].copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            core &= changed[1 + dy : changed.shape[0] - 1 + dy, 1 + dx : changed.shape[1] - 1 + dx]
    return core


def check_drawn(page, nodes, what: str, tries: int = 4) -> int:
    """The canvas rendered with ``nodes``, without them and with them again: more than
    :data:`MIN_LAYER_PIXELS` pixels differ (by more than 40 levels in some channel)
    from both renderings with them, which agree there, in solid patches
    (:func:`_solid`); returns that count. Raises AssertionError naming ``what`` when
    it does not (or there are no nodes). A pixel count, not a fraction: a retreat path
    is a 3-pixel polyline."""
    assert nodes, f"{what} not drawn: no scene node"
    canvas = page.locator("canvas").first
    changed = 0
    for _ in range(tries):
        _settle()
        shown = _rgb(canvas.screenshot(timeout=120000))
        for n in nodes:
            n.visible = False
        _settle()
        hidden = _rgb(canvas.screenshot(timeout=120000))
        for n in nodes:
            n.visible = True
        _settle()
        again = _rgb(canvas.screenshot(timeout=120000))
        steady = np.all(np.abs(shown - again) <= 40, axis=-1)
        diff = np.any(np.abs(shown - hidden) > 40, axis=-1) & steady
        changed = int(np.count_nonzero(_solid(diff)))
        if changed > MIN_LAYER_PIXELS:
            print(f"{what}: {changed} solid pixels changed")  # shown with pytest -s
            return changed
    raise AssertionError(f"{what} not drawn: its nodes change {changed} canvas pixels")


def _type(page, locator, text: str) -> None:
    """Type ``text`` into a field as a person does (select all, type, Enter)."""
    locator.click()
    page.keyboard.press("Control+A")
    page.keyboard.type(text)
    page.keyboard.press("Enter")


def _field(page, label: str):
    """The input of the GUI row labelled ``label`` (a slider's number box, a text field,
    a dropdown): the first input of the label's nearest ancestor that holds one."""
    return (
        page.get_by_text(label, exact=True)
        .locator("xpath=ancestor::*[.//input[not(@type='hidden')]][1]")
        .locator("input:not([type=hidden])")
        .first
    )


def _message(page, text: str, session=None) -> None:
    """Wait for a red message holding ``text`` in the page (on a timeout, the
    failure names the messages the session's panels hold)."""
    try:
        page.locator(".cdpr-message.cdpr-error:visible", has_text=text).first.wait_for(
            timeout=20000
        )
    except Exception:
        if session is None:
            raise
        held = [
            getattr(session, p).message.text
            for p in ("pose_panel", "workspace_panel", "release_panel", "files_panel")
        ]
        pytest.fail(f"no red message with {text!r} in the page; the panels hold {held}")


def check_panels(page) -> None:
    """The tabs, the tension legend and the 8-row cable table."""
    for tab in ("Pose", "Workspace", "Release"):
        assert page.get_by_role("tab", name=tab).count() == 1, tab
    assert page.get_by_text("Cable tension").count() >= 1  # the legend
    assert page.locator("table.cdpr-cable-table tbody tr").count() == 8
    header = page.locator("table.cdpr-cable-table thead").inner_text()
    for col in ("τ [N]", "t_min [N]", "t_max [N]", "τ_adm [N]"):
        assert col in header
    sliders = page.locator("[role=slider]")
    assert sliders.count() >= 6
    assert float(sliders.first.get_attribute("aria-valuenow")) == pytest.approx(2.5)


def check_second_tab(ctx, page, url: str) -> None:
    """A second tab moving its x slider leaves the first tab's pose and tensions alone."""
    page.get_by_role("tab", name="Pose").click()
    tau1 = _cell(page, 1, 1)
    page2 = _open(ctx, url)
    thumb2 = page2.locator("[role=slider]").first
    thumb2.focus()
    thumb2.press("Home")  # x to its minimum
    page2.wait_for_function(
        "() => { const t = document.querySelector('[role=slider]');"
        " return t && parseFloat(t.getAttribute('aria-valuenow')) < 0.1; }",
        timeout=30000,
    )
    page2.wait_for_function(
        "(old) => { const c = document.querySelector("
        "'table.cdpr-cable-table tbody tr td:nth-child(2)');"
        " return c && c.innerText.trim() !== old; }",
        arg=tau1,
        timeout=30000,
    )
    page.wait_for_timeout(500)
    first = page.locator("[role=slider]").first
    assert float(first.get_attribute("aria-valuenow")) == pytest.approx(2.5)
    assert _cell(page, 1, 1) == tau1
    assert _cell(page2, 1, 1) != tau1
    page2.close()


@pytest.fixture(scope="module")
def viewer(browser, saved_workspace):
    """(app, page): one viewer and one page for every test of the module."""
    app = _app(saved_workspace)
    try:
        ctx, page = _page(browser, app)
        try:
            yield app, page
        finally:
            ctx.close()
    finally:
        app.stop()


def test_the_panels_are_there(viewer):
    check_panels(viewer[1])


def test_the_scene_is_drawn(viewer):
    app, page = viewer
    assert check_scene(page, app) > SCENE_DIFF
    page.locator("canvas").first.screenshot(path=str(ARTIFACTS / "viewer-canvas.png"))


def test_the_exported_png_has_a_light_background_and_the_frame(viewer):
    check_export(viewer[0])


# ------------------------------------------------------------ inputs, in the page
SLIDER_BOXES = [  # (tab, label, typed, message or None: the box takes no such text)
    ("Pose", "x [m]", "9", "x = 9 m is outside"),
    ("Pose", "x [m]", "-5", "x = -5 m is outside"),
    ("Pose", "z [m]", "6", "z = 6 m is outside"),
    ("Pose", "yaw [rad]", "3", "yaw = 3 rad is outside"),
    ("Pose", "roll [rad]", "-5", "roll = -5 rad is outside"),
    ("Pose", "y [m]", "1e9", "is outside"),  # the box drops the 'e': 19, still refused
    ("Pose", "x [m]", "nan", None),
    ("Pose", "x [m]", "abc", None),
    ("Workspace", "mesh opacity", "-1", "mesh opacity = -1 is outside"),
    ("Workspace", "mesh opacity", "19", "mesh opacity = 19 is outside"),
    ("Workspace", "mesh opacity", "abc", None),
]


def _values(session) -> tuple:
    return (*session.pose_panel.pose(), session.workspace_panel.opacity.value)


@pytest.mark.parametrize(("tab", "label", "typed", "expect"), SLIDER_BOXES)
def test_a_slider_box_refuses_out_of_range_nan_and_text(viewer, tab, label, typed, expect):
    """A slider's number box: the browser sends an out-of-range number, the server
    refuses it with a red message and the slider keeps its value; NaN and text cannot
    be typed (nothing reaches the server, nothing changes)."""
    app, page = viewer
    session = _session(app)
    pp, wp = session.pose_panel, session.workspace_panel
    pp.message.clear()
    wp.message.clear()
    before = _values(session)
    page.get_by_role("tab", name=tab).click()
    try:
        _type(page, _field(page, label), typed)  # key by key, as a person types
        if expect is None:
            page.wait_for_timeout(300)
            assert _values(session) == pytest.approx(before)
        else:
            _message(page, expect)
            # refused: the slider holds its last good value, within its bounds (a
            # prefix the browser sent key by key, such as the "1" of "19", is one)
            handles = [*pp.sliders.values(), wp.opacity]
            for h, v, b in zip(handles, _values(session), before, strict=True):
                assert h.min <= v <= h.max and (v == pytest.approx(b) or typed.startswith(f"{v:g}"))
    finally:
        pp.set_pose(np.array(before[:6]))
        wp.opacity.value = before[6]


PLAN = "Plan release at the current pose"
TEXT_FIELDS = [  # (tab, panel, handle, label, typed, button, message)
    ("Pose", "pose_panel", "pose_text", "typed pose", "2.5 3 9 0 0 0", "Set pose", "outside"),
    ("Pose", "pose_panel", "pose_text", "typed pose", "2.5 3 nan 0 0 0", "Set pose", "finite"),
    ("Pose", "pose_panel", "pose_text", "typed pose", "2.5 3 abc 0 0 0", "Set pose", "'abc' is"),
    ("Workspace", "workspace_panel", "step", "step [m]", "1e9", "Compute workspace", "1e9 m is"),
    ("Workspace", "workspace_panel", "step", "step [m]", "nan", "Compute workspace", "finite"),
    ("Workspace", "workspace_panel", "step", "step [m]", "abc", "Compute workspace", "'abc' is"),
    (
        "Workspace",
        "workspace_panel",
        "payload",
        "payload [kg]",
        "5 nan",
        "Compute workspace",
        "finite",
    ),
    ("Release", "release_panel", "dt", "dt [s]", "1", PLAN, "dt = 1 s is outside"),
    ("Release", "release_panel", "dt", "dt [s]", "nan", PLAN, "finite"),
    ("Release", "release_panel", "dt", "dt [s]", "abc", PLAN, "'abc' is not a number"),
]


def _synced(handle, text: str, timeout: float = 30.0) -> None:
    """Wait until the server holds ``text`` as the field's value (the page sends it
    asynchronously; a button clicked before would read the old value)."""
    deadline = time.monotonic() + timeout
    while handle.value != text:
        if time.monotonic() > deadline:
            pytest.fail(f"the server never received {text!r} (it holds {handle.value!r})")
        time.sleep(0.05)


@pytest.mark.parametrize(
    ("tab", "panel", "attr", "label", "typed", "button", "expect"), TEXT_FIELDS
)
def test_a_text_field_refuses_out_of_range_nan_and_text(
    viewer, tab, panel, attr, label, typed, button, expect
):
    """A typed field: out of range, NaN and text are refused on the server with a red
    message naming the field, and nothing is set, computed or planned."""
    app, page = viewer
    session = _session(app)
    store, pose = session.context.store, session.pose_panel.pose()
    result, plan = store.result, session.release_panel.trajectory
    handle = getattr(getattr(session, panel), attr)
    old = handle.value
    page.get_by_role("tab", name=tab).click()
    try:
        _field(page, label).fill(typed)
        _synced(handle, typed)
        page.get_by_text(button, exact=True).click()
        _message(page, expect, session)
        assert not store.running and store.result is result
        assert session.release_panel.trajectory is plan
        np.testing.assert_array_equal(session.pose_panel.pose(), pose)
    finally:
        handle.value = old


def test_a_dropdown_choice_the_result_cannot_serve_says_so(viewer):
    """A dropdown sends only its options; one the shown result cannot serve (capacity
    margin without capacity data) gives a red message and draws no stale layer. (A
    value outside the options, which only a forged message can send, is refused in
    tests/test_viewer.py::test_compare_two_designs.)"""
    app, page = viewer
    session = _session(app)
    wp = session.workspace_panel
    page.get_by_role("tab", name="Workspace").click()
    wp.toggles["release_map"].value = True
    _field(page, "release map of").click()
    page.get_by_role("option", name="capacity margin").click()
    _message(page, "needs the capacity kind")
    assert wp.node("release_map") is None
    wp.map_mode.value = "releasable cables"
    wp.toggles["release_map"].value = False
    wp.message.clear()


# ------------------------------------------------------------ every layer
RETREAT_POSE = np.array([0.8, 0.8, 1.2, 0.0, 0.0, 0.0])
"""A pose outside RSFW_1, from where the retreat planner moves the platform."""


def test_the_sfw_mesh_is_drawn(viewer):
    app, page = viewer
    wp = _session(app).workspace_panel
    wp.style.value = "mesh"
    wp.toggles["sfw"].value = True
    try:
        check_drawn(page, [wp.node("sfw")], "the sfw mesh")
    finally:
        wp.toggles["sfw"].value = False
        wp.style.value = "points"


def test_the_comparison_is_drawn(viewer):
    app, page = viewer
    fp = _session(app).files_panel
    fp.path_a.value = fp.path_b.value = "current"
    assert fp.compare(), fp.message.text
    try:
        check_drawn(page, list(fp.nodes().values()), "the comparison")
    finally:
        fp.show_compare.value = False


def test_the_retreat_path_is_drawn(viewer):
    app, page = viewer
    session = _session(app)
    session.pose_panel.set_pose(RETREAT_POSE)
    rp = session.release_panel
    rp.retreat.value = True
    try:
        assert rp.plan(), rp.message.text
        check_drawn(page, list(session.path_nodes), "the retreat path")
    finally:
        rp.retreat.value = False
        session.pose_panel.set_pose(np.array([float(v) for v in PAPER_POSE]))


def test_the_layers_have_their_colours_and_the_release_map_is_drawn(viewer):
    app, page = viewer
    check_layers(page, app)
    page.screenshot(path=str(ARTIFACTS / "viewer-release-map.png"))


def test_plan_in_the_page_draws_the_polygon_plot(viewer):
    page = viewer[1]
    check_polygon_plot(page)
    page.screenshot(path=str(ARTIFACTS / "viewer.png"))


def test_a_second_tab_has_its_own_pose(viewer):
    app, page = viewer
    check_second_tab(page.context, page, app.url)


def test_the_checks_fail_on_nodes_that_draw_nothing(viewer):
    """A mesh of zero area, points of size 0 and a hidden scene root change no pixel:
    each check must say so (the deliberate breaks of the viewer's own code are in
    docs/viewer.md)."""
    from cdpr_ws.palette import LAYER_COLORS

    app, page = viewer
    session = _session(app)
    root = session.root_name
    mesh = session.scene.add_mesh_simple(  # a triangle of zero area
        f"{root}/test_invisible_mesh",
        vertices=np.full((3, 3), 1.5, np.float32),
        faces=np.array([[0, 1, 2]], np.uint32),
        color=LAYER_COLORS["sfw"],
    )
    dots = session.scene.add_point_cloud(
        f"{root}/test_invisible_points",
        points=np.random.default_rng(0).uniform(0.5, 3.0, (500, 3)).astype(np.float32),
        colors=LAYER_COLORS["pinv"],
        point_size=0.0,
    )
    try:
        for node, what in ((mesh, "a mesh of zero area"), (dots, "points of size 0")):
            with pytest.raises(AssertionError, match=f"{what} not drawn"):
                check_drawn(page, [node], what, tries=1)  # nothing to wait for
    finally:
        mesh.remove()
        dots.remove()
    session.root.visible = False  # what hide_scene=True does from the start
    try:
        with pytest.raises(AssertionError, match="scene not drawn"):
            check_scene(page, app, tries=1)
        with pytest.raises(AssertionError, match="not drawn in the palette"):
            check_layers(page, app, tries=1)
    finally:
        session.root.visible = True
