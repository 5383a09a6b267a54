"""The *Files and designs* folder of the Workspace tab: load a saved workspace or a
robot TOML (picked from the ones found under a search folder, or typed), compare one
set of two designs' saved workspaces (design B's frame drawn too), and export the view
and the release plots."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from cdpr_ws.errors import CdprError, InputError
from cdpr_ws.palette import COMPARE_COLORS, hex_color
from cdpr_ws.robot import load_robot
from cdpr_ws.workspace import NPZ_NAME, SUMMARY_NAME, load_workspace

from ..compare import PARTS, Comparison, compare_results
from ..scene import frame_edges
from ..util import MessageBox, check_option, guard, html_table, watch

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = ["CURRENT", "FilesPanel", "check_path", "composite_png", "find_saved"]

CURRENT = "current"
"""Typed as design A or B: the workspace the tabs show."""

EXPORT_SIZE = (900, 1400)
"""Height and width of an exported view [pixels]."""

EXPORT_BACKGROUND = (255, 255, 255)
"""Default background of an exported view (RGB): white, so the dark frame edges and
exit points show (the browser renders the scene on a transparent background)."""

TYPED = "(typed path)"
"""The *found* dropdown's entry for "use the path field as typed"."""

SEARCH_DEPTH = 3
"""How deep under the search folder saved workspaces and robot files are looked for."""

MAX_FOUND = 200
"""Most entries the search lists."""

SKIP_DIRS = {".git", ".venv", "node_modules", "__pycache__", ".pytest_cache"}


def find_saved(root: str | Path, depth: int = SEARCH_DEPTH) -> list[tuple[str, str]]:
    """Saved workspaces and robot TOMLs under ``root`` (``depth`` levels down), as
    (kind, path relative to ``root``) with kind "workspace" (a folder holding
    workspace.npz and summary.json) or "robot" (a ``.toml`` file: a sweep's
    ``best.toml``, a design's robot file). Sorted by path; at most :data:`MAX_FOUND`."""
    base = Path(root)
    found: list[tuple[str, str]] = []

    def walk(folder: Path, level: int) -> None:
        try:
            entries = sorted(folder.iterdir())
        except OSError:
            return
        names = {e.name for e in entries}
        if NPZ_NAME in names and SUMMARY_NAME in names:
            found.append(("workspace", str(folder.relative_to(base)) or "."))
        for e in entries:
            if len(found) >= MAX_FOUND:
                return
            if e.is_file() and e.suffix == ".toml" and e.name != "pyproject.toml":
                found.append(("robot", str(e.relative_to(base))))
            elif e.is_dir() and level < depth and e.name not in SKIP_DIRS:
                walk(e, level + 1)

    if base.is_dir():
        walk(base, 0)
    return found[:MAX_FOUND]


def composite_png(rgba: np.ndarray, background: tuple[int, int, int]) -> bytes:
    """PNG bytes of a rendered view (H, W, 4) uint8 (or (H, W, 3)) laid over an opaque
    ``background`` RGB: the transparent pixels take the background colour."""
    from PIL import Image

    img = np.asarray(rgba, dtype=float)
    if img.shape[-1] == 4:
        alpha = img[..., 3:4] / 255.0
        rgb = img[..., :3] * alpha + np.asarray(background, dtype=float) * (1.0 - alpha)
    else:
        rgb = img[..., :3]
    buf = io.BytesIO()
    Image.fromarray(np.round(rgb).astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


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
        search: the search folder; found: the saved workspaces and robot files found
            under it (picking one fills ``path``); path: the path field;
            load_workspace_button, load_robot_button: its actions.
        path_a, path_b: the two designs' workspace folders (``current`` or one found);
            compare_kind: the set compared; compare_button; show_compare: the layer.
        comparison: the last :class:`~cdpr_ws_viz.compare.Comparison`, or None;
            frame_b: design B's frame nodes (edges and exit points).
        compare_table: its volumes (HTML); compare_rows: its rows.
        background: the exported view's background colour.
        export_view_button, export_plots_button: downloads (a browser tab only).
        message: errors and notes.
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, scene: viser.SceneApi) -> None:
        self.session = session
        self.scene = scene
        self.comparison: Comparison | None = None
        self.compare_rows: list[list[str]] = []
        self._uses_current = False
        self._nodes: list[Any] = []
        self._nodes_by_part: dict[str, Any] = {}
        self.frame_b: list[Any] = []
        self._robot_b: Any = None
        root = session.context.search_root
        m = session.robot.m
        kinds = ["sfw", "pinv", *(f"rsfw_{k}" for k in range(1, m + 1)), "release_safe"]
        with gui.add_folder("Files and designs", expand_by_default=False):
            self.search = gui.add_text(
                "search folder",
                str(root),
                hint="where saved workspaces and robot files are looked for",
            )
            self.rescan_button = gui.add_button("Find saved workspaces and robots")
            self.found = gui.add_dropdown("found", [TYPED], initial_value=TYPED)
            self.path = gui.add_text("path", "", hint="a saved workspace folder or a robot TOML")
            self.load_workspace_button = gui.add_button("Load workspace folder")
            self.load_robot_button = gui.add_button("Load robot TOML")
            compare_with = session.context.compare_with
            # a folder given at start (cdpr-ws view --design: the base robot's) stays a
            # choice of design B whatever the search finds
            self._pinned = [compare_with] if compare_with else []
            self.path_a = gui.add_dropdown("design A", [CURRENT], initial_value=CURRENT)
            self.path_b = gui.add_dropdown(
                "design B", [CURRENT, *self._pinned], initial_value=compare_with or CURRENT
            )
            self.compare_kind = gui.add_dropdown("set", kinds, initial_value="sfw")
            self.compare_button = gui.add_button("Compare A and B")
            self.show_compare = gui.add_checkbox("show comparison", True, disabled=True)
            gui.add_html(_compare_legend())
            self.compare_table = gui.add_html("")
            self.background = gui.add_rgb("PNG background", EXPORT_BACKGROUND)
            self.export_view_button = gui.add_button("Export view as PNG")
            self.export_plots_button = gui.add_button("Export release plots as HTML")
            self.message = MessageBox(gui)
        msg = self.message
        self.rescan_button.on_click(lambda _e: guard(msg, "not searched", self.rescan))
        watch(
            self.found,
            msg,
            "found",
            self._pick,
            lambda v: check_option(v, "found", self.found.options),
        )
        self.load_workspace_button.on_click(
            lambda _e: guard(msg, "workspace not loaded", self.load_workspace)
        )
        self.load_robot_button.on_click(lambda _e: guard(msg, "robot not loaded", self.load_robot))
        for handle, field in ((self.path_a, "design A"), (self.path_b, "design B")):
            watch(
                handle,
                msg,
                field,
                lambda: None,
                lambda v, h=handle, f=field: check_option(v, f, h.options),
            )
        watch(self.compare_kind, msg, "set", lambda: None, lambda v: check_option(v, "set", kinds))
        self.compare_button.on_click(lambda _e: guard(msg, "not compared", self.compare))
        watch(self.show_compare, msg, "show comparison", self.redraw)
        self.export_view_button.on_click(
            lambda e: guard(msg, "view not exported", lambda: self._download_view(e.client))
        )
        self.export_plots_button.on_click(
            lambda e: guard(msg, "plots not exported", lambda: self._download_plots(e.client))
        )
        guard(msg, "not searched", self.rescan)
        if compare_with and session.context.store.result is not None:
            guard(msg, "not compared", self.compare)  # the design against its base at once

    # ------------------------------------------------------------ finding
    def rescan(self) -> int:
        """List the saved workspaces and robot files under the search folder in *found*
        and in *design A* / *design B*; returns how many were found."""
        root = check_path(self.search.value, "search folder", folder=True)
        found = find_saved(root)
        self._found = {f"{kind}: {rel}": str(root / rel) for kind, rel in found}
        self.found.options = [TYPED, *self._found]
        folders = [str(root / rel) for kind, rel in found if kind == "workspace"]
        for handle in (self.path_a, self.path_b):
            keep = handle.value
            handle.options = [CURRENT, *folders, *(f for f in self._pinned if f not in folders)]
            handle.value = keep if keep in handle.options else CURRENT
        return len(found)

    def _pick(self) -> None:
        if self.found.value != TYPED:
            self.path.value = self._found[self.found.value]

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
            robot_b = res_b.robot() if res_b.robot_toml else None
        except CdprError as err:
            self.drop()
            self.message.show(f"not compared: {err}")
            return False
        self.comparison = comp
        self._uses_current = CURRENT in (self.path_a.value, self.path_b.value)
        self._robot_b = robot_b
        self.compare_rows = comp.table()
        self.compare_table.content = html_table(
            ["", "points", "volume [m³]"], self.compare_rows, css_class="cdpr-compare-table"
        )
        self.show_compare.disabled = False
        frame = (
            f"; design B's frame ({robot_b.name}) drawn in pink"
            if robot_b is not None
            else "; design B carries no robot, its frame is not drawn"
        )
        self.message.show(f"A: {name_a}; B: {name_b}{frame}", "info")
        self.session.workspace_panel.refresh_layers()  # redraws the comparison and the key
        return True

    def workspace_changed(self) -> None:
        """The shown workspace changed: a comparison made with it is dropped (said)."""
        if self.comparison is not None and self._uses_current:
            self.drop()
            self.message.show(
                "comparison dropped: the shown workspace (design A or B = current) changed; "
                "compare again",
                "warning",
            )

    def drop(self) -> None:
        """Forget the comparison: its layer, design B's frame and its table."""
        self.comparison = None
        self._robot_b = None
        self.compare_rows = []
        self.compare_table.content = ""
        self.show_compare.disabled = True
        self.remove_nodes()

    def nodes(self) -> dict[str, Any]:
        """The comparison's point clouds by part (empty parts have none)."""
        return dict(self._nodes_by_part)

    def key_rows(self) -> list[tuple[str, tuple[int, int, int]]]:
        """The comparison's entries of the colour key (none when it is not shown)."""
        if self.comparison is None or not self.show_compare.value:
            return []
        names = {"only_a": "only in A", "only_b": "only in B", "both": "in both"}
        rows = [(names[p], COMPARE_COLORS[p]) for p in PARTS]
        if self._robot_b is not None:
            rows.append(("design B's frame", COMPARE_COLORS["only_b"]))
        return rows

    def part_at(self, point: np.ndarray) -> str | None:
        """The comparison's part ("only in A", ...) at the grid point ``point`` (3,) [m],
        or None (no comparison, or the point is off its grid or in neither)."""
        comp = self.comparison
        if comp is None:
            return None
        ijk = np.round((np.asarray(point) - comp.box_min) / comp.step).astype(int)
        shape = np.array(comp.masks["both"].shape)
        if np.any(ijk < 0) or np.any(ijk >= shape):
            return None
        names = {"only_a": "only in A", "only_b": "only in B", "both": "in both"}
        for part in PARTS:
            if comp.masks[part][tuple(ijk)]:
                return names[part]
        return None

    def _part_mask(self, comp: Comparison, part: str) -> np.ndarray:
        """The part's mask under the Workspace tab's slice (the same plane or side)."""
        from types import SimpleNamespace

        from .workspace import slice_mask

        mask = comp.masks[part]
        wp = self.session.workspace_panel
        axis = wp.slice_axis.value
        if axis == "off":
            return mask
        grid = SimpleNamespace(box_min=comp.box_min, step=comp.step, shape=mask.shape)
        side = "plane" if wp.slice_mode.value == "cross-section" else "near"
        return mask & slice_mask(grid, "xyz".index(axis), float(wp.slice_at.value), side)

    def redraw(self) -> None:
        """Draw the comparison (its parts under the slice) and design B's frame, or
        nothing when there is none or it is hidden."""
        with self.session.lock:
            self.remove_nodes()
            comp = self.comparison
            if comp is None or not self.show_compare.value or self.session.closed:
                return
            root = f"{self.session.root_name}/compare"
            for part in PARTS:
                sel = self._part_mask(comp, part)
                if not sel.any():
                    continue
                pts = comp.box_min + comp.step * np.argwhere(sel)
                node = self.scene.add_point_cloud(
                    f"{root}/{part}",
                    points=pts.astype(np.float32),
                    colors=COMPARE_COLORS[part],  # sRGB, drawn as given
                    point_size=0.4 * comp.step,
                    point_shape="circle",
                    point_shading="flat",
                    precision="float32",
                )
                self._nodes.append(node)
                self._nodes_by_part[part] = node
            if self._robot_b is not None:
                from ..colors import display_colors

                color = COMPARE_COLORS["only_b"]
                self.frame_b = [
                    self.scene.add_line_segments(
                        f"{root}/frame_b/edges",
                        points=frame_edges(self._robot_b).astype(np.float32),
                        colors=tuple(int(v) for v in display_colors(np.array(color))),
                        thickness=2.0,
                        thickness_units="screen",
                    ),
                    self.scene.add_point_cloud(
                        f"{root}/frame_b/exit_points",
                        points=self._robot_b.a.astype(np.float32),
                        colors=color,
                        point_size=0.05,
                        point_shape="circle",
                        precision="float32",
                    ),
                ]
                self._nodes.extend(self.frame_b)

    def remove_nodes(self) -> None:
        """Remove the comparison's nodes (and design B's frame) from the scene."""
        for node in self._nodes:
            node.remove()
        self._nodes = []
        self._nodes_by_part = {}
        self.frame_b = []

    # ------------------------------------------------------------ export
    def plots_html(self) -> bytes:
        """The Release tab's polygon and tension plots as one standalone HTML page
        (plotly.js inlined, so it opens offline), each with its legend, under the cable
        key; raises InputError with no plan."""
        import copy

        from .release import cable_key_html

        rp = self.session.release_panel
        if rp.trajectory is None:
            raise InputError("no release is planned: plan one in the Release tab first")
        parts = []
        for k, fig in enumerate((rp.polygon_plot.figure, rp.tension_plot.figure)):
            fig = copy.deepcopy(fig)
            fig.update_layout(showlegend=True, legend={"title": {"text": "traces"}})
            parts.append(fig.to_html(full_html=False, include_plotlyjs=(k == 0)))
        body = "\n".join(parts)
        title = f"cdpr-ws release of cable {rp.trajectory.cable} ({self.session.robot.name})"
        return (
            f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{title}</title></head>'
            f"<body><h3>{title}</h3>{cable_key_html(self.session.robot.m)}{body}</body></html>"
        ).encode()

    def view_png(self, client: viser.ClientHandle) -> bytes:
        """The browser tab's current 3-D view rendered as PNG bytes, on the *PNG
        background* colour."""
        img = client.get_render(*EXPORT_SIZE, transport_format="png", timeout=60.0)
        return composite_png(np.asarray(img), tuple(int(v) for v in self.background.value))

    def _download_view(self, client: viser.ClientHandle | None) -> None:
        if client is None:
            self.message.show("export needs a browser tab")
            return
        client.send_file_download("cdpr-ws-view.png", self.view_png(client), save_immediately=True)
        self.message.show("view exported: cdpr-ws-view.png", "info")

    def _download_plots(self, client: viser.ClientHandle | None) -> None:
        html = self.plots_html()
        if client is None:
            self.message.show("export needs a browser tab")
            return
        client.send_file_download("cdpr-ws-release.html", html, save_immediately=True)
        self.message.show("plots exported: cdpr-ws-release.html", "info")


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
