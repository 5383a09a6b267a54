"""End to end: the viewer in a real headless Debian chromium, driven by playwright.

One chromium (the system binary, never a downloaded one; a fresh context per test and
every request to a host other than 127.0.0.1 aborted) serves three tests:

* a :class:`~cdpr_ws_viz.app.ViewerApp` in this process (so the test can hide scene
  nodes and read what it sent), with a saved workspace: the GUI panels are there; the
  robot's nodes change the canvas (rendered with and without them); a layer's pixels
  have the palette's colour; the Workspace tab's release-map checkbox and the Release
  tab's Plan button, clicked in the page, draw the release map and the polygon plot;
  the exported view is a rendered PNG; a second tab has its own pose;
* the same checks on a viewer started with the test-only ``hide_scene`` switch must
  fail: this proves they see the scene.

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


def check_export(app) -> None:
    """*Export view as PNG* renders the tab's view: a PNG of the export size with the
    frame's dark edges on it."""
    from cdpr_ws_viz.panels.files import EXPORT_SIZE, FilesPanel

    png = FilesPanel.view_png(_session(app).client)
    (ARTIFACTS / "viewer-export.png").write_bytes(png)
    img = _rgb(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and img.shape[:2] == EXPORT_SIZE
    assert np.count_nonzero(img.max(axis=-1) < 120) > 500, "the exported view is blank"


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
            check_layers(page, app)
            page.screenshot(path=str(ARTIFACTS / "viewer-release-map.png"))
            check_polygon_plot(page)
            page.screenshot(path=str(ARTIFACTS / "viewer.png"))
            check_second_tab(ctx, page, app.url)
        finally:
            ctx.close()
    finally:
        app.stop()


def test_the_checks_fail_when_the_scene_is_hidden(browser, saved_workspace):
    """The test-only switch draws nothing: the scene check must notice."""
    app = _app(saved_workspace, hide_scene=True)
    try:
        ctx, page = _page(browser, app)
        try:
            with pytest.raises(AssertionError, match="scene not drawn"):
                check_scene(page, app, tries=2)
            with pytest.raises(AssertionError, match="not drawn in the palette"):
                check_layers(page, app, tries=3)
        finally:
            ctx.close()
    finally:
        app.stop()
