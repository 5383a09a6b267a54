"""Take the documentation screenshots of the Workspace tab's layers in headless chromium.

    python3 viz/examples/04_layer_screenshots.py [--out docs/img] [--step 0.1]

Runs a viewer in this process on 127.0.0.1 (a free port) with CRAFT's workspace
computed at ``--step``, opens it in Debian chromium (/usr/bin/chromium, driven by
playwright, every request to a host other than 127.0.0.1 aborted), sets the layers
through the tab's GUI handles and saves:

* ``viewer-release-map.png``: the release map (releasable cables per SFW point), cut by
  a y plane with the far side hidden, so the interior shows;
* ``viewer-min-tension.png``: ``min_tension_1`` [N] in a z cross-section;
* ``viewer-slice.png``: RSFW_1 (larger orange dots) inside the SFW (green), cut by an
  x plane, the far side hidden;
* ``viewer-translucent.png``: the same as meshes, the far side translucent;
* ``viewer-layers.png``: the SFW and RSFW_1 meshes at once, at opacity 0.25.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

from cdpr_ws import load_robot
from cdpr_ws.workspace import Grid, compute_workspace
from cdpr_ws_viz.app import ViewerApp
from cdpr_ws_viz.util import CHROMIUM, CHROMIUM_ARGS


def _local_only(route) -> None:
    if urlparse(route.request.url).hostname in ("127.0.0.1", None):
        route.continue_()
    else:
        route.abort()


def _shrink(path: Path) -> None:
    """Store the screenshot with a 256-colour palette (a third of the size)."""
    from PIL import Image

    with Image.open(path) as img:
        small = img.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def _reset(wp) -> None:
    for cb in wp.toggles.values():
        cb.value = False
    wp.slice_axis.value = "off"
    wp.style.value = "points"


def shoot(out: Path, step: float) -> list[Path]:
    """Write the screenshots into ``out``; returns their paths."""
    from playwright.sync_api import sync_playwright

    robot = load_robot("craft")
    app = ViewerApp(robot, host="127.0.0.1", port=0, initial_pose=np.array([2.5, 3, 0.5, 0, 0, 0]))
    app.context.store.show(compute_workspace(robot, Grid.default(robot, step=step)), "example")
    written = []
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=CHROMIUM, headless=True, args=list(CHROMIUM_ARGS)
            )
            try:
                page = browser.new_page(viewport={"width": 1500, "height": 1000})
                page.route("**/*", _local_only)
                page.goto(app.url)
                page.locator("table.cdpr-cable-table").wait_for(timeout=60000)
                for b in page.locator(".mantine-Notification-root button").all():
                    b.click()
                page.get_by_role("tab", name="Workspace").click()
                while not app.sessions:
                    time.sleep(0.1)
                session = next(iter(app.sessions.values()))
                wp = session.workspace_panel

                def save(name: str) -> None:
                    time.sleep(3.0)  # let the nodes reach the canvas
                    path = out / name
                    page.screenshot(path=str(path))
                    _shrink(path)
                    written.append(path)

                out.mkdir(parents=True, exist_ok=True)
                _reset(wp)
                wp.toggles["release_map"].value = True
                wp.slice_axis.value = "y"
                wp.slice_mode.value = "hide beyond"
                wp.slice_at.value = 2.1
                save("viewer-release-map.png")

                wp.map_mode.value = "min_tension_k"
                wp.rsfw_cable.value = "1"
                wp.slice_axis.value = "z"
                wp.slice_mode.value = "cross-section"
                wp.slice_at.value = 1.0
                save("viewer-min-tension.png")

                _reset(wp)
                wp.toggles["sfw"].value = True
                wp.toggles["rsfw_k"].value = True
                wp.slice_axis.value = "x"
                wp.slice_mode.value = "hide beyond"
                wp.slice_at.value = 1.9
                save("viewer-slice.png")
                wp.style.value = "mesh"
                wp.opacity.value = 0.6
                wp.slice_mode.value = "translucent beyond"
                save("viewer-translucent.png")

                _reset(wp)
                wp.style.value = "mesh"
                wp.opacity.value = 0.25
                wp.toggles["sfw"].value = True
                wp.toggles["rsfw_k"].value = True
                save("viewer-layers.png")
            finally:
                browser.close()
    finally:
        app.stop()
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--step", type=float, default=0.1, help="grid step [m]")
    args = parser.parse_args()
    for path in shoot(args.out, args.step):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
