"""The *Files and designs* folder of the Workspace tab: load a saved workspace or a
robot TOML by path, compare one set of two designs' saved workspaces, and export the
view and the release plots."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from cdpr_ws.errors import CdprError, InputError
from cdpr_ws.palette import COMPARE_COLORS, hex_color
from cdpr_ws.robot import load_robot
from cdpr_ws.workspace import load_workspace

from ..compare import PARTS, Comparison, compare_results
from ..util import MessageBox, html_table

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = ["CURRENT", "FilesPanel", "check_path"]

CURRENT = "current"
"""Typed as design A or B: the workspace the tabs show."""

EXPORT_SIZE = (900, 1400)
"""Height and width of an exported view [pixels]."""


def check_path(text: str, field: str, *, folder: bool) -> Path:
    """The path typed in ``field``: an existing folder (``folder``) or file (raises
    InputError naming the field and the path)."""
    raw = str(text).strip()
    if not raw:
        raise InputError(f"{field}: type a path")
    path = Path(raw).expanduser()
    if folder and not path.is_dir():
        raise InputError(f"{field}: {raw} is not a folder")
    if not folder and not path.is_file():
        raise InputError(f"{field}: {raw} is not a file")
    return path


class FilesPanel:
    """Loading, design comparison and export.

    Attributes:
        path: the path field; load_workspace_button, load_robot_button: its actions.
        path_a, path_b: the two designs' workspace folders (or ``current``);
            compare_kind: the set compared; compare_button; show_compare: the layer.
        comparison: the last :class:`~cdpr_ws_viz.compare.Comparison`, or None.
        compare_table: its volumes (HTML); compare_rows: its rows.
        export_view_button, export_plots_button: downloads (a browser tab only).
        message: errors and notes.
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, scene: viser.SceneApi) -> None:
        self.session = session
        self.scene = scene
        self.comparison: Comparison | None = None
        self.compare_rows: list[list[str]] = []
        self._nodes: list[Any] = []
        self._nodes_by_part: dict[str, Any] = {}
        with gui.add_folder("Files and designs", expand_by_default=False):
            self.path = gui.add_text("path", "", hint="a saved workspace folder or a robot TOML")
            self.load_workspace_button = gui.add_button("Load workspace folder")
            self.load_workspace_button.on_click(lambda _e: self.load_workspace())
            self.load_robot_button = gui.add_button("Load robot TOML")
            self.load_robot_button.on_click(lambda _e: self.load_robot())
            self.path_a = gui.add_text("design A", CURRENT, hint="saved workspace folder")
            compare_with = session.context.compare_with or ""
            self.path_b = gui.add_text("design B", compare_with, hint="saved workspace folder")
            self.compare_kind = gui.add_text("set", "sfw", hint="sfw, pinv, rsfw_k, ...")
            self.compare_button = gui.add_button("Compare A and B")
            self.compare_button.on_click(lambda _e: self.compare())
            self.show_compare = gui.add_checkbox("show comparison", True, disabled=True)
            self.show_compare.on_update(lambda _e: self._draw())
            gui.add_html(_compare_legend())
            self.compare_table = gui.add_html("")
            self.export_view_button = gui.add_button("Export view as PNG")
            self.export_view_button.on_click(lambda e: self._download_view(e.client))
            self.export_plots_button = gui.add_button("Export release plots as HTML")
            self.export_plots_button.on_click(lambda e: self._download_plots(e.client))
            self.message = MessageBox(gui)
        if compare_with and session.context.store.result is not None:
            self.compare()  # the design against its base, from the first look

    # ------------------------------------------------------------ loading
    def load_workspace(self) -> bool:
        """Load the folder in the path field into every tab; False (and a message) when
        it is not a saved workspace of this robot."""
        try:
            folder = check_path(self.path.value, "path", folder=True)
            self.session.context.store.load(folder, owner=self.session.label)
        except CdprError as err:
            self.message.show(f"workspace not loaded: {err}")
            return False
        self.message.show(f"loaded {folder} for every tab", "info")
        return True

    def load_robot(self) -> bool:
        """Load the robot TOML in the path field and show it in every tab (the shown
        workspace is dropped); False (and a message) on a bad file."""
        try:
            path = check_path(self.path.value, "path", folder=False)
            robot = load_robot(path)
            context = self.session.context
            if self.session not in context.sessions:
                context.sessions.append(self.session)  # a session without an app
            context.switch_robot(robot, str(path), self.session.label)
        except CdprError as err:
            self.message.show(f"robot not loaded: {err}")
            return False
        return True

    # ------------------------------------------------------------ comparison
    def _result(self, text: str, field: str) -> tuple[Any, str]:
        if text.strip() == CURRENT:
            res = self.session.context.store.result
            if res is None:
                raise InputError(f"{field}: no workspace is shown yet")
            return res, "the shown workspace"
        folder = check_path(text, field, folder=True)
        return load_workspace(folder), str(folder)

    def compare(self) -> bool:
        """Compare the set of design A and design B; False (and a message) on an error."""
        try:
            res_a, name_a = self._result(self.path_a.value, "design A")
            res_b, name_b = self._result(self.path_b.value, "design B")
            comp = compare_results(res_a, res_b, self.compare_kind.value.strip(), name_a, name_b)
        except CdprError as err:
            self.message.show(f"not compared: {err}")
            return False
        self.comparison = comp
        self.compare_rows = comp.table()
        self.compare_table.content = html_table(
            ["", "points", "volume [m³]"], self.compare_rows, css_class="cdpr-compare-table"
        )
        self.show_compare.disabled = False
        self.message.show(f"A: {name_a}; B: {name_b}", "info")
        self._draw()
        return True

    def nodes(self) -> dict[str, Any]:
        """The comparison's point clouds by part (empty parts have none)."""
        return dict(self._nodes_by_part)

    def _draw(self) -> None:
        with self.session.lock:
            self.remove_nodes()
            comp = self.comparison
            if comp is None or not self.show_compare.value:
                return
            for part in PARTS:
                pts = comp.points(part)
                if len(pts) == 0:
                    continue
                node = self.scene.add_point_cloud(
                    f"{self.session.root_name}/compare/{part}",
                    points=pts.astype(np.float32),
                    colors=COMPARE_COLORS[part],  # sRGB, drawn as given
                    point_size=0.4 * comp.step,
                    point_shape="circle",
                    point_shading="flat",
                    precision="float32",
                )
                self._nodes.append(node)
                self._nodes_by_part[part] = node

    def remove_nodes(self) -> None:
        """Remove the comparison's nodes from the scene."""
        for node in self._nodes:
            node.remove()
        self._nodes = []
        self._nodes_by_part = {}

    # ------------------------------------------------------------ export
    def plots_html(self) -> bytes:
        """The Release tab's polygon and tension plots as one standalone HTML page
        (plotly.js inlined, so it opens offline); raises InputError with no plan."""
        rp = self.session.release_panel
        if rp.trajectory is None:
            raise InputError("no release is planned: plan one in the Release tab first")
        parts = []
        for k, fig in enumerate((rp.polygon_plot.figure, rp.tension_plot.figure)):
            parts.append(fig.to_html(full_html=False, include_plotlyjs=(k == 0)))
        body = "\n".join(parts)
        title = f"cdpr-ws release of cable {rp.trajectory.cable}"
        return (
            f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title></head>'
            f"<body><h3>{title}</h3>{body}</body></html>"
        ).encode()

    @staticmethod
    def view_png(client: viser.ClientHandle) -> bytes:
        """The browser tab's current 3-D view rendered as PNG bytes."""
        from PIL import Image

        img = client.get_render(*EXPORT_SIZE, transport_format="png")
        buf = io.BytesIO()
        Image.fromarray(np.asarray(img)[..., :3]).save(buf, format="PNG")
        return buf.getvalue()

    def _download_view(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            self.message.show("export needs a browser tab")
            return
        client.send_file_download("cdpr-ws-view.png", self.view_png(client))

    def _download_plots(self, client: viser.ClientHandle | None) -> None:
        try:
            html = self.plots_html()
        except CdprError as err:
            self.message.show(f"not exported: {err}")
            return
        if client is None:
            self.message.show("export needs a browser tab")
            return
        client.send_file_download("cdpr-ws-release.html", html)


def _compare_legend() -> str:
    sw = (
        "display:inline-block;width:12px;height:10px;margin:0 3px 0 8px;"
        "vertical-align:middle;border-radius:2px;background:{}"
    )
    items = "".join(
        f'<span style="{sw.format(hex_color(COMPARE_COLORS[p]))}"></span>{p.replace("_", " ")}'
        for p in PARTS
    )
    return f'<div style="font-size:0.8em;padding:2px 8px">{items}</div>'
