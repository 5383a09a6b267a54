"""The Workspace tab: layers of the static feasible workspaces (paper §3.3, §6.1), the
release map, a slice tool, their volumes, and the computation in the background."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from cdpr_ws.errors import CdprError, InputError
from cdpr_ws.palette import LAYER_COLORS, MIN_TENSION_CMAP

from ..colors import (
    discrete_legend_html,
    gradient_legend_html,
    min_tension_colors,
    releasable_colors,
)
from ..util import MessageBox, fmt, html_table, number_text, read_number

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = [
    "EXTRA_COLOR",
    "LAYERS",
    "LAYER_COLORS",
    "MAP_MODES",
    "SLICE_MODES",
    "WorkspacePanel",
    "mask_shell",
    "shell_points",
    "slice_mask",
]

LAYERS = ("sfw", "pinv", "rsfw_k", "release_safe", "other", "release_map")
"""The layer toggles; ``rsfw_k`` shows the restrained workspace of the selected cable,
``other`` any further set the result holds (capacity margin, interference-free, ...),
and ``release_map`` colours the SFW points by the release map."""

STANDARD_KINDS = ("sfw", "pinv", "release_safe")

EXTRA_COLOR = (140, 86, 75)
"""RGB of a set the palette has no colour for (the ``other`` layer)."""

MAP_MODES = ("releasable cables", "min_tension_k", "capacity margin")
"""What the release map colours a point by: the number of cables that can be released
there (discrete), the lowest tension cable k can be brought down to [N], or the
capacity margin [N] (when the result has the ``capacity`` kind)."""

GEOMETRY_KINDS = ("capacity", "interference_free", "sfw_interference_free")
"""Kinds the "capacity and interference" box adds to a computation."""

SLICE_AXES = ("off", "x", "y", "z")

SLICE_MODES = ("cross-section", "hide beyond", "translucent beyond")
"""The slice tool: only the grid plane nearest the slider; the side up to the plane
(the far side hidden); or that side plus the far side as a faint surface."""

MESH_OPACITY = 0.35
"""Default opacity of the marching-cubes surfaces [-]."""

FAR_OPACITY = 0.12
"""Opacity of the far side of a translucent slice [-]."""

DEFAULT_STEP = 0.1
"""Default grid step of the Compute button [m]."""

STEP_BOUNDS = (0.005, 1.0)
"""Bounds of the step field [m]."""

MIN_AXIS_POINTS = 3
"""A computed grid has at least this many points along each axis."""

MAX_POINTS = 6_000_000
"""Largest grid the Compute button accepts (about a 0.02 m step on CRAFT)."""

POINT_SIZE = {
    "sfw": 0.3,
    "pinv": 0.45,
    "rsfw_k": 0.6,
    "release_safe": 0.75,
    "other": 0.45,
    "release_map": 0.35,
}
"""Dot diameter of each points layer, as a fraction of the grid step [-]. A set nested
in another gets larger dots, so where both hold a grid point the inner set's dot covers
the outer's, and several layers shown at once stay readable."""


def mask_shell(mask: np.ndarray) -> np.ndarray:
    """The points of a boolean grid ``mask`` with at least one of their six neighbours
    outside it (or off the grid): the boundary layer, which hides the interior."""
    from scipy.ndimage import binary_erosion

    return mask & ~binary_erosion(mask, border_value=0)


def _positions(grid: Any, sel: np.ndarray) -> np.ndarray:
    return grid.box_min + grid.step * np.argwhere(sel)


def shell_points(result: Any, kind: str) -> np.ndarray:
    """Positions (K, 3) [m] of the boundary layer (:func:`mask_shell`) of ``kind``."""
    return _positions(result.grid, mask_shell(result.mask(kind)))


def slice_mask(grid: Any, axis: int, at: float, part: str) -> np.ndarray:
    """Grid points selected by a slice plane normal to ``axis`` (0, 1, 2) at ``at`` [m]:
    ``part`` "plane" (the grid plane nearest ``at``), "near" (the points up to and on
    it) or "far" (beyond it). Boolean array of ``grid.shape``."""
    n = grid.shape[axis]
    i0 = int(np.clip(np.round((at - grid.box_min[axis]) / grid.step), 0, n - 1))
    idx = np.arange(n)
    sel = {"plane": idx == i0, "near": idx <= i0, "far": idx > i0}[part]
    shape = [1, 1, 1]
    shape[axis] = n
    return np.broadcast_to(sel.reshape(shape), grid.shape)


def _mask_mesh(result: Any, mask: np.ndarray) -> Any:
    """The marching-cubes surface of any mask of ``result``'s grid (the library's)."""
    part = dataclasses.replace(result, masks={"part": mask}, kinds=("part",))
    return part.mesh("part")


def _capacity_top(res: Any) -> float:
    """The top of the capacity colour scale [N]: the largest margin in the SFW (1 N when
    there is none, so the scale never collapses)."""
    values = np.asarray(res.margin("capacity")[res.mask("capacity")], dtype=float)
    top = float(np.nanmax(values)) if values.size else 0.0
    return top if top > 0 else 1.0


class WorkspacePanel:
    """Layer toggles, release map, slice tool, volumes table and the computation.

    Attributes:
        toggles: checkbox per layer of :data:`LAYERS`.
        rsfw_cable: the cable k of the rsfw_k layer and of min_tension_k ("1".."m").
        other_kind: the set shown by the ``other`` layer.
        style: "points" or "mesh"; opacity: the meshes' opacity [-].
        map_mode: what the release map shows (:data:`MAP_MODES`); map_legend: its legend.
        slice_axis, slice_at, slice_mode: the slice tool.
        table: volumes and fractions (HTML); rows: its last rows.
        step, compute_button, progress: the computation controls.
        message: errors (bad step, failed load or computation) and notices.
        source: where the shown result came from.
        nodes: the scene nodes drawn, by (layer, kind, style[, slice...]).
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, scene: viser.SceneApi) -> None:
        self.session = session
        self.scene = scene
        self.store = session.context.store
        robot = session.robot
        self.nodes: dict[tuple, Any] = {}
        self.rows: list[list[str]] = []
        self.source = gui.add_markdown("No workspace yet: compute one below.")
        self.toggles: dict[str, viser.GuiCheckboxHandle] = {}
        labels = {
            "rsfw_k": "rsfw_k (cable k released)",
            "other": "other set",
            "release_map": "release map",
        }
        for layer in LAYERS:
            cb = gui.add_checkbox(labels.get(layer, layer), False, disabled=True)
            cb.on_update(lambda _e: self.refresh_layers())
            self.toggles[layer] = cb
        self.rsfw_cable = gui.add_dropdown(
            "cable k", [str(i + 1) for i in range(robot.m)], initial_value="1"
        )
        self.rsfw_cable.on_update(lambda _e: self.refresh_layers())
        self.other_kind = gui.add_dropdown("other set", ["none"], initial_value="none")
        self.other_kind.on_update(lambda _e: self.refresh_layers())
        self.map_mode = gui.add_dropdown(
            "release map of", list(MAP_MODES), initial_value=MAP_MODES[0]
        )
        self.map_mode.on_update(lambda _e: self.refresh_layers())
        self.map_legend = gui.add_html("", visible=False)
        self.style = gui.add_dropdown("draw as", ["points", "mesh"], initial_value="points")
        self.style.on_update(lambda _e: self.refresh_layers())
        self.opacity = gui.add_slider(
            "mesh opacity", min=0.05, max=1.0, step=0.05, initial_value=MESH_OPACITY
        )
        self.opacity.on_update(lambda _e: self._set_opacity())
        with gui.add_folder("Slice", expand_by_default=False):
            self.slice_axis = gui.add_dropdown("slice axis", list(SLICE_AXES), initial_value="off")
            self.slice_at = gui.add_slider(
                "slice at [m]", min=0.0, max=1.0, step=0.01, initial_value=0.5
            )
            self.slice_mode = gui.add_dropdown(
                "slice shows", list(SLICE_MODES), initial_value=SLICE_MODES[0]
            )
        self.slice_axis.on_update(lambda _e: self._on_axis())
        self.slice_at.on_update(lambda _e: self.refresh_layers())
        self.slice_mode.on_update(lambda _e: self.refresh_layers())
        self.table = gui.add_html("")
        with gui.add_folder("Compute"):
            self.step = gui.add_text(
                "step [m]",
                number_text(DEFAULT_STEP),
                hint=f"grid spacing of the default box, {STEP_BOUNDS[0]:g} to {STEP_BOUNDS[1]:g} m",
            )
            self.geometry = gui.add_checkbox(
                "capacity and interference",
                False,
                hint="also compute the capacity margin and the interference-free sets "
                "(about twice the time)",
            )
            self.compute_button = gui.add_button("Compute workspace")
            self.compute_button.on_click(lambda _e: self.compute())
            self.progress = gui.add_progress_bar(0.0, animated=False)
        self.message = MessageBox(gui)
        self._had_result = False
        self.store.subscribe(self._on_store)
        if self.store.result is not None:
            self._on_store("result")
        elif self.store.running:
            self._on_store("progress")

    # ------------------------------------------------------------ actions
    def compute(self) -> bool:
        """Start the computation at the step field's value; False (and a message) when the
        step is bad or one is already running."""
        from cdpr_ws.workspace import Grid

        try:
            step = read_number(self.step.value, "step", *STEP_BOUNDS, "m")
            grid = Grid.default(self.session.robot, step=step)
            if min(grid.shape) < MIN_AXIS_POINTS:
                raise InputError(
                    f"step = {self.step.value.strip()} m gives a {grid.shape} grid; at least "
                    f"{MIN_AXIS_POINTS} points along each axis are needed: choose a smaller step"
                )
            if grid.n_points > MAX_POINTS:
                raise InputError(
                    f"step = {self.step.value.strip()} m gives {grid.n_points} grid points (at "
                    f"most {MAX_POINTS} here): choose a larger step"
                )
        except CdprError as err:
            self.message.show(f"workspace not computed: {err}")
            return False
        kinds = ("all", *GEOMETRY_KINDS) if self.geometry.value else None
        if not self.store.start(grid, kinds, owner=self.session.label):
            self.message.show("a computation is already running", "warning")
            return False
        self.message.clear()
        return True

    def close(self) -> None:
        """Stop listening to the store."""
        self.store.unsubscribe(self._on_store)

    # ------------------------------------------------------------ store events
    def _on_store(self, event: str) -> None:
        with self.session.lock:
            if self.session.closed:
                return
            store = self.store
            self.progress.value = 100.0 * store.progress
            self.compute_button.disabled = store.running
            if store.running:
                self.source.content = f"Computing… {100.0 * store.progress:.0f} % ({store.owner})"
            if event == "error":
                self.message.show(store.error)
                self._describe()
            elif event == "result":
                self.message.clear()
                if self._had_result and store.owner and store.owner != self.session.label:
                    self.message.show(
                        f"{store.owner} replaced the workspace shown in every tab: {store.source}",
                        "info",
                    )
                self._had_result = True
                self.remove_nodes()
                self._describe()
                res = store.result
                extra = [k for k in res.kinds if not _standard(k)]
                self.other_kind.options = extra or ["none"]
                self.other_kind.value = (extra or ["none"])[0]
                self._on_axis()

    def _describe(self) -> None:
        res = self.store.result
        if res is None:
            self.source.content = "No workspace yet: compute one below."
            return
        g = res.grid
        self.source.content = (
            f"Workspace {self.store.source}: {g.n_points} points, step {g.step:g} m, "
            f"orientation {tuple(round(float(v), 3) for v in g.orientation)} rad"
        )
        rows = []
        for kind in res.kinds:
            frac = res.fraction(kind) if "sfw" in res.masks else float("nan")
            rows.append([kind, str(res.count(kind)), fmt(res.volume(kind), 3), fmt(frac, 3)])
        self.rows = rows
        self.table.content = html_table(
            ["set", "points", "volume [m³]", "fraction of SFW"], rows, css_class="cdpr-ws-table"
        )

    # ------------------------------------------------------------ layers
    def _kind(self, layer: str) -> str:
        if layer == "rsfw_k":
            return f"rsfw_{self.rsfw_cable.value}"
        if layer == "other":
            return self.other_kind.value
        if layer == "release_map":
            return "sfw"
        return layer

    def _available(self, res: Any, layer: str) -> bool:
        if layer == "release_map":
            if "sfw" not in res.masks:
                return False
            if self.map_mode.value == MAP_MODES[0]:
                return res.releasable is not None
            if self.map_mode.value == MAP_MODES[2]:
                return "capacity" in res.masks and "capacity" in res.margins
            return res.min_tension is not None
        return self._kind(layer) in res.masks

    def _slice_key(self) -> tuple:
        if self.slice_axis.value == "off":
            return ()
        return (self.slice_axis.value, float(self.slice_at.value), self.slice_mode.value)

    def _key(self, layer: str) -> tuple:
        style = "points" if layer == "release_map" else self.style.value
        kind = self._kind(layer)
        if layer == "release_map":
            kind = {
                MAP_MODES[0]: "count",
                MAP_MODES[2]: "capacity",
            }.get(self.map_mode.value, f"min_tension_{self.rsfw_cable.value}")
        return (layer, kind, style, *self._slice_key())

    def node(self, layer: str) -> Any:
        """The scene node currently drawn for ``layer`` (None if none)."""
        return self.nodes.get(self._key(layer))

    def far_node(self, layer: str) -> Any:
        """The faint far side of ``layer`` in a translucent slice (None if none)."""
        return self.nodes.get((*self._key(layer), "far"))

    def _on_axis(self) -> None:
        res = self.store.result
        axis = self.slice_axis.value
        if res is not None and axis != "off":
            a = "xyz".index(axis)
            g = res.grid
            lo = float(g.box_min[a])
            hi = lo + g.step * (g.shape[a] - 1)
            self.slice_at.min, self.slice_at.max = lo, hi
            self.slice_at.step = float(g.step)
            if not lo <= float(self.slice_at.value) <= hi:
                self.slice_at.value = lo + g.step * (g.shape[a] // 2)  # refreshes
                return
        self.refresh_layers()

    def _set_opacity(self) -> None:
        with self.session.lock:
            for key, node in self.nodes.items():
                if key[2] == "mesh" and key[-1] != "far":
                    node.opacity = float(self.opacity.value)

    def refresh_layers(self) -> None:
        """Show the checked layers (building their nodes on first use), hide the rest.

        Nodes of another slice position are removed, not kept, so dragging the slice
        slider does not pile up nodes. A checked layer with nothing to draw says so.
        """
        with self.session.lock:
            res = self.store.result
            if res is None or self.session.closed:
                return
            wanted = set()
            empty = []
            for layer, cb in self.toggles.items():
                available = self._available(res, layer)
                cb.disabled = not available
                if not (cb.value and available):
                    continue
                key = self._key(layer)
                if key not in self.nodes:
                    built = self._build(res, layer, key)
                    self.nodes.update(built)
                wanted.update(k for k in self.nodes if k[: len(key)] == key)
                if self.nodes[key] is None:
                    empty.append(key[1] if layer != "release_map" else "the release map")
            self.map_legend.visible = self.toggles["release_map"].value
            if self.map_legend.visible:
                self.map_legend.content = self._legend(res)
            current = self._slice_key()
            for key in list(self.nodes):
                node = self.nodes[key]
                sliced = key[3:6] if key[-1] != "far" else key[3:-1]
                if tuple(sliced) != current:
                    if node is not None:
                        node.remove()
                    del self.nodes[key]
                elif node is not None:
                    node.visible = key in wanted
            if empty:
                where = " in this slice" if current else ""
                self.message.show(
                    f"nothing to draw{where}: {', '.join(empty)} has 0 points", "warning"
                )
            elif self.message.level == "warning" and self.message.text.startswith("nothing"):
                self.message.clear()

    def _legend(self, res: Any) -> str:
        if self.map_mode.value == MAP_MODES[0]:
            counts = np.arange(res.m + 1)
            return discrete_legend_html(
                "Releasable cables (SFW points)",
                [str(c) for c in counts],
                releasable_colors(counts, res.m),
            )
        if self.map_mode.value == MAP_MODES[2]:
            return gradient_legend_html(
                "capacity margin: the largest disturbance wrench the cables still balance",
                MIN_TENSION_CMAP,
                0.0,
                _capacity_top(res),
                "N",
            )
        k = int(self.rsfw_cable.value)
        return gradient_legend_html(
            f"min_tension_{k}: lowest tension of cable {k}",
            MIN_TENSION_CMAP,
            0.0,
            float(res.t_max[k - 1]),
            "N",
        )

    def _selection(self, res: Any, mask: np.ndarray, style: str) -> tuple[np.ndarray, Any]:
        """(near part, far part or None) of ``mask`` under the slice tool."""
        axis = self.slice_axis.value
        if axis == "off":
            return mask, None
        a = "xyz".index(axis)
        at = float(self.slice_at.value)
        mode = self.slice_mode.value
        if mode == "cross-section":
            return mask & slice_mask(res.grid, a, at, "plane"), None
        near = mask & slice_mask(res.grid, a, at, "near")
        far = mask & slice_mask(res.grid, a, at, "far") if mode == "translucent beyond" else None
        return near, far

    def _build(self, res: Any, layer: str, key: tuple) -> dict[tuple, Any]:
        """The nodes of ``layer`` under ``key`` (None for an empty selection)."""
        name = f"{self.session.root_name}/workspace/" + "_".join(str(v) for v in key).replace(
            " ", "-"
        )
        style = key[2]
        mask = res.mask("sfw") if layer == "release_map" else res.mask(key[1])
        near, far = self._selection(res, mask, style)
        out: dict[tuple, Any] = {key: None}
        if far is not None and far.any():
            mesh = _mask_mesh(res, far)
            out[(*key, "far")] = self._mesh(f"{name}_far", mesh, self._color(layer), FAR_OPACITY)
        if not near.any():
            return out
        if layer == "release_map":
            sel = mask_shell(near)
            if self.map_mode.value == MAP_MODES[0]:
                colors = releasable_colors(res.releasable[sel], res.m)
            elif self.map_mode.value == MAP_MODES[2]:
                values = np.asarray(res.margin("capacity")[sel], dtype=float)
                colors = min_tension_colors(np.clip(values, 0.0, None), _capacity_top(res))
            else:
                k = int(self.rsfw_cable.value)
                values = res.min_tension[k - 1][sel]
                good = np.isfinite(values)
                sel = sel.copy()
                sel[sel] = good
                colors = min_tension_colors(values[good], float(res.t_max[k - 1]))
            if not sel.any():
                return out
            out[key] = self._points(name, _positions(res.grid, sel), colors, layer, res.grid)
        elif style == "mesh":
            mesh = res.mesh(key[1]) if near is mask else _mask_mesh(res, near)
            out[key] = self._mesh(name, mesh, self._color(layer), float(self.opacity.value))
        else:
            pts = _positions(res.grid, mask_shell(near))
            out[key] = self._points(name, pts, self._color(layer), layer, res.grid)
        return out

    @staticmethod
    def _color(layer: str) -> tuple[int, int, int]:
        return LAYER_COLORS.get(layer, EXTRA_COLOR)

    def _points(self, name: str, pts: np.ndarray, colors: Any, layer: str, grid: Any) -> Any:
        # viser draws point colours as given (sRGB): the palette goes in unchanged
        if not isinstance(colors, tuple):
            colors = np.asarray(colors, dtype=np.uint8)
        return self.scene.add_point_cloud(
            name,
            points=pts.astype(np.float32),
            colors=colors,
            point_size=POINT_SIZE[layer] * float(grid.step),
            point_shape="circle",
            point_shading="flat",
            precision="float32",
        )

    def _mesh(self, name: str, mesh: Any, color: tuple[int, int, int], opacity: float) -> Any:
        return self.scene.add_mesh_simple(
            name,
            vertices=np.asarray(mesh.vertices, dtype=np.float32),
            faces=np.asarray(mesh.faces, dtype=np.uint32),
            color=color,
            opacity=opacity,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    def remove_nodes(self) -> None:
        """Remove every layer node of this tab from the scene."""
        for node in self.nodes.values():
            if node is not None:
                node.remove()
        self.nodes.clear()


def _standard(kind: str) -> bool:
    return kind in STANDARD_KINDS or (kind.startswith("rsfw_") and kind[5:].isdigit())
