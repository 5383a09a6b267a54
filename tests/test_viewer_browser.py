"""End to end: ``cdpr-ws view`` in a real headless Debian chromium, driven by playwright.

The test starts the viewer as a subprocess on 127.0.0.1 with a free port (``--port 0``;
the URL is read from its first line of output), opens it in chromium (the system
binary, never a downloaded one, with a fresh profile and every request to a host other
than 127.0.0.1 aborted), waits for the WebGL canvas to render, checks that it is not
blank and that the GUI panels are there, checks that a second tab has its own pose,
saves screenshots to ``test-artifacts/`` (git-ignored), and stops the viewer with
SIGINT, as Ctrl-C does, checking it exits cleanly. Every process it starts is stopped.

Chromium must be installed (``apt-get install chromium``; ``.ci/run`` does it); the
test fails, it does not skip, when it is missing.
"""

from __future__ import annotations

import io
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from cdpr_ws_viz.util import CHROMIUM, CHROMIUM_ARGS

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
VIEWPORT = {"width": 1400, "height": 900}
MIN_STD = 8.0
"""A rendered scene has a grey-level standard deviation above this over the canvas; an
empty (uniform) canvas has 0."""

PAPER_POSE = ["2.5", "3", "0.5", "0", "0", "0"]


def _reader(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put(None)


def _start_viewer() -> tuple[subprocess.Popen, str, queue.Queue]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "cdpr_ws", "view", "--host", "127.0.0.1", "--port", "0"]
    proc = subprocess.Popen(
        [*cmd, "--pose", *PAPER_POSE],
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


def _grey_std(png: bytes) -> float:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    return float(img.std())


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


def test_viewer_renders_in_headless_chromium(tmp_path):
    if not Path(CHROMIUM).exists():
        pytest.fail(
            f"{CHROMIUM} is missing: install Debian chromium (apt-get install -y chromium); "
            ".ci/run installs it"
        )
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    proc, url, lines = _start_viewer()
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                str(tmp_path / "profile"),
                executable_path=CHROMIUM,
                headless=True,
                args=list(CHROMIUM_ARGS),
                viewport=VIEWPORT,
            )
            try:
                ctx.route("**/*", _local_only)
                page = _open(ctx, url)
                # the GUI panels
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
                _dismiss_notifications(page)

                # the canvas renders: not blank
                canvas = page.locator("canvas").first
                deadline = time.monotonic() + 60.0
                std = 0.0
                while time.monotonic() < deadline:
                    std = _grey_std(canvas.screenshot())
                    if std > MIN_STD:
                        break
                    time.sleep(0.5)
                time.sleep(1.0)  # let the last frames land before the screenshots
                (ARTIFACTS / "viewer-canvas.png").write_bytes(canvas.screenshot())
                page.screenshot(path=str(ARTIFACTS / "viewer.png"))
                std = _grey_std(canvas.screenshot())
                assert std > MIN_STD, f"canvas looks blank (grey std {std:.2f})"

                # a second tab has its own pose: moving its x slider leaves the first alone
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
                assert float(sliders.first.get_attribute("aria-valuenow")) == pytest.approx(2.5)
                assert _cell(page, 1, 1) == tau1
                assert _cell(page2, 1, 1) != tau1
                page2.close()
            finally:
                ctx.close()
    finally:
        code, out = _stop_viewer(proc, lines)
    assert code == 0, out
    assert "cdpr-ws view: stopped" in out
    assert "Traceback" not in out, out
