"""Take the documentation screenshot of the viewer in headless chromium.

    python3 viz/examples/03_screenshot.py [--out docs/img/viewer.png]

Starts ``cdpr-ws view`` on 127.0.0.1 (a free port) at the paper's release pose,
computes the workspace at a 0.1 m step, shows RSFW_1 as a semi-transparent mesh,
plans the release of cable 1 and moves the time slider to the end of the rise (cable
1 slack), then saves the page. Needs Debian chromium at /usr/bin/chromium and the
playwright Python package (no browser download). Every request to a host other than
127.0.0.1 is aborted.
"""

from __future__ import annotations

import argparse
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import urlparse

from cdpr_ws_viz.util import CHROMIUM, CHROMIUM_ARGS


def _local_only(route) -> None:
    if urlparse(route.request.url).hostname in ("127.0.0.1", None):
        route.continue_()
    else:
        route.abort()


def _select(page, label: str, option: str) -> None:
    """Choose ``option`` in the viser dropdown labelled ``label``."""
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def _type_slider(page, label: str, value: str) -> None:
    """Type ``value`` into the number box of the slider labelled ``label`` (arrow keys
    would also move viser's camera)."""
    exact = re.compile(f"^{re.escape(label)}$")
    target = page.locator("label").filter(has_text=exact).first.get_attribute("for")
    box = page.locator(f'[id="{target}"]').locator("xpath=following-sibling::*//input")
    box.fill(value)
    box.press("Enter")


def shoot(out: Path) -> None:
    from playwright.sync_api import sync_playwright

    cmd = [sys.executable, "-m", "cdpr_ws", "view", "--host", "127.0.0.1", "--port", "0"]
    proc = subprocess.Popen(
        [*cmd, "--pose", "2.5", "3", "0.5", "0", "0", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        url = None
        for line in proc.stdout:
            m = re.search(r"at (http://127\.0\.0\.1:\d+) ", line)
            if m:
                url = m.group(1)
                break
        if url is None:
            raise SystemExit("the viewer printed no URL")
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                headless=True,
                args=list(CHROMIUM_ARGS),
                viewport={"width": 1500, "height": 1100},
            )
            try:
                ctx.route("**/*", _local_only)
                page = ctx.new_page()
                page.goto(url)
                page.locator("table.cdpr-cable-table").wait_for(timeout=60000)
                for b in page.locator(".mantine-Notification-root button").all():
                    b.click()
                page.get_by_role("tab", name="Workspace").click()
                page.get_by_text("Compute workspace").click()
                page.get_by_text("Workspace computed").wait_for(timeout=300000)
                _select(page, "draw as", "mesh")
                page.get_by_text("rsfw_k (cable k released)").click()
                page.get_by_role("tab", name="Release").click()
                page.get_by_text("Plan release at the current pose").click()
                page.get_by_text("polygon area").wait_for(timeout=60000)
                _type_slider(page, "t [s]", "0.2")  # the end of the rise: cable 1 slack
                page.get_by_text("t = 0.200 s,").first.wait_for(timeout=60000)
                time.sleep(3.0)
                out.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(out))
            finally:
                ctx.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/viewer.png"))
    args = parser.parse_args()
    shoot(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
