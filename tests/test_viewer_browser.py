"""End to end: the viewer in a real headless Debian chromium, driven by playwright.

One chromium (the system binary, never a downloaded one; a fresh context per test and
every request to a host other than 127.0.0.1 aborted) serves three tests:

* a :class:`~cdpr_ws_viz.app.ViewerApp` in this process (so the test can hide scene
  nodes and read what it sent), with a saved workspace: the GUI panels are there; the
  robot's nodes change the canvas (rendered with and without them); a layer's pixels
  have the palette's colour; the Workspace tab's release-map checkbox and the Release
  tab's Plan button, clicked in the page, draw the release map and the polygon plot;
  the exported view is a rendered PNG; a second tab has its own pose;
* inputs typed in the page's number boxes and text fields (out of range, NaN, text)
  are refused on the server with a red message, and a dropdown choice the result
  cannot serve says so;
* meshes, the comparison layer and the retreat path each change the canvas (rendered
  with and without their nodes); the exported PNG has a light background and the
  frame's dark pixels;
* the same checks on a viewer started with the test-only ``break_layers`` switch
  (meshes at opacity 0, comparison dots of size 0, no retreat path) and then with its
  scene root hidden must fail: this proves they see each layer and the scene.

Screenshots go to ``test-artifacts/`` (git-ignored). Every process started is stopped.
``cdpr-ws view`` itself (a subprocess, stopped by SIGINT) is tested without a browser in
``tests/test_viewer.py``.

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


def check_drawn(page, nodes, what: str, tries: int = 4) -> float:
    """The canvas rendered with and without ``nodes`` differs in more than
    :data:`SCENE_DIFF` of its pixels; returns the fraction. Raises AssertionError
    naming ``what`` when it does not (or there are no nodes)."""
    assert nodes, f"{what} not drawn: no scene node"
    canvas = page.locator("canvas").first
    diff = 0.0
    for _ in range(tries):
        _settle()
        shown = _rgb(canvas.screenshot(timeout=120000))
        for n in nodes:
            n.visible = False
        _settle()
        hidden = _rgb(canvas.screenshot(timeout=120000))
        for n in nodes:
            n.visible = True
        diff = float(np.any(np.abs(shown - hidden) > 40, axis=-1).mean())
        if diff > SCENE_DIFF:
            return diff
    raise AssertionError(f"{what} not drawn: its nodes change {diff:.2%} of the canvas")


RETREAT_POSE = np.array([0.8, 0.8, 1.2, 0.0, 0.0, 0.0])
"""A pose outside RSFW_1, from where the retreat planner moves the platform."""


def check_every_layer(page, app) -> None:
    """The SFW mesh, a comparison and a retreat path each change the canvas."""
    session = _session(app)
    wp, fp = session.workspace_panel, session.files_panel
    wp.style.value = "mesh"
    wp.toggles["sfw"].value = True
    check_drawn(page, [wp.node("sfw")], "the sfw mesh")
    wp.toggles["sfw"].value = False
    wp.style.value = "points"
    fp.path_a.value = fp.path_b.value = "current"
    assert fp.compare(), fp.message.text
    check_drawn(page, list(fp.nodes().values()), "the comparison")
    fp.show_compare.value = False
    session.pose_panel.set_pose(RETREAT_POSE)
    rp = session.release_panel
    rp.retreat.value = True
    rp.plan()
    check_drawn(page, list(session.path_nodes), "the retreat path")
    rp.retreat.value = False
    session.pose_panel.set_pose(np.array([float(v) for v in PAPER_POSE]))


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


def _message(page, text: str) -> None:
    page.locator(".cdpr-message.cdpr-error", has_text=text).first.wait_for(timeout=30000)


def check_inputs(page, app) -> None:
    """Bad values typed in the page are refused on the server with a red message."""
    session = _session(app)
    page.get_by_role("tab", name="Pose").click()
    x_box = _field(page, "x [m]")  # the x slider's number box
    _type(page, x_box, "9")  # out of range: the browser sends it, the server refuses it
    _message(page, "x = 9 m is outside")
    assert session.pose_panel.pose()[0] == pytest.approx(2.5)
    for text in ("abc", "nan"):  # the number box takes no letters: nothing is sent
        _type(page, x_box, text)
        page.wait_for_timeout(300)
        assert session.pose_panel.pose()[0] == pytest.approx(2.5)
    _type(page, x_box, "-5")
    _message(page, "x = -5 m is outside")
    page.get_by_role("tab", name="Workspace").click()
    _type(page, _field(page, "mesh opacity"), "-1")
    _message(page, "mesh opacity = -1 is outside")
    assert session.workspace_panel.opacity.value == pytest.approx(0.35)
    step = _field(page, "step [m]")
    for text, expect in (
        ("1e9", "step = 1e9 m is outside"),
        ("nan", "not a finite"),
        ("abc", "is not a number"),
    ):
        step.fill(text)
        page.get_by_text("Compute workspace").click()
        _message(page, expect)
    step.fill("0.1")
    # a dropdown choice the result cannot serve: capacity margin without capacity data
    session.workspace_panel.toggles["release_map"].value = True
    _field(page, "release map of").click()
    page.get_by_role("option", name="capacity margin").click()
    _message(page, "needs the capacity kind")
    session.workspace_panel.map_mode.value = "releasable cables"
    session.workspace_panel.toggles["release_map"].value = False
    session.pose_panel.message.clear()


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


def test_the_scene_the_release_map_and_the_polygon_are_drawn(browser, saved_workspace):
    app = _app(saved_workspace)
    try:
        ctx, page = _page(browser, app)
        try:
            check_panels(page)
            assert check_scene(page, app) > SCENE_DIFF
            page.locator("canvas").first.screenshot(path=str(ARTIFACTS / "viewer-canvas.png"))
            check_export(app)
            check_inputs(page, app)
            check_every_layer(page, app)
            check_layers(page, app)
            page.screenshot(path=str(ARTIFACTS / "viewer-release-map.png"))
            check_polygon_plot(page)
            page.screenshot(path=str(ARTIFACTS / "viewer.png"))
            check_second_tab(ctx, page, app.url)
        finally:
            ctx.close()
    finally:
        app.stop()


def test_the_checks_fail_when_layers_or_the_scene_are_not_drawn(browser, saved_workspace):
    """The test-only switches draw meshes at opacity 0, comparison dots of size 0 and no
    retreat path, then hide the whole scene: each check must notice."""
    app = _app(saved_workspace, break_layers=("meshes", "comparison", "retreat"))
    try:
        ctx, page = _page(browser, app)
        try:
            session = _session(app)
            wp, fp = session.workspace_panel, session.files_panel
            wp.style.value = "mesh"
            wp.toggles["sfw"].value = True
            with pytest.raises(AssertionError, match="the sfw mesh not drawn"):
                check_drawn(page, [wp.node("sfw")], "the sfw mesh", tries=2)
            wp.toggles["sfw"].value = False
            wp.style.value = "points"
            fp.path_a.value = fp.path_b.value = "current"
            assert fp.compare()
            with pytest.raises(AssertionError, match="the comparison not drawn"):
                check_drawn(page, list(fp.nodes().values()), "the comparison", tries=2)
            fp.show_compare.value = False
            session.pose_panel.set_pose(RETREAT_POSE)
            session.release_panel.retreat.value = True
            assert session.release_panel.plan()
            with pytest.raises(AssertionError, match="the retreat path not drawn"):
                check_drawn(page, list(session.path_nodes), "the retreat path")
            session.root.visible = False  # what hide_scene=True does from the start
            with pytest.raises(AssertionError, match="scene not drawn"):
                check_scene(page, app, tries=2)
            with pytest.raises(AssertionError, match="not drawn in the palette"):
                check_layers(page, app, tries=3)
        finally:
            ctx.close()
    finally:
        app.stop()
