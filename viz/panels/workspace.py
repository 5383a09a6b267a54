"""The Workspace tab: layers of the static feasible workspaces (paper §3.3, §6.1), their
volumes, and the computation in the background."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from cdpr_ws.errors import CdprError
from cdpr_ws.palette import LAYER_COLORS

from ..colors import display_colors
from ..util import MessageBox, fmt, html_table

if TYPE_CHECKING:
    from ..session import ViewerSession

__all__ = ["LAYERS", "LAYER_COLORS", "WorkspacePanel", "shell_points"]

LAYERS = ("sfw", "pinv", "rsfw_k", "release_safe")
"""The layer toggles; ``rsfw_k`` shows the restrained workspace of the selected cable."""

MESH_OPACITY = 0.35
"""Opacity of the marching-cubes surfaces [-]."""

DEFAULT_STEP = 0.1
"""Default grid step of the Compute button [m]."""

MAX_POINTS = 6_000_000
"""Largest grid the Compute button accepts (about a 0.02 m step on CRAFT)."""


def shell_points(result: Any, kind: str) -> np.ndarray:
    """Positions (K, 3) [m] of the points of ``kind`` that have at least one of their six
    grid neighbours outside the set (or on the box face): the set's boundary layer, which
    hides the interior points anyway."""
    from scipy.ndimage import binary_erosion

    mask = result.mask(kind)
    inner = binary_erosion(mask, border_value=0)
    g = result.grid
    idx = np.argwhere(mask & ~inner)
    return g.box_min + g.step * idx


class WorkspacePanel:
    """Layer toggles, volumes table and the workspace computation.

    Attributes:
        toggles: checkbox per layer of :data:`LAYERS`.
        rsfw_cable: the cable k of the rsfw_k layer ("1".."m").
        style: "points" or "mesh".
        table: volumes and fractions (HTML); rows: its last rows.
        step, compute_button, progress: the computation controls.
        message: errors (bad step, failed load or computation).
        source: where the shown result came from.
        nodes: the scene nodes drawn, by (layer, mask kind, style).
    """

    def __init__(self, session: ViewerSession, gui: viser.GuiApi, scene: viser.SceneApi) -> None:
        self.session = session
        self.scene = scene
        self.store = session.context.store
        robot = session.robot
        self.nodes: dict[tuple[str, str, str], Any] = {}
        self.rows: list[list[str]] = []
        self.source = gui.add_markdown("No workspace yet: compute one below.")
        self.toggles: dict[str, viser.GuiCheckboxHandle] = {}
        for layer in LAYERS:
            label = "rsfw_k (cable k released)" if layer == "rsfw_k" else layer
            cb = gui.add_checkbox(label, False, disabled=True)
            cb.on_update(lambda _e: self.refresh_layers())
            self.toggles[layer] = cb
        self.rsfw_cable = gui.add_dropdown(
            "cable k", [str(i + 1) for i in range(robot.m)], initial_value="1"
        )
        self.rsfw_cable.on_update(lambda _e: self.refresh_layers())
        self.style = gui.add_dropdown("draw as", ["points", "mesh"], initial_value="points")
        self.style.on_update(lambda _e: self.refresh_layers())
        self.table = gui.add_html("")
        with gui.add_folder("Compute"):
            self.step = gui.add_number(
                "step [m]", DEFAULT_STEP, min=0.0, step=0.01, hint="grid spacing of the default box"
            )
            self.compute_button = gui.add_button("Compute workspace")
            self.compute_button.on_click(lambda _e: self.compute())
            self.progress = gui.add_progress_bar(0.0, animated=False)
        self.message = MessageBox(gui)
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

        step = float(self.step.value)
        try:
            grid = Grid.default(self.session.robot, step=step)
        except CdprError as err:
            self.message.show(f"workspace not computed: {err}")
            return False
        if grid.n_points > MAX_POINTS:
            self.message.show(
                f"step {step:g} m gives {grid.n_points} grid points (at most {MAX_POINTS} "
                "here); choose a larger step"
            )
            return False
        if not self.store.start(grid):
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
                self.source.content = f"Computing… {100.0 * store.progress:.0f} %"
            if event == "error":
                self.message.show(store.error)
                self._describe()
            elif event == "result":
                self.message.clear()
                for node in self.nodes.values():
                    node.remove()
                self.nodes.clear()
                self._describe()
                self.refresh_layers()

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
        return f"rsfw_{self.rsfw_cable.value}" if layer == "rsfw_k" else layer

    def node(self, layer: str) -> Any:
        """The scene node currently drawn for ``layer`` (None if none)."""
        kind = self._kind(layer)
        return self.nodes.get((layer, kind, self.style.value))

    def refresh_layers(self) -> None:
        """Show the checked layers (building their nodes on first use), hide the rest."""
        with self.session.lock:
            res = self.store.result
            if res is None or self.session.closed:
                return
            wanted = set()
            for layer, cb in self.toggles.items():
                kind = self._kind(layer)
                cb.disabled = kind not in res.masks
                if cb.value and kind in res.masks:
                    key = (layer, kind, self.style.value)
                    wanted.add(key)
                    if key not in self.nodes:
                        self.nodes[key] = self._build(res, layer, kind, self.style.value)
            for key, node in self.nodes.items():
                node.visible = key in wanted

    def _build(self, res: Any, layer: str, kind: str, style: str) -> Any:
        name = f"/workspace/{layer}_{kind}_{style}"
        color = LAYER_COLORS[layer]
        if style == "mesh":
            mesh = res.mesh(kind)
            return self.scene.add_mesh_simple(
                name,
                vertices=np.asarray(mesh.vertices, dtype=np.float32),
                faces=np.asarray(mesh.faces, dtype=np.uint32),
                color=color,
                opacity=MESH_OPACITY,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )
        pts = shell_points(res, kind)
        return self.scene.add_point_cloud(
            name,
            points=pts.astype(np.float32),
            colors=tuple(int(v) for v in display_colors(np.array(color))),
            point_size=0.35 * float(res.grid.step),
            point_shape="circle",
            point_shading="flat",
            precision="float32",
        )
